//! Pictures of runs and counterexamples, drawn over the map (SVG through `claimnav_map::svg`).

use claimnav_coordinator::verify;
use claimnav_map::{SemanticMap, Vec2};

use crate::result::RunResult;

pub use claimnav_record::robot_colour;

/// The caption under the map, in `colour`, and under it, in room made below the map, a legend:
/// what the marks mean, then each robot's number in its colour.
fn caption(
    canvas: &mut claimnav_map::svg::Canvas,
    map: &SemanticMap,
    (text, colour): (&str, &str),
    robots: usize,
    marks: &str,
) {
    let (lo, hi) = map.bounds();
    let cx = 0.5 * (lo.x + hi.x);
    canvas.text(Vec2::new(cx, lo.y - 0.2), text, 12.0, colour);
    canvas.grow_bottom(0.6);
    canvas.text(Vec2::new(cx, lo.y - 0.48), marks, 11.0, "#333");
    let step_m = 0.28;
    let first = cx - 0.5 * step_m * robots.saturating_sub(1) as f64;
    for i in 0..robots {
        canvas.text(
            Vec2::new(first + step_m * i as f64, lo.y - 0.74),
            &i.to_string(),
            13.0,
            robot_colour(i),
        );
    }
}

/// The map with a counterexample drawn on it: routes as lines, the areas each robot holds at the
/// failure filled in its colour, its position as a numbered disc, goals as rings.
pub fn counterexample_svg(map: &SemanticMap, c: &verify::Counterexample) -> String {
    use claimnav_map::svg::{Canvas, draw_map};
    let mut canvas = Canvas::for_map(map);
    draw_map(&mut canvas, map);
    let holdings = c.trace.last().map_or(&c.initial_holdings, |s| &s.holdings);
    let centre = |name: &str| map.area_by_name(name).map(|a| map.area(a).centroid);
    for (i, route) in c.routes.iter().enumerate() {
        let colour = robot_colour(i);
        for name in holdings.get(i).into_iter().flatten() {
            if let Some(a) = map.area_by_name(name) {
                canvas.polygon(
                    &map.area(a).polygon,
                    colour,
                    colour,
                    2.0,
                    r#"fill-opacity="0.3""#,
                );
            }
        }
        let pts: Vec<Vec2> = route.iter().filter_map(|n| centre(n)).collect();
        canvas.polyline(&pts, colour, 2.0, r#"stroke-dasharray="6 4""#);
        if let Some(g) = route.last().and_then(|n| centre(n)) {
            canvas.circle(g, 0.14, "none", colour);
        }
        if let Some(p) = holdings
            .get(i)
            .and_then(|h| h.first())
            .and_then(|n| centre(n))
        {
            canvas.circle(p, 0.15, colour, "#000");
            canvas.text(p, &i.to_string(), 11.0, "#fff");
        }
    }
    let text = format!(
        "{:?} after {} crossings: {}",
        c.kind,
        c.trace.len(),
        c.detail
    );
    caption(
        &mut canvas,
        map,
        (&text, "#b00"),
        c.routes.len(),
        "disc: where a robot stands · ring: its goal · fill: what it holds · the robots, in their colours:",
    );
    canvas.finish()
}

/// The map with every robot's trajectory.
pub fn trajectories_svg(map: &SemanticMap, r: &RunResult) -> String {
    use claimnav_map::svg::{Canvas, draw_map};
    let mut canvas = Canvas::for_map(map);
    draw_map(&mut canvas, map);
    for (i, traj) in r.trajectories.iter().enumerate() {
        let colour = robot_colour(i);
        // Thin the polyline: one point in five is plenty at 50 Hz.
        let pts: Vec<Vec2> = traj.iter().step_by(5).chain(traj.last()).copied().collect();
        canvas.polyline(&pts, colour, 2.5, "");
        if let Some(s) = traj.first() {
            let d = 0.1;
            canvas.polygon(
                &[
                    Vec2::new(s.x - d, s.y - d),
                    Vec2::new(s.x + d, s.y - d),
                    Vec2::new(s.x + d, s.y + d),
                    Vec2::new(s.x - d, s.y + d),
                ],
                colour,
                "#000",
                1.0,
                "",
            );
            canvas.text(*s, &i.to_string(), 10.0, "#fff");
        }
        if let Some(g) = r.goals.get(i).and_then(|n| map.area_by_name(n)) {
            canvas.circle(map.area(g).centroid, 0.16, "none", colour);
        }
    }
    for c in &r.contact_points {
        canvas.polyline(
            &[
                Vec2::new(c.x - 0.12, c.y - 0.12),
                Vec2::new(c.x + 0.12, c.y + 0.12),
            ],
            "#d00",
            3.0,
            "",
        );
        canvas.polyline(
            &[
                Vec2::new(c.x - 0.12, c.y + 0.12),
                Vec2::new(c.x + 0.12, c.y - 0.12),
            ],
            "#d00",
            3.0,
            "",
        );
    }
    let text = format!(
        "{}, {} robots, seed {}: {}/{} at goal, {} collisions",
        r.method.name(),
        r.robots,
        r.seed,
        r.robots_done,
        r.robots,
        r.collisions
    );
    caption(
        &mut canvas,
        map,
        (&text, "#333"),
        r.trajectories.len(),
        "square: start · ring: goal · red cross: collision · the robots, in their colours:",
    );
    canvas.finish()
}
