//! Synthesised non-speech sounds, where the corpus has no recording: broadband bursts (white,
//! pink and brown noise switching on and off, as a vacuum cleaner or a coffee grinder does), a
//! fan's hum, keyboard clicks. Named `synth-<kind>-<seed>` in scenario files and benches.

use crate::fixtures::Part;
use crate::sim::room::Rng;

const FS: f64 = 16_000.0;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Synthetic {
    WhiteBurst,
    PinkBurst,
    BrownBurst,
    FanHum,
    Keyboard,
}

impl Synthetic {
    pub const ALL: [Synthetic; 5] = [
        Synthetic::WhiteBurst,
        Synthetic::PinkBurst,
        Synthetic::BrownBurst,
        Synthetic::FanHum,
        Synthetic::Keyboard,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Synthetic::WhiteBurst => "white_burst",
            Synthetic::PinkBurst => "pink_burst",
            Synthetic::BrownBurst => "brown_burst",
            Synthetic::FanHum => "fan_hum",
            Synthetic::Keyboard => "keyboard",
        }
    }

    /// One instance of the sound, its details (length, colour, pitch of the hum, typing
    /// rhythm) drawn from `seed`.
    pub fn render(self, seed: u64) -> Vec<f32> {
        let mut rng = Rng::new(seed ^ 0x50_0DD5);
        match self {
            Synthetic::WhiteBurst | Synthetic::PinkBurst | Synthetic::BrownBurst => {
                let n = ((0.4 + 1.6 * rng.uniform()) * FS) as usize;
                let mut noise = coloured_noise(self, n, &mut rng);
                fade(&mut noise, (0.02 * FS) as usize);
                noise
            }
            Synthetic::FanHum => {
                // A motor's blade-pass tone and its first harmonics over turbulent noise.
                let n = (4.0 * FS) as usize;
                let f0 = 60.0 + 100.0 * rng.uniform();
                let phases: Vec<f64> = (0..4)
                    .map(|_| rng.uniform() * std::f64::consts::TAU)
                    .collect();
                let mut x = coloured_noise(Synthetic::BrownBurst, n, &mut rng);
                for (i, v) in x.iter_mut().enumerate() {
                    let t = i as f64 / FS;
                    let hum: f64 = phases
                        .iter()
                        .enumerate()
                        .map(|(k, p)| {
                            let k = k as f64 + 1.0;
                            (std::f64::consts::TAU * k * f0 * t + p).sin() / k
                        })
                        .sum();
                    *v = 0.6 * *v + 0.4 * hum as f32;
                }
                fade(&mut x, (0.2 * FS) as usize);
                x
            }
            Synthetic::Keyboard => {
                // Key strokes 80-250 ms apart: a few ms of noise ringing at a keycap's resonance.
                let n = (3.0 * FS) as usize;
                let mut x = vec![0.0f32; n];
                let mut at = (0.05 * FS) as usize;
                while at < n {
                    let f = 2000.0 + 2500.0 * rng.uniform();
                    let level = 0.5 + 0.5 * rng.uniform();
                    let (mut y1, mut y2) = (0.0f64, 0.0f64);
                    let r: f64 = 0.97;
                    let c = 2.0 * r * (std::f64::consts::TAU * f / FS).cos();
                    for (k, v) in x[at..(at + (0.012 * FS) as usize).min(n)]
                        .iter_mut()
                        .enumerate()
                    {
                        let excite = if k < 48 { rng.normal() } else { 0.0 };
                        let y = excite + c * y1 - r * r * y2;
                        (y2, y1) = (y1, y);
                        *v += (0.1 * level * y) as f32;
                    }
                    at += ((0.08 + 0.17 * rng.uniform()) * FS) as usize;
                }
                x
            }
        }
    }
}

/// The synthesised sounds of one part: three seeds of each kind for development, three others
/// held out.
pub fn corpus(part: Part) -> Vec<(String, Vec<f32>)> {
    let seeds = match part {
        Part::Development => 1..=3,
        Part::HeldOut => 4..=6,
    };
    Synthetic::ALL
        .iter()
        .flat_map(|&kind| {
            seeds
                .clone()
                .map(move |seed| (format!("synth-{}-{seed}", kind.name()), kind.render(seed)))
        })
        .collect()
}

/// The sound a scenario names `synth-<kind>-<seed>`, if it is one.
pub fn by_name(name: &str) -> Option<Vec<f32>> {
    let rest = name.strip_prefix("synth-")?;
    let (kind, seed) = rest.rsplit_once('-')?;
    let kind = Synthetic::ALL.into_iter().find(|k| k.name() == kind)?;
    Some(kind.render(seed.parse().ok()?))
}

