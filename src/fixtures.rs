//! Where the fetched third-party fixtures live (`scripts/fetch-fixtures.sh`), and loaders for
//! the sound sets the simulations and benchmarks use.
//!
//! The cache is `$AVATAR_FIXTURES` if set, else `fixtures/cache` in the working directory, else
//! the one of the source tree this binary was built from.

use std::path::{Path, PathBuf};

pub fn cache_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("AVATAR_FIXTURES") {
        return PathBuf::from(dir);
    }
    let local = PathBuf::from("fixtures/cache");
    if local.is_dir() {
        return local;
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/cache")
}

/// A fixture file, or an error that says how to get it.
pub fn path(relative: &str) -> Result<PathBuf, String> {
    let p = cache_dir().join(relative);
    if p.is_file() {
        Ok(p)
    } else {
        Err(format!(
            "fixture {} is missing: run scripts/fetch-fixtures.sh (or make setup)",
            p.display()
        ))
    }
}

/// Mono 16 kHz clips of a set (`speech` or `noise`), sorted by name, with names.
pub fn clips(set: &str) -> Result<Vec<(String, Vec<f32>)>, String> {
    clips_named(set, |_| true)
}

/// The clips of a set whose names `wanted` accepts (only those are read), sorted by name.
fn clips_named(
    set: &str,
    wanted: impl Fn(&str) -> bool,
) -> Result<Vec<(String, Vec<f32>)>, String> {
    let dir = cache_dir().join(set);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map_err(|e| {
            format!(
                "fixtures {}: {e} (run scripts/fetch-fixtures.sh)",
                dir.display()
            )
        })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "wav"))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(format!(
            "fixtures {} holds no WAV files (run scripts/fetch-fixtures.sh)",
            dir.display()
        ));
    }
    files
        .into_iter()
        .map(|p| {
            let name = p
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            (name, p)
        })
        .filter(|(name, _)| wanted(name))
        .map(|(name, p)| Ok((name, mono_16k(&p)?)))
        .collect()
}

/// The first channel of a 16 kHz WAV file as a source in a simulated room plays it: without
/// its constant offset. An offset is the recorder's, not sound, and a room carries none; the
/// simulated room's image-source response passes it at a large gain (the sum of its images),
/// so a telephone prompt whose offset held 7 % of its power reached the mics with two thirds
/// of their power in it, and the SNR set against that left its voice unheard
/// (docs/benchmarks.md, "A voice over a DC offset"). Or an error naming the file.
pub fn mono_16k(path: &Path) -> Result<Vec<f32>, String> {
    let crate::audio::wav::Recording {
        channels,
        sample_rate: rate,
        ..
    } = crate::audio::wav::read_planar(path).map_err(|e| e.to_string())?;
    if rate != 16_000 {
        return Err(format!("{}: {rate} Hz, expected 16000", path.display()));
    }
    let mut clip = channels.into_iter().next().unwrap_or_default();
    let offset = clip.iter().map(|&x| x as f64).sum::<f64>() / clip.len().max(1) as f64;
    clip.iter_mut().for_each(|x| *x -= offset as f32);
    Ok(clip)
}

/// A face photo by name (`fixtures/cache/faces/<name>.png` or `.jpg`).
pub fn face_image(name: &str) -> Result<PathBuf, String> {
    ["png", "jpg"]
        .iter()
        .map(|ext| cache_dir().join("faces").join(format!("{name}.{ext}")))
        .find(|p| p.is_file())
        .ok_or_else(|| {
            format!(
                "no face image {name} in {} (run scripts/fetch-fixtures.sh)",
                cache_dir().join("faces").display()
            )
        })
}

/// The speech clips of one voice (`fixtures/cache/speech/<voice>*.wav`), sorted by name.
pub fn voice_clips(voice: &str) -> Result<Vec<Vec<f32>>, String> {
    let clips: Vec<Vec<f32>> = clips_named("speech", |n| n.starts_with(voice))?
        .into_iter()
        .map(|(_, c)| c)
        .collect();
    if clips.is_empty() {
        Err(format!(
            "no speech clips for voice \"{voice}\" in {}",
            cache_dir().join("speech").display()
        ))
    } else {
        Ok(clips)
    }
}

