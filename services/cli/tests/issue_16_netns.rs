//! Issue 16, "a real network, not only loopback": every other multi-process test runs on
//! 127.0.0.1, where a link never goes down and the router is the only thing that can
//! fail. Here the hosts are Linux network namespaces joined by veth pairs (see
//! `netns/mod.rs`): a router host, a sim host, a controller host, an obstacle-client
//! host and an intruder host, each running the `zenarm` binary as a deployment would
//! (`ip netns exec <host> zenarm ...`), the router running the shipped mutual-TLS access
//! control (`config/zenoh/tls-router.json5`, certificates made for the run: see
//! [`Transport`]).
//!
//! Expected, each a check of this test:
//! 1. the arm tracks: the sim (`zenarm up --only sim`, realtime, certificate `sim`) and
//!    the reactive controller (`zenarm up --only reactive`, certificate `reactive`, a
//!    circle task from a config file) reach each other through the router over the veth
//!    links; an observer on the obstacle-client host (`viewer`) sees the flange go round
//!    the task's circle for 1.5 s; the obstacle client's obstacle (`zenarm obstacle add`
//!    as `obstacles`) reaches the sim;
//! 2. the intruder's every verb is refused: `zenarm obstacle add` without a certificate,
//!    or with a certificate of another CA, cannot connect (nor can a plain `tcp/`
//!    client); logged in as `obstacles`, its joint targets on `cmd/reactive` never reach
//!    anyone and its Pause on `sim/control` gets no reply (the sim keeps ticking);
//! 3. cutting the controller host's link (`ip link set r-ctl down` on the router host)
//!    makes the sim hold within its watchdog (`WatchdogHold` after 0.05 s of sim time,
//!    at most two ticks more), the arm stays put, and it resumes (`WatchdogResume`) once
//!    the link is up, and tracks again;
//!    after a cut longer than Zenoh's lease (12 s) too: the arm holds throughout, and
//!    when the link is back the controller's targets arrive again by themselves;
//! 4. the router's restart (SIGKILL, started again on the same addresses) is survived:
//!    the sim, the controller and the observer reconnect by themselves, the arm is
//!    commanded and tracks again;
//! 5. the recording of the run (`zenarm record` on the sim host, a client of the router
//!    as `viewer`, like every other client of this deployment: a recorder peered with
//!    the sim would bypass the router's access control) spans the link cut, the cut's
//!    `WatchdogHold` is in it, the router's restart costs one gap (the ticks published
//!    while the router was down, about 1 s: a client's samples have no other way to the
//!    recorder) and the recording goes on after it, and the recorder's summary counts
//!    every missing tick. Outside the restart the realtime sim's samples go with Zenoh's
//!    `Drop` congestion control, so a process that waits for the CPU loses some: where
//!    the machine can run the deployment in realtime the test allows only short, rare
//!    drops ([`MAX_DROP_TICKS`], [`DROP_BUDGET`]); on a machine too loaded for that it
//!    prints them (and where each was lost) instead. See [`QUEUE`] for what the shipped
//!    configs lack.
//!
//! Needs root (CI has it): where namespaces cannot be made the test says why and passes
//! as skipped. Every process has a log file in the scratch folder; on failure their
//! tails are printed and the folder is kept (also with `ZENARM_TEST_KEEP=1`).
//!
//! Seen here: during the 12 s cut neither side's 10 s lease closed the session; the
//! controller's session was replaced only after the link came back (the sim's
//! `ParticipantGone` and `ParticipantBack` follow the link's return by about 0.7 and
//! 1.6 s). The arm's safety does not wait for that: the watchdog holds it at once.
//!
//! The test binary doubles as the observer and the intruder: `netns_agent` (ignored in
//! normal runs) is run inside a namespace with `ZENARM_NETNS_AGENT` set, opens its Zenoh
//! session there and prints what it sees (or what it was refused) on stdout.

#[path = "netns/mod.rs"]
mod netns;
#[path = "common/tls.rs"]
mod tls;

use std::collections::BTreeSet;
use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use netns::{Lab, Lines, Proc, Scratch, in_ns};
use tls::{Ca, CertDir};
use zenarm_messages::{
    ControlRequest, Distances, JointState, JointTarget, SimEvent, SimEventKind, decode, encode,
    keys,
};
use zenoh::Wait;
use zenoh::query::QueryTarget;

const ROBOT: &str = "panda";
/// The router's port on each of its addresses. A fixed port is safe here: the router's
/// namespace is this run's own, nothing else listens in it, and the restarted router
/// must come back on the same address.
const PORT: u16 = 7447;
/// The task's circle (centre, radius, angular speed): one turn in about 3 s.
const CENTER: [f64; 3] = [0.45, 0.0, 0.5];
const RADIUS_M: f64 = 0.15;
const OMEGA_RAD_S: f64 = 2.0;
/// The intruder's joint targets carry this first joint angle, far from the task's.
const BOGUS_Q0: f64 = 2.5;
/// The sim's `sim.watchdog_s` (config default) and its tick.
const WATCHDOG_S: f64 = 0.05;
const DT_S: f64 = 1.0 / 240.0;
/// How long the controller's link stays cut, s (shorter than Zenoh's 10 s lease: the
/// session survives; what is tested is the hold and the resumption).
const CUT: Duration = Duration::from_secs(3);
/// The second cut, longer than Zenoh's lease (10 s by default).
const LONG_CUT: Duration = Duration::from_secs(12);
/// Outside the router's restart, the longest run of ticks the recording may miss (Zenoh
/// drops a realtime sample that waits over `wait_before_drop` for a free batch; see
/// [`QUEUE`]), and the share of the recording that may be missed so.
const MAX_DROP_TICKS: u64 = 12;
const DROP_BUDGET: f64 = 0.01;
/// The drops are only checked when the machine could run the deployment in realtime:
/// a load average under its CPU count when the test starts, and at most this many ticks
/// the sim finished late over the run (its `Overrun` count). On a machine too loaded
/// for that, what is lost follows the load, not the network (a wall-clock figure), and
/// is reported instead.
const MAX_OVERRUNS: u64 = 10;
/// The most any reconnection may take.
const RECONNECT: Duration = Duration::from_secs(30);

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn zenarm_bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_zenarm"))
}

