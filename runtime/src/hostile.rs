//! A hostile peer for tests: publishes random bytes and well-formed but wrong messages onto
//! every key of a fleet while it runs: grants of another run, for unknown robots, or on another
//! robot's key; progress of unknown robots, beyond a robot's grant or far in the future; poses
//! far off the map; commands for unknown robots or not finite; hellos of another protocol
//! version. Every process must ignore and count them; none may change a grant.
//!
//! It does not forge what only authentication can tell from the real thing (a grant with the
//! live run id and the next sequence number, a plausible pose): that needs Zenoh's access control
//! or TLS on the network, which claimnav assumes in deployment.

use std::time::Duration;

use crate::error::{Error, Result};
use claimnav_protocol::keys::RobotTopic;
use claimnav_protocol::msg::{Command, Grant, Hello, Pose, Progress, Role, SolveOutcome};

use crate::transport::{Bus, Transport};

/// Publishes `rate_hz` hostile messages per second until `stop` resolves; returns how many.
pub async fn run(
    transport: Transport,
    fleet: String,
    robots: u32,
    rate_hz: f64,
    seed: u64,
    stop: impl std::future::Future<Output = ()>,
) -> Result<u64> {
    let bus = Bus::open(&transport, &fleet).await?;
    let keys = bus.keys.clone();
    let mut rng = fastrand::Rng::with_seed(seed);
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / rate_hz.max(0.1)));
    let mut sent = 0u64;
    tokio::pin!(stop);
    loop {
        tokio::select! {
            () = &mut stop => break,
            _ = tick.tick() => {}
        }
        let r = rng.u32(0..robots.max(1));
        let topics = [
            RobotTopic::Pose,
            RobotTopic::Cmd,
            RobotTopic::Progress,
            RobotTopic::Grant,
            RobotTopic::Report,
        ];
        let result = match rng.u8(0..9) {
            0 => {
                let topic = topics[rng.usize(..topics.len())];
                let junk: Vec<u8> = (0..rng.usize(0..48)).map(|_| rng.u8(..)).collect();
                bus.session
                    .put(keys.robot(rng.u32(0..robots + 2), topic), junk)
                    .await
                    .map_err(|e| Error::zenoh("put", e))
            }
            1 => {
                let g = Grant {
                    epoch: claimnav_protocol::msg::Epoch { run: 1, restart: 0 },
                    seq: u64::MAX,
                    step: rng.u64(0..1000),
                    robot: r,
                    k: 0,
                    held_to: 10_000,
                    progress_seen: 0,
                    leader: None,
                    co_holders: Vec::new(),
                    route_version: 0,
                    decision: 1,
                };
                bus.put(&keys.robot(r, RobotTopic::Grant), &g).await
            }
            2 => {
                let g = Grant {
                    epoch: claimnav_protocol::msg::Epoch {
                        run: u128::MAX,
                        restart: u32::MAX,
                    },
                    seq: u64::MAX,
                    step: 0,
                    robot: robots + 7,
                    k: 0,
                    held_to: 10_000,
                    progress_seen: 0,
                    leader: None,
                    co_holders: Vec::new(),
                    route_version: 0,
                    decision: 1,
                };
                bus.put(&keys.robot(r, RobotTopic::Grant), &g).await
            }
            3 => {
                let p = Progress {
                    step: rng.u64(0..1000),
                    robot: robots + 3,
                    seq: u64::MAX,
                    k: 1,
                    held_to: 1,
                    arrived: false,
                    at_m: [0.0, 0.0],
                    v_mps: 0.0,
                    route_version: 0,
                    epoch: claimnav_protocol::msg::Epoch { run: 1, restart: 0 },
                };
                bus.put(&keys.robot(robots + 3, RobotTopic::Progress), &p)
                    .await
            }
            4 => {
                // A report of having left everything up to an area far beyond the grant.
                let p = Progress {
                    step: rng.u64(0..1000),
                    robot: r,
                    seq: u64::MAX - rng.u64(0..1000),
                    k: 10_000,
                    held_to: 10_000,
                    arrived: true,
                    at_m: [0.0, 0.0],
                    v_mps: 0.0,
                    route_version: 0,
                    epoch: claimnav_protocol::msg::Epoch { run: 1, restart: 0 },
                };
                bus.put(&keys.robot(r, RobotTopic::Progress), &p).await
            }
            5 => {
                let p = Pose {
                    step: rng.u64(0..1000),
                    t_s: 0.0,
                    robot: r,
                    x_m: 1e6,
                    y_m: -1e6,
                    heading_rad: 0.0,
                    v_mps: 0.0,
                };
                bus.put(&keys.robot(r, RobotTopic::Pose), &p).await
            }
            6 => {
                let c = Command {
                    step: rng.u64(0..1000),
                    robot: robots + 1,
                    v_mps: f64::NAN,
                    omega_radps: f64::INFINITY,
                    arrived: false,
                    outcome: SolveOutcome::Solved,
                    mpc_ms: 0.0,
                    total_ms: 0.0,
                };
                bus.put(&keys.robot(robots + 1, RobotTopic::Cmd), &c).await
            }
            7 => {
                let h = Hello {
                    version: u16::MAX,
                    role: Role::Agent,
                    robot: Some(r),
                };
                bus.put(&keys.hello(Role::Agent, Some(r)), &h).await
            }
            _ => {
                let junk: Vec<u8> = (0..rng.usize(0..48)).map(|_| rng.u8(..)).collect();
                bus.session
                    .put(keys.finished(), junk)
                    .await
                    .map_err(|e| Error::zenoh("put", e))
            }
        };
        if result.is_ok() {
            sent += 1;
        }
    }
    bus.close().await;
    Ok(sent)
}
