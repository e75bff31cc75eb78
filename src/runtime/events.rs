//! The event log: one JSON object per line for every lifecycle event and every decision.
//!
//! Every event has `t` (capture time, seconds), `wall` (seconds since the run started), `actor`
//! and `event`, plus fields of its own. Events go to an optional file (`--events FILE`), to
//! `tracing`, and to subscribers (the demo's live timeline, tests) through bounded channels that
//! drop rather than slow the pipeline. The [`MediaClock`] gives lifecycle events a capture time:
//! the latest capture timestamp any actor has handled.

use crossbeam_channel::{Receiver, Sender};
use serde_json::{Map, Value};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

/// One line of the event log.
#[derive(Clone, Debug)]
pub struct Event {
    pub t: f64,
    pub wall: f64,
    pub actor: String,
    pub event: String,
    pub fields: Map<String, Value>,
}

impl Event {
    pub fn to_json(&self) -> Value {
        let mut m = Map::new();
        m.insert("t".into(), round6(self.t));
        m.insert("wall".into(), round6(self.wall));
        m.insert("actor".into(), Value::String(self.actor.clone()));
        m.insert("event".into(), Value::String(self.event.clone()));
        for (k, v) in &self.fields {
            m.insert(k.clone(), v.clone());
        }
        Value::Object(m)
    }

    pub fn get_f64(&self, key: &str) -> Option<f64> {
        self.fields.get(key).and_then(Value::as_f64)
    }

    pub fn get_str(&self, key: &str) -> Option<&str> {
        self.fields.get(key).and_then(Value::as_str)
    }
}

fn round6(x: f64) -> Value {
    serde_json::Number::from_f64((x * 1e6).round() / 1e6).map_or(Value::Null, Value::Number)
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
        let (tx, rx) = crossbeam_channel::bounded(capacity);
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
    pub fn emit(&self, t: f64, actor: &str, event: &str, fields: Map<String, Value>) {
        let e = Event {
            t,
            wall: self.wall(),
            actor: actor.to_string(),
            event: event.to_string(),
            fields,
        };
        tracing::debug!(target: "avatar::events", actor, event, t, fields = %serde_json::Value::Object(e.fields.clone()));
        let written = self
            .file
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .as_mut()
            .map(|w| writeln!(w, "{}", e.to_json()));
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
    pub fn lifecycle(&self, actor: &str, event: &str, fields: Map<String, Value>) {
        self.emit(self.clock.now(), actor, event, fields);
    }

    pub fn flush(&self) {
        if let Some(w) = self.file.lock().unwrap_or_else(|e| e.into_inner()).as_mut() {
            let _ = w.flush();
        }
    }
}

/// Builds the fields of an event: `fields!{"count" => 3, "edge" => name}`.
#[macro_export]
macro_rules! fields {
    () => { serde_json::Map::new() };
    ($($k:expr => $v:expr),+ $(,)?) => {{
        let mut m = serde_json::Map::new();
        $( m.insert(String::from($k), serde_json::json!($v)); )+
        m
    }};
}