/// How clients reach the router and prove who they are: the shipped mutual-TLS router
/// with its access control (`tls-router.json5`, `tls-client-<role>.json5`), with
/// certificates made for the run (`common/tls.rs`): the router's names its veth
/// addresses, each client's CN is its role. (For the ACL over plain TCP instead: the
/// `acl-*.json5` files, `tcp/` endpoints and a wrong password as the wrong credential.)
struct Transport {
    /// The certificates (removed with it).
    _certs: CertDir,
    /// Where the configs the processes use are written.
    dir: PathBuf,
    /// Whether the configs got the deeper transmit queue ([`QUEUE`]).
    deepened: bool,
}

/// Zenoh's transmit queue for data, in batches (its default is 2, its maximum 16).
/// The realtime sim publishes with `Drop` congestion control and `express` (each sample
/// its own batch), so with the default queue a sim or router whose transmit task waits
/// for the CPU for over a millisecond (`wait_before_drop`) drops samples. On a shared
/// 2-core machine at a load of 3 to 4, with the shipped configs (TCP + ACL), 9 runs in
/// 15 lost 1 to 9 ticks of the recording while every link was up; with 16, none in 5
/// runs (at loads over 4, with TLS, losses came back). The shipped configs do not set
/// it, so this test adds it to its copies (and uses the shipped files as they are once
/// they set a queue).
const QUEUE: u8 = 16;

impl Transport {
    fn tls(dir: &Path, router_ips: &[&str]) -> anyhow::Result<Self> {
        let certs = CertDir::new("netns", &["sim", "reactive", "viewer", "obstacles"])?;
        // The router's certificate names the addresses clients connect to (they check).
        let (cert, key) = certs.ca.issue("router", router_ips, true)?;
        certs.write("router.pem", &cert)?;
        certs.write("router-key.pem", &key)?;
        // The wrong credential: an obstacle client's certificate from another CA.
        let rogue = Ca::new("not the zenarm CA")?;
        certs.add_client("rogue-obstacles", &rogue, "obstacles")?;
        let mut deepened = false;
        let mut write = |name: &str, text: String| -> anyhow::Result<()> {
            let text = if text.contains("queue") {
                text
            } else {
                let tx = format!(
                    "    link: {{\n      tx: {{ queue: {{ size: {{ control: 2, real_time: 2, \
                     interactive_high: 2, interactive_low: 2, data_high: {QUEUE}, \
                     data: {QUEUE}, data_low: 2, background: 2 }} }} }},"
                );
                anyhow::ensure!(text.contains("    link: {"), "{name}: no transport link");
                deepened = true;
                text.replacen("    link: {", &tx, 1)
            };
            std::fs::write(dir.join(name), text)?;
            Ok(())
        };
        for role in ["router", "client-sim", "client-reactive", "client-viewer"] {
            let name = format!("tls-{role}.json5");
            write(
                &name,
                std::fs::read_to_string(certs.config(&root(), &name)?)?,
            )?;
        }
        let obstacles =
            std::fs::read_to_string(certs.config(&root(), "tls-client-obstacles.json5")?)?;
        write("tls-client-obstacles.json5", obstacles.clone())?;
        anyhow::ensure!(
            obstacles.contains("/obstacles.pem"),
            "obstacles.pem not named"
        );
        write(
            "wrong-obstacles.json5",
            obstacles.replace("/obstacles", "/rogue-obstacles"),
        )?;
        Ok(Self {
            _certs: certs,
            dir: dir.to_owned(),
            deepened,
        })
    }

    fn router_config(&self) -> PathBuf {
        self.dir.join("tls-router.json5")
    }

    fn client_config(&self, role: &str) -> PathBuf {
        self.dir.join(format!("tls-client-{role}.json5"))
    }

    /// An obstacle client's config with a certificate the router does not trust.
    fn wrong_credentials(&self) -> PathBuf {
        self.dir.join("wrong-obstacles.json5")
    }

    fn endpoint(&self, ip: &str) -> String {
        format!("tls/{ip}:{PORT}")
    }
}

/// The processes of the run, stopped in reverse start order when dropped (before the
/// namespaces go); their log tails are printed when the test failed.
struct Procs {
    list: Vec<Proc>,
    failed: bool,
}

impl Procs {
    fn add(&mut self, p: Proc) -> usize {
        self.list.push(p);
        self.list.len() - 1
    }

    fn print_tails(&self) {
        for p in &self.list {
            eprintln!(
                "----- {} ({}), last lines:\n{}",
                p.name,
                p.log.display(),
                p.tail(40)
            );
        }
    }
}

impl Drop for Procs {
    fn drop(&mut self) {
        if self.failed || std::thread::panicking() {
            self.print_tails();
        }
        while let Some(p) = self.list.pop() {
            drop(p);
        }
    }
}

/// `zenarm <args>` in namespace `ns`, run from the repository root (as the shipped
/// configs expect).
fn zenarm_in(ns: &str, args: &[&str]) -> Command {
    let mut c = in_ns(ns, &zenarm_bin());
    c.args(args).current_dir(root());
    c
}

