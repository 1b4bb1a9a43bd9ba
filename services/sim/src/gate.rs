//! The safety gate between the network and the drives: which source the sim follows,
//! what it does with malformed or out-of-limit targets, and the watchdog.
//!
//! Pure: it is handed raw payloads and sim time, and says what to apply and which events
//! to publish. Rules:
//! - only the active source (`cmd/<active>`) is followed; a target from another source is
//!   ignored (counted; one event per source until the next source switch);
//! - a payload that does not decode or validate, holds a non-finite value, or has the
//!   wrong length is rejected (counted, one event each) and changes nothing;
//! - a target answering a tick more than the stale window behind (or ahead of) the sim's
//!   tick is refused as stale (counted, one event each): a command delayed in the network
//!   or replayed from a recording must not steer the arm;
//! - a target outside the joint limits is clamped to them (counted, one event each);
//! - once the active source has spoken, the watchdog holds the arm where it is when the
//!   source stays silent longer than the watchdog time, and reports it; the next valid
//!   target resumes control (reported). Before a source has spoken the arm holds its start.

use std::collections::BTreeSet;

use zenarm_messages::{
    DecodeError, JointTarget, RejectReason, SimEventKind, ValidationError, decode,
};
use zenarm_model::JointLimits;

/// Most inactive sources the gate reports by name (one event each) until a switch.
pub const MAX_WARNED_SOURCES: usize = 64;

/// Counters of everything the gate decided, for status and tests.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GateCounters {
    /// Targets applied (clamped ones included).
    pub accepted: u64,
    /// Targets refused as malformed.
    pub rejected: u64,
    /// Targets clamped into the joint limits.
    pub clamped: u64,
    /// Targets from a source that is not the active one.
    pub ignored: u64,
    /// Targets refused as stale (their tick too far from the sim's).
    pub stale: u64,
    /// Watchdog holds.
    pub watchdog_holds: u64,
}

/// A target the gate let through, ready for the drives.
#[derive(Debug, Clone, PartialEq)]
pub struct AcceptedTarget {
    /// The tick the target answers.
    pub tick: u64,
    /// Joint positions, inside the limits.
    pub q: Vec<f64>,
    /// Joint velocities, if given.
    pub qd: Option<Vec<f64>>,
    /// Whether this target ended a watchdog hold.
    pub resumed: bool,
}

/// The gate's state.
#[derive(Debug, Clone)]
pub struct CommandGate {
    active: String,
    limits: Vec<JointLimits>,
    watchdog_s: f64,
    stale_ticks: u64,
    last_accepted_s: Option<f64>,
    holding: bool,
    warned_inactive: BTreeSet<String>,
    counters: GateCounters,
}

impl CommandGate {
    /// A gate following `active`, for a robot with these joint limits, refusing targets
    /// more than `stale_ticks` ticks from the sim's.
    pub fn new(active: &str, limits: Vec<JointLimits>, watchdog_s: f64, stale_ticks: u64) -> Self {
        Self {
            active: active.to_owned(),
            limits,
            watchdog_s,
            stale_ticks,
            last_accepted_s: None,
            holding: false,
            warned_inactive: BTreeSet::new(),
            counters: GateCounters::default(),
        }
    }

    /// The source being followed.
    pub fn active_source(&self) -> &str {
        &self.active
    }

    /// What the gate has decided so far.
    pub fn counters(&self) -> GateCounters {
        self.counters
    }

    /// Counts `n` payloads refused as undecodable before they reached the gate (the
    /// node's inbox keeps one per source and counts the others).
    pub fn count_rejected(&mut self, n: u64) {
        self.counters.rejected = self.counters.rejected.saturating_add(n);
    }

    /// Whether the watchdog is holding the arm.
    pub fn is_holding(&self) -> bool {
        self.holding
    }

    /// Follows `source` from now on (the arm holds until it speaks). Returns the event.
    pub fn select_source(&mut self, source: &str) -> Option<SimEventKind> {
        if source == self.active {
            return None;
        }
        let from = std::mem::replace(&mut self.active, source.to_owned());
        self.last_accepted_s = None;
        self.holding = false;
        self.warned_inactive.clear();
        Some(SimEventKind::SourceSwitched {
            from,
            to: source.to_owned(),
        })
    }

    /// Forgets when the source last spoke (after a reset of time).
    pub fn reset_time(&mut self) {
        self.last_accepted_s = None;
        self.holding = false;
    }

