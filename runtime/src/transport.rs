//! Opening a Zenoh session with explicit endpoints, and the one place messages are put.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use crate::error::{Error, Result};
use claimnav_protocol::codec::{decode, encode};
use claimnav_protocol::keys::{Keys, RobotTopic};
use claimnav_protocol::msg::Setup;
use serde::Serialize;
use serde::de::DeserializeOwned;
use zenoh::Session;
use zenoh::key_expr::KeyExpr;
use zenoh::qos::CongestionControl;

/// Where a process listens and what it connects to (Zenoh endpoints such as
/// `tcp/127.0.0.1:7447`). Scouting is off, multicast and gossip: a process talks to exactly
/// the peers it connects to and those that connect to it. Zenoh re-opens a link to a
/// configured endpoint whenever it closes; a link found through gossip is not always found
/// again (after a pause past the lease, the gossip can reach the resumed peer before it has
/// noticed that its old link is dead, and it then never connects), and an agent the sim cannot
/// reach stays gone for good. So every link a run needs is a configured one: the agents, the
/// sim and the monitor connect to the coordinator, the agents and the monitor to the sim.
///
/// A [`Mode::Client`] process instead listens nowhere and connects to a Zenoh router
/// (`zenohd`) only, which routes every message: the topology of a fleet spread over Wi-Fi,
/// where robots on different networks reach each other through the router alone.
#[derive(Debug, Clone, Default)]
pub struct Transport {
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    /// A peer of a mesh (the default) or a client of a Zenoh router.
    pub mode: Mode,
    /// Faults to inject into what this process sends (tests and the reliability matrix).
    pub faults: Option<crate::faults::FaultSpec>,
    /// A secure fleet's certificates ([`crate::certs`]): every link is then mutual TLS, and
    /// the session enforces the fleet's access control on what it receives
    /// ([`claimnav_protocol::acl`]). Every endpoint must be a `tls/` one.
    pub tls: Option<crate::certs::Tls>,
}

/// How a process joins the fleet's network: Zenoh's session modes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Mode {
    /// A peer: listens on its endpoints and links directly to the peers it connects to.
    #[default]
    Peer,
    /// A client of a Zenoh router: listens nowhere, its one link is to the router it
    /// connects to (the first of its endpoints that answers), which routes everything.
    Client,
}

impl std::str::FromStr for Mode {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "peer" => Ok(Self::Peer),
            "client" => Ok(Self::Client),
            _ => Err(format!("Zenoh mode {s:?}: peer or client")),
        }
    }
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Peer => "peer",
            Self::Client => "client",
        })
    }
}

/// Why a secure fleet has no router: its access control tells senders apart by the certificate
/// of the link a message arrives on, and through a router every message arrives on the
/// router's link (docs/security.md).
pub const SECURE_IS_A_MESH: &str = "a secure fleet is a mesh of peers: through a Zenoh router every message would arrive on the router's link, and the fleet's access control could not tell who sent it (docs/security.md)";

fn json_list(v: &[String]) -> String {
    let items: Vec<String> = v.iter().map(|e| format!("{e:?}")).collect();
    format!("[{}]", items.join(","))
}

/// What is logged without `RUST_LOG`: claimnav's own events at `info`, other crates' warnings,
/// Zenoh's errors only (its warnings about scouting and gossip being off are our configuration,
/// not a fault: `RUST_LOG=zenoh=warn` shows them).
const DEFAULT_LOG_FILTER: &str = "warn,zenoh=error,claimnav=info";

/// Sends the processes' diagnostics to stderr: [`DEFAULT_LOG_FILTER`], or what `RUST_LOG` says (`RUST_LOG=claimnav=debug` adds
/// every grant and every refused message, each in its process's and robot's span;
/// `RUST_LOG=zenoh=debug` shows Zenoh's links opening and closing, the first thing to look at
/// when peers do not see each other).
pub fn init_logs_from_env() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(DEFAULT_LOG_FILTER));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(false)
        .try_init();
}

