//! What the robot's camera sees in a simulated meeting, at its current heading.
//!
//! A 640 × 480 view rendered per frame: a panorama of the room's walls (so the view moves as
//! the robot turns), and each person's photo placed at the bearing and height their position
//! gives, scaled by their distance, with a mouth that opens and closes with their own voice
//! (the envelope of the same dry signal the microphones hear). The face and mouth positions in
//! each photo were annotated by hand ([`PHOTOS`]), so the true bearing of every face is known
//! independently of any detector.

use super::audio::AudioScene;
use super::scenario::Scenario;
use crate::angles::{wrap_360, wrap_delta};
use crate::messages::Frame;
use crate::vision::track::{bearing_deg, column_at};
use std::sync::Arc;

pub const WIDTH: u32 = 640;
pub const HEIGHT: u32 = 480;
pub const HFOV_DEG: f64 = 60.0;
const CAMERA_HEIGHT_M: f64 = 0.6;
/// The camera looks up at seated faces (the paper's adjustable camera).
const CAMERA_TILT_DEG: f64 = 12.0;
const FACE_HEIGHT_M: f64 = 0.22;

/// A fixture photo's face, annotated by hand: the face box (forehead to chin) and the mouth.
pub struct Photo {
    pub name: &'static str,
    pub face: (u32, u32, u32, u32),
    pub mouth: (u32, u32, u32),
    /// The part of the photo that is shown (head and shoulders).
    pub crop: (u32, u32, u32, u32),
}

pub const PHOTOS: [Photo; 2] = [
    Photo {
        name: "astronaut",
        face: (180, 62, 268, 178),
        mouth: (224, 147, 30),
        crop: (140, 20, 310, 210),
    },
    Photo {
        name: "grace_hopper",
        face: (180, 105, 350, 318),
        mouth: (262, 262, 58),
        crop: (140, 40, 390, 350),
    },
];

struct Sprite {
    bgr: Vec<u8>,
    w: usize,
    h: usize,
    /// Face center and mouth (x, y, width) in sprite pixels.
    face_center: (f64, f64),
    mouth: (f64, f64, f64),
    person: usize,
    azimuth_deg: f64,
    distance_m: f64,
    sway_deg: f64,
}

pub struct VideoScene {
    sprites: Vec<Sprite>,
    /// Wall colors by tenth of a degree of azimuth (scenario frame).
    panorama: Vec<[u8; 3]>,
}

/// Where a face of a person at `distance` appears: (column of its center given its bearing,
/// row of its center), and its box height in pixels.
pub fn face_geometry(bearing: f64, distance: f64) -> (f64, f64, f64) {
    let f = (WIDTH as f64 / 2.0) / (HFOV_DEG.to_radians() / 2.0).tan();
    let elevation = ((super::audio::MOUTH_HEIGHT_M + 0.08 - CAMERA_HEIGHT_M) / distance).atan();
    let row = HEIGHT as f64 / 2.0 - f * (elevation - CAMERA_TILT_DEG.to_radians()).tan();
    (
        column_at(bearing, WIDTH as f64, HFOV_DEG),
        row,
        f * FACE_HEIGHT_M / distance,
    )
}

impl VideoScene {
    pub fn build(s: &Scenario) -> Result<VideoScene, String> {
        let mut sprites = Vec::new();
        for (pi, p) in s.people.iter().enumerate() {
            let Some(face) = &p.face else { continue };
            let photo = PHOTOS.iter().find(|ph| ph.name == face).ok_or_else(|| {
                format!(
                    "face \"{face}\" has no annotation (annotated: {})",
                    PHOTOS.iter().map(|p| p.name).collect::<Vec<_>>().join(", ")
                )
            })?;
            let image =
                crate::vision::detect::read_image(&crate::fixtures::face_image(face)?, 0.0)?;
            let (_, _, face_px) = face_geometry(0.0, p.distance_m);
            let scale = face_px / (photo.face.3 - photo.face.1) as f64;
            let (cx0, cy0, cx1, cy1) = photo.crop;
            let (w, h) = (
                ((cx1 - cx0) as f64 * scale).round().max(2.0) as usize,
                ((cy1 - cy0) as f64 * scale).round().max(2.0) as usize,
            );
            let mut bgr = vec![0u8; w * h * 3];
            for y in 0..h {
                for x in 0..w {
                    // Box filter over the source pixels this output pixel covers.
                    let (sx0, sy0) = (cx0 as f64 + x as f64 / scale, cy0 as f64 + y as f64 / scale);
                    let n = (1.0 / scale).ceil().max(1.0) as usize;
                    let mut acc = [0u32; 3];
                    for dy in 0..n {
                        for dx in 0..n {
                            let ix = ((sx0 + dx as f64).min(image.width as f64 - 1.0)) as usize;
                            let iy = ((sy0 + dy as f64).min(image.height as f64 - 1.0)) as usize;
                            let o = (iy * image.width as usize + ix) * 3;
                            for (a, v) in acc.iter_mut().zip(&image.bgr[o..o + 3]) {
                                *a += *v as u32;
                            }
                        }
                    }
                    for (dst, a) in bgr[(y * w + x) * 3..(y * w + x) * 3 + 3]
                        .iter_mut()
                        .zip(acc)
                    {
                        *dst = (a / (n * n) as u32) as u8;
                    }
                }
            }
            let fc = (
                ((photo.face.0 + photo.face.2) as f64 / 2.0 - cx0 as f64) * scale,
                ((photo.face.1 + photo.face.3) as f64 / 2.0 - cy0 as f64) * scale,
            );
            let mouth = (
                (photo.mouth.0 - cx0) as f64 * scale,
                (photo.mouth.1 - cy0) as f64 * scale,
                photo.mouth.2 as f64 * scale,
            );
            sprites.push(Sprite {
                bgr,
                w,
                h,
                face_center: fc,
                mouth,
                person: pi,
                azimuth_deg: p.azimuth_deg,
                distance_m: p.distance_m,
                sway_deg: p.sway_deg,
            });
        }
        // Farthest first, so nearer people are drawn over them.
        sprites.sort_by(|a, b| b.distance_m.total_cmp(&a.distance_m));
        let mut rng = super::room::Rng::new(s.seed ^ 0x0F1E);
        let anchors: Vec<[f64; 3]> = (0..24)
            .map(|_| {
                [
                    60.0 + 140.0 * rng.uniform(),
                    60.0 + 140.0 * rng.uniform(),
                    60.0 + 140.0 * rng.uniform(),
                ]
            })
            .collect();
        let panorama = (0..3600)
            .map(|i| {
                // Smoothly varying wall colors with some edges: features the view can move over.
                let a = i as f64 / 3600.0 * anchors.len() as f64;
                let (k, frac) = (a.floor() as usize % anchors.len(), a.fract());
                let (c0, c1) = (anchors[k], anchors[(k + 1) % anchors.len()]);
                let step = if frac < 0.9 { 0.0 } else { (frac - 0.9) * 10.0 };
                [0, 1, 2].map(|c| (c0[c] * (1.0 - step) + c1[c] * step) as u8)
            })
            .collect();
        Ok(VideoScene { sprites, panorama })
    }

