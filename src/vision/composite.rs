//! Labelled composites for speaking-face tests and benchmarks: the fetched talking-face clip
//! (carphone: a man talking throughout) beside the two fixture portraits on a 640x480 canvas,
//! the talker in one of three places. The portraits jitter by up to 2 px and flicker by up to
//! 3% every frame, like a handheld camera in changing light, so a detector that mistakes rigid
//! motion for speech is caught. The label is the talker's place.

use super::detect;
use super::offline::frames;
use crate::messages::Frame;
use opencv::core::{Mat, Size};
use opencv::imgproc;
use std::sync::Arc;

/// Column of the center of each place.
pub const SLOTS: [i64; 3] = [107, 320, 533];
const WIDTH: i64 = 640;
const HEIGHT: i64 = 480;
/// Height every picture is scaled to: faces of 60-80 px, as at 1.5-2 m from the robot.
const ROWS: i32 = 180;
const BACKGROUND: u8 = 110;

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

/// The composite with the talker at `SLOTS[talker_slot]`; the same jitter every time.
pub fn talking_beside_portraits(talker_slot: usize) -> Result<Composite, String> {
    let clip: Vec<Frame> = frames(&crate::fixtures::path("video/carphone_pristine.mp4")?)?
        .map(|f| f.and_then(|f| resized(&f, ROWS)))
        .collect::<Result<_, _>>()?;
    let portraits: Vec<Frame> = ["faces/astronaut.png", "faces/grace_hopper.jpg"]
        .iter()
        .map(|p| resized(&detect::read_image(&crate::fixtures::path(p)?, 0.0)?, ROWS))
        .collect::<Result<_, _>>()?;
    let mut seed = 0x2545_f491_u64 + talker_slot as u64;
    let mut uniform = move || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 33) % 1000) as f64 / 1000.0
    };
    let mut out = Vec::with_capacity(clip.len());
    for f in &clip {
        let mut canvas = vec![BACKGROUND; (WIDTH * HEIGHT * 3) as usize];
        paste(&mut canvas, f, SLOTS[talker_slot], HEIGHT / 2, 1.0);
        let others = (0..SLOTS.len()).filter(|&k| k != talker_slot);
        for (portrait, slot) in portraits.iter().zip(others) {
            let (dx, dy) = ((uniform() * 5.0) as i64 - 2, (uniform() * 5.0) as i64 - 2);
            let gain = 0.97 + 0.06 * uniform();
            paste(
                &mut canvas,
                portrait,
                SLOTS[slot] + dx,
                HEIGHT / 2 + dy,
                gain,
            );
        }
        out.push(Frame {
            t: f.t,
            width: WIDTH as u32,
            height: HEIGHT as u32,
            bgr: Arc::new(canvas),
        });
    }
    Ok(Composite {
        duration_s: clip.last().map_or(0.0, |f| f.t),
        frames: out,
        talker_slot,
    })
}
