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
            let crate::audio::wav::Recording {
                channels,
                sample_rate: rate,
                ..
            } = crate::audio::wav::read_planar(&p).map_err(|e| e.to_string())?;
            if rate != 16_000 {
                return Err(format!("{}: {rate} Hz, expected 16000", p.display()));
            }
            let name = p
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            Ok((name, channels.into_iter().next().unwrap_or_default()))
        })
        .collect()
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
    let clips: Vec<Vec<f32>> = clips("speech")?
        .into_iter()
        .filter(|(n, _)| n.starts_with(voice))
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
