//! The recorder on a Zenoh session: a subscriber on every key of one robot whose
//! samples a thread hands to a [`Recorder`].

use std::sync::mpsc::{RecvTimeoutError, Sender, channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use zenarm_messages::{WorldSnapshot, keys};
use zenoh::Wait;

use crate::recorder::{RecordStats, Recorder, now_ns};

enum Input {
    Put {
        key: String,
        payload: Vec<u8>,
        received_ns: u64,
    },
    Delete {
        key: String,
        received_ns: u64,
    },
    Seed(Box<WorldSnapshot>, u64),
}

/// Most samples the recorder thread takes between two updates of the shared stats.
const STATS_BATCH: usize = 256;

/// A running recorder: the subscriber and the thread that feeds the [`Recorder`].
pub struct Tap {
    subscriber: Option<zenoh::pubsub::Subscriber<()>>,
    tx: Option<Sender<Input>>,
    thread: Option<JoinHandle<Recorder>>,
    stats: Arc<Mutex<RecordStats>>,
}

impl std::fmt::Debug for Tap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Tap").finish_non_exhaustive()
    }
}

/// The key expression of everything a robot's nodes publish: `zenarm/<robot>/**`.
pub fn robot_keys(robot: &str) -> Result<String, zenarm_messages::keys::KeyError> {
    // Validates `robot` as a key segment.
    keys::state(robot)?;
    Ok(format!("{}/{robot}/**", keys::ROOT))
}

/// Subscribes to every key of robot `robot` on `session` and feeds `recorder` from a
/// thread of its own (the subscriber's callback only copies the sample out, so Zenoh's
/// threads are never held up and nothing is dropped).
pub fn tap(session: &zenoh::Session, robot: &str, recorder: Recorder) -> anyhow::Result<Tap> {
    let key = robot_keys(robot)?;
    let (tx, rx) = channel::<Input>();
    let stats = Arc::new(Mutex::new(recorder.stats().clone()));
    let thread_stats = stats.clone();
    let thread = std::thread::Builder::new()
        .name("recorder".into())
        .spawn(move || {
            let mut recorder = recorder;
            let take = |recorder: &mut Recorder, input: Input| match input {
                Input::Put {
                    key,
                    payload,
                    received_ns,
                } => recorder.ingest(&key, &payload, received_ns),
                Input::Delete { key, received_ns } => recorder.ingest_delete(&key, received_ns),
                Input::Seed(snapshot, received_ns) => recorder.seed(&snapshot, received_ns),
            };
            loop {
                match rx.recv_timeout(Duration::from_millis(100)) {
                    Ok(input) => {
                        // What is already queued (up to a batch), then the stats once
                        // for the batch: callers wait on them, and copying them per sample
                        // is wasted work.
                        take(&mut recorder, input);
                        for input in rx.try_iter().take(STATS_BATCH) {
                            take(&mut recorder, input);
                        }
                        if let Ok(mut shared) = thread_stats.lock() {
                            shared.clone_from(recorder.stats());
                        }
                    }
                    Err(RecvTimeoutError::Timeout) => {}
                    Err(RecvTimeoutError::Disconnected) => break,
                }
            }
            recorder
        })?;
    let callback_tx = tx.clone();
    let subscriber = session
        .declare_subscriber(key.clone())
        .callback(move |sample| {
            let key = sample.key_expr().as_str().to_owned();
            let received_ns = now_ns();
            let _ = callback_tx.send(match sample.kind() {
                zenoh::sample::SampleKind::Put => Input::Put {
                    key,
                    payload: sample.payload().to_bytes().into_owned(),
                    received_ns,
                },
                zenoh::sample::SampleKind::Delete => Input::Delete { key, received_ns },
            });
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot subscribe to {key}: {e}"))?;
    Ok(Tap {
        subscriber: Some(subscriber),
        tx: Some(tx),
        thread: Some(thread),
        stats,
    })
}

impl Tap {
    /// What the recorder has taken in so far.
    pub fn stats(&self) -> RecordStats {
        self.stats.lock().map(|s| s.clone()).unwrap_or_default()
    }

    /// Hands the recorder a sim's snapshot (the obstacles already in its world), in
    /// order with the samples: take it after [`tap`] so that no update in between is
    /// missed.
    pub fn seed(&self, snapshot: WorldSnapshot) {
        if let Some(tx) = &self.tx {
            let _ = tx.send(Input::Seed(Box::new(snapshot), now_ns()));
        }
    }

    /// Waits until the recorder has taken a message of tick `tick` (or later) on every
    /// key of `keys`, or `timeout`; says whether it has.
    pub fn wait_for_tick(&self, keys: &[String], tick: u64, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        loop {
            let stats = self.stats();
            if keys
                .iter()
                .all(|k| stats.last_tick.get(k).is_some_and(|t| *t >= tick))
            {
                return true;
            }
            if Instant::now() >= deadline {
                return false;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Stops: undeclares the subscriber, lets the thread take every sample already
    /// received, and returns the recorder.
    pub fn stop(mut self) -> anyhow::Result<Recorder> {
        if let Some(s) = self.subscriber.take() {
            let _ = s.undeclare().wait();
        }
        self.tx.take();
        let thread = self
            .thread
            .take()
            .ok_or_else(|| anyhow::anyhow!("the recorder was already stopped"))?;
        thread
            .join()
            .map_err(|_| anyhow::anyhow!("the recorder thread panicked"))
    }
}
