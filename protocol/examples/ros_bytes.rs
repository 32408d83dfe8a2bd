//! The ROS 2 messages as claimnav writes and reads them, for checking against ROS 2's own
//! serializer (`scripts/check_ros_cdr.py`, with rclpy from PyPI):
//!
//! - `ros_bytes encode`: one JSON object: for each type its name, DDS name, RIHS01 hash and
//!   the payload (hex) of the fixed message this file builds (the script builds the same one
//!   with rclpy);
//! - `ros_bytes decode TYPE HEX`: the message decoded from a payload (rclpy's), as JSON, or
//!   the error and exit status 1.

use claimnav_protocol::ros::{
    self, Covariance, Header, Odometry, Point, PoseWithCovariance, PoseWithCovarianceStamped,
    Quaternion, RosMessage, RosPose, RosType, Time, Twist, TwistWithCovariance, Vector3,
};
use std::process::ExitCode;

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn unhex(s: &str) -> Option<Vec<u8>> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(s.get(i..i + 2)?, 16).ok())
        .collect()
}

/// Covariance entries 0.5, 1.5, 2.5, … (every one distinct, so a misplaced one shows).
fn covariance(offset: f64) -> Covariance {
    let mut c = [0.0; 36];
    for (i, x) in c.iter_mut().enumerate() {
        *x = offset + i as f64 + 0.5;
    }
    Covariance(c)
}

fn pose() -> PoseWithCovariance {
    PoseWithCovariance {
        pose: RosPose {
            position: Point {
                x: 1.25,
                y: -3.5,
                z: 0.0,
            },
            orientation: Quaternion::from_yaw(0.75),
        },
        covariance: covariance(0.0),
    }
}

fn twist() -> Twist {
    Twist {
        linear: Vector3 {
            x: 0.5,
            y: 0.0,
            z: 0.0,
        },
        angular: Vector3 {
            x: 0.0,
            y: 0.0,
            z: -0.25,
        },
    }
}

fn header(frame: &str) -> Header {
    Header {
        stamp: Time {
            sec: 1234,
            nanosec: 567_000_000,
        },
        frame_id: frame.into(),
    }
}

fn entry<M: RosMessage>(m: &M) -> serde_json::Value {
    let t: RosType = M::TYPE;
    serde_json::json!({
        "type": t.name,
        "dds_name": t.dds_name(),
        "hash": t.hash,
        "hex": hex(&ros::encode(m)),
    })
}

fn decoded<M: RosMessage + serde::Serialize>(bytes: &[u8]) -> Result<serde_json::Value, String> {
    let m: M = ros::decode(bytes).map_err(|e| e.to_string())?;
    serde_json::to_value(&m).map_err(|e| e.to_string())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let out = match args.iter().map(String::as_str).collect::<Vec<_>>()[..] {
        ["encode"] => Ok(serde_json::json!({
            "twist": entry(&twist()),
            "odometry": entry(&Odometry {
                header: header("odom"),
                child_frame_id: "base_link".into(),
                pose: pose(),
                twist: TwistWithCovariance {
                    twist: twist(),
                    covariance: covariance(100.0),
                },
            }),
            "pose": entry(&PoseWithCovarianceStamped {
                header: header("map"),
                pose: pose(),
            }),
        })),
        ["decode", ty, h] => match unhex(h) {
            None => Err(format!("not hex: {h}")),
            Some(b) => match ty {
                "twist" => decoded::<Twist>(&b),
                "odometry" => decoded::<Odometry>(&b),
                "pose" => decoded::<PoseWithCovarianceStamped>(&b),
                _ => Err(format!("unknown type {ty} (twist, odometry, pose)")),
            },
        },
        _ => Err("usage: ros_bytes encode | ros_bytes decode twist|odometry|pose HEX".into()),
    };
    match out {
        Ok(v) => {
            println!("{v}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
