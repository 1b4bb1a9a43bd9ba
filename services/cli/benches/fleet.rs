//! Robots in one process, each a sim node and a `qp` reactive node (the front circle, one
//! static sphere beside it), on one loopback router: the cost per robot and the tick's
//! timing as the fleet grows, in realtime and in lockstep.
//!
//! Layouts: `shared` is `zenarm up --robots r1,...,rN --only sim,reactive` itself
//! (`zenarm_cli::up::start`: every node on the router's one session, the sims on one
//! stepping thread); `session` is the same with a stepping thread per sim
//! (`sim.shared_thread = false`, what `zenarm up` did before); `own` puts every node on a
//! Zenoh session of its own (a deployment's nodes in processes of their own, what `zenarm
//! up` did before that), for comparison in the same run.
//!
//! Realtime: two Rust subscribers time the states, one on the router's session (`hub`:
//! in the nodes' process; with layouts `shared` and `session` it gets each state from the
//! sim's thread, with `own` one network hop away) and one on a client session of its own
//! (`client`: one hop further). For each configuration (layout, the sim's `spin_us`, its
//! `realtime_priority`, the number of robots) the bench runs the robots for a phase and
//! prints, per robot (up to 4) and in all: states received per second (the slowest
//! robot), the tick period at each subscriber (p50, p99, max, and the period error
//! |period - 1/240 s| at p99), tick gaps (a period above 1.5 ticks), the sim's own wake-up
//! latency (its status's `wake_late_us`), controller late ticks (states for which the
//! controller's target reached the hub subscriber after the next state, or never) and the
//! process's CPU (user + system from `/proc/self/stat`, in cores) with the sim threads'
//! (named `sim`, or `sims` for the shared one).
//!
//! Lockstep (`ZENARM_BENCH_MODE=lockstep`): ticks per second per robot and in all.
//!
//! ```text
//! cargo bench -p zenarm-cli --bench fleet
//! ZENARM_BENCH_ROBOTS=1,2,4,8,16,32 ZENARM_BENCH_LAYOUT=shared ZENARM_BENCH_SPIN_US=200 \
//!     ZENARM_BENCH_PRIORITY=0 ZENARM_BENCH_SECONDS=30 ZENARM_BENCH_MODE=realtime,lockstep \
//!     ZENARM_BENCH_CSV=fleet.csv ZENARM_BENCH_PLOT=assets/figures/fleet.png \
//!     cargo bench -p zenarm-cli --bench fleet
//! ```
//!
//! Defaults: 1 robot; layouts `own,session,shared`; spin 0 and 200 us; priority 0 (normal) and
//! 20 (SCHED_FIFO, when the process may); mode realtime; 15 s phases. With
//! `ZENARM_BENCH_CSV` every configuration's figures go to that file too, and with
//! `ZENARM_BENCH_PLOT` (layout `shared`, both modes) the curve is drawn there;
//! `ZENARM_BENCH_FROM_CSV=FILE` runs nothing and draws the rows of such a file (those of
//! the listed robots and spins).

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::time::{Duration, Instant};

use zenarm_cli::plots::FleetPoint;
use zenarm_cli::up;
use zenarm_config::{Config, ReactiveStrategy, TimeMode};
use zenarm_messages::{
    JointState, JointTarget, NodeStatus, ObstacleAction, ObstacleUpdate, Pose, Primitive, Shape,
    decode, encode, keys,
};
use zenarm_reactive::ReactiveNode;
use zenarm_runtime::{LoopbackNet, NodeSession, Shutdown, ZenohArgs};
use zenarm_sim::SimNode;
use zenoh::Wait;

fn err(e: zenoh::Error) -> anyhow::Error {
    anyhow::anyhow!("{e}")
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1]
}

fn list<T: std::str::FromStr>(var: &str, default: &str) -> anyhow::Result<Vec<T>> {
    std::env::var(var)
        .unwrap_or_else(|_| default.to_owned())
        .split(',')
        .map(|s| {
            s.trim()
                .parse::<T>()
                .map_err(|_| anyhow::anyhow!("{var}: cannot read {s:?}"))
        })
        .collect()
}

