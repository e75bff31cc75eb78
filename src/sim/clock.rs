//! The simulated world's clock: wall time since it was started, times a speed-up factor.
//!
//! Every simulated device paces itself on the same [`SimClock`] (clones share one start), and
//! the runtime's capture clock is pointed at it (`Env::use_clock`), so timestamps from the
//! simulated microphones and base agree whatever the speed. The clock reads 0 until started,
//! so a world can be built and a pipeline brought up before simulated time begins.

use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

#[derive(Clone, Debug)]
pub struct SimClock {
    origin: Arc<OnceLock<Instant>>,
    speed: f64,
}

impl SimClock {
    /// A clock that waits at 0 for [`SimClock::start`].
    pub fn new(speed: f64) -> Self {
        SimClock {
            origin: Arc::new(OnceLock::new()),
            speed: speed.max(1e-3),
        }
    }

    /// A clock whose time 0 is `origin`.
    pub fn starting_at(origin: Instant, speed: f64) -> Self {
        let c = SimClock::new(speed);
        c.origin.get_or_init(|| origin);
        c
    }

    pub fn realtime() -> Self {
        SimClock::starting_at(Instant::now(), 1.0)
    }

    /// Simulated time begins now (once; later calls change nothing).
    pub fn start(&self) {
        self.origin.get_or_init(Instant::now);
    }

    /// Simulated seconds since the start (0 before it).
    pub fn now(&self) -> f64 {
        self.origin
            .get()
            .map_or(0.0, |o| o.elapsed().as_secs_f64() * self.speed)
    }

    pub fn speed(&self) -> f64 {
        self.speed
    }

    /// Sleeps until simulated time `t` (returns at once if it has passed).
    pub fn sleep_until(&self, t: f64) {
        loop {
            match self.origin.get() {
                Some(o) => {
                    let due = Duration::from_secs_f64((t / self.speed).max(0.0));
                    if let Some(wait) = due.checked_sub(o.elapsed()) {
                        std::thread::sleep(wait);
                    }
                    return;
                }
                None => std::thread::sleep(Duration::from_millis(2)),
            }
        }
    }
}