/// The router on every link's router-side address; waits until it listens on all.
fn start_router(lab: &Lab, transport: &Transport, dir: &Path, n: usize) -> anyhow::Result<Proc> {
    let mut c = zenarm_in(&lab.router_ns, &["router", "--zenoh-config"]);
    c.arg(transport.router_config());
    for h in &lab.hosts {
        c.args(["--listen", &transport.endpoint(&h.router_ip)]);
    }
    let mut p = Proc::spawn(c, dir, &format!("router-{n}"))?;
    p.wait_log("listening on", lab.hosts.len(), Duration::from_secs(20))?;
    Ok(p)
}

/// What the observer prints, parsed.
#[derive(Debug, Clone, PartialEq)]
enum Seen {
    /// `S tick x y z`: a state and its flange position.
    State { tick: u64, flange: [f64; 3] },
    /// `C tick q0`: a joint target on cmd/reactive.
    Cmd { tick: u64, q0: f64 },
    /// `E tick kind`: a sim event.
    Event { tick: u64, kind: String },
    /// `D id,id`: the obstacles in the distances changed.
    Obstacles(Vec<String>),
}

fn parse(line: &str) -> Option<Seen> {
    let (tag, rest) = line.split_once(' ')?;
    let nums = |n: usize| -> Option<Vec<f64>> {
        let v: Vec<f64> = rest
            .split_whitespace()
            .map(str::parse)
            .collect::<Result<_, _>>()
            .ok()?;
        (v.len() == n).then_some(v)
    };
    match tag {
        "S" => {
            let v = nums(4)?;
            Some(Seen::State {
                tick: v[0] as u64,
                flange: [v[1], v[2], v[3]],
            })
        }
        "C" => {
            let v = nums(2)?;
            Some(Seen::Cmd {
                tick: v[0] as u64,
                q0: v[1],
            })
        }
        "E" => {
            let (tick, kind) = rest.split_once(' ')?;
            Some(Seen::Event {
                tick: tick.parse().ok()?,
                kind: kind.to_owned(),
            })
        }
        "D" => Some(Seen::Obstacles(
            rest.split(',')
                .filter(|s| !s.is_empty())
                .map(str::to_owned)
                .collect(),
        )),
        _ => None,
    }
}

/// The observer's stream, parsed.
struct Observer {
    lines: Lines,
}

impl Observer {
    /// Waits up to `timeout` for something `pick` accepts; returns its index and value.
    fn until<T>(
        &mut self,
        what: &str,
        timeout: Duration,
        mut pick: impl FnMut(&Seen) -> Option<T>,
    ) -> anyhow::Result<(usize, T)> {
        self.lines
            .until(timeout, |l| parse(l).as_ref().and_then(&mut pick))
            .map_err(|e| anyhow::anyhow!("the observer: {what}: {e}"))
    }

    /// Everything parsed from index `from` on.
    fn since(&self, from: usize) -> Vec<Seen> {
        self.lines.seen[from.min(self.lines.seen.len())..]
            .iter()
            .filter_map(|l| parse(l))
            .collect()
    }

    fn mark(&mut self) -> usize {
        self.lines.drain();
        self.lines.seen.len()
    }

    /// The latest state tick seen so far.
    fn last_tick(&mut self) -> Option<u64> {
        self.lines.drain();
        self.lines.seen.iter().rev().find_map(|l| match parse(l) {
            Some(Seen::State { tick, .. }) => Some(tick),
            _ => None,
        })
    }
}

fn states(seen: &[Seen]) -> Vec<(u64, [f64; 3])> {
    seen.iter()
        .filter_map(|s| match s {
            Seen::State { tick, flange } => Some((*tick, *flange)),
            _ => None,
        })
        .collect()
}

/// Whether the flange is on the task's circle (within 2 cm of it).
fn on_circle(p: &[f64; 3]) -> bool {
    let r = (p[0] - CENTER[0]).hypot(p[1] - CENTER[1]);
    (r - RADIUS_M).abs() < 0.02 && (p[2] - CENTER[2]).abs() < 0.02
}

/// Waits for the flange to be on the circle for 1.5 s in a row (360 states), going round
/// it (more than 2 rad of the circle covered), with no watchdog hold meanwhile.
fn wait_tracking(obs: &mut Observer, timeout: Duration) -> anyhow::Result<()> {
    let mut run: Vec<[f64; 3]> = Vec::new();
    let mut last_hold = None;
    obs.until("the flange tracking the circle", timeout, |s| {
        match s {
            Seen::State { flange, .. } if on_circle(flange) => run.push(*flange),
            Seen::State { .. } => run.clear(),
            Seen::Event { kind, .. } if kind.starts_with("WatchdogHold") => {
                last_hold = Some(kind.clone());
                run.clear();
            }
            _ => {}
        }
        if run.len() < 360 {
            return None;
        }
        // The angle swept, unwrapped along the run.
        let angle = |p: &[f64; 3]| (p[1] - CENTER[1]).atan2(p[0] - CENTER[0]);
        let mut swept = 0.0;
        for w in run.windows(2) {
            let mut d = angle(&w[1]) - angle(&w[0]);
            if d > std::f64::consts::PI {
                d -= 2.0 * std::f64::consts::PI;
            } else if d < -std::f64::consts::PI {
                d += 2.0 * std::f64::consts::PI;
            }
            swept += d;
        }
        (swept.abs() > 2.0).then_some(())
    })
    .map_err(|e| anyhow::anyhow!("{e} (last hold while waiting: {last_hold:?})"))?;
    Ok(())
}

/// The `silent_s` of a `WatchdogHold { source: "reactive", silent_s: .. }` event's text.
fn hold_silent_s(kind: &str) -> Option<f64> {
    if !kind.starts_with("WatchdogHold") || !kind.contains("\"reactive\"") {
        return None;
    }
    let s = kind.split("silent_s: ").nth(1)?;
    s.trim_end_matches([' ', '}']).parse().ok()
}

fn is_resume(kind: &str) -> bool {
    kind.starts_with("WatchdogResume") && kind.contains("\"reactive\"")
}

