//! Per-actor counters for `--stats` and `avatar bench`: messages in and out, CPU seconds,
//! handler latency percentiles, drops and restarts.
//!
//! An [`ActorStats`] belongs to the actor's name, not to one instance, so the figures add up
//! across restarts. CPU time is the handling thread's own CPU clock (`CLOCK_THREAD_CPUTIME_ID`)
//! read around each handler, plus what capture threads report for themselves.

use hdrhistogram::Histogram;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

#[derive(Debug)]
pub struct ActorStats {
    pub handled: AtomicU64,
    pub emitted: AtomicU64,
    pub restarts: AtomicU64,
    cpu_ns: AtomicU64,
    /// Capture-clock time (f64 bits) at which the actor last finished handling a message: the
    /// motor watchdog's sign of life.
    progress_at: AtomicU64,
    /// Handler wall time in microseconds.
    latency_us: Mutex<Histogram<u64>>,
}

impl Default for ActorStats {
    fn default() -> Self {
        ActorStats {
            handled: AtomicU64::new(0),
            emitted: AtomicU64::new(0),
            restarts: AtomicU64::new(0),
            cpu_ns: AtomicU64::new(0),
            progress_at: AtomicU64::new(0f64.to_bits()),
            // 1 us .. 100 s at 3 significant digits.
            latency_us: Mutex::new(
                Histogram::new_with_bounds(1, 100_000_000, 3).expect("valid histogram bounds"),
            ),
        }
    }
}

impl ActorStats {
    pub fn record_handler(&self, wall: Duration, cpu: Duration) {
        self.handled.fetch_add(1, Ordering::Relaxed);
        self.add_cpu(cpu);
        let us = (wall.as_micros() as u64).clamp(1, 100_000_000);
        let mut h = self.latency_us.lock().unwrap_or_else(|e| e.into_inner());
        let _ = h.record(us);
    }

    /// The actor made progress at capture-clock time `now`.
    pub fn note_progress(&self, now: f64) {
        self.progress_at.store(now.to_bits(), Ordering::Release);
    }

    pub fn progress_at(&self) -> f64 {
        f64::from_bits(self.progress_at.load(Ordering::Acquire))
    }

    pub fn add_cpu(&self, cpu: Duration) {
        self.cpu_ns
            .fetch_add(cpu.as_nanos() as u64, Ordering::Relaxed);
    }

    pub fn cpu_seconds(&self) -> f64 {
        self.cpu_ns.load(Ordering::Relaxed) as f64 * 1e-9
    }

    /// Handler latency at quantile `q` in seconds (0 when nothing was handled).
    pub fn latency_s(&self, q: f64) -> f64 {
        let h = self.latency_us.lock().unwrap_or_else(|e| e.into_inner());
        if h.is_empty() {
            0.0
        } else {
            h.value_at_quantile(q) as f64 * 1e-6
        }
    }
}

/// CPU time the calling thread has used so far.
pub fn thread_cpu_time() -> Duration {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime only writes into the timespec we pass.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return Duration::ZERO;
    }
    Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
}

/// One row of the `--stats` table.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ActorReport {
    pub actor: String,
    pub kind: String,
    pub messages_in: u64,
    pub messages_out: u64,
    pub cpu_s: f64,
    pub latency_p50_ms: f64,
    pub latency_p99_ms: f64,
    pub drops: u64,
    pub restarts: u64,
}

/// The figures of every actor; shares are of `over_s` (wall seconds on devices, simulated
/// seconds in a simulation: what running in real time costs).
pub fn format_table(rows: &[ActorReport], over_s: f64) -> String {
    let wall_s = over_s;
    let mut s = format!(
        "{:<12} {:<15} {:>9} {:>9} {:>8} {:>6} {:>9} {:>9} {:>7} {:>8}\n",
        "actor", "kind", "in", "out", "cpu_s", "cpu%", "p50_ms", "p99_ms", "drops", "restarts"
    );
    for r in rows {
        let share = if wall_s > 0.0 {
            100.0 * r.cpu_s / wall_s
        } else {
            0.0
        };
        s.push_str(&format!(
            "{:<12} {:<15} {:>9} {:>9} {:>8.3} {:>6.1} {:>9.3} {:>9.3} {:>7} {:>8}\n",
            r.actor,
            r.kind,
            r.messages_in,
            r.messages_out,
            r.cpu_s,
            share,
            r.latency_p50_ms,
            r.latency_p99_ms,
            r.drops,
            r.restarts
        ));
    }
    let total: f64 = rows.iter().map(|r| r.cpu_s).sum();
    let share = if wall_s > 0.0 {
        100.0 * total / wall_s
    } else {
        0.0
    };
    s.push_str(&format!(
        "total cpu {total:.3} s over {wall_s:.2} s ({share:.1}% of one core)\n"
    ));
    s
}
