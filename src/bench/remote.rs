//! `avatar bench remote`: what the station's media cost and give: H.264 encoding time per
//! 640x480 frame of a simulated meeting while the robot turns (the view changes every frame),
//! its share of one core at 15 and 10 frames a second, the bitrate it reaches; the beam's and
//! Opus's time per second of sound; and what the beam toward the talker gains over one mic in
//! simulated rooms; and, with the demo meeting running and a real browser watching, the video's
//! glass-to-glass latency and the CPU the station and the whole pipeline take.

use crate::audio::beam::Beamformer;
use crate::audio::geometry::ArrayGeometry;
use crate::bench::audio::ArrayPose;
use crate::bench::median;
use crate::runtime::stats::thread_cpu_time;
use crate::sim::audio::AudioScene;
use crate::sim::room::{Rng, Room};
use crate::sim::scenario::Scenario;
use crate::sim::video::VideoScene;
use crate::station::media::VideoEncoder;
use crate::station::voice::VoiceEncoder;
use ndarray::Array2;
use openh264::encoder::Complexity;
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
    // The station's encoder and openh264's default, on the same frames in turn, so the
    // machine's load weighs on both alike; CPU time of this thread, not wall time.
    let mut encoders = [
        VideoEncoder::new(BITRATE_BPS, FPS as f32),
        VideoEncoder::with_complexity(BITRATE_BPS, FPS as f32, Complexity::Medium),
    ];
    let mut ms = [Vec::with_capacity(FRAMES), Vec::with_capacity(FRAMES)];
    let mut bytes = [0usize; 2];
    for i in 0..FRAMES {
        let t = 2.0 + i as f64 / FPS;
        let frame = video.render(t, (t * TURN_DPS) % 360.0, &audio);
        for (k, encoder) in encoders.iter_mut().enumerate() {
            let start = thread_cpu_time();
            let encoded = encoder.encode(&frame, i == 0)?;
            ms[k].push((thread_cpu_time() - start).as_secs_f64() * 1e3);
            bytes[k] += encoded.map_or(0, |e| e.data.len());
        }
    }
    for m in &mut ms {
        m.sort_by(f64::total_cmp);
    }
    let median = ms[0][FRAMES / 2];
    let p95 = ms[0][FRAMES * 95 / 100];
    let kbps = |b: usize| b as f64 * 8.0 / (FRAMES as f64 / FPS) / 1e3;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Station video: H.264 (openh264) of {FRAMES} frames 640x480 of the demo meeting, the view turning {TURN_DPS}°/s, target {} kbit/s",
        BITRATE_BPS / 1000
    );
    let _ = writeln!(
        s,
        "  encode per frame (openh264's low complexity, the station's): median {median:.2} ms CPU, p95 {p95:.2} ms"
    );
    let _ = writeln!(
        s,
        "  the same frames at its default, medium complexity: median {:.2} ms, {:.0} kbit/s",
        ms[1][FRAMES / 2],
        kbps(bytes[1])
    );
    let _ = writeln!(
        s,
        "  share of one core (median): {:.1} % at 15 fps, {:.1} % at 10 fps",
        median * 15.0 / 10.0,
        median * 10.0 / 10.0
    );
    let _ = writeln!(
        s,
        "  bitrate reached at 15 fps: {:.0} kbit/s",
        kbps(bytes[0])
    );
    s.push_str(&sound(&geometry)?);
    s.push_str(&watched()?);
    Ok(s)
}

/// Frames whose latency the browser reads: 20 s at 15 fps.
const LATENCY_FRAMES: usize = 300;

/// `avatar run` of the demo meeting, its camera at 15 fps stamping the wall clock into each
/// frame, watched by chromium (`tests/browser/latency.py`); the CPU of the run's threads over
/// the time the browser reads, by what they belong to.
fn watched() -> Result<String, String> {
    use std::io::{BufRead, BufReader};
    use std::process::{Command, Stdio};
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Station watched in chromium (headless, loopback), the demo meeting at 15 fps, {LATENCY_FRAMES} frames:"
    );
    if !Path::new("/usr/bin/chromium").exists() {
        let _ = writeln!(
            s,
            "  not measured: no /usr/bin/chromium (scripts/setup.sh installs it)"
        );
        return Ok(s);
    }
    let text = std::fs::read_to_string(root.join("pipelines/meeting.toml"))
        .map_err(|e| format!("pipelines/meeting.toml: {e}"))?;
    let camera = "kind = \"camera_capture\"\nrate_hz = 10\n[actor.camera.params]\n";
    if !text.contains(camera) {
        return Err("pipelines/meeting.toml's camera is no longer at 10 fps".into());
    }
    let pipeline =
        std::env::temp_dir().join(format!("avatar-bench-remote-{}.toml", std::process::id()));
    std::fs::write(
        &pipeline,
        text.replace(
            camera,
            "kind = \"camera_capture\"\nrate_hz = 15\n[actor.camera.params]\nstamp_wall_clock = true\n",
        ),
    )
    .map_err(|e| e.to_string())?;
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let mut run = Command::new(exe)
        .arg("run")
        .arg(&pipeline)
        .args(["--no-reload", "--duration", "120"])
        .env("RUST_LOG", "avatar=warn")
        .current_dir(root)
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .map_err(|e| format!("cannot start avatar run: {e}"))?;
    let mut stderr = BufReader::new(run.stderr.take().expect("piped"));
    let mut url = None;
    let mut line = String::new();
    while url.is_none() && stderr.read_line(&mut line).unwrap_or(0) > 0 {
        url = line.trim().strip_prefix("remote: ").map(str::to_string);
        line.clear();
    }
    let drain = std::thread::spawn(move || std::io::copy(&mut stderr, &mut std::io::sink()));
    let measured = match url {
        Some(url) => measure_watched(run.id(), &url, root),
        None => Err("the run printed no remote: line".into()),
    };
    let _ = run.kill();
    let _ = run.wait();
    let _ = drain.join();
    let _ = std::fs::remove_file(&pipeline);
    let (mut latencies, cpu) = measured?;
    let n = latencies.len();
    let p95 = {
        latencies.sort_by(f64::total_cmp);
        latencies[n * 95 / 100]
    };
    let _ = writeln!(
        s,
        "  glass-to-glass (camera hand-off to the browser's display): median {:.0} ms, p95 {p95:.0} ms",
        median(&mut latencies)
    );
    for (group, share) in cpu {
        let _ = writeln!(s, "  CPU, {group}: {share:.1} % of one core");
    }
    Ok(s)
}

