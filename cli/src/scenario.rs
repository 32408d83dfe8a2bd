//! Where `--scenario NAME` and `--map FILE` find their map.
//!
//! A scenario is looked up in `$CLAIMNAV_SCENARIOS`, then `./scenarios`, then among the
//! scenarios built into the binary (the files of `scenarios/` at build time), so that
//! `claimnav run --scenario s1` works from any directory and in a container with nothing but
//! the binary.

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use claimnav_map::SemanticMap;

use crate::args::MapSource;

/// The scenario maps built into the binary: (name, TOML text).
const BUILT_IN: [(&str, &str); 5] = [
    ("s1", include_str!("../../scenarios/s1.toml")),
    ("s2", include_str!("../../scenarios/s2.toml")),
    ("s3", include_str!("../../scenarios/s3.toml")),
    ("s4", include_str!("../../scenarios/s4.toml")),
    ("xl", include_str!("../../scenarios/xl.toml")),
];

/// A map and where it came from.
#[derive(Debug)]
pub struct Resolved {
    /// What reports name it by: the file's path, or `scenarios/NAME.toml (built in)`.
    pub label: String,
    /// The scenario's name or the file's stem (the benchmark's row name).
    pub name: String,
    /// How a child process is told to load the same map (`--scenario NAME` or `--map FILE`).
    pub args: Vec<String>,
    pub text: String,
    pub map: SemanticMap,
    /// A paper scenario's robot count (s1..s4: 3, 6, 9, 12).
    pub default_robots: Option<usize>,
}

/// The robot count of a paper scenario (s1..s4: 3, 6, 9, 12).
pub fn scenario_robots(name: &str) -> Option<usize> {
    match name {
        "s1" => Some(3),
        "s2" => Some(6),
        "s3" => Some(9),
        "s4" => Some(12),
        _ => None,
    }
}

/// The names of the built-in scenarios.
pub fn built_in_names() -> Vec<&'static str> {
    BUILT_IN.iter().map(|(n, _)| *n).collect()
}

fn read(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|source| {
        claimnav_map::MapError::Read {
            path: path.display().to_string(),
            source,
        }
        .into()
    })
}

/// Loads a scenario by name.
pub fn scenario(name: &str) -> Result<Resolved> {
    let stem = name.strip_suffix(".toml").unwrap_or(name);
    let file = format!("{stem}.toml");
    let mut dirs: Vec<PathBuf> = Vec::new();
    if let Some(d) = std::env::var_os("CLAIMNAV_SCENARIOS") {
        dirs.push(d.into());
    }
    dirs.push("scenarios".into());
    let found = dirs.iter().map(|d| d.join(&file)).find(|p| p.is_file());
    let (label, text) = match (found, BUILT_IN.iter().find(|(n, _)| *n == stem)) {
        (Some(p), _) => (p.display().to_string(), read(&p)?),
        (None, Some((_, text))) => (format!("scenarios/{file} (built in)"), (*text).to_owned()),
        (None, None) => bail!(
            "scenario \"{name}\" not found (looked for {file} in {}, and among the built-in scenarios {})",
            dirs.iter()
                .map(|d| d.display().to_string())
                .collect::<Vec<_>>()
                .join(", "),
            built_in_names().join(", ")
        ),
    };
    let map = SemanticMap::from_toml_str(&text, &label)?;
    Ok(Resolved {
        label,
        name: stem.to_owned(),
        args: vec!["--scenario".into(), stem.to_owned()],
        text,
        map,
        default_robots: scenario_robots(stem),
    })
}

/// Loads a map file.
pub fn file(path: &Path) -> Result<Resolved> {
    let text = read(path)?;
    let label = path.display().to_string();
    let map = SemanticMap::from_toml_str(&text, &label)?;
    Ok(Resolved {
        name: path
            .file_stem()
            .map_or_else(String::new, |s| s.to_string_lossy().into_owned()),
        args: vec!["--map".into(), label.clone()],
        label,
        text,
        map,
        default_robots: None,
    })
}

/// Loads the map `--scenario` or `--map` names.
pub fn resolve(src: &MapSource) -> Result<Resolved> {
    match (&src.scenario, &src.map) {
        (Some(s), _) => scenario(s),
        (None, Some(m)) => file(m),
        (None, None) => bail!("give --scenario or --map"),
    }
}
