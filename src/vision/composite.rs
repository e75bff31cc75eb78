//! Labelled composites for speaking-face tests and benchmarks: the fetched talking-face clip
//! (carphone: a man talking throughout) beside the two fixture portraits on a 640x480 canvas,
//! the talker in one of three places, every picture scaled to a given height. The portraits
//! stay still, or jitter by up to 2 px and flicker by up to 3 % every frame (a handheld camera
//! in changing light), or also blink (eyelids close over a sixth of a second, every second or
//! so): a detector that mistakes rigid motion or the eyes for speech is caught. Each frame may
//! go through JPEG and back, as a USB webcam's MJPEG does. The label is the talker's place.

use super::detect::{self, FaceDetector, FaceModel};
use super::offline::frames;
use crate::messages::Frame;
use opencv::core::{Mat, Size, Vector};
use opencv::{imgcodecs, imgproc};
use std::sync::Arc;

/// Column of the center of each place.
pub const SLOTS: [i64; 3] = [107, 320, 533];
const WIDTH: i64 = 640;
const HEIGHT: i64 = 480;
/// Height every picture is scaled to by default: faces of 60-80 px, as at 1.5-2 m from the
/// robot.
pub const ROWS: i32 = 180;
const BACKGROUND: u8 = 110;
/// Frames of a blink at the clip's 30 per second: closing, closed, opening.
const BLINK: [f32; 5] = [0.5, 1.0, 1.0, 1.0, 0.5];

/// What the portraits beside the talker do.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Portraits {
    Still,
    Jittered,
    /// Jittered, and blinking.
    Blinking,
}

/// One composite: where the talker is, how big the pictures are, what the portraits do, and
/// the JPEG quality each frame goes through (`None`: raw frames).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CompositeSpec {
    pub talker_slot: usize,
    pub rows: i32,
    pub portraits: Portraits,
    pub jpeg_quality: Option<i32>,
}

impl CompositeSpec {
    /// The talker at `talker_slot` beside jittered portraits, raw frames, the default size.
    pub fn jittered(talker_slot: usize) -> Self {
        CompositeSpec {
            talker_slot,
            rows: ROWS,
            portraits: Portraits::Jittered,
            jpeg_quality: None,
        }
    }
}

pub struct Composite {
    pub frames: Vec<Frame>,
    /// Index into `SLOTS` of the talking face.
    pub talker_slot: usize,
    pub duration_s: f64,
}

/// The place (index into `SLOTS`) nearest to column `x`.
pub fn slot_of(x: f32) -> usize {
    (0..SLOTS.len())
        .min_by_key(|&k| (SLOTS[k] - x as i64).abs())
        .expect("three places")
}

/// A BGR image resized to `height` rows, keeping its aspect.
fn resized(f: &Frame, height: i32) -> Result<Frame, String> {
    let m = detect::to_mat(f)?;
    let width = (f.width as f64 * height as f64 / f.height as f64).round() as i32;
    let mut out = Mat::default();
    imgproc::resize(
        &m,
        &mut out,
        Size::new(width, height),
        0.0,
        0.0,
        imgproc::INTER_AREA,
    )
    .map_err(|e| e.message)?;
    detect::from_mat(&out, f.t)
}

/// Copies `src` into the canvas with its center at (cx, cy), brightness scaled by `gain`.
fn paste(canvas: &mut [u8], src: &Frame, cx: i64, cy: i64, gain: f64) {
    let (w, h) = (src.width as i64, src.height as i64);
    for y in 0..h {
        for x in 0..w {
            let (tx, ty) = (cx - w / 2 + x, cy - h / 2 + y);
            if !(0..WIDTH).contains(&tx) || !(0..HEIGHT).contains(&ty) {
                continue;
            }
            let (o, so) = (((ty * WIDTH + tx) * 3) as usize, ((y * w + x) * 3) as usize);
            for k in 0..3 {
                canvas[o + k] = (src.bgr[so + k] as f64 * gain).min(255.0) as u8;
            }
        }
    }
}

/// A portrait and its eyes: (center x, center y, half width, half height) of each, in its
/// pixels, from YuNet's landmarks (the eyes of a portrait it cannot find do not blink).
struct Portrait {
    frame: Frame,
    eyes: Vec<(i64, i64, i64, i64)>,
}

impl Portrait {
    fn open(path: &str, rows: i32, finder: &mut FaceDetector) -> Result<Self, String> {
        let frame = resized(
            &detect::read_image(&crate::fixtures::path(path)?, 0.0)?,
            rows,
        )?;
        let found = finder.detect(&detect::to_mat(&frame)?)?;
        let eyes = found
            .iter()
            .max_by(|a, b| a.score.total_cmp(&b.score))
            .map_or(Vec::new(), |d| {
                let (r, l) = (d.landmarks[0], d.landmarks[1]);
                let span = ((l.0 - r.0).powi(2) + (l.1 - r.1).powi(2)).sqrt();
                let (hw, hh) = ((0.3 * span).round() as i64, (0.16 * span).round() as i64);
                [r, l]
                    .iter()
                    .map(|e| (e.0.round() as i64, e.1.round() as i64, hw.max(2), hh.max(1)))
                    .collect()
            });
        Ok(Portrait { frame, eyes })
    }

