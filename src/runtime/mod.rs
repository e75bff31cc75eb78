//! The runtime: starts a validated pipeline on actix, supervises it, injects faults, reloads it.
//!
//! [`Runtime`] is the controller. It owns the edges and one [`host::Slot`] per actor name, starts
//! each actor on its own arbiter thread, and runs a small loop ([`Runtime::poll`]) over lifecycle
//! reports from the hosts: a crash is answered by the [`supervisor::SupervisorCore`] (restart,
//! leave down, or escalate), faults fire when the pipeline's capture time reaches them, drops are
//! reported, and the end of a finite source ends the run once the pipeline has drained. On every
//! way out (escalation, shutdown, Ctrl-C) the base's motors are stopped before anything else.

pub mod behavior;
pub mod edge;
pub mod events;
pub mod host;
pub mod stats;
pub mod supervisor;

use crate::fields;
use crate::messages::Message;
use crate::pipeline::spec::{ActorSpec, EdgeSpec, FaultKind, FaultSpec, PipelineSpec, PortRef};
use actix::prelude::*;
use edge::Edge;
use events::EventLog;
use host::{Control, Host, Slot};
use stats::ActorReport;
use std::any::Any;
use std::collections::{HashMap, HashSet, VecDeque};
use std::fmt;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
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

/// Why an actor instance ended.
#[derive(Clone, Debug, PartialEq)]
pub enum ExitReason {
    /// Asked to stop by the runtime.
    Shutdown,
    /// An injected `kill` fault.
    Killed,
    Panic(String),
    /// The behavior returned an error, or its capture thread failed.
    Error(String),
    StartFailed(String),
    /// The actor's future was torn down without stopping.
    Aborted,
}

impl ExitReason {
    pub fn is_abnormal(&self) -> bool {
        !matches!(self, ExitReason::Shutdown)
    }
}

impl fmt::Display for ExitReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ExitReason::Shutdown => f.write_str("shutdown"),
            ExitReason::Killed => f.write_str("killed"),
            ExitReason::Panic(m) => write!(f, "panic: {m}"),
            ExitReason::Error(m) => write!(f, "error: {m}"),
            ExitReason::StartFailed(m) => write!(f, "could not start: {m}"),
            ExitReason::Aborted => f.write_str("aborted"),
        }
    }
}

/// What hosts tell the controller.
#[derive(Debug)]
pub enum Lifecycle {
    Started {
        actor: String,
        instance: u64,
        result: Result<(), String>,
    },
    Exited {
        actor: String,
        instance: u64,
        reason: ExitReason,
    },
    SourceFinished {
        actor: String,
    },
}

type MotorStop = Arc<dyn Fn(&str) + Send + Sync>;

/// The `why` of a motor stop after its driver crashed: the only stop after which the driver's
/// restart may take up the interrupted turn again.
pub const CRASH_STOP: &str = "driver crashed";
type ClockFn = Arc<dyn Fn() -> f64 + Send + Sync>;

/// What every actor of one run shares: the event log, the shutdown flag, the motor stops,
/// and resources that must outlive an actor's restart (an open serial link, the simulated world).
pub struct Env {
    pub events: EventLog,
    pub shutdown: Arc<AtomicBool>,
    motor_stops: Mutex<Vec<(String, MotorStop)>>,
    shared: Mutex<HashMap<String, Arc<dyn Any + Send + Sync>>>,
    clock: Mutex<Option<ClockFn>>,
}

impl Env {
    pub fn new() -> Self {
        Env {
            events: EventLog::new(Instant::now()),
            shutdown: Arc::new(AtomicBool::new(false)),
            motor_stops: Mutex::new(Vec::new()),
            shared: Mutex::new(HashMap::new()),
            clock: Mutex::new(None),
        }
    }

    /// The capture clock for devices that stamp their own data: seconds since the run started,
    /// or the simulated world's time when a simulation runs the pipeline (as ROS's sim time).
    pub fn now(&self) -> f64 {
        let clock = self.clock.lock().unwrap_or_else(|e| e.into_inner()).clone();
        match clock {
            Some(c) => c(),
            None => self.events.wall(),
        }
    }

