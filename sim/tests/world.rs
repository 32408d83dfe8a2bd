//! The simulator on a straight corridor: kinematics under wheel limits, the watchdog, latency,
//! contacts with robots, walls and the map's edge, seeded noise.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed setup should panic

use claimnav_map::SemanticMap;
use claimnav_sim::{Command, ContactKind, Pose2, SimError, SimParams, World};

/// A 4 m × 0.8 m corridor of two areas, walled on both long sides and at the east end.
const CORRIDOR: &str = r#"
[[area]]
id = "A"
polygon = [[0, 0], [2, 0], [2, 0.8], [0, 0.8]]
[[area]]
id = "B"
polygon = [[2, 0], [4, 0], [4, 0.8], [2, 0.8]]
[[interface]]
id = "AB"
areas = ["A", "B"]
segment = [[2, 0], [2, 0.8]]
[[boundary]]
id = "south"
areas = ["A", "B"]
segment = [[0, 0], [4, 0]]
[[boundary]]
id = "north"
areas = ["A", "B"]
segment = [[0, 0.8], [4, 0.8]]
[[boundary]]
id = "east"
areas = ["B"]
segment = [[4, 0], [4, 0.8]]
"#;

fn map() -> SemanticMap {
    SemanticMap::from_toml_str(CORRIDOR, "corridor.toml").unwrap()
}

/// Runs `seconds`, re-sending each robot's command every 0.2 s (a 5 Hz controller).
fn drive(w: &mut World<'_>, cmds: &[(f64, f64)], seconds: f64) {
    let steps = (seconds / 0.02).round() as usize;
    for s in 0..steps {
        if s % 10 == 0 {
            for (i, &(v, om)) in cmds.iter().enumerate() {
                let t = w.time_s();
                w.command(
                    i,
                    Command {
                        v_mps: v,
                        omega_radps: om,
                        stamp_s: t,
                    },
                )
                .unwrap();
            }
        }
        w.step();
    }
}

#[test]
fn straight_drive_respects_the_wheel_acceleration_limit() {
    let m = map();
    let mut w = World::new(&m, &[Pose2::new(0.5, 0.4, 0.0)], SimParams::default());
    drive(&mut w, &[(0.5, 0.0)], 2.0);
    // Ramp to 0.5 m/s at 0.6 m/s²: 0.208 m in 0.833 s, then 1.167 s at 0.5 m/s.
    let p = w.pose(0).unwrap();
    assert!((p.x_m - 0.5 - 0.792).abs() < 0.02, "x = {}", p.x_m);
    assert!((p.y_m - 0.4).abs() < 1e-9 && p.heading_rad.abs() < 1e-9);
    assert!((w.velocity(0).unwrap().0 - 0.5).abs() < 1e-9);
    assert!(w.contacts().is_empty());
}

#[test]
fn turning_in_place_rotates_without_moving() {
    let m = map();
    let mut w = World::new(&m, &[Pose2::new(1.0, 0.4, 0.0)], SimParams::default());
    drive(&mut w, &[(0.0, 0.5)], 2.0);
    let p = w.pose(0).unwrap();
    assert!((p.x_m - 1.0).abs() < 1e-9 && (p.y_m - 0.4).abs() < 1e-9);
    assert!(
        (p.heading_rad - 0.974).abs() < 0.01,
        "heading {}",
        p.heading_rad
    );
}

#[test]
fn wheel_speed_limit_caps_a_too_fast_command() {
    let m = map();
    let mut w = World::new(&m, &[Pose2::new(0.5, 0.4, 0.0)], SimParams::default());
    drive(&mut w, &[(2.0, 0.0)], 2.0);
    assert!((w.velocity(0).unwrap().0 - 0.6).abs() < 1e-9);
}

#[test]
fn the_watchdog_brakes_a_robot_whose_commands_stop() {
    let m = map();
    let mut w = World::new(&m, &[Pose2::new(0.5, 0.4, 0.0)], SimParams::default());
    w.command(
        0,
        Command {
            v_mps: 0.5,
            omega_radps: 0.0,
            stamp_s: 0.0,
        },
    )
    .unwrap();
    for _ in 0..150 {
        w.step();
    }
    // 0.5 s of driving on the one command, then braking at 0.6 m/s²: stopped well before 3 s.
    assert_eq!(w.velocity(0).unwrap(), (0.0, 0.0));
    let x = w.pose(0).unwrap().x_m;
    for _ in 0..50 {
        w.step();
    }
    assert_eq!(w.pose(0).unwrap().x_m, x, "a stopped robot stays put");
    assert!(x > 0.5 && x < 0.8, "x = {x}");
}