    /// The true bearing (from the optical axis, positive left) of each visible person's face at
    /// simulated time `t` with the robot facing `heading_deg` (scenario frame).
    pub fn bearings(&self, t: f64, heading_deg: f64) -> Vec<(usize, f64)> {
        self.sprites
            .iter()
            .map(|s| {
                (
                    s.person,
                    wrap_delta(s.azimuth_deg + sway(s.sway_deg, t, s.person), heading_deg),
                )
            })
            .filter(|(_, b)| b.abs() < HFOV_DEG / 2.0)
            .collect()
    }

    /// The frame at simulated time `t`, facing `heading_deg` (scenario frame).
    pub fn render(&self, t: f64, heading_deg: f64, audio: &AudioScene) -> Frame {
        let (w, h) = (WIDTH as usize, HEIGHT as usize);
        let mut px = vec![0u8; w * h * 3];
        for x in 0..w {
            let az = wrap_360(heading_deg + bearing_deg(x as f64 + 0.5, w as f64, HFOV_DEG));
            let c = self.panorama[((az * 10.0) as usize).min(3599)];
            for y in 0..h {
                // Darker toward the floor.
                let shade = 1.0 - 0.45 * (y as f64 / h as f64);
                let o = (y * w + x) * 3;
                for k in 0..3 {
                    px[o + k] = (c[k] as f64 * shade) as u8;
                }
            }
        }
        for s in &self.sprites {
            let bearing = wrap_delta(s.azimuth_deg + sway(s.sway_deg, t, s.person), heading_deg);
            if bearing.abs() > HFOV_DEG / 2.0 + 15.0 {
                continue;
            }
            let (col, row, _) = face_geometry(bearing, s.distance_m);
            let (x0, y0) = (
                (col - s.face_center.0).round() as i64,
                (row - s.face_center.1).round() as i64,
            );
            let opening = (audio.envelope(s.person, t) as f64 * 0.8).clamp(0.0, 1.0);
            let (mx, my, mw) = s.mouth;
            for y in 0..s.h {
                for x in 0..s.w {
                    let (tx, ty) = (x0 + x as i64, y0 + y as i64);
                    if tx < 0 || ty < 0 || tx >= w as i64 || ty >= h as i64 {
                        continue;
                    }
                    let o = (ty as usize * w + tx as usize) * 3;
                    let so = (y * s.w + x) * 3;
                    // The open mouth: a dark ellipse whose height follows the voice.
                    let (dx, dy) = (
                        (x as f64 - mx) / (0.36 * mw),
                        (y as f64 - my) / (0.22 * mw * opening + 1e-6),
                    );
                    if opening > 0.05 && dx * dx + dy * dy <= 1.0 {
                        px[o] = 40;
                        px[o + 1] = 30;
                        px[o + 2] = 60;
                    } else {
                        px[o..o + 3].copy_from_slice(&s.bgr[so..so + 3]);
                    }
                }
            }
        }
        Frame {
            t,
            width: WIDTH,
            height: HEIGHT,
            bgr: Arc::new(px),
        }
    }
}

/// Optional head motion: a slow side-to-side sway of `amplitude` degrees.
fn sway(amplitude: f64, t: f64, person: usize) -> f64 {
    amplitude * (2.0 * std::f64::consts::PI * 0.25 * t + person as f64).sin()
}
