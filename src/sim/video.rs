//! What the robot's camera sees in a simulated meeting, at its current heading.
//!
//! A 640 × 480 view rendered per frame: a panorama of the room's walls (so the view moves as
//! the robot turns), and each person's photo placed at the bearing and height their position
//! gives, scaled by their distance, with a mouth shaped by their own voice (the same dry signal
//! the microphones hear: its low band opens the jaw, its high band spreads the lips; see
//! `AudioScene::articulation`). Speaking or not, people blink,
//! nod, glance aside and smile, each at their own pace ([`Gesture`]), so a listener's face is
//! never a still picture. The face, eye and mouth positions in each photo were annotated by
//! hand ([`PHOTOS`]), so the true bearing of every face is known independently of any detector.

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

/// A fixture photo's face, annotated by hand: the face box (forehead to chin), the mouth
/// (center x, y, width) and the eyes (center x, y, half width).
pub struct Photo {
    pub name: &'static str,
    pub face: (u32, u32, u32, u32),
    pub mouth: (u32, u32, u32),
    pub eyes: [(u32, u32, u32); 2],
    /// The part of the photo that is shown (head and shoulders).
    pub crop: (u32, u32, u32, u32),
}

pub const PHOTOS: [Photo; 2] = [
    Photo {
        name: "astronaut",
        face: (180, 62, 268, 178),
        mouth: (224, 147, 30),
        eyes: [(203, 101, 10), (245, 103, 10)],
        crop: (140, 20, 310, 210),
    },
    Photo {
        name: "grace_hopper",
        face: (180, 105, 350, 318),
        mouth: (262, 262, 58),
        eyes: [(222, 171, 10), (304, 169, 10)],
        crop: (140, 40, 390, 350),
    },
];

struct Sprite {
    bgr: Vec<u8>,
    w: usize,
    h: usize,
    /// Face center, mouth (x, y, width) and eyes (x, y, half width) in sprite pixels.
    face_center: (f64, f64),
    mouth: (f64, f64, f64),
    eyes: [(f64, f64, f64); 2],
    /// The colour of each closed eyelid: the skin just below the eye.
    lids: [[u8; 3]; 2],
    /// Face height in pixels.
    face_px: f64,
    person: usize,
    azimuth_deg: f64,
    distance_m: f64,
    sway_deg: f64,
}

