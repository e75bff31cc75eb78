//! WAV decoding into `f32` samples in [-1, 1], through `hound`: 8/16/24/32-bit integer PCM and
//! 32-bit float PCM. A file cut off mid-recording (its header promises more data than it holds,
//! as when a recorder is killed) is read up to its last whole frame, and says so.

use std::io::Read;
use std::path::{Path, PathBuf};

/// Why a WAV file cannot be read; callers tell a missing file from a bad one.
#[derive(Debug, thiserror::Error)]
pub enum WavError {
    #[error("{}: not a readable WAV file: {source}", path.display())]
    Open {
        path: PathBuf,
        #[source]
        source: hound::Error,
    },
    #[error(
        "{}: unsupported sample format: {bits}-bit {format:?} (expected 8/16/24/32-bit integer or 32-bit float PCM)",
        path.display()
    )]
    Format {
        path: PathBuf,
        bits: u16,
        format: hound::SampleFormat,
    },
    #[error("{}: at sample {at}: {source}", path.display())]
    Read {
        path: PathBuf,
        at: u64,
        #[source]
        source: hound::Error,
    },
}

/// A file whose data ends before its header says it does.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Truncation {
    /// Frames the header promises.
    pub expected_frames: u64,
    /// Whole frames the file holds.
    pub frames: u64,
}

impl std::fmt::Display for Truncation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "the file is cut off: its header promises {} frames, it holds {}; read those",
            self.expected_frames, self.frames
        )
    }
}

/// Whether a sample read failed because the data ran out (hound reports a short read as an
/// I/O error of kind `Other`, "Failed to read enough bytes.", or as an unexpected end of file).
fn is_end_of_data(e: &hound::Error) -> bool {
    match e {
        hound::Error::IoError(io) => {
            io.kind() == std::io::ErrorKind::UnexpectedEof
                || (io.kind() == std::io::ErrorKind::Other
                    && io.to_string().contains("read enough bytes"))
        }
        _ => false,
    }
}

/// Interleaved samples of a WAV stream, scaled to [-1, 1]. Ends early, without an error, where
/// the data ends before the header says; [`WavSamples::truncated`] then tells.
pub struct WavSamples {
    inner: Box<dyn Iterator<Item = Result<f32, hound::Error>> + Send + 'static>,
    path: PathBuf,
    channels: u64,
    expected: u64,
    read: u64,
    ended_early: bool,
}

impl WavSamples {
    pub fn new<R: Read + Send + 'static>(
        reader: hound::WavReader<R>,
        path: &Path,
    ) -> Result<Self, WavError> {
        let spec = reader.spec();
        // Every sample of the file, wherever the reader stands.
        let expected = u64::from(reader.len());
        let inner: Box<dyn Iterator<Item = Result<f32, hound::Error>> + Send> =
            match (spec.sample_format, spec.bits_per_sample) {
                (hound::SampleFormat::Float, 32) => Box::new(reader.into_samples::<f32>()),
                (hound::SampleFormat::Int, bits @ (8 | 16 | 24 | 32)) => {
                    let scale = 1.0 / (1u64 << (bits - 1)) as f32;
                    Box::new(
                        reader
                            .into_samples::<i32>()
                            .map(move |s| s.map(|v| v as f32 * scale)),
                    )
                }
                (format, bits) => {
                    return Err(WavError::Format {
                        path: path.to_path_buf(),
                        bits,
                        format,
                    });
                }
            };
        Ok(WavSamples {
            inner,
            path: path.to_path_buf(),
            channels: u64::from(spec.channels.max(1)),
            expected,
            read: 0,
            ended_early: false,
        })
    }

    /// The reader was seeked to `frame` before it was handed over.
    pub fn starting_at(mut self, frame: u64) -> Self {
        self.read = frame * self.channels;
        self
    }

    /// Set once the data ended before the header said it would.
    pub fn truncated(&self) -> Option<Truncation> {
        self.ended_early.then_some(Truncation {
            expected_frames: self.expected / self.channels,
            frames: self.read / self.channels,
        })
    }
}

impl Iterator for WavSamples {
    type Item = Result<f32, WavError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.ended_early {
            return None;
        }
        match self.inner.next()? {
            Ok(s) => {
                self.read += 1;
                Some(Ok(s))
            }
            Err(e) if is_end_of_data(&e) => {
                self.ended_early = true;
                None
            }
            Err(source) => Some(Err(WavError::Read {
                path: self.path.clone(),
                at: self.read,
                source,
            })),
        }
    }
}

