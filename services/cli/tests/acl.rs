//! Access control over the router (`config/zenoh/acl-router.json5`), every piece its own
//! process: the sim and the reactive controller log in with their credentials; a client
//! logged in as an obstacle client, and a session without credentials, each try to
//! publish joint targets for many ticks. The sim never applies one (its state and events
//! show it), while the authorised controller keeps working, and the obstacle client can
//! still do what it is allowed to (add an obstacle). And the optimizer node, logged in as
//! `optimizer`, gets the sim's world for a plan (its query on the read-only `sim/snapshot`)
//! and answers the operator's plan request, never the obstacle client's. (Every role and
//! verb, allowed and denied: `issue_16_acl_roles.rs`.)

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use zenarm_messages::{
    Distances, JointState, JointTarget, NodeCondition, NodeStatus, ObstacleAction, ObstacleUpdate,
    PlanObjective, PlanObstacles, PlanRequest, PlanTask, PlanWeights, Pose, Primitive, Shape,
    SimEvent, SimEventKind, SolveStatus, TimedWaypoint, Trajectory, decode, encode, keys,
};
use zenarm_model::{PANDA_READY, Robot};
use zenarm_tests::Inbox;
use zenoh::Wait;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn zenarm() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_zenarm"));
    c.current_dir(root()); // the router's dictionary path is relative to the repository
    c
}

fn kill(child: &mut Child) {
    let _ = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status();
    let _ = child.wait();
}

fn session_as(file: &str, endpoint: &str) -> anyhow::Result<zenoh::Session> {
    let mut config = zenoh::Config::from_file(root().join("config/zenoh").join(file))
        .map_err(|e| anyhow::anyhow!("{file}: {e}"))?;
    config
        .insert_json5("connect/endpoints", &format!("[{endpoint:?}]"))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    zenarm_runtime::open(config)
}

