//! Seeing a run, from its [`Recording`]: the MCAP file of `--record` (Foxglove's well-known
//! schemas, so Foxglove and Rerun read it with nothing of ours), the HTML replay of `--html`
//! (`claimnav_record::html`), and the live view of `--serve` (the Foxglove WebSocket protocol:
//! the Foxglove app connects to a running fleet). The file and the live view log the same
//! channels through [`Channels`]; log times are sim time (0 is the run's start).
//!
//! Topics: `/map` (areas, interfaces, walls and labels as a `foxglove.SceneUpdate`), `/claims`
//! (each held area in its holder's colour, whenever the holdings change), `/robots` (every
//! robot as a disc in its colour), `/events` (`foxglove.Log`: grants, crossings and releases,
//! waits, arrivals, faults, processes gone and back), and per robot `/robot_<id>/pose`
//! (`foxglove.PoseInFrame`), `/robot_<id>/plan` (`foxglove.PosesInFrame`: its MPC's predicted
//! positions), `/robot_<id>/cmd_vel` and `/robot_<id>/state` (JSON with a JSON schema: its
//! commanded velocity; moving / waiting and for which area / at goal / gone, and what it holds).

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use anyhow::{Context as _, Result};
use claimnav_map::{AreaKind, BoundaryShape, SemanticMap, Vec2};
use claimnav_record::{EventKind, Recording, State, robot_rgb};
use foxglove::messages::{
    Color, CylinderPrimitive, LinePrimitive, Log, Point3, Pose, PoseInFrame, PosesInFrame,
    Quaternion, SceneEntity, SceneEntityDeletion, SceneUpdate, TextPrimitive, Timestamp,
    TriangleListPrimitive, Vector3,
};
use foxglove::{Channel, Context, PartialMetadata, RawChannel, Schema};

/// The frame every position is in: the map's.
pub const FRAME: &str = "map";

const CMD_SCHEMA: &str = r#"{"title":"claimnav.CmdVel","type":"object","properties":{"v_mps":{"type":"number","description":"commanded speed, m/s"},"omega_radps":{"type":"number","description":"commanded turn rate, rad/s"}}}"#;
const STATE_SCHEMA: &str = r#"{"title":"claimnav.RobotState","type":"object","properties":{"step":{"type":"integer"},"state":{"type":"string","enum":["moving","waiting","done","gone"]},"waiting_for":{"type":["string","null"],"description":"the area it waits to be granted"},"held":{"type":"array","items":{"type":"string"},"description":"the areas it holds, in route order"},"v_mps":{"type":"number"}}}"#;

fn ns(t_s: f64) -> u64 {
    (t_s.max(0.0) * 1e9).round() as u64
}

fn stamp(t_s: f64) -> Option<Timestamp> {
    let n = ns(t_s);
    Some(Timestamp::new(
        (n / 1_000_000_000) as u32,
        (n % 1_000_000_000) as u32,
    ))
}

fn p3(p: Vec2, z: f64) -> Point3 {
    Point3 { x: p.x, y: p.y, z }
}

fn pose(x: f64, y: f64, heading_rad: f64) -> Pose {
    Pose {
        position: Some(Vector3 { x, y, z: 0.0 }),
        orientation: Some(Quaternion {
            x: 0.0,
            y: 0.0,
            z: (heading_rad / 2.0).sin(),
            w: (heading_rad / 2.0).cos(),
        }),
    }
}

fn colour([r, g, b]: [f64; 3], a: f64) -> Option<Color> {
    Some(Color { r, g, b, a })
}

/// A convex polygon as a triangle fan at height `z`.
fn fan(poly: &[Vec2], z: f64, color: Option<Color>) -> TriangleListPrimitive {
    let mut points = Vec::new();
    for w in 1..poly.len().saturating_sub(1) {
        points.extend([p3(poly[0], z), p3(poly[w], z), p3(poly[w + 1], z)]);
    }
    TriangleListPrimitive {
        points,
        color,
        ..Default::default()
    }
}

