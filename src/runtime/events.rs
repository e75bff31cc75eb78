//! The event log: one JSON object per line for every lifecycle event and every decision.
//!
//! Every event ([`Event`], typed in `messages::events`) has `t` (capture time, seconds), `wall`
//! (seconds since the run started), `actor` and `event`, plus fields of its own. Events go to an optional file (`--events FILE`), to
//! `tracing`, and to subscribers (the demo's live timeline, tests) through bounded channels that
//! drop rather than slow the pipeline. The [`MediaClock`] gives lifecycle events a capture time:
//! the latest capture timestamp any actor has handled.

use crate::messages::events::{Event, EventKind};
use crossbeam_channel::{Receiver, Sender};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

/// Microsecond resolution is plenty for the log, and keeps its lines short.
fn round6(x: f64) -> f64 {
    (x * 1e6).round() / 1e6
}

/// The latest capture time handled anywhere in the pipeline.
#[derive(Default)]
pub struct MediaClock(AtomicU64);

impl MediaClock {
    pub fn advance(&self, t: f64) {
        let _ = self
            .0
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |bits| {
                (t > f64::from_bits(bits)).then_some(t.to_bits())
            });
    }

    pub fn now(&self) -> f64 {
        f64::from_bits(self.0.load(Ordering::Acquire))
    }
}

pub struct EventLog {
    started: Instant,
    pub clock: MediaClock,
    file: Mutex<Option<BufWriter<File>>>,
    subscribers: Mutex<Vec<Sender<Event>>>,
}

impl EventLog {
    pub fn new(started: Instant) -> Self {
        EventLog {
            started,
            clock: MediaClock::default(),
            file: Mutex::new(None),
            subscribers: Mutex::new(Vec::new()),
        }
    }

    pub fn write_to(&self, path: &Path) -> std::io::Result<()> {
        let f = File::create(path)?;
        *self.file.lock().unwrap_or_else(|e| e.into_inner()) = Some(BufWriter::new(f));
        Ok(())
    }

    /// A channel that receives every event from now on; `capacity` bounds what a slow reader
    /// can hold back (beyond it, events to that reader are dropped, never blocking the pipeline).
    pub fn subscribe(&self, capacity: usize) -> Receiver<Event> {
        self.add_subscriber(crossbeam_channel::bounded(capacity))
    }

    /// A channel that receives every event from now on and drops none, for a reader that
    /// drains it as the run goes: the evaluation, whose scores need every event. A bounded
    /// channel big enough never to drop would also allocate and touch all its slots at once
    /// (at 2^20 events, a few percent of a simulated meeting's CPU).
    pub fn subscribe_all(&self) -> Receiver<Event> {
        self.add_subscriber(crossbeam_channel::unbounded())
    }

    fn add_subscriber(&self, (tx, rx): (Sender<Event>, Receiver<Event>)) -> Receiver<Event> {
        self.subscribers
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push(tx);
        rx
    }

    /// The instant `wall` counts from.
    pub fn started(&self) -> Instant {
        self.started
    }

    pub fn wall(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    /// Records an event at capture time `t`.
    pub fn emit(&self, t: f64, actor: &str, kind: EventKind) {
        let e = Event {
            t: round6(t),
            wall: round6(self.wall()),
            actor: actor.to_string(),
            kind,
        };
        let line = serde_json::to_string(&e).expect("events are plain data");
        tracing::debug!(target: "avatar::events", "{line}");
        let written = self
            .file
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .as_mut()
            .map(|w| writeln!(w, "{line}"));
        if let Some(Err(err)) = written {
            tracing::error!("cannot write the event log: {err}");
        }
        self.subscribers
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .retain(|s| {
                !matches!(
                    s.try_send(e.clone()),
                    Err(crossbeam_channel::TrySendError::Disconnected(_))
                )
            });
    }

    /// A lifecycle event, stamped with the media clock.
    pub fn lifecycle(&self, actor: &str, kind: EventKind) {
        self.emit(self.clock.now(), actor, kind);
    }

    pub fn flush(&self) {
        if let Some(w) = self.file.lock().unwrap_or_else(|e| e.into_inner()).as_mut() {
            let _ = w.flush();
        }
    }
}