/// The ACL router on a port the OS picks (`--listen` replaces the file's endpoint), and
/// its loopback locator.
fn start_router() -> anyhow::Result<(Child, String)> {
    let mut router = zenarm()
        .args(["router", "--zenoh-config", "config/zenoh/acl-router.json5"])
        .args(["--listen", "tcp/127.0.0.1:0"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()?;
    let mut line = String::new();
    let read = router
        .stdout
        .take()
        .ok_or_else(|| anyhow::anyhow!("stdout"))
        .and_then(|out| Ok(BufReader::new(out).read_line(&mut line)?));
    let endpoint = read.and_then(|_| {
        line.trim()
            .strip_prefix("listening on ")
            .map(str::to_owned)
            .ok_or_else(|| anyhow::anyhow!("router said {line:?}"))
    });
    match endpoint {
        Ok(endpoint) => Ok((router, endpoint)),
        Err(e) => {
            kill(&mut router);
            Err(e)
        }
    }
}

/// `zenarm up --only <name>` logged in as the role of the same name.
fn node(name: &str, endpoint: &str) -> anyhow::Result<Child> {
    Ok(zenarm()
        .args(["up", "--only", name, "--zenoh-config"])
        .arg(format!("config/zenoh/acl-client-{name}.json5"))
        .args(["--connect", endpoint])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()?)
}

#[test]
fn only_the_controllers_can_command_the_arm() -> anyhow::Result<()> {
    let (mut router, endpoint) = start_router()?;
    let node = |name: &str| node(name, &endpoint);
    let mut sim = node("sim")?;
    let mut controller = node("reactive")?;
    let result = (|| -> anyhow::Result<()> {
        let observer = session_as("acl-client-obstacles.json5", &endpoint)?;
        let states: Inbox<JointState> = Inbox::new(&observer, &keys::state("panda")?)?;
        let events: Inbox<SimEvent> = Inbox::new(&observer, &keys::events("panda")?)?;
        let status: Inbox<NodeStatus> = Inbox::new(&observer, &keys::status("panda", "reactive")?)?;
        zenarm_tests::wait_alive(&observer, "panda", "sim", Duration::from_secs(20))?;
        zenarm_tests::wait_alive(&observer, "panda", "reactive", Duration::from_secs(20))?;
        status.next_matching(Duration::from_secs(20), |s| {
            s.condition == NodeCondition::Nominal
        })?;
        // Let the arm settle on the controller's hold, then note where it is.
        std::thread::sleep(Duration::from_millis(500));
        let _ = states.drain();
        let _ = status.drain();
        let (_, before) = states.next(Duration::from_secs(5))?;

        // Two intruders on cmd/reactive: the obstacle client, and a session without
        // credentials (which the router may refuse outright).
        let anonymous = zenarm_runtime::open(zenarm_runtime::loopback_config(
            "client",
            &[],
            &[&endpoint],
        )?)
        .ok();
        // (This router refuses it at the handshake; if it ever got in, it is tried too.)
        let bogus = |tick: u64| {
            encode(&JointTarget {
                tick,
                q: vec![2.5, 1.0, 2.0, -0.5, 2.0, 3.0, 2.0],
                qd: None,
            })
        };
        let key = keys::cmd("panda", "reactive")?;
        let _ = events.drain();
        let start = Instant::now();
        let mut tick = before.tick;
        let mut sent = 0;
        while start.elapsed() < Duration::from_secs(1) {
            tick += 1;
            observer
                .put(key.clone(), bogus(tick))
                .wait()
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            if let Some(a) = &anonymous {
                let _ = a.put(key.clone(), bogus(tick)).wait();
            }
            sent += 1;
            std::thread::sleep(Duration::from_millis(4));
        }
        assert!(sent > 100, "sent {sent} bogus targets");
        std::thread::sleep(Duration::from_millis(200));
        // The arm never moved towards the bogus targets...
        let during = states.drain();
        assert!(
            during.len() > 150,
            "the sim kept ticking: {} states",
            during.len()
        );
        for s in &during {
            for (a, b) in s.q.iter().zip(&before.q) {
                assert!(
                    (a - b).abs() < 0.01,
                    "the arm moved: {:?} -> {:?}",
                    before.q,
                    s.q
                );
            }
        }
        // ...no bogus target reached the sim's gate (no clamp or rejection)...
        for e in events.drain() {
            assert!(
                !matches!(
                    e.kind,
                    SimEventKind::CommandClamped { .. } | SimEventKind::CommandRejected { .. }
                ),
                "{e:?}"
            );
        }
        // ...and the authorised controller kept answering.
        status.next_matching(Duration::from_secs(5), |s| {
            s.condition == NodeCondition::Nominal && s.tick > before.tick
        })?;

        // What the obstacle client may do, it can: add an obstacle.
        let distances: Inbox<Distances> = Inbox::new(&observer, &keys::distances("panda")?)?;
        observer
            .put(
                keys::obstacle("panda", "ball")?,
                encode(&ObstacleUpdate {
                    apply_at_tick: None,
                    action: ObstacleAction::Set {
                        pose: Pose::at([0.6, 0.3, 0.4]),
                        shape: Some(Shape::Primitive(Primitive::Sphere { radius_m: 0.05 })),
                    },
                }),
            )
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        distances.next_matching(Duration::from_secs(5), |d| {
            d.obstacles.iter().any(|o| o.obstacle_id == "ball")
        })?;
        Ok(())
    })();
    kill(&mut controller);
    kill(&mut sim);
    kill(&mut router);
    result
}

/// A plan from the ready pose 5 cm up in 0.5 s, fixed start, around the sim's obstacles.
fn plan_request() -> anyhow::Result<PlanRequest> {
    let robot = Robot::panda();
    let start = robot.forward_kinematics(&PANDA_READY)?[robot.end_effector()].translation;
    Ok(PlanRequest {
        start: PANDA_READY.to_vec(),
        free_start: false,
        task: PlanTask::Waypoints(vec![
            TimedWaypoint {
                time_s: 0.0,
                position: start.into(),
            },
            TimedWaypoint {
                time_s: 0.5,
                position: [start.x, start.y, start.z + 0.05],
            },
        ]),
        steps: 10,
        dt_s: 0.05,
        weights: PlanWeights {
            tracking: 1000.0,
            velocity: 0.0,
            acceleration: 0.02,
            jerk: 1e-4,
        },
        safety_distance_m: 0.05,
        obstacles: PlanObstacles::FromSim,
        objective: PlanObjective::Constrained,
        max_iterations: 30,
        obstacle_tracks: Vec::new(),
        limit_scale: 1.0,
        joint_margin_rad: 0.0,
        max_solve_s: 0.0,
    })
}

/// The trajectories `session` gets back for `request` on `optimizer/plan` (empty: no
/// reply, e.g. the router refused the query).
fn ask_for_plan(
    session: &zenoh::Session,
    request: &PlanRequest,
) -> anyhow::Result<Vec<Trajectory>> {
    let replies = session
        .get(keys::plan("panda")?)
        .payload(encode(request))
        .timeout(Duration::from_secs(30))
        .wait()
        .map_err(|e| anyhow::anyhow!("get: {e}"))?;
    let mut plans = Vec::new();
    while let Ok(Some(reply)) = replies.recv_timeout(Duration::from_secs(40)) {
        if let Ok(sample) = reply.result() {
            plans.push(decode::<Trajectory>(&sample.payload().to_bytes())?);
        }
    }
    Ok(plans)
}

#[test]
fn the_optimizer_plans_with_the_sims_world_for_the_operator_only() -> anyhow::Result<()> {
    let (mut router, endpoint) = start_router()?;
    let mut sim = node("sim", &endpoint)?;
    let mut optimizer = node("optimizer", &endpoint)?;
    let result = (|| -> anyhow::Result<()> {
        let operator = session_as("acl-client-operator.json5", &endpoint)?;
        let obstacles = session_as("acl-client-obstacles.json5", &endpoint)?;
        zenarm_tests::wait_alive(&operator, "panda", "sim", Duration::from_secs(20))?;
        zenarm_tests::wait_alive(&operator, "panda", "optimizer", Duration::from_secs(20))?;
        let request = plan_request()?;
        // The obstacle client is refused: no plan, and the optimizer is not asked.
        let refused = ask_for_plan(&obstacles, &request)?;
        assert!(
            refused.is_empty(),
            "the obstacle client got {} plans",
            refused.len()
        );
        // The operator gets one, which the optimizer could only make with the sim's
        // world: without its Snapshot it fails ("obstacles from the sim").
        let plans = ask_for_plan(&operator, &request)?;
        let [plan] = plans.as_slice() else {
            anyhow::bail!("the operator got {} plans", plans.len());
        };
        assert_eq!(plan.waypoints.len(), 11, "{:?}", plan.stats);
        assert!(
            matches!(
                plan.stats.status,
                SolveStatus::Converged | SolveStatus::IterationLimit
            ),
            "{:?}: {}",
            plan.stats.status,
            plan.stats.detail
        );
        Ok(())
    })();
    kill(&mut optimizer);
    kill(&mut sim);
    kill(&mut router);
    result
}

#[test]
fn only_the_operator_controls_the_sim_from_the_command_line() -> anyhow::Result<()> {
    let (mut router, endpoint) = start_router()?;
    let mut sim = node("sim", &endpoint)?;
    let result = (|| -> anyhow::Result<()> {
        let observer = session_as("acl-client-viewer.json5", &endpoint)?;
        let states: Inbox<JointState> = Inbox::new(&observer, &keys::state("panda")?)?;
        zenarm_tests::wait_alive(&observer, "panda", "sim", Duration::from_secs(20))?;
        let sim_command = |role: &str, args: &[&str]| {
            zenarm()
                .args(["--zenoh-config"])
                .arg(format!("config/zenoh/acl-client-{role}.json5"))
                .args(["--connect", &endpoint, "sim", "--timeout", "3"])
                .args(args)
                .output()
        };
        // The obstacle client's Pause goes unanswered, and the sim runs on.
        let denied = sim_command("obstacles", &["pause"])?;
        assert_eq!(denied.status.code(), Some(1));
        let stderr = String::from_utf8_lossy(&denied.stderr);
        assert!(stderr.contains("no sim answered"), "{stderr}");
        let _ = states.drain();
        states.next(Duration::from_secs(5))?;
        // The operator's is done: the tick it prints stays while paused.
        let paused = sim_command("operator", &["pause"])?;
        let text = String::from_utf8_lossy(&paused.stdout).into_owned();
        anyhow::ensure!(paused.status.success(), "operator's pause: {paused:?}");
        let again = sim_command("operator", &["step", "3"])?;
        anyhow::ensure!(again.status.success(), "operator's step: {again:?}");
        let tick = |t: &str| -> anyhow::Result<u64> {
            t.trim()
                .strip_prefix("tick ")
                .and_then(|n| n.parse().ok())
                .ok_or_else(|| anyhow::anyhow!("not a tick: {t:?}"))
        };
        assert_eq!(
            tick(&String::from_utf8_lossy(&again.stdout))?,
            tick(&text)? + 3
        );
        let resumed = sim_command("operator", &["resume"])?;
        anyhow::ensure!(resumed.status.success(), "operator's resume: {resumed:?}");
        Ok(())
    })();
    kill(&mut sim);
    kill(&mut router);
    result
}
