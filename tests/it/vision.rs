//! The vision chain against known ground truth: faces in the fixture photos, none in the
//! face-free ones, the bearing of faces placed at known directions in the simulated view, and
//! the talking clip told from jittered portraits.

use avatar::sim::scenario::Scenario;
use avatar::sim::video::VideoScene;
use avatar::vision::detect::{self, FaceDetector, FaceModel};
use avatar::vision::track::bearing_deg;

fn detector(model: FaceModel, scale: f32) -> FaceDetector {
    let file = match model {
        FaceModel::Yunet => "models/face_detection_yunet_2023mar.onnx",
        FaceModel::Haar => "models/haarcascade_frontalface_default.xml",
    };
    FaceDetector::open(
        model,
        &avatar::fixtures::path(file).unwrap(),
        avatar::actors::face_detector::DEFAULT_SCORE_THRESHOLD,
        scale,
    )
    .unwrap()
}

fn count_faces(d: &mut FaceDetector, set: &str) -> Vec<(String, usize)> {
    let dir = avatar::fixtures::cache_dir().join(set);
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    files
        .into_iter()
        .map(|f| {
            let frame = detect::read_image(&f, 0.0).unwrap();
            let n = d.detect(&detect::to_mat(&frame).unwrap()).unwrap().len();
            (f.file_name().unwrap().to_string_lossy().into_owned(), n)
        })
        .collect()
}

#[test]
fn yunet_finds_the_one_face_of_each_portrait_and_none_elsewhere() {
    let mut d = detector(FaceModel::Yunet, 1.0);
    for (name, n) in count_faces(&mut d, "faces") {
        assert_eq!(n, 1, "{name}");
    }
    for (name, n) in count_faces(&mut d, "nofaces") {
        assert_eq!(n, 0, "{name}");
    }
}

fn view(people: &[(f64, f64)]) -> (Scenario, VideoScene) {
    let mut text = String::from(
        "duration_s = 5.0\n[room]\nsize_m = [8.0, 8.0, 3.0]\nrt60_s = 0.3\n[robot]\nposition_m = [4.0, 4.0]\nheading_deg = 0.0\n",
    );
    for (i, (az, d)) in people.iter().enumerate() {
        let face = if i % 2 == 0 {
            "astronaut"
        } else {
            "grace_hopper"
        };
        text.push_str(&format!("[[person]]\nname = \"p{i}\"\nazimuth_deg = {az}\ndistance_m = {d}\nvoice = \"espeak_v1\"\nface = \"{face}\"\n"));
    }
    let s = Scenario::parse(&avatar::pipeline::SourceText::new("view.toml", text)).unwrap();
    let v = VideoScene::build(&s).unwrap();
    (s, v)
}

#[test]
fn faces_are_found_where_they_were_placed_in_the_view_within_a_degree_and_3_px() {
    let geometry = avatar::audio::geometry::ArrayGeometry::preset("respeaker4").unwrap();
    for scale in [1.0, 0.5] {
        let mut d = detector(FaceModel::Yunet, scale);
        for (heading, people) in [
            (0.0, vec![(12.0, 1.5), (-14.0, 2.0)]),
            (100.0, vec![(95.0, 1.2), (117.0, 1.8), (80.0, 1.6)]),
        ] {
            let (s, v) = view(&people);
            let audio = avatar::sim::audio::AudioScene::build(&s, &geometry).unwrap();
            let frame = v.render(1.0, heading, &audio);
            let found = d.detect(&detect::to_mat(&frame).unwrap()).unwrap();
            let truth = v.bearings(1.0, heading);
            assert_eq!(found.len(), truth.len(), "scale {scale}, heading {heading}");
            let bearing_of = |f: &avatar::vision::yunet::Detection| {
                bearing_deg(
                    (f.x + f.w / 2.0) as f64,
                    frame.width as f64,
                    avatar::sim::video::HFOV_DEG,
                )
            };
            for (person, b) in truth {
                let best = found
                    .iter()
                    .min_by(|x, y| {
                        (bearing_of(x) - b)
                            .abs()
                            .total_cmp(&(bearing_of(y) - b).abs())
                    })
                    .unwrap();
                assert!(
                    (bearing_of(best) - b).abs() <= 1.0,
                    "scale {scale}: face at {b:.2}°, found {:.2}°",
                    bearing_of(best)
                );
                // The row the simulator centred the face on: a shrunk image must be shrunk
                // alike both ways, or the boxes (and the mouths read in them) slide down.
                let (_, row, _) = avatar::sim::video::face_geometry(b, people[person].1);
                let found_row = (best.y + best.h / 2.0) as f64;
                assert!(
                    (found_row - row).abs() <= 3.0,
                    "scale {scale}: face centred on row {row:.1}, found on {found_row:.1}"
                );
            }
        }
    }
}

