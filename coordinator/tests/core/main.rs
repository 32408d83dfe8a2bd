//! Integration tests of the discrete core: exhaustive verification on the small maps, random
//! verification on the scenarios, regressions where Algorithm 1 as printed fails, and property
//! tests over random grid maps.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test/bench code: a failed setup should panic

mod exhaustive;
mod lifelong;
mod properties;
mod regressions;

use std::path::PathBuf;

use claimnav_map::SemanticMap;

pub fn repo_file(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(rel)
}

pub fn load(rel: &str) -> SemanticMap {
    SemanticMap::load(repo_file(rel)).unwrap_or_else(|e| panic!("{e}"))
}
