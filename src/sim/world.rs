//! The simulated meeting: one scenario, one simulated time, and the devices that share them.
//!
//! A [`World`] holds the scenario, its [`SimTime`] (stepped by the run's controller, paced to
//! the wall clock or as fast as the CPU allows), the simulated Kobuki on an in-process line, and
//! the microphones' [`AudioScene`]; all are driven by the robot's current heading, read from the
//! simulated base. [`World::env`] makes a run environment that provides the world's devices (the
//! runtime's [`ProvidedDevices`]): `mic_capture` and `camera_capture` with `source = "sim"` and
//! `base_driver` with `port = "sim"` get them, each device thread a participant of simulated
//! time, and every capture time of the run is on it.

use super::audio::{AudioScene, SAMPLE_RATE};
use super::kobuki::{SimKobuki, SimKobukiConfig};
use super::scenario::Scenario;
use super::video::VideoScene;
use crate::audio::geometry::ArrayGeometry;
use crate::messages::{AudioFrame, Message};
use crate::runtime::Env;
use crate::runtime::behavior::SourceSender;
use crate::runtime::devices::{BasePort, DeviceError, ProvidedDevices, ProvidedSpeaker};
use crate::runtime::simtime::{Pace, SimTime};
use ndarray::Array2;
use std::sync::Arc;
use std::thread::JoinHandle;

pub struct World {
    pub scenario: Scenario,
    pub time: Arc<SimTime>,
    pub kobuki: Arc<SimKobuki>,
    pub audio: AudioScene,
    pub video: Arc<VideoScene>,
}

/// A scenario's sound and view, built once (most of the cost of starting a world): every run
/// of the scenario can start from it, each with its own clock, base and loudspeaker playback.
pub struct Scene {
    audio: AudioScene,
    video: Arc<VideoScene>,
}

impl Scene {
    pub fn build(scenario: &Scenario, geometry: &ArrayGeometry) -> Result<Scene, String> {
        Ok(Scene {
            audio: AudioScene::build(scenario, geometry)?,
            video: Arc::new(VideoScene::build(scenario)?),
        })
    }
}

impl World {
    /// Renders the scenario's sounds and starts its base; simulated time stays at 0 until the
    /// run's controller steps it.
    pub fn build(
        scenario: Scenario,
        geometry: &ArrayGeometry,
        pace: Pace,
    ) -> Result<World, String> {
        let scene = Scene::build(&scenario, geometry)?;
        World::in_scene(scenario, &scene, pace)
    }

    /// A world of `scenario` from its built `scene` (see [`Scene`]).
    pub fn in_scene(scenario: Scenario, scene: &Scene, pace: Pace) -> Result<World, String> {
        let time = SimTime::new(pace);
        let kobuki = Arc::new(SimKobuki::on_sim_time(
            SimKobukiConfig {
                start_heading_deg: scenario.start_heading_deg,
                ..Default::default()
            },
            &time,
        )?);
        Ok(World {
            scenario,
            time,
            kobuki,
            audio: scene.audio.for_another_run(),
            video: scene.video.clone(),
        })
    }

    /// A run environment whose devices are this world's.
    pub fn env(self: &Arc<Self>) -> Arc<Env> {
        Arc::new(Env::with_devices(self.devices()))
    }

    /// This world's devices, to wrap in devices of one's own.
    pub fn devices(self: &Arc<Self>) -> Arc<dyn ProvidedDevices> {
        Arc::new(WorldDevices(self.clone()))
    }

    /// The robot's true heading in its room frame at simulated time `t`.
    pub fn room_heading_at(&self, t: f64) -> f64 {
        self.scenario.room_azimuth(self.kobuki.heading_at(t).0)
    }
}

/// The robot's loudspeaker in the simulated room: what it is given plays from now on.
struct WorldSpeaker(Arc<World>);