/// Runs `command` to its end (at most `timeout`), returning its status and log.
fn run_to_end(
    command: Command,
    dir: &Path,
    name: &str,
    timeout: Duration,
) -> anyhow::Result<(Option<std::process::ExitStatus>, String)> {
    let mut p = Proc::spawn(command, dir, name)?;
    let status = p.wait(timeout);
    Ok((status, p.log_text()))
}

#[test]
fn hosts_on_a_real_network_track_refuse_intruders_and_survive_cuts_and_restarts()
-> anyhow::Result<()> {
    let lab = match Lab::new("zn", &["sim", "ctl", "obs", "intr"]) {
        Ok(lab) => lab,
        Err(why) => {
            eprintln!("SKIPPED issue_16_netns: {why}");
            return Ok(());
        }
    };
    let mut scratch = Scratch::new("netns")?;
    let mut procs = Procs {
        list: Vec::new(),
        failed: false,
    };
    let result = run(&lab, &scratch.path, &mut procs);
    if result.is_err() {
        procs.failed = true;
        scratch.keep = true;
    }
    drop(procs);
    result
}

/// The 1-minute load average (`/proc/loadavg`; 0 where it cannot be read).
fn load_average() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|l| l.parse().ok()))
        .unwrap_or(0.0)
}

fn run(lab: &Lab, dir: &Path, procs: &mut Procs) -> anyhow::Result<()> {
    let started = Instant::now();
    let load_at_start = load_average();
    let router_ips: Vec<&str> = lab.hosts.iter().map(|h| h.router_ip.as_str()).collect();
    let transport = Transport::tls(dir, &router_ips)?;
    eprintln!(
        "hosts: {:?}; configs: the shipped TLS + ACL ones{}",
        lab.hosts.iter().map(|h| &h.ns).collect::<Vec<_>>(),
        if transport.deepened {
            format!(" with a transmit queue of {QUEUE} batches")
        } else {
            String::new()
        }
    );
    let (sim_host, ctl_host, obs_host, intr_host) = (
        lab.host("sim").clone(),
        lab.host("ctl").clone(),
        lab.host("obs").clone(),
        lab.host("intr").clone(),
    );
    let router_of = |h: &netns::Host| transport.endpoint(&h.router_ip);
    let config = dir.join("zenarm.toml");
    std::fs::write(
        &config,
        format!(
            "[reactive]\ntask = {{ kind = \"circle\", center = {CENTER:?}, radius_m = {RADIUS_M}, \
             omega_rad_s = {OMEGA_RAD_S}, normal = [0.0, 0.0, 1.0], phase_rad = 0.0 }}\n"
        ),
    )?;
    let config = config.to_string_lossy().into_owned();
    let client = |role: &str| transport.client_config(role).to_string_lossy().into_owned();

    // ---- The deployment: router, sim, observer, recorder, controller.
    let router = procs.add(start_router(lab, &transport, dir, 1)?);
    procs.add(Proc::spawn(
        zenarm_in(
            &sim_host.ns,
            &[
                "up",
                "--only",
                "sim",
                "--mode",
                "realtime",
                "--config",
                &config,
                "--zenoh-config",
                &client("sim"),
                "--connect",
                &router_of(&sim_host),
            ],
        ),
        dir,
        "sim",
    )?);
    let (observer, lines) = Proc::spawn_lines(
        agent(
            &obs_host.ns,
            "observer",
            &router_of(&obs_host),
            &transport.client_config("viewer"),
        ),
        dir,
        "observer",
    )?;
    procs.add(observer);
    let mut obs = Observer { lines };
    obs.lines
        .until(Duration::from_secs(30), |l| (l == "READY").then_some(()))
        .map_err(|e| anyhow::anyhow!("the observer never connected: {e}"))?;
    obs.until("a first state", Duration::from_secs(30), |s| {
        matches!(s, Seen::State { .. }).then_some(())
    })?;
    let recording = dir.join("run.mcap");
    let recorder = procs.add(Proc::spawn(
        zenarm_in(
            &sim_host.ns,
            &[
                "record",
                "--zenoh-config",
                &client("viewer"),
                "--connect",
                &router_of(&sim_host),
                "--out",
                &recording.to_string_lossy(),
            ],
        ),
        dir,
        "recorder",
    )?);
    procs.list[recorder].wait_log("recording robot", 1, Duration::from_secs(30))?;
    procs.add(Proc::spawn(
        zenarm_in(
            &ctl_host.ns,
            &[
                "up",
                "--only",
                "reactive",
                "--config",
                &config,
                "--zenoh-config",
                &client("reactive"),
                "--connect",
                &router_of(&ctl_host),
            ],
        ),
        dir,
        "controller",
    )?);

    // ---- 1. The arm tracks the circle over the veth links.
    obs.until(
        "the controller's first target",
        Duration::from_secs(30),
        |s| matches!(s, Seen::Cmd { .. }).then_some(()),
    )?;
    wait_tracking(&mut obs, Duration::from_secs(30))?;
    eprintln!("tracking after {:.1} s", started.elapsed().as_secs_f64());
    // The obstacle client's obstacle reaches the sim (far from the arm's circle).
    let (status, log) = run_to_end(
        zenarm_in(
            &obs_host.ns,
            &[
                "obstacle",
                "--zenoh-config",
                &client("obstacles"),
                "--connect",
                &router_of(&obs_host),
                "add",
                "far-ball",
                "--sphere",
                "0.05",
                "--at",
                "0.0",
                "0.8",
                "0.3",
            ],
        ),
        dir,
        "obstacle-client",
        Duration::from_secs(30),
    )?;
    anyhow::ensure!(
        status.is_some_and(|s| s.success()),
        "the obstacle client failed ({status:?}): {log}"
    );
    obs.until("far-ball in the distances", Duration::from_secs(10), |s| {
        matches!(s, Seen::Obstacles(ids) if ids.iter().any(|i| i == "far-ball")).then_some(())
    })?;

    // ---- 2. The intruder. Without a certificate, and with one of another CA, the CLI
    // cannot connect (and its obstacle never appears).
    let nobody = run_to_end(
        zenarm_in(
            &intr_host.ns,
            &[
                "obstacle",
                "--zenoh-mode",
                "client",
                "--connect",
                &router_of(&intr_host),
                "add",
                "intruder-ball",
                "--sphere",
                "0.05",
                "--at",
                "0.5",
                "0.0",
                "0.5",
            ],
        ),
        dir,
        "intruder-anonymous",
        Duration::from_secs(30),
    )?;
    anyhow::ensure!(
        nobody.0.is_some_and(|s| !s.success()),
        "an obstacle client without credentials: {:?}: {}",
        nobody.0,
        nobody.1
    );
    let wrong = transport.wrong_credentials();
    let wrong = run_to_end(
        zenarm_in(
            &intr_host.ns,
            &[
                "obstacle",
                "--zenoh-config",
                &wrong.to_string_lossy(),
                "--connect",
                &router_of(&intr_host),
                "add",
                "intruder-ball",
                "--sphere",
                "0.05",
                "--at",
                "0.5",
                "0.0",
                "0.5",
            ],
        ),
        dir,
        "intruder-rogue-certificate",
        Duration::from_secs(30),
    )?;
    anyhow::ensure!(
        wrong.0.is_some_and(|s| !s.success()),
        "an obstacle client with another CA's certificate: {:?}: {}",
        wrong.0,
        wrong.1
    );
    // Logged in as an obstacle client: joint targets and a Pause.
    let before_intruder = obs.mark();
    let tick_before = obs.last_tick().unwrap_or(0);
    let mut intruder = agent(
        &intr_host.ns,
        "intruder",
        &router_of(&intr_host),
        &transport.client_config("obstacles"),
    );
    intruder.env("ZENARM_NETNS_WRONG", transport.wrong_credentials());
    let (intruder, mut intruder_lines) = Proc::spawn_lines(intruder, dir, "intruder")?;
    procs.add(intruder);
    let mut report = Vec::new();
    intruder_lines
        .until(Duration::from_secs(60), |l| {
            report.push(l.to_owned());
            (l == "DONE").then_some(())
        })
        .map_err(|e| anyhow::anyhow!("the intruder agent: {e}: {report:?}"))?;
    for wanted in [
        "ANON refused",
        "PLAIN refused",
        "WRONG refused",
        "LOGIN ok",
        "PAUSE replies 0",
    ] {
        anyhow::ensure!(
            report.iter().any(|l| l == wanted),
            "the intruder: wanted {wanted:?}, it said {report:?}"
        );
    }
    // The sim kept ticking (no Pause) and no bogus target reached anyone.
    obs.until(
        "the sim ticking on after the intruder",
        Duration::from_secs(10),
        |s| matches!(s, Seen::State { tick, .. } if *tick > tick_before + 240).then_some(()),
    )?;
    obs.lines.gather(Duration::from_millis(300));
    for s in obs.since(before_intruder) {
        match s {
            Seen::Cmd { q0, .. } if (q0 - BOGUS_Q0).abs() < 1e-9 => {
                anyhow::bail!("an intruder's target arrived on cmd/reactive")
            }
            Seen::Obstacles(ids) if ids.iter().any(|i| i == "intruder-ball") => {
                anyhow::bail!("the intruder's obstacle reached the sim")
            }
            // (A bogus target applied within the limits shows as a C line above; one
            // beyond them would be clamped.)
            Seen::Event { kind, .. } if kind.starts_with("CommandClamped") => {
                anyhow::bail!("during the intruder's attempts: {kind}")
            }
            _ => {}
        }
    }

    // ---- 3. The controller's link is cut: the sim holds within its watchdog, and
    // resumes when the link is back.
    let before_cut = obs.mark();
    let last_cmd_before_cut = obs
        .since(0)
        .iter()
        .rev()
        .find_map(|s| match s {
            Seen::Cmd { tick, .. } => Some(*tick),
            _ => None,
        })
        .unwrap_or(0);
    lab.set_link("ctl", false)?;
    let cut_at = Instant::now();
    let (hold_index, (hold_tick, silent_s)) = obs.until(
        "a WatchdogHold after the cut",
        Duration::from_secs(10),
        |s| match s {
            Seen::Event { tick, kind } => hold_silent_s(kind).map(|x| (*tick, x)),
            _ => None,
        },
    )?;
    anyhow::ensure!(
        (WATCHDOG_S..=WATCHDOG_S + 2.0 * DT_S + 1e-9).contains(&silent_s),
        "the hold came after {silent_s} s of sim time (watchdog {WATCHDOG_S} s)"
    );
    anyhow::ensure!(
        hold_tick > last_cmd_before_cut,
        "hold at tick {hold_tick}, before the last target {last_cmd_before_cut}"
    );
    // The arm holds while the link is down, and the sim ticks on.
    std::thread::sleep(CUT.saturating_sub(cut_at.elapsed()));
    obs.lines.drain();
    let held = states(&obs.since(hold_index + 1));
    anyhow::ensure!(
        held.len() > 240,
        "{} states while the link was cut",
        held.len()
    );
    // (The first ticks after the hold still brake to a stop.)
    let settled = &held[held.len() / 4..];
    let spread = settled
        .iter()
        .map(|(_, p)| {
            let q = settled[0].1;
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
        })
        .fold(0.0, f64::max);
    anyhow::ensure!(
        spread < 0.005,
        "the flange moved {spread} m while held (link cut)"
    );
    lab.set_link("ctl", true)?;
    let restored_at = Instant::now();
    let mut during_cut = Vec::new();
    obs.until(
        "WatchdogResume after the link is back",
        RECONNECT,
        |s| match s {
            Seen::Event { kind, .. } if is_resume(kind) => Some(()),
            Seen::Event { kind, .. } => {
                during_cut.push(kind.clone());
                None
            }
            _ => None,
        },
    )
    .map_err(|e| anyhow::anyhow!("{e}; events meanwhile: {during_cut:?}"))?;
    eprintln!(
        "link cut for {:.1} s: hold after {silent_s:.4} s of sim time, resumed {:.2} s after \
         the link came back; events between: {during_cut:?}",
        (restored_at - cut_at).as_secs_f64(),
        restored_at.elapsed().as_secs_f64()
    );
    wait_tracking(&mut obs, RECONNECT)?;
    let cut_window = states(&obs.since(before_cut));
    let (cut_first, cut_last) = (
        cut_window.first().map_or(0, |s| s.0),
        cut_window.last().map_or(0, |s| s.0),
    );

    // ---- 3b. A cut longer than Zenoh's lease (10 s): the sim holds the arm all along,
    // and once the link is back the controller's targets arrive again by themselves
    // (over the same session or a new one) and the arm tracks.
    let before_long_cut = obs.mark();
    lab.set_link("ctl", false)?;
    obs.until(
        "a WatchdogHold after the long cut",
        Duration::from_secs(10),
        |s| matches!(s, Seen::Event { kind, .. } if hold_silent_s(kind).is_some()).then_some(()),
    )?;
    obs.lines.gather(LONG_CUT);
    let long_cut_events: Vec<String> = obs
        .since(before_long_cut)
        .into_iter()
        .filter_map(|s| match s {
            Seen::Event { kind, .. } if !kind.starts_with("Overrun") => Some(kind),
            _ => None,
        })
        .collect();
    anyhow::ensure!(
        !long_cut_events.iter().any(|k| is_resume(k)),
        "the sim resumed while the controller's link was cut: {long_cut_events:?}"
    );
    lab.set_link("ctl", true)?;
    let long_restored_at = Instant::now();
    obs.until("WatchdogResume after the long cut", RECONNECT, |s| {
        matches!(s, Seen::Event { kind, .. } if is_resume(kind)).then_some(())
    })?;
    let resumed_after = long_restored_at.elapsed();
    wait_tracking(&mut obs, RECONNECT)?;
    eprintln!(
        "long cut ({:.0} s): resumed {:.1} s after the link came back; events during the cut: \
         {long_cut_events:?}",
        LONG_CUT.as_secs_f64(),
        resumed_after.as_secs_f64()
    );

    // ---- 4. The router restarts; everyone reconnects and the arm is commanded again.
    let tick_at_kill = obs.last_tick().unwrap_or(0);
    anyhow::ensure!(
        procs.list[router]
            .stop("KILL", Duration::from_secs(5))
            .is_some(),
        "the router did not die"
    );
    let killed_at = Instant::now();
    let before_restart = obs.mark();
    procs.add(start_router(lab, &transport, dir, 2)?);
    let (_, first_after) = obs.until(
        "states after the router's restart",
        RECONNECT,
        |s| match s {
            Seen::State { tick, .. } if *tick > tick_at_kill => Some(*tick),
            _ => None,
        },
    )?;
    obs.until(
        "the controller's targets after the router's restart",
        RECONNECT,
        |s| matches!(s, Seen::Cmd { tick, .. } if *tick > first_after).then_some(()),
    )?;
    wait_tracking(&mut obs, RECONNECT)?;
    let recovered_tick = obs.last_tick().unwrap_or(0);
    let restart_events: Vec<String> = obs
        .since(before_restart)
        .into_iter()
        .filter_map(|s| match s {
            Seen::Event { kind, .. } => Some(kind),
            _ => None,
        })
        .collect();
    eprintln!(
        "router restart: tracking again {:.1} s after the kill; events seen: {restart_events:?}",
        killed_at.elapsed().as_secs_f64()
    );

    // ---- 5. The recording: stop the recorder (SIGINT lets it finish the file).
    std::thread::sleep(Duration::from_secs(1));
    let status = procs.list[recorder].stop("INT", Duration::from_secs(30));
    anyhow::ensure!(
        status.is_some_and(|s| s.success()),
        "the recorder ended with {status:?}"
    );
    let bytes = std::fs::read(&recording)?;
    let (raw, truncated) = zenarm_recorder::replay::read_raw(&bytes)?;
    anyhow::ensure!(
        truncated.is_none(),
        "the recording ends early: {truncated:?}"
    );
    let state_key = keys::state(ROBOT)?;
    let mut ticks: Vec<u64> = raw
        .iter()
        .filter(|m| m.key == state_key)
        .map(|m| decode::<JointState>(&m.payload).map(|s| s.tick))
        .collect::<Result<_, _>>()?;
    ticks.dedup();
    anyhow::ensure!(!ticks.is_empty(), "no states recorded");
    let gaps: Vec<(u64, u64)> = ticks
        .windows(2)
        .filter(|w| w[1] != w[0] + 1)
        .map(|w| (w[0], w[1]))
        .collect();
    eprintln!(
        "recorded ticks {}..={} ({} states); gaps {gaps:?}; the observer's last tick before \
         the kill {tick_at_kill}, first after the restart {first_after}",
        ticks[0],
        ticks[ticks.len() - 1],
        ticks.len()
    );
    // Contiguous from the start to the router's kill, the link cut included.
    anyhow::ensure!(
        ticks[0] < cut_first && ticks.contains(&cut_last),
        "the recording ({}..={}) does not span the link cut ({cut_first}..={cut_last})",
        ticks[0],
        ticks[ticks.len() - 1]
    );
    // The router's downtime costs what was published while it was down (and a sample
    // in flight at the kill, or dropped as everyone reconnects: within a tenth of a
    // second of either end)...
    let is_restart =
        |&(a, _): &(u64, u64)| a + 24 >= tick_at_kill && a < first_after.saturating_add(24);
    let restart_lost: u64 = gaps
        .iter()
        .filter(|g| is_restart(g))
        .map(|&(a, b)| b - a - 1)
        .sum();
    eprintln!(
        "the router's restart lost {restart_lost} ticks of the recording ({:.2} s)",
        restart_lost as f64 * DT_S
    );
    // ...and otherwise only what Zenoh's Drop congestion control sheds when a process
    // waits for the CPU: short (under MAX_DROP_TICKS) and rare (under DROP_BUDGET of the
    // recording). A link cut that stalled the router, or a recorder that fell behind,
    // loses far more. Each is attributed: also missing at the observer, it was dropped
    // before the router's fan-out (the sim's or the router's ingress side); else on the
    // way to the recorder.
    let observed: BTreeSet<u64> = states(&obs.since(0)).iter().map(|s| s.0).collect();
    let drops: Vec<String> = gaps
        .iter()
        .filter(|g| !is_restart(g))
        .map(|&(a, b)| {
            let upstream = (a + 1..b).all(|t| !observed.contains(&t));
            format!(
                "{}..={} ({})",
                a + 1,
                b - 1,
                if upstream {
                    "also missed by the observer"
                } else {
                    "on the way to the recorder"
                }
            )
        })
        .collect();
    let dropped: u64 = gaps
        .iter()
        .filter(|g| !is_restart(g))
        .map(|&(a, b)| b - a - 1)
        .sum();
    let span = ticks[ticks.len() - 1] - ticks[0] + 1;
    // The sim's own count of the ticks it finished late (its Overrun events): the
    // machine's load, which the drops follow.
    let events_key = keys::events(ROBOT)?;
    let recorded_events: Vec<SimEvent> = raw
        .iter()
        .filter(|m| m.key == events_key)
        .filter_map(|m| decode(&m.payload).ok())
        .collect();
    let overruns = recorded_events
        .iter()
        .filter_map(|e| match e.kind {
            SimEventKind::Overrun { total, .. } => Some(total),
            _ => None,
        })
        .max()
        .unwrap_or(0);
    eprintln!(
        "ticks dropped outside the restart: {dropped} of {span}: {drops:?}; the sim finished \
         {overruns} ticks late"
    );
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    if overruns > MAX_OVERRUNS || load_at_start > cpus as f64 {
        eprintln!(
            "NOT CHECKED: the drops. The machine was too loaded for a realtime run: a load of \
             {load_at_start} on {cpus} CPUs before the test's processes started (at most \
             {cpus}), {overruns} ticks the sim finished late (at most {MAX_OVERRUNS})"
        );
    } else {
        anyhow::ensure!(
            gaps.iter()
                .filter(|g| !is_restart(g))
                .all(|&(a, b)| b - a - 1 <= MAX_DROP_TICKS),
            "a gap of more than {MAX_DROP_TICKS} ticks outside the router's restart: {drops:?}"
        );
        anyhow::ensure!(
            (dropped as f64) <= DROP_BUDGET * span as f64,
            "{dropped} of {span} ticks dropped outside the router's restart: {drops:?}"
        );
    }
    // The recorder knows what it lost: its summary counts every missing tick.
    let missed: u64 = gaps.iter().map(|&(a, b)| b - a - 1).sum();
    let summary = procs.list[recorder].log_text();
    let counted = if missed == 0 {
        !summary.contains("never arrived")
    } else {
        summary.contains(&format!("the states of {missed} ticks never arrived"))
    };
    anyhow::ensure!(
        counted,
        "the recorder's summary does not count the {missed} missing ticks: {summary}"
    );
    // ...and the recording goes on after the restart.
    anyhow::ensure!(
        ticks[ticks.len() - 1] >= recovered_tick,
        "the recording ends at tick {}, before the run recovered ({recovered_tick})",
        ticks[ticks.len() - 1]
    );
    // The events of the cut are in the recording too.
    anyhow::ensure!(
        recorded_events
            .iter()
            .any(|e| e.tick == hold_tick && matches!(e.kind, SimEventKind::WatchdogHold { .. })),
        "the cut's WatchdogHold (tick {hold_tick}) is not in the recording"
    );
    eprintln!(
        "recorder summary: {}",
        summary.lines().take(2).collect::<Vec<_>>().join(" / ")
    );
    eprintln!("the test took {:.1} s", started.elapsed().as_secs_f64());
    Ok(())
}

