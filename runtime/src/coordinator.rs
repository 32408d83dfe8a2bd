//! The coordinator process: serves the run's setup (map, tasks), collects every agent's
//! progress for a control step, applies the step's crossings in robot order through the claim
//! policy ([`claimnav_coordinator::policy::update`]) and answers each robot with a grant. At
//! wall-clock pace ([`CoordinatorConfig::realtime`]) it does not wait for the step's other
//! reports: each report is decided as it comes, so no robot's grant waits for another robot.
//! Either way each decision applies whole crossings through the same policy, one after the
//! other, so every state it reaches is one the claim policy (and its verifier) reaches.
//!
//! Safety over the network: a grant is never revoked, so whatever a robot holds stays held
//! until the robot itself reports it has left; a report of an area beyond the robot's grant is
//! refused (and counted), never applied.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use crate::error::{Error, Result};
use claimnav_coordinator::asking::ExitWaits;
use claimnav_coordinator::{Blocked, ClaimParams, Claims, Ctx, instance, update};
use claimnav_map::{SemanticMap, robot};
use claimnav_protocol::PROTOCOL_VERSION;
use claimnav_protocol::codec::encode;
use claimnav_protocol::keys::RobotTopic;
use claimnav_protocol::msg::{
    CoordinatorReport, Epoch, Grant, Leader, Method, Pose, Progress, RobotEnd, Role, Setup, Task,
};
use claimnav_protocol::task_api::{TaskReply, TaskRequest};

use crate::transport::{Bus, Liveness, Transport, cpu_time_s, decode_sample};

/// What the coordinator serves.
#[derive(Debug, Clone)]
pub struct CoordinatorConfig {
    pub transport: Transport,
    pub fleet: String,
    /// The map file's text and where it came from.
    pub map_toml: String,
    pub map_source: String,
    pub robots: usize,
    pub seed: u64,
    pub method: Method,
    pub max_time_s: f64,
    pub dt_control_s: f64,
    pub claims: ClaimParams,
    /// A lifelong run: its tasks and starts (`max_time_s` is then its duration).
    pub lifelong: Option<crate::lifelong::LifelongPlan>,
    /// At wall-clock pace (the sim's `--realtime`): each robot's report is decided as it comes,
    /// so no robot waits for another's report. Off (lockstep): a step is decided once every
    /// live robot has reported it, its crossings in robot order, the same run every time.
    pub realtime: bool,
}

/// Refuses a map with an area for several robots, shared (`sharing`), at wall-clock pace
/// (`realtime`), naming the file, the line and the area. In lockstep every robot is told the
/// same decision, and each grant names its co-holders where they were the step before; at
/// wall-clock pace each is told a decision of its own, which has not been checked for such
/// areas yet. `claimnav run` calls it before starting any process.
pub fn refuse_unmeasured_sharing(
    map: &SemanticMap,
    map_source: &str,
    sharing: bool,
    realtime: bool,
) -> Result<()> {
    match map.areas.iter().find(|a| a.capacity > 1) {
        Some(a) if sharing && realtime => Err(Error::Argument(format!(
            "{map_source}:{}: area \"{}\" has capacity = {}: areas with room for several robots are \
             driven in process or over processes in lockstep (without `--realtime` or `--ros`); at \
             wall-clock pace run with `--sharing off` (every area held by one robot at a time)",
            a.line, a.name, a.capacity
        ))),
        _ => Ok(()),
    }
}

/// Builds the run's setup: the map, and the instance drawn exactly as the in-process runner
/// draws it ([`instance::draw_feasible`]).
pub fn build_setup(cfg: &CoordinatorConfig, epoch: Epoch) -> Result<(SemanticMap, Setup)> {
    let map = SemanticMap::from_toml_str(&cfg.map_toml, &cfg.map_source)?;
    let sharing = cfg.claims.sharing && cfg.method == Method::Claim;
    refuse_unmeasured_sharing(&map, &cfg.map_source, sharing, cfg.realtime)?;
    let tasks = match &cfg.lifelong {
        Some(plan) => lifelong_starts(&map, cfg, plan)?,
        None => drawn_tasks(&map, cfg)?,
    };
    let setup = Setup {
        version: PROTOCOL_VERSION,
        epoch,
        map_toml: cfg.map_toml.clone(),
        map_source: cfg.map_source.clone(),
        seed: cfg.seed,
        method: cfg.method,
        tasks,
        dt_control_s: cfg.dt_control_s,
        max_time_s: cfg.max_time_s,
        sharing,
        lifelong: cfg.lifelong.is_some(),
    };
    Ok((map, setup))
}

/// A lifelong run's robots, each idle in its start area (the route of its first task is that
/// one area), facing east as in the in-process run.
fn lifelong_starts(
    map: &SemanticMap,
    cfg: &CoordinatorConfig,
    plan: &crate::lifelong::LifelongPlan,
) -> Result<Vec<Task>> {
    if cfg.method != Method::Claim {
        return Err(Error::Protocol(
            "a lifelong run drives on claims: method claim".into(),
        ));
    }
    let starts = match &plan.starts {
        Some(s) => s.clone(),
        None => claimnav_coordinator::lifelong::source::draw_starts(map, cfg.robots, cfg.seed)?,
    };
    Ok(starts
        .iter()
        .enumerate()
        .map(|(i, &a)| {
            let c = map.area(a).centroid;
            Task {
                robot: i as u32,
                route: vec![a.0],
                interfaces: vec![],
                start: [c.x, c.y, 0.0],
                goal: [c.x, c.y],
            }
        })
        .collect())
}

