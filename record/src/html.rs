//! The self-contained HTML replay of a [`Recording`]: one file, no network (its Content Security
//! Policy forbids every fetch; the script and the data are inline), opened from disk in any
//! browser. The map, robots moving over sim time (play, pause, speed, scrub bar), each area in
//! its holder's colour, trails, plans, a per-robot timeline of moving / waiting / done, hover or
//! click for a robot's task and holdings, the event log and a legend of every mark.
//!
//! For tests and measurements the page keeps `#probe` (hidden) up to date with its coordinate
//! transform, each robot's marker in page pixels, the shown time and any script error; the URL
//! fragment `#t=12.5` (or `#t=end`) opens it paused at a time, `#bench` times its drawing.

use claimnav_map::{AreaKind, BoundaryShape, SemanticMap};
use serde_json::{Value, json};

use crate::{Recording, State};

const PAGE: &str = include_str!("replay.html");

fn r3(x: f64) -> Value {
    if x.is_finite() {
        json!((x * 1000.0).round() / 1000.0)
    } else {
        Value::Null
    }
}

fn r2(x: f64) -> Value {
    if x.is_finite() {
        json!((x * 100.0).round() / 100.0)
    } else {
        Value::Null
    }
}

/// The page's data: the map's geometry and, per robot, dense per-step arrays (a robot not heard
/// at a step keeps its previous values; before it is first heard, its start pose).
fn data(map: &SemanticMap, rec: &Recording) -> Value {
    let (lo, hi) = map.bounds();
    let flat = |pts: &[claimnav_map::Vec2]| -> Vec<Value> {
        pts.iter().flat_map(|p| [r3(p.x), r3(p.y)]).collect()
    };
    let areas: Vec<Value> = map
        .areas
        .iter()
        .map(|a| {
            let kind = match a.kind() {
                AreaKind::Station => "station",
                AreaKind::NoWait => "nowait",
                AreaKind::SingleRobot => "single",
                AreaKind::Plain => "plain",
            };
            json!({
                "n": a.name,
                "p": flat(&a.polygon),
                "c": [r3(a.centroid.x), r3(a.centroid.y)],
                "kind": kind,
                "sub": a.parent.is_some(),
                "sup": !a.children.is_empty(),
                "ow": a.one_way.map(|d| [r3(d.x), r3(d.y)]),
            })
        })
        .collect();
    let interfaces: Vec<Value> = map
        .interfaces
        .iter()
        .map(|i| json!(flat(&i.segment)))
        .collect();
    let walls: Vec<Value> = map
        .boundaries
        .iter()
        .map(|b| match &b.shape {
            BoundaryShape::Segment(s) => json!({"p": flat(s), "closed": false, "v": b.is_virtual}),
            BoundaryShape::Polygon(p) => json!({"p": flat(p), "closed": true, "v": b.is_virtual}),
        })
        .collect();
    let n = rec.robots.len();
    let mut pose: Vec<Vec<Value>> = vec![Vec::new(); n];
    let mut state: Vec<Vec<i64>> = vec![Vec::new(); n];
    let mut waited: Vec<Vec<i64>> = vec![Vec::new(); n];
    let mut held: Vec<Vec<i64>> = vec![Vec::new(); n];
    let mut plan: Vec<Vec<Vec<Value>>> = vec![Vec::new(); n];
    let mut speed: Vec<Vec<Value>> = vec![Vec::new(); n];
    let mut last: Vec<Option<&crate::RobotStep>> = vec![None; n];
    for s in &rec.steps {
        for i in 0..n {
            if let Some(Some(r)) = s.robots.get(i) {
                last[i] = Some(r);
            }
            let info = &rec.robots[i];
            match last[i] {
                Some(r) => {
                    pose[i].extend(r.pose.iter().map(|&x| r3(x)));
                    let (code, area) = match r.state {
                        State::Moving => (0, -1),
                        State::Waiting { area } => (1, i64::from(area)),
                        State::Done => (2, -1),
                        State::Gone => (3, -1),
                    };
                    state[i].push(code);
                    waited[i].push(area);
                    match r.held {
                        Some((k, h)) => held[i].extend([i64::from(k), i64::from(h)]),
                        None => held[i].extend([-1, -1]),
                    }
                    plan[i].push(r.plan.iter().flat_map(|p| [r2(p[0]), r2(p[1])]).collect());
                    speed[i].push(r2(r.v_mps));
                }
                None => {
                    pose[i].extend(info.start.iter().map(|&x| r3(x)));
                    state[i].push(-1);
                    waited[i].push(-1);
                    held[i].extend([-1, -1]);
                    plan[i].push(Vec::new());
                    speed[i].push(json!(0.0));
                }
            }
        }
    }
    let robots: Vec<Value> = rec
        .robots
        .iter()
        .map(|r| {
            json!({
                "id": r.id,
                "c": r.colour,
                "start": r.start.iter().map(|&x| r3(x)).collect::<Vec<_>>(),
                "goal": r.goal.iter().map(|&x| r3(x)).collect::<Vec<_>>(),
                "from": r.start_area,
                "to": r.goal_area,
                "route": r.route,
            })
        })
        .collect();
    let events: Vec<Value> = rec
        .events
        .iter()
        .map(|e| {
            json!([
                r3(e.t_s),
                e.robot.map_or(-1, i64::from),
                serde_json::to_value(e.kind).unwrap_or(Value::Null),
                e.text
            ])
        })
        .collect();
    json!({
        "meta": rec.meta,
        "radius": claimnav_map::robot::RADIUS_M,
        "bounds": [r3(lo.x), r3(lo.y), r3(hi.x), r3(hi.y)],
        "areas": areas,
        "interfaces": interfaces,
        "walls": walls,
        "robots": robots,
        "t": rec.steps.iter().map(|s| r3(s.t_s)).collect::<Vec<_>>(),
        "pose": pose,
        "state": state,
        "waited": waited,
        "held": held,
        "plan": plan,
        "speed": speed,
        "events": events,
    })
}

