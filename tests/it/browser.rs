//! The remote station's page in a real browser: `avatar run` in the demo meeting, paced to the
//! wall clock as a person would watch it; Debian's chromium, headless, driven by Playwright
//! (`tests/browser/station.py`, installed by `scripts/setup.sh`), opens the address the run
//! prints, watches the video (WHEP, H.264) and hears the room (Opus), talks into its fake
//! microphone (WHIP: a fixture voice, looped) and clicks the polar plot. Ground truth is the
//! browser's own counts of what it decoded, received and sent, the fixture voice, the click's
//! direction and the run's own event log and loudspeaker recording: a remote turn command
//! there, the simulated base stopping within ±2° of it, and the voice out of the loudspeaker.

use avatar::messages::TurnSource;
use avatar::messages::events::{Event, EventKind};
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

/// A room direction the demo's robot does not face by itself early on.
const CLICKED_DEG: f64 = 120.0;
/// What the fake microphone says: a real voice, 1.4 s, 16 kHz.
const VOICE: &str = "fixtures/cache/speech/alsa_front_center.wav";
/// When the run kills the station, well after the page has done the rest.
const KILLED_AT_S: f64 = 40.0;
/// Chromium's Opus packets: 20 ms each.
const PACKET_S: f64 = 0.02;

/// RMS of each 20 ms of 16 kHz samples.
fn envelope(samples: &[f32]) -> Vec<f64> {
    samples
        .chunks_exact(320)
        .map(|c| (c.iter().map(|&x| (x as f64).powi(2)).sum::<f64>() / 320.0).sqrt())
        .collect()
}

/// How much `heard` sounds like `said` looped: per 4 s of it, the best Pearson correlation of
/// its envelope with the looped `said`'s over every offset of the loop (the loop starts again
/// when the microphone does), and the median of those: near 1 when `heard` is `said` over and
/// over, near 0 for other sound.
fn loop_likeness(heard: &[f32], said: &[f32]) -> f64 {
    let mut each: Vec<f64> = heard
        .chunks(4 * 16_000)
        .filter(|c| c.len() == 4 * 16_000)
        .map(|c| best_loop_correlation(c, said))
        .collect();
    each.sort_by(f64::total_cmp);
    each.get(each.len() / 2).copied().unwrap_or(0.0)
}

fn best_loop_correlation(heard: &[f32], said: &[f32]) -> f64 {
    let (h, s) = (envelope(heard), envelope(said));
    let pearson = |a: &[f64], b: &[f64]| {
        let n = a.len() as f64;
        let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
        let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
        let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
        let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
        cov / (va * vb).sqrt().max(1e-12)
    };
    (0..s.len())
        .map(|offset| {
            let looped: Vec<f64> = (0..h.len()).map(|i| s[(i + offset) % s.len()]).collect();
            pearson(&h, &looped)
        })
        .fold(f64::MIN, f64::max)
}

