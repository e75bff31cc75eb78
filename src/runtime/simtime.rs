//! Simulated time: a clock the run's controller steps, for runs whose devices are simulated.
//!
//! A simulated device's thread (a microphone, a camera, a base, the reader of a simulated
//! serial line) is a [`Participant`]: it does its work, then waits for a simulated time or for
//! input. The controller advances the clock only when every participant is waiting and every
//! actor has handled what it was sent (`Runtime::poll`), wakes the participants due at the new
//! time one at a time, and lets the pipeline settle after each. Nothing waits for the wall
//! clock, so a meeting runs as fast as the CPU allows (or at a chosen pace), and the same
//! scenario gives the same events on an idle or a loaded machine, as in discrete-event
//! simulators (ns-3, SimPy) and Gazebo's lockstep mode.

use std::collections::BTreeMap;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// How fast simulated time may go.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pace {
    /// As fast as the CPU allows.
    Max,
    /// This many simulated seconds per wall second, at most.
    Speed(f64),
}

#[derive(Debug, Default)]
struct Part {
    /// What this participant's thread waits on: each is woken alone, never the whole set, so a
    /// step costs one hand-off per device due rather than one per device.
    wake: Arc<Condvar>,
    /// Simulated time the participant waits for (infinite: input only).
    wake_at: f64,
    /// Doing work: time must not advance.
    running: bool,
    /// Input arrived while it waited (or before it next waits).
    has_input: bool,
    /// Woken early to look at its cancellation.
    interrupted: bool,
    /// Woken by the controller: its time has come.
    granted: bool,
}

#[derive(Default)]
struct State {
    now: f64,
    next_id: u64,
    /// Keyed by name, then registration: participants due at one time wake in this order.
    parts: BTreeMap<(String, u64), Part>,
    ended: bool,
}

pub struct SimTime {
    state: Mutex<State>,
    /// What the controller waits on: a participant went quiet, left, or time ended.
    quieted: Condvar,
    pace: Pace,
    /// The wall instant of simulated time 0, set at the first advance (paced runs only).
    origin: Mutex<Option<Instant>>,
}

/// How a participant's wait for input ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Woken {
    Input,
    /// Its deadline came (or it was interrupted without being cancelled).
    Deadline,
    /// Cancelled, or simulated time ended.
    Ended,
}

