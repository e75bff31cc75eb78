//! The simulated world's clock: wall time since an origin, times a speed-up factor.
//!
//! Every simulated device paces itself on the same [`SimClock`], and the runtime's capture
//! clock is pointed at it (`Env::use_clock`), so timestamps from the simulated microphones,
//! camera and base agree whatever the speed.

use std::time::{Duration, Instant};

#[derive(Clone, Copy, Debug)]
pub struct SimClock {
    origin: Instant,
    speed: f64,
}

impl SimClock {
    pub fn new(speed: f64) -> Self {
        SimClock {
            origin: Instant::now(),
            speed: speed.max(1e-3),
        }
    }

    /// A clock whose time 0 is `origin` (the run's start, so simulated time and wall agree).
    pub fn starting_at(origin: Instant, speed: f64) -> Self {
        SimClock {
            origin,
            speed: speed.max(1e-3),
        }
    }

    pub fn realtime() -> Self {
        SimClock::new(1.0)
    }

    /// Simulated seconds since the origin.
    pub fn now(&self) -> f64 {
        self.origin.elapsed().as_secs_f64() * self.speed
    }

    pub fn speed(&self) -> f64 {
        self.speed
    }

    /// Sleeps until simulated time `t` (returns at once if it has passed).
    pub fn sleep_until(&self, t: f64) {
        let due = Duration::from_secs_f64((t / self.speed).max(0.0));
        if let Some(wait) = due.checked_sub(self.origin.elapsed()) {
            std::thread::sleep(wait);
        }
    }
}
