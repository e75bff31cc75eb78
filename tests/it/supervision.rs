//! Supervision closes actix's gaps: crashes restart, restarts are limited, escalation stops the
//! base first and ends the run.

use crate::support::{
    ACTORS, Run, chain, command_after, env_with_sim_base, left_still, meeting_wav, of, parse,
    sim_meeting, simulated_beside_others,
};
use avatar::messages::events::{Event, EventKind, MotorStopCause};
use avatar::messages::{Message, PlaybackAudio, TurnCommand, TurnReason, TurnSource};
use avatar::pipeline::{FaultKind, FaultSpec};
use avatar::runtime::Outcome;
use std::collections::HashMap;
use std::time::Duration;

fn staggered(kind: FaultKind, actors: &[&str]) -> Vec<FaultSpec> {
    actors
        .iter()
        .enumerate()
        .map(|(k, a)| FaultSpec {
            actor: a.to_string(),
            at_s: 1.0 + 0.7 * k as f64,
            kind,
        })
        .collect()
}

/// Kills or panics each of `actors` once, one after another, and checks each came back in
/// time, went on working, and took nobody down with it.
fn every_actor_recovers(reason: &str, mut run: Run, actors: &[&str]) {
    let mut handled_at_restart: HashMap<String, u64> = HashMap::new();
    let last_fault = 1.0 + 0.7 * actors.len() as f64;
    run.drive(
        Duration::from_secs(20),
        |e, rt| {
            if e.name() == "restarted" {
                let r = rt
                    .report()
                    .into_iter()
                    .find(|r| r.actor == e.actor)
                    .unwrap();
                handled_at_restart.insert(e.actor.clone(), r.messages_in);
            }
        },
        |events| events.last().is_some_and(|e| e.t > last_fault + 2.0),
    );
    let report = run.rt.report();
    let events = run.finish();
    for actor in actors {
        let crashed = of(&events, actor, "crashed");
        let restarted = of(&events, actor, "restarted");
        assert_eq!(crashed.len(), 1, "{actor}: one crash");
        let EventKind::Crashed { reason: why } = &crashed[0].kind else {
            unreachable!("selected by name")
        };
        assert!(why.contains(reason), "{actor}: {why}");
        assert_eq!(restarted.len(), 1, "{actor}: one restart");
        // Before the next actor's fault, 0.7 s of capture time later.
        let delay = restarted[0].t - crashed[0].t;
        assert!(
            delay < 0.7,
            "{actor}: restarted {delay:.3} s of capture time after the crash"
        );
        assert!(
            report
                .iter()
                .find(|r| r.actor == *actor)
                .unwrap()
                .messages_in
                > handled_at_restart[*actor],
            "{actor}: handled nothing after its restart"
        );
    }
    for r in &report {
        let expected = u64::from(actors.contains(&r.actor.as_str()));
        assert_eq!(
            r.restarts, expected,
            "{}: one_for_one restarts only the one that crashed",
            r.actor
        );
    }
}

fn audio_chain(kind: FaultKind) -> Run {
    let spec = parse(&chain(
        &meeting_wav(),
        "[supervisor]\nstrategy = \"one_for_one\"\nmax_restarts = 10\nwithin_s = 10.0",
    ));
    Run::start(spec, staggered(kind, &ACTORS))
}

const VISION: [&str; 3] = ["camera", "faces", "lips"];

/// The whole meeting pipeline in a simulated meeting, on simulated time, vision included.
fn meeting(kind: FaultKind) -> Run {
    sim_meeting("group_of_two.toml", staggered(kind, &VISION)).0
}

#[test]
fn killed_actors_restart_and_go_on() {
    every_actor_recovers("killed", audio_chain(FaultKind::Kill), &ACTORS);
}

#[test]
fn killed_vision_actors_restart_and_go_on() {
    let _beside = simulated_beside_others();
    every_actor_recovers("killed", meeting(FaultKind::Kill), &VISION);
}

#[test]
fn a_panic_in_a_vision_handler_is_a_restart() {
    let _beside = simulated_beside_others();
    every_actor_recovers(
        "panic: injected panic fault",
        meeting(FaultKind::Panic),
        &VISION,
    );
}

