//! Who is speaking: lip activity per tracked face, in time with the microphones' voice activity.
//! Pure over grayscale pixels and timestamps.
//!
//! Per face and frame, the mouth region (from YuNet's mouth corners, or the lower face for a
//! box without landmarks) and the eye region are resampled into small patches that move with
//! the face, so head motion is mostly undone; each patch is brightness-normalised. The motion
//! ratio is the mean absolute change of the mouth patch since the last frame over that of the
//! eye region: a nod, a lighting flicker or camera shake moves both, speech moves the mouth.
//! With the microphones' voice activity wired in, the speaking score is the mean ratio over the
//! frames of the current stretch of voice less the face's ratio at rest (frames with no voice
//! near them): a speaker's mouth moves several times more while there is voice, a listener's
//! stays at its resting level. A face speaks when its score passes `threshold` and at least
//! `share_of_top` of the best score in view.
//!
//! Without voice (motion alone; weaker, see README), the score is the face's mean ratio over the
//! window, and a face must also pass a test against its own resting level: how much more its
//! mouth has changed since `GROWTH_LAG_S` ago than since the last frame. Noise (a webcam's JPEG
//! blocks re-quantising a picture that shifts by a pixel) is new in every frame, so a still or
//! blinking face changes as much from one frame as from five; a mouth that speaks moves on over
//! a syllable, so its change grows with the lag. Until a face has enough such frames the
//! verdict says it cannot tell.

use crate::messages::Face;
use std::collections::{BTreeMap, VecDeque};

/// About one syllable: the span over which mouth motion and voice are compared.
const SYLLABLE_S: f64 = 0.3;
/// A pause this long may be a change of speaker.
const TURN_PAUSE_S: f64 = 0.3;
/// Voiced frames needed in the window before a face is judged against the voice.
const MIN_VOICED_FRAMES: usize = 3;
/// Weight of each new resting frame in the resting ratio (about the last 20 frames count).
const REST_RATE: f64 = 0.05;
/// Without voice, the mouth's change since at least this long ago is compared with its change
/// since the last frame: half a syllable, over which a speaking mouth moves on.
const GROWTH_LAG_S: f64 = 0.15;
/// Frames with that comparison needed in the window before a face's verdict without voice is
/// known (about a third of a second at 15 frames a second).
const MIN_GROWTH_FRAMES: usize = 5;
/// Largest shift, in pixels, by which a region is re-aligned with the frame `GROWTH_LAG_S` ago:
/// rigid motion adds up over the lag.
const GROWTH_ALIGN_PX: i32 = 5;
/// Added to the mouth's frame-to-frame change before dividing by it: a perfectly still,
/// noiseless face changes by nothing at any lag.
const GROWTH_FLOOR: f64 = 0.01;
const MOUTH_W: usize = 24;
const MOUTH_H: usize = 12;
const FACE_W: usize = 24;
const FACE_H: usize = 16;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LipConfig {
    pub window_s: f64,
    /// Voice-locked motion (with voice) or mean motion ratio (without) above which a face is
    /// speaking.
    pub threshold: f64,
    /// Least score, as a share of the highest in view, for a face to be speaking too.
    pub share_of_top: f64,
    /// Least share of voiced time in the window for anyone to be speaking.
    pub min_voiced_share: f64,
    /// Without voice: least growth of the mouth's change from one frame to `GROWTH_LAG_S` (mean
    /// over the window) for a face to be speaking; a still face's is about 1.
    pub min_growth: f64,
}

impl LipConfig {
    /// For a lip detector without voice activity wired in (`avatar faces`, the paper's
    /// pipeline): the score is then the mean motion ratio, and a still face's is about 0.25.
    pub fn motion_only() -> Self {
        LipConfig {
            threshold: 0.4,
            ..LipConfig::default()
        }
    }
}

