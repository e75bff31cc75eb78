//! `avatar bench remote`: what the station's media cost and give: H.264 encoding time per
//! 640x480 frame of a simulated meeting while the robot turns (the view changes every frame),
//! its share of one core at 15 and 10 frames a second, the bitrate it reaches; the beam's and
//! Opus's time per second of sound; and what the beam toward the talker gains over one mic in
//! simulated rooms. Glass-to-glass latency in a browser is not measured here yet.

use crate::audio::beam::Beamformer;
use crate::audio::geometry::ArrayGeometry;
use crate::bench::audio::ArrayPose;
use crate::sim::audio::AudioScene;
use crate::sim::room::{Rng, Room};
use crate::sim::scenario::Scenario;
use crate::sim::video::VideoScene;
use crate::station::media::VideoEncoder;
use crate::station::voice::VoiceEncoder;
use ndarray::Array2;
use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

/// 20 s of the demo meeting at 15 frames a second.
const FRAMES: usize = 300;
const FPS: f64 = 15.0;
/// The station's default bitrate (`video_bitrate_kbps`).
const BITRATE_BPS: u32 = 1_000_000;
/// The robot turns this fast through the clip, so no two frames are alike.
const TURN_DPS: f64 = 20.0;

pub fn run() -> Result<String, String> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/scenarios/demo.toml");
    let sc = Scenario::load(&path).map_err(|e| e.to_string())?;
    let geometry = ArrayGeometry::preset("respeaker4").expect("preset exists");
    let audio = AudioScene::build(&sc, &geometry)?;
    let video = VideoScene::build(&sc)?;
    let mut encoder = VideoEncoder::new(BITRATE_BPS, FPS as f32);
    let mut ms = Vec::with_capacity(FRAMES);
    let mut bytes = 0usize;
    for i in 0..FRAMES {
        let t = 2.0 + i as f64 / FPS;
        let frame = video.render(t, (t * TURN_DPS) % 360.0, &audio);
        let start = Instant::now();
        let encoded = encoder.encode(&frame, i == 0)?;
        ms.push(start.elapsed().as_secs_f64() * 1e3);
        bytes += encoded.map_or(0, |e| e.data.len());
    }
    ms.sort_by(f64::total_cmp);
    let median = ms[ms.len() / 2];
    let p95 = ms[ms.len() * 95 / 100];
    let kbps = bytes as f64 * 8.0 / (FRAMES as f64 / FPS) / 1e3;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Station video: H.264 (openh264) of {FRAMES} frames 640x480 of the demo meeting, the view turning {TURN_DPS}°/s, target {} kbit/s",
        BITRATE_BPS / 1000
    );
    let _ = writeln!(
        s,
        "  encode per frame: median {median:.2} ms, p95 {p95:.2} ms"
    );
    let _ = writeln!(
        s,
        "  share of one core (median): {:.1} % at 15 fps, {:.1} % at 10 fps",
        median * 15.0 / 10.0,
        median * 10.0 / 10.0
    );
    let _ = writeln!(s, "  bitrate reached at 15 fps: {kbps:.0} kbit/s");
    s.push_str(&sound(&geometry)?);
    Ok(s)
}

const FS: u32 = 16_000;
/// Placements of talker and interference per room.
const PLACEMENTS: usize = 12;

/// The room's sound to the viewer: its cost, and the beam's gain over mic 0 in SNR, with the
/// talker and the interference rendered apart so each passes the same (linear) beam.
fn sound(g: &ArrayGeometry) -> Result<String, String> {
    let speech = crate::fixtures::clips("speech")?;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Station sound: delay-and-sum beam toward the talker (4 mics), Opus 32 kbit/s, 20 ms packets"
    );
    // 10 s of the fixture voices one after another.
    let clip: Vec<f32> = speech
        .iter()
        .flat_map(|(_, c)| c.iter().copied())
        .take(FS as usize * 10)
        .collect();
    // The cost does not depend on what the channels hold.
    let samples = Array2::from_shape_fn((g.mics.len(), clip.len()), |(m, i)| {
        clip[(i + 37 * m) % clip.len()]
    });
    let mut beam = Beamformer::new(g.clone());
    let mut voice = VoiceEncoder::new(32_000);
    let start = Instant::now();
    for block in samples.axis_chunks_iter(ndarray::Axis(1), 320) {
        let beamed = beam.process(&block.to_owned(), FS, 60.0)?;
        voice.push(&beamed, FS)?;
    }
    let per_s = start.elapsed().as_secs_f64() * 1e3 / (clip.len() as f64 / FS as f64);
    let _ = writeln!(
        s,
        "  beam and Opus: {per_s:.2} ms per second of sound ({:.2} % of a core)",
        per_s / 10.0
    );
    let _ = writeln!(
        s,
        "  SNR gain over one mic, median of {PLACEMENTS} placements (talker 1-2 m away, interference elsewhere):"
    );
    let _ = writeln!(
        s,
        "  | RT60 | diffuse noise | a second talker 90-180° away |"
    );
    let _ = writeln!(s, "  |---|---|---|");
    let mut rng = Rng::new(16);
    for rt60 in [0.3, 0.6] {
        let room = Room::new([5.0, 4.0, 2.8], rt60, FS);
        let (mut diffuse, mut other) = (Vec::new(), Vec::new());
        for k in 0..PLACEMENTS {
            let pose = ArrayPose {
                center: [2.0 + 0.5 * rng.uniform(), 1.6 + 0.8 * rng.uniform(), 0.6],
                heading_deg: 360.0 * rng.uniform(),
            };
            let mics = pose.mics(g);
            let az = 360.0 * rng.uniform();
            let dist = 1.0 + rng.uniform();
            let near = room.render(&clip, pose.point(az, dist, 1.2), &mics, k as u64);
            let n = near[0].len();
            let noise = room.diffuse_noise(n, &mics, k as u64 + 100);
            let away = az + 90.0 + 90.0 * rng.uniform();
            let second: Vec<f32> = clip.iter().rev().copied().collect();
            let far = room.render(&second, pose.point(away, dist, 1.2), &mics, k as u64 + 200);
            diffuse.push(gain_db(g, &near, &noise, az)?);
            other.push(gain_db(g, &near, &far, az)?);
        }
        let _ = writeln!(
            s,
            "  | {rt60:.1} s | {:+.1} dB | {:+.1} dB |",
            median(&mut diffuse),
            median(&mut other)
        );
    }
    Ok(s)
}

fn median(x: &mut [f64]) -> f64 {
    x.sort_by(f64::total_cmp);
    x[x.len() / 2]
}

/// SNR of the beam toward `azimuth_deg` less SNR at mic 0, dB.
fn gain_db(
    g: &ArrayGeometry,
    talker: &[Vec<f32>],
    interference: &[Vec<f32>],
    azimuth_deg: f64,
) -> Result<f64, String> {
    let n = talker[0].len().min(interference[0].len());
    let beam_of = |x: &[Vec<f32>]| {
        let samples = Array2::from_shape_fn((x.len(), n), |(m, i)| x[m][i]);
        Beamformer::new(g.clone()).process(&samples, FS, azimuth_deg)
    };
    let power = |x: &[f32]| x.iter().map(|&v| (v as f64).powi(2)).sum::<f64>() / x.len() as f64;
    let one = power(&talker[0][..n]) / power(&interference[0][..n]);
    let beamed = power(&beam_of(talker)?) / power(&beam_of(interference)?);
    Ok(10.0 * (beamed / one).log10())
}
