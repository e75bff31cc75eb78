//! The controller on simulated time: one [`Runtime::poll`] is one step of the clock.
//!
//! A step moves [`SimTime`] to the next time anything is due (a device, a fault, the
//! watchdog, the end of a stall), wakes the devices due then one at a time, and after each lets
//! the pipeline settle: actors take turns of one message each, always the one furthest down the
//! pipeline that has something waiting (its rank, see [`ranks`]), until nothing waits and no
//! device works. Every actor therefore sees its inputs in an order fixed by the pipeline file
//! and the scenario, never by thread timing, and crashes and restarts happen at fixed simulated
//! times: the event log is the same on every run (apart from `wall`).
//!
//! Since one thing runs at a time, the controller takes each turn on its own thread, calling the
//! actor's [`Instance`](super::host::Instance); the actor's thread only starts, stops and crashes
//! it.

use super::host::Control;
use super::lifecycle::{ExitReason, Outcome};
use super::simtime::SimTime;
use super::{Runtime, START_TIMEOUT, State, watchdog};
use crate::pipeline::spec::PipelineSpec;
use std::collections::HashMap;
use std::sync::Arc;
use std::time::Duration;

/// How long the controller waits for a busy device before looking for a consumer that a
/// device may be blocked on (a full `block` edge).
const QUIET_WAIT: Duration = Duration::from_millis(50);
/// A turn is one handler; this bounds a stuck one (a bug, not a measurement).
const TURN_TIMEOUT: Duration = Duration::from_secs(30);
/// Simulated time the devices get at shutdown to take in the last stop command.
const SHUTDOWN_GRACE_S: f64 = 0.05;

/// Each actor's rank: the longest path to it from the pipeline's sources, over the edges that
/// do not close a cycle (the heading fed back from the base is such an edge). Edges go from a
/// lower rank to a higher one, so running the highest rank first empties the pipeline from its
/// end and no turn finds a full edge downstream.
pub fn ranks(spec: &PipelineSpec) -> Vec<usize> {
    let index: HashMap<&str, usize> = spec
        .actors
        .iter()
        .enumerate()
        .map(|(i, a)| (a.name.as_str(), i))
        .collect();
    let n = spec.actors.len();
    let mut out: Vec<Vec<usize>> = vec![Vec::new(); n];
    for e in &spec.edges {
        if let (Some(&a), Some(&b)) = (
            index.get(e.from.actor.as_str()),
            index.get(e.to.actor.as_str()),
        ) && !out[a].contains(&b)
        {
            out[a].push(b);
        }
    }
    // Depth-first in file order; an edge into a node on the current path closes a cycle.
    #[derive(Clone, Copy, PartialEq)]
    enum Mark {
        New,
        OnPath,
        Done,
    }
    let mut mark = vec![Mark::New; n];
    let mut forward: Vec<Vec<usize>> = vec![Vec::new(); n];
    let mut order = Vec::with_capacity(n);
    fn visit(
        v: usize,
        out: &[Vec<usize>],
        mark: &mut [Mark],
        forward: &mut [Vec<usize>],
        order: &mut Vec<usize>,
    ) {
        mark[v] = Mark::OnPath;
        for &w in &out[v] {
            match mark[w] {
                Mark::OnPath => {}
                Mark::New => {
                    forward[v].push(w);
                    visit(w, out, mark, forward, order);
                }
                Mark::Done => forward[v].push(w),
            }
        }
        mark[v] = Mark::Done;
        order.push(v);
    }
    for v in 0..n {
        if mark[v] == Mark::New {
            visit(v, &out, &mut mark, &mut forward, &mut order);
        }
    }
    let mut rank = vec![0; n];
    // Reverse post-order is a topological order of the forward edges.
    for &v in order.iter().rev() {
        for &w in &forward[v] {
            rank[w] = rank[w].max(rank[v] + 1);
        }
    }
    rank
}

