//! The actix actor that hosts one [`Behavior`] instance, and closes actix's supervision gaps.
//!
//! actix 0.13 kills an actor for good when a handler panics, and its `Supervisor` only restarts
//! after `ctx.stop()`. Here every call into the behavior runs under `catch_unwind`; a panic, an
//! error, an injected kill or a capture failure becomes `ctx.stop()` with a recorded
//! [`ExitReason`], and `stopped` (or, if the actor future itself was torn down, `Drop`) reports
//! the exit to the runtime's controller, which decides whether and what to restart. Data arrives
//! through edges (see `edge`); the actix mailbox only carries `Drain` and control messages.

use super::behavior::{Behavior, Outbox, Routes, StartContext};
use super::edge::{Edge, Mailbox, Waker};
use super::env::Env;
use super::lifecycle::{ExitReason, Lifecycle};
use super::stats::{ActorStats, thread_cpu_time};
use crate::messages::Message;
use actix::prelude::*;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::{Arc, Mutex, RwLock};
use std::time::{Duration, Instant};

/// Messages handled per `Drain` before yielding, so control messages are never starved.
const DRAIN_BUDGET: usize = 64;

/// What the runtime keeps for an actor's name across its instances.
#[derive(Default)]
pub struct Slot {
    pub mailbox: Arc<Mailbox>,
    pub inputs: RwLock<Vec<Arc<Edge>>>,
    pub sources: Mutex<Vec<Arc<Edge>>>,
    pub routes: RwLock<Routes>,
    pub stats: Arc<ActorStats>,
    /// On simulated time, a stalled actor handles nothing until this simulated time.
    pub held_until: Mutex<f64>,
    /// The instance that is up, from its start until its exit is reported.
    live: Mutex<Option<Arc<Mutex<Instance>>>>,
}

impl Slot {
    /// Every edge whose queue this actor drains: its inputs and its capture sources.
    pub fn queues(&self) -> Vec<Arc<Edge>> {
        let mut all = self
            .inputs
            .read()
            .unwrap_or_else(|e| e.into_inner())
            .clone();
        all.extend(
            self.sources
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .iter()
                .cloned(),
        );
        all
    }

    /// The instance that is up, if one is.
    pub fn live(&self) -> Option<Arc<Mutex<Instance>>> {
        self.live.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }
}

/// One instance of a behavior and the faults injected into its next handler. Its host calls it
/// on the actor's thread; on simulated time the controller calls it on its own thread, one turn
/// at a time, so a turn is not a hand-off between two threads (two thread switches each, most
/// of a meeting's kernel time).
pub struct Instance {
    name: Arc<str>,
    behavior: Option<Box<dyn Behavior>>,
    slot: Arc<Slot>,
    env: Arc<Env>,
    panic_next: bool,
    stall_next: Option<Duration>,
}

impl Instance {
    /// Not yet stopped.
    pub fn is_live(&self) -> bool {
        self.behavior.is_some()
    }

    /// As [`Instance::deliver`], on a thread that does not host the actor (the controller's on
    /// simulated time): the panic hook stands it for this actor meanwhile, so a driver's panic
    /// still stops its motors first.
    pub fn deliver_as_guest(&mut self, msg: Message) -> Result<(), ExitReason> {
        let _hosting = super::panic_stop::hosting_for_now(&self.env, &self.name);
        self.deliver(msg)
    }

    /// Calls the behavior on one message with panic protection, timing and injected faults.
    pub fn deliver(&mut self, msg: Message) -> Result<(), ExitReason> {
        let Some(behavior) = self.behavior.as_mut() else {
            return Ok(());
        };
        self.env.events.clock.advance(msg.t());
        let stall = self.stall_next.take();
        let panic_now = std::mem::take(&mut self.panic_next);
        let mut out = Outbox {
            actor: &self.name,
            routes: &self.slot.routes,
            events: &self.env.events,
            stats: &self.slot.stats,
        };
        let wall0 = Instant::now();
        let cpu0 = thread_cpu_time();
        let result = catch_unwind(AssertUnwindSafe(|| {
            if let Some(d) = stall {
                std::thread::sleep(d);
            }
            if panic_now {
                panic!("injected panic fault");
            }
            behavior.handle(msg, &mut out)
        }));
        self.slot
            .stats
            .record_handler(wall0.elapsed(), thread_cpu_time().saturating_sub(cpu0));
        self.slot.stats.note_progress(self.env.now());
        match result {
            Ok(Ok(())) => Ok(()),
            Ok(Err(e)) => Err(ExitReason::Error(e)),
            Err(payload) => Err(ExitReason::Panic(panic_message(payload.as_ref()))),
        }
    }
}

