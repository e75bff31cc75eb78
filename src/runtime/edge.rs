//! Bounded edges between actors, with an overflow policy and drop counting.
//!
//! Data never travels through actix mailboxes: actix's `do_send` ignores the mailbox capacity and
//! its mailbox knows no `drop_oldest`. An [`Edge`] is a `crossbeam-channel` bounded queue owned by
//! the runtime, so it outlives restarts of either end and can be rewired on reload. After a push,
//! the edge wakes its consumer through the consumer's [`Mailbox`], which sends at most one
//! pending `Drain` notification to the actor, so the actix mailbox holds a handful of small
//! control messages at most. Capture threads push into edges the same way.

use crate::messages::Message;
use crate::pipeline::schema::OverflowPolicy;
use crossbeam_channel::{Receiver, Sender, TrySendError};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock, RwLock, RwLockWriteGuard};
use std::time::Duration;

/// How a blocked sender re-checks whether the run is shutting down.
const BLOCK_POLL: Duration = Duration::from_millis(20);

/// Whatever wakes an actor: the runtime installs the live actor's address here on each start.
pub trait Waker: Send + Sync {
    /// Returns false when the actor's actix mailbox refused the notification.
    fn wake(&self) -> bool;
}

/// Per-actor wake-up state shared by every edge into the actor.
#[derive(Default)]
pub struct Mailbox {
    scheduled: AtomicBool,
    /// On simulated time the controller gives the actor its turns, so a push need not wake it;
    /// only a capture thread's failure does.
    turns_given: AtomicBool,
    waker: Mutex<Option<Box<dyn Waker>>>,
    /// A capture thread's fatal error, picked up by the actor on its next drain.
    source_failure: Mutex<Option<String>>,
}

impl Mailbox {
    /// Asks the actor to drain its edges, unless a drain is already pending or the controller
    /// gives it turns.
    pub fn wake(&self) {
        if !self.turns_given.load(Ordering::Acquire) {
            self.notify();
        }
    }

    fn notify(&self) {
        if self.scheduled.swap(true, Ordering::AcqRel) {
            return;
        }
        let waker = self.waker.lock().unwrap_or_else(|e| e.into_inner());
        // With no waker the actor is down: it stays scheduled, and its next start drains.
        if waker.as_ref().is_some_and(|w| !w.wake()) {
            self.scheduled.store(false, Ordering::Release);
        }
    }

    /// Called by the actor at the top of a drain: later pushes wake it again.
    pub fn begin_drain(&self) {
        self.scheduled.store(false, Ordering::Release);
    }

    /// Installs the live actor's waker (none while it is down); `turns_given` when the controller
    /// hands it its messages one turn at a time (simulated time).
    pub fn install(&self, waker: Option<Box<dyn Waker>>, turns_given: bool) {
        *self.waker.lock().unwrap_or_else(|e| e.into_inner()) = waker;
        self.turns_given.store(turns_given, Ordering::Release);
        self.scheduled.store(false, Ordering::Release);
    }

    pub fn fail_source(&self, reason: String) {
        *self
            .source_failure
            .lock()
            .unwrap_or_else(|e| e.into_inner()) = Some(reason);
        self.notify();
    }

    pub fn take_source_failure(&self) -> Option<String> {
        self.source_failure
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .take()
    }
}

/// Counters of one edge; read by stats and the drop reporter.
#[derive(Default, Debug)]
pub struct EdgeCounters {
    pub pushed: AtomicU64,
    pub dropped: AtomicU64,
    /// Highest queue length seen.
    pub peak_len: AtomicUsize,
}