impl Runtime {
    /// One step of simulated time (see the module's documentation).
    pub(super) fn poll_stepped(&mut self, time: &Arc<SimTime>) -> Option<Outcome> {
        // A device whose thread has not yet reached its first wait (just started, on a loaded
        // machine) has no wake time yet, and the clock must not pass it. Every step ends quiet,
        // so only the first finds one running.
        if !time.wait_quiet(Duration::ZERO)
            && let Some(o) = self.settle(time)
        {
            return Some(o);
        }
        if let Some(next) = self.next_due(time) {
            time.advance_to(next);
        }
        if let Some(o) = self.settle(time) {
            return Some(o);
        }
        self.fire_due_faults();
        watchdog::round(&self.env);
        loop {
            if let Some(o) = self.settle(time) {
                return Some(o);
            }
            if !time.wake_next_due() {
                break;
            }
        }
        self.report_drops(false);
        if self.source_finished {
            return Some(Outcome::SourceFinished);
        }
        if self.next_due(time).is_none() {
            // Nothing will ever happen again: do not spin.
            std::thread::sleep(QUIET_WAIT);
        }
        None
    }

    /// The next simulated time something is due, if anything is.
    fn next_due(&self, time: &SimTime) -> Option<f64> {
        let now = time.now();
        let faults = self
            .file_faults
            .iter()
            .chain(&self.cli_faults)
            .filter(|f| !f.fired)
            .map(|f| f.spec.at_s);
        let holds = self
            .actors
            .iter()
            .map(|r| *r.slot.held_until.lock().unwrap_or_else(|e| e.into_inner()))
            .filter(|&t| t > now);
        time.next_wake()
            .into_iter()
            .chain(faults)
            .chain(holds)
            .chain(watchdog::next_due(&self.env))
            .map(|t| t.max(now))
            .min_by(f64::total_cmp)
    }

    /// Runs turns until no actor has anything waiting and no device works; handles the
    /// lifecycle reports on the way (a crash is restarted before time moves on).
    fn settle(&mut self, time: &SimTime) -> Option<Outcome> {
        loop {
            if let Some(o) = self.take_reports() {
                return Some(o);
            }
            let quiet = time.wait_quiet(QUIET_WAIT);
            match self.pick(time.now(), quiet) {
                Some(i) => self.turn(i),
                None if quiet => return None,
                None => {}
            }
        }
    }

    /// Handles every lifecycle report, waiting for those of actors still starting.
    fn take_reports(&mut self) -> Option<Outcome> {
        loop {
            let starting = self.actors.iter().any(|r| r.state == State::Starting);
            let next = match self.pending.pop_front() {
                Some(ev) => Some(ev),
                None if starting => self.lifecycle_rx.recv_timeout(START_TIMEOUT).ok(),
                None => self.lifecycle_rx.try_recv().ok(),
            };
            let Some(ev) = next else {
                if starting {
                    // Never reported: count it as its crash, as a real run would.
                    let i = self
                        .actors
                        .iter()
                        .position(|r| r.state == State::Starting)?;
                    self.report_failed_start(i, "did not start".into());
                    continue;
                }
                return None;
            };
            self.on_lifecycle(ev);
            if let Some(message) = self.escalation.take() {
                return Some(Outcome::Escalated(message));
            }
        }
    }

    /// The actor to take the next turn: the highest rank (then the first in the file) among
    /// those up, not stalled, and with a message waiting. When a device is still busy, only a
    /// consumer with a full queue (which the device may be blocked on).
    fn pick(&self, now: f64, quiet: bool) -> Option<usize> {
        self.actors
            .iter()
            .enumerate()
            .filter(|(_, r)| r.state == State::Up && r.addr.is_some())
            .filter(|(_, r)| *r.slot.held_until.lock().unwrap_or_else(|e| e.into_inner()) <= now)
            .filter(|(_, r)| {
                r.slot.queues().iter().any(|q| {
                    if quiet {
                        !q.is_empty()
                    } else {
                        q.len() >= q.capacity
                    }
                })
            })
            .max_by_key(|&(i, _)| {
                (
                    self.ranks.get(i).copied().unwrap_or(0),
                    std::cmp::Reverse(i),
                )
            })
            .map(|(i, _)| i)
    }

