//! Running a pipeline in a simulated meeting, start to end, and scoring it.

use super::metrics::{Metrics, score};
use crate::actors::REGISTRY;
use crate::messages::events::Event;
use crate::pipeline::FaultSpec;
use crate::runtime::simtime::Pace;
use crate::runtime::stats::ActorReport;
use crate::runtime::{Outcome, Runtime};
use crate::sim::scenario::Scenario;
use crate::sim::world::{Scene, World};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

/// Simulated seconds past the scenario's end after which a run is cut.
const END_GRACE_S: f64 = 10.0;

pub struct RunConfig {
    pub pipeline: PathBuf,
    /// How fast simulated time goes (evaluation: as fast as the CPU allows).
    pub pace: Pace,
    pub faults: Vec<FaultSpec>,
}

pub struct ScenarioRun {
    pub metrics: Metrics,
    pub events: Vec<Event>,
    pub report: Vec<ActorReport>,
    pub wall_s: f64,
    /// Wall time (seconds since the run began, as in events) at which simulated time began.
    pub started_wall: f64,
    /// Simulated seconds the run lasted.
    pub sim_s: f64,
    pub outcome: Outcome,
}

/// The scene a scenario's runs are made in: the robot's array is the ReSpeaker's.
pub fn scene_of(scenario: &Scenario) -> Result<Scene, String> {
    let geometry =
        crate::audio::geometry::ArrayGeometry::preset("respeaker4").expect("preset exists");
    Scene::build(scenario, &geometry)
}

/// Runs `scenario` through the pipeline; `on_event` sees every event as it happens.
pub fn run_scenario(
    scenario: Scenario,
    cfg: &RunConfig,
    on_event: &mut dyn FnMut(&Event),
) -> Result<ScenarioRun, String> {
    let scene = scene_of(&scenario)?;
    run_in_scene(&scene, scenario, cfg, on_event)
}

/// As [`run_scenario`], in the scenario's `scene` built before ([`scene_of`]): runs of one
/// scenario through several pipelines build it once.
pub fn run_in_scene(
    scene: &Scene,
    scenario: Scenario,
    cfg: &RunConfig,
    on_event: &mut dyn FnMut(&Event),
) -> Result<ScenarioRun, String> {
    let mut spec = REGISTRY.load(&cfg.pipeline).map_err(|e| e.to_string())?;
    // Nobody attends an evaluation remotely, and many run side by side: no station.
    spec.without_kind(crate::actors::remote_station::KIND.spec.name);
    let world = Arc::new(World::in_scene(scenario.clone(), scene, cfg.pace)?);
    let env = world.env();
    let rx = env.events.subscribe_all();
    let mut rt = Runtime::start(REGISTRY, spec, env.clone(), cfg.faults.clone())
        .map_err(|e| e.to_string())?;
    let started_wall = env.events.wall();
    // The microphones end the run with the scenario; this bounds a pipeline without them.
    let limit = scenario.duration_s + END_GRACE_S;
    let mut events = Vec::new();
    let outcome = loop {
        if let Some(o) = rt.poll(Duration::from_millis(10)) {
            break o;
        }
        while let Ok(e) = rx.try_recv() {
            on_event(&e);
            events.push(e);
        }
        if env.now() > limit {
            break Outcome::DurationElapsed;
        }
    };
    let sim_s = env.now();
    let report = rt.report();
    rt.shutdown();
    while let Ok(e) = rx.try_recv() {
        on_event(&e);
        events.push(e);
    }
    let metrics = score(&scenario, &events);
    Ok(ScenarioRun {
        metrics,
        events,
        report,
        wall_s: env.events.wall(),
        started_wall,
        sim_s,
        outcome,
    })
}
