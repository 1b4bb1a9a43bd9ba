//! Issue 16, item 3: the access control left the controls open. Under the old
//! `config/zenoh/acl-router.json5` every logged-in role could query `zenarm/**` (an
//! obstacle client's Pause was answered `Done`, and it could ask the optimizer for a
//! plan), the controller rule let either controller publish on every `cmd/**`,
//! `status/**` and `alive/**` (one controller could pose as the other), and no rule
//! admitted `reactive/goal`.
//!
//! Expected: each role does only what its row in `config/zenoh/README.md` allows. A
//! router process runs the shipped ACL, the sim is its own process logged in as `sim`,
//! and the test logs in one client per role. For each role and verb (put or delete,
//! query, queryable, liveliness token) an allowed and a denied case, each observed at a
//! receiver logged in as `viewer`: a denied put never arrives while the same session's
//! allowed put does, a denied query gets no reply (the router closes it at once), a
//! denied queryable is never asked, a denied token is never seen. Every failed case is
//! collected and reported together, so one run shows every hole.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use zenarm_messages::{
    ControlReply, ControlRequest, FlangeGoal, JointState, JointTarget, ObstacleAction,
    ObstacleUpdate, Pose, Primitive, Shape, decode, encode, keys,
};
use zenarm_tests::Inbox;
use zenoh::Wait;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::query::{QueryTarget, Reply};
use zenoh::sample::{Locality, Sample, SampleKind};

const ROBOT: &str = "panda";
/// The most a denied query may wait for a reply that must not come (the router closes a
/// denied query at once; this only bounds the test if it did not).
const DENIED_QUERY_WAIT: Duration = Duration::from_millis(1500);
/// After the last allowed message has arrived, how long a denied one still gets to show
/// up (it would arrive within milliseconds if the router let it through).
const SETTLE: Duration = Duration::from_millis(500);

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn zenarm() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_zenarm"));
    c.current_dir(root()); // the router's dictionary path is relative to the repository
    c
}

/// A child process stopped (SIGINT, then SIGKILL after 5 s) and reaped when dropped, so a
/// failing assertion never leaves a router or a sim behind.
struct Process(Child);

