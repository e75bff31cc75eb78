//! The robot's own device paths, without its hardware: `pipelines/robot.toml` run by the real
//! binary, its ALSA microphones a capture PCM of alsa-lib's `file` plugin (an `.asoundrc` written
//! here) reading a recorded 4-channel meeting from a FIFO at the recording's pace, its camera a
//! video file read through OpenCV videoio, its Kobuki a simulated one on a pseudo-terminal.

use crate::support::meeting_wav;
use avatar::angles::wrap_delta;
use std::io::Write;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

/// Seconds of the recording played (all of it).
const RECORDING_S: f64 = 12.0;

/// The ALSA configuration the robot reads from `$HOME/.asoundrc`: a capture PCM whose samples
/// come from `fifo` (raw S32_LE, 4 channels), timed by the `null` plugin under it.
fn asoundrc(fifo: &Path) -> String {
    format!(
        r#"pcm.meeting_recording {{
    type file
    slave.pcm "null"
    file "/dev/null"
    infile "{}"
    format "raw"
}}
"#,
        fifo.display()
    )
}

/// Writes the recording into `fifo` as the microphones would deliver it: 20 ms at a time, in
/// real time. Opening blocks until the robot's ALSA plugin opens the other end.
fn feed(fifo: std::path::PathBuf, channels: Vec<Vec<f32>>) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let mut f = std::fs::OpenOptions::new().write(true).open(&fifo).unwrap();
        let block = 320;
        let started = Instant::now();
        let frames = channels[0].len();
        let mut bytes = Vec::with_capacity(block * 16);
        for (k, start) in (0..frames).step_by(block).enumerate() {
            bytes.clear();
            for i in start..(start + block).min(frames) {
                for ch in &channels {
                    let v = (ch[i].clamp(-1.0, 1.0) as f64 * i32::MAX as f64) as i32;
                    bytes.extend_from_slice(&v.to_le_bytes());
                }
            }
            let due = Duration::from_secs_f64((k as f64) * block as f64 / 16_000.0);
            if let Some(wait) = due.checked_sub(started.elapsed()) {
                std::thread::sleep(wait);
            }
            if f.write_all(&bytes).is_err() {
                return; // the robot stopped reading
            }
        }
    })
}

/// A video file of a face in front of the robot, through ffmpeg (installed by setup.sh).
fn face_video(dir: &Path) -> std::path::PathBuf {
    let photo = avatar::fixtures::path("faces/grace_hopper.jpg").unwrap();
    let out = dir.join("camera.avi");
    let status = Command::new("ffmpeg")
        .args(["-nostdin", "-loglevel", "error", "-y", "-loop", "1", "-i"])
        .arg(&photo)
        .args(["-t", &RECORDING_S.to_string(), "-r", "10"])
        .args([
            "-vf",
            "scale=480:480,pad=640:480:80:0",
            "-c:v",
            "mjpeg",
            "-q:v",
            "4",
        ])
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success(), "ffmpeg could not make the camera's video");
    out
}

/// `pipelines/robot.toml` with its four devices replaced by the stand-ins (the loudspeaker by
/// ALSA's null device), nothing else.
fn robot_pipeline(video: &Path, port: &str) -> String {
    let text = std::fs::read_to_string("pipelines/robot.toml").unwrap();
    let replace = |text: String, from: &str, to: &str| {
        assert!(text.contains(from), "robot.toml no longer says {from}");
        text.replace(from, to)
    };
    let text = replace(
        text,
        "device = \"plughw:CARD=seeed4micvoicec,DEV=0\"",
        "device = \"meeting_recording\"",
    );
    let text = replace(
        text,
        "source = \"v4l2\"\ndevice = \"/dev/video0\"\nwidth = 640\nheight = 480",
        &format!("source = \"file\"\npath = \"{}\"", video.display()),
    );
    let text = replace(
        text,
        "sink = \"alsa\"\ndevice = \"default\"",
        "sink = \"alsa\"\ndevice = \"null\"",
    );
    replace(
        text,
        "port = \"/dev/kobuki\"",
        &format!("port = \"{port}\""),
    )
}