/// Where a scenario's non-speech sound comes from, by its name: `synth-<kind>-<seed>`,
/// `corpus/<name>` (fixtures/cache/corpus/nonspeech/<name>.wav) or a fixture sound
/// (fixtures/cache/noise/<name>.wav). An error says what is missing and how to get it.
pub fn find(name: &str) -> Result<Source, String> {
    if name.starts_with("synth-") {
        return by_name(name).map(|_| Source::Synthetic).ok_or_else(|| {
            let kinds: Vec<&str> = Synthetic::ALL.iter().map(|k| k.name()).collect();
            format!(
                "no synthesised sound \"{name}\": expected synth-<kind>-<seed>, kind one of {}",
                kinds.join(", ")
            )
        });
    }
    let relative = match name.strip_prefix("corpus/") {
        Some(rest) => format!("corpus/nonspeech/{rest}.wav"),
        None => format!("noise/{name}.wav"),
    };
    let path = crate::fixtures::cache_dir().join(&relative);
    if path.is_file() {
        Ok(Source::File(path))
    } else {
        Err(format!(
            "no sound fixtures/cache/{relative} (run scripts/fetch-fixtures.sh)"
        ))
    }
}

/// A found sound: rendered on demand, or a 16 kHz WAV file.
pub enum Source {
    Synthetic,
    File(std::path::PathBuf),
}

/// The mono 16 kHz samples of the sound `name` (see [`find`]).
pub fn load(name: &str) -> Result<Vec<f32>, String> {
    match find(name)? {
        Source::Synthetic => by_name(name).ok_or_else(|| format!("no sound \"{name}\"")),
        Source::File(path) => crate::fixtures::mono_16k(&path),
    }
}

/// Unit-variance-ish noise: white, pink (Paul Kellet's filter) or brown (leaky integral).
fn coloured_noise(kind: Synthetic, n: usize, rng: &mut Rng) -> Vec<f32> {
    let mut b = [0.0f64; 7];
    let mut brown = 0.0f64;
    let mut out: Vec<f32> = (0..n)
        .map(|_| {
            let w = rng.normal();
            match kind {
                Synthetic::PinkBurst => {
                    b[0] = 0.99886 * b[0] + w * 0.0555179;
                    b[1] = 0.99332 * b[1] + w * 0.0750759;
                    b[2] = 0.96900 * b[2] + w * 0.1538520;
                    b[3] = 0.86650 * b[3] + w * 0.3104856;
                    b[4] = 0.55000 * b[4] + w * 0.5329522;
                    b[5] = -0.7616 * b[5] - w * 0.0168980;
                    let pink = b[..6].iter().sum::<f64>() + b[6] + w * 0.5362;
                    b[6] = w * 0.115926;
                    pink as f32
                }
                Synthetic::BrownBurst | Synthetic::FanHum => {
                    brown = 0.995 * brown + 0.1 * w;
                    brown as f32
                }
                _ => w as f32,
            }
        })
        .collect();
    let rms = (out.iter().map(|x| (*x as f64).powi(2)).sum::<f64>() / n.max(1) as f64).sqrt();
    let scale = (0.3 / rms.max(1e-9)) as f32;
    out.iter_mut().for_each(|x| *x *= scale);
    out
}

/// Raised-cosine ramps of `ramp` samples at both ends.
fn fade(x: &mut [f32], ramp: usize) {
    let n = x.len();
    let ramp = ramp.min(n / 2);
    for i in 0..ramp {
        let g = (0.5 - 0.5 * (std::f64::consts::PI * i as f64 / ramp as f64).cos()) as f32;
        x[i] *= g;
        x[n - 1 - i] *= g;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Power below 500 Hz over power above 2 kHz, by the DFT (no shared code with the filters).
    fn low_over_high(x: &[f32]) -> f64 {
        let n = 4096;
        let (mut low, mut high) = (0.0, 0.0);
        for k in 1..n / 2 {
            let f = k as f64 * FS / n as f64;
            let (mut re, mut im) = (0.0, 0.0);
            for (i, &v) in x[..n].iter().enumerate() {
                let a = std::f64::consts::TAU * k as f64 * i as f64 / n as f64;
                re += v as f64 * a.cos();
                im -= v as f64 * a.sin();
            }
            let p = re * re + im * im;
            if f < 500.0 {
                low += p;
            } else if f > 2000.0 {
                high += p;
            }
        }
        low / high
    }

    #[test]
    fn the_noise_colours_tilt_as_their_names_say() {
        let white = low_over_high(&Synthetic::WhiteBurst.render(1));
        let pink = low_over_high(&Synthetic::PinkBurst.render(1));
        let brown = low_over_high(&Synthetic::BrownBurst.render(1));
        // White: power per Hz flat, so 500 Hz of band against 6 kHz (about 1/12).
        assert!(white < 0.2, "white {white}");
        assert!(
            pink > 3.0 * white && brown > 10.0 * pink,
            "{white} {pink} {brown}"
        );
    }

    #[test]
    fn a_scenario_names_a_synthetic_sound_by_kind_and_seed() {
        assert_eq!(
            by_name("synth-fan_hum-4"),
            Some(Synthetic::FanHum.render(4))
        );
        assert!(by_name("synth-fan_hum").is_none());
        assert!(by_name("synth-vacuum-1").is_none());
        assert!(by_name("phone_incoming_call").is_none());
    }
}