type CpuShares = Vec<(&'static str, f64)>;

/// Runs the browser against `url`; the latencies it read and the CPU of process `pid`'s
/// threads meanwhile.
fn measure_watched(pid: u32, url: &str, root: &Path) -> Result<(Vec<f64>, CpuShares), String> {
    let before = thread_ticks(pid);
    let start = Instant::now();
    let out = std::process::Command::new("python3")
        .arg(root.join("tests/browser/latency.py"))
        .arg(url)
        .arg(LATENCY_FRAMES.to_string())
        .output()
        .map_err(|e| format!("cannot run python3: {e}"))?;
    let wall = start.elapsed().as_secs_f64();
    let after = thread_ticks(pid);
    if !out.status.success() {
        return Err(format!(
            "the browser side failed: {}",
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    let shown: serde_json::Value = serde_json::from_slice(&out.stdout)
        .map_err(|e| format!("latency.py printed no JSON: {e}"))?;
    let latencies: Vec<f64> = shown["latencies_ms"]
        .as_array()
        .map(|a| a.iter().filter_map(|v| v.as_f64()).collect())
        .unwrap_or_default();
    if latencies.is_empty() {
        return Err("the browser read no stamped frame".into());
    }
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    let mut groups: Vec<(&'static str, f64)> = Vec::new();
    for (tid, (name, ticks)) in &after {
        let used = ticks - before.get(tid).map_or(0, |(_, t)| *t);
        let group = thread_group(name);
        match groups.iter_mut().find(|(g, _)| *g == group) {
            Some((_, total)) => *total += used as f64,
            None => groups.push((group, used as f64)),
        }
    }
    let mut shares: CpuShares = groups
        .into_iter()
        .map(|(g, ticks)| (g, ticks / hz / wall * 100.0))
        .collect();
    let pipeline: f64 = shares
        .iter()
        .filter(|(g, _)| *g != SIMULATOR)
        .map(|(_, v)| v)
        .sum();
    shares.sort_by(|a, b| a.0.cmp(b.0));
    shares.push((
        "the whole pipeline with the station (all but the simulator)",
        pipeline,
    ));
    Ok((latencies, shares))
}

const SIMULATOR: &str = "the simulated room, camera and base";

/// What a thread of a simulated run belongs to, by the name it was given.
fn thread_group(name: &str) -> &'static str {
    if name == "avatar:remote" || name.starts_with("remote-") || name.starts_with("actix-server") {
        "the station (its actor, HTTP and media threads)"
    } else if name.ends_with("-sim") || name.starts_with("sim-") {
        SIMULATOR
    } else {
        "the other actors and the runtime"
    }
}

/// CPU ticks (user + system) of each thread of `pid`, by thread id, with its name.
fn thread_ticks(pid: u32) -> std::collections::HashMap<u64, (String, u64)> {
    let mut out = std::collections::HashMap::new();
    let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return out;
    };
    for task in tasks.flatten() {
        let Ok(stat) = std::fs::read_to_string(task.path().join("stat")) else {
            continue;
        };
        // "tid (name) state ...": the name may hold spaces, so split after its last ')'.
        let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else {
            continue;
        };
        let name = stat[open + 1..close].to_string();
        let fields: Vec<&str> = stat[close + 2..].split(' ').collect();
        // utime and stime are fields 14 and 15 of stat, 12 and 13 after the name and state.
        let ticks = fields
            .get(11)
            .and_then(|u| u.parse::<u64>().ok())
            .unwrap_or(0)
            + fields
                .get(12)
                .and_then(|s| s.parse::<u64>().ok())
                .unwrap_or(0);
        if let Ok(tid) = stat[..open].trim().parse::<u64>() {
            out.insert(tid, (name, ticks));
        }
    }
    out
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
        "Station sound: superdirective beam toward the talker (4 mics, MVDR against a diffuse field), Opus 32 kbit/s, 20 ms packets"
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