/// CPU time (user + system) of this process, or of its threads whose name is `comm`,
/// seconds, from procfs.
fn cpu_s(comm: Option<&str>) -> f64 {
    // utime and stime are fields 14 and 15 of stat, in clock ticks (100 per second on
    // Linux); the name (field 2) is in parentheses and may hold spaces.
    fn ticks(stat: &str) -> Option<f64> {
        let rest = &stat[stat.rfind(')')? + 2..];
        let fields: Vec<&str> = rest.split_whitespace().collect();
        let utime: f64 = fields.get(11)?.parse().ok()?;
        let stime: f64 = fields.get(12)?.parse().ok()?;
        Some((utime + stime) / 100.0)
    }
    match comm {
        None => std::fs::read_to_string("/proc/self/stat")
            .ok()
            .and_then(|s| ticks(&s))
            .unwrap_or(f64::NAN),
        Some(name) => std::fs::read_dir("/proc/self/task")
            .map(|tasks| {
                tasks
                    .flatten()
                    .filter(|t| {
                        std::fs::read_to_string(t.path().join("comm"))
                            .is_ok_and(|c| c.trim() == name)
                    })
                    .filter_map(|t| std::fs::read_to_string(t.path().join("stat")).ok())
                    .filter_map(|s| ticks(&s))
                    .sum()
            })
            .unwrap_or(f64::NAN),
    }
}

/// What the subscriber saw of one robot.
#[derive(Default)]
struct Seen {
    /// Arrival of each state, with its tick.
    states: Vec<(u64, Instant)>,
    /// First arrival of a target per tick.
    targets: HashMap<u64, Instant>,
    /// The sim's wake-up latency per tick, us.
    wake_late_us: Vec<f64>,
}

/// The front circle's task, as the shipped scenario defines it.
fn front_circle() -> anyhow::Result<zenarm_config::scenario::Task> {
    let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../config/scenarios/front-circle-free.toml");
    Ok(zenarm_config::scenario::Scenario::load(&file)?.task)
}

fn robot_config(spin_us: f64, priority: u8) -> anyhow::Result<Config> {
    let mut config = Config::default();
    config.sim.spin_us = spin_us;
    config.sim.realtime_priority = priority;
    config.reactive.strategy = ReactiveStrategy::Qp;
    config.reactive.task = Some(front_circle()?);
    config.validate()?;
    Ok(config)
}

/// One vantage point's figures over all robots.
struct Timing {
    periods: Vec<f64>,
    errors: Vec<f64>,
    gaps: usize,
    min_rate: f64,
}

fn timing(per_robot: &[&Vec<(u64, Instant)>], dt_ms: f64, elapsed: f64) -> Timing {
    let mut t = Timing {
        periods: Vec::new(),
        errors: Vec::new(),
        gaps: 0,
        min_rate: f64::INFINITY,
    };
    for states in per_robot {
        let periods: Vec<f64> = states
            .windows(2)
            .map(|w| (w[1].1 - w[0].1).as_secs_f64() * 1e3)
            .collect();
        t.gaps += periods.iter().filter(|p| **p > 1.5 * dt_ms).count();
        t.errors.extend(periods.iter().map(|p| (p - dt_ms).abs()));
        t.periods.extend(periods);
        t.min_rate = t.min_rate.min(states.len() as f64 / elapsed);
    }
    t.periods.sort_by(f64::total_cmp);
    t.errors.sort_by(f64::total_cmp);
    t
}

impl Timing {
    fn line(&self) -> String {
        format!(
            "{:.1} states/s (slowest), period p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms, error p99 {:.3} ms, gaps {}",
            self.min_rate,
            percentile(&self.periods, 0.5),
            percentile(&self.periods, 0.99),
            percentile(&self.periods, 1.0),
            percentile(&self.errors, 0.99),
            self.gaps,
        )
    }
}

/// What a subscriber's callback saw: the robot, what (a state, a target, a sim status),
/// its tick, the status's wake-up latency, when it arrived.
type Sighting = (String, Kind, u64, Option<f64>, Instant);

#[derive(Clone, Copy, PartialEq)]
enum Kind {
    State,
    Target,
    SimStatus,
}