/// The TLS links and access control of a secure fleet's process, or why its endpoints cannot
/// be secure (a `tcp/` endpoint would let anyone in).
fn secure(
    c: &mut zenoh::Config,
    tls: &crate::certs::Tls,
    fleet: &str,
    endpoints: &[&String],
) -> Result<()> {
    if tls.fleet.fleet != fleet {
        return Err(Error::Argument(format!(
            "the certificates are for fleet {:?}, this process is of fleet {fleet:?}",
            tls.fleet.fleet
        )));
    }
    if let Some(e) = endpoints.iter().find(|e| !e.starts_with("tls/")) {
        return Err(Error::Argument(format!(
            "endpoint {e} of a secure fleet: every endpoint must be tls/HOST:PORT"
        )));
    }
    let link = serde_json::json!({
        "root_ca_certificate": tls.ca.display().to_string(),
        "listen_private_key": tls.key.display().to_string(),
        "listen_certificate": tls.cert.display().to_string(),
        "connect_private_key": tls.key.display().to_string(),
        "connect_certificate": tls.cert.display().to_string(),
        "enable_mtls": true,
        "verify_name_on_connect": true,
        "close_link_on_expiration": true,
    });
    let set = |c: &mut zenoh::Config, k: &str, v: String| {
        c.insert_json5(k, &v)
            .map_err(|e| Error::zenoh(format!("zenoh config {k}"), e))
    };
    set(c, "transport/link/tls", link.to_string())?;
    let keys = Keys::new(fleet)?;
    set(
        c,
        "access_control",
        claimnav_protocol::acl::access_control(&keys, tls.fleet.robots).to_string(),
    )
}

/// Opens a session of `fleet` in the transport's [`Mode`] (a secure fleet's access control is
/// built from its name and checked against its certificates'), or, without a fleet, a plain
/// session on other keys (a robot's ROS 2 graph, [`crate::ros`]), which cannot be a secure one.
pub(crate) async fn open(t: &Transport, fleet: Option<&str>) -> Result<Session> {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: &str| {
        c.insert_json5(k, v)
            .map_err(|e| Error::zenoh(format!("zenoh config {k} = {v}"), e))
    };
    set(&mut c, "mode", &format!("{:?}", t.mode.to_string()))?;
    set(&mut c, "scouting/multicast/enabled", "false")?;
    set(&mut c, "scouting/gossip/enabled", "false")?;
    let listen = match t.mode {
        // Without an explicit listen endpoint a peer listens on every interface: keep it on
        // the loopback unless told otherwise.
        Mode::Peer if t.listen.is_empty() => {
            let proto = if t.tls.is_some() { "tls" } else { "tcp" };
            vec![format!("{proto}/127.0.0.1:0")]
        }
        Mode::Peer => t.listen.clone(),
        Mode::Client => {
            if let Some(e) = t.listen.first() {
                return Err(Error::Argument(format!(
                    "listen endpoint {e}: a client of a Zenoh router listens nowhere (its one link is to the router)"
                )));
            }
            if t.connect.is_empty() {
                return Err(Error::Argument(
                    "a client of a Zenoh router needs the router's endpoint to connect to (--connect tcp/HOST:7447)".into(),
                ));
            }
            if t.tls.is_some() {
                return Err(Error::Argument(SECURE_IS_A_MESH.into()));
            }
            Vec::new()
        }
    };
    set(&mut c, "listen/endpoints", &json_list(&listen))?;
    if let Some(tls) = &t.tls {
        let Some(fleet) = fleet else {
            return Err(Error::Argument(
                "a session outside the fleet (the ROS 2 graph) has no certificates".into(),
            ));
        };
        let endpoints: Vec<&String> = listen.iter().chain(&t.connect).collect();
        secure(&mut c, tls, fleet, &endpoints)?;
    }
    set(&mut c, "connect/endpoints", &json_list(&t.connect))?;
    // Reconnect fast to an endpoint that went away (a restarted coordinator): Zenoh's default
    // first retry is after 1 s.
    set(
        &mut c,
        "connect/retry",
        "{ period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 1.5 }",
    )?;
    if t.mode == Mode::Client {
        // A client's session opens once its router answers: wait for one still starting (a
        // container started before the router's) for up to 30 s, not Zenoh's one try.
        set(&mut c, "connect/timeout_ms", "30000")?;
    }
    zenoh::open(c).await.map_err(|e| {
        Error::zenoh(
            format!(
                "opening the {} session (listen {listen:?}, connect {:?})",
                t.mode, t.connect
            ),
            e,
        )
    })
}

