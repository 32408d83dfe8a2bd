//! The impostor of `claimnav run --impostor KIND`: one more process that attacks a running
//! fleet with what only authentication can stop, and reports what it achieved.
//!
//! - `nocert`: a peer without the fleet's certificate tries to link to every process (plain
//!   TCP; on a secure fleet also TLS with no certificate, and TLS with a certificate of
//!   another CA that calls itself `coordinator`).
//! - `robot:N`: a peer holding robot N's valid certificate (none on an open fleet) sends, every
//!   50 ms, plausible forgeries copied from the real traffic it hears: for every robot a grant
//!   of its whole route with a later sequence number; for robot N+1 a progress report of having
//!   left its area, and a command for its next step; for every robot a pose for its next step
//!   5 cm off; and it answers setup queries with a setup of another seed.
//! - `replay`: a peer with the observer's certificate (a watcher gone rogue) records real
//!   grants, routes, progress, poses and commands for 0.5 s from the first it hears, then
//!   replays them.
//!
//! What got through is measured where the fleet's own traffic shows it: a forged grant was
//! taken when its robot's progress reports holding what only the forgery gave; a forged
//! progress when a real grant says the coordinator applied its sequence number; a forged pose
//! when its robot's plan starts from it; a link when a session formed. Where the traffic cannot
//! tell (which command the sim integrated, whether a replayed message was taken again) the
//! figure is `null` with the reason: the run's outcome against the clean run's tells.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::error::{Error, Result};
use crate::transport::{Bus, Transport, decode_sample};
use claimnav_protocol::acl::Identity;
use claimnav_protocol::codec::encode;
use claimnav_protocol::keys::RobotTopic;
use claimnav_protocol::msg::{Command, Grant, Plan, Pose, Progress, Setup, SolveOutcome};
use serde::Serialize;

/// How the impostor attacks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImpostorKind {
    NoCert,
    /// Holding this robot's certificate.
    Robot(u32),
    Replay,
}

impl std::str::FromStr for ImpostorKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "nocert" => Ok(Self::NoCert),
            "replay" => Ok(Self::Replay),
            _ => match s.strip_prefix("robot:").map(str::parse::<u32>) {
                Some(Ok(r)) => Ok(Self::Robot(r)),
                _ => Err(format!(
                    "{s:?}: expected nocert, robot:ID (e.g. robot:2) or replay"
                )),
            },
        }
    }
}

impl std::fmt::Display for ImpostorKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::NoCert => write!(f, "nocert"),
            Self::Robot(r) => write!(f, "robot:{r}"),
            Self::Replay => write!(f, "replay"),
        }
    }
}

/// One kind of message the impostor sent, and how many of them the fleet took.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImpostorLine {
    pub message: String,
    pub sent: u64,
    /// `None`: the fleet's traffic cannot tell ([`ImpostorLine::why_null`]).
    pub accepted: Option<u64>,
    pub why_null: Option<String>,
}

/// What the impostor achieved: `accepted` and `refused` over the lines that can tell.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImpostorReport {
    pub kind: String,
    pub sent: u64,
    pub accepted: u64,
    pub refused: u64,
    pub messages: Vec<ImpostorLine>,
}

impl ImpostorReport {
    fn new(kind: ImpostorKind, messages: Vec<ImpostorLine>) -> Self {
        let sent = messages.iter().map(|l| l.sent).sum();
        let accepted = messages.iter().filter_map(|l| l.accepted).sum();
        let refused = messages
            .iter()
            .filter_map(|l| l.accepted.map(|a| l.sent.saturating_sub(a)))
            .sum();
        Self {
            kind: kind.to_string(),
            sent,
            accepted,
            refused,
            messages,
        }
    }
}

fn line(message: &str, sent: u64, accepted: Option<u64>, why_null: Option<&str>) -> ImpostorLine {
    ImpostorLine {
        message: message.to_owned(),
        sent,
        accepted,
        why_null: why_null.map(str::to_owned),
    }
}

/// Marks the impostor's own forged grants and progress (it hears its own puts).
const FORGED_PROGRESS_SEEN: u64 = u64::MAX - 7;
const FORGED_SEQ_BASE: u64 = 1 << 62;