impl SimTime {
    pub fn new(pace: Pace) -> Arc<SimTime> {
        Arc::new(SimTime {
            state: Mutex::new(State::default()),
            quieted: Condvar::new(),
            pace,
            origin: Mutex::new(None),
        })
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Simulated seconds.
    pub fn now(&self) -> f64 {
        self.lock().now
    }

    pub fn pace(&self) -> Pace {
        self.pace
    }

    /// Registers a participant called `name`, running (time waits for its first wait). Call it
    /// on the thread that spawns the participant's thread, so the order is the same every run.
    pub fn join(self: &Arc<Self>, name: &str) -> Participant {
        self.register(name, true)
    }

    /// Registers a participant that waits for input from the start (a reader whose thread may
    /// not have begun yet: input given to it makes it running, so time waits for it).
    pub fn join_waiting_for_input(self: &Arc<Self>, name: &str) -> Participant {
        self.register(name, false)
    }

    fn register(self: &Arc<Self>, name: &str, running: bool) -> Participant {
        let mut s = self.lock();
        let key = (name.to_string(), s.next_id);
        s.next_id += 1;
        let wake = Arc::new(Condvar::new());
        s.parts.insert(
            key.clone(),
            Part {
                wake: wake.clone(),
                wake_at: f64::INFINITY,
                running,
                ..Part::default()
            },
        );
        Participant {
            time: self.clone(),
            key,
            wake,
        }
    }

    /// Wakes every waiting participant to look at its cancellation (an actor is stopping and
    /// joins its capture thread). Those not cancelled wait again as before.
    pub fn interrupt(&self) {
        let mut s = self.lock();
        for p in s.parts.values_mut().filter(|p| !p.running) {
            p.interrupted = true;
            p.running = true;
            p.wake.notify_all();
        }
    }

    /// Simulated time ends: every wait returns, now and later.
    pub fn end(&self) {
        let mut s = self.lock();
        s.ended = true;
        for p in s.parts.values() {
            p.wake.notify_all();
        }
        self.quieted.notify_all();
    }

    /// Waits until no participant is running, at most `limit` of wall time; false if one still
    /// is (it may be blocked on a full edge whose consumer the caller must run).
    pub fn wait_quiet(&self, limit: Duration) -> bool {
        let deadline = Instant::now() + limit;
        let mut s = self.lock();
        while s.parts.values().any(|p| p.running) && !s.ended {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return false;
            }
            s = self
                .quieted
                .wait_timeout(s, left)
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
        true
    }

    /// The earliest simulated time a waiting participant is due at.
    pub fn next_wake(&self) -> Option<f64> {
        self.lock()
            .parts
            .values()
            .filter(|p| !p.running)
            .map(|p| p.wake_at)
            .filter(|t| t.is_finite())
            .min_by(f64::total_cmp)
    }

    /// Moves the clock to `t` (never back), first waiting for the wall clock when paced.
    pub fn advance_to(&self, t: f64) {
        if let Pace::Speed(speed) = self.pace {
            let origin = *self
                .origin
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .get_or_insert_with(|| {
                    Instant::now() - Duration::from_secs_f64(self.now() / speed)
                });
            let due = origin + Duration::from_secs_f64(t.max(0.0) / speed);
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
        }
        let mut s = self.lock();
        s.now = s.now.max(t);
    }

    /// Wakes the first participant (in name order) whose time has come; false if none is due.
    pub fn wake_next_due(&self) -> bool {
        let mut s = self.lock();
        let now = s.now;
        let due = s
            .parts
            .values_mut()
            .find(|p| !p.running && p.wake_at <= now);
        match due {
            Some(p) => {
                p.running = true;
                p.granted = true;
                p.wake_at = f64::INFINITY;
                p.wake.notify_all();
                true
            }
            None => false,
        }
    }
}

/// One simulated device's thread, as simulated time sees it. Dropping it leaves.
pub struct Participant {
    time: Arc<SimTime>,
    key: (String, u64),
    wake: Arc<Condvar>,
}

impl Participant {
    pub fn time(&self) -> &Arc<SimTime> {
        &self.time
    }

    pub fn now(&self) -> f64 {
        self.time.now()
    }

    /// Waits until simulated time `t` and this participant's turn; false if `cancelled` holds
    /// (checked whenever it is interrupted) or time ended.
    pub fn wait_until(&self, t: f64, cancelled: &dyn Fn() -> bool) -> bool {
        self.wait(t, false, cancelled) != Woken::Ended
    }

    /// Waits for input (see [`Participant::give_input`]) or simulated time `deadline`.
    pub fn wait_input(&self, deadline: f64, cancelled: &dyn Fn() -> bool) -> Woken {
        self.wait(deadline, true, cancelled)
    }

    fn wait(&self, t: f64, for_input: bool, cancelled: &dyn Fn() -> bool) -> Woken {
        let time = &self.time;
        let mut s = time.lock();
        let Some(p) = s.parts.get_mut(&self.key) else {
            return Woken::Ended;
        };
        if for_input && std::mem::take(&mut p.has_input) {
            return Woken::Input;
        }
        p.running = false;
        p.wake_at = t;
        // Going quiet may be what the controller waits for.
        time.quieted.notify_all();
        loop {
            if s.ended {
                return Woken::Ended;
            }
            let Some(p) = s.parts.get_mut(&self.key) else {
                return Woken::Ended;
            };
            if std::mem::take(&mut p.interrupted) {
                if cancelled() {
                    return Woken::Ended;
                }
                if for_input {
                    // A reader's wait is a read timeout: it may end early, and its caller
                    // looks at whether it should stop.
                    p.wake_at = f64::INFINITY;
                    return Woken::Deadline;
                }
                p.running = false;
                time.quieted.notify_all();
            }
            if for_input && std::mem::take(&mut p.has_input) {
                p.running = true;
                p.wake_at = f64::INFINITY;
                return Woken::Input;
            }
            if std::mem::take(&mut p.granted) {
                return Woken::Deadline;
            }
            if p.running {
                // Input given to a participant that does not wait for any.
                p.running = false;
                time.quieted.notify_all();
            }
            s = self.wake.wait(s).unwrap_or_else(|e| e.into_inner());
        }
    }

