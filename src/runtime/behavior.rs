//! What an actor file implements: [`Behavior`], the part of an actor the runtime hosts.
//!
//! A behavior is a thin shell over a pure core: it takes a [`Message`], calls its core with the
//! message's capture time, and sends what the core produced through its [`Outbox`]. The runtime
//! wraps every call in panic protection, timing and fault injection, so behaviors stay free of
//! supervision concerns. Capture threads get a [`SourceSender`] from the [`StartContext`].

use super::edge::{Edge, Mailbox};
use super::env::{Env, MotorOwner, Motors};
use super::events::EventLog;
use super::lifecycle::Lifecycle;
use super::simtime::SimTime;
use super::stats::ActorStats;
use crate::messages::events::EventKind;
use crate::messages::{Message, MessageKind};
use crate::pipeline::schema::OverflowPolicy;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, RwLock};
use std::time::Duration;

pub trait Behavior: Send + 'static {
    /// Runs on the actor's own thread before any message: open devices, spawn capture threads.
    /// An error here is a crash (and at pipeline start, a fatal one).
    fn start(&mut self, _ctx: &mut StartContext<'_>) -> Result<(), String> {
        Ok(())
    }

    /// One message from an input edge or from the actor's own capture thread. An error is a crash.
    fn handle(&mut self, msg: Message, out: &mut Outbox<'_>) -> Result<(), String>;

    /// Runs when the actor stops for any reason, crash included: release what must not wait
    /// for `Drop` (motors first).
    fn stop(&mut self) {}
}

/// Output edges of one actor by message kind; swapped by the runtime on reload.
pub type Routes = HashMap<MessageKind, Vec<Arc<Edge>>>;

/// Where a behavior's outputs go.
pub struct Outbox<'a> {
    pub(super) actor: &'a str,
    pub(super) routes: &'a RwLock<Routes>,
    pub(super) events: &'a EventLog,
    pub(super) stats: &'a ActorStats,
}

impl Outbox<'_> {
    /// Sends a message on every edge wired to the output port of its kind.
    pub fn send(&mut self, msg: Message) {
        let edges = self
            .routes
            .read()
            .unwrap_or_else(|e| e.into_inner())
            .get(&msg.kind())
            .cloned();
        self.stats.emitted.fetch_add(1, Ordering::Relaxed);
        if let Some(edges) = edges {
            for edge in edges {
                edge.push(msg.clone());
            }
        }
    }

    /// Records a decision in the event log at capture time `t`.
    pub fn event(&self, t: f64, event: EventKind) {
        self.events.emit(t, self.actor, event);
    }

    pub fn actor(&self) -> &str {
        self.actor
    }
}

/// What a behavior may reach while starting.
pub struct StartContext<'a> {
    pub(super) actor: &'a str,
    /// 1 for the actor's first instance in this run, then one more per restart or reload.
    pub(super) instance: u64,
    pub(super) env: &'a Arc<Env>,
    pub(super) mailbox: &'a Arc<Mailbox>,
    pub(super) sources: &'a Mutex<Vec<Arc<Edge>>>,
    pub(super) stats: &'a Arc<ActorStats>,
    pub(super) lifecycle: &'a crossbeam_channel::Sender<Lifecycle>,
}