impl ProvidedSpeaker for WorldSpeaker {
    fn play(&self, samples: &[f32], sample_rate: u32) -> Result<(), String> {
        if sample_rate != SAMPLE_RATE {
            return Err(format!(
                "the simulated loudspeaker plays {SAMPLE_RATE} Hz, not {sample_rate} Hz: give the \
                 loudspeaker sample_rate = {SAMPLE_RATE}"
            ));
        }
        let now = (self.0.time.now() * SAMPLE_RATE as f64).ceil() as usize;
        self.0.audio.play_live(now, samples);
        Ok(())
    }
}

/// The world's devices, as a run sees them.
struct WorldDevices(Arc<World>);

fn failed(role: &'static str, e: std::io::Error) -> DeviceError {
    DeviceError::Failed {
        role,
        message: e.to_string(),
    }
}

impl ProvidedDevices for WorldDevices {
    /// Blocks of the world's audio, each sent when simulated time reaches its end, from the
    /// simulated time the thread starts at (so a restart goes on where time is).
    fn spawn_microphones(
        &self,
        block_s: f64,
        sender: SourceSender,
    ) -> Result<JoinHandle<()>, DeviceError> {
        let world = self.0.clone();
        let block = ((block_s * SAMPLE_RATE as f64).round() as usize).max(1);
        let participant = world.time.join("microphones");
        std::thread::Builder::new()
            .name("mic-sim".into())
            .spawn(move || {
                let fs = SAMPLE_RATE as f64;
                let closed = || sender.is_closed();
                let mut k = (participant.now() * fs) as usize / block;
                let end = (world.scenario.duration_s * fs) as usize;
                while !sender.is_closed() {
                    let n0 = k * block;
                    if n0 >= end {
                        sender.finish();
                        return;
                    }
                    let (t0, t1) = (n0 as f64 / fs, (n0 + block) as f64 / fs);
                    if !participant.wait_until(t1, &closed) {
                        return;
                    }
                    let (h0, rate) = world.kobuki.heading_at(t0);
                    let (h1, _) = world.kobuki.heading_at(t1);
                    let planar = world.audio.render(n0, block, h0, h1, rate);
                    let samples =
                        Array2::from_shape_fn((planar.len(), block), |(m, i)| planar[m][i]);
                    sender.send(Message::Audio(AudioFrame {
                        t: t0,
                        sample_rate: SAMPLE_RATE,
                        samples: Arc::new(samples),
                        reference: Some(world.audio.played(n0, block).into()),
                    }));
                    k += 1;
                }
            })
            .map_err(|e| failed("microphones", e))
    }

    /// The world's view at `fps`, rendered at the base's true heading.
    fn spawn_camera(&self, fps: f64, sender: SourceSender) -> Result<JoinHandle<()>, DeviceError> {
        let world = self.0.clone();
        let participant = world.time.join("camera");
        std::thread::Builder::new()
            .name("camera-sim".into())
            .spawn(move || {
                let period = 1.0 / fps;
                let closed = || sender.is_closed();
                let mut k = (participant.now() / period).ceil() as u64;
                while !sender.is_closed() {
                    let t = k as f64 * period;
                    if t >= world.scenario.duration_s {
                        return;
                    }
                    if !participant.wait_until(t, &closed) {
                        return;
                    }
                    let (heading, _) = world.kobuki.heading_at(t);
                    sender.send(Message::Frame(world.video.render(t, heading, &world.audio)));
                    k += 1;
                }
            })
            .map_err(|e| failed("camera", e))
    }

    fn base_port(&self) -> Result<BasePort, DeviceError> {
        Ok(self.0.kobuki.port())
    }

    fn loudspeaker(&self) -> Result<Arc<dyn ProvidedSpeaker>, DeviceError> {
        Ok(Arc::new(WorldSpeaker(self.0.clone())))
    }

    fn now(&self) -> f64 {
        self.0.time.now()
    }

    fn sim_time(&self) -> Option<Arc<SimTime>> {
        Some(self.0.time.clone())
    }
}