#[test]
fn a_panic_in_a_handler_is_a_restart_not_a_dead_actor_or_process() {
    every_actor_recovers(
        "panic: injected panic fault",
        audio_chain(FaultKind::Panic),
        &ACTORS,
    );
}

#[test]
fn rest_for_one_restarts_the_crashed_actor_and_the_ones_after_it() {
    let group = "[[group]]\nname = \"audio\"\nstrategy = \"rest_for_one\"\nmembers = [\"mic\", \"vad\", \"tdoa\", \"clusterer\", \"rules\"]";
    let spec = parse(&chain(&meeting_wav(), group));
    let fault = FaultSpec {
        actor: "vad".into(),
        at_s: 1.5,
        kind: FaultKind::Kill,
    };
    let mut run = Run::start(spec, vec![fault]);
    run.drive(
        Duration::from_secs(10),
        |_, _| {},
        |events| events.last().is_some_and(|e| e.t > 3.0),
    );
    let report = run.rt.report();
    run.finish();
    let restarts: HashMap<&str, u64> = report
        .iter()
        .map(|r| (r.actor.as_str(), r.restarts))
        .collect();
    let expected: HashMap<&str, u64> = [
        ("mic", 0),
        ("vad", 1),
        ("tdoa", 1),
        ("clusterer", 1),
        ("rules", 1),
        ("fsm", 0),
        ("base", 0),
    ]
    .into();
    assert_eq!(restarts, expected);
}

#[test]
fn too_many_crashes_escalate_stop_the_base_first_and_end_the_run() {
    let supervision = "[supervisor]\nmax_restarts = 2\nwithin_s = 10.0";
    let spec = parse(&chain(&meeting_wav(), supervision));
    let faults = [1.5, 1.8, 2.1]
        .map(|at_s| FaultSpec {
            actor: "vad".into(),
            at_s,
            kind: FaultKind::Kill,
        })
        .to_vec();
    let sim = env_with_sim_base();
    let mut run = Run::start_in(spec, faults, sim.env.clone());
    // Set the base turning so that escalation finds it moving.
    run.drive(
        Duration::from_secs(5),
        |_, _| {},
        |events| events.last().is_some_and(|e| e.t > 1.0),
    );
    assert!(run.rt.deliver(
        "base",
        Message::Turn(TurnCommand {
            t: 1.0,
            target_room_deg: 180.0,
            reason: TurnReason::Speaker,
            source: TurnSource::Auto,
        })
    ));
    let outcome = run.drive(Duration::from_secs(10), |_, _| {}, |_| false);
    let Some(Outcome::Escalated(message)) = outcome else {
        panic!("expected escalation, got {outcome:?}")
    };
    assert!(
        message.contains("vad") && message.contains("max_restarts = 2"),
        "{message}"
    );
    let events = run.finish();
    let escalated = of(&events, "vad", "escalated")[0].wall;
    let position = |pred: &dyn Fn(&Event) -> bool| events.iter().position(pred).unwrap();
    let motors = position(&|e| {
        e.kind
            == EventKind::MotorsStopped {
                why: MotorStopCause::Escalation,
            }
    });
    let first_stop =
        position(&|e| e.name() == "crashed" && e.wall > escalated || e.name() == "stopped");
    assert!(
        motors < first_stop,
        "the base is stopped before anything else shuts down"
    );
    // The base was turning when the run escalated (capture times are the base's clock), and
    // is told to stop and left still.
    let at = of(&events, "vad", "escalated")[0].t;
    let (_, rate) = sim.heading_at(at);
    assert!(
        rate.abs() > 10.0,
        "turning at {rate:.1}°/s at the escalation"
    );
    let last_moving = sim
        .commands()
        .iter()
        .rposition(|(_, c)| c.speed_mm_s != 0)
        .expect("moving commands");
    let last_moving_t = sim.commands()[last_moving].0;
    assert!(
        command_after(&sim, last_moving_t, |c| c.speed_mm_s == 0).is_some(),
        "a stop after the last motion"
    );
    assert!(left_still(&sim), "the base was left commanded to move");
}