impl StartContext<'_> {
    pub fn actor(&self) -> &str {
        self.actor
    }

    pub fn env(&self) -> &Arc<Env> {
        self.env
    }

    /// Whether an earlier instance of this actor ran in this run (it crashed, was killed or
    /// reloaded): what it wrote is this run's too, to be continued, not started over.
    pub fn is_restart(&self) -> bool {
        self.instance > 1
    }

    /// Hands this actor's motors to the runtime: they are stopped on a crash, an escalation and
    /// at shutdown, and by the watchdog when no handler of this actor finishes for
    /// `dead_link_s` while they may be moving. Replaces an earlier instance's registration.
    pub fn register_motors(&mut self, motors: Arc<dyn Motors>, dead_link_s: f64) {
        self.stats.note_progress(self.env.now());
        self.env.register_motors(MotorOwner {
            actor: self.actor.to_string(),
            motors,
            stats: self.stats.clone(),
            dead_link_s,
        });
    }

    /// A bounded channel from a capture thread into this actor. The edge is named
    /// `"<actor>.<name>"` in stats and drop events, and keeps its queue and counters across
    /// restarts of the actor.
    pub fn source(&mut self, name: &str, capacity: usize, policy: OverflowPolicy) -> SourceSender {
        let full = format!("{}.{name}", self.actor);
        let mut sources = self.sources.lock().unwrap_or_else(|e| e.into_inner());
        let edge = match sources.iter().find(|e| e.name == full) {
            Some(e) if e.capacity == capacity && e.policy == policy => e.clone(),
            _ => {
                let e = Arc::new(Edge::new(
                    full.clone(),
                    capacity,
                    policy,
                    self.mailbox.clone(),
                    self.env.shutdown.clone(),
                ));
                sources.retain(|old| old.name != full);
                sources.push(e.clone());
                e
            }
        };
        SourceSender {
            actor: self.actor.to_string(),
            sim_time: self.env.sim_time().cloned(),
            edge,
            mailbox: self.mailbox.clone(),
            stats: self.stats.clone(),
            lifecycle: self.lifecycle.clone(),
            finished: Arc::new(AtomicBool::new(false)),
            closed: Arc::new(AtomicBool::new(false)),
        }
    }
}

/// A capture thread and the sender it feeds. Stopping closes the sender, then waits for the
/// thread, so no capture thread outlives its actor.
pub struct CaptureThread {
    sender: SourceSender,
    thread: std::thread::JoinHandle<()>,
}

impl CaptureThread {
    pub fn new(sender: SourceSender, thread: std::thread::JoinHandle<()>) -> Self {
        CaptureThread { sender, thread }
    }

    pub fn stop(self) {
        self.sender.close();
        let _ = self.thread.join();
    }
}

/// The capture thread's end of a source channel.
#[derive(Clone)]
pub struct SourceSender {
    actor: String,
    /// Woken on close, so a capture thread waiting for simulated time sees it.
    sim_time: Option<Arc<SimTime>>,
    edge: Arc<Edge>,
    mailbox: Arc<Mailbox>,
    stats: Arc<ActorStats>,
    lifecycle: crossbeam_channel::Sender<Lifecycle>,
    finished: Arc<AtomicBool>,
    closed: Arc<AtomicBool>,
}

impl SourceSender {
    /// Hands one captured item to the actor; false if it (or an older one) was dropped, or the
    /// sender was closed while waiting for room on a `block` channel.
    pub fn send(&self, msg: Message) -> bool {
        self.edge.push_cancellable(msg, &self.closed)
    }

    /// Tells the capture thread to end: its actor is stopping. Called from `Behavior::stop`.
    pub fn close(&self) {
        self.closed.store(true, Ordering::Release);
        if let Some(time) = &self.sim_time {
            time.interrupt();
        }
    }

    pub fn is_closed(&self) -> bool {
        self.closed.load(Ordering::Acquire)
    }

    /// A finite source reached its end: the run ends once the pipeline has drained.
    pub fn finish(&self) {
        if !self.finished.swap(true, Ordering::AcqRel) {
            let _ = self.lifecycle.send(Lifecycle::SourceFinished {
                actor: self.actor.clone(),
            });
        }
    }

    /// The device failed for good: the actor crashes with this reason.
    pub fn fail(&self, reason: String) {
        self.mailbox.fail_source(reason);
    }

    /// CPU time the capture thread spent, added to the actor's figures.
    pub fn add_cpu(&self, cpu: Duration) {
        self.stats.add_cpu(cpu);
    }
}
