//! The whole robot in simulated meetings: one scenario per situation of the paper (a lone
//! speaker, a quick exchange, a group, noise), and the same meeting with every actor killed once.
//! Ground truth is the scenario file (who speaks where and when), not the pipeline.
//! Runs are serialised (`whole_pipeline_alone`).

use avatar::eval::metrics::Metrics;
use avatar::eval::run::{RunConfig, ScenarioRun, run_scenario};
use avatar::pipeline::spec::parse_fault_arg;
use avatar::sim::scenario::Scenario;
use std::path::Path;

/// Simulated seconds per wall second: fast enough for a test, slow enough that the test
/// build keeps up on a shared 2-core machine.
const SPEED: f64 = 2.0;

fn run(scenario: &str, faults: &[&str]) -> ScenarioRun {
    let _alone = crate::support::whole_pipeline_alone();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let scenario = Scenario::load(&root.join("fixtures/scenarios").join(scenario))
        .unwrap_or_else(|e| panic!("{e}"));
    let cfg = RunConfig {
        pipeline: root.join("pipelines/meeting.toml"),
        speed: SPEED,
        faults: faults.iter().map(|f| parse_fault_arg(f).unwrap()).collect(),
    };
    run_scenario(scenario, &cfg, &mut |_| {}).unwrap()
}

fn assert_followed(m: &Metrics) {
    assert_eq!(m.missed, 0, "a necessary turn was missed: {m:?}");
    assert_eq!(m.wrong_person, 0, "turned to someone not speaking: {m:?}");
    assert_eq!(m.unnecessary, 0, "turned without cause: {m:?}");
}

#[test]
fn a_lone_speaker_behind_the_robot_is_faced() {
    let r = run("one_speaker_behind.toml", &[]);
    assert_followed(&r.metrics);
    assert!(r.metrics.turns >= 1, "{:?}", r.metrics);
    assert_eq!(r.metrics.accurate, r.metrics.turns, "{:?}", r.metrics);
}

#[test]
fn a_quick_exchange_is_watched_from_its_middle() {
    let r = run("two_speakers_exchange.toml", &[]);
    assert_followed(&r.metrics);
    assert!(r.metrics.turns >= 1, "{:?}", r.metrics);
}

#[test]
fn a_group_in_conversation_is_faced() {
    let r = run("group_of_three.toml", &[]);
    assert_followed(&r.metrics);
    assert!(r.metrics.turns >= 1, "{:?}", r.metrics);
}

#[test]
fn noises_alone_never_turn_the_robot() {
    let r = run("noise_only.toml", &[]);
    assert_eq!(r.metrics.turns, 0, "{:?}", r.metrics);
    assert!(
        !r.events.iter().any(|e| e.name() == "turn_command"),
        "a noise produced a turn command"
    );
}

#[test]
fn killing_each_actor_once_still_follows_the_meeting() {
    let actors = [
        "mic",
        "vad",
        "tdoa",
        "clusterer",
        "rules",
        "camera",
        "faces",
        "lips",
        "fsm",
        "base",
    ];
    let faults: Vec<String> = actors
        .iter()
        .enumerate()
        .map(|(i, a)| format!("kill:{a}@{}s", 1.0 + 2.0 * i as f64))
        .collect();
    let faults: Vec<&str> = faults.iter().map(String::as_str).collect();
    let r = run("two_speakers_alternating.toml", &faults);
    for a in actors {
        assert!(
            r.events
                .iter()
                .any(|e| e.actor == a && e.name() == "restarted"),
            "{a} was not restarted"
        );
    }
    assert_eq!(r.metrics.missed, 0, "{:?}", r.metrics);
    assert_eq!(r.metrics.wrong_person, 0, "{:?}", r.metrics);
}