    /// Marks input for this participant from another thread: it counts as running until it
    /// next waits, so time waits for it to take the input.
    pub fn give_input(&self) {
        let mut s = self.time.lock();
        if let Some(p) = s.parts.get_mut(&self.key) {
            p.has_input = true;
            p.running = true;
        }
        self.wake.notify_all();
    }
}

impl Drop for Participant {
    fn drop(&mut self) {
        self.time.lock().parts.remove(&self.key);
        self.time.quieted.notify_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn participants_due_at_one_time_wake_one_at_a_time_in_name_order() {
        let time = SimTime::new(Pace::Max);
        let log = Arc::new(Mutex::new(Vec::new()));
        let threads: Vec<_> = ["b", "a"]
            .into_iter()
            .map(|name| {
                let p = time.join(name);
                let log = log.clone();
                std::thread::spawn(move || {
                    let mut t = 0.0;
                    for _ in 0..3 {
                        t += 0.5;
                        if !p.wait_until(t, &|| false) {
                            return;
                        }
                        log.lock().unwrap().push((p.now(), p.key.0.clone()));
                    }
                })
            })
            .collect();
        for _ in 0..3 {
            assert!(time.wait_quiet(Duration::from_secs(5)));
            let next = time.next_wake().unwrap();
            time.advance_to(next);
            while time.wake_next_due() {
                assert!(time.wait_quiet(Duration::from_secs(5)));
            }
        }
        time.end();
        for t in threads {
            t.join().unwrap();
        }
        let log = log.lock().unwrap().clone();
        let expected: Vec<(f64, String)> = [0.5, 1.0, 1.5]
            .into_iter()
            .flat_map(|t| [(t, "a".to_string()), (t, "b".to_string())])
            .collect();
        assert_eq!(log, expected);
    }

    #[test]
    fn input_makes_a_waiting_reader_running_until_it_waits_again() {
        let time = SimTime::new(Pace::Max);
        let reader = Arc::new(time.join_waiting_for_input("reader"));
        assert!(
            time.wait_quiet(Duration::from_millis(10)),
            "idle from the start"
        );
        reader.give_input();
        assert!(
            !time.wait_quiet(Duration::from_millis(20)),
            "input nobody took yet keeps time waiting"
        );
        let r = reader.clone();
        let thread = std::thread::spawn(move || r.wait_input(1.0, &|| false));
        assert_eq!(thread.join().unwrap(), Woken::Input);
        let r = reader.clone();
        let thread = std::thread::spawn(move || r.wait_input(1.0, &|| false));
        assert!(time.wait_quiet(Duration::from_secs(5)));
        assert_eq!(time.next_wake(), Some(1.0));
        time.advance_to(1.0);
        assert!(time.wake_next_due());
        assert_eq!(thread.join().unwrap(), Woken::Deadline);
    }

    #[test]
    fn an_interrupt_ends_only_the_cancelled_waits() {
        let time = SimTime::new(Pace::Max);
        let (a, b) = (time.join("a"), time.join("b"));
        let cancel_a = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let ca = cancel_a.clone();
        let ta = std::thread::spawn(move || {
            a.wait_until(5.0, &|| ca.load(std::sync::atomic::Ordering::Acquire))
        });
        let tb = std::thread::spawn(move || b.wait_until(5.0, &|| false));
        assert!(time.wait_quiet(Duration::from_secs(5)));
        cancel_a.store(true, std::sync::atomic::Ordering::Release);
        time.interrupt();
        assert!(!ta.join().unwrap(), "a was cancelled");
        assert!(time.wait_quiet(Duration::from_secs(5)), "b waits again");
        assert_eq!(time.next_wake(), Some(5.0));
        time.advance_to(5.0);
        assert!(time.wake_next_due());
        assert!(tb.join().unwrap());
    }
}
