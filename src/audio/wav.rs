//! WAV decoding into `f32` samples in [-1, 1], through `hound`: 8/16/24/32-bit integer PCM and
//! 32-bit float PCM.

use std::io::Read;

pub type Samples = Box<dyn Iterator<Item = Result<f32, hound::Error>> + Send + 'static>;

/// Interleaved samples of the whole file, scaled to [-1, 1].
pub fn samples_f32<R: Read + Send + 'static>(
    reader: hound::WavReader<R>,
) -> Result<Samples, String> {
    let spec = reader.spec();
    match (spec.sample_format, spec.bits_per_sample) {
        (hound::SampleFormat::Float, 32) => Ok(Box::new(reader.into_samples::<f32>())),
        (hound::SampleFormat::Int, bits @ (8 | 16 | 24 | 32)) => {
            let scale = 1.0 / (1u64 << (bits - 1)) as f32;
            Ok(Box::new(
                reader
                    .into_samples::<i32>()
                    .map(move |s| s.map(|v| v as f32 * scale)),
            ))
        }
        (format, bits) => Err(format!(
            "unsupported sample format: {bits}-bit {format:?} (expected 16/24/32-bit integer or 32-bit float PCM)"
        )),
    }
}

/// Reads a whole WAV file: planar channels and the sample rate.
pub fn read_planar(path: &std::path::Path) -> Result<(Vec<Vec<f32>>, u32), String> {
    let reader = hound::WavReader::open(path)
        .map_err(|e| format!("{}: not a readable WAV file: {e}", path.display()))?;
    let spec = reader.spec();
    let channels = spec.channels as usize;
    let mut planar = vec![Vec::with_capacity(reader.duration() as usize); channels];
    for (i, s) in samples_f32(reader)
        .map_err(|e| format!("{}: {e}", path.display()))?
        .enumerate()
    {
        let s = s.map_err(|e| format!("{}: {e}", path.display()))?;
        planar[i % channels].push(s);
    }
    Ok((planar, spec.sample_rate))
}

/// Writes planar channels as a 32-bit float WAV file.
pub fn write_planar(
    path: &std::path::Path,
    channels: &[Vec<f32>],
    sample_rate: u32,
) -> Result<(), String> {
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