/// A subscription's FIFO of samples.
pub type Subscription =
    zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>;

/// A subscription that keeps only its newest samples.
pub type NewestSubscription =
    zenoh::pubsub::Subscriber<zenoh::handlers::RingChannelHandler<zenoh::sample::Sample>>;

/// Subscribes on `session` to `key`, keeping only the newest `capacity` samples
/// ([`Bus::subscribe_newest`]).
pub(crate) async fn subscribe_newest(
    session: &Session,
    key: &str,
    capacity: usize,
) -> Result<NewestSubscription> {
    session
        .declare_subscriber(key.to_owned())
        .with(zenoh::handlers::RingChannel::new(capacity))
        .await
        .map_err(|e| Error::zenoh(format!("subscribing to {key}"), e))
}

/// Subscribes on `session` to `key`, a FIFO ([`Bus::subscribe`]).
pub(crate) async fn subscribe(session: &Session, key: &str) -> Result<Subscription> {
    session
        .declare_subscriber(key.to_owned())
        .await
        .map_err(|e| Error::zenoh(format!("subscribing to {key}"), e))
}

/// A session with the fleet's keys and counters of what this process sent.
#[derive(Debug)]
pub struct Bus {
    pub session: Session,
    pub keys: Keys,
    sent_messages: AtomicU64,
    sent_bytes: AtomicU64,
    faults: Option<std::sync::Mutex<crate::faults::Injector>>,
    /// The keys this process puts on or receives, each declared to Zenoh once
    /// ([`Bus::key_expr`]).
    declared: std::sync::Mutex<std::collections::HashMap<String, KeyExpr<'static>>>,
}

/// At most this many keys of a process are declared ([`Bus::key_expr`]); the rest (a
/// lifelong coordinator's task statuses, one key per task ever submitted) go undeclared, so
/// that what a process keeps does not grow with the length of its run.
const DECLARED_KEYS_MAX: usize = 4096;

impl Bus {
    pub async fn open(t: &Transport, fleet: &str) -> Result<Self> {
        let keys = Keys::new(fleet)?;
        Ok(Self {
            session: open(t, Some(fleet)).await?,
            keys,
            sent_messages: AtomicU64::new(0),
            sent_bytes: AtomicU64::new(0),
            faults: t
                .faults
                .clone()
                .map(|f| std::sync::Mutex::new(crate::faults::Injector::new(f))),
            declared: Default::default(),
        })
    }