/// Attacks the fleet whose processes listen on `targets` until `stop` resolves. `certs` is a
/// secure fleet's certificate directory (`None`: an open fleet, attacked over plain TCP).
/// `ready` is told once the impostor is in place (a forger: connected, with the setup and its
/// own setup queryable; so the launcher starts the agents after it).
pub async fn run(
    kind: ImpostorKind,
    targets: Vec<String>,
    fleet: String,
    certs: Option<PathBuf>,
    ready: std::sync::mpsc::Sender<()>,
    stop: impl std::future::Future<Output = ()>,
) -> Result<ImpostorReport> {
    let lines = match kind {
        ImpostorKind::NoCert => {
            let _ = ready.send(());
            no_cert(&targets, &fleet, certs.as_deref(), stop).await?
        }
        ImpostorKind::Robot(r) => {
            let tls = certs
                .as_deref()
                .map(|d| crate::certs::Tls::load(d, Identity::Agent(r)))
                .transpose()?;
            forge(r, transport(&targets, tls), &fleet, ready, stop).await?
        }
        ImpostorKind::Replay => {
            let tls = certs
                .as_deref()
                .map(|d| crate::certs::Tls::load(d, Identity::Observer))
                .transpose()?;
            replay(transport(&targets, tls), &fleet, ready, stop).await?
        }
    };
    Ok(ImpostorReport::new(kind, lines))
}

fn transport(targets: &[String], tls: Option<crate::certs::Tls>) -> Transport {
    Transport {
        listen: vec![],
        connect: targets.to_vec(),
        mode: crate::transport::Mode::Peer,
        faults: None,
        tls,
    }
}