    /// Judges a payload received on `cmd/<source>` at sim time `now_s`, tick `sim_tick`;
    /// events to publish are pushed onto `events`.
    pub fn offer(
        &mut self,
        source: &str,
        payload: &[u8],
        now_s: f64,
        sim_tick: u64,
        events: &mut Vec<SimEventKind>,
    ) -> Option<AcceptedTarget> {
        let target = match decode::<JointTarget>(payload) {
            Ok(target) => target,
            Err(error) => {
                self.counters.rejected += 1;
                let reason = match &error {
                    DecodeError::Invalid(ValidationError::NonFinite { .. }) => {
                        RejectReason::NonFinite
                    }
                    DecodeError::Invalid(ValidationError::WrongLength {
                        expected, got, ..
                    }) => RejectReason::WrongLength {
                        expected: *expected as u32,
                        got: *got as u32,
                    },
                    _ => RejectReason::Undecodable {
                        detail: error.to_string(),
                    },
                };
                events.push(SimEventKind::CommandRejected {
                    source: source.to_owned(),
                    reason,
                });
                return None;
            }
        };
        if source != self.active {
            self.counters.ignored += 1;
            // Bounded, so a client inventing source names cannot grow it without end.
            if self.warned_inactive.len() < MAX_WARNED_SOURCES
                && self.warned_inactive.insert(source.to_owned())
            {
                events.push(SimEventKind::CommandRejected {
                    source: source.to_owned(),
                    reason: RejectReason::InactiveSource,
                });
            }
            return None;
        }
        if target.tick.abs_diff(sim_tick) > self.stale_ticks {
            self.counters.stale += 1;
            events.push(SimEventKind::CommandRejected {
                source: source.to_owned(),
                reason: RejectReason::Stale {
                    tick: target.tick,
                    sim_tick,
                },
            });
            return None;
        }
        let expected = self.limits.len();
        let wrong = |got: usize| RejectReason::WrongLength {
            expected: expected as u32,
            got: got as u32,
        };
        let reason = if target.q.len() != expected {
            Some(wrong(target.q.len()))
        } else {
            target
                .qd
                .as_ref()
                .filter(|qd| qd.len() != expected)
                .map(|qd| wrong(qd.len()))
        };
        if let Some(reason) = reason {
            self.counters.rejected += 1;
            events.push(SimEventKind::CommandRejected {
                source: source.to_owned(),
                reason,
            });
            return None;
        }
        let mut q = target.q;
        let mut mask = 0u64;
        for (k, (value, limits)) in q.iter_mut().zip(&self.limits).enumerate() {
            if !limits.contains(*value) {
                *value = limits.clamp(*value);
                mask |= 1 << k.min(63);
            }
        }
        if mask != 0 {
            self.counters.clamped += 1;
            events.push(SimEventKind::CommandClamped {
                source: source.to_owned(),
                joints_mask: mask,
            });
        }
        self.counters.accepted += 1;
        self.last_accepted_s = Some(now_s);
        let resumed = std::mem::replace(&mut self.holding, false);
        if resumed {
            events.push(SimEventKind::WatchdogResume {
                source: source.to_owned(),
            });
        }
        Some(AcceptedTarget {
            tick: target.tick,
            q,
            qd: target.qd,
            resumed,
        })
    }

    /// Checks the watchdog at sim time `now_s`: returns `true` when the arm must be held
    /// from now on (pushing the event), `false` otherwise.
    pub fn check_watchdog(&mut self, now_s: f64, events: &mut Vec<SimEventKind>) -> bool {
        let Some(last) = self.last_accepted_s else {
            return false;
        };
        let silent_s = now_s - last;
        if self.holding || silent_s <= self.watchdog_s {
            return false;
        }
        self.holding = true;
        self.counters.watchdog_holds += 1;
        events.push(SimEventKind::WatchdogHold {
            source: self.active.clone(),
            silent_s,
        });
        true
    }
}

#[cfg(test)]
mod tests {
    use zenarm_messages::encode;
    use zenarm_model::Robot;

    use super::*;

    fn gate() -> CommandGate {
        CommandGate::new("reactive", Robot::panda().limits(), 0.05, 48)
    }

    fn target(q: Vec<f64>) -> Vec<u8> {
        encode(&JointTarget {
            tick: 3,
            q,
            qd: None,
        })
    }

    const READY: [f64; 7] = zenarm_model::PANDA_READY;

    #[test]
    fn a_valid_target_from_the_active_source_passes_unchanged() {
        let mut g = gate();
        let mut events = Vec::new();
        let t = g
            .offer("reactive", &target(READY.to_vec()), 0.0, 3, &mut events)
            .expect("accepted");
        assert_eq!((t.tick, t.q.as_slice(), t.resumed), (3, &READY[..], false));
        assert!(events.is_empty());
        assert_eq!(g.counters().accepted, 1);
    }

    #[test]
    fn garbage_wrong_lengths_and_non_finite_values_are_rejected_with_events() {
        let mut g = gate();
        let mut events = Vec::new();
        let mut nan = READY.to_vec();
        nan[2] = f64::NAN;
        let bad_qd = encode(&JointTarget {
            tick: 0,
            q: READY.to_vec(),
            qd: Some(vec![0.0; 3]),
        });
        for payload in [vec![1, 2, 3], target(vec![0.0; 6]), target(nan), bad_qd] {
            assert!(g.offer("reactive", &payload, 0.0, 3, &mut events).is_none());
        }
        assert_eq!(g.counters().rejected, 4);
        let reasons: Vec<&RejectReason> = events
            .iter()
            .map(|e| match e {
                SimEventKind::CommandRejected { reason, source } if source == "reactive" => reason,
                other => panic!("unexpected {other:?}"),
            })
            .collect();
        assert!(matches!(reasons[0], RejectReason::Undecodable { .. }));
        assert_eq!(
            *reasons[1],
            RejectReason::WrongLength {
                expected: 7,
                got: 6
            }
        );
        assert_eq!(*reasons[2], RejectReason::NonFinite);
        assert_eq!(
            *reasons[3],
            RejectReason::WrongLength {
                expected: 7,
                got: 3
            }
        );
    }