    /// `key` as Zenoh's declared key expression, declared on its first put. Zenoh routes a
    /// message on a key nobody declared by matching it against every key the session knows of
    /// (each robot's subscriptions and tokens: a walk that grows with the fleet), on the
    /// sender and again on the receiver, for every message; a declared key's route is computed
    /// once and kept, and it travels as a number. At 100 robots that matching was a fifth of the
    /// coordinator's and the sim's CPU.
    async fn key_expr(&self, key: &str) -> Result<KeyExpr<'static>> {
        let full = match self.declared.lock() {
            Ok(m) => match m.get(key) {
                Some(k) => return Ok(k.clone()),
                None => m.len() >= DECLARED_KEYS_MAX,
            },
            Err(_) => true,
        };
        let k = match full {
            true => KeyExpr::try_from(key.to_owned()),
            false => self.session.declare_keyexpr(key.to_owned()).await,
        }
        .map_err(|e| Error::zenoh(format!("key {key}"), e))?;
        if !full && let Ok(mut m) = self.declared.lock() {
            m.insert(key.to_owned(), k.clone());
        }
        Ok(k)
    }

    /// Messages this process's fault injector dropped, duplicated and delayed.
    pub fn injected(&self) -> (u64, u64, u64) {
        self.faults
            .as_ref()
            .and_then(|f| f.lock().ok().map(|i| (i.dropped, i.duplicated, i.delayed)))
            .unwrap_or_default()
    }

    /// Puts one message (reliable, blocking on congestion rather than dropping).
    pub async fn put<T: Serialize>(&self, key: &str, msg: &T) -> Result<()> {
        let bytes = encode(msg);
        self.sent_messages.fetch_add(1, Ordering::Relaxed);
        self.sent_bytes
            .fetch_add(bytes.len() as u64, Ordering::Relaxed);
        let decision = self
            .faults
            .as_ref()
            .and_then(|f| f.lock().ok().map(|mut i| i.decide(key)));
        let Some(d) = decision else {
            return self.raw_put(key, bytes).await;
        };
        if d.drop {
            return Ok(());
        }
        match d.hold {
            None => {
                for _ in 0..d.copies {
                    self.raw_put(key, bytes.clone()).await?;
                }
                Ok(())
            }
            Some(hold) => {
                // Sent later by a task of its own: later messages overtake it.
                let (session, key) = (self.session.clone(), self.key_expr(key).await?);
                tokio::spawn(async move {
                    tokio::time::sleep(hold).await;
                    for _ in 0..d.copies {
                        let _ = session
                            .put(&key, bytes.clone())
                            .congestion_control(CongestionControl::Block)
                            .await;
                    }
                });
                Ok(())
            }
        }
    }

    async fn raw_put(&self, key: &str, bytes: Vec<u8>) -> Result<()> {
        self.session
            .put(self.key_expr(key).await?, bytes)
            .congestion_control(CongestionControl::Block)
            .await
            .map_err(|e| Error::zenoh(format!("put {key}"), e))
    }

    /// Subscribes to `key`, keeping only the newest `capacity` samples. For what only the
    /// latest of matters (poses): a FIFO that is not read blocks Zenoh's reception on the link
    /// once full (256 samples), and with it the sender's puts; a ring drops the oldest instead.
    pub async fn subscribe_newest(&self, key: &str, capacity: usize) -> Result<NewestSubscription> {
        subscribe_newest(&self.session, key, capacity).await
    }

    /// Declares `topic`'s key of each of `robots` robots, for a process that receives them
    /// (through a subscription to all of them): a message on a key this process has declared
    /// is routed on the route Zenoh keeps for it, not matched anew against every key it knows
    /// of ([`Bus::key_expr`]; senders' declarations do not reach a peer that has not asked for
    /// them).
    pub async fn declare_robot_keys(&self, topic: RobotTopic, robots: usize) -> Result<()> {
        for i in 0..robots as u32 {
            self.key_expr(&self.keys.robot(i, topic)).await?;
        }
        Ok(())
    }

    /// Subscribes to `topic` of every robot (a FIFO, as [`Bus::subscribe`]), each of the
    /// `robots` robots' keys declared ([`Bus::declare_robot_keys`]).
    pub async fn subscribe_robots(&self, topic: RobotTopic, robots: usize) -> Result<Subscription> {
        self.declare_robot_keys(topic, robots).await?;
        self.subscribe(&self.keys.robot_all(topic)).await
    }

    /// Subscribes to `key` (a FIFO of samples: read it all the time, see
    /// [`Bus::subscribe_newest`]).
    pub async fn subscribe(&self, key: &str) -> Result<Subscription> {
        subscribe(&self.session, key).await
    }

    /// Follows the liveliness tokens under `key`, those already there first.
    pub async fn liveliness(&self, key: &str) -> Result<Subscription> {
        self.session
            .liveliness()
            .declare_subscriber(key)
            .history(true)
            .await
            .map_err(|e| Error::zenoh(format!("liveliness subscriber {key}"), e))
    }

    /// Declares this process's liveliness token (held until dropped).
    pub async fn alive(
        &self,
        role: claimnav_protocol::msg::Role,
        robot: Option<u32>,
    ) -> Result<zenoh::liveliness::LivelinessToken> {
        let key = self.keys.alive(role, robot);
        self.session
            .liveliness()
            .declare_token(key.clone())
            .await
            .map_err(|e| Error::zenoh(format!("liveliness token {key}"), e))
    }

    pub fn sent(&self) -> (u64, u64) {
        (
            self.sent_messages.load(Ordering::Relaxed),
            self.sent_bytes.load(Ordering::Relaxed),
        )
    }

    /// Asks the coordinator for the run's setup until it answers, for at most `wait`.
    pub async fn fetch_setup(&self, wait: Duration) -> Result<Setup> {
        let deadline = tokio::time::Instant::now() + wait;
        let key = self.keys.setup();
        // Each query is given longer than the one before (0.5, 1, 2, then 4 s), so that a
        // coordinator that answers late (a hundred processes starting on two cores) is not made
        // to send the map again and again in replies nobody waits for any more. A query no
        // coordinator hears ends at once: the longer wait costs nothing until one does.
        let mut patience = Backoff::new(Duration::from_millis(500));
        loop {
            let left = deadline.saturating_duration_since(tokio::time::Instant::now());
            let replies = self
                .session
                .get(&key)
                .timeout(patience.wait().min(left).max(Duration::from_millis(100)))
                .await
                .map_err(|e| Error::zenoh(format!("query {key}"), e))?;
            while let Ok(reply) = replies.recv_async().await {
                if let Ok(sample) = reply.result() {
                    let setup: Setup =
                        decode(&sample.payload().to_bytes()).map_err(|source| Error::Decode {
                            what: format!("the setup served on {key}"),
                            source,
                        })?;
                    if setup.version != claimnav_protocol::PROTOCOL_VERSION {
                        return Err(Error::Protocol(format!(
                            "the coordinator speaks protocol {}, this process {}",
                            setup.version,
                            claimnav_protocol::PROTOCOL_VERSION
                        )));
                    }
                    // A setup that would make a process panic or index off its map is no
                    // setup: the processes refuse to start on it.
                    setup.validate().map_err(|why| {
                        Error::Protocol(format!("the setup served on {key}: {why}"))
                    })?;
                    let map = claimnav_map::SemanticMap::from_toml_str(
                        &setup.map_toml,
                        &setup.map_source,
                    )?;
                    if let Some(t) = setup
                        .tasks
                        .iter()
                        .find(|t| !t.fits(map.areas.len(), map.interfaces.len()))
                    {
                        return Err(Error::Protocol(format!(
                            "the setup served on {key}: robot {}'s route is not on its map",
                            t.robot
                        )));
                    }
                    return Ok(setup);
                }
            }
            if tokio::time::Instant::now() >= deadline {
                return Err(Error::Timeout {
                    what: format!("no coordinator answered on {key}"),
                    after: wait,
                    hint: String::new(),
                });
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    }

    /// Closes the session, for at most two seconds (a close can block for long under loss).
    pub async fn close(self) {
        let _ = tokio::time::timeout(Duration::from_secs(2), self.session.close()).await;
    }
}

/// Decodes a sample's payload, or says why not (the caller logs and drops it: a malformed
/// message from a peer never stops a process).
pub fn decode_sample<T: DeserializeOwned>(sample: &zenoh::sample::Sample) -> Result<T> {
    decode(&sample.payload().to_bytes()).map_err(|source| Error::Decode {
        what: format!("on {}", sample.key_expr()),
        source,
    })
}

/// The sim's `finished`, decoded and checked against the run's setup (a time that is not its
/// step's, past the run's limit: refused, so that junk does not end a process).
pub fn decode_finished(
    sample: &zenoh::sample::Sample,
    setup: &Setup,
) -> Result<claimnav_protocol::msg::Finished> {
    let f: claimnav_protocol::msg::Finished = decode_sample(sample)?;
    f.validate(setup.dt_control_s, setup.max_time_s)
        .map_err(Error::Protocol)?;
    Ok(f)
}

/// CPU time this process has used, all its threads, s (Linux: `/proc/self/stat`).
pub fn cpu_time_s() -> Option<f64> {
    cpu_time_s_of("/proc/self/stat")
}

/// CPU time of the process whose `/proc/PID/stat` is at `stat`, all its threads, s.
pub fn cpu_time_s_of(stat: &str) -> Option<f64> {
    // utime and stime (fields 14 and 15) count every thread of the process, in clock ticks of
    // USER_HZ, which is 100 on Linux (`/proc/self/schedstat` counts the main thread only).
    let text = std::fs::read_to_string(stat).ok()?;
    let after_name = &text[text.rfind(')')? + 2..];
    let mut fields = after_name.split_whitespace().skip(11);
    let user: f64 = fields.next()?.parse().ok()?;
    let system: f64 = fields.next()?.parse().ok()?;
    Some((user + system) / 100.0)
}

/// The most resident memory this process has had, MB (`VmHWM`), where the OS tells.
pub fn rss_max_mb() -> Option<f64> {
    rss_max_mb_of("/proc/self/status")
}

/// The most resident memory of the process whose `/proc/PID/status` is at `status`, MB.
pub fn rss_max_mb_of(status: &str) -> Option<f64> {
    let text = std::fs::read_to_string(status).ok()?;
    let line = text.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// A multi-thread runtime (Zenoh panics on a current-thread one) with `workers` threads.
pub fn runtime(workers: usize) -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(workers.max(1))
        .enable_all()
        .build()
        .map_err(Error::io("starting the async runtime"))
}

/// Waits between repeats of a message that is not answered yet: the first after `first`, each
/// next one twice as long, up to eight times `first`. A lost message costs little, and a fleet
/// whose answers are late because the host is busy (a hundred processes on two cores) is not
/// buried under its own repeats.
#[derive(Debug, Clone, Copy)]
pub struct Backoff {
    first: Duration,
    next: Duration,
}

impl Backoff {
    pub fn new(first: Duration) -> Self {
        Self { first, next: first }
    }

    /// How long to wait before the next repeat.
    pub fn wait(&mut self) -> Duration {
        let now = self.next;
        self.next = (self.next * 2).min(self.first * 8);
        now
    }
}

/// Follows the agents' liveliness tokens: the robots whose agent process has gone.
pub struct AgentLiveness {
    sub: Subscription,
    /// Robots whose agent is gone now.
    pub dead: std::collections::BTreeSet<u32>,
    ever_dead: std::collections::BTreeSet<u32>,
    /// When an agent last went away.
    pub last_gone: Option<tokio::time::Instant>,
    /// Robots whose agent's token is there now.
    pub alive: std::collections::BTreeSet<u32>,
}

impl std::fmt::Debug for AgentLiveness {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AgentLiveness")
            .field("dead", &self.dead)
            .finish()
    }
}

