//! Shared helpers: a rendered meeting recording, pipeline files, runs with their events.

use avatar::actors::REGISTRY;
use avatar::audio::geometry::ArrayGeometry;
use avatar::bench::audio::ArrayPose;
use avatar::messages::events::{Event, EventKind};
use avatar::pipeline::{PipelineSpec, SourceText};
use avatar::runtime::simtime::Pace;
use avatar::runtime::{Env, Outcome, Runtime};
use avatar::sim::room::Room;
use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

/// A 4-channel recording of two people taking turns for `seconds`, rendered once per test run:
/// A at 60° and B at 200° (robot frame), RT60 0.3 s, with the fixture voices.
pub fn meeting_wav() -> PathBuf {
    static PATH: OnceLock<PathBuf> = OnceLock::new();
    PATH.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR"));
        let path = dir.join("meeting_4ch.wav");
        if path.is_file() {
            return path;
        }
        let speech =
            avatar::fixtures::clips("speech").expect("fixtures (run scripts/fetch-fixtures.sh)");
        let espeak: Vec<&Vec<f32>> = speech
            .iter()
            .filter(|(n, _)| n.starts_with("espeak"))
            .map(|(_, c)| c)
            .collect();
        let g = ArrayGeometry::preset("respeaker4").unwrap();
        let room = Room::new([6.0, 5.0, 3.0], 0.3, 16000);
        let pose = ArrayPose {
            center: [3.0, 2.5, 0.5],
            heading_deg: 0.0,
        };
        let mics = pose.mics(&g);
        let fs = 16000usize;
        let total = 12 * fs;
        let mut mix = vec![vec![0.0f32; total]; 4];
        let mut t = fs / 2;
        let mut k = 0;
        while t < total {
            let az = if k % 2 == 0 { 60.0 } else { 200.0 };
            let clip = espeak[k % espeak.len()];
            let r = room.render(clip, pose.point(az, 1.5, 1.2), &mics, k as u64);
            for (ch, x) in mix.iter_mut().zip(&r) {
                for (i, v) in x.iter().enumerate() {
                    if t + i < total {
                        ch[t + i] += v;
                    }
                }
            }
            t += clip.len() + fs / 2;
            k += 1;
        }
        let tmp = dir.join("meeting_4ch.wav.tmp");
        avatar::audio::wav::write_planar(&tmp, &mix, 16000).unwrap();
        std::fs::rename(&tmp, &path).unwrap();
        path
    })
    .clone()
}

/// The audio chain, the state model and a simulated base, reading `wav` in real time.
pub fn chain(wav: &Path, supervision: &str) -> String {
    format!(
        r#"{supervision}
[actor.mic]
kind = "mic_capture"
[actor.mic.params]
source = "wav"
path = "{wav}"
pace = "realtime"

[actor.vad]
kind = "vad"

[actor.tdoa]
kind = "tdoa"

[actor.clusterer]
kind = "clusterer"

[actor.rules]
kind = "rule_gate"

[actor.fsm]
kind = "attention_fsm"

[actor.base]
kind = "base_driver"
[actor.base.params]
port = "sim"

[[edge]]
from = "mic.audio"
to = "vad.audio"
capacity = 16

[[edge]]
from = "mic.audio"
to = "tdoa.audio"
capacity = 64

[[edge]]
from = "vad.voice"
to = "tdoa.voice"
capacity = 128

[[edge]]
from = "base.heading"
to = "tdoa.heading"
capacity = 64

[[edge]]
from = "tdoa.doa"
to = "clusterer.doa"

[[edge]]
from = "clusterer.clustered"
to = "rules.clustered"

[[edge]]
from = "rules.qualified"
to = "fsm.qualified"

[[edge]]
from = "base.heading"
to = "fsm.heading"
capacity = 64

[[edge]]
from = "fsm.turn"
to = "base.turn"
"#,
        wav = wav.display()
    )
}

pub const ACTORS: [&str; 7] = ["mic", "vad", "tdoa", "clusterer", "rules", "fsm", "base"];

pub fn parse(text: &str) -> PipelineSpec {
    REGISTRY
        .parse(&SourceText::new("test.toml", text))
        .unwrap_or_else(|e| panic!("{e}"))
}

/// A running pipeline and every event it has produced so far.
pub struct Run {
    pub rt: Runtime,
    rx: crossbeam_channel::Receiver<Event>,
    pub events: Vec<Event>,
    /// The base of a run [`Run::start`] put on the real-time clock, kept (and alone) until the
    /// runtime has stopped.
    real_time: Option<RealTimeBase>,
}

impl Run {
    /// `spec` on the real-time clock, with a simulated base.
    pub fn start(spec: PipelineSpec, faults: Vec<avatar::pipeline::FaultSpec>) -> Run {
        let base = env_with_sim_base();
        let mut run = Run::start_in(spec, faults, base.env.clone());
        run.real_time = Some(base);
        run
    }

    pub fn start_in(
        spec: PipelineSpec,
        faults: Vec<avatar::pipeline::FaultSpec>,
        env: Arc<Env>,
    ) -> Run {
        Run::start_with(REGISTRY, spec, faults, env)
    }

    /// As [`Run::start_in`], with the actor kinds of `registry`.
    pub fn start_with(
        registry: avatar::runtime::Registry,
        spec: PipelineSpec,
        faults: Vec<avatar::pipeline::FaultSpec>,
        env: Arc<Env>,
    ) -> Run {
        let rx = env.events.subscribe_all();
        let rt =
            Runtime::start(registry, spec, env.clone(), faults).unwrap_or_else(|e| panic!("{e}"));
        Run {
            rt,
            rx,
            events: Vec::new(),
            real_time: None,
        }
    }