impl Default for LipConfig {
    fn default() -> Self {
        LipConfig {
            window_s: 1.5,
            threshold: 1.0,
            share_of_top: 0.5,
            min_voiced_share: 0.15,
            // Chosen on the development composites (MJPEG quality 75): the talker's window
            // means were 1.29 or more, still, jittered and blinking portraits' 1.09 or less.
            min_growth: 1.2,
        }
    }
}

/// A grayscale image.
pub struct Gray<'a> {
    pub width: usize,
    pub height: usize,
    pub pixels: &'a [u8],
}

/// Where a sample at `x` falls on an axis `len` pixels long, clamped to it: the pixel before
/// it, the one after, and its weight toward the latter.
#[derive(Clone, Copy)]
struct Tap {
    before: usize,
    after: usize,
    weight: f32,
}

impl Tap {
    fn at(x: f32, len: usize) -> Tap {
        let x = x.clamp(0.0, (len - 1) as f32);
        let before = x.floor() as usize;
        Tap {
            before,
            after: (before + 1).min(len - 1),
            weight: x - before as f32,
        }
    }
}

impl Gray<'_> {
    /// The region centred at (cx, cy), `w` × `h` pixels, resampled bilinearly to `pw` × `ph`
    /// into `p` and normalised to zero mean and unit spread.
    fn patch(&self, (cx, cy, w, h): Region, pw: usize, ph: usize, p: &mut Vec<f32>) {
        // A column's taps are the same in every row: found once, not per sample (the patches
        // are a few percent of a simulated meeting's CPU).
        let columns: Vec<Tap> = (0..pw)
            .map(|i| Tap::at(cx - w / 2.0 + (i as f32 + 0.5) * w / pw as f32, self.width))
            .collect();
        p.clear();
        for j in 0..ph {
            let row = Tap::at(cy - h / 2.0 + (j as f32 + 0.5) * h / ph as f32, self.height);
            let above = &self.pixels[row.before * self.width..][..self.width];
            let below = &self.pixels[row.after * self.width..][..self.width];
            let fy = row.weight;
            p.extend(columns.iter().map(|c| {
                let fx = c.weight;
                (above[c.before] as f32 * (1.0 - fx) + above[c.after] as f32 * fx) * (1.0 - fy)
                    + (below[c.before] as f32 * (1.0 - fx) + below[c.after] as f32 * fx) * fy
            }));
        }
        normalise(p);
    }
}

/// `p` less its mean, over its spread (at least 4 levels, so a flat region is not blown up).
fn normalise(p: &mut [f32]) {
    let mean = p.iter().sum::<f32>() / p.len() as f32;
    let sd = (p.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / p.len() as f32)
        .sqrt()
        .max(4.0);
    p.iter_mut().for_each(|v| *v = (*v - mean) / sd);
}

type Region = (f32, f32, f32, f32);

/// A past frame: capture time and a copy of its pixels.
struct Stored {
    t: f64,
    width: usize,
    height: usize,
    pixels: Vec<u8>,
}

impl Stored {
    fn gray(&self) -> Gray<'_> {
        Gray {
            width: self.width,
            height: self.height,
            pixels: &self.pixels,
        }
    }
}

struct FaceState {
    /// (capture time, mouth motion / face motion).
    ratios: VecDeque<(f64, f64)>,
    /// Without voice: (capture time, the mouth's change since the last frame, its change since
    /// `GROWTH_LAG_S` ago).
    growth: VecDeque<(f64, f64, f64)>,
    /// The ratio at rest (no voice around), learnt from covered unvoiced frames.
    rest: Option<f64>,
    /// Capture time up to which frames have been folded into `rest`.
    rest_until: f64,
}

pub struct LipCore {
    cfg: LipConfig,
    faces: BTreeMap<u64, FaceState>,
    /// (start, end, voiced) of recent VAD frames.
    voice: VecDeque<(f64, f64, bool)>,
    voice_wired: bool,
    /// Recent frames, oldest first: motion is measured against the last, and without voice
    /// growth against the newest at least `GROWTH_LAG_S` old.
    history: VecDeque<Stored>,
    /// Patch buffers, reused from frame to frame.
    now: Vec<f32>,
    then: Vec<f32>,
}