impl AgentLiveness {
    pub async fn new(bus: &Bus) -> Result<Self> {
        let sub = bus.liveliness(&bus.keys.alive_agents()).await?;
        Ok(Self {
            sub,
            dead: Default::default(),
            ever_dead: Default::default(),
            last_gone: None,
            alive: Default::default(),
        })
    }

    /// Waits for the next change of an agent's liveliness. An agent is gone when its token
    /// goes (the process died, or it was unreachable for a whole lease); it is back when the
    /// token comes again (a paused process resumed, a partition healed).
    pub async fn next(&mut self, keys: &Keys) -> Option<Liveness> {
        let s = self.sub.recv_async().await.ok()?;
        let id = keys.parse_alive_agent(s.key_expr().as_str())?;
        match s.kind() {
            zenoh::sample::SampleKind::Put => {
                self.alive.insert(id);
            }
            zenoh::sample::SampleKind::Delete => {
                self.alive.remove(&id);
            }
        }
        match s.kind() {
            zenoh::sample::SampleKind::Delete if self.dead.insert(id) => {
                self.ever_dead.insert(id);
                self.last_gone = Some(tokio::time::Instant::now());
                Some(Liveness::Gone(id))
            }
            zenoh::sample::SampleKind::Put if self.dead.remove(&id) => Some(Liveness::Back(id)),
            _ => None,
        }
    }