    pub fn use_clock(&self, clock: ClockFn) {
        *self.clock.lock().unwrap_or_else(|e| e.into_inner()) = Some(clock);
    }

    /// Registers how to stop `actor`'s motors without going through the actor, which may be the
    /// thing that failed. Replaces an earlier registration of the same actor.
    pub fn register_motor_stop(&self, actor: &str, stop: MotorStop) {
        let mut stops = self.motor_stops.lock().unwrap_or_else(|e| e.into_inner());
        stops.retain(|(a, _)| a != actor);
        stops.push((actor.to_string(), stop));
    }

    /// Stops every registered base at once.
    pub fn stop_motors(&self, why: &str) {
        let stops: Vec<(String, MotorStop)> = self
            .motor_stops
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone();
        for (actor, stop) in stops {
            stop(why);
            self.events
                .lifecycle(&actor, "motors_stopped", crate::fields! {"why" => why});
        }
    }

    pub fn stop_motors_of(&self, actor: &str, why: &str) {
        let stop = self
            .motor_stops
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .iter()
            .find(|(a, _)| a == actor)
            .map(|(_, s)| s.clone());
        if let Some(stop) = stop {
            stop(why);
            self.events
                .lifecycle(actor, "motors_stopped", crate::fields! {"why" => why});
        }
    }

    /// The resource under `key`, made by `make` the first time.
    pub fn shared<T: Any + Send + Sync>(
        &self,
        key: &str,
        make: impl FnOnce() -> Result<T, String>,
    ) -> Result<Arc<T>, String> {
        let existing = self
            .shared
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(key)
            .cloned();
        let found = match existing {
            Some(e) => e,
            None => {
                // Made without the lock held: making may itself look up other resources.
                let made: Arc<dyn Any + Send + Sync> = Arc::new(make()?);
                let mut shared = self.shared.lock().unwrap_or_else(|e| e.into_inner());
                shared.entry(key.to_string()).or_insert(made).clone()
            }
        };
        found
            .downcast::<T>()
            .map_err(|_| format!("shared resource \"{key}\" holds another type"))
    }

    /// Puts a resource in place before the pipeline starts (the simulated world, for one).
    pub fn provide<T: Any + Send + Sync>(&self, key: &str, value: Arc<T>) {
        self.shared
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(key.to_string(), value);
    }

    pub fn get<T: Any + Send + Sync>(&self, key: &str) -> Option<Arc<T>> {
        self.shared
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(key)
            .cloned()?
            .downcast::<T>()
            .ok()
    }
}

impl Default for Env {
    fn default() -> Self {
        Env::new()
    }
}

/// How a run ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    /// A finite source ended and the pipeline drained.
    SourceFinished,
    DurationElapsed,
    Interrupted,
    /// Restart intensity was exceeded; the message says who and how often.
    Escalated(String),
}

/// When [`Runtime::run`] ends a run besides the pipeline's own reasons.
#[derive(Default)]
pub struct RunLimits {
    /// Capture seconds, or wall seconds if those come first.
    pub duration_s: Option<f64>,
    /// Ctrl-C, or any other request to stop.
    pub interrupt: Option<crossbeam_channel::Receiver<()>>,
    /// The pipeline file to watch and reload on change.
    pub watch: Option<std::path::PathBuf>,
}

/// An actor that could not start when the pipeline started.
#[derive(Debug)]
pub struct StartError {
    pub actor: String,
    pub kind: &'static str,
    pub message: String,
}

impl fmt::Display for StartError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "actor \"{}\" ({}) could not start: {}",
            self.actor, self.kind, self.message
        )
    }
}

impl std::error::Error for StartError {}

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

/// What a reload changed.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct ReloadReport {
    pub changed: Vec<String>,
    pub added: Vec<String>,
    pub removed: Vec<String>,
    pub edges_rewired: Vec<String>,
    pub edges_removed: Vec<String>,
}