/// A one-shot run's tasks: the instance drawn exactly as the in-process runner draws it.
fn drawn_tasks(map: &SemanticMap, cfg: &CoordinatorConfig) -> Result<Vec<Task>> {
    let drawn = instance::draw_feasible(map, cfg.robots, cfg.seed, cfg.claims.budget_states)?;
    Ok(drawn
        .routes
        .iter()
        .enumerate()
        .map(|(i, (areas, ifaces))| Task {
            robot: i as u32,
            route: areas.iter().map(|a| a.0).collect(),
            interfaces: ifaces.iter().map(|f| f.0).collect(),
            start: drawn.start_poses[i],
            goal: drawn.goal_points[i],
        })
        .collect())
}

/// Runs the coordinator until the sim announces the end of the run (or Ctrl-C).
pub async fn run(cfg: CoordinatorConfig) -> Result<CoordinatorReport> {
    use tracing::Instrument as _;
    let span = tracing::info_span!("coordinator", fleet = %cfg.fleet);
    let report = coordinate(cfg).instrument(span.clone()).await?;
    span.in_scope(|| {
        tracing::info!(
            updates = report.updates,
            largest_group_mean = ?report.largest_group_mean,
            refused_reports = report.refused_reports,
            "run over"
        );
    });
    Ok(report)
}

