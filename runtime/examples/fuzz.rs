//! Fuzzing at scale, without a nightly toolchain: seeded random and mutated inputs for
//! - `decode`: every message type of the wire protocol (random bytes, and valid encodings with
//!   bytes flipped, cut or appended), and
//! - `map`: the map loader (the scenario files with random edits: bytes flipped, lines
//!   dropped or repeated, numbers replaced).
//!
//! A panic is the failure (the process aborts with its message); otherwise it prints how many
//! inputs ran and how many were accepted. Usage:
//! `cargo run --release -p claimnav-runtime --example fuzz -- decode|map INPUTS [SEED]`

use claimnav_map::SemanticMap;
use claimnav_protocol::codec::{decode, encode};
use claimnav_protocol::msg::*;

fn samples() -> Vec<Vec<u8>> {
    let grant = Grant {
        epoch: 7,
        seq: 3,
        step: 11,
        robot: 2,
        k: 1,
        held_to: 4,
        progress_seen: 9,
        leader: Some(Leader {
            robot: 3,
            heard: Some((10, [1.0, 2.0])),
        }),
        route_version: 1,
    };
    vec![
        encode(&grant),
        encode(&Pose {
            step: 4,
            t_s: 0.8,
            robot: 1,
            x_m: 1.5,
            y_m: -2.0,
            heading_rad: 0.3,
            v_mps: 0.2,
        }),
        encode(&Progress {
            step: 4,
            robot: 1,
            seq: 8,
            k: 2,
            held_to: 3,
            arrived: false,
            route_version: 1,
        }),
        encode(&Route {
            epoch: 7,
            robot: 1,
            version: 2,
            route: vec![0, 1, 2],
            interfaces: vec![0, 1],
            k: 0,
            goal: [5.0, 0.5],
        }),
        encode(&Command {
            step: 4,
            robot: 1,
            v_mps: 0.4,
            omega_radps: -0.2,
            arrived: false,
            outcome: SolveOutcome::Solved,
            mpc_ms: 0.9,
            total_ms: 1.1,
        }),
        encode(&Hello {
            version: claimnav_protocol::PROTOCOL_VERSION,
            role: Role::Agent,
            robot: Some(3),
        }),
        encode(&Finished {
            step: 9,
            t_s: 1.8,
            all_arrived: true,
        }),
        encode(&Plan {
            robot: 1,
            step: 4,
            t_s: 0.8,
            pose: [1.5, -2.0, 0.3],
            v_mps: 0.2,
            predicted: vec![[1.6, -2.0], [1.7, -2.0]],
        }),
    ]
}

/// Tries every message type on `bytes`; returns how many accepted it.
fn decode_all(bytes: &[u8]) -> usize {
    [
        decode::<Grant>(bytes).is_ok_and(|g| g.validate().is_ok()),
        decode::<Pose>(bytes).is_ok(),
        decode::<Progress>(bytes).is_ok(),
        decode::<Command>(bytes).is_ok(),
        decode::<Hello>(bytes).is_ok(),
        decode::<Finished>(bytes).is_ok(),
        decode::<Plan>(bytes).is_ok_and(|p| p.validate().is_ok()),
        decode::<Route>(bytes).is_ok_and(|r| r.validate(64, 64).is_ok()),
        claimnav_protocol::task_api::TaskRequest::parse(bytes).is_ok(),
        decode::<Setup>(bytes).is_ok(),
        decode::<AgentReport>(bytes).is_ok(),
        decode::<CoordinatorReport>(bytes).is_ok(),
    ]
    .iter()
    .filter(|ok| **ok)
    .count()
}

fn mutate(rng: &mut fastrand::Rng, base: &[u8]) -> Vec<u8> {
    let mut b = base.to_vec();
    for _ in 0..rng.usize(1..4) {
        match rng.u8(0..4) {
            0 if !b.is_empty() => {
                let i = rng.usize(..b.len());
                b[i] = rng.u8(..);
            }
            1 if !b.is_empty() => b.truncate(rng.usize(..b.len())),
            2 => b.extend((0..rng.usize(1..8)).map(|_| rng.u8(..))),
            _ => {
                let i = rng.usize(..=b.len());
                b.insert(i, rng.u8(..));
            }
        }
    }
    b
}

fn mutate_text(rng: &mut fastrand::Rng, base: &str) -> String {
    let mut lines: Vec<String> = base.lines().map(str::to_owned).collect();
    for _ in 0..rng.usize(1..4) {
        if lines.is_empty() {
            break;
        }
        let i = rng.usize(..lines.len());
        match rng.u8(0..5) {
            0 => {
                lines.remove(i);
            }
            1 => {
                let l = lines[i].clone();
                lines.insert(i, l);
            }
            2 => {
                // A number replaced by another, possibly absurd.
                let l = &lines[i];
                if let Some(pos) = l.find(|c: char| c.is_ascii_digit()) {
                    let repl = ["-1", "0", "1e309", "nan", "99999", "0.0001", "\"x\""];
                    lines[i] = format!("{}{}", &l[..pos], repl[rng.usize(..repl.len())]);
                }
            }
            3 => {
                let mut b = lines[i].clone().into_bytes();
                if !b.is_empty() {
                    let j = rng.usize(..b.len());
                    b[j] = rng.u8(32..127);
                }
                lines[i] = String::from_utf8_lossy(&b).into_owned();
            }
            _ => {
                let j = rng.usize(..lines.len());
                lines.swap(i, j);
            }
        }
    }
    lines.join("\n")
}

fn main() {
    let mut args = std::env::args().skip(1);
    let target = args.next().unwrap_or_default();
    let inputs: u64 = args
        .next()
        .and_then(|a| a.parse().ok())
        .unwrap_or(1_000_000);
    let seed: u64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(1);
    let mut rng = fastrand::Rng::with_seed(seed);
    let started = std::time::Instant::now();
    let mut accepted = 0u64;
    match target.as_str() {
        "decode" => {
            let base = samples();
            for t in 0..inputs {
                let bytes = if t % 4 == 0 {
                    (0..rng.usize(0..64)).map(|_| rng.u8(..)).collect()
                } else {
                    let pick = rng.usize(..base.len());
                    mutate(&mut rng, &base[pick])
                };
                accepted += decode_all(&bytes) as u64;
            }
        }
        "map" => {
            // The scenario maps, from the working directory (the repository's root) or
            // $CLAIMNAV_SCENARIOS: fuzzing an empty text would test nothing.
            let dir = std::env::var("CLAIMNAV_SCENARIOS").unwrap_or_else(|_| "scenarios".into());
            let mut bases: Vec<String> = Vec::new();
            for s in ["s1", "s2", "s3", "s4"] {
                let path = format!("{dir}/{s}.toml");
                match std::fs::read_to_string(&path) {
                    Ok(text) => bases.push(text),
                    Err(e) => {
                        eprintln!(
                            "fuzz map: cannot read {path}: {e} (run from the repository's root)"
                        );
                        std::process::exit(2);
                    }
                }
            }
            for _ in 0..inputs {
                let pick = rng.usize(..bases.len());
                let text = mutate_text(&mut rng, &bases[pick]);
                accepted += u64::from(SemanticMap::from_toml_str(&text, "fuzz.toml").is_ok());
            }
        }
        _ => {
            eprintln!("usage: fuzz decode|map INPUTS [SEED]");
            std::process::exit(2);
        }
    }
    println!(
        "fuzz {target}: {inputs} inputs (seed {seed}), {accepted} accepted, no panic, {:.1} s",
        started.elapsed().as_secs_f64()
    );
}
