//! `zenarm sim`: controls a running sim through its `sim/control` queryable: pause,
//! resume, step, reset, and which command source it follows.
//!
//! ```text
//! zenarm up --only sim --start-paused &    # tick 0 published, nothing stepped
//! zenarm sim step 10                        # ten ticks, then paused again
//! zenarm sim resume
//! zenarm sim pause
//! zenarm sim reset --q 0 -0.785 0 -2.356 0 1.571 0.785
//! zenarm sim source optimizer               # follow cmd/optimizer from now on
//! ```
//!
//! Each prints the sim's tick after the request (`tick N`) and exits 0, or exits non-zero
//! with the sim's reason when it refuses (a step while it runs, a reset with the wrong
//! number of joints) or when no sim answers. Behind an access-controlled router only the
//! `operator` role may query `sim/control` (`--zenoh-config
//! config/zenoh/acl-client-operator.json5`); any other role's request goes unanswered.

use std::time::Duration;

use clap::Subcommand;
use zenarm_messages::{ControlReply, ControlRequest, Message, decode, encode, keys};

use crate::UsageError;

/// Sim control commands.
#[derive(Debug, Subcommand)]
pub enum SimCommand {
    /// Stop advancing time (the arm is held where it is; states stop).
    Pause,
    /// Advance time again (also ends a `--start-paused` sim's wait).
    Resume,
    /// While paused, advance exactly TICKS ticks; returns once they are done.
    Step {
        /// Number of ticks (at least 1).
        #[arg(default_value_t = 1)]
        ticks: u32,
    },
    /// Reset time to tick 0 and the arm to a pose at rest.
    #[command(allow_negative_numbers = true)]
    Reset {
        /// Joint positions to reset to, rad, one per joint, moved into the joint limits
        /// (default: the sim's configured start).
        #[arg(long, value_name = "Q", num_args = 1..)]
        q: Option<Vec<f64>>,
    },
    /// Follow joint targets from `cmd/<SOURCE>` only (the arm is held until that source
    /// answers).
    Source {
        /// The source's name ([A-Za-z0-9_.-], up to 64 bytes), e.g. reactive, optimizer.
        source: String,
    },
}

impl SimCommand {
    /// The control request this command sends; a usage error if it could never be valid.
    pub fn request(self) -> Result<ControlRequest, UsageError> {
        let request = match self {
            SimCommand::Pause => ControlRequest::Pause,
            SimCommand::Resume => ControlRequest::Resume,
            SimCommand::Step { ticks } => ControlRequest::Step { ticks },
            SimCommand::Reset { q } => ControlRequest::Reset { q },
            SimCommand::Source { source } => ControlRequest::SelectSource { source },
        };
        request
            .validate()
            .map_err(|e| UsageError(format!("invalid control request: {e}")))?;
        Ok(request)
    }
}

/// Sends `request` to `robot`'s sim and returns its tick after it, waiting at most
/// `wait` for the reply (a `Step` is answered once its ticks are done). An error with the
/// sim's reason when it refuses, or when no sim answers in time.
pub fn send(
    session: &zenoh::Session,
    robot: &str,
    request: &ControlRequest,
    wait: Duration,
) -> anyhow::Result<u64> {
    let key = keys::control(robot)?;
    let started = std::time::Instant::now();
    let reply = zenarm_runtime::query_first(session, &key, encode(request), wait)?;
    let payload = reply.ok_or_else(|| {
        // Zenoh ends a query at once when nothing it can reach serves the key; only a
        // sim that serves it and does not answer makes the query wait its time out.
        let waited = started.elapsed() >= wait;
        // A step is answered once its ticks are done: a lockstep sim takes them only as
        // fast as its participants answer.
        let step = match request {
            ControlRequest::Step { ticks } if waited => format!(
                ", or it has not done the {ticks} ticks yet (a lockstep sim steps as its \
                 participants answer; --timeout waits longer)"
            ),
            _ => String::new(),
        };
        let when = if waited {
            format!(" within {wait:?}")
        } else {
            " (nothing reachable serves it)".to_owned()
        };
        anyhow::anyhow!(
            "no sim answered {key}{when}: is a sim for robot {robot:?} running and \
             reachable? (behind an access-controlled router only the operator role may \
             control the sim){step}"
        )
    })?;
    match decode::<ControlReply>(&payload) {
        Ok(ControlReply::Done { tick }) => Ok(tick),
        Ok(ControlReply::Refused { detail }) => anyhow::bail!("the sim refused: {detail}"),
        Ok(other) => anyhow::bail!("{key} answered with an unexpected reply: {other:?}"),
        Err(e) => anyhow::bail!("{key} answered with a bad reply: {e}"),
    }
}