/// What a person with `voice` says in a simulated meeting: the voice's own clips, and where it
/// has only one (the ALSA and freedesktop channel names, two words each), that one first and
/// then the other recordings of its set (`alsa_`, `fd_`), the same speaker. Played in turn for
/// a whole meeting, one clip of two words is a loop no person speaks, and Silero's recurrent
/// state learns to ignore it within seconds: after 8 s of it a fresh state still scored it
/// 0.95 where the carried one scored 0.21 (onnxruntime's and ours alike; docs/benchmarks.md).
pub fn speaker_clips(voice: &str) -> Result<Vec<Vec<f32>>, String> {
    let mut clips = voice_clips(voice)?;
    if let (1, Some((set, _))) = (clips.len(), voice.split_once('_')) {
        let set = format!("{set}_");
        let others = clips_named("speech", |n| n.starts_with(&set) && !n.starts_with(voice))?;
        clips.extend(others.into_iter().map(|(_, c)| c));
    }
    Ok(clips)
}

/// Which part of the hearing corpus a recording belongs to. Nothing is tuned on the held-out
/// part: its figures are quoted beside the development part's, never chosen by them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Part {
    Development,
    HeldOut,
}

impl Part {
    pub fn label(self) -> &'static str {
        match self {
            Part::Development => "development",
            Part::HeldOut => "held-out",
        }
    }
}

/// The speakers of the speech corpus held out whole: one man and one woman, in two languages
/// the development part does not have.
const HELD_OUT_SPEAKERS: [&str; 2] = ["it_IT_m_Carlo", "ru_RU_f_IvrvoiceRU"];

/// The part of the hearing corpus (`corpus/speech` or `corpus/nonspeech`) a clip is in:
/// speech by speaker, non-speech by a hash of the name (two in five held out), so that a new
/// recording does not move the others.
pub fn part_of(set: &str, name: &str) -> Part {
    let held_out = if set.ends_with("speech") && !set.ends_with("nonspeech") {
        HELD_OUT_SPEAKERS.iter().any(|s| name.starts_with(s))
    } else {
        // FNV-1a: stable across Rust versions, unlike the standard library's hasher.
        let hash = name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
        });
        hash % 5 < 2
    };
    if held_out {
        Part::HeldOut
    } else {
        Part::Development
    }
}

/// The clips of one part of a hearing-corpus set (`corpus/speech`, `corpus/nonspeech`), with
/// their names, sorted by name.
pub fn corpus(set: &str, part: Part) -> Result<Vec<(String, Vec<f32>)>, String> {
    Ok(clips(set)?
        .into_iter()
        .filter(|(name, _)| part_of(set, name) == part)
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_voice_of_one_recording_speaks_its_whole_set_and_one_of_several_its_own() {
        let own = voice_clips("fd_front_right").expect("speech fixtures");
        let spoken = speaker_clips("fd_front_right").expect("speech fixtures");
        // The freedesktop set names eight channels, one recording each.
        assert_eq!((own.len(), spoken.len()), (1, 8));
        assert_eq!(spoken[0], own[0]);
        for c in &spoken[1..] {
            assert_ne!(*c, own[0]);
            assert!(voice_clips("fd_").expect("speech fixtures").contains(c));
        }
        assert_eq!(
            speaker_clips("espeak_v3").expect("speech fixtures"),
            voice_clips("espeak_v3").expect("speech fixtures")
        );
    }

    #[test]
    fn a_clip_is_loaded_without_its_recorders_offset_and_keeps_its_sound() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("offset.wav");
        let tone: Vec<f32> = (0..16_000)
            .map(|i| 0.2 * (std::f32::consts::TAU * 200.0 * i as f32 / 16_000.0).sin())
            .collect();
        let recorded: Vec<f32> = tone.iter().map(|x| x - 0.05).collect();
        crate::audio::wav::write_planar(&path, &[recorded], 16_000).unwrap();
        let clip = mono_16k(&path).unwrap();
        let mean = clip.iter().sum::<f32>() / clip.len() as f32;
        assert!(mean.abs() < 1e-4, "offset left: {mean}");
        let worst = clip
            .iter()
            .zip(&tone)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(worst < 1e-4, "the tone changed by up to {worst}");
    }
}