/// The replay page of `rec` on `map`.
pub fn render(map: &SemanticMap, rec: &Recording) -> String {
    // Inside a <script> element only "</" could end it early; "<\/" is the same JSON string.
    let json = data(map, rec).to_string().replace("</", "<\\/");
    let title = format!(
        "claimnav replay — {} — {} robots, {}, seed {}",
        rec.meta.map,
        rec.robots.len(),
        rec.meta.method,
        rec.meta.seed
    );
    let title = title
        .replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;");
    let (head, tail) = PAGE.split_once("@DATA@").unwrap_or((PAGE, ""));
    format!("{}{json}{tail}", head.replace("@TITLE@", &title))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use crate::{Meta, RobotStep, Step};

    /// The data are inline and cannot end their script early; the page fetches nothing.
    #[test]
    fn the_page_is_self_contained() {
        let map = SemanticMap::from_toml_str(crate::tests::CORRIDOR_MAP, "c.toml").unwrap();
        let meta = Meta {
            map: "</script><b>".into(),
            ..crate::tests::meta()
        };
        let mut rec = Recording::new(meta, vec![crate::tests::robot()]);
        rec.push(
            &map,
            Step {
                step: 0,
                t_s: 0.0,
                robots: vec![Some(RobotStep {
                    pose: [1.0, 0.5, 0.0],
                    v_mps: 0.0,
                    cmd: None,
                    plan: vec![[1.1, 0.5]],
                    held: Some((0, 1)),
                    state: State::Moving,
                })],
            },
        );
        let page = render(&map, &rec);
        assert_eq!(
            page.matches("</script>").count(),
            2,
            "only the page's own two"
        );
        assert!(page.contains("default-src 'none'"));
        for remote in ["http://", "https://", "src=\"//", "@import"] {
            assert!(!page.contains(remote), "the page names {remote}");
        }
        let start = page.find("id=\"data\"").unwrap();
        let body = &page[page[start..].find('>').unwrap() + start + 1..];
        let json = &body[..body.find("</script>").unwrap()];
        let v: Value = serde_json::from_str(json).unwrap();
        assert_eq!(v["meta"]["map"], "</script><b>");
        assert_eq!(v["held"][0], json!([0, 1]));
    }
}