impl Drop for Process {
    fn drop(&mut self) {
        let _ = Command::new("kill")
            .args(["-INT", &self.0.id().to_string()])
            .status();
        let deadline = Instant::now() + Duration::from_secs(5);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.0.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The ACL router on a port the OS picks; returns it and its loopback locator.
fn start_router() -> anyhow::Result<(Process, String)> {
    let mut child = zenarm()
        .args(["router", "--zenoh-config", "config/zenoh/acl-router.json5"])
        .args(["--listen", "tcp/127.0.0.1:0"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()?;
    let stdout = child.stdout.take();
    let router = Process(child);
    let mut line = String::new();
    BufReader::new(stdout.ok_or_else(|| anyhow::anyhow!("router stdout"))?).read_line(&mut line)?;
    let endpoint = line
        .trim()
        .strip_prefix("listening on ")
        .ok_or_else(|| anyhow::anyhow!("router said {line:?}"))?
        .to_owned();
    Ok((router, endpoint))
}

/// A client session logged in as `role` (`config/zenoh/acl-client-<role>.json5`).
fn login(role: &str, endpoint: &str) -> anyhow::Result<zenoh::Session> {
    login_with(role, endpoint, None)
}

/// As [`login`], with the password replaced when `password` is given.
fn login_with(
    role: &str,
    endpoint: &str,
    password: Option<&str>,
) -> anyhow::Result<zenoh::Session> {
    let file = format!("acl-client-{role}.json5");
    let mut config = zenoh::Config::from_file(root().join("config/zenoh").join(&file))
        .map_err(|e| anyhow::anyhow!("{file}: {e}"))?;
    config
        .insert_json5("connect/endpoints", &format!("[{endpoint:?}]"))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    if let Some(p) = password {
        config
            .insert_json5("transport/auth/usrpwd/password", &format!("{p:?}"))
            .map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    zenarm_runtime::open(config)
}

/// A sample the test sent: its attachment names the case.
#[derive(Debug, Clone, PartialEq)]
struct Tagged {
    key: String,
    kind: SampleKind,
    tag: String,
}

/// The viewer's `zenarm/**` subscriber and the tagged samples it has seen so far.
struct Receiver {
    subscriber: Subscriber<FifoChannelHandler<Sample>>,
    seen: Vec<Tagged>,
}

impl Receiver {
    /// Reads samples until `done` holds for the tagged ones seen (true) or `timeout`
    /// passes (false).
    fn gather(&mut self, timeout: Duration, done: impl Fn(&[Tagged]) -> bool) -> bool {
        let deadline = Instant::now() + timeout;
        loop {
            if done(&self.seen) {
                return true;
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return false;
            }
            match self.subscriber.recv_timeout(left) {
                Ok(Some(sample)) => {
                    if let Some(tag) = sample.attachment().and_then(|a| a.try_to_string().ok()) {
                        self.seen.push(Tagged {
                            key: sample.key_expr().as_str().to_owned(),
                            kind: sample.kind(),
                            tag: tag.into_owned(),
                        });
                    }
                }
                Ok(None) => {}
                Err(_) => return false,
            }
        }
    }

    fn has(&self, tag: &str) -> bool {
        self.seen.iter().any(|t| t.tag == tag)
    }
}

/// One put or delete by a role, and whether the router must let it through.
struct Publication {
    role: &'static str,
    key: String,
    delete: bool,
    allowed: bool,
}

impl Publication {
    fn tag(&self) -> String {
        let verb = if self.delete { "delete" } else { "put" };
        format!("{} {verb} {}", self.role, self.key)
    }
}

/// A plausible payload for `key` (what a real client would send there).
fn payload_for(key: &str) -> Vec<u8> {
    if key.contains("/cmd/") {
        encode(&JointTarget {
            tick: 0,
            q: vec![0.0, -0.5, 0.0, -2.0, 0.0, 1.5, 0.8],
            qd: None,
        })
    } else if key.contains("/obstacles/") {
        encode(&ObstacleUpdate {
            apply_at_tick: None,
            action: ObstacleAction::Set {
                pose: Pose::at([0.6, 0.5, 0.9]),
                shape: Some(Shape::Primitive(Primitive::Sphere { radius_m: 0.02 })),
            },
        })
    } else if key.ends_with("/reactive/goal") {
        encode(&FlangeGoal {
            position: [0.4, 0.0, 0.5],
            velocity: [0.0; 3],
        })
    } else {
        key.as_bytes().to_vec()
    }
}

/// Sends a query with `payload` to every matching queryable.
fn ask(
    session: &zenoh::Session,
    key: &str,
    payload: Vec<u8>,
    timeout: Duration,
) -> anyhow::Result<FifoChannelHandler<Reply>> {
    session
        .get(key)
        .payload(payload)
        .target(QueryTarget::All)
        .timeout(timeout)
        .wait()
        .map_err(|e| anyhow::anyhow!("get {key}: {e}"))
}

/// Every reply until the query is over: the payloads of the good ones, and the errors.
fn answers(replies: &FifoChannelHandler<Reply>) -> (Vec<Vec<u8>>, Vec<String>) {
    let (mut ok, mut errors) = (Vec::new(), Vec::new());
    // Bounded: the query's own timeout closes the channel; 10 s is a backstop.
    while let Ok(Some(reply)) = replies.recv_timeout(Duration::from_secs(10)) {
        match reply.result() {
            Ok(sample) => ok.push(sample.payload().to_bytes().into_owned()),
            Err(e) => errors.push(
                e.payload()
                    .try_to_string()
                    .map(|s| s.into_owned())
                    .unwrap_or_else(|_| "<binary error>".to_owned()),
            ),
        }
    }
    (ok, errors)
}

/// The control replies among `payloads`, or a description of what was not one.
fn control_replies(payloads: &[Vec<u8>]) -> Vec<Result<ControlReply, String>> {
    payloads
        .iter()
        .map(|p| {
            decode::<ControlReply>(p)
                .map_err(|_| format!("not a ControlReply: {:?}", String::from_utf8_lossy(p)))
        })
        .collect()
}

/// Keys of the liveliness tokens alive under `zenarm/<robot>/alive/*` now.
fn alive_now(session: &zenoh::Session) -> anyhow::Result<Vec<String>> {
    let replies = session
        .liveliness()
        .get(keys::alive_all(ROBOT)?)
        .timeout(Duration::from_secs(1))
        .wait()
        .map_err(|e| anyhow::anyhow!("liveliness get: {e}"))?;
    let mut out = Vec::new();
    while let Ok(Some(reply)) = replies.recv_timeout(Duration::from_secs(5)) {
        if let Ok(sample) = reply.result() {
            out.push(sample.key_expr().as_str().to_owned());
        }
    }
    out.sort();
    out.dedup();
    Ok(out)
}

#[test]
fn each_role_may_do_only_what_its_row_allows() -> anyhow::Result<()> {
    let (_router, endpoint) = start_router()?;
    let _sim = Process(
        zenarm()
            .args(["up", "--only", "sim", "--zenoh-config"])
            .arg("config/zenoh/acl-client-sim.json5")
            .args(["--connect", &endpoint])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()?,
    );
    let mut holes: Vec<String> = Vec::new();

    // Who may not connect at all.
    let anonymous =
        zenarm_runtime::loopback_config("client", &[], &[&endpoint]).map(zenarm_runtime::open);
    if matches!(anonymous, Ok(Ok(_))) {
        holes.push("a session without credentials connected".into());
    }
    if login_with("viewer", &endpoint, Some("not-the-password")).is_ok() {
        holes.push("a session with a wrong password connected".into());
    }

    // The receiver, and a second viewer session as the viewer under test: a session's
    // own puts, tokens and queryables reach its own subscribers and queries locally,
    // never through the router, so the one observing must not be one acting.
    let watcher = login("viewer", &endpoint)?;
    let viewer = login("viewer", &endpoint)?;
    let sim = login("sim", &endpoint)?;
    let reactive = login("reactive", &endpoint)?;
    let optimizer = login("optimizer", &endpoint)?;
    let operator = login("operator", &endpoint)?;
    let obstacles = login("obstacles", &endpoint)?;
    let goal = login("goal", &endpoint)?;
    let session_of = |role: &str| match role {
        "viewer" => &viewer,
        "sim" => &sim,
        "reactive" => &reactive,
        "optimizer" => &optimizer,
        "operator" => &operator,
        "obstacles" => &obstacles,
        "goal" => &goal,
        other => panic!("no session for the role {other:?}"),
    };

    // The watching viewer subscribes (allowed): to everything, and to the sim's states.
    let mut receiver = Receiver {
        subscriber: watcher
            .declare_subscriber("zenarm/**")
            .with(zenoh::handlers::FifoChannel::new(100_000))
            .wait()
            .map_err(|e| anyhow::anyhow!("subscribe: {e}"))?,
        seen: Vec::new(),
    };
    let states: Inbox<JointState> = Inbox::new(&watcher, &keys::state(ROBOT)?)?;
    let alive_events = watcher
        .liveliness()
        .declare_subscriber(keys::alive_all(ROBOT)?)
        .with(zenoh::handlers::FifoChannel::new(1000))
        .wait()
        .map_err(|e| anyhow::anyhow!("liveliness subscribe: {e}"))?;
    // The real sim came up under its role: its token and its states reach the viewer.
    zenarm_tests::wait_alive(&watcher, ROBOT, "sim", Duration::from_secs(20))?;
    states.next(Duration::from_secs(10))?;

    // Impostor queryables, declared before any query: an obstacle client answering the
    // sim's control, the reactive controller answering plan requests.
    let impostor = |session: &zenoh::Session, key: String| {
        session
            .declare_queryable(key)
            .allowed_origin(Locality::Remote) // not its own session's queries
            .callback(|query| {
                let _ = query
                    .reply(query.key_expr().clone(), b"impostor".to_vec())
                    .wait();
            })
            .wait()
            .map_err(|e| anyhow::anyhow!("declare queryable: {e}"))
    };
    let _fake_control = impostor(&obstacles, keys::control(ROBOT)?)?;
    let _fake_planner = impostor(&reactive, keys::plan(ROBOT)?)?;

    // ---- Puts and deletes. Per session the denied ones go first, so that the allowed
    // one arriving shows the router has handled them.
    let k = |f: fn(&str) -> Result<String, keys::KeyError>| f(ROBOT);
    let cmd = |s: &str| keys::cmd(ROBOT, s);
    let status = |s: &str| keys::status(ROBOT, s);
    let obstacle = |s: &str| keys::obstacle(ROBOT, s);
    let put = |role, key: String, allowed| Publication {
        role,
        key,
        delete: false,
        allowed,
    };
    let delete = |role, key: String, allowed| Publication {
        role,
        key,
        delete: true,
        allowed,
    };
    let publications = vec![
        // sim: its own outputs only (its states are the allowed case, seen above).
        put("sim", cmd("reactive")?, false),
        put("sim", obstacle("sim-ball")?, false),
        put("sim", status("sim")?, true),
        // reactive: its own cmd and status, never the optimizer's, never a wildcard.
        put("reactive", cmd("optimizer")?, false),
        put("reactive", status("optimizer")?, false),
        put("reactive", format!("zenarm/{ROBOT}/cmd/*"), false),
        put("reactive", "zenarm/**".to_owned(), false),
        put("reactive", k(keys::trajectory)?, false),
        put("reactive", k(keys::reactive_goal)?, false),
        put("reactive", cmd("reactive")?, true),
        put("reactive", status("reactive")?, true),
        // optimizer: its own cmd, status and trajectory, never the reactive's or the sim's.
        put("optimizer", cmd("reactive")?, false),
        put("optimizer", status("reactive")?, false),
        put("optimizer", k(keys::state)?, false),
        put("optimizer", cmd("optimizer")?, true),
        put("optimizer", status("optimizer")?, true),
        put("optimizer", k(keys::trajectory)?, true),
        // operator: queries only.
        put("operator", cmd("reactive")?, false),
        put("operator", obstacle("operator-ball")?, false),
        // obstacle clients: obstacles only.
        put("obstacles", cmd("reactive")?, false),
        put("obstacles", k(keys::reactive_goal)?, false),
        put("obstacles", k(keys::state)?, false),
        put("obstacles", obstacle("acl-ball")?, true),
        delete("obstacles", obstacle("acl-ball")?, true),
        // goal clients: the reactive goal only.
        put("goal", cmd("reactive")?, false),
        put("goal", obstacle("goal-ball")?, false),
        put("goal", k(keys::reactive_goal)?, true),
        // viewers: nothing.
        put("viewer", cmd("reactive")?, false),
        put("viewer", obstacle("viewer-ball")?, false),
        put("viewer", k(keys::reactive_goal)?, false),
        delete("viewer", obstacle("acl-ball")?, false),
    ];
    for p in &publications {
        let session = session_of(p.role);
        let tag = p.tag();
        let sent = if p.delete {
            session.delete(p.key.clone()).attachment(tag.clone()).wait()
        } else {
            session
                .put(p.key.clone(), payload_for(&p.key))
                .attachment(tag.clone())
                .wait()
        };
        // A refusal at the sender is as good as one at the router; note it only.
        if let Err(e) = sent {
            eprintln!("{tag}: refused locally: {e}");
        }
    }
    let allowed_tags: Vec<String> = publications
        .iter()
        .filter(|p| p.allowed)
        .map(Publication::tag)
        .collect();
    receiver.gather(Duration::from_secs(10), |seen| {
        allowed_tags
            .iter()
            .all(|t| seen.iter().any(|s| &s.tag == t))
    });
    receiver.gather(SETTLE, |_| false);
    for p in &publications {
        let tag = p.tag();
        match (p.allowed, receiver.has(&tag)) {
            (true, false) => holes.push(format!("allowed {tag} never arrived")),
            (false, true) => holes.push(format!("denied {tag} arrived")),
            _ => {}
        }
    }
    if let Some(t) = receiver
        .seen
        .iter()
        .find(|t| t.tag == "obstacles delete zenarm/panda/obstacles/acl-ball")
        && t.kind != SampleKind::Delete
    {
        holes.push(format!(
            "the obstacle client's delete arrived as {:?}",
            t.kind
        ));
    }

    // ---- Queries on sim/control and optimizer/plan that must get no reply. They run
    // together; the router closes each denied one at once.
    let _ = states.drain();
    let (_, before) = states.next(Duration::from_secs(5))?;
    let control_key = k(keys::control)?;
    let plan_key = k(keys::plan)?;
    let denied_queries: Vec<(&str, String, &str, Vec<u8>)> = vec![
        (
            "obstacles",
            control_key.clone(),
            "Pause",
            encode(&ControlRequest::Pause),
        ),
        (
            "obstacles",
            control_key.clone(),
            "Reset",
            encode(&ControlRequest::Reset { q: None }),
        ),
        (
            "reactive",
            control_key.clone(),
            "SelectSource optimizer",
            encode(&ControlRequest::SelectSource {
                source: "optimizer".into(),
            }),
        ),
        (
            "goal",
            control_key.clone(),
            "Step",
            encode(&ControlRequest::Step { ticks: 1 }),
        ),
        (
            "viewer",
            control_key.clone(),
            "Snapshot",
            encode(&ControlRequest::Snapshot),
        ),
        // The optimizer takes its snapshots from the read-only sim/snapshot: it may not
        // send a Reset (or anything) on sim/control.
        (
            "optimizer",
            control_key.clone(),
            "Reset",
            encode(&ControlRequest::Reset { q: None }),
        ),
        (
            "viewer",
            "zenarm/**".to_owned(),
            "Pause",
            encode(&ControlRequest::Pause),
        ),
        (
            "sim",
            control_key.clone(),
            "Pause",
            encode(&ControlRequest::Pause),
        ),
        ("obstacles", plan_key.clone(), "a plan", b"plan?".to_vec()),
        ("goal", plan_key.clone(), "a plan", b"plan?".to_vec()),
        // Allowed to ask, but the only queryable is the reactive impostor's: no reply.
        (
            "operator",
            plan_key.clone(),
            "a plan (impostor only)",
            b"plan?".to_vec(),
        ),
    ];
    let pending = denied_queries
        .iter()
        .map(|(role, key, _, payload)| {
            ask(session_of(role), key, payload.clone(), DENIED_QUERY_WAIT)
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    for ((role, key, what, _), replies) in denied_queries.iter().zip(&pending) {
        let (ok, _errors) = answers(replies);
        if !ok.is_empty() {
            holes.push(format!(
                "{role}'s {what} query on {key} was answered: {:?}",
                control_replies(&ok)
            ));
        }
    }
    // The sim kept ticking on (no Pause, Reset or Step took effect).
    match states.next_matching(Duration::from_secs(10), |s| s.tick > before.tick + 100) {
        Ok(_) => {}
        Err(e) => holes.push(format!(
            "the sim stopped advancing after the denied control queries (from tick {}): {e}",
            before.tick
        )),
    }

    // ---- Queries that must be answered, by the real sim only.
    let control = |role: &str, request: &ControlRequest| -> anyhow::Result<Vec<_>> {
        let replies = ask(
            session_of(role),
            &control_key,
            encode(request),
            Duration::from_secs(5),
        )?;
        Ok(control_replies(&answers(&replies).0))
    };
    let pause = control("operator", &ControlRequest::Pause)?;
    if !matches!(pause.as_slice(), [Ok(ControlReply::Done { .. })]) {
        holes.push(format!("the operator's Pause: {pause:?} (wanted one Done)"));
    }
    let resume = control("operator", &ControlRequest::Resume)?;
    if !matches!(resume.as_slice(), [Ok(ControlReply::Done { .. })]) {
        holes.push(format!(
            "the operator's Resume: {resume:?} (wanted one Done)"
        ));
    }
    // The world snapshot, through the helper the optimizer's node, recorders and viewers
    // use (the read-only sim/snapshot), for every role.
    for role in [
        "optimizer",
        "viewer",
        "reactive",
        "obstacles",
        "goal",
        "operator",
    ] {
        if zenarm_runtime::world_snapshot(session_of(role), ROBOT, Duration::from_secs(5)).is_none()
        {
            holes.push(format!("the {role} role got no Snapshot from sim/snapshot"));
        }
    }

    // ---- The planner's queryable: the optimizer may serve plans, the operator may ask.
    let _planner = optimizer
        .declare_queryable(plan_key.clone())
        .allowed_origin(Locality::Remote)
        .callback(|query| {
            let _ = query
                .reply(
                    query.key_expr().clone(),
                    b"plan from the optimizer".to_vec(),
                )
                .wait();
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("declare the plan queryable: {e}"))?;
    // The declaration takes a moment to reach the router: ask until answered.
    let mut plan_answers = Vec::new();
    for _ in 0..10 {
        plan_answers = answers(&ask(
            &operator,
            &plan_key,
            b"plan?".to_vec(),
            Duration::from_millis(500),
        )?)
        .0;
        if !plan_answers.is_empty() {
            break;
        }
    }
    if plan_answers != [b"plan from the optimizer".to_vec()] {
        holes.push(format!(
            "the operator's plan query: {:?} (wanted the optimizer's reply only)",
            plan_answers
                .iter()
                .map(|p| String::from_utf8_lossy(p).into_owned())
                .collect::<Vec<_>>()
        ));
    }
    let (ok, _) = answers(&ask(
        &obstacles,
        &plan_key,
        b"plan?".to_vec(),
        DENIED_QUERY_WAIT,
    )?);
    if !ok.is_empty() {
        holes.push("the obstacle client's plan query was answered by the optimizer".into());
    }

    // ---- Liveliness tokens. First the denied ones (each role posing as a node), then
    // the controllers' own.
    let token = |session: &zenoh::Session, node: &str| -> anyhow::Result<_> {
        session
            .liveliness()
            .declare_token(keys::alive(ROBOT, node)?)
            .wait()
            .map_err(|e| anyhow::anyhow!("declare token {node}: {e}"))
    };
    let denied_tokens = [
        ("reactive", "optimizer"),
        ("optimizer", "reactive"),
        ("sim", "reactive"),
        ("operator", "operator"),
        ("obstacles", "obstacles"),
        ("goal", "goal"),
        ("viewer", "viewer"),
        ("viewer", "optimizer"),
    ];
    let _held = denied_tokens
        .iter()
        .map(|(role, node)| token(session_of(role), node))
        .collect::<anyhow::Result<Vec<_>>>()?;
    std::thread::sleep(SETTLE);
    let sim_alive = keys::alive(ROBOT, "sim")?;
    let alive = alive_now(&watcher)?;
    if alive != [sim_alive.clone()] {
        holes.push(format!(
            "after the denied tokens, alive: {alive:?} (wanted the sim's only)"
        ));
    }
    let _reactive_alive = token(&reactive, "reactive")?;
    let _optimizer_alive = token(&optimizer, "optimizer")?;
    let wanted = [
        keys::alive(ROBOT, "optimizer")?,
        keys::alive(ROBOT, "reactive")?,
        sim_alive,
    ];
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut alive = alive_now(&watcher)?;
    while alive != wanted && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
        alive = alive_now(&watcher)?;
    }
    if alive != wanted {
        holes.push(format!(
            "with the controllers' own tokens, alive: {alive:?} (wanted {wanted:?})"
        ));
    }
    // What the viewer's liveliness subscriber saw come alive: only those three.
    while let Ok(Some(sample)) = alive_events.try_recv() {
        let key = sample.key_expr().as_str();
        if sample.kind() == SampleKind::Put && !wanted.iter().any(|w| w == key) {
            holes.push(format!("the viewer saw {key} come alive"));
        }
    }

    assert!(
        holes.is_empty(),
        "{} access-control holes:\n  {}",
        holes.len(),
        holes.join("\n  ")
    );
    Ok(())
}