/// One bounded queue from an output port to an input port.
pub struct Edge {
    /// `"from_actor.port -> to_actor.port"`.
    pub name: String,
    pub capacity: usize,
    pub policy: OverflowPolicy,
    tx: Sender<Message>,
    rx: Receiver<Message>,
    pub counters: EdgeCounters,
    consumer: Arc<Mailbox>,
    shutdown: Arc<AtomicBool>,
    /// Held shared by each attempt to queue, exclusively by a rewire: the queue is never moved
    /// out while a message is on its way in, so nothing lands in a retired edge unseen.
    rewire_gate: RwLock<()>,
    /// Set when a reload retires this edge: the edge that replaced it, where later pushes go, or
    /// none when the edge was removed and later pushes are dropped.
    successor: OnceLock<Option<Arc<Edge>>>,
}

impl Edge {
    pub fn new(
        name: String,
        capacity: usize,
        policy: OverflowPolicy,
        consumer: Arc<Mailbox>,
        shutdown: Arc<AtomicBool>,
    ) -> Self {
        let (tx, rx) = crossbeam_channel::bounded(capacity);
        Edge {
            name,
            capacity,
            policy,
            tx,
            rx,
            counters: EdgeCounters::default(),
            consumer,
            shutdown,
            rewire_gate: RwLock::new(()),
            successor: OnceLock::new(),
        }
    }

    /// Queues a message under the edge's policy and wakes the consumer. Returns false when the
    /// message (or, for `drop_oldest`, an older one) was dropped.
    pub fn push(&self, msg: Message) -> bool {
        self.push_cancellable(msg, &AtomicBool::new(false))
    }

    /// As [`Edge::push`], but a `block` wait also gives up when `cancel` is set: a capture thread
    /// whose actor is stopping must not wait for room that nobody will make.
    pub fn push_cancellable(&self, msg: Message, cancel: &AtomicBool) -> bool {
        self.push_under(self.policy, msg, cancel)
    }

    /// Queues a message under `policy` (the edge's own, or one that never waits); a message
    /// arriving after a rewire goes on to the replacing edge under that edge's policy.
    fn push_under(&self, policy: OverflowPolicy, msg: Message, cancel: &AtomicBool) -> bool {
        let queued = match policy {
            OverflowPolicy::DropNewest => self.gated(msg, |m| match self.tx.try_send(m) {
                Ok(()) => true,
                Err(_) => self.count_drop(),
            }),
            OverflowPolicy::DropOldest => self.gated(msg, |m| self.push_evicting(m)),
            OverflowPolicy::Block => self.push_blocking(msg, cancel),
        };
        match queued {
            Ok(kept) => {
                self.counters.pushed.fetch_add(1, Ordering::Relaxed);
                self.counters
                    .peak_len
                    .fetch_max(self.rx.len(), Ordering::Relaxed);
                self.consumer.wake();
                kept
            }
            Err(msg) => match self.successor.get() {
                Some(Some(next)) => next.push_cancellable(msg, cancel),
                _ => self.count_drop(),
            },
        }
    }

    /// Runs one attempt to queue under the rewire gate; gives the message back if this edge has
    /// been retired.
    fn gated<R>(&self, msg: Message, queue: impl FnOnce(Message) -> R) -> Result<R, Message> {
        let _gate = self.rewire_gate.read().unwrap_or_else(|e| e.into_inner());
        match self.successor.get() {
            Some(_) => Err(msg),
            None => Ok(queue(msg)),
        }
    }

    fn push_evicting(&self, mut msg: Message) -> bool {
        let mut kept = true;
        loop {
            match self.tx.try_send(msg) {
                Ok(()) => return kept,
                Err(TrySendError::Full(m)) => {
                    if self.rx.try_recv().is_ok() {
                        kept = self.count_drop();
                    }
                    msg = m;
                }
                Err(TrySendError::Disconnected(_)) => return self.count_drop(),
            }
        }
    }

