//! Replay: the raw channels of a recording read back and republished on Zenoh with their
//! original timing (scaled), or as fast as possible.
//!
//! A recording holds what drove the arm as well as what the arm did: joint targets
//! (`cmd/*`), obstacle updates (`obstacles/*`), flange goals (`reactive/goal`) and the
//! hybrid's plans (`optimizer/trajectory`). Replayed onto the keys of a live robot they
//! would drive it (issue 16), so [`hold_back_commands`] takes them out, and `zenarm
//! replay` applies it unless told `--with-commands` or replaying under another robot's
//! name ([`actuates`] says which keys).

use std::time::{Duration, Instant};

use zenarm_messages::PROTOCOL_VERSION;
use zenarm_runtime::Shutdown;
use zenoh::Wait;
use zenoh::qos::CongestionControl;

use crate::recorder::{META_PROTOCOL_VERSION, META_ZENOH_KEY, RAW_ENCODING};

/// One recorded wire message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawMessage {
    /// The Zenoh key it travelled on.
    pub key: String,
    /// Its log time, ns.
    pub log_time_ns: u64,
    /// The wire frame, exactly as received.
    pub payload: Vec<u8>,
}

/// A recording that cannot be replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// Not a readable MCAP file.
    #[error("not a readable MCAP recording: {0}")]
    Mcap(#[from] mcap::McapError),
    /// A raw channel without its key.
    #[error("raw channel {topic} has no {META_ZENOH_KEY} metadata")]
    MissingKey {
        /// The channel's topic.
        topic: String,
    },
    /// Recorded with another wire protocol version.
    #[error(
        "raw channel {topic} was recorded with wire protocol version {found}; this build speaks {PROTOCOL_VERSION}"
    )]
    Version {
        /// The channel's topic.
        topic: String,
        /// The version in its metadata.
        found: String,
    },
}

/// Every raw message of an MCAP recording, in log-time order (ties in file order). A
/// file that ends early (its writer never closed it: killed, out of disk) gives the
/// messages before the damage, with the error that stopped the reading.
pub fn read_raw(
    mcap_bytes: &[u8],
) -> Result<(Vec<RawMessage>, Option<mcap::McapError>), ReplayError> {
    let mut out = Vec::new();
    let mut truncated = None;
    let stream = mcap::MessageStream::new_with_options(
        mcap_bytes,
        mcap::read::Options::IgnoreEndMagic.into(),
    )?;
    for message in stream {
        let message = match message {
            Ok(m) => m,
            Err(e) => {
                truncated = Some(e);
                break;
            }
        };
        let channel = &message.channel;
        if channel.message_encoding != RAW_ENCODING {
            continue;
        }
        let key = channel
            .metadata
            .get(META_ZENOH_KEY)
            .ok_or_else(|| ReplayError::MissingKey {
                topic: channel.topic.clone(),
            })?;
        if let Some(v) = channel.metadata.get(META_PROTOCOL_VERSION)
            && *v != PROTOCOL_VERSION.to_string()
        {
            return Err(ReplayError::Version {
                topic: channel.topic.clone(),
                found: v.clone(),
            });
        }
        out.push(RawMessage {
            key: key.clone(),
            log_time_ns: message.log_time,
            payload: message.data.into_owned(),
        });
    }
    out.sort_by_key(|m| m.log_time_ns);
    Ok((out, truncated))
}

/// Whether `key` (`zenarm/<robot>/...`) is one of the keys that act on a robot: a joint
/// target (`cmd/**`), an obstacle update (`obstacles/**`), a flange goal
/// (`reactive/goal`), a hybrid plan the reactive layer follows (`optimizer/trajectory`),
/// or a query key (`sim/control`, `optimizer/plan`; never recorded as samples, listed so
/// that a hand-made file cannot slip one in). A key outside `zenarm/<robot>/` is not one.
pub fn actuates(key: &str) -> bool {
    let Some(rest) = key
        .strip_prefix(zenarm_messages::keys::ROOT)
        .and_then(|r| r.strip_prefix('/'))
        .and_then(|r| r.split_once('/'))
        .map(|(_, rest)| rest)
    else {
        return false;
    };
    let under = |prefix: &str| {
        rest == prefix
            || rest
                .strip_prefix(prefix)
                .is_some_and(|r| r.starts_with('/'))
    };
    under("cmd")
        || under("obstacles")
        || [
            "reactive/goal",
            "optimizer/trajectory",
            "sim/control",
            "optimizer/plan",
        ]
        .contains(&rest)
}