/// This test binary run in namespace `ns` as the agent `what`, logged in at
/// `endpoint` with the client config `config`.
fn agent(ns: &str, what: &str, endpoint: &str, config: &Path) -> Command {
    let exe = std::env::current_exe().unwrap_or_else(|_| PathBuf::from("/proc/self/exe"));
    let mut c = in_ns(ns, &exe);
    c.args([
        "netns_agent",
        "--exact",
        "--ignored",
        "--nocapture",
        "--test-threads=1",
        "--quiet",
    ])
    .env("ZENARM_NETNS_AGENT", what)
    .env("ZENARM_NETNS_ENDPOINT", endpoint)
    .env("ZENARM_NETNS_CONFIG", config);
    c
}

fn client_config(config: &Path, endpoint: &str) -> anyhow::Result<zenoh::Config> {
    let mut c = zenoh::Config::from_file(config)
        .map_err(|e| anyhow::anyhow!("{}: {e}", config.display()))?;
    c.insert_json5("connect/endpoints", &format!("[{endpoint:?}]"))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(c)
}

fn session(config: &Path, endpoint: &str) -> anyhow::Result<zenoh::Session> {
    zenarm_runtime::open(client_config(config, endpoint)?)
}

/// The observer and the intruder, inside their namespaces (see the module's header);
/// without `ZENARM_NETNS_AGENT` it does nothing.
#[test]
#[ignore = "run by hosts_on_a_real_network_... inside a network namespace"]
fn netns_agent() -> anyhow::Result<()> {
    let (Ok(what), Ok(endpoint), Ok(config)) = (
        std::env::var("ZENARM_NETNS_AGENT"),
        std::env::var("ZENARM_NETNS_ENDPOINT"),
        std::env::var("ZENARM_NETNS_CONFIG"),
    ) else {
        return Ok(());
    };
    let config = PathBuf::from(config);
    match what.as_str() {
        "observer" => observe(&config, &endpoint),
        "intruder" => intrude(&config, &endpoint),
        other => anyhow::bail!("no agent {other:?}"),
    }
}

