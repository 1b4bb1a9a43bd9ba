//! Issue 16, item 7: the recorder's per-key maps (samples and newest tick per key, a raw
//! channel per key, a targets and a status channel per source) had no bound, so a client
//! publishing on ever new keys under `zenarm/<robot>/**` grew a recorder's memory without
//! end. Expected: at most [`MAX_KEYS`] distinct keys (or the cap given), a sample on a new
//! key beyond it counted in `dropped_samples` and dropped (not written), the keys already
//! known still recorded.

use std::io::Cursor;

use zenarm_messages::{JointTarget, encode};
use zenarm_model::Robot;
use zenarm_recorder::{LogClock, MAX_KEYS, Recorder};

fn target(tick: u64) -> Vec<u8> {
    encode(&JointTarget {
        tick,
        q: vec![0.0; 7],
        qd: None,
    })
}

#[test]
fn keys_beyond_the_cap_are_counted_and_dropped() -> anyhow::Result<()> {
    let ctx = zenarm_recorder::foxglove::Context::new();
    let writer = ctx.mcap_writer().create(Cursor::new(Vec::new()))?;
    let mut recorder =
        Recorder::new(&ctx, "panda", Robot::panda(), LogClock::Wall)?.with_max_keys(8);
    // A flood on 100 distinct cmd keys, and on 100 obstacle keys deleted.
    for i in 0..100u64 {
        recorder.ingest(&format!("zenarm/panda/cmd/source{i}"), &target(i), i);
        recorder.ingest_delete(&format!("zenarm/panda/obstacles/o{i}"), i);
    }
    // A key taken before the cap is still recorded.
    recorder.ingest("zenarm/panda/cmd/source0", &target(500), 500);
    let stats = recorder.stats().clone();
    assert_eq!(stats.samples.len(), 8);
    assert_eq!(
        stats.last_tick.len(),
        4,
        "four of the eight are targets with a tick"
    );
    assert_eq!(stats.dropped_samples, 200 - 8);
    assert_eq!(stats.samples.get("zenarm/panda/cmd/source0"), Some(&2));
    assert_eq!(stats.last_tick.get("zenarm/panda/cmd/source0"), Some(&500));
    drop(recorder);
    let bytes = writer.close()?.into_inner();
    let mut topics = std::collections::BTreeSet::new();
    let mut messages = 0;
    for m in mcap::MessageStream::new(&bytes)? {
        let m = m?;
        topics.insert(m.channel.topic.clone());
        messages += 1;
    }
    let raw: Vec<_> = topics.iter().filter(|t| t.starts_with("/raw/")).collect();
    assert_eq!(raw.len(), 8, "{raw:?}");
    let targets = topics.iter().filter(|t| t.starts_with("/targets/")).count();
    assert_eq!(targets, 4, "{topics:?}");
    // Eight raw samples, the source0 repeat raw, and its five targets on /targets.
    assert!(messages <= 8 + 1 + 5, "{messages} messages written");
    Ok(())
}

#[test]
fn the_default_cap_is_the_documented_one() -> anyhow::Result<()> {
    let ctx = zenarm_recorder::foxglove::Context::new();
    let mut recorder = Recorder::new(&ctx, "panda", Robot::panda(), LogClock::Wall)?;
    for i in 0..=MAX_KEYS {
        recorder.ingest_delete(&format!("zenarm/panda/obstacles/o{i}"), 0);
    }
    assert_eq!(recorder.stats().samples.len(), MAX_KEYS);
    assert_eq!(recorder.stats().dropped_samples, 1);
    Ok(())
}