    /// Polls the controller until `until` holds for the events so far, the run ends, or `limit`
    /// of wall time passes; calls `each` on every new event with the runtime at hand.
    pub fn drive(
        &mut self,
        limit: Duration,
        mut each: impl FnMut(&Event, &mut Runtime),
        until: impl Fn(&[Event]) -> bool,
    ) -> Option<Outcome> {
        let deadline = Instant::now() + limit;
        while Instant::now() < deadline {
            let outcome = self.rt.poll(Duration::from_millis(5));
            while let Ok(e) = self.rx.try_recv() {
                each(&e, &mut self.rt);
                self.events.push(e);
            }
            if outcome.is_some() {
                return outcome;
            }
            if until(&self.events) {
                return None;
            }
        }
        None
    }

    pub fn finish(mut self) -> Vec<Event> {
        self.rt.shutdown();
        while let Ok(e) = self.rx.try_recv() {
            self.events.push(e);
        }
        self.events
    }
}

/// The first command the simulated base received at or after simulated time `t` that `pred`
/// accepts. The base logs what it reads every 20 ms of its clock: this waits up to 5 s of wall
/// time for it (a bound for a stuck test, not a measurement).
pub fn command_after(
    sim: &avatar::sim::kobuki::SimKobuki,
    t: f64,
    pred: impl Fn(&avatar::base::kobuki::BaseControl) -> bool,
) -> Option<(f64, avatar::base::kobuki::BaseControl)> {
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        let found = sim
            .commands()
            .into_iter()
            .find(|(at, c)| *at >= t && pred(c));
        if found.is_some() || Instant::now() > deadline {
            return found;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Whether the simulated base ends up told to stand still: its last command read is a zero
/// speed, and its model took it. Waits up to 5 s of wall time for the base to read its line.
pub fn left_still(sim: &avatar::sim::kobuki::SimKobuki) -> bool {
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        let last_is_zero = sim
            .commands()
            .last()
            .is_some_and(|(_, c)| c.speed_mm_s == 0);
        if last_is_zero && sim.model().1.command_dps == 0.0 {
            return true;
        }
        if Instant::now() > deadline {
            return false;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// The reason of every `base_stop`, in order, as the log writes it.
pub fn stop_reasons(events: &[Event]) -> Vec<String> {
    events
        .iter()
        .filter_map(|e| match &e.kind {
            EventKind::BaseStop { reason, .. } => Some(
                serde_json::to_value(reason)
                    .unwrap()
                    .as_str()
                    .unwrap()
                    .to_string(),
            ),
            _ => None,
        })
        .collect()
}

pub fn of<'a>(events: &'a [Event], actor: &str, kind: &str) -> Vec<&'a Event> {
    events
        .iter()
        .filter(|e| e.actor == actor && e.name() == kind)
        .collect()
}

/// A simulated base on a pty and the real-time clock, in an environment that provides it
/// (`port = "sim"`), for a test to watch. It runs alone while it lives ([`real_time_alone`]):
/// beside simulated meetings on both cores its turns could starve past a test's wall-clock
/// limits.
pub struct RealTimeBase {
    pub env: Arc<Env>,
    pub sim: Arc<avatar::sim::kobuki::SimKobuki>,
    _alone: std::sync::RwLockWriteGuard<'static, ()>,
}

impl std::ops::Deref for RealTimeBase {
    type Target = avatar::sim::kobuki::SimKobuki;
    fn deref(&self) -> &Self::Target {
        &self.sim
    }
}

pub fn env_with_sim_base() -> RealTimeBase {
    let _alone = real_time_alone();
    let (env, sim) = avatar::sim::kobuki::standalone().unwrap();
    RealTimeBase { env, sim, _alone }
}

/// `pipelines/meeting.toml` started in the simulated meeting of `scenario` (a file of
/// fixtures/scenarios), on simulated time as fast as the CPU allows (each `poll` is a step).
pub fn sim_meeting(
    scenario: &str,
    faults: Vec<avatar::pipeline::FaultSpec>,
) -> (Run, Arc<avatar::sim::world::World>) {
    let (spec, world) = sim_world(scenario);
    let env = world.env();
    (Run::start_in(spec, faults, env), world)
}

/// `pipelines/meeting.toml` and the world of `scenario` (a file of fixtures/scenarios), on
/// simulated time as fast as the CPU allows, not yet started.
pub fn sim_world(scenario: &str) -> (PipelineSpec, Arc<avatar::sim::world::World>) {
    use avatar::sim::{scenario::Scenario, world::World};
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let spec = REGISTRY
        .load(&root.join("pipelines/meeting.toml"))
        .unwrap_or_else(|e| panic!("{e}"));
    let scenario = Scenario::load(&root.join("fixtures/scenarios").join(scenario))
        .unwrap_or_else(|e| panic!("{e}"));
    let geometry = ArrayGeometry::preset("respeaker4").unwrap();
    let world = Arc::new(World::build(scenario, &geometry, Pace::Max).unwrap());
    (spec, world)
}

static WHOLE_PIPELINES: std::sync::RwLock<()> = std::sync::RwLock::new(());

/// A whole pipeline on real time (devices, the wall clock) runs alone: anything beside it on a
/// 2-core machine could starve it into drops. Hold the guard for the whole run.
pub fn real_time_alone() -> std::sync::RwLockWriteGuard<'static, ()> {
    WHOLE_PIPELINES.write().unwrap_or_else(|p| p.into_inner())
}

/// A whole pipeline on simulated time is immune to the machine's load, so such runs go side by
/// side, only never beside a real-time one. Hold the guard for the whole run.
pub fn simulated_beside_others() -> std::sync::RwLockReadGuard<'static, ()> {
    WHOLE_PIPELINES.read().unwrap_or_else(|p| p.into_inner())
}