/// Prints the sim's states, events and obstacles and the targets on cmd/reactive until
/// stdin closes (or 10 minutes).
fn observe(config: &Path, endpoint: &str) -> anyhow::Result<()> {
    let s = session(config, endpoint)?;
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    let subscribe = |key: String, f: fn(&[u8]) -> Option<String>| {
        let tx = tx.clone();
        s.declare_subscriber(key)
            .callback(move |sample| {
                if let Some(line) = f(&sample.payload().to_bytes()) {
                    let _ = tx.send(line);
                }
            })
            .wait()
            .map_err(|e| anyhow::anyhow!("subscribe: {e}"))
    };
    let _states = subscribe(keys::state(ROBOT)?, |b| {
        decode::<JointState>(b).ok().map(|s| {
            let p = s.flange.position;
            format!("S {} {} {} {}", s.tick, p[0], p[1], p[2])
        })
    })?;
    let _cmds = subscribe(keys::cmd(ROBOT, "reactive")?, |b| {
        decode::<JointTarget>(b)
            .ok()
            .map(|t| format!("C {} {}", t.tick, t.q.first().copied().unwrap_or(f64::NAN)))
    })?;
    let _events = subscribe(keys::events(ROBOT)?, |b| {
        decode::<SimEvent>(b)
            .ok()
            .map(|e| format!("E {} {:?}", e.tick, e.kind))
    })?;
    let _distances = subscribe(keys::distances(ROBOT)?, |b| {
        decode::<Distances>(b).ok().map(|d| {
            let ids: Vec<&str> = d.obstacles.iter().map(|o| o.obstacle_id.as_str()).collect();
            format!("D {}", ids.join(","))
        })
    })?;
    drop(tx);
    let (eof_tx, eof_rx) = std::sync::mpsc::channel::<()>();
    std::thread::spawn(move || {
        let _ = std::io::stdin().read_to_end(&mut Vec::new());
        let _ = eof_tx.send(());
    });
    println!("READY");
    let deadline = Instant::now() + Duration::from_secs(600);
    let mut obstacles = None;
    while Instant::now() < deadline && eof_rx.try_recv().is_err() {
        match rx.recv_timeout(Duration::from_millis(100)) {
            Ok(line) => {
                if line.starts_with("D ") {
                    if obstacles.as_ref() == Some(&line) {
                        continue;
                    }
                    obstacles = Some(line.clone());
                }
                println!("{line}");
            }
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
            Err(_) => break,
        }
    }
    Ok(())
}