/// Largest shift, in pixels, by which a region is re-aligned with the last frame.
const ALIGN_PX: i32 = 3;

/// How much `region` changed since `previous` once re-aligned: the least mean absolute
/// difference over shifts of up to `align_px`. A face that only moves (jitter, a nod, camera
/// shake) aligns back to nearly nothing; a mouth that opens or closes cannot.
fn residual(
    image: &Gray<'_>,
    previous: &Gray<'_>,
    region: Region,
    (pw, ph): (usize, usize),
    align_px: i32,
    (now, then): (&mut Vec<f32>, &mut Vec<f32>),
) -> f64 {
    let (cx, cy, w, h) = region;
    image.patch(region, pw, ph, now);
    let mut best = f64::INFINITY;
    for dy in -align_px..=align_px {
        for dx in -align_px..=align_px {
            previous.patch((cx + dx as f32, cy + dy as f32, w, h), pw, ph, then);
            best = best.min(mean_abs_diff(now, then));
        }
    }
    best
}

fn mean_ratio(state: &FaceState) -> f64 {
    state.ratios.iter().map(|r| r.1).sum::<f64>() / state.ratios.len().max(1) as f64
}

/// How much more the mouth changed over `GROWTH_LAG_S` than from frame to frame, over the
/// window; `None` while too few frames have been compared to tell.
fn growth(state: &FaceState) -> Option<f64> {
    if state.growth.len() < MIN_GROWTH_FRAMES {
        return None;
    }
    let (step, lagged) = state
        .growth
        .iter()
        .fold((0.0, 0.0), |(s, l), g| (s + g.1, l + g.2));
    let n = state.growth.len() as f64;
    Some((lagged / n) / (step / n + GROWTH_FLOOR))
}

/// The face's ratio that a fifth of the window's frames fall below.
fn low_ratio(state: &FaceState) -> f64 {
    let mut r: Vec<f64> = state.ratios.iter().map(|r| r.1).collect();
    r.sort_by(f64::total_cmp);
    r.get(r.len() / 5).copied().unwrap_or(0.0)
}

fn mean_abs_diff(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() as f64)
        .sum::<f64>()
        / a.len().max(1) as f64
}

/// A face's verdict for one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LipVerdict {
    pub id: u64,
    pub score: f64,
    /// False also while the verdict is not `known`.
    pub speaking: bool,
    /// False while the face has not been seen long enough to tell (without voice: fewer than
    /// `MIN_GROWTH_FRAMES` frames compared over `GROWTH_LAG_S`).
    pub known: bool,
    /// Without voice, once known: the growth of the mouth's change over `GROWTH_LAG_S`.
    pub growth: Option<f64>,
}

impl LipCore {
    pub fn new(cfg: LipConfig) -> Self {
        LipCore {
            cfg,
            faces: BTreeMap::new(),
            voice: VecDeque::new(),
            voice_wired: false,
            history: VecDeque::new(),
            now: Vec::with_capacity(MOUTH_W * MOUTH_H),
            then: Vec::with_capacity(MOUTH_W * MOUTH_H),
        }
    }

    /// A VAD frame `[t, t_end)`.
    pub fn on_voice(&mut self, t: f64, t_end: f64, voiced: bool) {
        self.voice_wired = true;
        self.voice.push_back((t, t_end, voiced));
        while self
            .voice
            .front()
            .is_some_and(|v| t_end - v.1 > self.cfg.window_s * 2.0 + 1.0)
        {
            self.voice.pop_front();
        }
    }

    /// Share of voiced time in `[t0, t1)`.
    fn voiced_share(&self, t0: f64, t1: f64) -> f64 {
        let (mut voiced, mut total) = (0.0, 0.0);
        for &(a, b, v) in &self.voice {
            let overlap = (b.min(t1) - a.max(t0)).max(0.0);
            total += overlap;
            if v {
                voiced += overlap;
            }
        }
        if total > 0.0 { voiced / total } else { 0.0 }
    }