async fn coordinate(cfg: CoordinatorConfig) -> Result<CoordinatorReport> {
    // A new run (a restarted coordinator takes the run of the robots' reports, below).
    let epoch = std::cell::Cell::new(Epoch {
        run: new_run_id()?,
        restart: 0,
    });
    let (map, mut setup) = build_setup(&cfg, epoch.get())?;
    let n = setup.tasks.len();
    let bus = Bus::open(&cfg.transport, &cfg.fleet).await?;
    let keys = bus.keys.clone();
    let mut setup_bytes = encode(&setup);
    let queryable = bus
        .session
        .declare_queryable(keys.setup())
        .await
        .map_err(|e| Error::zenoh(format!("declaring {}", keys.setup()), e))?;
    let progress_sub = bus.subscribe_robots(RobotTopic::Progress, n).await?;
    // The task API (JSON: `claimnav_protocol::task_api`); a one-shot run rejects submissions.
    let submit_q = bus
        .session
        .declare_queryable(keys.task_submit())
        .await
        .map_err(|e| Error::zenoh(format!("declaring {}", keys.task_submit()), e))?;
    let list_q = bus
        .session
        .declare_queryable(keys.task_list())
        .await
        .map_err(|e| Error::zenoh(format!("declaring {}", keys.task_list()), e))?;
    let mut life = match &cfg.lifelong {
        Some(plan) => {
            let starts: Vec<claimnav_map::AreaId> = setup
                .tasks
                .iter()
                .map(|t| claimnav_map::AreaId(t.route[0]))
                .collect();
            Some(
                crate::lifelong::Life::new(
                    &map,
                    &starts,
                    cfg.claims,
                    &plan.tasks,
                    cfg.seed,
                    epoch.get(),
                    setup.dt_control_s,
                )
                .map_err(Error::Protocol)?,
            )
        }
        None => None,
    };
    // Where each robot was measured in its newest report decided before the step being
    // granted, for where its followers must keep behind it (agents hear only the coordinator
    // and the sim, so the coordinator passes it on): in lockstep, the step before.
    let mut heard: Vec<Option<(u64, [f64; 2])>> = vec![None; n];
    // Until the claims are rebuilt: where the sim shows each robot (for one whose agent is gone).
    let mut pose_sub = Some(bus.subscribe_robots(RobotTopic::Pose, n).await?);
    let mut poses: Vec<Option<Pose>> = vec![None; n];
    let coordinator_started = Instant::now();
    let finished_sub = bus.subscribe(&keys.finished()).await?;
    let _alive = bus.alive(Role::Coordinator, None).await?;

    let routes: Vec<Vec<claimnav_map::AreaId>> = setup
        .tasks
        .iter()
        .map(|t| t.route.iter().map(|&a| claimnav_map::AreaId(a)).collect())
        .collect();
    let mut last: Vec<usize> = routes.iter().map(|r| r.len() - 1).collect();
    let full_routes = routes.clone();
    let mut ctx = Ctx::new(&map, routes, cfg.claims);
    // No claim state until every robot has said where it is and what it holds: a fresh run
    // starts from the start areas, a restarted coordinator from what the robots hold now.
    let mut claims: Option<Claims> = None;
    let mut latest: Vec<Option<Progress>> = vec![None; n];
    let mut groups: Vec<Vec<usize>> = Vec::new();
    // Method `never`: the area index each robot reports.
    let mut k_never = vec![0usize; n];
    let mut grant_seq = vec![0u64; n];
    let mut last_grant: Vec<Option<Grant>> = vec![None; n];
    let mut pending: BTreeMap<u64, BTreeMap<u32, Progress>> = BTreeMap::new();
    // The latest step each robot reported, and the step of its last report decided.
    let mut reported: Vec<Option<u64>> = vec![None; n];
    let mut decided_step: Vec<Option<u64>> = vec![None; n];
    // A one-shot run's robots that stand at the closed exit of what they hold ask with the
    // full search, as in process (claimnav_coordinator::asking); the claims' version for it.
    let mut exit_waits = ExitWaits::new(n);
    let mut ask_version = 0u64;
    let interfaces: Vec<Vec<claimnav_map::InterfaceId>> = setup
        .tasks
        .iter()
        .map(|t| {
            t.interfaces
                .iter()
                .map(|&f| claimnav_map::InterfaceId(f))
                .collect()
        })
        .collect();
    let mut next_step = 0u64;
    // The coordinator's changes of state this epoch (each grant names the one it reads).
    let mut decision = 0u64;
    // The mean of the largest group over steps (a sum and a count: bounded however long the
    // run), and the newest steps' times.
    let (mut group_sum, mut group_steps) = (0.0_f64, 0u64);
    let mut step_ms = crate::transport::Samples::default();
    let (mut updates, mut refused) = (0u64, 0u64);
    let hello = claimnav_protocol::msg::Hello {
        version: PROTOCOL_VERSION,
        role: Role::Coordinator,
        robot: None,
    };
    let mut hello_tick = tokio::time::interval(Duration::from_millis(250));
    let mut liveness = crate::transport::AgentLiveness::new(&bus).await?;
    let mut rejected = crate::transport::Rejections::default();

    let method = setup.method;
    let grant_now = |route_version: u32,
                     decision: u64,
                     ctx: &Ctx<'_>,
                     heard: &[Option<(u64, [f64; 2])>],
                     claims: &Claims,
                     k_never: &[usize],
                     last: &[usize],
                     seq: u64,
                     step: u64,
                     p: &Progress| {
        let i = p.robot as usize;
        let (k, held_to, leader, co_holders) = match method {
            Method::Claim => {
                let leader = claims.leaders(ctx, i).first().map(|&l| Leader {
                    robot: l as u32,
                    heard: heard[l],
                });
                let co_holders = claims
                    .co_holders(ctx, i)
                    .into_iter()
                    .filter(|&c| leader.is_none_or(|l| l.robot as usize != c))
                    .map(|c| Leader {
                        robot: c as u32,
                        heard: heard[c],
                    })
                    .collect();
                (claims.k(i), claims.held_to(i), leader, co_holders)
            }
            Method::Never => (k_never[i], last[i], None, Vec::new()),
        };
        Grant {
            epoch: epoch.get(),
            seq,
            step,
            robot: p.robot,
            k: k as u32,
            held_to: held_to as u32,
            progress_seen: p.seq,
            leader,
            co_holders,
            route_version,
            decision,
        }
    };
    loop {
        // A step is decided once every robot whose agent is alive has reported it or a later
        // one (at wall-clock pace an agent whose pose was lost, or that was away, reports a
        // later step; in lockstep every robot reports every step).
        let complete =
            |step: u64, reported: &[Option<u64>], dead: &std::collections::BTreeSet<u32>| {
                (0..n).all(|i| dead.contains(&(i as u32)) || reported[i].is_some_and(|r| r >= step))
            };
        tokio::select! {
            change = liveness.next(&keys) => {
                let Some(change) = change else { continue };
                let (Liveness::Gone(id) | Liveness::Back(id)) = change;
                let i = id as usize;
                if let (Some(l), Liveness::Gone(_), true) = (life.as_mut(), change, claims.is_some()) {
                    // A lifelong run goes on without it: its tasks fail, the others are
                    // rerouted round it (an agent back later drives nothing new).
                    let now_s = next_step as f64 * setup.dt_control_s;
                    tracing::info!(robot = id, sim_s = now_s, "agent gone: its tasks fail, the others are rerouted round its areas");
                    // A change of state: grants after it read a new decision.
                    decision += 1;
                    for j in l.robot_gone(i, now_s) {
                        last[j] = l.last(j);
                        bus.put(&keys.robot(j as u32, RobotTopic::Route), &l.route_msg(j)).await?;
                    }
                    for st in l.take_statuses() {
                        put_json(&bus, &keys.task_status(st.task_id), &st).await;
                    }
                    continue;
                }
                if life.is_some() {
                    continue;
                }
                let Some(c) = claims.as_ref().filter(|_| i < n) else { continue };
                // Gone: its robot stays where it stopped and keeps what it holds; its route stays
                // whole, so what the others are granted meanwhile still leaves it a way home
                // (the policy's state is one it made itself). It gets nothing new: it reports no
                // progress. Cutting its route and giving back its claims ahead would let the
                // others take areas it needs next, and an agent that comes back (a pause, a
                // partition) could then find its robot and another each waiting for the other.
                // Back: its whole route, from what it still holds (needed only where a restarted
                // coordinator cut it: see below).
                let end = match change {
                    Liveness::Gone(_) => {
                        tracing::info!(robot = id, k = c.k(i), held_to = c.held_to(i), "agent gone: its robot keeps what it holds and gets nothing new");
                        continue;
                    }
                    Liveness::Back(_) if last[i] == full_routes[i].len() - 1 => {
                        tracing::info!(robot = id, k = c.k(i), "agent back");
                        continue;
                    }
                    Liveness::Back(_) => full_routes[i].len() - 1,
                };
                match c.with_route(&ctx, i, &full_routes[i][..=end]) {
                    Ok((cut, mut restored)) => {
                        decision += 1;
                        groups = update(&cut, &mut restored).groups;
                        ctx = cut;
                        last[i] = end;
                        ask_version += 1;
                        let k = restored.k(i);
                        claims = Some(restored);
                        tracing::info!(robot = id, k, "agent back: its route is whole again");
                    }
                    Err(e) => tracing::warn!(robot = id, ?change, error = %e, "keeping its claims as they are"),
                }
            }
            s = async {
                match pose_sub.as_ref() {
                    Some(sub) => sub.recv_async().await.ok(),
                    None => std::future::pending().await,
                }
            }, if pose_sub.is_some() => {
                if let Some(Ok(p)) = s.map(|s| decode_sample::<Pose>(&s))
                    && let Some(slot) = poses.get_mut(p.robot as usize)
                {
                    *slot = Some(p);
                }
            }
            _ = hello_tick.tick(), if next_step == 0 => {
                bus.put(&keys.hello(Role::Coordinator, None), &hello).await?;
            }
            q = submit_q.recv_async() => {
                let Ok(q) = q else { break };
                let now_s = next_step as f64 * setup.dt_control_s;
                let body = q.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
                let reply = match (life.as_mut(), TaskRequest::parse(&body)) {
                    (None, _) => TaskReply::Rejected { reason: "not_lifelong".into(), message: "this run is not lifelong: it takes no tasks (claimnav run --lifelong)".into() },
                    (Some(l), Err(why)) => {
                        l.bad_request();
                        TaskReply::Rejected { reason: "bad_request".into(), message: why }
                    }
                    (Some(l), Ok(req)) => l.submit(&req, now_s),
                };
                tracing::info!(?reply, "task submitted");
                if let Err(e) = q.reply(keys.task_submit(), json(&reply)).await {
                    tracing::warn!(error = %e, "could not reply to a task submission");
                }
                if let Some(l) = life.as_mut() {
                    for st in l.take_statuses() {
                        put_json(&bus, &keys.task_status(st.task_id), &st).await;
                    }
                }
            }
            q = list_q.recv_async() => {
                let Ok(q) = q else { break };
                let list = life.as_ref().map(|l| l.list()).unwrap_or_default();
                if let Err(e) = q.reply(keys.task_list(), json(&list)).await {
                    tracing::warn!(error = %e, "could not reply to a task list query");
                }
            }
            q = queryable.recv_async() => {
                let Ok(q) = q else { break };
                if let Err(e) = q.reply(keys.setup(), setup_bytes.clone()).await {
                    tracing::warn!(error = %e, "could not reply to a setup query");
                }
            }
            s = progress_sub.recv_async() => {
                let Ok(s) = s else { break };
                let p: Progress = match decode_sample(&s) {
                    Ok(p) => p,
                    Err(e) => { rejected.note("coordinator", format_args!("{e:#}")); continue; }
                };
                let from_key = keys.parse_robot(s.key_expr().as_str()).map(|(id, _)| id);
                // A report on a route the robot has since been given a new one for: its
                // indices are of the old route, so nothing of it is applied.
                let stale = life.as_ref().is_some_and(|l| (p.robot as usize) < n && !l.current(&p));
                if let Err(why) = admit_progress(&p, from_key, &last, stale) {
                    rejected.note("coordinator", why);
                    continue;
                }
                let i = p.robot as usize;
                if let Some(l) = life.as_mut() {
                    l.heard(&p);
                    if l.untaken(i) && claims.is_some() {
                        bus.put(&keys.robot(p.robot, RobotTopic::Route), &l.route_msg(i)).await?;
                    }
                }
                if latest[i].is_none_or(|old| p.seq > old.seq) {
                    latest[i] = Some(p);
                }
                let Some(claims) = claims.as_mut() else { continue };
                // Answered already: at wall-clock pace, any report up to the robot's last
                // decided one; in lockstep, a report of a step decided.
                let answered = match cfg.realtime {
                    true => decided_step[i].is_some_and(|d| p.step <= d),
                    false => p.step < next_step,
                };
                if answered {
                    let g = match last_grant[i].clone().filter(|g| g.step >= p.step) {
                        // The agent did not get our answer, or this is an older report come
                        // late: the last answer again (a new grant for a report come late
                        // would leave the one the agent waits for unsent for good, a gap in
                        // the sequence the safety monitor replays).
                        Some(g) => g,
                        // An agent back after its lease expired asks about a step decided
                        // without it: tell it what it holds now.
                        None if !liveness.dead.contains(&p.robot) => {
                            grant_seq[i] += 1;
                            let (v, cx, cl) = deciding(life.as_ref(), &ctx, claims, i);
                            let g = grant_now(v, decision.max(1), cx, &heard, cl, &k_never, &last, grant_seq[i], p.step, &p);
                            let g = told_share(cfg.realtime, &map, g, cx, &last_grant, |l| deciding(life.as_ref(), &ctx, claims, l).0);
                            last_grant[i] = Some(g.clone());
                            g
                        }
                        None => continue,
                    };
                    bus.put(&keys.robot(p.robot, RobotTopic::Grant), &g).await?;
                    continue;
                }
                // No agent runs far ahead of the others: far-future steps are forged.
                if p.step > next_step + FUTURE_STEPS {
                    rejected.note("coordinator", format_args!("progress of robot {} for step {} (deciding {next_step})", p.robot, p.step));
                    continue;
                }
                pending.entry(p.step).or_default().insert(p.robot, p);
                reported[i] = reported[i].max(Some(p.step));
            }
            f = finished_sub.recv_async() => {
                match f.map(|s| crate::transport::decode_finished(&s, &setup)) {
                    Ok(Ok(_)) | Err(_) => break,
                    Ok(Err(e)) => rejected.note("coordinator", format_args!("{e:#}")),
                }
            }
            _ = tokio::signal::ctrl_c() => break,
        }
        if claims.is_none() {
            // Every robot must have said where it is and what it holds; a robot whose agent is
            // gone (no token, no report) is taken from where the sim shows its body.
            let absent_ok = coordinator_started.elapsed() >= ABSENT_AFTER;
            let rows: Option<Vec<(usize, usize, Option<u64>)>> = (0..n)
                .map(|i| match latest[i] {
                    Some(r) => {
                        let k = (r.k as usize).min(last[i]);
                        let held = match setup.method {
                            Method::Claim => (r.held_to as usize).clamp(k, last[i]),
                            Method::Never => k,
                        };
                        Some((k, held, Some(r.step)))
                    }
                    // Only once its robot has stopped (the sim's watchdog brakes it).
                    None if absent_ok && !liveness.alive.contains(&(i as u32)) => poses[i]
                        .filter(|p| p.v_mps.abs() < 0.01)
                        .and_then(|p| footprint(&map, &full_routes[i], &p))
                        .map(|(k, held)| (k, held, None)),
                    None => None,
                })
                .collect();
            // A restarted coordinator: the robots' reports name the run and the coordinator
            // before this one. It takes that run with the next restart count (and serves the
            // setup so), so that its grants are heard; reports that name different runs
            // cannot all be true (one is forged, or of an earlier run on the fleet's name):
            // they are forgotten until fresh ones agree.
            match adopted_epoch(epoch.get(), latest.iter().flatten().map(|r| r.epoch)) {
                Ok(Some(e)) => {
                    tracing::info!(run = %e, "the robots report a run under way: taking it over as its coordinator {}", e.restart);
                    epoch.set(e);
                    setup.epoch = e;
                    setup_bytes = encode(&setup);
                }
                Ok(None) => {}
                Err(why) => {
                    rejected.note("coordinator", why);
                    latest.iter_mut().for_each(|l| *l = None);
                    continue;
                }
            }
            // A lifelong fleet under way cannot be taken over: its routes and tasks lived in the
            // coordinator that went, and reports on routes this one never gave cannot be
            // placed. Granting nothing keeps every robot inside what it holds.
            if life.is_some()
                && latest
                    .iter()
                    .flatten()
                    .any(|r| r.route_version != 0 || r.k != 0 || r.held_to != 0)
            {
                return Err(Error::Protocol(
                    "the robots report routes of an earlier lifelong coordinator: a lifelong fleet under way cannot be taken over (its routes and tasks are not recovered); granting nothing".into(),
                ));
            }
            if let Some(rows) = rows.filter(|r| r.iter().any(|x| x.2.is_some())) {
                let k: Vec<usize> = rows.iter().map(|r| r.0).collect();
                let held: Vec<usize> = rows.iter().map(|r| r.1).collect();
                // A gone agent's robot stays where it is: its route ends with what it covers.
                let routes = (0..n)
                    .map(|i| match rows[i].2 {
                        Some(_) => ctx.table.route(i).to_vec(),
                        None => full_routes[i][..=held[i]].to_vec(),
                    })
                    .collect();
                let cut = Ctx::new(&map, routes, cfg.claims);
                let mut restored = match Claims::restore(&cut, &k, &held) {
                    Ok(r) => r,
                    Err(e) => {
                        // Holdings that overlap cannot all be true: a forged or stale report
                        // among them. Grant nothing on them (every robot stays inside what it
                        // holds), forget them and wait for fresh ones: the agents repeat theirs
                        // every half second.
                        rejected.note(
                            "coordinator",
                            format_args!("the robots' reported holdings cannot be restored ({e}): waiting for fresh reports"),
                        );
                        latest.iter_mut().for_each(|l| *l = None);
                        continue;
                    }
                };
                ctx = cut;
                for (i, r) in rows.iter().enumerate() {
                    if r.2.is_none() {
                        liveness.mark_gone(i as u32);
                        last[i] = held[i];
                        tracing::info!(
                            robot = i,
                            k = k[i],
                            held_to = held[i],
                            "agent gone before the restart: its robot is taken from where the sim shows it"
                        );
                    }
                }
                if held.iter().zip(&k).any(|(h, k)| h > k) || k.iter().any(|&k| k > 0) {
                    tracing::info!(robots = n, epoch = %epoch.get(), "restored what every robot holds");
                }
                groups = update(&ctx, &mut restored).groups;
                k_never = k.clone();
                claims = Some(restored);
                pose_sub = None;
                let reports: Vec<Progress> = latest.iter().flatten().copied().collect();
                next_step = reports.iter().map(|r| r.step).min().unwrap_or(0);
                pending.retain(|&step, _| step >= next_step);
                for r in &reports {
                    pending.entry(r.step).or_default().insert(r.robot, *r);
                    reported[r.robot as usize] = Some(r.step);
                }
            }
        }
        let Some(claims) = claims.as_mut() else {
            continue;
        };
        // What to decide now, in order: (step, its reports).
        let mut batches: Vec<(u64, BTreeMap<u32, Progress>)> = Vec::new();
        if cfg.realtime {
            // Each robot's newest report, as it came: nobody waits for anybody.
            let mut newest: BTreeMap<u32, Progress> = BTreeMap::new();
            for (_, row) in std::mem::take(&mut pending) {
                newest.extend(row);
            }
            let mut reports: Vec<Progress> = newest.into_values().collect();
            reports.sort_by_key(|p| (p.step, p.robot));
            batches.extend(
                reports
                    .into_iter()
                    .map(|p| (p.step, BTreeMap::from([(p.robot, p)]))),
            );
        } else {
            let mut step = next_step;
            while pending.range(step..).next().is_some()
                && complete(step, &reported, &liveness.dead)
            {
                batches.push((step, pending.remove(&step).unwrap_or_default()));
                step += 1;
            }
        }
        for (step, reports) in batches {
            if reports.is_empty() {
                next_step = next_step.max(step + 1);
                continue;
            }
            let started = Instant::now();
            let now_s = step as f64 * setup.dt_control_s;
            // A new step (at wall-clock pace, the first report of it): the lifelong fleet's
            // duties move on once per step.
            let new_step = step >= next_step;
            decision += 1;
            let mut seen_periods: Vec<(usize, u64)> = Vec::with_capacity(reports.len());
            for (&robot, p) in &reports {
                let i = robot as usize;
                let target = (p.k as usize).min(last[i]);
                let periods = decided_step[i].map_or(1, |d| step.saturating_sub(d).max(1));
                decided_step[i] = Some(step);
                seen_periods.push((i, periods));
                if let Some(l) = life.as_mut() {
                    if !l.current(p) {
                        continue;
                    }
                    let (k, held_to) = (l.fleet.claims().k(i), l.fleet.claims().held_to(i));
                    let fleet = &mut l.fleet;
                    match apply_crossings(k, held_to, i, target, periods, || {
                        fleet.cross(i).ok().map(|u| u.groups)
                    }) {
                        Ok(Some(c)) => {
                            groups = c.groups;
                            updates += c.updates;
                            l.crossed(now_s);
                        }
                        Ok(None) => {}
                        Err(why) => {
                            refused += 1;
                            rejected.note("coordinator", why);
                        }
                    }
                    continue;
                }
                match setup.method {
                    Method::Claim => match apply_crossings(
                        claims.k(i),
                        claims.held_to(i),
                        i,
                        target,
                        periods,
                        || {
                            claims.cross(&ctx, i).ok()?;
                            Some(update(&ctx, claims).groups)
                        },
                    ) {
                        Ok(Some(c)) => {
                            groups = c.groups;
                            updates += c.updates;
                            ask_version += 1;
                        }
                        Ok(None) => {}
                        Err(why) => {
                            refused += 1;
                            rejected.note("coordinator", why);
                        }
                    },
                    Method::Never => k_never[i] = k_never[i].max(target),
                }
            }
            // The run's time is [0, max_time_s): the sim's clock (a sum of ticks) may still
            // be a hair short of the limit at the step that reaches it, whose poses then come;
            // nothing is dispatched or done in that step, as in the in-process runner.
            let in_time = now_s < setup.max_time_s;
            if let Some(l) = life.as_mut().filter(|_| new_step && in_time) {
                for j in l.after_step(now_s, 1.0) {
                    last[j] = l.last(j);
                    bus.put(&keys.robot(j as u32, RobotTopic::Route), &l.route_msg(j))
                        .await?;
                }
                for st in l.take_statuses() {
                    put_json(&bus, &keys.task_status(st.task_id), &st).await;
                }
            }
            // In lockstep only: at wall-clock pace a one-shot run does not ask yet, since what
            // a hundred robots' requests cost the coordinator there is not measured (in process
            // it is far slower: docs/BENCHMARKS.md, "A hundred robots in process").
            if life.is_none()
                && setup.method == Method::Claim
                && cfg.claims.asks(n)
                && !cfg.realtime
                && in_time
            {
                // The in-process runner's rule on what the robots reported: one that has stood
                // at the closed exit of what it holds asks with the full search, the longest
                // wait first. A robot whose agent is gone gets nothing new.
                for &(i, periods) in &seen_periods {
                    let p = &reports[&(i as u32)];
                    let at_exit = crate::lifelong::stands_at_closed_exit(
                        &map,
                        ctx.table.route(i),
                        &interfaces[i],
                        (claims.k(i), claims.held_to(i)),
                        p.at_m,
                        p.v_mps,
                    );
                    exit_waits.observe(i, at_exit, periods as f64 * setup.dt_control_s);
                }
                let stuck = |i: usize| {
                    !liveness.dead.contains(&(i as u32))
                        && !claims.is_done(&ctx, i)
                        && !claims.can_move(i)
                };
                for i in exit_waits.asking(stuck) {
                    if exit_waits.may_ask(i, ask_version) {
                        let granted = claimnav_coordinator::nudge(&ctx, claims, i);
                        exit_waits.answered(i, granted, ask_version);
                        if granted {
                            ask_version += 1;
                            updates += 1;
                            groups = claimnav_coordinator::policy::groups(&ctx, claims);
                        }
                    }
                }
            }
            step_ms.push(started.elapsed().as_secs_f64() * 1e3);
            group_sum += match setup.method {
                Method::Claim => groups.iter().map(Vec::len).max().unwrap_or(1) as f64,
                Method::Never => 1.0,
            };
            group_steps += 1;
            for (&robot, p) in &reports {
                let i = robot as usize;
                grant_seq[i] += 1;
                let (v, cx, cl) = deciding(life.as_ref(), &ctx, claims, i);
                let g = grant_now(
                    v,
                    decision,
                    cx,
                    &heard,
                    cl,
                    &k_never,
                    &last,
                    grant_seq[i],
                    step,
                    p,
                );
                let g = told_share(cfg.realtime, &map, g, cx, &last_grant, |l| {
                    deciding(life.as_ref(), &ctx, claims, l).0
                });
                last_grant[i] = Some(g.clone());
                tracing::debug!(
                    robot,
                    step = g.step,
                    k = g.k,
                    held_to = g.held_to,
                    reported_k = p.k,
                    "granted: areas k..=held_to of its route (the claim policy's update after this step's crossings)"
                );
                bus.put(&keys.robot(robot, RobotTopic::Grant), &g).await?;
            }
            // The step's positions are for the next step's grants: a follower acts on its
            // leader's position of the step before, as in the in-process runner.
            for (&robot, p) in &reports {
                let slot = &mut heard[robot as usize];
                if slot.is_none_or(|(s, _)| p.step >= s) {
                    *slot = Some((p.step, p.at_m));
                }
            }
            next_step = next_step.max(step + 1);
        }
    }
    let gone: Vec<usize> = liveness.dead.iter().map(|&i| i as usize).collect();
    let (ctx, claims) = match life.as_ref() {
        Some(l) => (
            l.fleet.ctx().clone(),
            claims.map(|_| l.fleet.claims().clone()),
        ),
        None => (ctx, claims),
    };
    let robots = claims
        .as_ref()
        .map(|c| {
            let blocked = c.blocked_by(&ctx, &gone);
            (0..n)
                .map(|i| RobotEnd {
                    area: ctx.table.route(i)[c.k(i)].0,
                    held_to_area: ctx.table.route(i)[c.held_to(i)].0,
                    gone: gone.contains(&i),
                    needs_gone: blocked[i] == Blocked::Directly,
                    behind_gone: blocked[i] == Blocked::Behind,
                })
                .collect()
        })
        .unwrap_or_default();
    let (messages_sent, bytes_sent) = bus.sent();
    let report = CoordinatorReport {
        robots,
        largest_group_mean: (group_steps > 0).then(|| group_sum / group_steps as f64),
        updates,
        step_ms: step_ms.into_vec(),
        refused_reports: refused,
        cpu_s: cpu_time_s(),
        rss_max_mb: crate::transport::rss_max_mb(),
        messages_sent: messages_sent + 1,
        bytes_sent,
        faults_dropped: bus.injected().0,
        rejected_messages: rejected.count + refused,
        lifelong: life.as_ref().map(crate::lifelong::Life::report),
    };
    for _ in 0..3 {
        bus.put(&keys.coordinator_report(), &report).await?;
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    bus.close().await;
    Ok(report)
}

/// How long a new coordinator waits for the liveliness tokens before it counts a robot that
/// neither reports nor has a token as one whose agent is gone.
const ABSENT_AFTER: Duration = Duration::from_millis(1500);

/// The first and last index of `route` whose area the robot's disc overlaps at `pose`: what a
/// robot must be taken to hold when its agent cannot say (nothing else can be where it is).
fn footprint(
    map: &SemanticMap,
    route: &[claimnav_map::AreaId],
    pose: &Pose,
) -> Option<(usize, usize)> {
    let c = claimnav_map::Vec2::new(pose.x_m, pose.y_m);
    let mut on = route
        .iter()
        .enumerate()
        .filter(|(_, a)| {
            claimnav_map::geometry::disc_touches(
                &map.area(**a).polygon,
                c,
                robot::RADIUS_M + robot::FOOTPRINT_MARGIN_M,
            )
        })
        .map(|(q, _)| q);
    let first = on.next()?;
    Some((first, on.next_back().unwrap_or(first)))
}

/// How far ahead of the step being decided a progress report may be (10 min at 5 Hz): an agent
/// back from a partition reports the sim's current step; a step beyond this is forged.
const FUTURE_STEPS: u64 = 3000;

/// What robot `i`'s grant is decided on: a lifelong fleet's route version, context and claims,
/// or the one-shot run's (route version 0).
fn deciding<'a, 'm>(
    life: Option<&'a crate::lifelong::Life<'m>>,
    ctx: &'a Ctx<'m>,
    claims: &'a Claims,
    i: usize,
) -> (u32, &'a Ctx<'m>, &'a Claims) {
    match life {
        Some(l) => (l.version(i), l.fleet.ctx(), l.fleet.claims()),
        None => (0, ctx, claims),
    }
}

/// At wall-clock pace each robot is told the state of its own decision, so a leader may not be
/// told yet what makes a follower's share of its area one the sharing rule allows (that it
/// holds past the area). A follower is told the area it would share only once its leader's
/// newest grant — what the leader was told, on its current route — allows the share; until
/// then it is told one area less, and an answer after the leader's tells it the rest. Its
/// claims are unchanged (it is told less than it holds, never more), so what the robots have
/// been told is at every decision a state the sharing rule allows: what the safety monitor
/// checks. In lockstep (`realtime` false) every robot is told the same decision and `g` is
/// told as it is.
fn told_share(
    realtime: bool,
    map: &SemanticMap,
    g: Grant,
    ctx: &Ctx<'_>,
    told: &[Option<Grant>],
    route_version: impl Fn(usize) -> u32,
) -> Grant {
    let Some(l) = g.leader.map(|l| l.robot as usize).filter(|_| realtime) else {
        return g;
    };
    // Already in the shared area: it was told it at an earlier decision.
    if g.held_to <= g.k {
        return g;
    }
    let allowed = told
        .get(l)
        .and_then(Option::as_ref)
        .filter(|lt| lt.route_version == route_version(l))
        .is_some_and(|lt| {
            claimnav_map::follow::leads(
                map,
                ctx.table.route(l),
                lt.k as usize,
                lt.held_to as usize,
                ctx.table.route(g.robot as usize),
                g.held_to as usize,
            )
        });
    match allowed {
        true => g,
        false => Grant {
            held_to: g.held_to - 1,
            leader: None,
            ..g
        },
    }
}

/// Whether a progress report may be looked at: it names the robot whose key it came on, a
/// robot of the run, and a holding that fits its route (what a restore would be built from).
/// The reason otherwise, to be counted.
/// A new run's id: 128 random bits from the OS.
fn new_run_id() -> Result<u128> {
    let mut b = [0u8; 16];
    getrandom::fill(&mut b)
        .map_err(|e| Error::Protocol(format!("no randomness for the run's id: {e}")))?;
    Ok(u128::from_le_bytes(b))
}

/// The epoch a coordinator at `ours` that has granted nothing yet takes from the robots'
/// reports: `None` when they are of its own run (a fresh start), the run they name with the
/// next restart count when they all name another (this coordinator replaces one), refused
/// when they name different runs.
fn adopted_epoch(
    ours: Epoch,
    reported: impl Iterator<Item = Epoch>,
) -> Result<Option<Epoch>, String> {
    let mut theirs: Option<Epoch> = None;
    for e in reported {
        match theirs {
            None => theirs = Some(e),
            Some(t) if t.run != e.run => {
                return Err(format!(
                    "the robots report different runs ({t} and {e}): waiting for fresh reports"
                ));
            }
            Some(t) if e.restart > t.restart => theirs = Some(e),
            Some(_) => {}
        }
    }
    Ok(theirs.and_then(|t| {
        (t.run != ours.run || t.restart > ours.restart).then_some(Epoch {
            run: t.run,
            restart: t.restart.saturating_add(1),
        })
    }))
}

fn admit_progress(
    p: &Progress,
    from_key: Option<u32>,
    last: &[usize],
    stale: bool,
) -> Result<(), String> {
    if from_key != Some(p.robot) {
        return Err(format!(
            "progress of robot {} on the key of robot {from_key:?}",
            p.robot
        ));
    }
    let route_last = (!stale)
        .then(|| last.get(p.robot as usize).copied())
        .flatten();
    p.validate(last.len(), route_last)
}

/// What [`apply_crossings`] did: the groups after the last claim update, and how many updates.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Crossed {
    groups: Vec<Vec<usize>>,
    updates: u64,
}