pub struct VideoScene {
    sprites: Vec<Sprite>,
    /// Wall colors by tenth of a degree of azimuth (scenario frame).
    panorama: Vec<[u8; 3]>,
    /// Per row of the frame, each of the 256 levels darkened as that row is, toward the floor.
    shading: Vec<[u8; 256]>,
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
            let eyes = photo.eyes.map(|(x, y, hw)| {
                (
                    (x - cx0) as f64 * scale,
                    (y - cy0) as f64 * scale,
                    hw as f64 * scale,
                )
            });
            let lids = eyes.map(|(x, y, hw)| skin_below(&bgr, w, h, (x, y, hw)));
            sprites.push(Sprite {
                bgr,
                w,
                h,
                face_center: fc,
                mouth,
                eyes,
                lids,
                face_px,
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
        let shading = (0..HEIGHT as usize)
            .map(|y| {
                let shade = 1.0 - 0.45 * (y as f64 / HEIGHT as f64);
                std::array::from_fn(|v| (v as f64 * shade) as u8)
            })
            .collect();
        Ok(VideoScene {
            sprites,
            panorama,
            shading,
        })
    }

    /// The true bearing (from the optical axis, positive left) of each visible person's face at
    /// simulated time `t` with the robot facing `heading_deg` (scenario frame).
    pub fn bearings(&self, t: f64, heading_deg: f64) -> Vec<(usize, f64)> {
        self.sprites
            .iter()
            .map(|s| (s.person, wrap_delta(s.azimuth_at(t), heading_deg)))
            .filter(|(_, b)| b.abs() < HFOV_DEG / 2.0)
            .collect()
    }

    /// The frame at simulated time `t`, facing `heading_deg` (scenario frame).
    pub fn render(&self, t: f64, heading_deg: f64, audio: &AudioScene) -> Frame {
        let (w, h) = (WIDTH as usize, HEIGHT as usize);
        // The room behind: each column's colour through its row's shading, in the order of
        // memory (the room was most of the frame's CPU when each pixel was shaded on its own,
        // column by column).
        let columns: Vec<u8> = (0..w)
            .flat_map(|x| {
                let az = wrap_360(heading_deg + bearing_deg(x as f64 + 0.5, w as f64, HFOV_DEG));
                self.panorama[((az * 10.0) as usize).min(3599)]
            })
            .collect();
        let mut px = vec![0u8; w * h * 3];
        for (row, shaded) in px.chunks_exact_mut(w * 3).zip(&self.shading) {
            for (p, &c) in row.iter_mut().zip(&columns) {
                *p = shaded[c as usize];
            }
        }
        for s in &self.sprites {
            let bearing = wrap_delta(s.azimuth_at(t), heading_deg);
            if bearing.abs() > HFOV_DEG / 2.0 + 15.0 {
                continue;
            }
            let gesture = Gesture::at(t, s.person);
            let (col, row, _) = face_geometry(bearing, s.distance_m);
            let (x0, y0) = (
                (col - s.face_center.0).round() as i64,
                (row - s.face_center.1 + gesture.nod * NOD_DEPTH * s.face_px).round() as i64,
            );
            let mouth = audio.articulation(s.person, t);
            let opening = (mouth.open as f64 * 0.8).clamp(0.0, 1.0);
            // Spread lips (/i/, /s/) are wider and rounded ones (/u/, /o/) narrower than at rest.
            let half_width = 0.36 * (0.85 + 0.5 * mouth.spread as f64).min(1.2);
            let (mx, my, mw) = s.mouth;
            for y in 0..s.h {
                for x in 0..s.w {
                    let (tx, ty) = (x0 + x as i64, y0 + y as i64);
                    if tx < 0 || ty < 0 || tx >= w as i64 || ty >= h as i64 {
                        continue;
                    }
                    let o = (ty as usize * w + tx as usize) * 3;
                    // The open mouth: a dark ellipse, as high as the jaw opens and as wide as
                    // the lips spread, the upper teeth showing under its top once it is well
                    // open.
                    let (dx, dy) = (
                        (x as f64 - mx) / (half_width * mw),
                        (y as f64 - my) / (0.22 * mw * opening + 1e-6),
                    );
                    if opening > 0.05 && dx * dx + dy * dy <= 1.0 {
                        let teeth = opening > 0.35 && dy < -0.55;
                        let c = if teeth { [205, 210, 215] } else { [40, 30, 60] };
                        px[o..o + 3].copy_from_slice(&c);
                    } else {
                        px[o..o + 3].copy_from_slice(&s.pixel(x, y, &gesture));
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

/// How far a nod dips the head, as a share of the face's height.
const NOD_DEPTH: f64 = 0.06;
/// How far a glance turns the head aside, degrees of bearing.
const GLANCE_DEG: f64 = 1.5;
/// How much wider a full smile makes the mouth.
const SMILE_WIDENING: f64 = 0.15;

/// What a face does at a moment besides speaking, each from 0 (not at all) to 1 (fully): its
/// eyelids closed, its head dipped in a nod, turned aside in a glance (signed), its mouth
/// widened in a smile. Each comes once in every slot of a few seconds, at a time of its own per
/// person and slot (a 0.2-s blink every 4 s on average, a 0.8-s nod every 8 s, a 1.6-s glance
/// every 12 s, a 2.5-s smile every 16 s), the same on every run.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Gesture {
    pub blink: f64,
    pub nod: f64,
    pub glance: f64,
    pub smile: f64,
}

impl Gesture {
    pub fn at(t: f64, person: usize) -> Gesture {
        let glance = recurring(t, person, 3, 12.0, 1.6);
        Gesture {
            blink: recurring(t, person, 1, 4.0, 0.2),
            nod: recurring(t, person, 2, 8.0, 0.8),
            glance: if hash(person, 3, 0).is_multiple_of(2) {
                glance
            } else {
                -glance
            },
            smile: recurring(t, person, 4, 16.0, 2.5),
        }
    }
}

/// The rise and fall (a half sine, 0 to 1 and back) of a gesture lasting `duration` s that
/// happens once in every `slot_s` s, at a time drawn anew in each slot; 0 between.
fn recurring(t: f64, person: usize, kind: u64, slot_s: f64, duration: f64) -> f64 {
    if t < 0.0 {
        return 0.0;
    }
    let k = (t / slot_s).floor() as u64;
    let start = k as f64 * slot_s + (slot_s - duration).max(0.0) * unit(hash(person, kind, k));
    let phase = (t - start) / duration;
    if (0.0..1.0).contains(&phase) {
        (std::f64::consts::PI * phase).sin()
    } else {
        0.0
    }
}

/// A well-mixed 64-bit hash of a person, a kind of gesture and an occurrence (splitmix64).
fn hash(person: usize, kind: u64, k: u64) -> u64 {
    let mut z = (person as u64)
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(kind.wrapping_mul(0xBF58_476D_1CE4_E5B9))
        .wrapping_add(k.wrapping_mul(0x94D0_49BB_1331_11EB));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A hash as a number in [0, 1).
fn unit(h: u64) -> f64 {
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// The mean colour of the sprite's row just below an eye (x, y, half width), across its width.
fn skin_below(bgr: &[u8], w: usize, h: usize, (x, y, hw): (f64, f64, f64)) -> [u8; 3] {
    let hh = 0.45 * hw;
    let row = ((y + hh + 1.0).round() as usize).min(h - 1);
    let (a, b) = (
        (x - hw).max(0.0) as usize,
        ((x + hw).ceil() as usize).min(w - 1),
    );
    let mut acc = [0u32; 3];
    for xx in a..=b {
        for (k, v) in acc.iter_mut().enumerate() {
            *v += bgr[(row * w + xx) * 3 + k] as u32;
        }
    }
    acc.map(|v| (v / (b + 1 - a) as u32) as u8)
}

impl Sprite {
    /// The person's azimuth at `t`: where they sit, their sway and their glances.
    fn azimuth_at(&self, t: f64) -> f64 {
        self.azimuth_deg
            + sway(self.sway_deg, t, self.person)
            + GLANCE_DEG * Gesture::at(t, self.person).glance
    }

    /// The sprite's pixel at (x, y) under `gesture`: eyelids drawn down over the eyes as far as
    /// the blink has closed them, and the mouth region stretched sideways about the mouth's
    /// center in a smile (fading to nothing at the region's edges, so the face stays whole).
    fn pixel(&self, x: usize, y: usize, gesture: &Gesture) -> [u8; 3] {
        let (fx, fy) = (x as f64, y as f64);
        if gesture.blink > 0.0 {
            for ((ex, ey, hw), lid) in self.eyes.iter().zip(&self.lids) {
                let hh = 0.45 * hw;
                if (fx - ex).abs() <= *hw
                    && fy >= ey - hh
                    && fy < ey - hh + 2.0 * hh * gesture.blink
                {
                    return *lid;
                }
            }
        }
        let (mut sx, sy) = (fx, fy);
        if gesture.smile > 0.0 {
            let (mx, my, mw) = self.mouth;
            let (u, v) = ((fx - mx) / (0.9 * mw), (fy - my) / (0.4 * mw));
            if u.abs() < 1.0 && v.abs() < 1.0 {
                let weight = (1.0 - u.abs()) * (1.0 - v * v);
                let stretch = 1.0 + SMILE_WIDENING * gesture.smile * weight;
                sx = mx + (fx - mx) / stretch;
            }
        }
        let (ix, iy) = (
            (sx.round() as usize).min(self.w - 1),
            (sy as usize).min(self.h - 1),
        );
        let o = (iy * self.w + ix) * 3;
        [self.bgr[o], self.bgr[o + 1], self.bgr[o + 2]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Start times of each occurrence of a gesture over `[0, until)`, scanned every 5 ms.
    fn starts(until: f64, of: impl Fn(f64) -> f64) -> Vec<f64> {
        let mut out = Vec::new();
        let mut was = 0.0;
        for i in 0..(until * 200.0) as usize {
            let t = i as f64 / 200.0;
            let now = of(t).abs();
            if now > 0.0 && was == 0.0 {
                out.push(t);
            }
            was = now;
        }
        out
    }

    #[test]
    fn everyone_blinks_nods_glances_and_smiles_once_a_slot_each_at_their_own_times() {
        let mut blink_starts = Vec::new();
        for person in 0..4 {
            let g = |t| Gesture::at(t, person);
            let blinks = starts(48.0, |t| g(t).blink);
            let nods = starts(48.0, |t| g(t).nod);
            let glances = starts(48.0, |t| g(t).glance);
            let smiles = starts(48.0, |t| g(t).smile);
            for (name, found, slot) in [
                ("blinks", &blinks, 4.0),
                ("nods", &nods, 8.0),
                ("glances", &glances, 12.0),
                ("smiles", &smiles, 16.0),
            ] {
                assert_eq!(found.len(), (48.0 / slot) as usize, "{name}: {found:?}");
                for (k, t) in found.iter().enumerate() {
                    assert!(
                        (k as f64 * slot..(k + 1) as f64 * slot).contains(t),
                        "{name}: {found:?}"
                    );
                }
            }
            // Every value is a share of the way.
            for i in 0..4800 {
                let g = g(i as f64 / 100.0);
                for v in [g.blink, g.nod, g.glance.abs(), g.smile] {
                    assert!((0.0..=1.0).contains(&v), "{g:?}");
                }
            }
            blink_starts.push(blinks);
        }
        // Nobody blinks in step with anyone else.
        for a in 0..blink_starts.len() {
            for b in a + 1..blink_starts.len() {
                assert_ne!(blink_starts[a], blink_starts[b]);
            }
        }
    }
}
