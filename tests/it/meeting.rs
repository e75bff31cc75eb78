//! The whole robot in simulated meetings: one scenario per situation of the paper (a lone
//! speaker, a quick exchange, a group, noise), the remote attendee talking through the robot's
//! loudspeaker, and the same meeting with every actor killed once.
//! Ground truth is the scenario file (who speaks where and when), not the pipeline.
//! Runs are on simulated time, as fast as the CPU allows, side by side.

use crate::support::Run;
use avatar::eval::batch::{BatchConfig, run_all};
use avatar::eval::metrics::Metrics;
use avatar::eval::run::{RunConfig, ScenarioRun, run_scenario};
use avatar::pipeline::spec::parse_fault_arg;
use avatar::runtime::Env;
use avatar::runtime::behavior::SourceSender;
use avatar::runtime::devices::{BasePort, DeviceError, ProvidedDevices, ProvidedSpeaker};
use avatar::runtime::simtime::Pace;
use avatar::runtime::simtime::SimTime;
use avatar::sim::scenario::Scenario;
use std::path::Path;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

fn run(scenario: &str, faults: &[&str]) -> ScenarioRun {
    let _beside = crate::support::simulated_beside_others();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let scenario = Scenario::load(&root.join("fixtures/scenarios").join(scenario))
        .unwrap_or_else(|e| panic!("{e}"));
    let cfg = RunConfig {
        pipeline: root.join("pipelines/meeting.toml"),
        pace: Pace::Max,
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
fn held_out_sounds_alone_never_turn_the_robot() {
    // Bursts, an organ, a piano chord, a ringtone, percussion, typing: none of them tuned on.
    let r = run("nonspeech_only.toml", &[]);
    assert_eq!(r.metrics.turns, 0, "{:?}", r.metrics);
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

/// Busy threads on every core until dropped: a loaded machine.
struct CpuHog {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl CpuHog {
    fn start() -> CpuHog {
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
        let threads = (0..cores)
            .map(|_| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    let mut x = 1u64;
                    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                        x = std::hint::black_box(
                            x.wrapping_mul(6364136223846793005).wrapping_add(1),
                        );
                    }
                })
            })
            .collect();
        CpuHog { stop, threads }
    }
}

impl Drop for CpuHog {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// Every event of a run as JSON without its wall-clock time.
fn without_wall(events: &[avatar::messages::events::Event]) -> Vec<serde_json::Value> {
    events
        .iter()
        .map(|e| {
            let mut v = serde_json::to_value(e).unwrap();
            v.as_object_mut().unwrap().remove("wall");
            v
        })
        .collect()
}

/// The position and both sides of the first difference between two event logs, if any.
fn first_difference(a: &[serde_json::Value], b: &[serde_json::Value]) -> Option<String> {
    let at = a.iter().zip(b).position(|(x, y)| x != y);
    (at.is_some() || a.len() != b.len()).then(|| {
        format!(
            "{} and {} events; first difference at {at:?}: {:?} vs {:?}",
            a.len(),
            b.len(),
            at.map(|i| &a[i]),
            at.map(|i| &b[i]),
        )
    })
}

#[test]
fn runs_sharing_their_scenarios_build_give_the_events_of_a_run_that_built_its_own() {
    let alone = without_wall(&run("two_speakers_exchange.toml", &[]).events);
    let _beside = crate::support::simulated_beside_others();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let scenario = Scenario::load(&root.join("fixtures/scenarios/two_speakers_exchange.toml"))
        .unwrap_or_else(|e| panic!("{e}"));
    let pipeline = root.join("pipelines/meeting.toml");
    // The same pipeline twice: both runs are made in the one scene, side by side on two jobs.
    let cfg = BatchConfig {
        pipelines: vec![pipeline.clone(), pipeline],
        pace: Pace::Max,
        faults: Vec::new(),
        jobs: 2,
        keep_events: true,
    };
    let runs = run_all(&[scenario], &cfg, &|_| {});
    assert_eq!(runs.len(), 2);
    for r in runs {
        let shared = without_wall(&r.result.unwrap_or_else(|e| panic!("{e}")).events);
        assert!(
            shared.iter().any(|e| e["event"] == "turn_command"),
            "the meeting made the robot turn"
        );
        if let Some(d) = first_difference(&alone, &shared) {
            panic!("pipeline {}: {d}", r.pipeline);
        }
    }
}

#[test]
fn the_same_meeting_gives_the_same_events_on_an_idle_and_a_loaded_machine() {
    let idle = run("two_speakers_exchange.toml", &["kill:lips@4s"]);
    let loaded = {
        let _hog = CpuHog::start();
        run("two_speakers_exchange.toml", &["kill:lips@4s"])
    };
    let (a, b) = (without_wall(&idle.events), without_wall(&loaded.events));
    assert!(
        a.iter().filter(|e| e["event"] == "turn_command").count() >= 1,
        "the meeting made the robot turn"
    );
    assert!(
        a.iter().any(|e| e["event"] == "restarted"),
        "the fault and its restart are part of what must repeat"
    );
    if let Some(d) = first_difference(&a, &b) {
        panic!("{d}");
    }
}

/// The world's devices, but the camera's thread reaches its first wait late, as on a machine
/// too loaded to run a new thread at once.
struct LateCamera {
    world: Arc<dyn ProvidedDevices>,
    time: Arc<SimTime>,
}

impl ProvidedDevices for LateCamera {
    fn spawn_microphones(
        &self,
        block_s: f64,
        sender: SourceSender,
    ) -> Result<JoinHandle<()>, DeviceError> {
        self.world.spawn_microphones(block_s, sender)
    }

