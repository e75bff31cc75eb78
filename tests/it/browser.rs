//! The remote station's page in a real browser: `avatar run` in the demo meeting, paced to the
//! wall clock as a person would watch it; Debian's chromium, headless, driven by Playwright
//! (`tests/browser/station.py`, installed by `scripts/setup.sh`), opens the address the run
//! prints, watches the video (WHEP, H.264) and clicks the polar plot. Ground truth is the
//! browser's own decoder count, the click's direction and the run's own event log: a remote
//! turn command there, and the simulated base stopping within ±2° of it.

use avatar::messages::TurnSource;
use avatar::messages::events::{Event, EventKind};
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

/// A room direction the demo's robot does not face by itself early on.
const CLICKED_DEG: f64 = 120.0;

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
    std::fs::write(
        &pipeline,
        text.replace(camera, "kind = \"camera_capture\"\nrate_hz = 15"),
    )
    .unwrap();
    let mut run = Command::new(env!("CARGO_BIN_EXE_avatar"))
        .arg("run")
        .arg(&pipeline)
        .args(["--no-reload", "--duration", "45"])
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

    let log: Vec<Event> = std::fs::read_to_string(&events)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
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