/// Subscribes `session` to every robot's states (and, unless `states_only`, targets and
/// sim statuses), each sighting sent to `tx` while `recording`. The callbacks only send
/// on a channel: no lock a sim thread could wait on behind another thread.
fn subscribe(
    session: &zenoh::Session,
    tx: &Sender<Sighting>,
    recording: &Arc<AtomicBool>,
    states_only: bool,
) -> anyhow::Result<Vec<zenoh::pubsub::Subscriber<()>>> {
    let mut subscribers = Vec::new();
    let keys = [
        ("zenarm/*/sim/state", Kind::State),
        ("zenarm/*/cmd/reactive", Kind::Target),
        ("zenarm/*/status/sim", Kind::SimStatus),
    ];
    for (key, kind) in keys.into_iter().take(if states_only { 1 } else { 3 }) {
        let (tx, recording) = (tx.clone(), recording.clone());
        subscribers.push(
            session
                .declare_subscriber(key)
                .callback(move |sample| {
                    let now = Instant::now();
                    if !recording.load(Ordering::Relaxed) {
                        return;
                    }
                    let Some(robot) = sample.key_expr().as_str().split('/').nth(1) else {
                        return;
                    };
                    let bytes = sample.payload().to_bytes();
                    let seen = match kind {
                        Kind::State => decode::<JointState>(&bytes).ok().map(|s| (s.tick, None)),
                        Kind::Target => decode::<JointTarget>(&bytes).ok().map(|t| (t.tick, None)),
                        Kind::SimStatus => decode::<NodeStatus>(&bytes)
                            .ok()
                            .map(|s| (s.tick, s.wake_late_us)),
                    };
                    if let Some((tick, late)) = seen {
                        let _ = tx.send((robot.to_owned(), kind, tick, late, now));
                    }
                })
                .wait()
                .map_err(err)?,
        );
    }
    Ok(subscribers)
}

/// Every sighting in `rx` (its senders gone), by robot.
fn gather(rx: &Receiver<Sighting>, names: &[String]) -> HashMap<String, Seen> {
    let mut seen: HashMap<String, Seen> =
        names.iter().map(|n| (n.clone(), Seen::default())).collect();
    while let Ok((robot, kind, tick, late, at)) = rx.try_recv() {
        let Some(s) = seen.get_mut(&robot) else {
            continue;
        };
        match kind {
            Kind::State => s.states.push((tick, at)),
            Kind::Target => {
                s.targets.entry(tick).or_insert(at);
            }
            Kind::SimStatus => s.wake_late_us.extend(late),
        }
    }
    seen
}

struct Setup {
    mode: TimeMode,
    layout: &'static str,
    spin_us: f64,
    priority: u8,
    robots: usize,
    phase: Duration,
}

/// The nodes of one configuration, and how to reach them.
enum Nodes {
    /// `zenarm up`'s own supervisor and its hub.
    Up(up::Running, Shutdown),
    /// Every node on its own session, through `net`'s router.
    Own(
        LoopbackNet,
        Shutdown,
        Vec<std::thread::JoinHandle<Result<(), zenarm_runtime::NodeError>>>,
    ),
}

impl Nodes {
    fn hub(&self) -> anyhow::Result<&zenoh::Session> {
        match self {
            Nodes::Up(running, _) => running.hub().ok_or_else(|| anyhow::anyhow!("no hub")),
            Nodes::Own(net, _, _) => Ok(net.hub()),
        }
    }

    fn client(&self) -> anyhow::Result<zenoh::Session> {
        let endpoint = match self {
            Nodes::Up(running, _) => running
                .hub_endpoint()
                .ok_or_else(|| anyhow::anyhow!("no hub endpoint"))?
                .to_owned(),
            Nodes::Own(net, _, _) => net.endpoint().to_owned(),
        };
        zenarm_runtime::open(zenarm_runtime::loopback_config(
            "client",
            &[],
            &[&endpoint],
        )?)
    }

    fn stop(self) -> anyhow::Result<()> {
        match self {
            Nodes::Up(running, shutdown) => {
                shutdown.trigger();
                running.supervise(&shutdown)
            }
            Nodes::Own(_net, shutdown, threads) => {
                shutdown.trigger();
                for t in threads {
                    t.join().map_err(|_| anyhow::anyhow!("a node panicked"))??;
                }
                Ok(())
            }
        }
    }
}

fn start(setup: &Setup, config: &Config, names: &[String]) -> anyhow::Result<Nodes> {
    let mut config = config.clone();
    config.sim.mode = setup.mode;
    config.sim.shared_thread = setup.layout == "shared";
    if setup.layout != "own" {
        config.robot.fleet = names.to_vec();
        let shutdown = Shutdown::new();
        let zenoh = ZenohArgs {
            listen: vec!["tcp/127.0.0.1:0".into()],
            ..ZenohArgs::default()
        };
        let running = up::start(&config, &zenoh, &["sim", "reactive"], None, &shutdown)?;
        return Ok(Nodes::Up(running, shutdown));
    }
    let net = LoopbackNet::new()?;
    let shutdown = Shutdown::new();
    let mut threads = Vec::new();
    for name in names {
        let mut c = config.clone();
        c.robot.name = name.clone();
        threads.push(SimNode::new(&c)?.spawn(NodeSession::Own(net.session()?), shutdown.clone())?);
        threads.push(
            ReactiveNode::new(&c)?.spawn(NodeSession::Own(net.session()?), shutdown.clone())?,
        );
    }
    Ok(Nodes::Own(net, shutdown, threads))
}

