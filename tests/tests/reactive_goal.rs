//! A client steers the reactive controller with `FlangeGoal`s on `reactive/goal` over
//! real Zenoh sessions: the sim's flange ends at the goal, the body kept clear.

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
            let latest = states.drain().pop();
            if let Some(s) = latest {
                let p = s.flange.position;
                let e = ((p[0] - goal[0]).powi(2)
                    + (p[1] - goal[1]).powi(2)
                    + (p[2] - goal[2]).powi(2))
                .sqrt();
                if e < 0.002 {
                    return Ok(());
                }
                anyhow::ensure!(
                    Instant::now() < deadline,
                    "the flange is still {e} m from the goal at {p:?}"
                );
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
