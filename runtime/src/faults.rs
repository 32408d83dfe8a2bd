//! Deterministic fault injection on the sending side of every process: drop, duplicate, delay
//! and reorder a given fraction of messages, everywhere or on some key classes only. Seeded, so
//! a run with the same seeds makes the same decisions (message *timing* still varies).
//!
//! Syntax (`claimnav run --faults …`): comma-separated items
//! `drop=P`, `dup=P`, `delay=P:MSms`, `reorder=P`, `keys=CLASS+CLASS…`, `seed=N`, where `P` is a
//! fraction in [0, 1] and a class is one of `pose`, `cmd`, `progress`, `grant`, `report`,
//! `hello`, `finished`. `reorder` holds a message back 20 ms so later ones overtake it.
//! Example: `drop=0.2,dup=0.05,delay=0.1:50ms,reorder=0.1,keys=grant+progress`.

use std::time::Duration;

/// What to inject.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultSpec {
    pub drop: f64,
    pub dup: f64,
    pub delay: f64,
    pub delay_by: Duration,
    pub reorder: f64,
    /// Key classes affected; empty means every key.
    pub keys: Vec<String>,
    pub seed: u64,
}

impl Default for FaultSpec {
    fn default() -> Self {
        Self {
            drop: 0.0,
            dup: 0.0,
            delay: 0.0,
            delay_by: Duration::from_millis(50),
            reorder: 0.0,
            keys: Vec::new(),
            seed: 1,
        }
    }
}

/// A fault specification that does not parse, naming the item.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("--faults item {item:?}: {why}")]
pub struct BadFaults {
    pub item: String,
    pub why: &'static str,
}

const CLASSES: [&str; 7] = [
    "pose", "cmd", "progress", "grant", "report", "hello", "finished",
];

impl std::str::FromStr for FaultSpec {
    type Err = BadFaults;

    fn from_str(s: &str) -> Result<Self, BadFaults> {
        let mut f = Self::default();
        for item in s.split(',').map(str::trim).filter(|i| !i.is_empty()) {
            let bad = |why| BadFaults {
                item: item.to_owned(),
                why,
            };
            let (k, v) = item
                .split_once('=')
                .ok_or_else(|| bad("expected NAME=VALUE"))?;
            let frac = |v: &str| -> Result<f64, BadFaults> {
                let p: f64 = v.parse().map_err(|_| bad("not a number"))?;
                if (0.0..=1.0).contains(&p) {
                    Ok(p)
                } else {
                    Err(bad("a fraction must be in [0, 1]"))
                }
            };
            match k {
                "drop" => f.drop = frac(v)?,
                "dup" => f.dup = frac(v)?,
                "reorder" => f.reorder = frac(v)?,
                "delay" => {
                    let (p, ms) = v
                        .split_once(':')
                        .ok_or_else(|| bad("expected delay=P:MSms"))?;
                    f.delay = frac(p)?;
                    let ms: u64 = ms
                        .trim_end_matches("ms")
                        .parse()
                        .map_err(|_| bad("the delay is whole milliseconds, e.g. 50ms"))?;
                    f.delay_by = Duration::from_millis(ms);
                }
                "keys" => {
                    f.keys = v.split('+').map(str::to_owned).collect();
                    if f.keys.iter().any(|c| !CLASSES.contains(&c.as_str())) {
                        return Err(bad(
                            "classes: pose, cmd, progress, grant, report, hello, finished",
                        ));
                    }
                }
                "seed" => f.seed = v.parse().map_err(|_| bad("not a whole number"))?,
                _ => return Err(bad("unknown fault (drop, dup, delay, reorder, keys, seed)")),
            }
        }
        Ok(f)
    }
}

impl std::fmt::Display for FaultSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "drop={},dup={},delay={}:{}ms,reorder={},seed={}",
            self.drop,
            self.dup,
            self.delay,
            self.delay_by.as_millis(),
            self.reorder,
            self.seed
        )?;
        if !self.keys.is_empty() {
            write!(f, ",keys={}", self.keys.join("+"))?;
        }
        Ok(())
    }
}

/// What to do with one message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Decision {
    pub drop: bool,
    pub copies: usize,
    pub hold: Option<Duration>,
}

/// The seeded decisions of one process.
#[derive(Debug)]
pub struct Injector {
    spec: FaultSpec,
    rng: fastrand::Rng,
    pub dropped: u64,
    pub duplicated: u64,
    pub delayed: u64,
}

impl Injector {
    pub fn new(spec: FaultSpec) -> Self {
        Self {
            rng: fastrand::Rng::with_seed(spec.seed),
            spec,
            dropped: 0,
            duplicated: 0,
            delayed: 0,
        }
    }

    /// The decision for a message on `key` (its last chunk is its class).
    pub fn decide(&mut self, key: &str) -> Decision {
        let pass = Decision {
            drop: false,
            copies: 1,
            hold: None,
        };
        let class = key.rsplit('/').next().unwrap_or("");
        let class = if key.contains("/hello/") {
            "hello"
        } else {
            class
        };
        if !self.spec.keys.is_empty() && !self.spec.keys.iter().any(|c| c == class) {
            return pass;
        }
        // Always draw the same number of values, so one decision does not shift the others.
        let (d, u, l, r) = (
            self.rng.f64(),
            self.rng.f64(),
            self.rng.f64(),
            self.rng.f64(),
        );
        if d < self.spec.drop {
            self.dropped += 1;
            return Decision { drop: true, ..pass };
        }
        let copies = if u < self.spec.dup {
            self.duplicated += 1;
            2
        } else {
            1
        };
        let hold = if l < self.spec.delay {
            Some(self.spec.delay_by)
        } else if r < self.spec.reorder {
            Some(Duration::from_millis(20))
        } else {
            None
        };
        if hold.is_some() {
            self.delayed += 1;
        }
        Decision {
            drop: false,
            copies,
            hold,
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn parses_the_documented_syntax_and_names_bad_items() {
        let f: FaultSpec =
            "drop=0.2,dup=0.05,delay=0.1:50ms,reorder=0.1,keys=grant+progress,seed=9"
                .parse()
                .unwrap();
        assert_eq!(
            (f.drop, f.dup, f.delay, f.reorder, f.seed),
            (0.2, 0.05, 0.1, 0.1, 9)
        );
        assert_eq!(f.delay_by, Duration::from_millis(50));
        assert_eq!(f.to_string().parse::<FaultSpec>().unwrap(), f);
        for (bad, names) in [
            ("drop=2", "drop=2"),
            ("drop", "drop"),
            ("jam=0.1", "jam=0.1"),
            ("keys=pose+nope", "keys=pose+nope"),
            ("delay=0.1", "delay=0.1"),
        ] {
            let e = bad.parse::<FaultSpec>().unwrap_err();
            assert!(e.to_string().contains(names), "{e}");
        }
    }

    #[test]
    fn drops_about_the_given_fraction_reproducibly_and_only_on_its_keys() {
        let spec: FaultSpec = "drop=0.2,keys=grant,seed=3".parse().unwrap();
        let run = || {
            let mut inj = Injector::new(spec.clone());
            (0..10_000)
                .map(|_| inj.decide("claimnav/f/robot/1/grant").drop)
                .collect::<Vec<_>>()
        };
        let a = run();
        assert_eq!(a, run(), "same seed, same decisions");
        let dropped = a.iter().filter(|d| **d).count();
        assert!((1800..2200).contains(&dropped), "{dropped}");
        let mut inj = Injector::new(spec);
        assert!((0..1000).all(|_| !inj.decide("claimnav/f/robot/1/pose").drop));
    }
}
