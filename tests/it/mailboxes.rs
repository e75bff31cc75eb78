//! Bounded mailboxes: a slow consumer behind drop_oldest stays bounded and reports its drops;
//! behind block, nothing is lost.

use crate::support::{Run, meeting_wav, of, parse};
use avatar::messages::events::EventKind;
use avatar::pipeline::{FaultKind, FaultSpec};
use avatar::runtime::Outcome;
use std::time::Duration;

fn mic_to_vad(pace: &str, policy: &str, capacity: usize) -> String {
    format!(
        r#"[actor.mic]
kind = "mic_capture"
[actor.mic.params]
source = "wav"
path = "{}"
pace = "{pace}"

[actor.vad]
kind = "vad"

[[edge]]
from = "mic.audio"
to = "vad.audio"
capacity = {capacity}
policy = "{policy}"
"#,
        meeting_wav().display()
    )
}

fn stall_vad(at_s: f64, seconds: f64) -> Vec<FaultSpec> {
    vec![FaultSpec {
        actor: "vad".into(),
        at_s,
        kind: FaultKind::Stall(Duration::from_secs_f64(seconds)),
    }]
}

#[test]
fn a_slow_consumer_behind_drop_oldest_stays_bounded_and_counts_its_drops() {
    let mut run = Run::start(
        parse(&mic_to_vad("realtime", "drop_oldest", 4)),
        stall_vad(1.0, 1.5),
    );
    run.drive(
        Duration::from_secs(10),
        |_, _| {},
        |events| events.last().is_some_and(|e| e.t > 3.5),
    );
    let edge = run.rt.edge("mic.audio", "vad.audio").unwrap();
    let (dropped, peak) = (
        edge.dropped(),
        edge.counters
            .peak_len
            .load(std::sync::atomic::Ordering::Relaxed),
    );
    let events = run.finish();
    // 1.5 s of 20 ms blocks is 75 blocks; the queue holds 4 of them.
    assert!((60..=80).contains(&dropped), "dropped {dropped}");
    assert!(peak <= 4, "queue grew to {peak}");
    let reported: u64 = of(&events, "vad", "dropped")
        .iter()
        .filter_map(|e| match &e.kind {
            EventKind::Dropped { edge, count, .. } if edge == "mic.audio -> vad.audio" => {
                Some(*count)
            }
            _ => None,
        })
        .sum();
    assert_eq!(reported, dropped, "every drop is in the event log");
}

#[test]
fn a_slow_consumer_behind_block_loses_nothing() {
    let mut run = Run::start(parse(&mic_to_vad("fast", "block", 4)), stall_vad(0.5, 1.0));
    let outcome = run.drive(Duration::from_secs(30), |_, _| {}, |_| false);
    assert_eq!(outcome, Some(Outcome::SourceFinished));
    let report = run.rt.report();
    let edge = run.rt.edge("mic.audio", "vad.audio").unwrap();
    assert_eq!(edge.dropped(), 0);
    run.finish();
    let channels = avatar::audio::wav::read_planar(&meeting_wav())
        .unwrap()
        .channels;
    let blocks = (channels[0].len() as f64 / 320.0).ceil() as u64;
    let vad = report.iter().find(|r| r.actor == "vad").unwrap();
    let mic = report.iter().find(|r| r.actor == "mic").unwrap();
    assert_eq!(mic.drops, 0, "the capture channel dropped nothing");
    assert_eq!(
        vad.messages_in, blocks,
        "every block of the file reached the VAD"
    );
}

#[test]
fn shrinking_a_block_edge_while_its_consumer_is_down_does_not_hang() {
    let text = mic_to_vad("realtime", "block", 32)
        .replace("kind = \"vad\"", "kind = \"vad\"\nrestart = \"temporary\"");
    let kill = vec![FaultSpec {
        actor: "vad".into(),
        at_s: 0.3,
        kind: FaultKind::Kill,
    }];
    let mut run = Run::start(parse(&text), kill);
    // The VAD stays down; in 2 s its queue fills (32 blocks of 20 ms) and the mic waits on it.
    run.drive(Duration::from_secs(2), |_, _| {}, |_| false);
    assert!(!run.rt.is_up("vad"));
    let edge = run.rt.edge("mic.audio", "vad.audio").unwrap();
    assert_eq!(edge.len(), 32, "the queue is full");
    let plan = run
        .rt
        .reload(parse(&text.replace("capacity = 32", "capacity = 1")));
    assert_eq!(
        plan.edges_rewired,
        vec!["mic.audio -> vad.audio".to_string()]
    );
    let edge = run.rt.edge("mic.audio", "vad.audio").unwrap();
    assert_eq!(edge.capacity, 1);
    assert_eq!(
        edge.dropped(),
        31,
        "what did not fit was dropped and counted"
    );
    let events = run.finish();
    assert_eq!(of(&events, "vad", "left_down").len(), 1);
}