#[test]
fn robot_toml_runs_a_recorded_meeting_end_to_end_on_alsa_a_video_file_and_a_serial_kobuki() {
    let _alone = crate::support::real_time_alone();
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("mics.raw");
    let c_path = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: mkfifo reads a NUL-terminated path we own.
    assert_eq!(unsafe { libc::mkfifo(c_path.as_ptr(), 0o600) }, 0);
    std::fs::write(dir.path().join(".asoundrc"), asoundrc(&fifo)).unwrap();
    let recording = avatar::audio::wav::read_planar(&meeting_wav()).unwrap();
    let feeder = feed(fifo.clone(), recording.channels);
    let video = face_video(dir.path());
    let (_env, kobuki) = avatar::sim::kobuki::standalone().unwrap();
    let pipeline = dir.path().join("robot.toml");
    std::fs::write(
        &pipeline,
        robot_pipeline(
            &video,
            kobuki.pty_path().expect("a standalone base is on a pty"),
        ),
    )
    .unwrap();
    let events = dir.path().join("events.jsonl");
    let out = Command::new(env!("CARGO_BIN_EXE_avatar"))
        .arg("run")
        .arg(&pipeline)
        .arg("--events")
        .arg(&events)
        .args(["--duration", &RECORDING_S.to_string(), "--no-reload"])
        .env("HOME", dir.path())
        .env("RUST_LOG", "avatar=warn")
        .output()
        .unwrap();
    feeder.join().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let log: Vec<serde_json::Value> = std::fs::read_to_string(&events)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let named = |name: &'static str| log.iter().filter(move |e| e["event"] == name);
    assert_eq!(
        named("started").count(),
        12,
        "every actor of robot.toml started"
    );
    // The station gives out its address and token once, on standard error, and only there.
    let stderr = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<&str> = stderr
        .lines()
        .filter(|l| l.starts_with("remote: "))
        .collect();
    assert_eq!(lines.len(), 1, "{stderr}");
    let token = lines[0]
        .strip_prefix("remote: http://127.0.0.1:8640/?token=")
        .unwrap_or_else(|| panic!("{}", lines[0]));
    assert!(token.len() >= 16, "{token}");
    assert!(
        !std::fs::read_to_string(&events).unwrap().contains(token),
        "the token is in the event log"
    );
    assert_eq!(
        named("crashed").count(),
        0,
        "{:?}",
        named("crashed").collect::<Vec<_>>()
    );
    // The microphones: the recording's talkers are at 60° and 200°, in turn from 0.5 s, in four
    // turns of about 3 s: an estimate a second while each lasts. Those made while the base is
    // still are judged; how many of them there are depends on when the base turns (a turn per
    // talker), not on the hearing, so each turn of speech must give one.
    assert!(
        named("doa").count() >= 8,
        "{} DOAs in 12 s of speech",
        named("doa").count()
    );
    let doas: Vec<f64> = named("doa")
        .filter(|e| e["while_turning"] == false)
        .map(|e| e["robot_deg"].as_f64().unwrap())
        .collect();
    assert!(
        doas.len() >= 4,
        "{} DOAs while the base was still",
        doas.len()
    );
    let near_a_talker = doas
        .iter()
        .filter(|&&d| wrap_delta(d, 60.0).abs() < 15.0 || wrap_delta(d, 200.0).abs() < 15.0)
        .count();
    assert!(
        near_a_talker * 10 >= doas.len() * 7,
        "{near_a_talker} of {} DOAs near a talker",
        doas.len()
    );
    // The first turn is to the first talker, and it went over the serial line.
    let first_turn = named("turn_command").next().expect("a turn");
    assert!(
        wrap_delta(first_turn["target_deg"].as_f64().unwrap(), 60.0).abs() < 10.0,
        "{first_turn}"
    );
    assert!(
        kobuki.commands().iter().any(|(_, c)| c.speed_mm_s != 0),
        "the Kobuki was told to turn"
    );
    assert!(
        named("heading").count() >= 50,
        "the Kobuki's feedback came back"
    );
    // The camera: the face of the video is found.
    assert!(
        named("faces").filter(|e| e["count"] == 1).count() >= 50,
        "the face in the video was found"
    );
    assert_eq!(named("overrun").count(), 0);
    // And the run ended with the base stopped.
    assert!(named("motors_stopped").any(|e| e["why"] == "shutdown"));
}