/// Runtime-to-actor control, through the actix mailbox.
#[derive(Message, Debug, Clone)]
#[rtype(result = "()")]
pub enum Control {
    /// Stop abruptly: nothing more is handled.
    Kill,
    /// Panic inside the next handler.
    Panic,
    /// Block the next handler this long.
    Stall(Duration),
    /// Stop normally (shutdown, reload, or a rest_for_one sibling's restart).
    Stop,
    /// On simulated time: the controller's turn found this failure (the behavior's, or a
    /// capture source's); the sender is dropped once the exit is reported.
    Crash(ExitReason, crossbeam_channel::Sender<()>),
    /// On simulated time: says that every control message before it has been handled; if one
    /// stopped the actor, the sender is dropped once the exit is reported.
    Sync(crossbeam_channel::Sender<()>),
}

#[derive(Message)]
#[rtype(result = "()")]
struct Drain;

struct AddrWaker(Recipient<Drain>);

impl Waker for AddrWaker {
    fn wake(&self) -> bool {
        self.0.try_send(Drain).is_ok()
    }
}

pub struct Host {
    name: Arc<str>,
    instance: u64,
    /// The behavior and the faults injected into it, which the controller's turns call too.
    core: Arc<Mutex<Instance>>,
    slot: Arc<Slot>,
    env: Arc<Env>,
    lifecycle: crossbeam_channel::Sender<Lifecycle>,
    exit: Option<ExitReason>,
    reported: bool,
    /// Round-robin position over the queues, so one busy edge cannot starve another.
    next_queue: usize,
    /// The controller's turn that crashed the actor: answered (dropped) after the exit report,
    /// so the controller sees the crash before simulated time moves on.
    turn_ack: Option<crossbeam_channel::Sender<()>>,
}

impl Host {
    pub fn new(
        name: Arc<str>,
        instance: u64,
        behavior: Box<dyn Behavior>,
        slot: Arc<Slot>,
        env: Arc<Env>,
        lifecycle: crossbeam_channel::Sender<Lifecycle>,
    ) -> Self {
        let core = Arc::new(Mutex::new(Instance {
            name: name.clone(),
            behavior: Some(behavior),
            slot: slot.clone(),
            env: env.clone(),
            panic_next: false,
            stall_next: None,
        }));
        Host {
            name,
            instance,
            core,
            slot,
            env,
            lifecycle,
            exit: None,
            reported: false,
            next_queue: 0,
            turn_ack: None,
        }
    }

    fn crash(&mut self, reason: ExitReason, ctx: &mut Context<Self>) {
        if self.exit.is_none() {
            self.exit = Some(reason);
        }
        ctx.stop();
    }

    fn core(&self) -> std::sync::MutexGuard<'_, Instance> {
        self.core.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn report_exit(&mut self) {
        if self.reported {
            return;
        }
        self.reported = true;
        self.slot.mailbox.install(None, false);
        *self.slot.live.lock().unwrap_or_else(|e| e.into_inner()) = None;
        let reason = self.exit.take().unwrap_or(ExitReason::Aborted);
        let _ = self.lifecycle.send(Lifecycle::Exited {
            actor: self.name.to_string(),
            instance: self.instance,
            reason,
        });
        self.turn_ack = None;
    }
}

pub fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        s.to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "panic with a non-text payload".into()
    }
}

impl Actor for Host {
    type Context = Context<Self>;