    /// The portrait with its eyelids `closed` of the way down: each eye's box, from the top,
    /// takes the colour of the lid just above it.
    fn blinking(&self, closed: f32) -> Frame {
        let mut f = self.frame.clone();
        let (w, h) = (f.width as i64, f.height as i64);
        let bgr = Arc::make_mut(&mut f.bgr);
        for &(cx, cy, hw, hh) in &self.eyes {
            let lid_y = (cy - 2 * hh).clamp(0, h - 1);
            let down = cy - hh + ((2 * hh + 1) as f32 * closed).round() as i64;
            for y in (cy - hh).max(0)..down.min(h) {
                for x in (cx - hw).max(0)..(cx + hw + 1).min(w) {
                    let (o, lid) = (((y * w + x) * 3) as usize, ((lid_y * w + x) * 3) as usize);
                    for k in 0..3 {
                        bgr[o + k] = bgr[lid + k];
                    }
                }
            }
        }
        f
    }
}

/// A frame through JPEG at `quality` and back.
fn through_jpeg(f: Frame, quality: i32) -> Result<Frame, String> {
    let cv = |e: opencv::Error| format!("JPEG at quality {quality}: {e}");
    let mut bytes = Vector::<u8>::new();
    let params = Vector::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, quality]);
    imgcodecs::imencode(".jpg", &detect::to_mat(&f)?, &mut bytes, &params).map_err(cv)?;
    let m = imgcodecs::imdecode(&bytes, imgcodecs::IMREAD_COLOR).map_err(cv)?;
    detect::from_mat(&m, f.t)
}

/// The composite `spec` describes; the same jitter, flicker and blinks every time.
pub fn talking_beside_portraits(spec: &CompositeSpec) -> Result<Composite, String> {
    let rows = spec.rows;
    let clip: Vec<Frame> = frames(&crate::fixtures::path("video/carphone_pristine.mp4")?)?
        .map(|f| f.and_then(|f| resized(&f, rows)))
        .collect::<Result<_, _>>()?;
    let model = crate::fixtures::path("models/face_detection_yunet_2023mar.onnx")?;
    let mut finder = FaceDetector::open(FaceModel::Yunet, &model, 0.8, 1.0)?;
    let portraits: Vec<Portrait> = ["faces/astronaut.png", "faces/grace_hopper.jpg"]
        .iter()
        .map(|p| Portrait::open(p, rows, &mut finder))
        .collect::<Result<_, _>>()?;
    let mut seed = 0x2545_f491_u64 + spec.talker_slot as u64;
    let mut uniform = move || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 33) % 1000) as f64 / 1000.0
    };
    // Frame index of each portrait's next blink.
    let mut next_blink: Vec<usize> = (0..portraits.len()).map(|k| 10 + 13 * k).collect();
    let mut out = Vec::with_capacity(clip.len());
    for (i, f) in clip.iter().enumerate() {
        let mut canvas = vec![BACKGROUND; (WIDTH * HEIGHT * 3) as usize];
        paste(&mut canvas, f, SLOTS[spec.talker_slot], HEIGHT / 2, 1.0);
        let others = (0..SLOTS.len()).filter(|&k| k != spec.talker_slot);
        for (p, (portrait, slot)) in portraits.iter().zip(others).enumerate() {
            let (dx, dy, gain) = match spec.portraits {
                Portraits::Still => (0, 0, 1.0),
                Portraits::Jittered | Portraits::Blinking => (
                    (uniform() * 5.0) as i64 - 2,
                    (uniform() * 5.0) as i64 - 2,
                    0.97 + 0.06 * uniform(),
                ),
            };
            let blink = i.checked_sub(next_blink[p]).and_then(|k| BLINK.get(k));
            if i >= next_blink[p] + BLINK.len() {
                // People blink every few seconds; here every 0.8-1.6 s, so a 4-s clip holds
                // several.
                next_blink[p] = i + 24 + (uniform() * 24.0) as usize;
            }
            let blinking;
            let picture = match blink {
                Some(&closed) if spec.portraits == Portraits::Blinking => {
                    blinking = portrait.blinking(closed);
                    &blinking
                }
                _ => &portrait.frame,
            };
            paste(
                &mut canvas,
                picture,
                SLOTS[slot] + dx,
                HEIGHT / 2 + dy,
                gain,
            );
        }
        let frame = Frame {
            t: f.t,
            width: WIDTH as u32,
            height: HEIGHT as u32,
            bgr: Arc::new(canvas),
        };
        out.push(match spec.jpeg_quality {
            Some(q) => through_jpeg(frame, q)?,
            None => frame,
        });
    }
    Ok(Composite {
        duration_s: clip.last().map_or(0.0, |f| f.t),
        frames: out,
        talker_slot: spec.talker_slot,
    })
}
