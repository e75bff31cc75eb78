//! The runtime: starts a validated pipeline on actix, supervises it, injects faults, reloads it.
//!
//! [`Runtime`] is the controller. It owns the edges and one [`host::Slot`] per actor name, starts
//! each actor on its own arbiter thread with a behavior built by the [`Registry`] its caller
//! handed in, and runs a small loop ([`Runtime::poll`]) over lifecycle reports from the hosts: a
//! crash (a failed rebuild included) is answered by the [`supervisor::SupervisorCore`] (restart,
//! leave down, or escalate), faults fire when the pipeline's capture time reaches them, drops are
//! reported, and the end of a finite source ends the run once the pipeline has drained. A
//! [`watchdog::Watchdog`] stops a base whose driver stalls. On every way out (escalation,
//! shutdown, Ctrl-C, a panic of the controller itself) the base's motors are stopped first.

pub mod behavior;
pub mod devices;
pub mod edge;
pub mod env;
pub mod events;
pub mod host;
pub mod lifecycle;
mod panic_stop;
pub mod registry;
pub mod reload;
pub mod simtime;
pub mod stats;
mod stepped;
pub mod supervisor;
pub mod watchdog;

pub use env::{Env, Motors};
pub use lifecycle::{ExitReason, Lifecycle, Outcome, StartError};
pub use registry::{ActorKind, Registry};
pub use reload::ReloadPlan;

use crate::messages::Message;
use crate::messages::events::{EventKind, MotorStopCause};
use crate::pipeline::schema::{OverflowPolicy, RestartPolicy};
use crate::pipeline::spec::{ActorSpec, EdgeSpec, FaultKind, FaultSpec, PipelineSpec, PortRef};
use actix::prelude::*;
use edge::Edge;
use host::{Control, Host, Slot};
use stats::ActorReport;
use std::collections::{HashMap, VecDeque};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};
use supervisor::{Decision, SupervisorCore};

/// How long an actor may take to start (open its device) before the run gives up on it.
const START_TIMEOUT: Duration = Duration::from_secs(10);
/// How long a stopping actor may take to finish its current handler.
const STOP_TIMEOUT: Duration = Duration::from_secs(3);
/// How often drop counts are turned into `dropped` events.
const DROP_REPORT_EVERY_S: f64 = 0.5;
/// Consecutive empty polls after a source finished before the run counts as drained.
const QUIET_POLLS: u32 = 3;

/// When [`Runtime::run`] ends a run besides the pipeline's own reasons.
#[derive(Default)]
pub struct RunLimits {
    /// Capture seconds, or wall seconds if those come first.
    pub duration_s: Option<f64>,
    /// Ctrl-C, SIGTERM, or any other request to stop.
    pub interrupt: Option<crossbeam_channel::Receiver<()>>,
    /// The pipeline file to watch and reload on change.
    pub watch: Option<std::path::PathBuf>,
}

/// A fault to inject, and whether it has fired.
#[derive(Clone, Debug)]
struct PendingFault {
    spec: FaultSpec,
    fired: bool,
}