fn line(points: &[Vec2], closed: bool, thickness: f64, color: Option<Color>) -> LinePrimitive {
    LinePrimitive {
        r#type: if closed { 1 } else { 0 },
        thickness,
        scale_invariant: false,
        points: points.iter().map(|&p| p3(p, 0.01)).collect(),
        color,
        ..Default::default()
    }
}

/// Every channel of a run, on one context.
pub struct Channels {
    map: Channel<SceneUpdate>,
    claims: Channel<SceneUpdate>,
    robots: Channel<SceneUpdate>,
    events: Channel<Log>,
    pose: Vec<Channel<PoseInFrame>>,
    plan: Vec<Channel<PosesInFrame>>,
    cmd: Vec<Arc<RawChannel>>,
    state: Vec<Arc<RawChannel>>,
    /// The holdings last logged on `/claims`.
    last_claims: Option<BTreeMap<u32, Vec<u32>>>,
    /// Steps and events logged so far.
    steps_logged: usize,
    events_logged: usize,
}

impl std::fmt::Debug for Channels {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Channels")
            .field("robots", &self.pose.len())
            .field("steps_logged", &self.steps_logged)
            .finish_non_exhaustive()
    }
}

impl Channels {
    pub fn new(ctx: &Arc<Context>, robots: usize) -> Result<Self> {
        let raw = |topic: String, name: &str, schema: &'static str| {
            ctx.channel_builder(topic)
                .message_encoding("json")
                .schema(Schema::new(name, "jsonschema", schema.as_bytes()))
                .build_raw()
                .context("a channel of the recording")
        };
        let ids = 0..robots;
        Ok(Self {
            map: ctx.channel_builder("/map").build(),
            claims: ctx.channel_builder("/claims").build(),
            robots: ctx.channel_builder("/robots").build(),
            events: ctx.channel_builder("/events").build(),
            pose: ids
                .clone()
                .map(|i| ctx.channel_builder(format!("/robot_{i}/pose")).build())
                .collect(),
            plan: ids
                .clone()
                .map(|i| ctx.channel_builder(format!("/robot_{i}/plan")).build())
                .collect(),
            cmd: ids
                .clone()
                .map(|i| raw(format!("/robot_{i}/cmd_vel"), "claimnav.CmdVel", CMD_SCHEMA))
                .collect::<Result<_>>()?,
            state: ids
                .map(|i| {
                    raw(
                        format!("/robot_{i}/state"),
                        "claimnav.RobotState",
                        STATE_SCHEMA,
                    )
                })
                .collect::<Result<_>>()?,
            last_claims: None,
            steps_logged: 0,
            events_logged: 0,
        })
    }

    /// The map as a scene: area fills by kind, outlines (sub-areas thinner), interfaces in
    /// blue, walls in black, area names.
    pub fn log_map(&self, map: &SemanticMap, t_s: f64) {
        let mut entities = Vec::new();
        for a in &map.areas {
            // The replay's and the SVG's colours.
            let fill = match a.kind() {
                AreaKind::Station => [0.80, 0.92, 0.77],
                AreaKind::NoWait => [0.96, 0.87, 0.69],
                AreaKind::SingleRobot => [0.95, 0.79, 0.79],
                AreaKind::Plain => [0.90, 0.90, 0.90],
            };
            let z = if a.parent.is_some() { -0.01 } else { -0.02 };
            entities.push(SceneEntity {
                timestamp: stamp(t_s),
                frame_id: FRAME.into(),
                id: format!("area/{}", a.name),
                triangles: vec![fan(&a.polygon, z, colour(fill, 1.0))],
                lines: vec![line(
                    &a.polygon,
                    true,
                    if a.children.is_empty() { 0.02 } else { 0.04 },
                    colour([0.4, 0.4, 0.4], 1.0),
                )],
                texts: vec![TextPrimitive {
                    pose: Some(pose(a.centroid.x, a.centroid.y, 0.0)),
                    billboard: true,
                    font_size: 0.18,
                    scale_invariant: false,
                    color: colour([0.1, 0.1, 0.1], 1.0),
                    text: a.name.clone(),
                }],
                ..Default::default()
            });
        }
        // One-way lanes: an arrow beside the label, in the direction of travel.
        let arrows: Vec<LinePrimitive> = map
            .areas
            .iter()
            .filter_map(|a| {
                let d = a.one_way?;
                let side = Vec2::new(d.y, -d.x).scale(0.15);
                let (from, to) = (
                    a.centroid - d.scale(0.3) + side,
                    a.centroid + d.scale(0.3) + side,
                );
                let back = d.scale(-0.12);
                let wing = Vec2::new(-d.y, d.x).scale(0.07);
                let points = [from, to, to, to + back + wing, to, to + back - wing];
                Some(LinePrimitive {
                    r#type: 2,
                    ..line(&points, false, 0.03, colour([0.33, 0.33, 0.33], 1.0))
                })
            })
            .collect();
        entities.push(SceneEntity {
            timestamp: stamp(t_s),
            frame_id: FRAME.into(),
            id: "one_way".into(),
            lines: arrows,
            ..Default::default()
        });
        let interfaces = map
            .interfaces
            .iter()
            .map(|i| line(&i.segment, false, 0.05, colour([0.12, 0.44, 0.82], 0.9)))
            .collect();
        entities.push(SceneEntity {
            timestamp: stamp(t_s),
            frame_id: FRAME.into(),
            id: "interfaces".into(),
            lines: interfaces,
            ..Default::default()
        });
        let walls = map
            .boundaries
            .iter()
            .map(|b| match &b.shape {
                BoundaryShape::Segment(s) => line(s, false, 0.06, colour([0.07, 0.07, 0.07], 1.0)),
                BoundaryShape::Polygon(p) => line(p, true, 0.06, colour([0.07, 0.07, 0.07], 1.0)),
            })
            .collect();
        entities.push(SceneEntity {
            timestamp: stamp(t_s),
            frame_id: FRAME.into(),
            id: "walls".into(),
            lines: walls,
            ..Default::default()
        });
        self.map.log_with_time(
            &SceneUpdate {
                deletions: vec![],
                entities,
            },
            ns(t_s),
        );
    }

    /// Logs every step and event of `rec` not logged yet.
    pub fn log_new(&mut self, map: &SemanticMap, rec: &Recording) {
        while self.steps_logged < rec.steps.len() {
            let t_s = rec.steps[self.steps_logged].t_s;
            // The events up to this step's time, before it.
            while let Some(e) = rec.events.get(self.events_logged).filter(|e| e.t_s <= t_s) {
                self.log_event(e);
                self.events_logged += 1;
            }
            self.log_step(map, rec, self.steps_logged);
            self.steps_logged += 1;
        }
        while let Some(e) = rec.events.get(self.events_logged) {
            self.log_event(e);
            self.events_logged += 1;
        }
    }

    fn log_event(&self, e: &claimnav_record::Event) {
        let level = match e.kind {
            EventKind::Fault | EventKind::Gone => 3,
            _ => 2,
        };
        self.events.log_with_time(
            &Log {
                timestamp: stamp(e.t_s),
                level,
                message: e.text.clone(),
                name: e
                    .robot
                    .map_or_else(|| "fleet".to_owned(), |r| format!("robot_{r}")),
                file: String::new(),
                line: 0,
            },
            ns(e.t_s),
        );
    }

    fn log_step(&mut self, map: &SemanticMap, rec: &Recording, k: usize) {
        let step = &rec.steps[k];
        let (t, at) = (ns(step.t_s), stamp(step.t_s));
        let mut discs = Vec::new();
        for (i, r) in step.robots.iter().enumerate() {
            let Some(r) = r else { continue };
            let [x, y, th] = r.pose;
            self.pose[i].log_with_time(
                &PoseInFrame {
                    timestamp: at,
                    frame_id: FRAME.into(),
                    pose: Some(pose(x, y, th)),
                },
                t,
            );
            if !r.plan.is_empty() {
                // Each predicted position, heading along the plan.
                let mut poses = Vec::with_capacity(r.plan.len());
                let mut prev = [x, y];
                for p in &r.plan {
                    let heading = (p[1] - prev[1]).atan2(p[0] - prev[0]);
                    poses.push(pose(p[0], p[1], heading));
                    prev = *p;
                }
                self.plan[i].log_with_time(
                    &PosesInFrame {
                        timestamp: at,
                        frame_id: FRAME.into(),
                        poses,
                    },
                    t,
                );
            }
            if let Some([v, w]) = r.cmd {
                let json = serde_json::json!({"v_mps": v, "omega_radps": w});
                self.cmd[i].log_with_meta(
                    json.to_string().as_bytes(),
                    PartialMetadata::with_log_time(t),
                );
            }
            let (state, waiting_for) = match r.state {
                State::Moving => ("moving", None),
                State::Waiting { area } => (
                    "waiting",
                    map.areas.get(area as usize).map(|a| a.name.clone()),
                ),
                State::Done => ("done", None),
                State::Gone => ("gone", None),
            };
            let held: Vec<&str> = rec
                .held_areas(i, r.held)
                .iter()
                .filter_map(|&a| map.areas.get(a as usize).map(|a| a.name.as_str()))
                .collect();
            let json = serde_json::json!({
                "step": step.step, "state": state, "waiting_for": waiting_for,
                "held": held, "v_mps": r.v_mps,
            });
            self.state[i].log_with_meta(
                json.to_string().as_bytes(),
                PartialMetadata::with_log_time(t),
            );
            discs.push(CylinderPrimitive {
                pose: Some(pose(x, y, th)),
                size: Some(Vector3 {
                    x: 2.0 * claimnav_map::robot::RADIUS_M,
                    y: 2.0 * claimnav_map::robot::RADIUS_M,
                    z: 0.2,
                }),
                bottom_scale: 1.0,
                top_scale: 1.0,
                color: colour(robot_rgb(i), 1.0),
            });
        }
        let labels = step
            .robots
            .iter()
            .enumerate()
            .filter_map(|(i, r)| {
                let r = r.as_ref()?;
                Some(TextPrimitive {
                    pose: Some(pose(r.pose[0] + 0.2, r.pose[1] + 0.2, 0.0)),
                    billboard: true,
                    font_size: 0.2,
                    scale_invariant: false,
                    color: colour([0.0, 0.0, 0.0], 1.0),
                    text: rec.robots[i].id.to_string(),
                })
            })
            .collect();
        self.robots.log_with_time(
            &SceneUpdate {
                deletions: vec![],
                entities: vec![SceneEntity {
                    timestamp: at,
                    frame_id: FRAME.into(),
                    id: "robots".into(),
                    cylinders: discs,
                    texts: labels,
                    ..Default::default()
                }],
            },
            t,
        );
        let holders = rec.holders(step);
        if self.last_claims.as_ref() != Some(&holders) {
            let entities = holders
                .iter()
                .filter_map(|(&a, who)| {
                    let area = map.areas.get(a as usize)?;
                    let first = *who.first()? as usize;
                    let mut lines = Vec::new();
                    // A second holder (one following the other) outlines the area.
                    if let Some(&second) = who.get(1) {
                        let c = colour(robot_rgb(second as usize), 0.9);
                        lines.push(line(&area.polygon, true, 0.08, c));
                    }
                    Some(SceneEntity {
                        timestamp: at,
                        frame_id: FRAME.into(),
                        id: format!("held/{}", area.name),
                        triangles: vec![fan(&area.polygon, 0.0, colour(robot_rgb(first), 0.4))],
                        lines,
                        ..Default::default()
                    })
                })
                .collect();
            self.claims.log_with_time(
                &SceneUpdate {
                    deletions: vec![SceneEntityDeletion {
                        timestamp: at,
                        r#type: 1,
                        id: String::new(),
                    }],
                    entities,
                },
                t,
            );
            self.last_claims = Some(holders);
        }
    }
}