    /// Actor `i` handles one message, here on the controller's thread; returns once it has, or,
    /// when that failed, once its exit is reported.
    fn turn(&mut self, i: usize) {
        let r = &self.actors[i];
        let Some(live) = r.slot.live() else {
            return;
        };
        let failure = {
            let mut instance = live.lock().unwrap_or_else(|e| e.into_inner());
            if !instance.is_live() {
                // Stopping on its own thread (a capture source failed): the message waits for
                // the next instance.
                return;
            }
            match r.slot.mailbox.take_source_failure() {
                Some(reason) => Some(ExitReason::Error(reason)),
                None => {
                    let msg = r.slot.queues().iter().find_map(|q| q.try_pop());
                    msg.and_then(|m| instance.deliver_as_guest(m).err())
                }
            }
        };
        let (Some(reason), Some(addr)) = (failure, r.addr.clone()) else {
            return;
        };
        let (done, reported) = crossbeam_channel::bounded(1);
        if addr.try_send(Control::Crash(reason, done)).is_ok()
            && let Err(crossbeam_channel::RecvTimeoutError::Timeout) =
                reported.recv_timeout(TURN_TIMEOUT)
        {
            tracing::error!(actor = %r.spec.name, "a crash took more than {} s to be reported", TURN_TIMEOUT.as_secs());
        }
    }

    /// On simulated time, a control message takes effect before time moves on: waits until the
    /// actor has handled it (or stopped because of it).
    pub(super) fn sync_control(&self, i: usize) {
        let Some(addr) = self.actors[i].addr.clone() else {
            return;
        };
        let (done, finished) = crossbeam_channel::bounded(1);
        if addr.try_send(Control::Sync(done)).is_ok() {
            let _ = finished.recv_timeout(TURN_TIMEOUT);
        }
    }

    /// At shutdown, after the stop command: the devices get a little simulated time to take it
    /// in (the simulated base reads its line every 20 ms), then simulated time ends.
    pub(super) fn end_simulated_time(&mut self, time: &SimTime) {
        let until = time.now() + SHUTDOWN_GRACE_S;
        while let Some(next) = time.next_wake().filter(|&t| t <= until) {
            time.advance_to(next);
            while time.wake_next_due() {
                time.wait_quiet(QUIET_WAIT);
            }
        }
        time.end();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::actors::REGISTRY;

    #[test]
    fn ranks_follow_the_pipeline_and_ignore_what_feeds_back() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let spec = REGISTRY
            .load(&root.join("pipelines/meeting.toml"))
            .unwrap_or_else(|e| panic!("{e}"));
        let rank: HashMap<&str, usize> = spec
            .actors
            .iter()
            .zip(ranks(&spec))
            .map(|(a, r)| (a.name.as_str(), r))
            .collect();
        for e in &spec.edges {
            let (from, to) = (rank[e.from.actor.as_str()], rank[e.to.actor.as_str()]);
            // The heading feeds back to the hearing and the state model, and the remote
            // attendee's commands to the state model; the station itself is downstream of all
            // but the loudspeaker it feeds.
            let fed_back = (e.from.actor == "base" && e.to.actor != "remote")
                || (e.from.actor == "remote" && e.to.actor != "speaker");
            if fed_back {
                assert!(from > to, "{} feeds back", e.name());
            } else {
                assert!(from < to, "{} goes down the pipeline", e.name());
            }
        }
        assert_eq!(rank["mic"], 0);
        assert_eq!(rank["camera"], 0);
    }
}