    /// Waits for room in slices of [`BLOCK_POLL`], leaving the rewire gate between them so a
    /// rewire can retire this edge while the sender waits.
    fn push_blocking(&self, mut msg: Message, cancel: &AtomicBool) -> Result<bool, Message> {
        loop {
            match self.gated(msg, |m| self.tx.send_timeout(m, BLOCK_POLL))? {
                Ok(()) => return Ok(true),
                Err(e)
                    if e.is_timeout()
                        && !self.shutdown.load(Ordering::Acquire)
                        && !cancel.load(Ordering::Acquire) =>
                {
                    // Wake again in case the consumer restarted while we waited.
                    self.consumer.wake();
                    msg = e.into_inner();
                }
                Err(_) => return Ok(self.count_drop()),
            }
        }
    }

    fn count_drop(&self) -> bool {
        self.counters.dropped.fetch_add(1, Ordering::Relaxed);
        false
    }

    pub fn try_pop(&self) -> Option<Message> {
        self.rx.try_recv().ok()
    }

    pub fn len(&self) -> usize {
        self.rx.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rx.is_empty()
    }

    pub fn dropped(&self) -> u64 {
        self.counters.dropped.load(Ordering::Relaxed)
    }

    /// Retires this edge in favour of `to` (a rewired replacement) and moves what is queued here
    /// into it, oldest first. Never waits: the controller rewires while the consumer may be
    /// stopped, so nobody would make room. What does not fit a smaller `block` edge is dropped,
    /// newest first, and counted there; a sender still waiting here, and any later push, goes on
    /// to `to` under its policy, after what was queued here: the rewire gate is held until the
    /// queue has moved (released between retiring and moving, a waiting sender's message could
    /// take the one place of a shrunk edge first, and every queued message was dropped).
    pub fn transfer_into(&self, to: &Arc<Edge>) {
        let _gate = self.retire(Some(to.clone()));
        let policy = match to.policy {
            OverflowPolicy::Block => OverflowPolicy::DropNewest,
            other => other,
        };
        let never = AtomicBool::new(false);
        while let Some(m) = self.try_pop() {
            to.push_under(policy, m, &never);
        }
    }

    /// Retires an edge that a reload removed: a sender waiting here, and any later push, drops
    /// its message and counts it.
    pub fn remove(&self) {
        drop(self.retire(None));
    }

    /// Sets where later pushes go, and holds the rewire gate until the guard is dropped: no
    /// push gets in or on before then.
    fn retire(&self, successor: Option<Arc<Edge>>) -> RwLockWriteGuard<'_, ()> {
        let gate = self.rewire_gate.write().unwrap_or_else(|e| e.into_inner());
        // The runtime forgets a retired edge, so it is never retired twice.
        let _ = self.successor.set(successor);
        gate
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::Heading;

    fn heading(t: f64) -> Message {
        Message::Heading(Heading {
            t,
            heading_deg: 0.0,
            rate_dps: 0.0,
        })
    }

    fn edge(policy: OverflowPolicy) -> Edge {
        let shutdown = Arc::new(AtomicBool::new(false));
        Edge::new(
            "a.x -> b.y".into(),
            3,
            policy,
            Arc::new(Mailbox::default()),
            shutdown,
        )
    }

    /// A `block` edge of one message, its consumer stopped.
    fn one_slot_block_edge() -> Arc<Edge> {
        Arc::new(Edge::new(
            "a.x -> b.y".into(),
            1,
            OverflowPolicy::Block,
            Arc::new(Mailbox::default()),
            Arc::new(AtomicBool::new(false)),
        ))
    }

    fn drain_times(e: &Edge) -> Vec<f64> {
        std::iter::from_fn(|| e.try_pop()).map(|m| m.t()).collect()
    }

    #[test]
    fn drop_oldest_keeps_the_newest_messages_and_counts_the_rest() {
        let e = edge(OverflowPolicy::DropOldest);
        for t in 0..10 {
            e.push(heading(t as f64));
        }
        assert_eq!(e.dropped(), 7);
        assert_eq!(drain_times(&e), vec![7.0, 8.0, 9.0]);
    }

    #[test]
    fn drop_newest_keeps_the_oldest_messages_and_counts_the_rest() {
        let e = edge(OverflowPolicy::DropNewest);
        for t in 0..10 {
            e.push(heading(t as f64));
        }
        assert_eq!(e.dropped(), 7);
        assert_eq!(drain_times(&e), vec![0.0, 1.0, 2.0]);
    }