/// The run's settings, for the file's metadata record.
fn metadata(rec: &Recording) -> BTreeMap<String, String> {
    let m = &rec.meta;
    let mut out = m.params.clone();
    out.insert("map".into(), m.map.clone());
    out.insert("map_source".into(), m.map_source.clone());
    out.insert("seed".into(), m.seed.to_string());
    out.insert("method".into(), m.method.clone());
    out.insert("revision".into(), m.revision.clone());
    out.insert("source".into(), m.source.clone());
    out.insert("dt_control_s".into(), m.dt_control_s.to_string());
    out.insert("log_time".into(), "sim time, 0 = the run's start".into());
    out
}

/// Writes `rec` to an indexed, chunked MCAP file at `path`.
pub fn write_mcap(path: &Path, map: &SemanticMap, rec: &Recording) -> Result<()> {
    let ctx = Context::new();
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let writer = ctx
        .mcap_writer()
        .create(std::io::BufWriter::new(file))
        .with_context(|| format!("writing {}", path.display()))?;
    writer
        .write_metadata("claimnav", metadata(rec))
        .context("the recording's metadata")?;
    let mut channels = Channels::new(&ctx, rec.robots.len())?;
    channels.log_map(map, 0.0);
    channels.log_new(map, rec);
    writer
        .close()
        .with_context(|| format!("finishing {}", path.display()))?;
    Ok(())
}