    #[test]
    fn out_of_limit_targets_are_clamped_and_reported() {
        let mut g = gate();
        let mut events = Vec::new();
        let t = g
            .offer("reactive", &target(vec![0.0; 7]), 0.0, 3, &mut events)
            .expect("clamped, not refused");
        // The all-zero pose is outside joint 4 (upper -0.0698) and joint 6 (lower -0.0175).
        assert_eq!(t.q[3], -0.0698);
        assert_eq!(t.q[5], 0.0);
        assert_eq!(
            events,
            [SimEventKind::CommandClamped {
                source: "reactive".into(),
                joints_mask: 0b1000
            }]
        );
    }

    #[test]
    fn other_sources_are_ignored_with_one_event_until_a_switch() {
        let mut g = gate();
        let mut events = Vec::new();
        for _ in 0..3 {
            assert!(
                g.offer("optimizer", &target(READY.to_vec()), 0.0, 3, &mut events)
                    .is_none()
            );
        }
        assert_eq!(events.len(), 1, "one event per inactive source");
        assert_eq!(g.counters().ignored, 3);
        let switched = g.select_source("optimizer").expect("event");
        assert_eq!(
            switched,
            SimEventKind::SourceSwitched {
                from: "reactive".into(),
                to: "optimizer".into()
            }
        );
        assert!(
            g.offer("optimizer", &target(READY.to_vec()), 0.0, 3, &mut events)
                .is_some()
        );
        assert!(
            g.select_source("optimizer").is_none(),
            "no event for no change"
        );
    }

    #[test]
    fn inactive_sources_are_reported_by_name_only_up_to_a_bound() {
        let mut g = gate();
        let mut events = Vec::new();
        for i in 0..(MAX_WARNED_SOURCES + 10) {
            g.offer(
                &format!("s{i}"),
                &target(READY.to_vec()),
                0.0,
                3,
                &mut events,
            );
        }
        assert_eq!(events.len(), MAX_WARNED_SOURCES);
        assert_eq!(g.counters().ignored, (MAX_WARNED_SOURCES + 10) as u64);
    }

    #[test]
    fn the_watchdog_holds_after_silence_and_the_next_target_resumes() {
        let mut g = gate();
        let mut events = Vec::new();
        assert!(
            !g.check_watchdog(10.0, &mut events),
            "not armed before the source spoke"
        );
        g.offer("reactive", &target(READY.to_vec()), 1.0, 3, &mut events);
        assert!(
            !g.check_watchdog(1.049, &mut events),
            "50 ms is not yet too long"
        );
        assert!(g.check_watchdog(1.051, &mut events));
        assert!(!g.check_watchdog(1.2, &mut events), "one hold, one event");
        assert!(g.is_holding());
        let t = g
            .offer("reactive", &target(READY.to_vec()), 1.3, 3, &mut events)
            .expect("resumes");
        assert!(t.resumed && !g.is_holding());
        assert!(
            matches!(&events[0], SimEventKind::WatchdogHold { silent_s, .. } if (*silent_s - 0.051).abs() < 1e-9)
        );
        assert!(matches!(&events[1], SimEventKind::WatchdogResume { .. }));
        assert_eq!(g.counters().watchdog_holds, 1);
    }

    #[test]
    fn a_target_for_a_tick_outside_the_window_is_refused_as_stale() {
        let mut g = gate();
        let mut events = Vec::new();
        // The target answers tick 3: within 48 ticks of the sim's it passes.
        for sim_tick in [0, 3, 51] {
            assert!(
                g.offer(
                    "reactive",
                    &target(READY.to_vec()),
                    0.0,
                    sim_tick,
                    &mut events
                )
                .is_some(),
                "sim tick {sim_tick}"
            );
        }
        assert!(events.is_empty(), "{events:?}");
        // 49 ticks behind (a delayed or replayed command) and far ahead (a recording of a
        // longer run): refused, counted, one event each, the arm untouched.
        for sim_tick in [52, 10_000] {
            assert!(
                g.offer(
                    "reactive",
                    &target(READY.to_vec()),
                    0.0,
                    sim_tick,
                    &mut events
                )
                .is_none()
            );
        }
        let mut far = gate();
        assert!(
            far.offer(
                "reactive",
                &target(READY.to_vec()),
                0.0,
                u64::MAX,
                &mut events
            )
            .is_none()
        );
        assert_eq!(g.counters().stale, 2);
        assert_eq!(g.counters().accepted, 3);
        assert!(matches!(
            &events[0],
            SimEventKind::CommandRejected {
                reason: RejectReason::Stale {
                    tick: 3,
                    sim_tick: 52
                },
                ..
            }
        ));
        assert_eq!(events.len(), 3);
    }
}