pub struct Runtime {
    _system: SystemRunner,
    env: Arc<Env>,
    spec: PipelineSpec,
    actors: Vec<Running>,
    edges: HashMap<(PortRef, PortRef), Arc<Edge>>,
    supervisor: SupervisorCore,
    lifecycle_tx: crossbeam_channel::Sender<Lifecycle>,
    lifecycle_rx: crossbeam_channel::Receiver<Lifecycle>,
    /// Reports that arrived while the controller waited for a particular one.
    pending: VecDeque<Lifecycle>,
    faults: Vec<(FaultSpec, bool)>,
    source_finished: bool,
    quiet_polls: u32,
    reported_drops: HashMap<String, u64>,
    last_drop_report: f64,
    escalation: Option<String>,
}

impl Runtime {
    /// Starts every actor of `spec` in file order; an actor that cannot start stops the ones
    /// already started (base first) and is reported.
    pub fn start(
        spec: PipelineSpec,
        env: Arc<Env>,
        extra_faults: Vec<FaultSpec>,
    ) -> Result<Runtime, StartError> {
        let system = System::new();
        let (lifecycle_tx, lifecycle_rx) = crossbeam_channel::unbounded();
        let supervisor = SupervisorCore::new(spec.groups.clone(), policies(&spec));
        let mut faults: Vec<(FaultSpec, bool)> =
            spec.faults.iter().cloned().map(|f| (f, false)).collect();
        faults.extend(extra_faults.into_iter().map(|f| (f, false)));
        let mut rt = Runtime {
            _system: system,
            env,
            spec: spec.clone(),
            actors: Vec::new(),
            edges: HashMap::new(),
            supervisor,
            lifecycle_tx,
            lifecycle_rx,
            pending: VecDeque::new(),
            faults,
            source_finished: false,
            quiet_polls: 0,
            reported_drops: HashMap::new(),
            last_drop_report: 0.0,
            escalation: None,
        };
        for a in &spec.actors {
            rt.actors.push(Running {
                spec: a.clone(),
                slot: Arc::new(Slot::default()),
                arbiter: new_arbiter(&a.name),
                addr: None,
                instance: 0,
                state: State::Down,
            });
        }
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
    /// of changed ones) and points every slot's inputs and routes at them. Returns the names of
    /// edges that were rewired and of edges that were removed.
    fn rebuild_edges(&mut self, specs: &[EdgeSpec]) -> (Vec<String>, Vec<String>) {
        let mut old = std::mem::take(&mut self.edges);
        let mut rewired = Vec::new();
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
                        rewired.push(es.name());
                    }
                    e
                }
            };
            self.edges.insert(key, edge);
        }
        let removed: Vec<String> = old.values().map(|e| e.name.clone()).collect();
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
        (rewired, removed)
    }

    /// Builds a fresh behavior for actor `i` and starts it on the actor's arbiter.
    fn spawn_instance(&mut self, i: usize) -> Result<(), String> {
        let r = &mut self.actors[i];
        let behavior = (r.spec.kind.build)(&r.spec)?;
        r.instance += 1;
        r.state = State::Starting;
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
                    self.actors[i].state = State::Up;
                    self.env.events.lifecycle(
                        &name,
                        "started",
                        fields! {"kind" => self.actors[i].spec.kind.name},
                    );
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
    /// fires due faults, reports drops, and says whether the run is over.
    pub fn poll(&mut self, wait: Duration) -> Option<Outcome> {
        let first = match self.pending.pop_front() {
            Some(ev) => Some(ev),
            None => self.lifecycle_rx.recv_timeout(wait).ok(),
        };
        if let Some(ev) = first {
            self.on_lifecycle(ev);
            while let Some(ev) = self
                .pending
                .pop_front()
                .or_else(|| self.lifecycle_rx.try_recv().ok())
            {
                self.on_lifecycle(ev);
                if self.escalation.is_some() {
                    break;
                }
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
                let restarts = r.slot.stats.restarts.load(Ordering::Relaxed);
                self.env.events.lifecycle(
                    &actor,
                    "restarted",
                    fields! {"count" => restarts, "instance" => instance},
                );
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
                // A base driver that dies leaves its motors running: stop them before deciding.
                self.env.stop_motors_of(&actor, CRASH_STOP);
                tracing::warn!(actor = %actor, "crashed: {reason}");
                self.env.events.lifecycle(
                    &actor,
                    "crashed",
                    fields! {"reason" => reason.to_string()},
                );
                let now = self.env.events.wall();
                match self.supervisor.on_exit(now, &actor, &reason) {
                    Decision::Restart {
                        actor,
                        then_restart,
                    } => self.restart(&actor, &then_restart),
                    Decision::LeaveDown => {
                        self.env.events.lifecycle(
                            &actor,
                            "left_down",
                            fields! {"policy" => self.actors[i].spec.restart},
                        );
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
            Lifecycle::SourceFinished { actor } => {
                self.source_finished = true;
                self.env
                    .events
                    .lifecycle(&actor, "source_finished", fields! {});
            }
        }
    }

    fn restart(&mut self, actor: &str, then_restart: &[String]) {
        let later: Vec<usize> = then_restart.iter().filter_map(|n| self.index(n)).collect();
        for &j in later.iter().rev() {
            self.stop_and_wait(j);
        }
        let first = self.index(actor).into_iter();
        let temporary =
            |r: &Running| r.spec.restart == crate::pipeline::schema::RestartPolicy::Temporary;
        let order: Vec<usize> = first
            .chain(later.into_iter().filter(|&j| !temporary(&self.actors[j])))
            .collect();
        for i in order {
            self.actors[i]
                .slot
                .stats
                .restarts
                .fetch_add(1, Ordering::Relaxed);
            if let Err(e) = self.spawn_instance(i) {
                let r = &self.actors[i];
                let _ = self.lifecycle_tx.send(Lifecycle::Exited {
                    actor: r.spec.name.clone(),
                    instance: r.instance,
                    reason: ExitReason::StartFailed(e),
                });
            }
        }
    }

    fn escalate(&mut self, actor: &str, message: String) {
        // The base first: nothing may be left turning while the rest shuts down.
        self.env.stop_motors("escalation");
        tracing::error!("escalating: {message}");
        self.env
            .events
            .lifecycle(actor, "escalated", fields! {"reason" => message.clone()});
        self.escalation = Some(message);
    }

    fn fire_due_faults(&mut self) {
        let now = self.env.events.clock.now();
        let due: Vec<FaultSpec> = self
            .faults
            .iter_mut()
            .filter(|(f, fired)| !*fired && f.at_s <= now)
            .map(|(f, fired)| {
                *fired = true;
                f.clone()
            })
            .collect();
        for f in due {
            self.inject(&f.actor, f.kind);
        }
    }

    /// Injects a fault into an actor now (the API behind `--fault` and `[[fault]]`).
    pub fn inject(&mut self, actor: &str, kind: FaultKind) -> bool {
        let Some(addr) = self.index(actor).and_then(|i| self.actors[i].addr.clone()) else {
            tracing::warn!(actor, "fault not injected: the actor is not running");
            return false;
        };
        let (action, control) = match kind {
            FaultKind::Kill => ("kill", Control::Kill),
            FaultKind::Panic => ("panic", Control::Panic),
            FaultKind::Stall(d) => ("stall", Control::Stall(d)),
        };
        self.env
            .events
            .lifecycle(actor, "fault", fields! {"action" => action});
        addr.try_send(control).is_ok()
    }

    fn report_drops(&mut self, force: bool) {
        let wall = self.env.events.wall();
        if !force && wall - self.last_drop_report < DROP_REPORT_EVERY_S {
            return;
        }
        self.last_drop_report = wall;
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
                        "dropped",
                        fields! {"edge" => e.name.clone(), "count" => total - before, "total" => total},
                    );
                }
            }
        }
    }

    /// Applies a new, validated version of the pipeline file as a diff.
    pub fn reload(&mut self, new: PipelineSpec) -> ReloadReport {
        let old_names: HashSet<String> = self.actors.iter().map(|r| r.spec.name.clone()).collect();
        let new_names: HashSet<String> = new.actors.iter().map(|a| a.name.clone()).collect();
        let mut report = ReloadReport::default();
        for a in &new.actors {
            match self.actors.iter().find(|r| r.spec.name == a.name) {
                None => report.added.push(a.name.clone()),
                Some(r) if r.spec.fingerprint != a.fingerprint => {
                    report.changed.push(a.name.clone())
                }
                Some(_) => {}
            }
        }
        report.removed = self
            .actors
            .iter()
            .map(|r| r.spec.name.clone())
            .filter(|n| !new_names.contains(n))
            .collect();
        let to_stop: Vec<usize> = (0..self.actors.len())
            .rev()
            .filter(|&i| {
                report.changed.contains(&self.actors[i].spec.name)
                    || report.removed.contains(&self.actors[i].spec.name)
            })
            .collect();
        for i in to_stop {
            self.stop_and_wait(i);
        }
        for name in &report.removed {
            self.env.stop_motors_of(name, "actor removed");
            if let Some(i) = self.index(name) {
                let r = self.actors.remove(i);
                r.arbiter.stop();
            }
        }
        // New start order is the new file order.
        let mut reordered = Vec::new();
        for a in &new.actors {
            match self.index(&a.name) {
                Some(i) => {
                    let mut r = self.actors.remove(i);
                    r.spec = a.clone();
                    reordered.push(r);
                }
                None => reordered.push(Running {
                    spec: a.clone(),
                    slot: Arc::new(Slot::default()),
                    arbiter: new_arbiter(&a.name),
                    addr: None,
                    instance: 0,
                    state: State::Down,
                }),
            }
        }
        self.actors = reordered;
        let (rewired, removed_edges) = self.rebuild_edges(&new.edges);
        report.edges_rewired = rewired;
        report.edges_removed = removed_edges;
        let old_edges: HashSet<String> = self.spec.edges.iter().map(|e| e.name()).collect();
        report.edges_rewired.extend(
            new.edges
                .iter()
                .map(|e| e.name())
                .filter(|n| !old_edges.contains(n)),
        );
        self.supervisor
            .reconfigure(new.groups.clone(), policies(&new));
        let now = self.env.events.clock.now();
        self.faults = new
            .faults
            .iter()
            .map(|f| (f.clone(), f.at_s <= now))
            .collect();
        for i in 0..self.actors.len() {
            let name = self.actors[i].spec.name.clone();
            let changed = report.changed.contains(&name);
            if !changed && old_names.contains(&name) {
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
                let _ = self.lifecycle_tx.send(Lifecycle::Exited {
                    actor: name.clone(),
                    instance: self.actors[i].instance,
                    reason: ExitReason::StartFailed(e),
                });
            }
        }
        self.spec = new;
        self.env.events.lifecycle(
            "runtime",
            "reloaded",
            fields! {
                "changed" => report.changed.clone(), "added" => report.added.clone(), "removed" => report.removed.clone(),
                "edges_rewired" => report.edges_rewired.clone(), "edges_removed" => report.edges_removed.clone()
            },
        );
        report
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
    pub fn reload_file(&mut self, path: &std::path::Path) -> Option<ReloadReport> {
        match crate::pipeline::load(path, crate::actors::KINDS) {
            Ok(spec) => Some(self.reload(spec)),
            Err(errors) => {
                for e in &errors.0 {
                    tracing::error!("reload refused: {e}");
                }
                let list: Vec<String> = errors.0.iter().map(ToString::to_string).collect();
                self.env
                    .events
                    .lifecycle("runtime", "reload_failed", fields! {"errors" => list});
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
                        crate::pipeline::schema::OverflowPolicy::DropNewest,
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

    /// Stops the base, then every actor in reverse start order, then the threads.
    pub fn shutdown(&mut self) {
        self.env.shutdown.store(true, Ordering::Release);
        self.env.stop_motors("shutdown");
        let stopped: Vec<bool> = (0..self.actors.len())
            .rev()
            .map(|i| self.stop_and_wait(i))
            .collect();
        self.report_drops(true);
        for (r, stopped) in self.actors.drain(..).zip(stopped.into_iter().rev()) {
            r.arbiter.stop();
            // A thread stuck in a handler is left behind rather than waited for forever.
            if stopped {
                let _ = r.arbiter.join();
            }
        }
        self.env.events.lifecycle("runtime", "stopped", fields! {});
        self.env.events.flush();
    }
}

fn policies(spec: &PipelineSpec) -> HashMap<String, crate::pipeline::schema::RestartPolicy> {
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