/// The live view: a Foxglove WebSocket server that logs each step as the recorder adds it.
pub struct Live {
    ctx: Arc<Context>,
    _server: foxglove::WebSocketServerHandle,
    /// Made at the first step (the run's robots are known then).
    channels: Option<Channels>,
    /// The step from which the map is logged again, for viewers that connect late.
    map_next: usize,
}

impl std::fmt::Debug for Live {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Live").finish_non_exhaustive()
    }
}

impl Live {
    /// Serves on `addr` (`HOST:PORT`; port 0: any free one); returns the port.
    pub fn start(addr: &str) -> Result<(Self, u16)> {
        let (host, port) = addr
            .rsplit_once(':')
            .and_then(|(h, p)| Some((h, p.parse::<u16>().ok()?)))
            .with_context(|| {
                format!("--serve {addr}: expected HOST:PORT, such as 127.0.0.1:8765")
            })?;
        let ctx = Context::new();
        let server = ctx
            .websocket_server()
            .name("claimnav")
            .bind(host, port)
            .start_blocking()
            .with_context(|| format!("serving the live view on {addr}"))?;
        let port = server.port();
        Ok((
            Self {
                ctx,
                _server: server,
                channels: None,
                map_next: 0,
            },
            port,
        ))
    }

    /// Logs whatever `rec` has that was not logged yet.
    pub fn update(&mut self, map: &SemanticMap, rec: &Recording) {
        if self.channels.is_none() {
            match Channels::new(&self.ctx, rec.robots.len()) {
                Ok(c) => self.channels = Some(c),
                Err(e) => {
                    eprintln!("warning: live view: {e:#}");
                    return;
                }
            }
        }
        let Some(channels) = self.channels.as_mut() else {
            return;
        };
        let k = channels.steps_logged;
        if k >= self.map_next {
            let t = rec.steps.get(k).map_or(0.0, |s| s.t_s);
            channels.log_map(map, t);
            self.map_next = k + 50;
        }
        channels.log_new(map, rec);
    }
}

/// Writes the files `view` asks for.
pub fn write_files(view: &crate::args::ViewArgs, map: &SemanticMap, rec: &Recording) -> Result<()> {
    if let Some(path) = &view.record {
        write_mcap(path, map, rec)?;
    }
    if let Some(path) = &view.html {
        std::fs::write(path, claimnav_record::html::render(map, rec))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