    fn started(&mut self, ctx: &mut Context<Self>) {
        super::panic_stop::hosting(&self.env, &self.name);
        // Control messages are few; data never comes through the actix mailbox.
        ctx.set_mailbox_capacity(64);
        let result = {
            let mut core = self.core();
            let behavior = core.behavior.as_mut().expect("a behavior until stopped");
            let mut start = StartContext {
                actor: &self.name,
                instance: self.instance,
                env: &self.env,
                mailbox: &self.slot.mailbox,
                sources: &self.slot.sources,
                stats: &self.slot.stats,
                lifecycle: &self.lifecycle,
            };
            catch_unwind(AssertUnwindSafe(|| behavior.start(&mut start))).unwrap_or_else(|p| {
                Err(format!(
                    "panic while starting: {}",
                    panic_message(p.as_ref())
                ))
            })
        };
        let _ = self.lifecycle.send(Lifecycle::Started {
            actor: self.name.to_string(),
            instance: self.instance,
            result: result.clone(),
        });
        match result {
            Ok(()) => {
                *self.slot.live.lock().unwrap_or_else(|e| e.into_inner()) = Some(self.core.clone());
                self.slot.mailbox.install(
                    Some(Box::new(AddrWaker(ctx.address().recipient()))),
                    self.env.sim_time().is_some(),
                );
                // Whatever queued while the actor was down.
                ctx.notify(Drain);
            }
            Err(e) => self.crash(ExitReason::StartFailed(e), ctx),
        }
    }

    fn stopped(&mut self, _ctx: &mut Context<Self>) {
        let behavior = self.core().behavior.take();
        let stopped = behavior.map(|mut b| {
            catch_unwind(AssertUnwindSafe(|| {
                b.stop();
                drop(b);
            }))
        });
        if let Some(Err(p)) = stopped {
            tracing::error!(actor = %self.name, "panic while stopping: {}", panic_message(p.as_ref()));
        }
        self.report_exit();
    }
}

impl Drop for Host {
    fn drop(&mut self) {
        // Reached without `stopped` only when the actor's future was torn down by a panic that
        // escaped actix: the exit must still be reported so the actor is restarted.
        let behavior = self.core().behavior.take();
        if let Some(mut b) = behavior {
            let _ = catch_unwind(AssertUnwindSafe(|| b.stop()));
        }
        self.report_exit();
    }
}

impl Handler<Drain> for Host {
    type Result = ();

    fn handle(&mut self, _: Drain, ctx: &mut Context<Self>) {
        self.slot.mailbox.begin_drain();
        if let Some(reason) = self.slot.mailbox.take_source_failure() {
            return self.crash(ExitReason::Error(reason), ctx);
        }
        if self.env.sim_time().is_some() {
            // Messages wait for the controller's turns.
            return;
        }
        let queues = self.slot.queues();
        if queues.is_empty() {
            return;
        }
        let mut handled = 0;
        let mut idle_in_a_row = 0;
        while handled < DRAIN_BUDGET && idle_in_a_row < queues.len() {
            let q = &queues[self.next_queue % queues.len()];
            self.next_queue = self.next_queue.wrapping_add(1);
            match q.try_pop() {
                Some(msg) => {
                    idle_in_a_row = 0;
                    handled += 1;
                    let delivered = self.core().deliver(msg);
                    if let Err(reason) = delivered {
                        return self.crash(reason, ctx);
                    }
                }
                None => idle_in_a_row += 1,
            }
        }
        if handled == DRAIN_BUDGET {
            ctx.notify(Drain);
        }
    }
}

impl Handler<Control> for Host {
    type Result = ();

    fn handle(&mut self, c: Control, ctx: &mut Context<Self>) {
        match c {
            Control::Kill => self.crash(ExitReason::Killed, ctx),
            Control::Panic => self.core().panic_next = true,
            Control::Stall(d) => match self.env.sim_time() {
                // A stall on simulated time lasts simulated time: the actor takes no turn.
                Some(time) => {
                    *self
                        .slot
                        .held_until
                        .lock()
                        .unwrap_or_else(|e| e.into_inner()) = time.now() + d.as_secs_f64();
                }
                None => self.core().stall_next = Some(d),
            },
            Control::Stop => self.crash(ExitReason::Shutdown, ctx),
            Control::Crash(reason, done) => {
                self.turn_ack = Some(done);
                self.crash(reason, ctx);
            }
            Control::Sync(done) => {
                let _ = done.send(());
            }
        }
    }
}