/// Robot `i` reports being in area `target` of its route, `periods` control periods after
/// its last decided report: the crossings up to there, each followed by the claim update.
/// A robot cannot be beyond its grant, nor cross more than two areas per control period: such
/// a report is refused whole (the reason returned), so nothing it holds is released on its
/// word. `Ok(None)` when there was nothing to cross.
fn apply_crossings(
    k: usize,
    held_to: usize,
    i: usize,
    target: usize,
    periods: u64,
    mut cross: impl FnMut() -> Option<Vec<Vec<usize>>>,
) -> Result<Option<Crossed>, String> {
    if target > held_to || target as u64 > k as u64 + 2 * periods {
        return Err(format!(
            "robot {i} reports area index {target} (at {k}, held to {held_to}): refused"
        ));
    }
    let mut done = None;
    for _ in k..target {
        let Some(groups) = cross() else { break };
        let updates = done.as_ref().map_or(0, |d: &Crossed| d.updates) + 1;
        done = Some(Crossed { groups, updates });
    }
    Ok(done)
}

/// A task API payload as JSON text.
fn json(v: &impl serde::Serialize) -> String {
    serde_json::to_string(v).unwrap_or_else(|e| format!("{{\"error\":\"{e}\"}}"))
}

/// Publishes a task API payload (a lost status is not worth failing the run for).
async fn put_json(bus: &Bus, key: &str, v: &impl serde::Serialize) {
    if let Err(e) = bus.session.put(key, json(v)).await {
        tracing::warn!(key, error = %e, "could not publish a task status");
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use claimnav_map::AreaId;

    use super::*;
    use crate::test_maps::CORRIDOR;

    fn progress(robot: u32, k: u32, held_to: u32) -> Progress {
        Progress {
            step: 3,
            robot,
            seq: 1,
            k,
            held_to,
            arrived: false,
            at_m: [0.0, 0.0],
            v_mps: 0.0,
            route_version: 0,
            epoch: claimnav_protocol::msg::Epoch { run: 1, restart: 0 },
        }
    }

    /// A map with an area for several robots is refused at wall-clock pace with sharing on
    /// (the error names the file, the line and the area), and runs with sharing off or in
    /// lockstep.
    #[test]
    fn an_area_with_room_for_several_is_refused_at_wall_clock_pace_unless_sharing_is_off() {
        let cfg = |sharing, realtime| CoordinatorConfig {
            transport: Transport::default(),
            fleet: "test".into(),
            map_toml: include_str!("../../tests/maps/capacity.toml").into(),
            map_source: "capacity.toml".into(),
            robots: 2,
            seed: 24,
            method: Method::Claim,
            max_time_s: 60.0,
            dt_control_s: 0.2,
            claims: ClaimParams {
                sharing,
                ..ClaimParams::default()
            },
            lifelong: None,
            realtime,
        };
        let epoch = Epoch { run: 1, restart: 0 };
        let e = build_setup(&cfg(true, true), epoch)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("capacity.toml:")
                && e.contains("area \"W\" has capacity = 3")
                && e.contains("--sharing off"),
            "{e}"
        );
        let (_, setup) = build_setup(&cfg(false, true), epoch).unwrap();
        assert!(!setup.sharing);
        let (_, setup) = build_setup(&cfg(true, false), epoch).unwrap();
        assert!(setup.sharing);
    }

    /// A fresh coordinator keeps its run; a restarted one takes the robots' run with the next
    /// count; reports of different runs are refused.
    #[test]
    fn a_restarted_coordinator_takes_the_run_under_way() {
        let ours = Epoch { run: 5, restart: 0 };
        let run = |run, restart| Epoch { run, restart };
        assert_eq!(adopted_epoch(ours, [ours, ours].into_iter()), Ok(None));
        assert_eq!(
            adopted_epoch(ours, [run(9, 0), run(9, 2)].into_iter()),
            Ok(Some(run(9, 3)))
        );
        assert!(adopted_epoch(ours, [run(9, 0), run(8, 0)].into_iter()).is_err());
        assert_eq!(adopted_epoch(ours, std::iter::empty()), Ok(None));
    }

    /// A report on another robot's key, of a robot not in the run, or of a holding off its
    /// route is not looked at.
    #[test]
    fn forged_or_impossible_progress_is_not_admitted() {
        let last = [3, 3];
        assert!(admit_progress(&progress(0, 1, 2), Some(0), &last, false).is_ok());
        assert!(admit_progress(&progress(0, 1, 2), Some(1), &last, false).is_err());
        assert!(admit_progress(&progress(5, 0, 0), Some(5), &last, false).is_err());
        assert!(admit_progress(&progress(1, 2, 1), Some(1), &last, false).is_err());
        assert!(admit_progress(&progress(1, 0, 4), Some(1), &last, false).is_err());
    }

    /// Crossings are applied only within the grant and at a plausible pace; a report beyond
    /// either is refused whole and releases nothing.
    #[test]
    fn crossings_beyond_the_grant_or_too_fast_are_refused_whole() {
        let map = SemanticMap::from_toml_str(CORRIDOR, "corridor.toml").unwrap();
        let route: Vec<AreaId> = (0..4).map(AreaId).collect();
        let ctx = Ctx::new(&map, vec![route], ClaimParams::default());
        let mut claims = Claims::new(&ctx);
        update(&ctx, &mut claims);
        let held = claims.held_to(0);
        assert_eq!(held, 3, "a lone robot is granted its whole route");
        let apply = |claims: &mut Claims, target| {
            let (k, held_to) = (claims.k(0), claims.held_to(0));
            apply_crossings(k, held_to, 0, target, 1, || {
                claims.cross(&ctx, 0).ok()?;
                Some(update(&ctx, claims).groups)
            })
        };
        // Three areas in one period: refused, still in A.
        assert!(apply(&mut claims, 3).is_err());
        assert_eq!(claims.k(0), 0);
        // Two areas in one period: applied.
        let crossed = apply(&mut claims, 2).unwrap().unwrap();
        assert_eq!((claims.k(0), crossed.updates), (2, 2));
        // Nothing to cross: nothing done.
        assert_eq!(apply(&mut claims, 2).unwrap(), None);
    }
}