#[test]
fn data_never_goes_through_do_send() {
    // clippy.toml bans Addr::do_send and Recipient::do_send; this keeps the ban honest even
    // where clippy is not run.
    let mut offenders = Vec::new();
    let mut stack = vec![std::path::PathBuf::from("src")];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let p = entry.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if std::fs::read_to_string(&p).unwrap().contains(".do_send(") {
                offenders.push(p);
            }
        }
    }
    assert!(offenders.is_empty(), "do_send in {offenders:?}");
    let clippy = std::fs::read_to_string("clippy.toml").unwrap();
    assert!(
        clippy.contains("actix::Addr::do_send") && clippy.contains("actix::Recipient::do_send")
    );
}

/// Builds of the `built_once` kind so far: the first succeeds, every rebuild fails.
static BUILDS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

struct Idle;

impl avatar::runtime::behavior::Behavior for Idle {
    fn handle(
        &mut self,
        _: Message,
        _: &mut avatar::runtime::behavior::Outbox<'_>,
    ) -> Result<(), String> {
        Ok(())
    }
}

fn build_once(
    _: &avatar::pipeline::ActorSpec,
) -> Result<Box<dyn avatar::runtime::behavior::Behavior>, String> {
    match BUILDS.fetch_add(1, std::sync::atomic::Ordering::SeqCst) {
        0 => Ok(Box::new(Idle)),
        _ => Err("its model file is gone".into()),
    }
}

static ONCE_AND_BASE: [avatar::runtime::ActorKind; 2] = [
    avatar::runtime::ActorKind {
        spec: avatar::pipeline::KindSpec {
            name: "built_once",
            summary: "an actor that cannot be rebuilt",
            inputs: &[],
            outputs: &[],
            rate: None,
            parse: |_, _| Some(std::sync::Arc::new(())),
            sample_rate: None,
        },
        build: build_once,
    },
    avatar::actors::base_driver::KIND,
];

#[test]
fn a_rebuild_that_fails_is_a_crash_and_escalates_with_the_base_stopped() {
    let registry = avatar::runtime::Registry::new(&ONCE_AND_BASE);
    let text = "[supervisor]\nmax_restarts = 2\nwithin_s = 10.0\n\n[actor.once]\nkind = \"built_once\"\n\n[actor.base]\nkind = \"base_driver\"\n[actor.base.params]\nport = \"sim\"\n";
    let spec = registry
        .parse(&avatar::pipeline::SourceText::new("once.toml", text))
        .unwrap();
    let sim = env_with_sim_base();
    let mut run = Run::start_with(registry, spec, Vec::new(), sim.env.clone());
    run.drive(
        Duration::from_secs(5),
        |_, _| {},
        |ev| ev.iter().any(|e| e.name() == "heading"),
    );
    assert!(run.rt.deliver(
        "base",
        Message::Turn(TurnCommand {
            t: 0.0,
            target_room_deg: 180.0,
            reason: TurnReason::Speaker,
            source: TurnSource::Auto,
        })
    ));
    run.drive(
        Duration::from_secs(5),
        |_, _| {},
        |ev| {
            ev.iter()
                .any(|e| matches!(e.kind, EventKind::Heading { rate_dps, .. } if rate_dps > 20.0))
        },
    );
    assert!(run.rt.inject("once", FaultKind::Kill));
    let outcome = run.drive(Duration::from_secs(10), |_, _| {}, |_| false);
    assert!(
        matches!(&outcome, Some(Outcome::Escalated(m)) if m.contains("\"once\"")),
        "{outcome:?}"
    );
    let events = run.finish();
    let failed_builds = of(&events, "once", "crashed")
        .iter()
        .filter(|e| matches!(&e.kind, EventKind::Crashed { reason } if reason.contains("could not start: its model file is gone")))
        .count();
    assert_eq!(
        failed_builds, 2,
        "the kill, then two rebuilds that fail; the second escalates"
    );
    assert!(events.iter().any(|e| e.kind
        == EventKind::MotorsStopped {
            why: MotorStopCause::Escalation
        }));
    assert!(left_still(&sim), "the base was left commanded to move");
}

