//! `zenarm record`, `zenarm replay` and `zenarm view`: a robot's traffic to an MCAP file,
//! a recording back onto Zenoh, and the live traffic served to Foxglove over its
//! WebSocket protocol. The channels and their schemas are `zenarm_recorder`'s.
//!
//! ```text
//! zenarm record --out run.mcap --duration 10     # or until Ctrl-C
//! zenarm replay run.mcap --speed 2               # twice as fast; --fast: no waiting
//! zenarm --robot twin replay run.mcap            # onto robot twin's keys, commands too
//! zenarm replay run.mcap --with-commands         # cmd/*, obstacles/*, goals, plans too
//! zenarm view --port 8765                        # then open ws://localhost:8765 in Foxglove
//! ```

use std::io::Write as _;
use std::path::Path;
use std::time::{Duration, Instant};

use zenarm_config::Config;
use zenarm_recorder::replay::{Pace, ReplayStats};
use zenarm_recorder::{LogClock, RecordStats, Recorder, live};
use zenarm_runtime::Shutdown;
use zenoh::Wait;

use crate::UsageError;

/// How long `record` and `view` wait for the sim's snapshot (the obstacles already in
/// its world) before going on without it.
const SNAPSHOT_WAIT: Duration = Duration::from_secs(2);

fn recorder(
    config: &Config,
    ctx: &std::sync::Arc<zenarm_recorder::foxglove::Context>,
) -> anyhow::Result<Recorder> {
    let robot = zenarm_model::Robot::from_config_unchecked(config)?;
    Ok(Recorder::new(
        ctx,
        &config.robot.name,
        robot,
        LogClock::Wall,
    )?)
}

/// Records robot `config.robot.name`'s keys into `out` for `duration` (or until Ctrl-C /
/// SIGTERM), on the session `open` gives, and closes it; returns what was recorded. `out`
/// is created first (it must not exist), so that a path that cannot be written fails
/// before any network; when the session cannot be opened the new, empty file is removed.
pub fn record(
    open: impl FnOnce() -> anyhow::Result<zenoh::Session>,
    config: &Config,
    out: &Path,
    duration: Option<Duration>,
) -> anyhow::Result<RecordStats> {
    let shutdown = Shutdown::on_signals()?;
    let (ctx, writer) = zenarm_recorder::create_mcap(out)?;
    let session = match open() {
        Ok(session) => session,
        Err(e) => {
            let _ = writer.close();
            let _ = std::fs::remove_file(out);
            return Err(e);
        }
    };
    let result = record_on(&session, config, out, duration, &shutdown, &ctx, writer);
    let _ = session.close().wait();
    result
}

fn record_on(
    session: &zenoh::Session,
    config: &Config,
    out: &Path,
    duration: Option<Duration>,
    shutdown: &Shutdown,
    ctx: &std::sync::Arc<zenarm_recorder::foxglove::Context>,
    writer: zenarm_recorder::McapFile,
) -> anyhow::Result<RecordStats> {
    let recorder = recorder(config, ctx)?;
    let tap = live::tap(session, &config.robot.name, recorder)?;
    if let Some(s) = zenarm_runtime::world_snapshot(session, &config.robot.name, SNAPSHOT_WAIT) {
        tap.seed(s);
    }
    eprintln!(
        "recording robot {:?} to {} ({})",
        config.robot.name,
        out.display(),
        duration.map_or("until Ctrl-C".to_owned(), |d| format!(
            "{} s",
            d.as_secs_f64()
        ))
    );
    let start = Instant::now();
    while !shutdown.is_triggered() && duration.is_none_or(|d| start.elapsed() < d) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let recorder = tap.stop()?;
    let stats = recorder.stats().clone();
    drop(recorder);
    writer
        .close()
        .map_err(|e| anyhow::anyhow!("cannot finish {}: {e}", out.display()))?;
    Ok(stats)
}

/// One line per key of what a recording holds.
pub fn summary(stats: &RecordStats) -> String {
    let mut out = String::new();
    let total: u64 = stats.samples.values().sum();
    out.push_str(&format!(
        "{total} messages on {} keys, {} joint states{}{}\n",
        stats.samples.len(),
        stats.joint_states,
        if stats.undecodable > 0 {
            format!(", {} undecodable (kept raw)", stats.undecodable)
        } else {
            String::new()
        },
        if stats.deletes > 0 {
            format!(", {} deletes", stats.deletes)
        } else {
            String::new()
        }
    ));
    if stats.missed_ticks > 0 {
        out.push_str(&format!(
            "  missed: the states of {} ticks never arrived (Zenoh dropped them on the way to this \
             recorder)\n",
            stats.missed_ticks
        ));
    }
    if stats.dropped_samples > 0 {
        out.push_str(&format!(
            "  dropped: {} messages on keys beyond the first {} (the recorder's cap on distinct \
             keys)\n",
            stats.dropped_samples,
            stats.samples.len()
        ));
    }
    for (key, n) in &stats.samples {
        out.push_str(&format!("  {n:>8}  {key}\n"));
    }
    out
}

