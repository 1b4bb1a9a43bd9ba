//! Recording, replay and live view of a zenarm robot's traffic, in the formats Foxglove
//! (and its open-source forks) open with no plugin.
//!
//! - [`Recorder`]: the pure core. Each Zenoh sample goes to a raw channel (`/raw/<key>`,
//!   the wire frame byte for byte, message encoding [`RAW_ENCODING`]) and, once decoded,
//!   to Foxglove's published schemas: `/tf` (`foxglove.FrameTransforms`, every link frame),
//!   `/joint_states` and `/targets/<source>` (`foxglove.JointStates`), `/robot/collision`
//!   and `/obstacles` (`foxglove.SceneUpdate`: capsules and obstacle primitives),
//!   `/events` (`foxglove.Log`), `/distances` and `/status/<node>` (JSON with a JSON
//!   schema). It logs on a Foxglove [`foxglove::Context`]; the sinks attached to that
//!   context decide where it goes: an MCAP file, the Foxglove WebSocket server, or both.
//! - [`live::tap`]: the recorder behind a Zenoh subscriber on `zenarm/<robot>/**`.
//! - [`replay`]: the raw channels of a recording back onto Zenoh.
//!
//! The crate is the `foxglove` SDK crate's client: its MCAP writer, its message types
//! (the published `foxglove.*` protobuf schemas) and its WebSocket server, all from one
//! crate maintained by Foxglove, instead of hand-written schemas and a hand-written
//! WebSocket protocol. Recordings are read back with the `mcap` crate, which the SDK
//! writes with.

pub mod live;
mod recorder;
pub mod replay;
pub mod scene;

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::sync::Arc;

pub use foxglove;
pub use recorder::{
    ChannelError, LogClock, MAX_KEYS, META_PROTOCOL_VERSION, META_ZENOH_KEY, RAW_ENCODING,
    RAW_PREFIX, RecordStats, Recorder, now_ns, topics,
};

/// An MCAP file being written from a Foxglove context.
pub type McapFile = foxglove::McapWriterHandle<BufWriter<File>>;

/// Creates `path` (refusing to overwrite an existing file) and returns a fresh context
/// whose every channel is written to it. Close the handle to finish the file (its
/// summary and index); a file whose writer never closed still holds every chunk that was
/// flushed.
pub fn create_mcap(path: &Path) -> anyhow::Result<(Arc<foxglove::Context>, McapFile)> {
    let ctx = foxglove::Context::new();
    let writer = ctx
        .mcap_writer()
        .create_new_buffered_file(path)
        .map_err(|e| match e {
            foxglove::FoxgloveError::IoError(io)
                if io.kind() == std::io::ErrorKind::AlreadyExists =>
            {
                anyhow::anyhow!(
                    "{} exists: remove it or choose another --out",
                    path.display()
                )
            }
            e => anyhow::anyhow!("cannot create {}: {e}", path.display()),
        })?;
    Ok((ctx, writer))
}

/// Serves `ctx`'s channels over the Foxglove WebSocket protocol on `host:port` (port 0:
/// chosen by the OS; read it back from the handle). Must not be called from inside an
/// async runtime.
pub fn serve_websocket(
    ctx: &Arc<foxglove::Context>,
    host: &str,
    port: u16,
) -> anyhow::Result<foxglove::WebSocketServerHandle> {
    ctx.websocket_server()
        .name("zenarm")
        .bind(host, port)
        .start_blocking()
        .map_err(|e| anyhow::anyhow!("cannot serve the Foxglove WebSocket on {host}:{port}: {e}"))
}