    /// How much more the mouth moves while there is voice than at rest: the mean motion ratio
    /// over the window's voiced frames less the face's resting ratio. A speaker's mouth moves
    /// several times more than at rest; a listener's ratio stays at its resting level however
    /// much the head sways, because sway moves the upper face too.
    fn voice_locked_motion(&self, state: &FaceState) -> f64 {
        // Voice frames reach us later than the video (the audio path buffers a block), so only
        // frames whose syllable the VAD has already covered are judged.
        // Only the current stretch of voice counts: after a pause as long as a change of turn
        // someone else may be talking, and a mouth that moved before says nothing about now.
        let heard_until = self.voice.back().map_or(f64::NEG_INFINITY, |v| v.1);
        let mut voiced = Vec::new();
        let mut last_voiced = f64::NEG_INFINITY;
        for p in state.ratios.iter().filter(|p| p.0 <= heard_until) {
            if self.voiced_share(p.0 - SYLLABLE_S, p.0) >= 0.5 {
                voiced.push(p.1);
                last_voiced = p.0;
            } else if p.0 - last_voiced >= TURN_PAUSE_S {
                voiced.clear();
            }
        }
        if voiced.len() < MIN_VOICED_FRAMES {
            return 0.0;
        }
        // A face first seen while someone talks has no resting frames yet: its mouth closes
        // between syllables, so its lowest ratios stand in for rest until a pause comes.
        let rest = state.rest.unwrap_or_else(|| low_ratio(state));
        voiced.iter().sum::<f64>() / voiced.len() as f64 - rest
    }

    /// Folds the frames the VAD has covered since the last call into the face's resting ratio.
    fn update_rest(&self, state: &mut FaceState) {
        let heard_until = self.voice.back().map_or(f64::NEG_INFINITY, |v| v.1);
        for &(t, ratio) in state
            .ratios
            .iter()
            .filter(|p| p.0 > state.rest_until && p.0 <= heard_until)
        {
            if self.voiced_share(t - SYLLABLE_S, t + SYLLABLE_S) == 0.0 {
                state.rest = Some(state.rest.map_or(ratio, |r| r + REST_RATE * (ratio - r)));
            }
        }
        state.rest_until = state.rest_until.max(heard_until);
    }

    /// The mouth and upper-face regions, each (center x, center y, width, height).
    fn regions(f: &Face) -> (Region, Region) {
        match f.landmarks {
            Some(l) => {
                let (rm, lm) = (l[3], l[4]);
                let span = ((lm.0 - rm.0).powi(2) + (lm.1 - rm.1).powi(2))
                    .sqrt()
                    .max(4.0);
                let mouth = (
                    (rm.0 + lm.0) / 2.0,
                    (rm.1 + lm.1) / 2.0 + 0.1 * span,
                    1.5 * span,
                    0.9 * span,
                );
                // The eyes and brow: they move with the head, not with speech.
                let eyes = ((l[0].0 + l[1].0) / 2.0, (l[0].1 + l[1].1) / 2.0);
                let eye_span = ((l[1].0 - l[0].0).powi(2) + (l[1].1 - l[0].1).powi(2))
                    .sqrt()
                    .max(4.0);
                let upper = (
                    eyes.0,
                    eyes.1 - 0.1 * eye_span,
                    1.6 * eye_span,
                    0.6 * eye_span,
                );
                (mouth, upper)
            }
            None => (
                (f.x + 0.5 * f.w, f.y + 0.8 * f.h, 0.5 * f.w, 0.25 * f.h),
                (f.x + 0.5 * f.w, f.y + 0.4 * f.h, 0.7 * f.w, 0.4 * f.h),
            ),
        }
    }