fn run(setup: &Setup) -> anyhow::Result<Row> {
    let config = robot_config(setup.spin_us, setup.priority)?;
    let names: Vec<String> = (1..=setup.robots).map(|i| format!("r{i}")).collect();
    let nodes = start(setup, &config, &names)?;
    let client = nodes.client()?;
    for name in &names {
        for node in ["sim", "reactive"] {
            zenarm_runtime::wait_alive(
                &client,
                &keys::alive(name, node)?,
                Duration::from_secs(10),
            )?;
        }
    }
    // One sphere per robot, beside the circle (0.25 m from its centre, 0.1 m from it).
    for name in &names {
        let update = ObstacleUpdate {
            apply_at_tick: None,
            action: ObstacleAction::Set {
                pose: Pose::at([0.45, 0.40, 0.5]),
                shape: Some(Shape::Primitive(Primitive::Sphere { radius_m: 0.05 })),
            },
        };
        client
            .put(keys::obstacle(name, "s")?, encode(&update))
            .wait()
            .map_err(err)?;
    }
    let ((hub_tx, hub_rx), (client_tx, client_rx)) = (channel(), channel());
    let recording = Arc::new(AtomicBool::new(false));
    let _hub_subscribers = subscribe(nodes.hub()?, &hub_tx, &recording, false)?;
    // The client takes the states only: what it costs the hub to send them is in the
    // CPU figures.
    let _client_subscribers = subscribe(&client, &client_tx, &recording, true)?;
    drop((hub_tx, client_tx));
    std::thread::sleep(Duration::from_secs(2)); // the arms onto the circle, caches warm
    let sims_cpu = || cpu_s(Some("sim")) + cpu_s(Some("sims"));
    let (cpu0, sim_cpu0) = (cpu_s(None), sims_cpu());
    let start = Instant::now();
    recording.store(true, Ordering::Relaxed);
    std::thread::sleep(setup.phase);
    recording.store(false, Ordering::Relaxed);
    let elapsed = start.elapsed().as_secs_f64();
    let (cpu, sim_cpu) = (cpu_s(None) - cpu0, sims_cpu() - sim_cpu0);
    drop(_hub_subscribers);
    drop(_client_subscribers);
    let _ = client.close().wait();
    nodes.stop()?;

    let dt_ms = 1e3 / config.sim.rate_hz;
    let hub = gather(&hub_rx, &names);
    let far = gather(&client_rx, &names);
    let mut late_total = 0;
    let mut wake = Vec::new();
    for (i, name) in names.iter().enumerate() {
        let s = &hub[name];
        // A late tick: no target for it reached the subscriber before the next state.
        let late = s
            .states
            .windows(2)
            .filter(|w| s.targets.get(&w[0].0).is_none_or(|t| *t > w[1].1))
            .count();
        late_total += late;
        let mut w = s.wake_late_us.clone();
        w.sort_by(f64::total_cmp);
        if i < 4 {
            println!(
                "  {name}: hub: {}; client: {}; sim wake-up late p50 {:.0} us, p99 {:.0} us, max {:.0} us; controller late ticks {late}",
                timing(&[&s.states], dt_ms, elapsed).line(),
                timing(&[&far[name].states], dt_ms, elapsed).line(),
                percentile(&w, 0.5),
                percentile(&w, 0.99),
                percentile(&w, 1.0),
            );
        }
        wake.extend(w);
    }
    wake.sort_by(f64::total_cmp);
    let hub_all: Vec<&Vec<(u64, Instant)>> = names.iter().map(|n| &hub[n].states).collect();
    let far_all: Vec<&Vec<(u64, Instant)>> = names.iter().map(|n| &far[n].states).collect();
    let (near, remote) = (
        timing(&hub_all, dt_ms, elapsed),
        timing(&far_all, dt_ms, elapsed),
    );
    let layout = setup.layout;
    let total_ticks: usize = hub_all.iter().map(|s| s.len()).sum();
    let row = Row {
        mode: setup.mode,
        layout,
        spin_us: setup.spin_us,
        priority: setup.priority,
        robots: setup.robots,
        slowest_per_s: near.min_rate,
        total_per_s: total_ticks as f64 / elapsed,
        hub_error_p99_ms: percentile(&near.errors, 0.99),
        hub_max_ms: percentile(&near.periods, 1.0),
        client_p99_ms: percentile(&remote.periods, 0.99),
        client_error_p99_ms: percentile(&remote.errors, 0.99),
        client_max_ms: percentile(&remote.periods, 1.0),
        client_gaps: remote.gaps,
        late_ticks: late_total,
        cpu_cores: cpu / elapsed,
        sim_cpu_per_robot: sim_cpu / elapsed / setup.robots as f64,
    };
    match setup.mode {
        TimeMode::Realtime => println!(
            "realtime, layout {layout}, spin_us {}, priority {}, {} robots, {elapsed:.1} s:\n    hub: {}\n    client: {}\n    \
             sim wake-up late p50 {:.0} us, p99 {:.0} us, max {:.0} us; controller late ticks {late_total}; \
             CPU {:.3} cores ({:.3} per robot; sim threads {:.3} per robot)",
            setup.spin_us,
            setup.priority,
            setup.robots,
            near.line(),
            remote.line(),
            percentile(&wake, 0.5),
            percentile(&wake, 0.99),
            percentile(&wake, 1.0),
            row.cpu_cores,
            row.cpu_cores / setup.robots as f64,
            row.sim_cpu_per_robot,
        ),
        TimeMode::Lockstep => println!(
            "lockstep, layout {layout}, spin_us {}, {} robots, {elapsed:.1} s: {:.0} ticks/s in all, \
             the slowest robot {:.0} ticks/s; CPU {:.3} cores",
            setup.spin_us, setup.robots, row.total_per_s, row.slowest_per_s, row.cpu_cores,
        ),
    }
    Ok(row)
}

