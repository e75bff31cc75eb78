//! `avatar bench vision`: face detection time per 640x480 frame on one core (YuNet, Haar),
//! detection on the fixture photos, and who is speaking per 1-second window: in simulated
//! meetings (voice-locked mouth motion, and motion alone) and in composites of the real
//! talking-face clip beside jittered still portraits (motion alone: the clip has no sound).

use crate::angles::{circular_mean, wrap_delta};
use crate::audio::geometry::ArrayGeometry;
use crate::bench::median;
use crate::sim::audio::AudioScene;
use crate::sim::scenario::Scenario;
use crate::sim::video::{HFOV_DEG, VideoScene};
use crate::vision::composite;
use crate::vision::detect::{self, FaceDetector, FaceModel};
use crate::vision::lips::{LipConfig, LipVerdict};
use crate::vision::offline::FaceJudge;
use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

/// The pipeline's detector settings (pipelines/meeting.toml).
const SCORE_THRESHOLD: f32 = crate::actors::face_detector::DEFAULT_SCORE_THRESHOLD;
const PIPELINE_SCALE: f32 = crate::actors::face_detector::DEFAULT_INPUT_SCALE;
/// Simulated meetings whose people all fit in the view from their middle.
const MEETINGS: [&str; 2] = ["group_of_two", "group_of_three"];
const FRAME_S: f64 = 0.1;

fn detector(model: FaceModel, scale: f32) -> Result<FaceDetector, String> {
    let file = match model {
        FaceModel::Yunet => "models/face_detection_yunet_2023mar.onnx",
        FaceModel::Haar => "models/haarcascade_frontalface_default.xml",
    };
    FaceDetector::open(model, &crate::fixtures::path(file)?, SCORE_THRESHOLD, scale)
}

const MODELS: [(&str, FaceModel, f32); 3] = [
    ("yunet", FaceModel::Yunet, 1.0),
    ("yunet@0.5", FaceModel::Yunet, PIPELINE_SCALE),
    ("haar", FaceModel::Haar, 1.0),
];

pub fn run() -> Result<String, String> {
    let mut s = String::new();
    speed(&mut s)?;
    detection(&mut s)?;
    meetings(&mut s)?;
    composites(&mut s)?;
    composite_frames(&mut s)?;
    Ok(s)
}

fn scenario(name: &str) -> Result<Scenario, String> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/scenarios")
        .join(format!("{name}.toml"));
    Scenario::load(&path).map_err(|e| e.to_string())
}

/// Milliseconds per 640x480 frame of a simulated meeting with three faces, one core.
fn speed(s: &mut String) -> Result<(), String> {
    let sc = scenario("group_of_three")?;
    let geometry = ArrayGeometry::preset("respeaker4").expect("preset exists");
    let audio = AudioScene::build(&sc, &geometry)?;
    let frame = VideoScene::build(&sc)?.render(3.0, 265.0, &audio);
    let mat = detect::to_mat(&frame)?;
    let _ = writeln!(s, "Face detection, 640x480, one core (OpenCV threads = 1)");
    let _ = writeln!(
        s,
        "{:>10} {:>10} {:>8} {:>6}",
        "model", "median_ms", "frames", "faces"
    );
    for (name, model, scale) in MODELS {
        let mut d = detector(model, scale)?;
        let runs = if model == FaceModel::Haar { 8 } else { 40 };
        let mut ms = Vec::with_capacity(runs);
        let mut faces = 0;
        for k in 0..runs + 2 {
            let t0 = Instant::now();
            faces = d.detect(&mat)?.len();
            // The first two runs warm the caches and the network's buffers.
            if k >= 2 {
                ms.push(t0.elapsed().as_secs_f64() * 1e3);
            }
        }
        let _ = writeln!(
            s,
            "{name:>10} {:>10.1} {runs:>8} {faces:>6}",
            median(&mut ms)
        );
    }
    Ok(())
}

