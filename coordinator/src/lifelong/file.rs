//! The task file (`--tasks FILE`, docs/tasks.md): TOML, one `[[task]]` table per task.
//!
//! ```toml
//! starts = ["W3", "E3"]  # where the robots start (optional: one per robot)
//!
//! [[task]]
//! at_s = 0.0            # when it is submitted, s of sim time (default 0)
//! stations = ["N1", "S3"]
//! dwell_s = 5.0         # at each station (default 0)
//! robot = 2             # only this robot (default: any)
//! priority = 1          # higher first (default 0)
//! earliest_s = 10.0     # not assigned before (default: at_s)
//! patrol = false        # repeat the stations as a loop until the run ends
//! ```
//!
//! Every problem is reported with the line of the task (or of the station) it is in, all at
//! once, as the map loader does.

use claimnav_map::SemanticMap;
use serde::Deserialize;
use toml::Spanned;

use super::TaskSpec;

/// One task of the file and when to submit it.
#[derive(Debug, Clone, PartialEq)]
pub struct FileTask {
    pub at_s: f64,
    pub spec: TaskSpec,
    /// The line its `[[task]]` header is on.
    pub line: usize,
}

/// A problem in a task file, with its line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    pub line: Option<usize>,
    pub message: String,
}

/// Why a task file was refused: every problem found, each with its line.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{}", render(.path, .problems))]
pub struct TaskFileError {
    pub path: String,
    pub problems: Vec<Problem>,
}