#[test]
fn chromium_shows_the_video_and_a_click_on_the_polar_plot_turns_the_simulated_robot_there() {
    let _beside = crate::support::simulated_beside_others();
    assert!(
        Path::new("/usr/bin/chromium").exists(),
        "no /usr/bin/chromium: run scripts/setup.sh (make test does)"
    );
    let dir = tempfile::tempdir().unwrap();
    let events = dir.path().join("events.jsonl");
    // meeting.toml with its camera at 15 frames a second (10 there): 100 frames must fit in 15 s
    // with the connection's setup.
    let pipeline = dir.path().join("meeting.toml");
    let text = std::fs::read_to_string("pipelines/meeting.toml").unwrap();
    let camera = "kind = \"camera_capture\"\nrate_hz = 10";
    assert!(
        text.contains(camera),
        "meeting.toml's camera no longer says {camera}"
    );
    let played = dir.path().join("loudspeaker.wav");
    let speaker = "[actor.speaker.params]\n";
    assert!(text.contains(speaker), "meeting.toml has no loudspeaker");
    std::fs::write(
        &pipeline,
        text.replace(camera, "kind = \"camera_capture\"\nrate_hz = 15")
            .replace(
                speaker,
                &format!("{speaker}record = \"{}\"\n", played.display()),
            ),
    )
    .unwrap();
    let mut run = Command::new(env!("CARGO_BIN_EXE_avatar"))
        .arg("run")
        .arg(&pipeline)
        .args(["--no-reload", "--duration", "75"])
        .args(["--fault", &format!("kill:remote@{KILLED_AT_S}s")])
        .arg("--events")
        .arg(&events)
        .env("RUST_LOG", "avatar=warn")
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let mut stderr = BufReader::new(run.stderr.take().unwrap());
    let mut url = None;
    let mut line = String::new();
    while url.is_none() && stderr.read_line(&mut line).unwrap() > 0 {
        url = line.trim().strip_prefix("remote: ").map(str::to_string);
        line.clear();
    }
    let url = url.expect("the run printed no remote: line");
    // The rest of standard error must not fill its pipe while the browser works.
    let drain = std::thread::spawn(move || std::io::copy(&mut stderr, &mut std::io::sink()));
    let screenshot = Path::new(env!("CARGO_TARGET_TMPDIR")).join("remote-station.png");
    let browser = Command::new("python3")
        .arg("tests/browser/station.py")
        .arg(&url)
        .arg(CLICKED_DEG.to_string())
        .arg(&screenshot)
        .arg(VOICE)
        .output()
        .unwrap();
    // SAFETY: signalling our own child by its pid.
    unsafe { libc::kill(run.id() as i32, libc::SIGINT) };
    let status = run.wait_timeout_or_kill(Duration::from_secs(20));
    let _ = drain.join();
    assert!(
        browser.status.success(),
        "the browser side failed: {}\n{}",
        String::from_utf8_lossy(&browser.stdout),
        String::from_utf8_lossy(&browser.stderr)
    );
    let shown: serde_json::Value =
        serde_json::from_slice(&browser.stdout).expect("one JSON line from station.py");
    eprintln!("what the page showed: {shown}");
    assert_eq!(shown["page_errors"], serde_json::json!([]), "{shown}");
    assert_eq!(shown["error"], "", "{shown}");
    let decoded = shown["frames_decoded"].as_u64().unwrap();
    assert!(
        decoded >= 100,
        "the browser decoded {decoded} frames in 15 s: {shown}"
    );
    assert_eq!(
        shown["video_size"],
        serde_json::json!([640, 480]),
        "{shown}"
    );
    assert!(status, "the run did not end on Ctrl-C");
    assert!(screenshot.is_file());
    // The station killed: the page plays again within 3 s, and nobody else restarted.
    let stall = shown["worst_video_stall_s"].as_f64().unwrap();
    assert!(shown["video_connections"].as_u64().unwrap() >= 2, "{shown}");
    assert!(stall <= 3.0, "the video stopped for {stall} s: {shown}");
    let room_packets = shown["room_audio_packets"].as_u64().unwrap();
    assert!(
        room_packets > 0,
        "no sound of the room reached the page: {shown}"
    );

    // The attendee's voice, out of the loudspeaker port: at least 90 % of what the page sent,
    // and the fixture's voice, not noise.
    let sent_s = shown["mic_packets_sent"].as_u64().unwrap() as f64 * PACKET_S;
    let heard = avatar::audio::wav::read_planar(&played).unwrap();
    let said = avatar::audio::wav::read_planar(Path::new(VOICE)).unwrap();
    let heard_s = heard.channels[0].len() as f64 / heard.sample_rate as f64;
    eprintln!(
        "the page sent {sent_s:.2} s of its microphone, the loudspeaker played {heard_s:.2} s"
    );
    assert!(sent_s > 2.0, "the page hardly sent anything: {shown}");
    assert!(
        heard_s >= 0.9 * sent_s,
        "the loudspeaker played {heard_s:.2} s of the {sent_s:.2} s sent"
    );
    let likeness = loop_likeness(&heard.channels[0], &said.channels[0]);
    eprintln!("the loudspeaker's sound against the looped voice: correlation {likeness:.2}");
    assert!(
        likeness > 0.5,
        "the loudspeaker did not play the voice: {likeness:.2}"
    );

    let log: Vec<Event> = std::fs::read_to_string(&events)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let restarted: Vec<&str> = log
        .iter()
        .filter(|e| matches!(e.kind, EventKind::Restarted { .. }))
        .map(|e| e.actor.as_str())
        .collect();
    assert_eq!(restarted, vec!["remote"]);
    let (at, target) = log
        .iter()
        .find_map(|e| match e.kind {
            EventKind::TurnCommand {
                target_deg,
                source: TurnSource::Remote,
                ..
            } => Some((e.t, target_deg)),
            _ => None,
        })
        .expect("no remote turn command in the log");
    assert!(
        (target - CLICKED_DEG).abs() <= 1.0,
        "clicked {CLICKED_DEG}°, the robot was sent to {target}°"
    );
    // Where the base first came to rest after moving off for the remote turn (later, once the
    // manual hold ends, autonomy may take it elsewhere).
    let mut moved = false;
    let settled = log.iter().find_map(|e| match e.kind {
        EventKind::Heading {
            heading_deg,
            rate_dps,
        } if e.actor == "base" && e.t > at => {
            moved |= rate_dps.abs() > 5.0;
            (moved && rate_dps.abs() < 0.5).then_some(heading_deg)
        }
        _ => None,
    });
    let settled = settled.expect("the base never settled after the remote turn");
    assert!(
        (settled - CLICKED_DEG).abs() <= 2.0,
        "the base stopped at {settled}°, clicked {CLICKED_DEG}°"
    );
}

trait WaitTimeout {
    /// Waits up to `limit` for the child to exit (killing it after); whether it exited cleanly.
    fn wait_timeout_or_kill(&mut self, limit: Duration) -> bool;
}

impl WaitTimeout for std::process::Child {
    fn wait_timeout_or_kill(&mut self, limit: Duration) -> bool {
        let deadline = std::time::Instant::now() + limit;
        while std::time::Instant::now() < deadline {
            if let Ok(Some(status)) = self.try_wait() {
                return status.success();
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = self.kill();
        let _ = self.wait();
        false
    }
}