    /// One frame at capture time `t`: a verdict per face.
    pub fn on_frame(&mut self, t: f64, image: &Gray<'_>, faces: &[Face]) -> Vec<LipVerdict> {
        let seen: Vec<u64> = faces.iter().map(|f| f.id).collect();
        self.faces.retain(|id, _| seen.contains(id));
        let window = self.cfg.window_s;
        let motion_only = !self.voice_wired;
        let mut out = Vec::with_capacity(faces.len());
        let previous = self.history.back().map(Stored::gray);
        let lagged = self
            .history
            .iter()
            .rev()
            .find(|s| motion_only && t - s.t >= GROWTH_LAG_S)
            .map(Stored::gray);
        for f in faces {
            let (m, u) = Self::regions(f);
            let state = self.faces.entry(f.id).or_insert_with(|| FaceState {
                ratios: VecDeque::new(),
                growth: VecDeque::new(),
                rest: None,
                rest_until: f64::NEG_INFINITY,
            });
            let Some(previous) = &previous else {
                continue;
            };
            let buffers = (&mut self.now, &mut self.then);
            let mouth_motion = residual(image, previous, m, (MOUTH_W, MOUTH_H), ALIGN_PX, buffers);
            let buffers = (&mut self.now, &mut self.then);
            let face_motion = residual(image, previous, u, (FACE_W, FACE_H), ALIGN_PX, buffers);
            let ratio = mouth_motion / (face_motion + 0.05);
            state.ratios.push_back((t, ratio));
            while state.ratios.front().is_some_and(|r| t - r.0 > window) {
                state.ratios.pop_front();
            }
            if let Some(lagged) = &lagged {
                let buffers = (&mut self.now, &mut self.then);
                let mouth_change = residual(
                    image,
                    lagged,
                    m,
                    (MOUTH_W, MOUTH_H),
                    GROWTH_ALIGN_PX,
                    buffers,
                );
                state.growth.push_back((t, mouth_motion, mouth_change));
            }
            while state.growth.front().is_some_and(|g| t - g.0 > window) {
                state.growth.pop_front();
            }
            out.push(f.id);
        }
        let mut verdicts = Vec::with_capacity(out.len());
        let window_share = self.voiced_share(t - window, t);
        let mut states = std::mem::take(&mut self.faces);
        for id in out {
            let state = states
                .get_mut(&id)
                .expect("every observed face has a state");
            self.update_rest(state);
            let verdict = if motion_only {
                let score = mean_ratio(state);
                let growth = growth(state);
                LipVerdict {
                    id,
                    score,
                    speaking: score >= self.cfg.threshold
                        && growth.is_some_and(|g| g >= self.cfg.min_growth),
                    known: growth.is_some(),
                    growth,
                }
            } else {
                let score = self.voice_locked_motion(state);
                LipVerdict {
                    id,
                    score,
                    speaking: window_share >= self.cfg.min_voiced_share
                        && score >= self.cfg.threshold,
                    known: true,
                    growth: None,
                }
            };
            verdicts.push(verdict);
        }
        self.faces = states;
        self.keep(t, image, motion_only);
        // Several faces share one voice: a face whose mouth moves far less than the liveliest
        // one that could be speaking is listening, whatever its own score (a swaying listener
        // reaches a third of a speaker's).
        let top = verdicts
            .iter()
            .filter(|v| v.speaking)
            .map(|v| v.score)
            .fold(0.0, f64::max);
        for v in &mut verdicts {
            v.speaking &= v.score >= self.cfg.share_of_top * top;
        }
        verdicts
    }