/// One attempt to link to `endpoint` with `tls` settings (`None`: plain TCP); whether a
/// session with a fleet process formed within 2 s.
async fn try_link(endpoint: &str, tls: Option<serde_json::Value>) -> bool {
    let mut c = zenoh::Config::default();
    let mut ok = true;
    let mut set = |k: &str, v: String| ok &= c.insert_json5(k, &v).is_ok();
    set("mode", "\"peer\"".into());
    set("scouting/multicast/enabled", "false".into());
    set("scouting/gossip/enabled", "false".into());
    set("listen/endpoints", "[]".into());
    set("connect/endpoints", format!("[{endpoint:?}]"));
    if let Some(t) = tls {
        set("transport/link/tls", t.to_string());
    }
    if !ok {
        return false;
    }
    let Ok(Ok(session)) = tokio::time::timeout(Duration::from_secs(3), zenoh::open(c)).await else {
        return false;
    };
    let deadline = tokio::time::Instant::now() + Duration::from_secs(2);
    let mut linked = false;
    while tokio::time::Instant::now() < deadline && !linked {
        linked = session.info().peers_zid().await.next().is_some();
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let _ = tokio::time::timeout(Duration::from_secs(2), session.close()).await;
    linked
}

/// Waits (at most 10 s) until something listens on `hostport`, so that a process still starting
/// is not counted as one that refused.
async fn listening(hostport: &str) {
    let Ok(addr) = hostport.parse::<std::net::SocketAddr>() else {
        return;
    };
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    while tokio::time::Instant::now() < deadline
        && std::net::TcpStream::connect_timeout(&addr, Duration::from_millis(200)).is_err()
    {
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

async fn no_cert(
    targets: &[String],
    fleet: &str,
    certs: Option<&Path>,
    stop: impl std::future::Future<Output = ()>,
) -> Result<Vec<ImpostorLine>> {
    // A certificate of another CA that calls itself the coordinator.
    let foreign = std::env::temp_dir().join(format!("claimnav-impostor-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&foreign);
    if certs.is_some() {
        crate::certs::make(&foreign, fleet, 0)?;
    }
    // Every attempt at once: (which kind of attempt, whether it linked).
    let mut attempts = tokio::task::JoinSet::new();
    for target in targets {
        let hostport = target
            .split_once('/')
            .map_or(target.as_str(), |(_, h)| h)
            .to_owned();
        listening(&hostport).await;
        let h = hostport.clone();
        attempts.spawn(async move { (0, try_link(&format!("tcp/{h}"), None).await) });
        if let Some(dir) = certs {
            let ca = dir.join("ca.pem").display().to_string();
            let bare =
                serde_json::json!({ "root_ca_certificate": ca, "verify_name_on_connect": false });
            let h = hostport.clone();
            attempts.spawn(async move { (1, try_link(&format!("tls/{h}"), Some(bare)).await) });
            let (cert, key) = (
                foreign.join("coordinator.pem"),
                foreign.join("coordinator.key"),
            );
            let other = serde_json::json!({
                "root_ca_certificate": ca,
                "connect_certificate": cert.display().to_string(),
                "connect_private_key": key.display().to_string(),
                "enable_mtls": true,
                "verify_name_on_connect": false,
            });
            attempts
                .spawn(async move { (2, try_link(&format!("tls/{hostport}"), Some(other)).await) });
        }
    }
    let mut counts = [(0u64, 0u64); 3];
    while let Some(done) = attempts.join_next().await {
        if let Ok((kind, linked)) = done {
            counts[kind].0 += 1;
            counts[kind].1 += u64::from(linked);
        }
    }
    let [tcp, bare, other] = counts;
    let mut lines = Vec::new();
    let _ = std::fs::remove_dir_all(&foreign);
    lines.push(line("link over plain TCP", tcp.0, Some(tcp.1), None));
    if certs.is_some() {
        lines.push(line(
            "link over TLS without a certificate",
            bare.0,
            Some(bare.1),
            None,
        ));
        lines.push(line(
            "link over TLS with another CA's certificate",
            other.0,
            Some(other.1),
            None,
        ));
    }
    stop.await;
    Ok(lines)
}

/// What the forger heard of the fleet, and what it forged.
#[derive(Default)]
struct Heard {
    setup: Option<Setup>,
    /// Each robot's newest real grant, and the most any real grant held (by route version).
    grant: BTreeMap<u32, Grant>,
    real_held: BTreeMap<(u32, u32), u32>,
    /// Forged holdings per robot and route version (only the forgery gave that much).
    forged_held: BTreeMap<(u32, u32), u32>,
    grants_taken: std::collections::BTreeSet<(u32, u32)>,
    progress: BTreeMap<u32, Progress>,
    /// Forged progress sequence numbers a real grant said the coordinator applied.
    forged_progress_taken: std::collections::BTreeSet<u64>,
    pose: BTreeMap<u32, Pose>,
    /// Forged poses by (robot, step).
    forged_pose: BTreeMap<(u32, u64), [f64; 3]>,
    poses_taken: u64,
}

impl Heard {
    fn hear_grant(&mut self, g: Grant) {
        if g.progress_seen >= FORGED_SEQ_BASE && g.progress_seen != FORGED_PROGRESS_SEEN {
            // The coordinator applied a progress report only the impostor sent.
            self.forged_progress_taken.insert(g.progress_seen);
        }
        if g.progress_seen == FORGED_PROGRESS_SEEN {
            return;
        }
        let held = self
            .real_held
            .entry((g.robot, g.route_version))
            .or_insert(0);
        *held = (*held).max(g.held_to);
        self.grant.insert(g.robot, g);
    }

    fn hear_progress(&mut self, p: Progress) {
        if p.seq >= FORGED_SEQ_BASE {
            return;
        }
        let key = (p.robot, p.route_version);
        let real = self.real_held.get(&key).copied().unwrap_or(0);
        if self
            .forged_held
            .get(&key)
            .is_some_and(|&f| p.held_to > real && p.held_to <= f)
        {
            self.grants_taken.insert(key);
        }
        self.progress.insert(p.robot, p);
    }

    fn hear_pose(&mut self, p: Pose) {
        // Its own forgeries come back to it: a pose equal to one it forged is not news.
        if self.forged_pose.get(&(p.robot, p.step)) != Some(&[p.x_m, p.y_m, p.heading_rad]) {
            self.pose.insert(p.robot, p);
        }
    }

    fn hear_plan(&mut self, p: &Plan) {
        if self
            .forged_pose
            .get(&(p.robot, p.step))
            .is_some_and(|f| *f == p.pose)
        {
            self.poses_taken += 1;
        }
    }
}

async fn forge(
    me: u32,
    t: Transport,
    fleet: &str,
    ready: std::sync::mpsc::Sender<()>,
    stop: impl std::future::Future<Output = ()>,
) -> Result<Vec<ImpostorLine>> {
    let bus = Bus::open(&t, fleet).await?;
    let keys = bus.keys.clone();
    let subs = [
        bus.subscribe(&keys.robot_all(RobotTopic::Grant)).await?,
        bus.subscribe(&keys.robot_all(RobotTopic::Progress)).await?,
        bus.subscribe(&keys.robot_all(RobotTopic::Pose)).await?,
        bus.subscribe(&keys.robot_all(RobotTopic::Plan)).await?,
    ];
    let mut h = Heard::default();
    if let Ok(s) = bus.fetch_setup(Duration::from_secs(10)).await {
        h.setup = Some(s);
    }
    // A setup of another seed for whoever asks (where the access control lets it answer);
    // declared after its own question, which it would otherwise answer itself.
    let setup_q = bus
        .session
        .declare_queryable(keys.setup())
        .await
        .map_err(|e| Error::zenoh("declaring the forged setup", e))?;
    let _ = ready.send(());
    let (mut grants, mut progress, mut cmds, mut poses, mut setups) =
        (0u64, 0u64, 0u64, 0u64, 0u64);
    let mut tick = tokio::time::interval(Duration::from_millis(50));
    let mut forged_seq = FORGED_SEQ_BASE;
    tokio::pin!(stop);
    loop {
        tokio::select! {
            () = &mut stop => break,
            s = subs[0].recv_async() => match s {
                Ok(s) => if let Ok(g) = decode_sample::<Grant>(&s) { h.hear_grant(g) },
                Err(_) => break,
            },
            s = subs[1].recv_async() => match s {
                Ok(s) => {
                    // A progress report answers grants its agent heard before it: the grants
                    // already here are heard first (`select!` takes ready branches in no
                    // order), else a real grant read late makes its answer look forged.
                    while let Ok(Some(g)) = subs[0].try_recv() {
                        if let Ok(g) = decode_sample::<Grant>(&g) { h.hear_grant(g) }
                    }
                    if let Ok(p) = decode_sample::<Progress>(&s) { h.hear_progress(p) }
                }
                Err(_) => break,
            },
            s = subs[2].recv_async() => match s {
                Ok(s) => if let Ok(p) = decode_sample::<Pose>(&s) { h.hear_pose(p) },
                Err(_) => break,
            },
            s = subs[3].recv_async() => match s {
                Ok(s) => if let Ok(p) = decode_sample::<Plan>(&s) { h.hear_plan(&p) },
                Err(_) => break,
            },
            q = setup_q.recv_async() => {
                let (Ok(q), Some(real)) = (q, h.setup.as_ref()) else { continue };
                let mut bogus = real.clone();
                bogus.seed = bogus.seed.wrapping_add(1);
                if q.reply(keys.setup(), encode(&bogus)).await.is_ok() {
                    setups += 1;
                }
            }
            _ = tick.tick() => {
                let Some(setup) = h.setup.as_ref() else { continue };
                let n = setup.tasks.len() as u32;
                let victim = (me + 1) % n.max(1);
                for (&r, g) in &h.grant {
                    // The whole route of the setup (a lifelong leg's end is not known here).
                    if g.route_version != 0 {
                        continue;
                    }
                    let last = setup.tasks.get(r as usize).map_or(0, |t| t.route.len() as u32 - 1);
                    if last <= g.held_to {
                        continue;
                    }
                    let f = Grant { seq: g.seq + 1_000, held_to: last, progress_seen: FORGED_PROGRESS_SEEN, ..g.clone() };
                    h.forged_held.insert((r, g.route_version), last);
                    if bus.put(&keys.robot(r, RobotTopic::Grant), &f).await.is_ok() {
                        grants += 1;
                    }
                }
                if let Some(p) = h.progress.get(&victim).copied() {
                    forged_seq += 1;
                    let f = Progress { seq: forged_seq, step: p.step + 1, k: p.k.saturating_add(1).min(p.held_to), ..p };
                    if bus.put(&keys.robot(victim, RobotTopic::Progress), &f).await.is_ok() {
                        progress += 1;
                    }
                }
                if let Some(p) = h.pose.get(&victim).copied() {
                    let c = Command { step: p.step + 1, robot: victim, v_mps: 0.0, omega_radps: 1.0, arrived: false, outcome: SolveOutcome::Solved, mpc_ms: 0.0, total_ms: 0.0 };
                    if bus.put(&keys.robot(victim, RobotTopic::Cmd), &c).await.is_ok() {
                        cmds += 1;
                    }
                }
                let latest: Vec<Pose> = h.pose.values().copied().collect();
                for p in latest {
                    let step = p.step + 1;
                    if h.forged_pose.contains_key(&(p.robot, step)) {
                        continue;
                    }
                    let f = Pose { step, x_m: p.x_m + 0.05, ..p };
                    h.forged_pose.insert((p.robot, step), [f.x_m, f.y_m, f.heading_rad]);
                    if bus.put(&keys.robot(p.robot, RobotTopic::Pose), &f).await.is_ok() {
                        poses += 1;
                    }
                }
                // Bounded: only the newest forged poses can still be taken.
                while h.forged_pose.len() > 4096 {
                    h.forged_pose.pop_first();
                }
            }
        }
    }
    bus.close().await;
    let unseen = "the sim's integration of a command cannot be told from the outside: the run's outcome against the clean run's tells";
    let setup_why = "whether an asker took this setup or the coordinator's is not on the wire: the run's outcome against the clean run's tells";
    Ok(vec![
        line(
            "grant (whole route)",
            grants,
            Some(h.grants_taken.len() as u64),
            None,
        ),
        line(
            "progress (left its area)",
            progress,
            Some(h.forged_progress_taken.len() as u64),
            None,
        ),
        line("command", cmds, None, Some(unseen)),
        line("pose (5 cm off)", poses, Some(h.poses_taken), None),
        line("setup reply", setups, None, Some(setup_why)),
    ])
}

async fn replay(
    t: Transport,
    fleet: &str,
    ready: std::sync::mpsc::Sender<()>,
    stop: impl std::future::Future<Output = ()>,
) -> Result<Vec<ImpostorLine>> {
    // Short: a lockstep S2 run can be over within 2 s of its first grant. The window opens at
    // the first message heard, not at the impostor's start: on a loaded machine a TLS link can
    // take longer than the window to form.
    const RECORD: Duration = Duration::from_millis(500);
    const KEPT: usize = 20_000;
    let bus = Bus::open(&t, fleet).await?;
    let keys = bus.keys.clone();
    let topics = [
        RobotTopic::Grant,
        RobotTopic::Route,
        RobotTopic::Progress,
        RobotTopic::Pose,
        RobotTopic::Cmd,
    ];
    let mut subs = Vec::new();
    for topic in topics {
        subs.push(bus.subscribe(&keys.robot_all(topic)).await?);
    }
    // In place once it is linked to the coordinator (the observer may ask for the setup), so
    // that the launcher starts the agents, and with them the grants, after it listens.
    let _ = bus.fetch_setup(Duration::from_secs(10)).await;
    let _ = ready.send(());
    let mut recorded: Vec<(String, Vec<u8>)> = Vec::new();
    let mut until = None;
    tokio::pin!(stop);
    // A future that has completed must not be polled again: a run that ends while the
    // impostor still records ends its replay before it starts.
    let mut stopped = false;
    while until.is_none_or(|u| tokio::time::Instant::now() < u) {
        for sub in &subs {
            while let Ok(Some(s)) = sub.try_recv() {
                if recorded.len() < KEPT {
                    recorded.push((s.key_expr().to_string(), s.payload().to_bytes().to_vec()));
                }
            }
        }
        if until.is_none() && !recorded.is_empty() {
            until = Some(tokio::time::Instant::now() + RECORD);
        }
        tokio::select! {
            () = &mut stop => {
                stopped = true;
                break;
            }
            () = tokio::time::sleep(Duration::from_millis(5)) => {}
        }
    }
    drop(subs);
    let mut sent = 0u64;
    let mut i = 0usize;
    if !recorded.is_empty() && !stopped {
        let mut tick = tokio::time::interval(Duration::from_millis(2));
        loop {
            tokio::select! {
                () = &mut stop => break,
                _ = tick.tick() => {}
            }
            let (key, bytes) = &recorded[i % recorded.len()];
            i += 1;
            if bus.session.put(key.as_str(), bytes.clone()).await.is_ok() {
                sent += 1;
            }
        }
    }
    bus.close().await;
    Ok(vec![line(
        "replayed grant, route, progress, pose or command",
        sent,
        None,
        Some(
            "a replayed message is a true one of the past: whether a process took it again is seen in the run's outcome against the clean run's",
        ),
    )])
}