/// What `replay` did: the replay's figures, and the messages held back (on keys that act
/// on a robot, [`zenarm_recorder::replay::actuates`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Replayed {
    /// Messages and keys published.
    pub stats: ReplayStats,
    /// Messages not published because they would act on the robot they went to.
    pub held_back: u64,
}

/// Republishes the raw messages of `file` at `pace`, on the session `open` gives (opened
/// once the file is read, so that a missing or bad file fails before any network, and
/// closed at the end); with `robot`, on that
/// robot's keys instead of the recorded robot's (`zenarm/<recorded>/...` becomes
/// `zenarm/<robot>/...`). The messages that act on a robot (joint targets, obstacle
/// updates, flange goals, hybrid plans: [`zenarm_recorder::replay::actuates`]) are held
/// back unless `with_commands`, or unless they go under another robot's name than the
/// one they were recorded for (`robot` given and different): a recording replayed onto
/// its own robot's keys must not drive that robot's arm.
pub fn replay(
    open: impl FnOnce() -> anyhow::Result<zenoh::Session>,
    file: &Path,
    pace: Pace,
    wait_for_subscribers: Duration,
    robot: Option<&str>,
    with_commands: bool,
) -> anyhow::Result<Replayed> {
    let bytes =
        std::fs::read(file).map_err(|e| anyhow::anyhow!("cannot read {}: {e}", file.display()))?;
    let (mut messages, truncated) = zenarm_recorder::replay::read_raw(&bytes)
        .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
    if let Some(e) = truncated {
        eprintln!(
            "warning: {} ends early ({e}); replaying the {} messages before that",
            file.display(),
            messages.len()
        );
    }
    if messages.is_empty() {
        return Err(UsageError(format!(
            "{} holds no raw zenarm messages to replay",
            file.display()
        ))
        .into());
    }
    // Whether each message goes under another robot's name than its own.
    let mut renamed = vec![false; messages.len()];
    if let Some(robot) = robot {
        zenarm_messages::keys::state(robot)?;
        let root = zenarm_messages::keys::ROOT;
        for (m, renamed) in messages.iter_mut().zip(&mut renamed) {
            let split = m
                .key
                .strip_prefix(root)
                .and_then(|r| r.strip_prefix('/'))
                .and_then(|r| r.split_once('/'))
                .map(|(recorded, rest)| (recorded != robot, rest.to_owned()));
            if let Some((other, rest)) = split {
                m.key = format!("{root}/{robot}/{rest}");
                *renamed = other;
            }
        }
    }
    let before = messages.len();
    let mut held_keys = std::collections::BTreeSet::new();
    let messages: Vec<_> = messages
        .into_iter()
        .zip(renamed)
        .filter_map(|(m, renamed)| {
            if with_commands || renamed || !zenarm_recorder::replay::actuates(&m.key) {
                Some(m)
            } else {
                held_keys.insert(m.key);
                None
            }
        })
        .collect();
    let held_back = (before - messages.len()) as u64;
    if held_back > 0 {
        eprintln!(
            "holding back {held_back} messages on {} keys that act on the robot ({}): pass \
             --with-commands to publish them, or --robot NAME to replay under another robot",
            held_keys.len(),
            held_keys.into_iter().collect::<Vec<_>>().join(", ")
        );
    }
    if messages.is_empty() {
        return Ok(Replayed {
            stats: ReplayStats::default(),
            held_back,
        });
    }
    let shutdown = Shutdown::on_signals()?;
    let session = open()?;
    let stats = zenarm_recorder::replay::replay_when_matched(
        &session,
        &messages,
        pace,
        &shutdown,
        wait_for_subscribers,
    );
    let _ = session.close().wait();
    Ok(Replayed {
        stats: stats?,
        held_back,
    })
}

/// Serves robot `config.robot.name`'s live traffic over the Foxglove WebSocket protocol
/// on `host:port` until Ctrl-C / SIGTERM.
pub fn view(
    session: &zenoh::Session,
    config: &Config,
    host: &str,
    port: u16,
) -> anyhow::Result<()> {
    let shutdown = Shutdown::on_signals()?;
    let ctx = zenarm_recorder::foxglove::Context::new();
    let recorder = recorder(config, &ctx)?;
    let server = zenarm_recorder::serve_websocket(&ctx, host, port)?;
    let tap = live::tap(session, &config.robot.name, recorder)?;
    if let Some(s) = zenarm_runtime::world_snapshot(session, &config.robot.name, SNAPSHOT_WAIT) {
        tap.seed(s);
    }
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "serving robot {:?} on ws://{host}:{}",
        config.robot.name,
        server.port()
    )?;
    out.flush()?;
    drop(out);
    while !shutdown.is_triggered() {
        std::thread::sleep(Duration::from_millis(50));
    }
    tap.stop()?;
    server.stop().wait_blocking();
    Ok(())
}