/// One configuration's figures, for the CSV and the plot.
struct Row {
    mode: TimeMode,
    layout: &'static str,
    spin_us: f64,
    priority: u8,
    robots: usize,
    slowest_per_s: f64,
    total_per_s: f64,
    hub_error_p99_ms: f64,
    hub_max_ms: f64,
    client_p99_ms: f64,
    client_error_p99_ms: f64,
    client_max_ms: f64,
    client_gaps: usize,
    late_ticks: usize,
    cpu_cores: f64,
    sim_cpu_per_robot: f64,
}

const CSV_HEADER: &str = "mode,layout,spin_us,priority,robots,slowest_ticks_per_s,total_ticks_per_s,\
hub_period_error_p99_ms,hub_period_max_ms,client_period_p99_ms,client_period_error_p99_ms,\
client_period_max_ms,client_gaps,controller_late_ticks,cpu_cores,sim_cpu_cores_per_robot";

/// The rows of a CSV written by this bench.
fn read_csv(text: &str) -> anyhow::Result<Vec<Row>> {
    let mut rows = Vec::new();
    for (n, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        anyhow::ensure!(f.len() == 16, "line {}: {} fields, not 16", n + 1, f.len());
        let num = |i: usize| -> anyhow::Result<f64> {
            f[i].parse::<f64>()
                .map_err(|_| anyhow::anyhow!("line {}: field {} is {:?}", n + 1, i + 1, f[i]))
        };
        rows.push(Row {
            mode: if f[0] == "lockstep" {
                TimeMode::Lockstep
            } else {
                TimeMode::Realtime
            },
            layout: match f[1] {
                "own" => "own",
                "session" => "session",
                _ => "shared",
            },
            spin_us: num(2)?,
            priority: num(3)? as u8,
            robots: num(4)? as usize,
            slowest_per_s: num(5)?,
            total_per_s: num(6)?,
            hub_error_p99_ms: num(7)?,
            hub_max_ms: num(8)?,
            client_p99_ms: num(9)?,
            client_error_p99_ms: num(10)?,
            client_max_ms: num(11)?,
            client_gaps: num(12)? as usize,
            late_ticks: num(13)? as usize,
            cpu_cores: num(14)?,
            sim_cpu_per_robot: num(15)?,
        });
    }
    Ok(rows)
}