    /// Counts robot `id`'s agent as gone without having seen its token go (a coordinator that
    /// started after it died); its token coming is then a [`Liveness::Back`].
    pub fn mark_gone(&mut self, id: u32) {
        if !self.alive.contains(&id) && self.dead.insert(id) {
            self.ever_dead.insert(id);
            self.last_gone = Some(tokio::time::Instant::now());
        }
    }

    /// Robots whose agent was gone at some moment of the run (back or not).
    pub fn ever_dead(&self) -> impl Iterator<Item = u32> + '_ {
        self.ever_dead.iter().copied()
    }
}

/// A change of an agent's liveliness.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Liveness {
    Gone(u32),
    Back(u32),
}

/// A deadline that does not run while this process is stopped: a check that comes more than
/// a second after the one before (SIGSTOP, a suspended machine) moves the deadline by the gap,
/// so a resumed process does not give up on peers that were waiting for it.
#[derive(Debug, Clone, Copy)]
pub struct Patience {
    deadline: tokio::time::Instant,
    last_check: tokio::time::Instant,
}

impl Patience {
    pub fn new(patience: Duration) -> Self {
        let now = tokio::time::Instant::now();
        Self {
            deadline: now + patience,
            last_check: now,
        }
    }

    /// Whether the patience has run out; call it often (every few tens of ms).
    pub fn expired(&mut self) -> bool {
        let now = tokio::time::Instant::now();
        let gap = now - self.last_check;
        if gap > Duration::from_secs(1) {
            self.deadline += gap;
        }
        self.last_check = now;
        now >= self.deadline
    }
}