/// Portraits whose one face is found, and faces reported in face-free images.
fn detection(s: &mut String) -> Result<(), String> {
    let _ = writeln!(
        s,
        "\nDetection on the fixture photos (score ≥ {SCORE_THRESHOLD})"
    );
    let _ = writeln!(
        s,
        "{:>10} {:>16} {:>14} {:>22}",
        "model", "portraits_found", "extra_boxes", "face-free_with_a_face"
    );
    let count = |d: &mut FaceDetector, set: &str| -> Result<Vec<usize>, String> {
        let dir = crate::fixtures::cache_dir().join(set);
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .map_err(|e| format!("{}: {e}", dir.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .collect();
        files.sort();
        files
            .iter()
            .map(|f| {
                Ok(d.detect(&detect::to_mat(&detect::read_image(f, 0.0)?)?)?
                    .len())
            })
            .collect()
    };
    for (name, model, scale) in MODELS {
        let mut d = detector(model, scale)?;
        let faces = count(&mut d, "faces")?;
        let none = count(&mut d, "nofaces")?;
        let _ = writeln!(
            s,
            "{name:>10} {:>16} {:>14} {:>22}",
            format!(
                "{}/{}",
                faces.iter().filter(|&&n| n >= 1).count(),
                faces.len()
            ),
            faces.iter().map(|&n| n.saturating_sub(1)).sum::<usize>(),
            format!("{}/{}", none.iter().filter(|&&n| n > 0).count(), none.len()),
        );
    }
    Ok(())
}

/// One frame: its time, and per judged face its ground-truth label (a person, or a place in
/// a composite), its score and its verdict.
type JudgedFrame = (f64, Vec<(usize, f64, bool)>);
type Judged = Vec<JudgedFrame>;
/// A face's place in a composite (index into `composite::SLOTS`) and its lip verdict.
type PlacedVerdict = (usize, LipVerdict);

/// The window verdict: the label with the most speaking frames (then the highest summed
/// score); None when nobody was judged speaking.
fn identified(frames: &[&JudgedFrame], by_score: bool) -> Option<usize> {
    let mut tally: std::collections::BTreeMap<usize, (usize, f64)> = Default::default();
    for (_, faces) in frames {
        for &(label, score, speaking) in faces {
            let e = tally.entry(label).or_default();
            e.0 += usize::from(speaking);
            e.1 += score;
        }
    }
    tally
        .into_iter()
        .filter(|(_, (n, _))| by_score || *n > 0)
        .max_by(|a, b| {
            let key = |x: &(usize, f64)| if by_score { (0, x.1) } else { (x.0, x.1) };
            let (ka, kb) = (key(&a.1), key(&b.1));
            ka.0.cmp(&kb.0).then(ka.1.total_cmp(&kb.1))
        })
        .map(|(label, _)| label)
}

/// Area under the ROC curve: the chance that a speaker's score beats a listener's.
fn auc(positives: &[f64], negatives: &[f64]) -> f64 {
    if positives.is_empty() || negatives.is_empty() {
        return f64::NAN;
    }
    let wins: f64 = positives
        .iter()
        .map(|p| {
            negatives
                .iter()
                .map(|n| match p.total_cmp(n) {
                    std::cmp::Ordering::Greater => 1.0,
                    std::cmp::Ordering::Equal => 0.5,
                    std::cmp::Ordering::Less => 0.0,
                })
                .sum::<f64>()
        })
        .sum();
    wins / (positives.len() * negatives.len()) as f64
}

/// Windows correct, windows judged, AUC over the frames of those windows.
#[derive(Default)]
struct Tally {
    correct: usize,
    windows: usize,
    positives: Vec<f64>,
    negatives: Vec<f64>,
}

impl Tally {
    /// Scores 1-second windows `[k, k+1)` whose one speaker `truth(k)` names.
    fn add(
        &mut self,
        judged: &Judged,
        duration: f64,
        by_score: bool,
        truth: impl Fn(f64) -> Option<usize>,
    ) {
        let mut k = 0.0;
        while k + 1.0 <= duration {
            let in_window: Vec<_> = judged
                .iter()
                .filter(|f| f.0 >= k && f.0 < k + 1.0)
                .collect();
            let in_view = in_window.iter().map(|f| f.1.len()).max().unwrap_or(0);
            if let Some(speaker) = truth(k).filter(|_| in_view >= 2) {
                self.windows += 1;
                if identified(&in_window, by_score) == Some(speaker) {
                    self.correct += 1;
                }
                for (_, faces) in &in_window {
                    for &(label, score, _) in faces {
                        if label == speaker {
                            self.positives.push(score);
                        } else {
                            self.negatives.push(score);
                        }
                    }
                }
            }
            k += 1.0;
        }
    }

    fn line(&self, name: &str) -> String {
        let mid = |v: &[f64]| {
            if v.is_empty() {
                f64::NAN
            } else {
                median(&mut v.to_vec())
            }
        };
        format!(
            "{name:>28} {:>10} {:>9.1}% {:>7.3} {:>10.2} {:>10.2}",
            format!("{}/{}", self.correct, self.windows),
            100.0 * self.correct as f64 / self.windows.max(1) as f64,
            auc(&self.positives, &self.negatives),
            mid(&self.positives),
            mid(&self.negatives)
        )
    }
}

/// Simulated meetings viewed from their middle, with the scenario's utterances as the voice
/// activity (an ideal VAD; the closed-loop evaluation uses the real one).
fn meetings(s: &mut String) -> Result<(), String> {
    let _ = writeln!(
        s,
        "\nSpeaking face per 1-s window with one speaker and 2-3 faces in view (YuNet@{PIPELINE_SCALE})"
    );
    let _ = writeln!(
        s,
        "{:>28} {:>10} {:>10} {:>7} {:>10} {:>10}",
        "signals", "correct", "share", "AUC", "speaker_md", "others_md"
    );
    let geometry = ArrayGeometry::preset("respeaker4").expect("preset exists");
    let (mut locked, mut motion) = (Tally::default(), Tally::default());
    for name in MEETINGS {
        let sc = scenario(name)?;
        let audio = AudioScene::build(&sc, &geometry)?;
        let video = VideoScene::build(&sc)?;
        let heading = circular_mean(sc.people.iter().map(|p| p.azimuth_deg)).unwrap_or(0.0);
        all_in_view(&sc, heading)?;
        let speaking_at = |t: f64| {
            sc.utterances
                .iter()
                .any(|u| t >= u.start_s && t < u.start_s + u.duration_s)
        };
        for (with_voice, tally) in [(true, &mut locked), (false, &mut motion)] {
            let cfg = if with_voice {
                LipConfig::default()
            } else {
                LipConfig::motion_only()
            };
            let mut judge =
                FaceJudge::new(detector(FaceModel::Yunet, PIPELINE_SCALE)?, HFOV_DEG, cfg);
            let mut judged = Judged::new();
            let mut t = 0.0;
            while t < sc.duration_s {
                if with_voice {
                    // Voice activity in 20 ms frames, as the VAD publishes it.
                    for k in 0..5 {
                        let t0 = t - FRAME_S + k as f64 * 0.02;
                        judge.lips.on_voice(t0, t0 + 0.02, speaking_at(t0 + 0.01));
                    }
                }
                let frame = video.render(t, heading, &audio);
                let truth = video.bearings(t, heading);
                let faces = judge
                    .frame(&frame)?
                    .into_iter()
                    .filter_map(|j| {
                        let b = j.face.bearing_deg;
                        let (person, _) = truth
                            .iter()
                            .copied()
                            .min_by(|x, y| (x.1 - b).abs().total_cmp(&(y.1 - b).abs()))?;
                        let v = j.verdict?;
                        Some((person, v.score, v.speaking))
                    })
                    .collect();
                judged.push((t, faces));
                t += FRAME_S;
            }
            let alone = |k: f64| {
                let during: Vec<_> = sc
                    .utterances
                    .iter()
                    .filter(|u| u.start_s < k + 1.0 && u.start_s + u.duration_s > k)
                    .collect();
                match during.as_slice() {
                    [u] if u.start_s <= k && u.start_s + u.duration_s >= k + 1.0 => Some(u.who),
                    _ => None,
                }
            };
            tally.add(&judged, sc.duration_s, !with_voice, alone);
        }
    }
    let _ = writeln!(s, "{}", locked.line("mouth motion + voice"));
    let _ = writeln!(s, "{}", motion.line("mouth motion alone"));
    let _ = writeln!(
        s,
        "  (meetings: {}; voice activity from the script)",
        MEETINGS.join(", ")
    );
    Ok(())
}

/// Every person of a meeting must be in view from its middle for the figures to mean anything.
fn all_in_view(sc: &Scenario, heading: f64) -> Result<(), String> {
    match sc
        .people
        .iter()
        .find(|p| wrap_delta(p.azimuth_deg, heading).abs() > HFOV_DEG / 2.0 - 3.0)
    {
        Some(p) => Err(format!("{}: {} is out of view", sc.name, p.name)),
        None => Ok(()),
    }
}

/// Each frame of a composite as `avatar faces` judges it at `scale`, motion alone: (capture
/// time, (place, verdict) per face with a verdict).
fn judge_composite(
    c: &composite::Composite,
    scale: f32,
) -> Result<Vec<(f64, Vec<PlacedVerdict>)>, String> {
    let mut judge = FaceJudge::new(
        detector(FaceModel::Yunet, scale)?,
        HFOV_DEG,
        LipConfig::motion_only(),
    );
    let mut judged = Vec::with_capacity(c.frames.len());
    for frame in &c.frames {
        let faces = judge
            .frame(frame)?
            .into_iter()
            .filter_map(|j| {
                let slot = composite::slot_of(j.face.x + j.face.w / 2.0);
                Some((slot, j.verdict?))
            })
            .collect();
        judged.push((frame.t, faces));
    }
    Ok(judged)
}

/// The talking clip beside the two portraits, in each of three places (see
/// `vision::composite`).
fn composites(s: &mut String) -> Result<(), String> {
    let mut tally = Tally::default();
    for talker_slot in 0..composite::SLOTS.len() {
        let c =
            composite::talking_beside_portraits(&composite::CompositeSpec::jittered(talker_slot))?;
        let judged: Judged = judge_composite(&c, 1.0)?
            .into_iter()
            .map(|(t, faces)| {
                let faces = faces.iter().map(|(slot, v)| (*slot, v.score, v.speaking));
                (t, faces.collect())
            })
            .collect();
        // The first second fills each face's window; the man talks throughout the clip.
        tally.add(&judged, c.duration_s, true, |k| {
            (k >= 1.0).then_some(c.talker_slot)
        });
    }
    let _ = writeln!(
        s,
        "\nTalking clip (carphone) beside two jittered portraits, three placements, motion alone"
    );
    let _ = writeln!(
        s,
        "{:>28} {:>10} {:>10} {:>7} {:>10} {:>10}",
        "signals", "correct", "share", "AUC", "speaker_md", "others_md"
    );
    let _ = writeln!(s, "{}", tally.line("mouth motion alone"));
    Ok(())
}

/// What `avatar faces` says frame by frame (its default scale, motion alone) about the talking
/// clip beside still, jittered and blinking portraits, through MJPEG, the talker in each of
/// the three places: the share of frames after the first second marked speaking, the talker's
/// lowest and the portraits' highest over the places. The development set (three sizes,
/// quality 75) is the one `LipConfig::min_growth` was chosen on; the held-out one (other sizes
/// and qualities) was not looked at before it was.
fn composite_frames(s: &mut String) -> Result<(), String> {
    use composite::Portraits;
    let _ = writeln!(
        s,
        "\n`avatar faces` frame by frame (YuNet@{PIPELINE_SCALE}, motion alone) through MJPEG: frames after the first second marked speaking"
    );
    let _ = writeln!(
        s,
        "{:>9} {:>10} {:>5} {:>8} {:>16} {:>17} {:>15} {:>15}",
        "part",
        "portraits",
        "rows",
        "quality",
        "talker (lowest)",
        "portraits (most)",
        "median ratio",
        "median growth"
    );
    let all = [Portraits::Still, Portraits::Jittered, Portraits::Blinking];
    for portraits in all {
        for rows in [150, composite::ROWS, 240] {
            composite_frames_row(s, "dev", portraits, rows, 75)?;
        }
    }
    for portraits in [Portraits::Jittered, Portraits::Blinking] {
        for (rows, quality) in [(200, 60), (200, 90), (280, 60), (280, 90)] {
            composite_frames_row(s, "held out", portraits, rows, quality)?;
        }
    }
    Ok(())
}

fn composite_frames_row(
    s: &mut String,
    part: &str,
    portraits: composite::Portraits,
    rows: i32,
    quality: i32,
) -> Result<(), String> {
    let (mut talker, mut others) = (1.0f64, 0.0f64);
    let mut scores = [Vec::new(), Vec::new(), Vec::new(), Vec::new()];
    for talker_slot in 0..composite::SLOTS.len() {
        let c = composite::talking_beside_portraits(&composite::CompositeSpec {
            talker_slot,
            rows,
            portraits,
            jpeg_quality: Some(quality),
        })?;
        let judged = judge_composite(&c, PIPELINE_SCALE)?;
        // Per place: frames judged, frames marked speaking.
        let mut tally = [(0usize, 0usize); 3];
        for (_, faces) in judged.iter().filter(|f| f.0 >= 1.0) {
            for &(slot, v) in faces {
                tally[slot].0 += 1;
                tally[slot].1 += usize::from(v.speaking);
                let k = usize::from(slot != talker_slot);
                scores[k].push(v.score);
                scores[2 + k].push(v.growth.unwrap_or(0.0));
            }
        }
        for (slot, &(n, speaking)) in tally.iter().enumerate() {
            if n == 0 {
                return Err(format!(
                    "{portraits:?} at {rows} rows: no face found at place {slot}"
                ));
            }
            let share = speaking as f64 / n as f64;
            if slot == talker_slot {
                talker = talker.min(share);
            } else {
                others = others.max(share);
            }
        }
    }
    let [talker_ratio, other_ratio, talker_growth, other_growth] =
        scores.map(|mut v| median(&mut v));
    let _ = writeln!(
        s,
        "{:>9} {:>10} {:>5} {:>8} {:>15.1}% {:>16.1}% {:>7.2} / {:.2} {:>7.2} / {:.2}",
        part,
        format!("{portraits:?}").to_lowercase(),
        rows,
        quality,
        100.0 * talker,
        100.0 * others,
        talker_ratio,
        other_ratio,
        talker_growth,
        other_growth
    );
    Ok(())
}