fn render(path: &str, problems: &[Problem]) -> String {
    problems
        .iter()
        .map(|p| match p.line {
            Some(l) => format!("{path}:{l}: {}", p.message),
            None => format!("{path}: {}", p.message),
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    starts: Option<Spanned<Vec<Spanned<String>>>>,
    #[serde(default)]
    task: Vec<Spanned<RawTask>>,
}

/// A task file: where the robots start (if it says) and its tasks.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskFile {
    pub starts: Option<Vec<claimnav_map::AreaId>>,
    pub tasks: Vec<FileTask>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTask {
    #[serde(default)]
    at_s: f64,
    stations: Vec<Spanned<String>>,
    #[serde(default)]
    dwell_s: f64,
    robot: Option<i64>,
    #[serde(default)]
    priority: i32,
    earliest_s: Option<f64>,
    #[serde(default)]
    patrol: bool,
}

fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

/// Reads a task file's text against `map` for a fleet of `robots`. `path` only names the file
/// in errors.
pub fn parse(
    text: &str,
    path: &str,
    map: &SemanticMap,
    robots: usize,
) -> Result<TaskFile, TaskFileError> {
    let fail = |problems| TaskFileError {
        path: path.to_owned(),
        problems,
    };
    let raw: RawFile = toml::from_str(text).map_err(|e| {
        fail(vec![Problem {
            line: e.span().map(|s| line_of(text, s.start)),
            message: e.message().to_owned(),
        }])
    })?;
    let mut problems = Vec::new();
    let mut out = Vec::new();
    let starts = raw.starts.as_ref().map(|list| {
        if list.get_ref().len() != robots {
            problems.push(Problem {
                line: Some(line_of(text, list.span().start)),
                message: format!(
                    "starts names {} areas for a fleet of {robots} robots",
                    list.get_ref().len()
                ),
            });
        }
        list.get_ref()
            .iter()
            .filter_map(|s| match map.area_by_name(s.get_ref()) {
                Some(a) => Some(a),
                None => {
                    problems.push(Problem {
                        line: Some(line_of(text, s.span().start)),
                        message: format!("no area \"{}\" in map \"{}\"", s.get_ref(), map.name),
                    });
                    None
                }
            })
            .collect::<Vec<_>>()
    });
    for t in &raw.task {
        let line = line_of(text, t.span().start);
        let r = t.get_ref();
        let at = |line: usize, message: String| Problem {
            line: Some(line),
            message,
        };
        let mut stations = Vec::new();
        for s in &r.stations {
            match map.area_by_name(s.get_ref()) {
                Some(a) if map.area(a).wait_allowed => stations.push(a),
                Some(_) => problems.push(at(
                    line_of(text, s.span().start),
                    format!(
                        "\"{}\" does not allow waiting: it cannot be a station",
                        s.get_ref()
                    ),
                )),
                None => problems.push(at(
                    line_of(text, s.span().start),
                    format!("no area \"{}\" in map \"{}\"", s.get_ref(), map.name),
                )),
            }
        }
        if r.stations.is_empty() {
            problems.push(at(line, "a task needs at least one station".to_owned()));
        }
        for (name, v) in [("at_s", r.at_s), ("dwell_s", r.dwell_s)]
            .into_iter()
            .chain(r.earliest_s.map(|e| ("earliest_s", e)))
        {
            if !(v.is_finite() && v >= 0.0) {
                problems.push(at(line, format!("{name} = {v}: a time is finite and ≥ 0")));
            }
        }
        let robot = match r.robot {
            None => None,
            Some(x) if x >= 0 && (x as usize) < robots => Some(x as usize),
            Some(x) => {
                problems.push(at(
                    line,
                    format!(
                        "robot {x}: the fleet has robots 0..{}",
                        robots.saturating_sub(1)
                    ),
                ));
                None
            }
        };
        out.push(FileTask {
            at_s: r.at_s,
            spec: TaskSpec {
                stations,
                dwell_s: r.dwell_s,
                robot,
                priority: r.priority,
                earliest_s: r.earliest_s.unwrap_or(r.at_s),
                patrol: r.patrol,
            },
            line,
        });
    }
    // With starts and no task: a fleet fed only through the task API.
    if raw.task.is_empty() && starts.is_none() {
        problems.push(Problem {
            line: None,
            message: "no [[task]] in the file (and no starts: give the starts of a fleet fed only through the task API)".to_owned(),
        });
    }
    if problems.is_empty() {
        Ok(TaskFile { starts, tasks: out })
    } else {
        Err(fail(problems))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s1() -> SemanticMap {
        SemanticMap::load(concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/s1.toml")).unwrap()
    }

    #[test]
    fn a_task_file_reads_with_its_defaults() {
        let map = s1();
        let text = "[[task]]\nstations = [\"W3\", \"E3\"]\ndwell_s = 2\n\n[[task]]\nat_s = 5\nstations = [\"S3\"]\nrobot = 1\npatrol = true\n";
        let f = parse(text, "t.toml", &map, 3).unwrap();
        assert_eq!(f.starts, None);
        let t = f.tasks;
        assert_eq!(t.len(), 2);
        assert_eq!((t[0].line, t[1].line), (1, 5));
        assert_eq!(t[0].spec.stations.len(), 2);
        assert_eq!(t[0].spec.dwell_s, 2.0);
        assert_eq!((t[1].at_s, t[1].spec.earliest_s), (5.0, 5.0));
        assert_eq!(t[1].spec.robot, Some(1));
        assert!(t[1].spec.patrol);
    }

    #[test]
    fn every_bad_task_is_named_by_its_line() {
        let map = s1();
        let text = "[[task]]\nstations = [\"W3\"]\n\n[[task]]\nstations = [\n  \"E3\",\n  \"NOPE\",\n  \"J\",\n]\nrobot = 7\ndwell_s = -1\n";
        let err = parse(text, "t.toml", &map, 3).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("t.toml:7: no area \"NOPE\""), "{msg}");
        assert!(
            msg.contains("t.toml:8: \"J\" does not allow waiting"),
            "{msg}"
        );
        assert!(msg.contains("t.toml:4: robot 7"), "{msg}");
        assert!(msg.contains("t.toml:4: dwell_s = -1"), "{msg}");
        let err = parse("[[task]]\nstation = [\"W3\"]\n", "t.toml", &map, 3).unwrap_err();
        assert!(err.to_string().starts_with("t.toml:"), "{err}");
        let err = parse(
            "starts = [\"W3\", \"X\"]\n[[task]]\nstations = [\"W3\"]\n",
            "t.toml",
            &map,
            3,
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("t.toml:1: starts names 2 areas for a fleet of 3"),
            "{err}"
        );
        assert!(err.contains("t.toml:1: no area \"X\""), "{err}");
        let err = parse("", "t.toml", &map, 3).unwrap_err();
        assert!(err.to_string().contains("no [[task]]"), "{err}");
    }
}