/// Messages a process refused (undecodable, for an unknown robot, stale, implausible): counted,
/// the first few described on stderr, never acted on.
#[derive(Debug, Default)]
pub struct Rejections {
    pub count: u64,
}

impl Rejections {
    /// Counts a refused message; the first few are described at `warn`, every one at `debug`.
    pub fn note(&mut self, who: &str, what: impl std::fmt::Display) {
        self.count += 1;
        if self.count <= 5 {
            tracing::warn!(process = who, "message ignored: {what}");
        } else {
            tracing::debug!(process = who, "message ignored: {what}");
        }
    }
}

/// Most samples a process keeps of one per-step figure (MPC times, step times, latencies): the
/// newest, so that a process's memory does not grow with the run's length (a lifelong run
/// goes on for hours). 65 536 is 3.6 hours of one robot's control steps at 5 Hz.
pub const SAMPLES_KEPT: usize = 1 << 16;

/// A bounded sample: the newest [`SAMPLES_KEPT`] values, written round a ring once full.
#[derive(Debug, Clone, Default)]
pub struct Samples {
    values: Vec<f64>,
    seen: u64,
}

impl Samples {
    pub fn push(&mut self, x: f64) {
        if self.values.len() < SAMPLES_KEPT {
            self.values.push(x);
        } else {
            self.values[(self.seen % SAMPLES_KEPT as u64) as usize] = x;
        }
        self.seen += 1;
    }

    /// The values kept (in ring order once it has wrapped; statistics do not care).
    pub fn values(&self) -> &[f64] {
        &self.values
    }

    pub fn into_vec(self) -> Vec<f64> {
        self.values
    }
}

#[cfg(test)]
mod samples_tests {
    use super::*;

    /// A sample stops growing at its bound and keeps the newest values.
    #[test]
    fn samples_keep_the_newest_and_stop_growing() {
        let mut s = Samples::default();
        for i in 0..SAMPLES_KEPT + 10 {
            s.push(i as f64);
        }
        assert_eq!(s.values().len(), SAMPLES_KEPT);
        assert!(s.values().contains(&((SAMPLES_KEPT + 9) as f64)));
        assert!(!s.values().contains(&9.0));
        assert!(s.values().contains(&10.0));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Repeats come at 20, 40, 80 and then every 160 ms; the process's own figures read.
    #[test]
    fn repeats_back_off_to_eight_times_the_first_wait() {
        let mut b = Backoff::new(Duration::from_millis(20));
        let waits: Vec<u128> = (0..6).map(|_| b.wait().as_millis()).collect();
        assert_eq!(waits, [20, 40, 80, 160, 160, 160]);
        let cpu = cpu_time_s().unwrap();
        assert!(cpu >= 0.0, "{cpu}");
        assert!(rss_max_mb().unwrap() > 1.0);
    }
}
