//! The command line: exit codes, one-line errors, JSON output, live reload through `avatar run`.

use crate::support::{chain, meeting_wav};
use std::process::{Command, Output};
use std::time::Duration;

fn avatar(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_avatar"))
        .args(args)
        .env("RUST_LOG", "off")
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn check_accepts_a_good_file_and_rejects_a_bad_one_with_exit_code_2() {
    let ok = avatar(&["check", "pipelines/meeting.toml"]);
    assert!(ok.status.success(), "{}", stderr(&ok));
    let bad = avatar(&["check", "tests/pipelines/invalid/many_errors.toml"]);
    assert_eq!(bad.status.code(), Some(2));
    let err = stderr(&bad);
    assert_eq!(
        err.lines().count(),
        std::fs::read_to_string("tests/pipelines/invalid/many_errors.err")
            .unwrap()
            .lines()
            .count()
    );
    let missing = avatar(&["check", "no/such/pipeline.toml"]);
    assert_eq!(missing.status.code(), Some(2));
    assert_eq!(stderr(&missing).lines().count(), 1, "{}", stderr(&missing));
}

#[test]
fn bad_arguments_are_one_line_and_exit_code_2() {
    let o = avatar(&["run", "pipelines/meeting.toml", "--fault", "explode:vad@1s"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("unknown action \"explode\""),
        "{}",
        stderr(&o)
    );
    let o = avatar(&["run", "pipelines/meeting.toml", "--fault", "kill:nobody@1s"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("no actor \"nobody\""), "{}", stderr(&o));
}

#[test]
fn doa_prints_one_json_object_per_window_and_rejects_wrong_files() {
    let wav = meeting_wav();
    let o = avatar(&["doa", wav.to_str().unwrap(), "--json", "--window-ms", "500"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 24, "12 s in 500 ms windows");
    for (i, l) in lines.iter().enumerate() {
        assert!((l["t0"].as_f64().unwrap() - 0.5 * i as f64).abs() < 1e-9);
        assert!(l["voice"].is_boolean() && l["confidence"].is_number());
        assert!(
            l["azimuth_deg"].is_null()
                || (0.0..360.0).contains(&l["azimuth_deg"].as_f64().unwrap())
        );
    }
    // The talkers are at 60° and 200°: voiced windows point near one of them.
    let near = lines
        .iter()
        .filter_map(|l| l["azimuth_deg"].as_f64())
        .filter(|&a| {
            avatar::angles::wrap_delta(a, 60.0).abs() < 10.0
                || avatar::angles::wrap_delta(a, 200.0).abs() < 10.0
        })
        .count();
    let with = lines
        .iter()
        .filter(|l| l["azimuth_deg"].is_number())
        .count();
    assert!(
        with >= 10 && near * 10 >= with * 8,
        "{near} of {with} windows near a talker"
    );
    let wrong_mics = avatar(&["doa", wav.to_str().unwrap(), "--mics", "0,0,0;0.05,0,0"]);
    assert_eq!(wrong_mics.status.code(), Some(2));
    assert!(
        stderr(&wrong_mics).contains("4 channels, but the array has 2 mics"),
        "{}",
        stderr(&wrong_mics)
    );
    let not_wav = avatar(&["doa", "Cargo.toml"]);
    assert_eq!(not_wav.status.code(), Some(2));
    assert_eq!(stderr(&not_wav).lines().count(), 1);
}

#[test]
fn run_reloads_an_edited_file_restarting_only_what_changed() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("p.toml");
    let events = dir.path().join("events.jsonl");
    let base = chain(&meeting_wav(), "");
    let with_rate = |hz: u32| {
        base.replace(
            "port = \"sim\"",
            &format!("port = \"sim\"\nheading_events_hz = {hz}"),
        )
    };
    std::fs::write(&file, with_rate(10)).unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_avatar"))
        .args([
            "run",
            file.to_str().unwrap(),
            "--events",
            events.to_str().unwrap(),
            "--duration",
            "7",
            "--stats",
        ])
        .env("RUST_LOG", "off")
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(2500));
    std::fs::write(&file, with_rate(2)).unwrap();
    std::thread::sleep(Duration::from_millis(2000));
    std::fs::write(&file, "this is = not [valid").unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    let log: Vec<serde_json::Value> = std::fs::read_to_string(&events)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let reloaded: Vec<&serde_json::Value> =
        log.iter().filter(|e| e["event"] == "reloaded").collect();
    assert_eq!(reloaded.len(), 1);
    assert_eq!(reloaded[0]["changed"], serde_json::json!(["base"]));
    let failed: Vec<&serde_json::Value> = log
        .iter()
        .filter(|e| e["event"] == "reload_failed")
        .collect();
    assert_eq!(failed.len(), 1);
    assert!(
        failed[0]["errors"][0]
            .as_str()
            .unwrap()
            .contains("p.toml:1:"),
        "{}",
        failed[0]
    );
    // Only the base restarted, once; every other actor kept running with no restart.
    let stats = String::from_utf8_lossy(&out.stdout);
    for line in stats.lines().skip(1).filter(|l| !l.starts_with("total")) {
        let cols: Vec<&str> = line.split_whitespace().collect();
        let restarts: u64 = cols.last().unwrap().parse().unwrap();
        assert_eq!(restarts, u64::from(cols[0] == "base"), "{line}");
    }
    // The new value is in effect: heading events went from 10 per second to 2.
    let t_reload = reloaded[0]["wall"].as_f64().unwrap();
    let rate = |from: f64, to: f64| {
        log.iter()
            .filter(|e| {
                e["event"] == "heading" && (from..to).contains(&e["wall"].as_f64().unwrap())
            })
            .count() as f64
            / (to - from)
    };
    let (before, after) = (
        rate(0.8, t_reload - 0.2),
        rate(t_reload + 0.5, t_reload + 2.0),
    );
    // A loaded machine slows the real-time base's events: the ratio is what the edit set.
    assert!(
        before >= 2.5 * after && (1.0..=3.0).contains(&after),
        "before: {before}/s, after: {after}/s"
    );
}

#[test]
fn doa_takes_mic_positions_that_start_with_a_minus() {
    let wav = meeting_wav();
    // The respeaker4 preset written out: mic 0 sits at negative x.
    let mics = "-0.0406,0,0;0,0.0406,0;0.0406,0,0;0,-0.0406,0";
    let explicit = avatar(&["doa", wav.to_str().unwrap(), "--json", "--mics", mics]);
    assert!(explicit.status.success(), "{}", stderr(&explicit));
    let preset = avatar(&["doa", wav.to_str().unwrap(), "--json"]);
    assert_eq!(
        String::from_utf8_lossy(&explicit.stdout),
        String::from_utf8_lossy(&preset.stdout),
        "the preset and its positions written out give the same windows"
    );
}

/// The median voice level and the input gain `avatar doa`'s table ends with.
fn voice_level_and_gain(wav: &std::path::Path) -> (f64, f64) {
    let o = avatar(&["doa", wav.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    let last = out.lines().last().unwrap_or_default();
    let number_before = |marker: &str| -> f64 {
        let head = &last[..last.find(marker).unwrap_or_else(|| panic!("{last}"))];
        head.rsplit(' ').next().unwrap().parse().unwrap()
    };
    let after = |marker: &str| -> f64 {
        let tail = &last[last.find(marker).unwrap_or_else(|| panic!("{last}")) + marker.len()..];
        tail.split(' ').next().unwrap().parse().unwrap()
    };
    (number_before(" dBFS;"), after("input_gain_db to about "))
}

#[test]
fn doa_gives_the_voices_level_and_the_input_gain_that_matches_it() {
    // The recording is the simulated room's: talkers 1.5 m from the array, where the meeting's
    // 20 dB gain was chosen. The same recording 12 dB louder, as a hotter preamplifier gives.
    let wav = meeting_wav();
    let recording = avatar::audio::wav::read_planar(&wav).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let louder = dir.path().join("louder.wav");
    let factor = 10f32.powf(12.0 / 20.0);
    let scaled: Vec<Vec<f32>> = recording
        .channels
        .iter()
        .map(|c| c.iter().map(|x| x * factor).collect())
        .collect();
    avatar::audio::wav::write_planar(&louder, &scaled, 16_000).unwrap();
    let (level, gain) = voice_level_and_gain(&wav);
    let (louder_level, louder_gain) = voice_level_and_gain(&louder);
    assert!((-51.0..=-39.0).contains(&level), "{level} dBFS");
    assert!((14.0..=26.0).contains(&gain), "{gain} dB");
    assert!(
        (louder_level - level - 12.0).abs() <= 1.5,
        "{level} → {louder_level}"
    );
    assert!(
        (gain - louder_gain - 12.0).abs() <= 2.0,
        "{gain} → {louder_gain}"
    );
}

#[test]
fn doa_on_a_recording_shorter_than_a_window_says_it_heard_no_voice() {
    let dir = tempfile::tempdir().unwrap();
    let short = dir.path().join("short.wav");
    avatar::audio::wav::write_planar(&short, &vec![vec![0.01f32; 1600]; 4], 16_000).unwrap();
    let o = avatar(&["doa", short.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    assert_eq!(
        out.lines().last(),
        Some("no voice heard: the recording is shorter than one window"),
        "{out}"
    );
}

#[test]
fn a_wav_cut_off_mid_recording_gives_its_windows_and_one_warning() {
    let dir = tempfile::tempdir().unwrap();
    let cut = dir.path().join("cut.wav");
    let whole = std::fs::read(meeting_wav()).unwrap();
    // The header (up to the data chunk's 8-byte head) and 3 s of 4-channel f32 audio, plus
    // half a frame; the header still promises 12 s.
    let data = whole.windows(4).position(|w| w == b"data").unwrap() + 8;
    let keep = data + 3 * 16_000 * 16 + 8;
    std::fs::write(&cut, &whole[..keep]).unwrap();
    let o = avatar(&["doa", cut.to_str().unwrap(), "--json", "--window-ms", "500"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let windows = String::from_utf8_lossy(&o.stdout).lines().count();
    assert_eq!(windows, 6, "3 s in 500 ms windows");
    let err = stderr(&o);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("warning")
            && err.contains("cut.wav")
            && err.contains("promises 192000 frames, it holds 48000"),
        "{err}"
    );
}

#[test]
fn eval_logs_only_warnings_by_default_so_its_report_is_not_buried() {
    let dir = tempfile::tempdir().unwrap();
    // A 3-s meeting of its own: the shortest fixture scenario lasts 16 s, slow in a debug build.
    let scenario = dir.path().join("short.toml");
    std::fs::write(
        &scenario,
        r#"name = "short"
duration_s = 3.0
seed = 1

[room]
size_m = [6.0, 5.0, 3.0]
rt60_s = 0.3
snr_db = 25.0

[robot]
position_m = [3.0, 2.5]
heading_deg = 0.0

[[person]]
name = "ana"
azimuth_deg = 40.0
distance_m = 1.5
voice = "espeak_v1"
face = "astronaut"

[[utterance]]
who = "ana"
start_s = 0.5
duration_s = 2.0
"#,
    )
    .unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_avatar"))
        .args(["eval", scenario.to_str().unwrap()])
        .env_remove("RUST_LOG")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("overall"));
    // Each meeting's driver logs "base stopped" at info as it ends: not in a batch run.
    let err = stderr(&o);
    assert!(!err.contains("INFO"), "{err}");
}

#[test]
fn the_default_pipeline_run_the_plain_way_runs_in_the_demo_meeting() {
    let dir = tempfile::tempdir().unwrap();
    let events = dir.path().join("events.jsonl");
    let o = avatar(&[
        "run",
        "pipelines/meeting.toml",
        "--duration",
        "4",
        "--events",
        events.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let log = std::fs::read_to_string(&events).unwrap();
    let heard = log
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|e| e["event"] == "voice_segment")
        .count();
    assert!(heard > 0, "the demo meeting's first speaker was heard");
}

/// `avatar run` on a copy of the chain pipeline in `dir`; returns the child and its files.
fn run_chain(
    dir: &std::path::Path,
    text: &str,
    extra: &[&str],
) -> (std::process::Child, std::path::PathBuf) {
    let file = dir.join("p.toml");
    let events = dir.join("events.jsonl");
    std::fs::write(&file, text).unwrap();
    let mut args = vec![
        "run".to_string(),
        file.display().to_string(),
        "--events".into(),
        events.display().to_string(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    let child = Command::new(env!("CARGO_BIN_EXE_avatar"))
        .args(&args)
        .env("RUST_LOG", "off")
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    (child, events)
}

fn read_log(events: &std::path::Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(events)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

/// Waits (up to 30 s, a bound for a stuck test) until the log holds an event `pred` accepts.
fn wait_for(events: &std::path::Path, pred: impl Fn(&serde_json::Value) -> bool) {
    let deadline = std::time::Instant::now() + Duration::from_secs(30);
    while !read_log(events).iter().any(&pred) {
        assert!(std::time::Instant::now() < deadline, "gave up waiting");
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn a_reload_whose_new_instance_cannot_start_escalates_and_exits_3_with_the_base_stopped() {
    let dir = tempfile::tempdir().unwrap();
    let junk = dir.path().join("not-audio.wav");
    std::fs::write(&junk, b"this file is not a recording").unwrap();
    let text = chain(
        &meeting_wav(),
        "[supervisor]\nmax_restarts = 3\nwithin_s = 10.0",
    );
    let (child, events) = run_chain(dir.path(), &text, &["--duration", "30"]);
    wait_for(&events, |e| e["event"] == "heading");
    // Valid (the file exists), but the rebuilt microphone cannot read it.
    let edited = text.replace(
        &meeting_wav().display().to_string(),
        &junk.display().to_string(),
    );
    std::fs::write(dir.path().join("p.toml"), edited).unwrap();
    let out = child.wait_with_output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let log = read_log(&events);
    let at = |pred: &dyn Fn(&serde_json::Value) -> bool| log.iter().position(pred);
    let crashes = log
        .iter()
        .filter(|e| {
            e["event"] == "crashed"
                && e["actor"] == "mic"
                && e["reason"].as_str().unwrap().contains("could not start")
        })
        .count();
    assert_eq!(
        crashes, 4,
        "each failed rebuild is a crash, the fourth escalates"
    );
    let escalated = at(&|e| e["event"] == "escalated").expect("escalated");
    let stopped =
        at(&|e| e["event"] == "motors_stopped" && e["why"] == "escalation").expect("base stopped");
    assert!(
        stopped < escalated,
        "the base is stopped before the run ends"
    );
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("escalated"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn sigterm_stops_the_base_and_ends_the_run_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let (child, events) = run_chain(
        dir.path(),
        &chain(&meeting_wav(), ""),
        &["--duration", "30"],
    );
    // The first speaker, at 60°, is turned to.
    wait_for(&events, |e| e["event"] == "base_turn");
    // SAFETY: kill only sends a signal to the child we started.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let log = read_log(&events);
    assert!(
        log.iter()
            .any(|e| e["event"] == "motors_stopped" && e["why"] == "shutdown"),
        "the base was stopped on the way out"
    );
    assert_eq!(log.last().unwrap()["event"], "stopped");
}