    #[test]
    fn block_waits_for_room_and_drops_nothing() {
        let e = Arc::new(edge(OverflowPolicy::Block));
        let producer = {
            let e = e.clone();
            std::thread::spawn(move || {
                for t in 0..50 {
                    e.push(heading(t as f64));
                }
            })
        };
        let mut got = Vec::new();
        while got.len() < 50 {
            match e.try_pop() {
                Some(m) => got.push(m.t()),
                None => std::thread::yield_now(),
            }
        }
        producer.join().unwrap();
        assert_eq!(e.dropped(), 0);
        assert_eq!(got, (0..50).map(f64::from).collect::<Vec<_>>());
        assert!(e.counters.peak_len.load(Ordering::Relaxed) <= 3);
    }

    #[test]
    fn moving_a_queue_into_a_smaller_block_edge_never_waits_and_counts_what_did_not_fit() {
        let old = edge(OverflowPolicy::Block);
        for t in 0..3 {
            old.push(heading(t as f64));
        }
        // Nobody drains the new edge (its consumer is stopped): the move must not wait.
        let shrunk = one_slot_block_edge();
        old.transfer_into(&shrunk);
        assert_eq!(drain_times(&shrunk), vec![0.0]);
        assert_eq!(shrunk.dropped(), 2);
        assert!(old.is_empty());
    }

    /// A full `block` edge and a producer thread pushing `times` into it; the producer waits,
    /// since nobody drains the edge.
    fn full_edge_and_waiting_producer(
        times: std::ops::Range<u32>,
    ) -> (Arc<Edge>, std::thread::JoinHandle<Vec<bool>>) {
        let old = Arc::new(edge(OverflowPolicy::Block));
        for t in 0..3 {
            old.push(heading(t as f64));
        }
        let producer = {
            let old = old.clone();
            std::thread::spawn(move || times.map(|t| old.push(heading(t as f64))).collect())
        };
        // Whether or not the producer is already waiting when the test goes on, the outcome
        // asserted is the same; the pause only makes the waiting case the usual one.
        std::thread::sleep(Duration::from_millis(50));
        (old, producer)
    }

    #[test]
    fn a_sender_waiting_on_a_rewired_edge_goes_on_to_the_replacement() {
        let (old, producer) = full_edge_and_waiting_producer(3..5);
        let shrunk = one_slot_block_edge();
        old.transfer_into(&shrunk);
        let mut got = Vec::new();
        while got.len() < 3 {
            match shrunk.try_pop() {
                Some(m) => got.push(m.t()),
                None => std::thread::yield_now(),
            }
        }
        assert_eq!(producer.join().unwrap(), vec![true, true]);
        assert_eq!(got, vec![0.0, 3.0, 4.0], "the waiting message was not lost");
        assert_eq!(shrunk.dropped(), 2, "only what did not fit the move");
        assert_eq!(old.dropped(), 0);
        assert!(old.is_empty());
    }

    #[test]
    fn a_sender_waiting_on_a_removed_edge_gives_up_and_counts_the_drop() {
        let (old, producer) = full_edge_and_waiting_producer(3..4);
        old.remove();
        assert_eq!(producer.join().unwrap(), vec![false]);
        assert_eq!(old.dropped(), 1);
    }

    #[test]
    fn a_blocked_sender_gives_up_at_shutdown_and_counts_the_drop() {
        let shutdown = Arc::new(AtomicBool::new(false));
        let e = Edge::new(
            "a.x -> b.y".into(),
            1,
            OverflowPolicy::Block,
            Arc::new(Mailbox::default()),
            shutdown.clone(),
        );
        e.push(heading(0.0));
        shutdown.store(true, Ordering::Release);
        assert!(!e.push(heading(1.0)));
        assert_eq!(e.dropped(), 1);
    }
}