    /// Keeps the frame at `t` for the next ones, and without voice the frames back to the
    /// newest that is already `GROWTH_LAG_S` old (every older one has been overtaken by it).
    fn keep(&mut self, t: f64, image: &Gray<'_>, motion_only: bool) {
        let mut pixels = Vec::new();
        while !self.history.is_empty() {
            let needed = motion_only
                && self
                    .history
                    .get(1)
                    .is_none_or(|next| t - next.t < GROWTH_LAG_S);
            if needed {
                break;
            }
            pixels = self.history.pop_front().expect("not empty").pixels;
        }
        pixels.clear();
        pixels.extend_from_slice(image.pixels);
        self.history.push_back(Stored {
            t,
            width: image.width,
            height: image.height,
            pixels,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bilinear resampling is exact on a plane: a patch of the ramp `x + 2y` holds the ramp's
    /// own values at the samples' centres (normalised), and past the image's edge the edge's.
    #[test]
    fn a_patch_samples_a_ramp_at_its_samples_centres() {
        let (w, h) = (40usize, 30usize);
        let pixels: Vec<u8> = (0..w * h).map(|i| (i % w + 2 * (i / w)) as u8).collect();
        let image = Gray {
            width: w,
            height: h,
            pixels: &pixels,
        };
        let normalised = |mut v: Vec<f32>| -> Vec<f32> {
            normalise(&mut v);
            v
        };
        let mut got = Vec::new();
        // Samples at x = 13, 15, ..., 27 and y = 12, 14, 16, 18.
        image.patch((20.0, 15.0, 16.0, 8.0), 8, 4, &mut got);
        let ramp: Vec<f32> = (0..4)
            .flat_map(|j| (0..8).map(move |i| (13 + 2 * i) as f32 + 2.0 * (12 + 2 * j) as f32))
            .collect();
        for (g, e) in got.iter().zip(normalised(ramp)) {
            assert!((g - e).abs() < 1e-4, "{g} against {e}");
        }
        // Samples at x = 30.5, 33.5, ..., 48.5: those past x = 39 read the last column.
        image.patch((39.5, 10.5, 21.0, 1.0), 7, 1, &mut got);
        let edge: Vec<f32> = (0..7)
            .map(|i| (30.5 + 3.0 * i as f32).min(39.0) + 2.0 * 10.5)
            .collect();
        for (g, e) in got.iter().zip(normalised(edge)) {
            assert!((g - e).abs() < 1e-4, "{g} against {e}");
        }
    }

    /// A 200 × 120 gray image with two textured "faces"; face 1's mouth opens when `open`.
    fn frame(open1: f32, shake: f32) -> Vec<u8> {
        let (w, h) = (200usize, 120usize);
        let mut px = vec![90u8; w * h];
        for (fi, x0) in [(1usize, 20.0f32), (2, 120.0)] {
            for y in 0..80 {
                for x in 0..60 {
                    let xx = (x as f32 + x0 + shake) as usize;
                    let yy = y + 20;
                    // Skin texture, eyes and a mouth slot whose height changes.
                    let mut v = 150.0 + 20.0 * ((x as f32 * 0.7).sin() * (y as f32 * 0.5).cos());
                    if (18..24).contains(&y) && ((12..22).contains(&x) || (38..48).contains(&x)) {
                        v = 40.0;
                    }
                    let opening = if fi == 1 { open1 } else { 0.0 };
                    if (20..40).contains(&x)
                        && (y as f32) >= 60.0
                        && (y as f32) < 62.0 + 10.0 * opening
                    {
                        v = 30.0;
                    }
                    if xx < w && yy < h {
                        px[yy * w + xx] = v as u8;
                    }
                }
            }
        }
        px
    }

    fn faces(shake: f32) -> Vec<Face> {
        [(1u64, 20.0f32), (2, 120.0)]
            .iter()
            .map(|&(id, x)| Face {
                id,
                x: x + shake,
                y: 20.0,
                w: 60.0,
                h: 80.0,
                landmarks: None,
                score: 1.0,
                bearing_deg: 0.0,
            })
            .collect()
    }

    #[test]
    fn the_face_whose_mouth_moves_with_the_voice_is_the_speaker() {
        let mut core = LipCore::new(LipConfig::default());
        let mut last = Vec::new();
        for k in 0..40 {
            let t = k as f64 * 0.1;
            // Voice in bursts of 0.3 s on, 0.2 s off; the speaker's mouth moves only then, and
            // the whole view shakes a little all the time.
            let voiced = (k % 5) < 3;
            core.on_voice(t - 0.1, t, voiced);
            let open = if voiced {
                ((k * 7) % 3) as f32 / 2.0
            } else {
                0.0
            };
            let shake = ((k * 13) % 3) as f32 - 1.0;
            let px = frame(open, shake);
            last = core.on_frame(
                t,
                &Gray {
                    width: 200,
                    height: 120,
                    pixels: &px,
                },
                &faces(shake),
            );
        }
        let speaker = last.iter().find(|v| v.id == 1).unwrap();
        let still = last.iter().find(|v| v.id == 2).unwrap();
        assert!(speaker.speaking && speaker.score > 0.3, "{speaker:?}");
        assert!(!still.speaking && still.score < 0.15, "{still:?}");
    }

    /// `px` with fresh noise of up to ±`amplitude` grey levels in every pixel, as a webcam's
    /// sensor and JPEG blocks add anew each frame.
    fn noisy(mut px: Vec<u8>, amplitude: f32, seed: &mut u64) -> Vec<u8> {
        for p in &mut px {
            *seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let u = ((*seed >> 33) % 1000) as f32 / 1000.0;
            *p = (*p as f32 + amplitude * (2.0 * u - 1.0)).clamp(0.0, 255.0) as u8;
        }
        px
    }

    #[test]
    fn without_voice_a_still_face_in_fresh_noise_is_not_speaking_and_a_moving_mouth_is() {
        // Each face alone before its own core, so that no comparison between faces helps.
        let mut cores = [1u64, 2].map(|id| (id, LipCore::new(LipConfig::motion_only())));
        let mut seed = 7u64;
        let (mut first, mut last) = (Vec::new(), Vec::new());
        for k in 0..60 {
            // 30 frames a second; face 1's mouth opens and closes four times a second, face 2
            // is a picture. The whole view shakes by a pixel or two, differently every frame.
            let t = k as f64 / 30.0;
            let open = 0.5 + 0.5 * (2.0 * std::f64::consts::PI * 4.0 * t).sin() as f32;
            let shake = ((k * 13) % 5) as f32 - 2.0;
            let px = noisy(frame(open, shake), 12.0, &mut seed);
            let image = Gray {
                width: 200,
                height: 120,
                pixels: &px,
            };
            last.clear();
            for (id, core) in &mut cores {
                let face: Vec<Face> = faces(shake).into_iter().filter(|f| f.id == *id).collect();
                last.extend(core.on_frame(t, &image, &face));
            }
            if k == 2 {
                first = last.clone();
            }
        }
        assert!(first.iter().all(|v| !v.known && !v.speaking), "{first:?}");
        let speaker = last.iter().find(|v| v.id == 1).unwrap();
        let picture = last.iter().find(|v| v.id == 2).unwrap();
        assert!(speaker.known && speaker.speaking, "{speaker:?}");
        assert!(picture.known && !picture.speaking, "{picture:?}");
        // Its motion ratio alone would have called the picture speaking: the noise moves its
        // mouth region as much as its eyes.
        assert!(
            picture.score >= LipConfig::motion_only().threshold,
            "{picture:?}"
        );
    }

    #[test]
    fn nobody_speaks_in_silence_even_if_a_mouth_moves() {
        let mut core = LipCore::new(LipConfig::default());
        let mut last = Vec::new();
        for k in 0..30 {
            let t = k as f64 * 0.1;
            core.on_voice(t - 0.1, t, false);
            let px = frame((k % 2) as f32, 0.0);
            last = core.on_frame(
                t,
                &Gray {
                    width: 200,
                    height: 120,
                    pixels: &px,
                },
                &faces(0.0),
            );
        }
        assert!(last.iter().all(|v| !v.speaking), "{last:?}");
    }
}