impl Row {
    fn csv(&self) -> String {
        format!(
            "{},{},{},{},{},{:.1},{:.1},{:.3},{:.3},{:.3},{:.3},{:.3},{},{},{:.3},{:.4}",
            match self.mode {
                TimeMode::Realtime => "realtime",
                TimeMode::Lockstep => "lockstep",
            },
            self.layout,
            self.spin_us,
            self.priority,
            self.robots,
            self.slowest_per_s,
            self.total_per_s,
            self.hub_error_p99_ms,
            self.hub_max_ms,
            self.client_p99_ms,
            self.client_error_p99_ms,
            self.client_max_ms,
            self.client_gaps,
            self.late_ticks,
            self.cpu_cores,
            self.sim_cpu_per_robot,
        )
    }
}

fn main() -> anyhow::Result<()> {
    let robots: Vec<usize> = list("ZENARM_BENCH_ROBOTS", "1")?;
    let spins: Vec<f64> = list("ZENARM_BENCH_SPIN_US", "0,200")?;
    let priorities: Vec<u8> = list("ZENARM_BENCH_PRIORITY", "0,20")?;
    let layouts: Vec<String> = list("ZENARM_BENCH_LAYOUT", "own,session,shared")?;
    let modes: Vec<String> = list("ZENARM_BENCH_MODE", "realtime")?;
    let seconds: f64 = list::<f64>("ZENARM_BENCH_SECONDS", "15")?
        .first()
        .copied()
        .unwrap_or(15.0);
    let mut rows = Vec::new();
    // ZENARM_BENCH_FROM_CSV=FILE: no run, the rows of an earlier one (for the plot).
    if let Ok(path) = std::env::var("ZENARM_BENCH_FROM_CSV") {
        rows = read_csv(&std::fs::read_to_string(&path)?)?
            .into_iter()
            .filter(|r| spins.contains(&r.spin_us) && robots.contains(&r.robots))
            .collect();
    }
    let from_csv = !rows.is_empty();
    for mode in modes.iter().filter(|_| !from_csv) {
        let mode = match mode.as_str() {
            "realtime" => TimeMode::Realtime,
            "lockstep" => TimeMode::Lockstep,
            other => anyhow::bail!("ZENARM_BENCH_MODE: {other:?} is neither realtime nor lockstep"),
        };
        for &n in &robots {
            for layout in &layouts {
                let layout: &'static str = match layout.as_str() {
                    "own" => "own",
                    "session" => "session",
                    "shared" => "shared",
                    other => anyhow::bail!(
                        "ZENARM_BENCH_LAYOUT: {other:?} is none of own, session and shared"
                    ),
                };
                // Lockstep has no deadline: the priority does not apply.
                let priorities = match mode {
                    TimeMode::Realtime => priorities.clone(),
                    TimeMode::Lockstep => vec![0],
                };
                for &priority in &priorities {
                    for &spin_us in &spins {
                        rows.push(run(&Setup {
                            mode,
                            layout,
                            spin_us,
                            priority,
                            robots: n,
                            phase: Duration::from_secs_f64(seconds),
                        })?);
                    }
                }
            }
        }
    }
    if let (Ok(path), false) = (std::env::var("ZENARM_BENCH_CSV"), from_csv) {
        let mut text = String::from(CSV_HEADER);
        text.push('\n');
        for row in &rows {
            text.push_str(&row.csv());
            text.push('\n');
        }
        std::fs::write(&path, text)?;
        println!("figures written to {path}");
    }
    if let Ok(path) = std::env::var("ZENARM_BENCH_PLOT") {
        let point = |row: &Row| FleetPoint {
            robots: row.robots,
            realtime: matches!(row.mode, TimeMode::Realtime),
            cpu_per_robot_percent: 100.0 * row.cpu_cores / row.robots as f64,
            period_p99_ms: row.client_p99_ms,
            period_max_ms: row.client_max_ms,
            ticks_per_s_total: row.total_per_s,
        };
        let points: Vec<FleetPoint> = rows
            .iter()
            .filter(|r| r.layout == "shared")
            .map(point)
            .collect();
        let spins: Vec<String> = spins.iter().map(|s| format!("{s}")).collect();
        let setting = format!(
            "sim.spin_us {}, 2-core machine, subscriber one hop away",
            spins.join(" / ")
        );
        zenarm_cli::plots::fleet_curve(std::path::Path::new(&path), &setting, &points)?;
        println!("curve drawn in {path}");
    }
    Ok(())
}
