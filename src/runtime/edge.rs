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
use std::sync::{Arc, Mutex};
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
    waker: Mutex<Option<Box<dyn Waker>>>,
    /// A capture thread's fatal error, picked up by the actor on its next drain.
    source_failure: Mutex<Option<String>>,
}

impl Mailbox {
    /// Asks the actor to drain its edges, unless a drain is already pending.
    pub fn wake(&self) {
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

    pub fn install(&self, waker: Option<Box<dyn Waker>>) {
        *self.waker.lock().unwrap_or_else(|e| e.into_inner()) = waker;
        self.scheduled.store(false, Ordering::Release);
    }

    pub fn fail_source(&self, reason: String) {
        *self
            .source_failure
            .lock()
            .unwrap_or_else(|e| e.into_inner()) = Some(reason);
        self.wake();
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
    /// Replaced by a rewired edge: a sender still waiting here gives up.
    retired: AtomicBool,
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
            retired: AtomicBool::new(false),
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

    /// Queues a message under `policy` (the edge's own, or one that never waits).
    fn push_under(&self, policy: OverflowPolicy, msg: Message, cancel: &AtomicBool) -> bool {
        self.counters.pushed.fetch_add(1, Ordering::Relaxed);
        let kept = match policy {
            OverflowPolicy::DropNewest => match self.tx.try_send(msg) {
                Ok(()) => true,
                Err(_) => self.count_drop(),
            },
            OverflowPolicy::DropOldest => self.push_evicting(msg),
            OverflowPolicy::Block => self.push_blocking(msg, cancel),
        };
        self.counters
            .peak_len
            .fetch_max(self.rx.len(), Ordering::Relaxed);
        self.consumer.wake();
        kept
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

    fn push_blocking(&self, mut msg: Message, cancel: &AtomicBool) -> bool {
        loop {
            match self.tx.send_timeout(msg, BLOCK_POLL) {
                Ok(()) => return true,
                Err(e)
                    if e.is_timeout()
                        && !self.shutdown.load(Ordering::Acquire)
                        && !self.retired.load(Ordering::Acquire)
                        && !cancel.load(Ordering::Acquire) =>
                {
                    // Wake again in case the consumer restarted while we waited.
                    self.consumer.wake();
                    msg = e.into_inner();
                }
                Err(_) => return self.count_drop(),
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

    /// Moves what is queued here into `to` (a rewired replacement), oldest first, and retires
    /// this edge. Never waits: the controller rewires while the consumer may be stopped, so
    /// nobody would make room. What does not fit a smaller `block` edge is dropped, newest
    /// first, and counted; a sender still blocked here gives up, its message counted as dropped.
    pub fn transfer_into(&self, to: &Edge) {
        self.retired.store(true, Ordering::Release);
        let policy = match to.policy {
            OverflowPolicy::Block => OverflowPolicy::DropNewest,
            other => other,
        };
        let never = AtomicBool::new(false);
        while let Some(m) = self.try_pop() {
            to.push_under(policy, m, &never);
        }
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
        let shrunk = Edge::new(
            "a.x -> b.y".into(),
            1,
            OverflowPolicy::Block,
            Arc::new(Mailbox::default()),
            Arc::new(AtomicBool::new(false)),
        );
        old.transfer_into(&shrunk);
        assert_eq!(drain_times(&shrunk), vec![0.0]);
        assert_eq!(shrunk.dropped(), 2);
        assert!(old.is_empty());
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
