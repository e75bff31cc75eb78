//! What every actor of one run shares: the event log, the clock, the provided devices, the
//! base's motors, and the resources that outlive one instance of an actor.
//!
//! Everything here is typed: devices come through [`ProvidedDevices`], motors through
//! [`Motors`], and [`Resources`] are kept by their type and a name, so asking for the wrong
//! kind of thing does not compile.

use super::devices::{DeviceError, ProvidedDevices};
use super::events::EventLog;
use super::simtime::SimTime;
use super::stats::ActorStats;
use crate::messages::events::{EventKind, MotorStopCause};
use std::any::{Any, TypeId};
use std::collections::HashMap;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// A base's motors, reachable without going through its driver (which may be the part that
/// failed): the serial link outlives the driver.
pub trait Motors: Send + Sync {
    /// Zero speed, now, from any thread.
    fn stop(&self, why: MotorStopCause);
    /// Whether the last command sent could still be turning the base.
    fn may_be_moving(&self) -> bool;
}

/// The registered motors of one actor, and how to tell its driver is alive.
#[derive(Clone)]
pub(super) struct MotorOwner {
    pub actor: String,
    pub motors: Arc<dyn Motors>,
    /// The driver's figures: `progress_at` says when it last handled a message.
    pub stats: Arc<ActorStats>,
    /// No progress for this long while the base may move trips the watchdog.
    pub dead_link_s: f64,
}

/// Things that outlive one instance of an actor (an open serial link, how far a file was
/// played), kept by their type and a name.
#[derive(Default)]
pub struct Resources(Mutex<HashMap<(TypeId, String), Arc<dyn Any + Send + Sync>>>);

impl Resources {
    /// The `T` called `name`, made by `make` the first time.
    pub fn get_or_try_insert<T: Any + Send + Sync, E>(
        &self,
        name: &str,
        make: impl FnOnce() -> Result<T, E>,
    ) -> Result<Arc<T>, E> {
        let key = (TypeId::of::<T>(), name.to_string());
        let existing = self
            .0
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(&key)
            .cloned();
        let found = match existing {
            Some(e) => e,
            None => {
                // Made without the lock held: making may itself take a while (opening a port).
                let made: Arc<dyn Any + Send + Sync> = Arc::new(make()?);
                let mut all = self.0.lock().unwrap_or_else(|e| e.into_inner());
                all.entry(key).or_insert(made).clone()
            }
        };
        Ok(found
            .downcast::<T>()
            .unwrap_or_else(|_| unreachable!("resources are keyed by their type")))
    }
}

pub struct Env {
    pub events: EventLog,
    pub shutdown: Arc<AtomicBool>,
    pub resources: Resources,
    devices: Option<Arc<dyn ProvidedDevices>>,
    sim_time: Option<Arc<SimTime>>,
    motors: Mutex<Vec<MotorOwner>>,
}

impl Env {
    /// A run on real devices: capture times are seconds on the monotonic clock since now.
    pub fn new() -> Self {
        Env {
            events: EventLog::new(Instant::now()),
            shutdown: Arc::new(AtomicBool::new(false)),
            resources: Resources::default(),
            devices: None,
            sim_time: None,
            motors: Mutex::new(Vec::new()),
        }
    }

    /// A run on provided devices (a simulated meeting): capture times are on their clock.
    pub fn with_devices(devices: Arc<dyn ProvidedDevices>) -> Self {
        Env {
            sim_time: devices.sim_time(),
            devices: Some(devices),
            ..Env::new()
        }
    }

    /// The capture clock for devices that stamp their own data: seconds since the run started,
    /// or the provided devices' time (as ROS's sim time).
    pub fn now(&self) -> f64 {
        match &self.devices {
            Some(d) => d.now(),
            None => self.events.wall(),
        }
    }

    /// The simulated time the controller steps, when the devices run on one.
    pub fn sim_time(&self) -> Option<&Arc<SimTime>> {
        self.sim_time.as_ref()
    }

    /// The devices this run provides in place of hardware; `role` names the asker in the error.
    pub fn devices(&self, role: &'static str) -> Result<&dyn ProvidedDevices, DeviceError> {
        self.devices
            .as_deref()
            .ok_or(DeviceError::NoneProvided { role })
    }

    /// Registers `actor`'s motors, replacing an earlier registration of the same actor.
    pub(super) fn register_motors(&self, owner: MotorOwner) {
        let mut all = self.motors.lock().unwrap_or_else(|e| e.into_inner());
        all.retain(|o| o.actor != owner.actor);
        all.push(owner);
    }

    pub(super) fn motor_owners(&self) -> Vec<MotorOwner> {
        self.motors
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    /// Stops one base and logs it.
    pub(super) fn stop_owner(&self, owner: &MotorOwner, why: MotorStopCause) {
        owner.motors.stop(why);
        self.events
            .lifecycle(&owner.actor, EventKind::MotorsStopped { why });
    }

    /// Stops every registered base at once.
    pub fn stop_motors(&self, why: MotorStopCause) {
        for owner in self.motor_owners() {
            self.stop_owner(&owner, why);
        }
    }

    pub fn stop_motors_of(&self, actor: &str, why: MotorStopCause) {
        if let Some(owner) = self.motor_owners().into_iter().find(|o| o.actor == actor) {
            self.stop_owner(&owner, why);
        }
    }
}

impl Default for Env {
    fn default() -> Self {
        Env::new()
    }
}
