//! `avatar bench remote`: what the station's video costs: H.264 encoding time per 640x480
//! frame of a simulated meeting while the robot turns (the view changes every frame), its
//! share of one core at 15 and 10 frames a second, and the bitrate it reaches. Glass-to-glass
//! latency in a browser is not measured here yet.

use crate::audio::geometry::ArrayGeometry;
use crate::sim::audio::AudioScene;
use crate::sim::scenario::Scenario;
use crate::sim::video::VideoScene;
use crate::station::media::VideoEncoder;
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
    Ok(s)
}