#[test]
fn the_talking_clip_is_picked_out_among_jittered_or_blinking_portraits_by_mouth_motion() {
    use avatar::vision::composite::{self, CompositeSpec, Portraits, SLOTS};
    use avatar::vision::lips::LipConfig;
    use avatar::vision::offline::FaceJudge;
    // Raw frames at full scale; and through a webcam's MJPEG, blinking, at the pipeline's
    // scale, where JPEG noise moves a picture's mouth region about as much as speech does.
    let mjpeg = |talker_slot| CompositeSpec {
        talker_slot,
        rows: 240,
        portraits: Portraits::Blinking,
        jpeg_quality: Some(75),
    };
    let cases = (0..SLOTS.len())
        .map(|talker| (CompositeSpec::jittered(talker), 1.0))
        .chain((0..SLOTS.len()).map(|talker| (mjpeg(talker), 0.5)));
    for (spec, scale) in cases {
        let talker = spec.talker_slot;
        let c = composite::talking_beside_portraits(&spec).unwrap();
        let lips = LipConfig::motion_only();
        let mut judge = FaceJudge::new(
            detector(FaceModel::Yunet, scale),
            avatar::sim::video::HFOV_DEG,
            lips,
        );
        // Per place: frames judged, frames judged speaking (after the first second).
        let mut tally = [(0usize, 0usize); 3];
        for frame in &c.frames {
            for j in judge.frame(frame).unwrap() {
                let slot = composite::slot_of(j.face.x + j.face.w / 2.0);
                if let Some(v) = j.verdict.filter(|_| frame.t >= 1.0) {
                    tally[slot].0 += 1;
                    tally[slot].1 += usize::from(v.speaking);
                }
            }
        }
        for (slot, &(judged, speaking)) in tally.iter().enumerate() {
            assert!(
                judged >= 60,
                "{spec:?}, place {slot}: only {judged} frames judged"
            );
            let share = speaking as f64 / judged as f64;
            if slot == talker {
                assert!(share >= 0.8, "{spec:?}: talker speaking in {share:.2}");
            } else {
                assert!(share <= 0.1, "{spec:?}: portrait at {slot}: {share:.2}");
            }
        }
    }
}

#[test]
fn a_simulated_blink_closes_the_eyes_the_detector_finds_and_nothing_else() {
    use avatar::sim::video::Gesture;
    let geometry = avatar::audio::geometry::ArrayGeometry::preset("respeaker4").unwrap();
    let mut d = detector(FaceModel::Yunet, 1.0);
    // Each photo in turn straight ahead (`view` gives even people one, odd ones the other),
    // the other person far out of view.
    for (people, person) in [(vec![(0.0, 1.2)], 0), (vec![(-120.0, 1.2), (0.0, 1.2)], 1)] {
        let (s, v) = view(&people);
        let audio = avatar::sim::audio::AudioScene::build(&s, &geometry).unwrap();
        // The middle of a blink, and 0.3 s before it; no other gesture at either.
        let at = |t: f64| Gesture::at(t, person);
        let calm = |g: Gesture| g.nod == 0.0 && g.glance == 0.0 && g.smile == 0.0;
        let t = (300..16000)
            .map(|i| i as f64 / 1000.0)
            .filter(|&t| calm(at(t)) && calm(at(t - 0.3)) && at(t - 0.3).blink == 0.0)
            .max_by(|a, b| at(*a).blink.total_cmp(&at(*b).blink))
            .unwrap();
        assert!(at(t).blink > 0.95, "{:?}", at(t));
        let (open, closed) = (v.render(t - 0.3, 0.0, &audio), v.render(t, 0.0, &audio));
        let found = d.detect(&detect::to_mat(&open).unwrap()).unwrap();
        assert_eq!(found.len(), 1, "person {person}");
        let eyes = [found[0].landmarks[0], found[0].landmarks[1]];
        let (w, gray_open, gray_closed) = (
            open.width as usize,
            detect::gray_pixels(&open),
            detect::gray_pixels(&closed),
        );
        let changed = |x: usize, y: usize| {
            (gray_open[y * w + x] as i32 - gray_closed[y * w + x] as i32).unsigned_abs() > 12
        };
        // YuNet's eye landmarks sit a few pixels under the pupils at this size.
        let near_an_eye = |x: usize, y: usize| {
            eyes.iter()
                .any(|e| (x as f32 - e.0).abs() <= 12.0 && (y as f32 - e.1).abs() <= 9.0)
        };
        let (mut at_eyes, mut elsewhere) = (0, 0);
        for y in 0..open.height as usize {
            for x in 0..w {
                if changed(x, y) {
                    if near_an_eye(x, y) {
                        at_eyes += 1;
                    } else {
                        elsewhere += 1;
                    }
                }
            }
        }
        assert!(
            at_eyes >= 10,
            "person {person}: {at_eyes} pixels changed at the eyes"
        );
        assert_eq!(
            elsewhere, 0,
            "person {person}: {elsewhere} changed away from the eyes"
        );
    }
}
