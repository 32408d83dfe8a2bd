//! Robots as ROS 2 bases: `claimnav run --ros` drives the whole fleet through ROS 2 messages
//! over rmw_zenoh (the sim's bases publish odometry and take `cmd_vel`, every agent drives its
//! robot through them). The bytes, keys and tokens themselves are checked against ROS 2's own
//! code in CI (`scripts/check_ros_cdr.py`, `scripts/ros_peer.py`).

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code

use claimnav_tests::{assert_success, run_json};

/// S1 over ROS 2: every robot home, safe by the monitor, every command a `cmd_vel` and every
/// pose an odometry message, none refused; the same instance as the plain run.
#[test]
fn a_fleet_of_ros_bases_does_s1_end_to_end() {
    for seed in ["1", "2"] {
        let at = format!("s1 seed {seed} over ROS 2");
        let v = run_json(&["run", "--scenario", "s1", "--seed", seed, "--ros"]);
        assert_success(&v, &at);
        let plain = run_json(&["sim", "--scenario", "s1", "--seed", seed]);
        assert_eq!(v["starts"], plain["starts"], "{at}");
        assert_eq!(v["goals"], plain["goals"], "{at}");
        let ros = &v["transport"]["ros"];
        let n = |k: &str| {
            ros[k]
                .as_u64()
                .unwrap_or_else(|| panic!("{at}: {k} in {ros}"))
        };
        // Each robot's base publishes its odometry every control period; the agents hear it.
        let steps = v["transport"]["sim_time_s"].as_f64().unwrap() / 0.2;
        assert!(
            n("odometry_sent") as f64 >= 3.0 * (steps - 2.0),
            "{at}: {ros}"
        );
        assert!(
            n("poses_received") > 0 && n("poses_received") <= n("odometry_sent"),
            "{at}: {ros}"
        );
        assert_eq!(n("poses_refused"), 0, "{at}: {ros}");
        assert_eq!(n("pose_timeouts"), 0, "{at}: {ros}");
        // A command per step a robot acted on, sent on cmd_vel; the robots were driven by
        // nothing else (a plain run has no `ros`).
        assert!(n("twists_sent") > 3 * 20, "{at}: {ros}");
        assert!(plain.get("transport").is_none() || plain["transport"]["ros"].is_null());
        // The monitor saw the run: every step's grants and the robots' true poses (the sim
        // puts them on the fleet's keys for observers too).
        let m = &v["transport"]["monitor"];
        assert!(m["grant_steps_checked"].as_u64().unwrap() > 20, "{at}: {m}");
        assert!(m["pose_steps_checked"].as_u64().unwrap() > 20, "{at}: {m}");
    }
    let plain = run_json(&["run", "--scenario", "s1", "--seed", "1"]);
    assert!(
        plain["transport"]["ros"].is_null(),
        "a plain run: {}",
        plain["transport"]
    );
}
