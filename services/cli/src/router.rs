//! `zenarm router`: a Zenoh session in router mode, until Ctrl-C or SIGTERM.
//!
//! ```text
//! zenarm router                                   # listens on tcp/127.0.0.1:7447
//! zenarm router --listen tcp/0.0.0.0:7447         # reachable from other machines
//! zenarm router --zenoh-config config/zenoh/router.json5
//! ```
//!
//! It is Zenoh's own router (the `zenoh` crate's router mode, the code `zenohd` runs),
//! built into the `zenarm` binary so a deployment needs nothing but zenarm: `zenohd` would
//! be a separate install of the same Zenoh version. It prints the locators it listens
//! on, one per line (`listening on tcp/127.0.0.1:7447`), so a port chosen by the OS
//! (`--listen tcp/127.0.0.1:0`) can be read back.

use std::io::Write;
use std::time::Duration;

use zenarm_runtime::{Shutdown, ZenohArgs};
use zenoh::Wait;

/// Runs the router until a signal arrives.
pub fn run(zenoh: &ZenohArgs) -> anyhow::Result<()> {
    let mut args = zenoh.clone();
    if args.zenoh_config.is_none() {
        args.zenoh_mode = Some("router".into());
    }
    let config = args.hub_config()?;
    let shutdown = Shutdown::on_signals()?;
    let session = zenarm_runtime::open(config)?;
    let mut out = std::io::stdout().lock();
    for locator in zenarm_runtime::listening_endpoints(&session) {
        writeln!(out, "listening on {locator}")?;
    }
    out.flush()?;
    drop(out);
    while !shutdown.is_triggered() {
        std::thread::sleep(Duration::from_millis(50));
    }
    session
        .close()
        .wait()
        .map_err(|e| anyhow::anyhow!("closing the router session: {e}"))
}