fn pending(faults: &[FaultSpec], now: f64) -> Vec<PendingFault> {
    faults
        .iter()
        .map(|f| PendingFault {
            spec: f.clone(),
            fired: f.at_s < now,
        })
        .collect()
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum State {
    Starting,
    Up,
    Stopping,
    Down,
}

struct Running {
    spec: ActorSpec,
    slot: Arc<Slot>,
    arbiter: Arbiter,
    addr: Option<Addr<Host>>,
    instance: u64,
    state: State,
}

impl Running {
    fn new(spec: ActorSpec) -> Self {
        Running {
            arbiter: new_arbiter(&spec.name),
            spec,
            slot: Arc::new(Slot::default()),
            addr: None,
            instance: 0,
            state: State::Down,
        }
    }
}

pub struct Runtime {
    _system: SystemRunner,
    registry: Registry,
    env: Arc<Env>,
    spec: PipelineSpec,
    actors: Vec<Running>,
    edges: HashMap<(PortRef, PortRef), Arc<Edge>>,
    supervisor: SupervisorCore,
    lifecycle_tx: crossbeam_channel::Sender<Lifecycle>,
    lifecycle_rx: crossbeam_channel::Receiver<Lifecycle>,
    /// Reports that arrived while the controller waited for a particular one, and crashes the
    /// controller found itself (a rebuild that failed).
    pending: VecDeque<Lifecycle>,
    /// The pipeline file's faults (replaced on reload) and the command line's (kept).
    file_faults: Vec<PendingFault>,
    cli_faults: Vec<PendingFault>,
    source_finished: bool,
    quiet_polls: u32,
    reported_drops: HashMap<String, u64>,
    last_drop_report: f64,
    escalation: Option<String>,
    watchdog: Option<watchdog::Watchdog>,
    /// On simulated time, each actor's rank in the order of turns (`stepped::ranks`).
    ranks: Vec<usize>,
    shut_down: bool,
}

impl Runtime {
    /// Starts every actor of `spec` in file order, each built by `registry`; an actor that cannot
    /// start stops the ones already started (base first) and is reported. `cli_faults` are
    /// injected besides the file's, and survive reloads.
    pub fn start(
        registry: Registry,
        spec: PipelineSpec,
        env: Arc<Env>,
        cli_faults: Vec<FaultSpec>,
    ) -> Result<Runtime, StartError> {
        let system = System::new();
        panic_stop::install();
        let (lifecycle_tx, lifecycle_rx) = crossbeam_channel::unbounded();
        let supervisor = SupervisorCore::new(spec.groups.clone(), policies(&spec));
        // On simulated time the controller runs the watchdog's rounds itself.
        let watchdog = match env.sim_time() {
            Some(_) => None,
            None => Some(
                watchdog::Watchdog::start(env.clone()).map_err(|e| StartError {
                    actor: "runtime".into(),
                    kind: "watchdog",
                    message: e.to_string(),
                })?,
            ),
        };
        let mut rt = Runtime {
            _system: system,
            registry,
            env,
            file_faults: pending(&spec.faults, f64::NEG_INFINITY),
            cli_faults: pending(&cli_faults, f64::NEG_INFINITY),
            spec: spec.clone(),
            actors: spec.actors.iter().cloned().map(Running::new).collect(),
            edges: HashMap::new(),
            supervisor,
            lifecycle_tx,
            lifecycle_rx,
            pending: VecDeque::new(),
            source_finished: false,
            quiet_polls: 0,
            reported_drops: HashMap::new(),
            last_drop_report: 0.0,
            escalation: None,
            watchdog,
            ranks: stepped::ranks(&spec),
            shut_down: false,
        };
        rt.rebuild_edges(&spec.edges);
        for i in 0..rt.actors.len() {
            if let Err(message) = rt.start_and_wait(i) {
                let actor = rt.actors[i].spec.name.clone();
                let kind = rt.actors[i].spec.kind.name;
                rt.shutdown();
                return Err(StartError {
                    actor,
                    kind,
                    message,
                });
            }
        }
        Ok(rt)
    }

    pub fn env(&self) -> &Arc<Env> {
        &self.env
    }

    pub fn spec(&self) -> &PipelineSpec {
        &self.spec
    }

    fn index(&self, actor: &str) -> Option<usize> {
        self.actors.iter().position(|r| r.spec.name == actor)
    }

    /// Creates the edges of `specs` (keeping existing ones that did not change, moving the queue
    /// of changed ones) and points every slot's inputs and routes at them.
    fn rebuild_edges(&mut self, specs: &[EdgeSpec]) {
        let mut old = std::mem::take(&mut self.edges);
        for es in specs {
            let key = (es.from.clone(), es.to.clone());
            let consumer = match self.actors.iter().find(|r| r.spec.name == es.to.actor) {
                Some(r) => r.slot.mailbox.clone(),
                None => continue,
            };
            let edge = match old.remove(&key) {
                Some(e) if e.capacity == es.capacity && e.policy == es.policy => e,
                previous => {
                    let e = Arc::new(Edge::new(
                        es.name(),
                        es.capacity,
                        es.policy,
                        consumer,
                        self.env.shutdown.clone(),
                    ));
                    if let Some(p) = previous {
                        p.transfer_into(&e);
                    }
                    e
                }
            };
            self.edges.insert(key, edge);
        }
        for gone in old.values() {
            gone.remove();
        }
        for r in &self.actors {
            let inputs: Vec<Arc<Edge>> = specs
                .iter()
                .filter(|e| e.to.actor == r.spec.name)
                .filter_map(|e| self.edges.get(&(e.from.clone(), e.to.clone())).cloned())
                .collect();
            let mut routes = behavior::Routes::new();
            for e in specs.iter().filter(|e| e.from.actor == r.spec.name) {
                if let Some(edge) = self.edges.get(&(e.from.clone(), e.to.clone())) {
                    routes.entry(e.kind).or_default().push(edge.clone());
                }
            }
            *r.slot.inputs.write().unwrap_or_else(|e| e.into_inner()) = inputs;
            *r.slot.routes.write().unwrap_or_else(|e| e.into_inner()) = routes;
            // Messages may be waiting on a new input.
            r.slot.mailbox.wake();
        }
    }

    /// Builds a fresh behavior for actor `i` and starts it on the actor's arbiter. The instance
    /// counts as starting from here on, so a build that fails is that instance's crash.
    fn spawn_instance(&mut self, i: usize) -> Result<(), String> {
        let r = &mut self.actors[i];
        r.instance += 1;
        r.state = State::Starting;
        let behavior = self.registry.build(&r.spec)?;
        let host = Host::new(
            r.spec.name.as_str().into(),
            r.instance,
            behavior,
            r.slot.clone(),
            self.env.clone(),
            self.lifecycle_tx.clone(),
        );
        r.addr = Some(Host::start_in_arbiter(&r.arbiter.handle(), move |_| host));
        Ok(())
    }

    /// Queues a failed build or start of actor `i`'s current instance as its exit, for the
    /// supervisor to count like any crash.
    fn report_failed_start(&mut self, i: usize, message: String) {
        let r = &self.actors[i];
        self.pending.push_back(Lifecycle::Exited {
            actor: r.spec.name.clone(),
            instance: r.instance,
            reason: ExitReason::StartFailed(message),
        });
    }

    fn start_and_wait(&mut self, i: usize) -> Result<(), String> {
        self.spawn_instance(i)?;
        let (name, instance) = (self.actors[i].spec.name.clone(), self.actors[i].instance);
        let deadline = Instant::now() + START_TIMEOUT;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lifecycle_rx.recv_timeout(left) {
                Ok(Lifecycle::Started {
                    actor,
                    instance: n,
                    result,
                }) if actor == name && n == instance => {
                    if result.is_ok() {
                        self.actors[i].state = State::Up;
                        self.env.events.lifecycle(
                            &name,
                            EventKind::Started {
                                kind: self.actors[i].spec.kind.name.into(),
                            },
                        );
                    }
                    // A start that failed is followed by the instance's exit report.
                    return result;
                }
                Ok(other) => self.pending.push_back(other),
                Err(_) => {
                    return Err(format!(
                        "did not start within {} s",
                        START_TIMEOUT.as_secs()
                    ));
                }
            }
        }
    }

    /// Asks actor `i` to stop and waits until it has; false if the stop timeout passed first
    /// (its thread is stuck in a handler).
    fn stop_and_wait(&mut self, i: usize) -> bool {
        let r = &mut self.actors[i];
        if !matches!(r.state, State::Up | State::Starting) {
            return true;
        }
        r.state = State::Stopping;
        let Some(addr) = r.addr.take() else {
            return true;
        };
        if addr.try_send(Control::Stop).is_err() {
            // The actor is already gone; its exit report is on its way.
        }
        let (name, instance) = (r.spec.name.clone(), r.instance);
        let deadline = Instant::now() + STOP_TIMEOUT;
        let stopped = loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lifecycle_rx.recv_timeout(left) {
                Ok(Lifecycle::Exited {
                    actor, instance: n, ..
                }) if actor == name && n == instance => break true,
                Ok(Lifecycle::Started {
                    actor, instance: n, ..
                }) if actor == name && n == instance => {}
                Ok(other) => self.pending.push_back(other),
                Err(_) => {
                    tracing::warn!(actor = %name, "did not stop within {} s", STOP_TIMEOUT.as_secs());
                    break false;
                }
            }
        };
        self.actors[i].state = State::Down;
        stopped
    }

    /// One step of the controller: handles lifecycle reports (waiting up to `wait` for one),
    /// fires due faults, reports drops, and says whether the run is over. On simulated time,
    /// one step of the clock (see `stepped`), without waiting.
    pub fn poll(&mut self, wait: Duration) -> Option<Outcome> {
        if let Some(time) = self.env.sim_time().cloned() {
            return self.poll_stepped(&time);
        }
        let first = match self.pending.pop_front() {
            Some(ev) => Some(ev),
            None => self.lifecycle_rx.recv_timeout(wait).ok(),
        };
        if let Some(ev) = first {
            self.on_lifecycle(ev);
            while self.escalation.is_none() {
                let Some(ev) = self
                    .pending
                    .pop_front()
                    .or_else(|| self.lifecycle_rx.try_recv().ok())
                else {
                    break;
                };
                self.on_lifecycle(ev);
            }
        }
        if let Some(message) = self.escalation.take() {
            return Some(Outcome::Escalated(message));
        }
        self.fire_due_faults();
        self.report_drops(false);
        if self.source_finished {
            let queued: usize = self
                .actors
                .iter()
                .flat_map(|r| r.slot.queues())
                .map(|e| e.len())
                .sum();
            self.quiet_polls = if queued == 0 { self.quiet_polls + 1 } else { 0 };
            if self.quiet_polls >= QUIET_POLLS {
                return Some(Outcome::SourceFinished);
            }
        }
        None
    }

    fn on_lifecycle(&mut self, ev: Lifecycle) {
        match ev {
            Lifecycle::Started {
                actor,
                instance,
                result,
            } => {
                let Some(i) = self.index(&actor) else { return };
                let r = &mut self.actors[i];
                if r.instance != instance || result.is_err() {
                    return;
                }
                r.state = State::Up;
                let count = r.slot.stats.restarts.load(Ordering::Relaxed);
                self.env
                    .events
                    .lifecycle(&actor, EventKind::Restarted { count, instance });
            }
            Lifecycle::Exited {
                actor,
                instance,
                reason,
            } => {
                let Some(i) = self.index(&actor) else { return };
                if self.actors[i].instance != instance {
                    return;
                }
                let was = self.actors[i].state;
                self.actors[i].state = State::Down;
                self.actors[i].addr = None;
                if was == State::Stopping || was == State::Down {
                    return;
                }
                self.on_crash(i, reason);
            }
            Lifecycle::SourceFinished { actor } => {
                self.source_finished = true;
                self.env.events.lifecycle(&actor, EventKind::SourceFinished);
            }
        }
    }

    fn on_crash(&mut self, i: usize, reason: ExitReason) {
        let actor = self.actors[i].spec.name.clone();
        // A base driver that dies leaves its motors running: stop them before deciding.
        self.env
            .stop_motors_of(&actor, MotorStopCause::DriverCrashed);
        tracing::warn!(actor = %actor, "crashed: {reason}");
        self.env.events.lifecycle(
            &actor,
            EventKind::Crashed {
                reason: reason.to_string(),
            },
        );
        let now = self.env.now();
        match self.supervisor.on_exit(now, &actor, &reason) {
            Decision::Restart {
                actor,
                then_restart,
            } => self.restart(&actor, &then_restart),
            Decision::LeaveDown => {
                let policy = format!("{:?}", self.actors[i].spec.restart).to_lowercase();
                self.env
                    .events
                    .lifecycle(&actor, EventKind::LeftDown { policy });
            }
            Decision::Escalate {
                group,
                restarts,
                intensity,
            } => {
                let message = format!(
                    "actor \"{actor}\" crashed ({reason}); group \"{group}\" needed {restarts} restarts within {} s, more than max_restarts = {}",
                    intensity.within_s, intensity.max_restarts
                );
                self.escalate(&actor, message);
            }
        }
    }

    fn restart(&mut self, actor: &str, then_restart: &[String]) {
        let later: Vec<usize> = then_restart.iter().filter_map(|n| self.index(n)).collect();
        for &j in later.iter().rev() {
            self.stop_and_wait(j);
        }
        let temporary = |r: &Running| r.spec.restart == RestartPolicy::Temporary;
        let order: Vec<usize> = self
            .index(actor)
            .into_iter()
            .chain(later.into_iter().filter(|&j| !temporary(&self.actors[j])))
            .collect();
        for i in order {
            self.actors[i]
                .slot
                .stats
                .restarts
                .fetch_add(1, Ordering::Relaxed);
            if let Err(e) = self.spawn_instance(i) {
                self.report_failed_start(i, e);
            }
        }
    }

    fn escalate(&mut self, actor: &str, message: String) {
        // The base first: nothing may be left turning while the rest shuts down.
        self.env.stop_motors(MotorStopCause::Escalation);
        tracing::error!("escalating: {message}");
        self.env.events.lifecycle(
            actor,
            EventKind::Escalated {
                reason: message.clone(),
            },
        );
        self.escalation = Some(message);
    }

    /// The time faults are scheduled on: simulated time, or the latest capture time handled.
    fn fault_clock(&self) -> f64 {
        match self.env.sim_time() {
            Some(time) => time.now(),
            None => self.env.events.clock.now(),
        }
    }

    fn fire_due_faults(&mut self) {
        let now = self.fault_clock();
        let due: Vec<FaultSpec> = self
            .file_faults
            .iter_mut()
            .chain(self.cli_faults.iter_mut())
            .filter(|f| !f.fired && f.spec.at_s <= now)
            .map(|f| {
                f.fired = true;
                f.spec.clone()
            })
            .collect();
        for f in due {
            self.inject(&f.actor, f.kind);
        }
    }

    /// Injects a fault into an actor now (the API behind `--fault` and `[[fault]]`).
    pub fn inject(&mut self, actor: &str, kind: FaultKind) -> bool {
        let Some(i) = self.index(actor).filter(|&i| self.actors[i].addr.is_some()) else {
            tracing::warn!(actor, "fault not injected: the actor is not running");
            return false;
        };
        let addr = self.actors[i].addr.clone().expect("checked above");
        let (action, control) = match kind {
            FaultKind::Kill => ("kill", Control::Kill),
            FaultKind::Panic => ("panic", Control::Panic),
            FaultKind::Stall(d) => ("stall", Control::Stall(d)),
        };
        self.env.events.lifecycle(
            actor,
            EventKind::Fault {
                action: action.into(),
            },
        );
        let sent = addr.try_send(control).is_ok();
        if self.env.sim_time().is_some() {
            self.sync_control(i);
        }
        sent
    }

    fn report_drops(&mut self, force: bool) {
        let now = self.env.now();
        if !force && now - self.last_drop_report < DROP_REPORT_EVERY_S {
            return;
        }
        self.last_drop_report = now;
        for r in &self.actors {
            for e in r.slot.queues() {
                let total = e.dropped();
                let before = self
                    .reported_drops
                    .insert(e.name.clone(), total)
                    .unwrap_or(0);
                if total > before {
                    self.env.events.lifecycle(
                        &r.spec.name,
                        EventKind::Dropped {
                            edge: e.name.clone(),
                            count: total - before,
                            total,
                        },
                    );
                }
            }
        }
    }

    /// Applies a new, validated version of the pipeline file as the diff [`reload::plan`] finds.
    pub fn reload(&mut self, new: PipelineSpec) -> ReloadPlan {
        let plan = reload::plan(&self.spec, &new);
        let restarting = |name: &str| plan.changed.iter().chain(&plan.removed).any(|n| n == name);
        let to_stop: Vec<usize> = (0..self.actors.len())
            .rev()
            .filter(|&i| restarting(&self.actors[i].spec.name))
            .collect();
        for i in to_stop {
            self.stop_and_wait(i);
        }
        for name in &plan.removed {
            self.env.stop_motors_of(name, MotorStopCause::ActorRemoved);
            if let Some(i) = self.index(name) {
                self.actors.remove(i).arbiter.stop();
            }
        }
        // The new start order is the new file order.
        let mut reordered = Vec::new();
        for a in &new.actors {
            match self.index(&a.name) {
                Some(i) => {
                    let mut r = self.actors.remove(i);
                    r.spec = a.clone();
                    reordered.push(r);
                }
                None => reordered.push(Running::new(a.clone())),
            }
        }
        self.actors = reordered;
        self.rebuild_edges(&new.edges);
        self.ranks = stepped::ranks(&new);
        self.supervisor
            .reconfigure(new.groups.clone(), policies(&new));
        // The file's faults are the new file's; those already due count as fired.
        self.file_faults = pending(&new.faults, self.fault_clock());
        for i in 0..self.actors.len() {
            let name = self.actors[i].spec.name.clone();
            let changed = plan.changed.contains(&name);
            if !changed && !plan.added.contains(&name) {
                continue;
            }
            if changed {
                self.actors[i]
                    .slot
                    .stats
                    .restarts
                    .fetch_add(1, Ordering::Relaxed);
            }
            if let Err(e) = self.start_and_wait(i) {
                // A failed rebuild is a crash: the supervisor counts it and may escalate.
                self.report_failed_start(i, e);
            }
        }
        self.spec = new;
        self.env.events.lifecycle(
            "runtime",
            EventKind::Reloaded {
                changed: plan.changed.clone(),
                added: plan.added.clone(),
                removed: plan.removed.clone(),
                edges_rewired: plan.edges_rewired.clone(),
                edges_removed: plan.edges_removed.clone(),
            },
        );
        plan
    }

    /// Runs until the pipeline ends, a limit is reached, or an interrupt arrives; reloads the
    /// watched file on change (an invalid edit is reported and changes nothing).
    pub fn run(&mut self, limits: &RunLimits) -> Outcome {
        let mut watcher =
            limits.watch.as_ref().and_then(
                |p| match crate::pipeline::watch::PipelineWatcher::new(p) {
                    Ok(w) => Some(w),
                    Err(e) => {
                        tracing::warn!("live reload is off: {e}");
                        None
                    }
                },
            );
        loop {
            if let Some(outcome) = self.poll(Duration::from_millis(10)) {
                return outcome;
            }
            if limits
                .interrupt
                .as_ref()
                .is_some_and(|rx| rx.try_recv().is_ok())
            {
                return Outcome::Interrupted;
            }
            let now = (self.env.events.clock.now(), self.env.events.wall());
            if limits.duration_s.is_some_and(|d| now.0 >= d || now.1 >= d) {
                return Outcome::DurationElapsed;
            }
            let changed = watcher.as_mut().is_some_and(|w| w.changed());
            if let (true, Some(path)) = (changed, limits.watch.as_ref()) {
                self.reload_file(path);
            }
        }
    }

    /// Reads, validates and applies the pipeline file; an invalid file leaves everything as is.
    pub fn reload_file(&mut self, path: &std::path::Path) -> Option<ReloadPlan> {
        match self.registry.load(path) {
            Ok(spec) => Some(self.reload(spec)),
            Err(errors) => {
                for e in &errors.0 {
                    tracing::error!("reload refused: {e}");
                }
                let errors = errors.0.iter().map(ToString::to_string).collect();
                self.env
                    .events
                    .lifecycle("runtime", EventKind::ReloadFailed { errors });
                None
            }
        }
    }

    /// Restarts so far of an actor (crash restarts and reload restarts).
    pub fn restarts(&self, actor: &str) -> u64 {
        self.index(actor).map_or(0, |i| {
            self.actors[i].slot.stats.restarts.load(Ordering::Relaxed)
        })
    }

    /// Hands a message to an actor as if an edge had brought it (for tests and tools: a turn
    /// command to a base driver, say). Goes through a bounded `"<actor>.api"` queue.
    pub fn deliver(&mut self, actor: &str, msg: Message) -> bool {
        let Some(i) = self.index(actor) else {
            return false;
        };
        let slot = &self.actors[i].slot;
        let name = format!("{actor}.api");
        let edge = {
            let mut sources = slot.sources.lock().unwrap_or_else(|e| e.into_inner());
            match sources.iter().find(|e| e.name == name) {
                Some(e) => e.clone(),
                None => {
                    let e = Arc::new(Edge::new(
                        name,
                        64,
                        OverflowPolicy::DropNewest,
                        slot.mailbox.clone(),
                        self.env.shutdown.clone(),
                    ));
                    sources.push(e.clone());
                    e
                }
            }
        };
        edge.push(msg)
    }

    /// Whether the actor currently has a live instance.
    pub fn is_up(&self, actor: &str) -> bool {
        self.index(actor)
            .is_some_and(|i| self.actors[i].state == State::Up)
    }

    pub fn edge(&self, from: &str, to: &str) -> Option<Arc<Edge>> {
        self.edges
            .iter()
            .find(|((f, t), _)| f.to_string() == from && t.to_string() == to)
            .map(|(_, e)| e.clone())
    }

    pub fn report(&self) -> Vec<ActorReport> {
        self.actors
            .iter()
            .map(|r| {
                let s = &r.slot.stats;
                ActorReport {
                    actor: r.spec.name.clone(),
                    kind: r.spec.kind.name.to_string(),
                    messages_in: s.handled.load(Ordering::Relaxed),
                    messages_out: s.emitted.load(Ordering::Relaxed),
                    cpu_s: s.cpu_seconds(),
                    latency_p50_ms: s.latency_s(0.5) * 1e3,
                    latency_p99_ms: s.latency_s(0.99) * 1e3,
                    drops: r.slot.queues().iter().map(|e| e.dropped()).sum(),
                    restarts: s.restarts.load(Ordering::Relaxed),
                }
            })
            .collect()
    }

    /// Stops the base, then every actor in reverse start order, then the threads. Runs once;
    /// dropping a runtime that was not shut down shuts it down.
    pub fn shutdown(&mut self) {
        if std::mem::replace(&mut self.shut_down, true) {
            return;
        }
        self.env.shutdown.store(true, Ordering::Release);
        self.env.stop_motors(MotorStopCause::Shutdown);
        if let Some(time) = self.env.sim_time().cloned() {
            self.end_simulated_time(&time);
        }
        let stopped: Vec<bool> = (0..self.actors.len())
            .rev()
            .map(|i| self.stop_and_wait(i))
            .collect();
        self.watchdog = None;
        self.report_drops(true);
        for (r, stopped) in self.actors.drain(..).zip(stopped.into_iter().rev()) {
            r.arbiter.stop();
            // A thread stuck in a handler is left behind rather than waited for forever.
            if stopped {
                let _ = r.arbiter.join();
            }
        }
        self.env.events.lifecycle("runtime", EventKind::Stopped);
        self.env.events.flush();
    }
}

impl Drop for Runtime {
    /// The controller leaving by any way (a panic of its own included) stops the base first.
    fn drop(&mut self) {
        self.shutdown();
    }
}

fn policies(spec: &PipelineSpec) -> HashMap<String, RestartPolicy> {
    spec.actors
        .iter()
        .map(|a| (a.name.clone(), a.restart))
        .collect()
}

fn new_arbiter(actor: &str) -> Arbiter {
    let name = actor.to_string();
    actix_rt::ArbiterBuilder::new()
        .name(move |_, _| format!("avatar:{name}"))
        .build()
}
