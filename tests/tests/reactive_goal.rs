//! A client steers the reactive controller with `FlangeGoal`s on `reactive/goal` over
//! real Zenoh sessions (the default world, no obstacle): the sim's flange ends within
//! 2 mm of the goal within 20 s. The test fails at that deadline, naming the last
//! distance to the goal, or saying the sim's states stopped if none came in meanwhile.

use std::time::{Duration, Instant};

use zenarm_config::Config;
use zenarm_messages::{FlangeGoal, JointState, NodeCondition, NodeStatus, encode, keys};
use zenarm_reactive::ReactiveNode;
use zenarm_runtime::{LoopbackNet, Shutdown};
use zenarm_tests::{Inbox, put, start_sim, wait_alive};

#[test]
fn streamed_flange_goals_move_the_arm_there() -> anyhow::Result<()> {
    let net = LoopbackNet::new()?;
    let config = Config::default(); // realtime sim, reactive qp on cmd/reactive
    let sim = start_sim(&net, &config)?;
    let shutdown = Shutdown::new();
    let reactive = ReactiveNode::new(&config)?.spawn(net.session()?, shutdown.clone())?;
    let result = (|| -> anyhow::Result<()> {
        let client = net.session()?;
        wait_alive(&client, "panda", "reactive", Duration::from_secs(10))?;
        let states: Inbox<JointState> = Inbox::new(&client, &keys::state("panda")?)?;
        let status: Inbox<NodeStatus> = Inbox::new(&client, &keys::status("panda", "reactive")?)?;
        status.next_matching(Duration::from_secs(10), |s| {
            s.condition == NodeCondition::Nominal
        })?;
        let goal = [0.45, 0.15, 0.45];
        let key = keys::reactive_goal("panda")?;
        let deadline = Instant::now() + Duration::from_secs(20);
        let mut last: Option<(f64, [f64; 3])> = None;
        let mut last_state_at = Instant::now();
        loop {
            // Streamed like a client would, several times a second.
            put(
                &client,
                &key,
                encode(&FlangeGoal {
                    position: goal,
                    velocity: [0.0; 3],
                }),
            )?;
            std::thread::sleep(Duration::from_millis(50));
            if let Some(s) = states.drain().pop() {
                let p = s.flange.position;
                let e = ((p[0] - goal[0]).powi(2)
                    + (p[1] - goal[1]).powi(2)
                    + (p[2] - goal[2]).powi(2))
                .sqrt();
                if e < 0.002 {
                    return Ok(());
                }
                last = Some((e, p));
                last_state_at = Instant::now();
            }
            if Instant::now() >= deadline {
                let stalled = last_state_at.elapsed();
                return Err(match last {
                    Some((e, p)) if stalled < Duration::from_secs(1) => {
                        anyhow::anyhow!("the flange is still {e} m from the goal at {p:?}")
                    }
                    Some((e, p)) => anyhow::anyhow!(
                        "the sim's states stopped: none for {stalled:?}; the flange was last \
                         {e} m from the goal at {p:?}"
                    ),
                    None => anyhow::anyhow!("no JointState arrived before the deadline"),
                });
            }
        }
    })();
    shutdown.trigger();
    reactive
        .join()
        .map_err(|_| anyhow::anyhow!("the reactive thread panicked"))??;
    sim.stop()?;
    result
}