#[test]
fn command_line_faults_still_fire_after_a_reload() {
    let text = chain(&meeting_wav(), "");
    let fault = FaultSpec {
        actor: "vad".into(),
        at_s: 2.5,
        kind: FaultKind::Kill,
    };
    let mut run = Run::start(parse(&text), vec![fault]);
    let edited = parse(&text.replace(
        "kind = \"rule_gate\"",
        "kind = \"rule_gate\"\n[actor.rules.params]\ngap_s = 3.0",
    ));
    let mut reloaded_at = None;
    run.drive(
        Duration::from_secs(15),
        |e, rt| {
            if e.t > 1.0 && reloaded_at.is_none() {
                reloaded_at = Some(e.t);
                let plan = rt.reload(edited.clone());
                assert_eq!(plan.changed, vec!["rules".to_string()]);
            }
        },
        |ev| {
            ev.iter()
                .any(|e| e.actor == "vad" && e.name() == "restarted")
        },
    );
    let events = run.finish();
    let reloaded_at = reloaded_at.unwrap();
    let fault = of(&events, "vad", "fault");
    assert_eq!(fault.len(), 1, "the --fault fired once");
    assert!(fault[0].t >= 2.5 && fault[0].t > reloaded_at);
    assert_eq!(of(&events, "vad", "crashed").len(), 1);
}

#[test]
fn a_loudspeaker_killed_mid_recording_goes_on_recording_into_the_same_file() {
    let dir = tempfile::tempdir().unwrap();
    let wav = dir.path().join("played.wav");
    // The station is there for the loudspeaker's input to be connected; the chunks are
    // delivered straight to the loudspeaker.
    let text = format!(
        r#"
[actor.remote]
kind = "remote_station"
[actor.remote.params]
bind = "127.0.0.1:0"

[actor.speaker]
kind = "loudspeaker"
[actor.speaker.params]
sink = "none"
record = "{}"

[[edge]]
from = "remote.speaker"
to = "speaker.audio"
"#,
        wav.display()
    );
    let mut run = Run::start(parse(&text), Vec::new());
    // 20 ms chunks, each a constant its own index (1..=20) thousandths of full scale, so the
    // recording's order and completeness can be read back sample by sample.
    let chunk = |k: usize| {
        Message::Playback(PlaybackAudio {
            t: 0.02 * k as f64,
            sample_rate: 16_000,
            samples: vec![k as f32 / 1000.0; 320].into(),
        })
    };
    // Polls until the speaker has handled `n` chunks in all (its count survives restarts); the
    // bound is for a stuck test, not a measurement.
    let handle = |run: &mut Run, n: u64| {
        let deadline = std::time::Instant::now() + Duration::from_secs(10);
        let handled = |rt: &avatar::runtime::Runtime| {
            rt.report()
                .into_iter()
                .find(|r| r.actor == "speaker")
                .map_or(0, |r| r.messages_in)
        };
        while handled(&run.rt) < n && std::time::Instant::now() < deadline {
            run.rt.poll(Duration::from_millis(5));
        }
    };
    for k in 1..=10 {
        assert!(run.rt.deliver("speaker", chunk(k)));
    }
    handle(&mut run, 10);
    assert!(run.rt.inject("speaker", FaultKind::Kill));
    run.drive(
        Duration::from_secs(10),
        |_, _| {},
        |events| !of(events, "speaker", "restarted").is_empty(),
    );
    for k in 11..=20 {
        assert!(run.rt.deliver("speaker", chunk(k)));
    }
    handle(&mut run, 20);
    let events = run.finish();
    assert_eq!(of(&events, "speaker", "crashed").len(), 1, "killed once");
    let mut reader = hound::WavReader::open(&wav).unwrap();
    let samples: Vec<i16> = reader.samples::<i16>().map(Result::unwrap).collect();
    let expected: Vec<i16> = (1..=20)
        .flat_map(|k| std::iter::repeat_n((k as f32 / 1000.0 * 32767.0) as i16, 320))
        .collect();
    assert_eq!(
        samples.len(),
        expected.len(),
        "chunks before and after the kill"
    );
    assert_eq!(samples, expected);
}