/// `messages` without those on keys that act on a robot ([`actuates`]), in order, and how
/// many were taken out.
pub fn hold_back_commands(messages: Vec<RawMessage>) -> (Vec<RawMessage>, u64) {
    let before = messages.len();
    let kept: Vec<RawMessage> = messages.into_iter().filter(|m| !actuates(&m.key)).collect();
    let held = (before - kept.len()) as u64;
    (kept, held)
}

/// How fast to replay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pace {
    /// The recorded timing divided by this factor (1 = as recorded, 2 = twice as fast).
    Speed(f64),
    /// Every message at once, in order.
    AsFastAsPossible,
}

/// What a replay did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ReplayStats {
    /// Messages published.
    pub published: u64,
    /// Distinct keys published on.
    pub keys: usize,
}

/// Publishes `messages` on `session`, each on its key, at `pace`; stops early when
/// `shutdown` triggers. Publications block rather than drop under congestion, so a
/// subscriber sees every message. Before the first message it waits up to
/// `wait_for_subscribers` until some subscriber matches one of the keys (a subscriber
/// that is already there must not miss the start because routes were still being
/// announced); with none by then, it replays anyway.
pub fn replay_when_matched(
    session: &zenoh::Session,
    messages: &[RawMessage],
    pace: Pace,
    shutdown: &Shutdown,
    wait_for_subscribers: Duration,
) -> anyhow::Result<ReplayStats> {
    let mut publishers = std::collections::BTreeMap::new();
    for m in messages {
        if !publishers.contains_key(&m.key) {
            let p = session
                .declare_publisher(m.key.clone())
                .congestion_control(CongestionControl::Block)
                .express(true)
                .wait()
                .map_err(|e| anyhow::anyhow!("cannot publish on {}: {e}", m.key))?;
            publishers.insert(m.key.clone(), p);
        }
    }
    let deadline = Instant::now() + wait_for_subscribers;
    while Instant::now() < deadline && !shutdown.is_triggered() {
        let matched = publishers.values().any(|p| {
            p.matching_status()
                .wait()
                .map(|s| s.matching())
                .unwrap_or(false)
        });
        if matched {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let start = Instant::now();
    let first = messages.first().map_or(0, |m| m.log_time_ns);
    let mut stats = ReplayStats {
        keys: publishers.len(),
        ..ReplayStats::default()
    };
    for m in messages {
        if shutdown.is_triggered() {
            break;
        }
        if let Pace::Speed(speed) = pace {
            let secs = m.log_time_ns.saturating_sub(first) as f64 * 1e-9 / speed;
            let offset = Duration::try_from_secs_f64(secs)
                .map_err(|_| anyhow::anyhow!("at speed {speed} a message is {secs} s away"))?;
            let due = start + offset;
            while let Some(left) = due.checked_duration_since(Instant::now()) {
                if shutdown.is_triggered() {
                    return Ok(stats);
                }
                std::thread::sleep(left.min(Duration::from_millis(50)));
            }
        }
        let publisher = &publishers[&m.key];
        // An empty payload is a recorded Zenoh DELETE (a wire frame is never empty).
        if m.payload.is_empty() {
            publisher.delete().wait()
        } else {
            publisher.put(m.payload.clone()).wait()
        }
        .map_err(|e| anyhow::anyhow!("publishing on {}: {e}", m.key))?;
        stats.published += 1;
    }
    Ok(stats)
}