/// A whole WAV file, planar.
#[derive(Debug)]
pub struct Recording {
    pub channels: Vec<Vec<f32>>,
    pub sample_rate: u32,
    /// Set when the file was cut off; `channels` then hold its whole frames.
    pub truncated: Option<Truncation>,
}

/// Reads a whole WAV file into planar channels.
pub fn read_planar(path: &Path) -> Result<Recording, WavError> {
    let reader = hound::WavReader::open(path).map_err(|source| WavError::Open {
        path: path.to_path_buf(),
        source,
    })?;
    let spec = reader.spec();
    let channels = spec.channels as usize;
    let mut planar = vec![Vec::with_capacity(reader.duration() as usize); channels];
    let mut samples = WavSamples::new(reader, path)?;
    for (i, s) in samples.by_ref().enumerate() {
        planar[i % channels].push(s?);
    }
    // A frame cut in the middle is dropped: every channel keeps the same length.
    let whole = planar.iter().map(Vec::len).min().unwrap_or(0);
    for c in &mut planar {
        c.truncate(whole);
    }
    Ok(Recording {
        channels: planar,
        sample_rate: spec.sample_rate,
        truncated: samples.truncated(),
    })
}

/// Writes planar channels as a 32-bit float WAV file.
pub fn write_planar(path: &Path, channels: &[Vec<f32>], sample_rate: u32) -> Result<(), String> {
    let spec = hound::WavSpec {
        channels: channels.len() as u16,
        sample_rate,
        bits_per_sample: 32,
        sample_format: hound::SampleFormat::Float,
    };
    let err = |e: hound::Error| format!("{}: {e}", path.display());
    let mut w = hound::WavWriter::create(path, spec).map_err(err)?;
    let n = channels.iter().map(Vec::len).min().unwrap_or(0);
    for i in 0..n {
        for c in channels {
            w.write_sample(c[i]).map_err(err)?;
        }
    }
    w.finalize().map_err(err)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 16-bit stereo file of `frames` frames whose value is the frame index, then cut to
    /// `keep_bytes` of data (its header still promising all of it).
    fn cut_file(dir: &Path, frames: i16, keep_bytes: u64) -> PathBuf {
        let path = dir.join("cut.wav");
        let spec = hound::WavSpec {
            channels: 2,
            sample_rate: 16000,
            bits_per_sample: 16,
            sample_format: hound::SampleFormat::Int,
        };
        let mut w = hound::WavWriter::create(&path, spec).unwrap();
        for i in 0..frames {
            w.write_sample(i).unwrap();
            w.write_sample(-i).unwrap();
        }
        w.finalize().unwrap();
        let f = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
        f.set_len(44 + keep_bytes).unwrap();
        path
    }

    #[test]
    fn a_cut_off_file_gives_its_whole_frames_and_says_it_was_cut() {
        let dir = tempfile::tempdir().unwrap();
        // 1000 frames of 4 bytes; keep 401 frames and one byte more (half a sample).
        let path = cut_file(dir.path(), 1000, 401 * 4 + 1);
        let r = read_planar(&path).unwrap();
        assert_eq!(
            r.truncated,
            Some(Truncation {
                expected_frames: 1000,
                frames: 401
            })
        );
        assert_eq!(r.channels[0].len(), 401);
        assert_eq!(r.channels[1].len(), 401);
        assert_eq!(r.channels[0][400], 400.0 / 32768.0);
        assert_eq!(r.channels[1][400], -400.0 / 32768.0);
    }

    #[test]
    fn a_whole_file_is_not_called_cut() {
        let dir = tempfile::tempdir().unwrap();
        let path = cut_file(dir.path(), 100, 400);
        let r = read_planar(&path).unwrap();
        assert_eq!(r.truncated, None);
        assert_eq!(r.channels[0].len(), 100);
    }

    #[test]
    fn a_file_that_is_not_a_wav_names_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notes.wav");
        std::fs::write(&path, b"these are not samples").unwrap();
        let e = read_planar(&path).unwrap_err();
        assert!(matches!(e, WavError::Open { .. }));
        assert!(
            e.to_string().contains("notes.wav: not a readable WAV file"),
            "{e}"
        );
    }
}
