//! The motor watchdog: the runtime's own guard against a base driver that stops working while
//! the base turns.
//!
//! The Kobuki's firmware keeps its last speed forever, and a driver stuck in a handler sends
//! nothing, so its own dead-link check cannot run. The runtime therefore watches every
//! registered driver from a thread of its own: when a driver has not finished a handler for its
//! `dead_link_ms` while its base may be moving, the watchdog sends zero speed on the serial link
//! itself (the link outlives the driver) and logs `motors_stopped` with `why: "watchdog"`. The
//! driver takes the turn up again from its next feedback once it runs.

use super::env::Env;
use crate::messages::events::MotorStopCause;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

/// How often the watchdog looks: well inside the 20 ms feedback period of the Kobuki.
const ROUND: Duration = Duration::from_millis(5);

/// Whether a driver that last made progress at `progress_at` has stalled by `now`.
pub fn overdue(now: f64, progress_at: f64, dead_link_s: f64, may_be_moving: bool) -> bool {
    may_be_moving && now - progress_at > dead_link_s
}

/// One round: stops every base whose driver has made no progress for its dead-link time while
/// the base may be moving, and says which. On simulated time the controller calls it at every
/// step instead of a thread.
pub(super) fn round(env: &Env) {
    let now = env.now();
    for o in env.motor_owners() {
        if overdue(
            now,
            o.stats.progress_at(),
            o.dead_link_s,
            o.motors.may_be_moving(),
        ) {
            env.stop_owner(&o, MotorStopCause::Watchdog);
            tracing::warn!(actor = %o.actor, "motor watchdog: the driver stalled while the base may move; base stopped");
        }
    }
}

/// When the next round could stop a base (simulated time: the controller steps to it).
pub(super) fn next_due(env: &Env) -> Option<f64> {
    env.motor_owners()
        .iter()
        .filter(|o| o.motors.may_be_moving())
        .map(|o| o.stats.progress_at() + o.dead_link_s + 1e-6)
        .min_by(f64::total_cmp)
}

/// The watchdog's thread; it ends when dropped.
pub struct Watchdog {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Watchdog {
    pub fn start(env: Arc<Env>) -> std::io::Result<Watchdog> {
        let stop = Arc::new(AtomicBool::new(false));
        let thread = std::thread::Builder::new()
            .name("avatar:watchdog".into())
            .spawn({
                let stop = stop.clone();
                move || {
                    while !stop.load(Ordering::Acquire) {
                        round(&env);
                        std::thread::sleep(ROUND);
                    }
                }
            })?;
        Ok(Watchdog {
            stop,
            thread: Some(thread),
        })
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::overdue;

    #[test]
    fn a_driver_is_overdue_only_past_its_dead_link_time_while_the_base_may_move() {
        assert!(!overdue(10.10, 10.0, 0.1, true), "at the limit");
        assert!(overdue(10.11, 10.0, 0.1, true), "past it, moving");
        assert!(
            !overdue(12.0, 10.0, 0.1, false),
            "a still base needs no stop"
        );
        assert!(!overdue(10.05, 10.0, 0.1, true), "within it");
    }
}