#[test]
fn latency_delays_a_command() {
    let m = map();
    let params = SimParams {
        latency_s: 0.2,
        ..SimParams::default()
    };
    let mut w = World::new(&m, &[Pose2::new(0.5, 0.4, 0.0)], params);
    w.command(
        0,
        Command {
            v_mps: 0.5,
            omega_radps: 0.0,
            stamp_s: 0.0,
        },
    )
    .unwrap();
    for _ in 0..9 {
        w.step();
    }
    assert_eq!(
        w.pose(0).unwrap().x_m,
        0.5,
        "nothing happens before the latency has passed"
    );
    for _ in 0..10 {
        w.step();
    }
    assert!(w.pose(0).unwrap().x_m > 0.5);
}

#[test]
fn robots_driving_head_on_collide_and_the_contact_counts_once() {
    let m = map();
    let mut w = World::new(
        &m,
        &[
            Pose2::new(0.5, 0.4, 0.0),
            Pose2::new(3.5, 0.4, std::f64::consts::PI),
        ],
        SimParams::default(),
    );
    drive(&mut w, &[(0.5, 0.0), (0.5, 0.0)], 5.0);
    let robot: Vec<_> = w
        .contacts()
        .iter()
        .filter(|c| matches!(c.kind, ContactKind::Robot { .. }))
        .collect();
    assert_eq!(robot.len(), 1, "{:?}", w.contacts());
    // They meet in the middle: 3 m apart less two radii, closing at 1 m/s after the ramp.
    assert!(
        robot[0].time_s > 2.8 && robot[0].time_s < 3.4,
        "contact at {}",
        robot[0].time_s
    );
    assert_eq!(w.metrics().robot_robot_contacts, 1);
    // Where to mark it in a trajectory sampled at 5 Hz: the same moment, as a sample index.
    let marks = w.robot_contact_samples(0.2);
    assert_eq!(marks.len(), 1);
    assert_eq!(marks[0].0, robot[0].robot);
    assert_eq!(marks[0].1, (robot[0].time_s / 0.2).round() as usize);
}

#[test]
fn driving_into_the_end_wall_is_a_wall_contact_and_leaves_the_map() {
    let m = map();
    let mut w = World::new(&m, &[Pose2::new(3.0, 0.4, 0.0)], SimParams::default());
    drive(&mut w, &[(0.5, 0.0)], 4.0);
    let kinds: Vec<ContactKind> = w.contacts().iter().map(|c| c.kind).collect();
    assert!(
        kinds.contains(&ContactKind::Boundary { boundary: 2 }),
        "{kinds:?}"
    );
    assert!(kinds.contains(&ContactKind::OffMap), "{kinds:?}");
    let first = w.contacts()[0];
    let x_at_contact = 3.0 + 0.85; // the disc's rim reaches x = 4
    assert!(
        first.time_s > 1.5 && first.time_s < 2.6,
        "{first:?} (wall at x = {x_at_contact})"
    );
    assert_eq!(w.metrics().robot_wall_contacts, 1);
}

#[test]
fn pose_noise_is_seeded() {
    let m = map();
    let noisy = |seed| SimParams {
        pose_noise_m: 0.01,
        heading_noise_rad: 0.01,
        seed,
        ..SimParams::default()
    };
    let start = [Pose2::new(1.0, 0.4, 0.0)];
    let (mut a, mut b, mut c) = (
        World::new(&m, &start, noisy(7)),
        World::new(&m, &start, noisy(7)),
        World::new(&m, &start, noisy(8)),
    );
    let (pa, pb, pc) = (
        a.observe(0).unwrap(),
        b.observe(0).unwrap(),
        c.observe(0).unwrap(),
    );
    assert_eq!(pa, pb, "same seed, same observation");
    assert_ne!(pa, pc, "another seed, another observation");
    assert!((pa.x_m - 1.0).abs() < 0.06);
    let mut exact = World::new(&m, &start, SimParams::default());
    assert_eq!(exact.observe(0).unwrap(), start[0]);
}

#[test]
fn bad_commands_and_robots_are_refused() {
    let m = map();
    let mut w = World::new(&m, &[Pose2::new(1.0, 0.4, 0.0)], SimParams::default());
    assert_eq!(
        w.command(
            3,
            Command {
                v_mps: 0.1,
                omega_radps: 0.0,
                stamp_s: 0.0
            }
        ),
        Err(SimError::UnknownRobot(3))
    );
    assert!(matches!(
        w.command(
            0,
            Command {
                v_mps: f64::NAN,
                omega_radps: 0.0,
                stamp_s: 0.0
            }
        ),
        Err(SimError::NonFiniteCommand { .. })
    ));
    assert!(w.pose(9).is_err());
    w.step();
    assert_eq!(
        w.pose(0).unwrap(),
        Pose2::new(1.0, 0.4, 0.0),
        "a refused command moves nothing"
    );
}