    fn spawn_camera(&self, fps: f64, sender: SourceSender) -> Result<JoinHandle<()>, DeviceError> {
        // Holds simulated time, as the camera's own thread does until its first wait.
        let starting = self.time.join("camera");
        let world = self.world.clone();
        Ok(std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(300));
            let camera = world.spawn_camera(fps, sender);
            drop(starting);
            if let Ok(camera) = camera {
                let _ = camera.join();
            }
        }))
    }

    fn base_port(&self) -> Result<BasePort, DeviceError> {
        self.world.base_port()
    }

    fn loudspeaker(&self) -> Result<Arc<dyn ProvidedSpeaker>, DeviceError> {
        self.world.loudspeaker()
    }

    fn now(&self) -> f64 {
        self.world.now()
    }

    fn sim_time(&self) -> Option<Arc<SimTime>> {
        Some(self.time.clone())
    }
}

#[test]
fn a_device_slow_to_start_changes_nothing_in_the_meeting() {
    let first_second = |late: bool| {
        let _beside = crate::support::simulated_beside_others();
        let (mut spec, world) = crate::support::sim_world("one_speaker_front.toml");
        // Its listening port is the machine's choice.
        spec.without_kind(avatar::actors::remote_station::KIND.spec.name);
        let env = if late {
            let devices = LateCamera {
                world: world.devices(),
                time: world.time.clone(),
            };
            Arc::new(Env::with_devices(Arc::new(devices)))
        } else {
            world.env()
        };
        let mut run = Run::start_in(spec, Vec::new(), env);
        run.drive(
            Duration::from_secs(120),
            |_, _| {},
            |ev| ev.iter().any(|e| e.t > 1.5),
        );
        let events = without_wall(&run.finish());
        events
            .into_iter()
            .filter(|e| e["t"].as_f64().is_some_and(|t| t <= 1.0))
            .collect::<Vec<_>>()
    };
    let on_time = first_second(false);
    assert!(
        on_time
            .iter()
            .any(|e| e["event"] == "faces" && e["t"] == 0.0),
        "the camera's first frame, at 0 s, is looked at"
    );
    if let Some(d) = first_difference(&on_time, &first_second(true)) {
        panic!("{d}");
    }
}

#[test]
fn the_robot_never_turns_toward_its_own_loudspeaker() {
    // 30 s of the remote attendee through the loudspeaker, nobody in the room speaking.
    let r = run("loudspeaker/development/remote_attendee_talks.toml", &[]);
    assert!(
        !r.events.iter().any(|e| e.name() == "turn_command"),
        "the loudspeaker turned the robot: {:?}",
        r.metrics
    );
    let held = r
        .events
        .iter()
        .filter(|e| e.name() == "doa_from_loudspeaker")
        .count();
    assert!(
        held >= 10,
        "the mics hardly heard the loudspeaker: {held} DOAs held back"
    );
}

#[test]
fn a_talker_is_faced_while_the_remote_attendee_talks() {
    // The loudspeaker plays throughout, 10 dB above the talker at the array.
    let r = run("loudspeaker/development/double_talk.toml", &[]);
    assert_followed(&r.metrics);
    assert!(r.metrics.turns >= 1, "{:?}", r.metrics);
    assert_eq!(r.metrics.accurate, r.metrics.turns, "{:?}", r.metrics);
}