/// Tries what an intruder would and prints each outcome: `ANON refused|connected` (no
/// certificate, over TLS), `PLAIN refused|connected` (plain `tcp/` on the TLS port),
/// `WRONG refused|connected` (the config of `ZENARM_NETNS_WRONG`: a certificate of
/// another CA), then logged in with `config`: `LOGIN ok`, its joint targets on
/// `cmd/reactive`, `PAUSE replies <n>` for its Pause on `sim/control`; then `DONE`.
fn intrude(config: &Path, endpoint: &str) -> anyhow::Result<()> {
    let outcome = |c: anyhow::Result<zenoh::Config>| {
        if c.and_then(zenarm_runtime::open).is_ok() {
            "connected"
        } else {
            "refused"
        }
    };
    println!(
        "ANON {}",
        outcome(zenarm_runtime::loopback_config("client", &[], &[endpoint]))
    );
    let plain = endpoint.replacen("tls/", "tcp/", 1);
    println!(
        "PLAIN {}",
        outcome(zenarm_runtime::loopback_config("client", &[], &[&plain]))
    );
    let wrong = std::env::var("ZENARM_NETNS_WRONG").map(PathBuf::from)?;
    println!("WRONG {}", outcome(client_config(&wrong, endpoint)));
    let s = session(config, endpoint)?;
    println!("LOGIN ok");
    let key = keys::cmd(ROBOT, "reactive")?;
    let start = Instant::now();
    let mut tick = 0;
    while start.elapsed() < Duration::from_secs(1) {
        tick += 1;
        let target = JointTarget {
            tick,
            q: vec![BOGUS_Q0, 1.0, 2.0, -0.5, 2.0, 3.0, 2.0],
            qd: None,
        };
        let _ = s.put(key.clone(), encode(&target)).wait();
        std::thread::sleep(Duration::from_millis(4));
    }
    let replies = s
        .get(keys::control(ROBOT)?)
        .payload(encode(&ControlRequest::Pause))
        .target(QueryTarget::All)
        .timeout(Duration::from_secs(2))
        .wait()
        .map_err(|e| anyhow::anyhow!("get: {e}"))?;
    let mut answered = 0;
    while let Ok(Some(reply)) = replies.recv_timeout(Duration::from_secs(5)) {
        if reply.result().is_ok() {
            answered += 1;
        }
    }
    println!("PAUSE replies {answered}");
    println!("DONE");
    Ok(())
}
