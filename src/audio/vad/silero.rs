//! Silero VAD, a second opinion on voice: a small recurrent network trained to tell speech from
//! music and noise, run by our own forward pass of it.
//!
//! earshot and our voicing check call harmonic sounds voice (organ and string notes, guitars,
//! synth leads, chimes: the hearing corpus's false alarms are nearly all of them); Silero was
//! trained against exactly such sounds. The model is the 16 kHz one of PyPI's `silero-vad`
//! (MIT), fetched at setup (`fixtures/manifest.tsv`). It takes 512 new samples (32 ms) behind the
//! last 64 of the chunk before and a recurrent state, and gives the probability that the chunk
//! holds speech.
//!
//! The network ([`Network`]) is small and fixed: a Hann-windowed 256-point STFT magnitude over
//! four frames, four 3-tap convolutions with ReLU (two of stride 2, down to one frame), one
//! LSTM cell and a logistic output: about 0.4 M multiply-adds a chunk. Only its weights are read
//! from the ONNX file ([`onnx`]), by name and shape; its graph is what [`Network::forward`]
//! computes. Why our own and not an ONNX runtime: tract ran it, but added about 16 CPU-minutes to
//! a clean build for these few loops, and OpenCV 4.6's importer cannot load the model. The
//! forward pass is tested against onnxruntime's probabilities on a fixture voice
//! (`fixtures/reference/`, written by `scripts/silero-reference.py`).

mod onnx;

use realfft::num_complex::Complex;
use realfft::{RealFftPlanner, RealToComplex};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};

const CHUNK: usize = 512;
const CONTEXT: usize = 64;
/// The STFT: 256-sample Hann frames every 128 samples, 129 bins.
const FFT_LEN: usize = 256;
const HOP: usize = 128;
const BINS: usize = FFT_LEN / 2 + 1;
/// The STFT pads the input's end by this many samples, mirrored.
const REFLECT_PAD: usize = 64;
const FRAMES: usize = (CONTEXT + CHUNK + REFLECT_PAD - FFT_LEN) / HOP + 1;
/// The LSTM's width; its state is `[h, c]`.
const HIDDEN: usize = 128;

/// The model file as setup fetches it.
pub fn default_model_path() -> PathBuf {
    crate::fixtures::cache_dir().join("models/silero_vad_16k_op15.onnx")
}

/// The network of the model at `path`, read once per process (benches build hundreds of VADs).
fn network(path: &Path) -> Result<Arc<Network>, String> {
    static NETWORKS: OnceLock<Mutex<HashMap<PathBuf, Arc<Network>>>> = OnceLock::new();
    let networks = NETWORKS.get_or_init(Default::default);
    let mut networks = networks.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(n) = networks.get(path) {
        return Ok(n.clone());
    }
    if !path.is_file() {
        return Err(format!(
            "{}: the Silero VAD model is missing (scripts/setup.sh fetches it)",
            path.display()
        ));
    }
    let n = Arc::new(Network::load(path).map_err(|e| format!("{}: {e}", path.display()))?);
    networks.insert(path.to_path_buf(), n.clone());
    Ok(n)
}

/// A 1-D convolution of 3 taps, padded by one zero frame each side, then ReLU.
struct Conv {
    inputs: usize,
    outputs: usize,
    stride: usize,
    /// `[tap][input][output]`: each input sample of a frame scales one contiguous row that is
    /// added to the outputs ([`add_scaled_rows`]).
    weight: Vec<f32>,
    bias: Vec<f32>,
}

impl Conv {
    const TAPS: usize = 3;

    /// From ONNX's `[output][input][tap]` weight.
    fn new(weight: &onnx::Tensor, bias: &onnx::Tensor, stride: usize) -> Conv {
        let (outputs, inputs) = (weight.dims[0], weight.dims[1]);
        let mut w = vec![0.0; outputs * Self::TAPS * inputs];
        for o in 0..outputs {
            for i in 0..inputs {
                for k in 0..Self::TAPS {
                    w[(k * inputs + i) * outputs + o] =
                        weight.data[(o * inputs + i) * Self::TAPS + k];
                }
            }
        }
        Conv {
            inputs,
            outputs,
            stride,
            weight: w,
            bias: bias.data.clone(),
        }
    }

    /// `x` is frame-major (`[frame][input]`), as is the result; `padded` is scratch.
    fn forward(&self, x: &[f32], padded: &mut Vec<f32>, out: &mut Vec<f32>) {
        let frames = x.len() / self.inputs;
        let out_frames = (frames + 2 - Self::TAPS) / self.stride + 1;
        // With a zero frame each side, output frame t is the weight's `TAPS·inputs` rows
        // times the contiguous input frames t·stride .. t·stride + TAPS.
        padded.clear();
        padded.resize(self.inputs, 0.0);
        padded.extend_from_slice(x);
        padded.resize(padded.len() + self.inputs, 0.0);
        out.clear();
        for _ in 0..out_frames {
            out.extend_from_slice(&self.bias);
        }
        add_scaled_rows(
            out,
            self.outputs,
            &self.weight,
            padded,
            self.stride * self.inputs,
        );
        for v in out.iter_mut() {
            *v = v.max(0.0);
        }
    }
}

/// Silero VAD's 16 kHz network, weights read from the ONNX file.
struct Network {
    window: Vec<f32>,
    fft: Arc<dyn RealToComplex<f32>>,
    encoder: [Conv; 4],
    /// The LSTM cell's input and recurrent weights as rows, one per input or hidden unit (the
    /// `HIDDEN` input rows, then the `HIDDEN` recurrent ones), each `4·HIDDEN` long: gates in
    /// PyTorch's order (input, forget, cell, output). And its two biases summed.
    lstm_rows: Vec<f32>,
    lstm_bias: Vec<f32>,
    /// The 1x1 convolution from the hidden state to the speech logit.
    out_weight: Vec<f32>,
    out_bias: f32,
}

/// A network's working buffers, one set per VAD.
#[derive(Clone)]
struct Scratch {
    padded: Vec<f32>,
    frame: Vec<f32>,
    spectrum: Vec<Complex<f32>>,
    fft_scratch: Vec<Complex<f32>>,
    /// Two buffers the layers pass their output between, and a layer's input padded.
    a: Vec<f32>,
    b: Vec<f32>,
    conv_in: Vec<f32>,
    /// The LSTM's input beside its hidden state, and its gates.
    lstm_in: Vec<f32>,
    gates: Vec<f32>,
}

impl Network {
    fn load(path: &Path) -> Result<Network, String> {
        let bytes = std::fs::read(path).map_err(|e| e.to_string())?;
        let mut weights = onnx::initializers(&bytes)?;
        let mut take = |name: &str, dims: &[usize]| -> Result<onnx::Tensor, String> {
            let t = weights.remove(name).ok_or_else(|| {
                format!("not the Silero VAD 16 kHz model: it has no weight {name}")
            })?;
            if t.dims != dims {
                return Err(format!(
                    "not the Silero VAD 16 kHz model: {name} is {:?}, expected {dims:?}",
                    t.dims
                ));
            }
            Ok(t)
        };
        let basis = take("model.stft.forward_basis_buffer", &[2 * BINS, 1, FFT_LEN])?;
        let window = crate::audio::hann(FFT_LEN);
        check_stft_basis(&basis.data, &window)?;
        let mut conv = |n: usize, outputs: usize, inputs: usize, stride: usize| {
            let prefix = format!("model.encoder.{n}.reparam_conv");
            Ok::<_, String>(Conv::new(
                &take(&format!("{prefix}.weight"), &[outputs, inputs, Conv::TAPS])?,
                &take(&format!("{prefix}.bias"), &[outputs])?,
                stride,
            ))
        };
        let encoder = [
            conv(0, 128, BINS, 1)?,
            conv(1, 64, 128, 2)?,
            conv(2, 64, 64, 2)?,
            conv(3, HIDDEN, 64, 1)?,
        ];
        let lstm_input = take("model.decoder.rnn.weight_ih", &[4 * HIDDEN, HIDDEN])?.data;
        let lstm_recurrent = take("model.decoder.rnn.weight_hh", &[4 * HIDDEN, HIDDEN])?.data;
        // ONNX's `[gate·HIDDEN + unit][input]`, turned to rows per input.
        let lstm_rows = [&lstm_input, &lstm_recurrent]
            .into_iter()
            .flat_map(|w| {
                (0..HIDDEN).flat_map(move |j| (0..4 * HIDDEN).map(move |g| w[g * HIDDEN + j]))
            })
            .collect();
        let bias_ih = take("model.decoder.rnn.bias_ih", &[4 * HIDDEN])?.data;
        let bias_hh = take("model.decoder.rnn.bias_hh", &[4 * HIDDEN])?.data;
        let out_weight = take("model.decoder.decoder.2.weight", &[1, HIDDEN, 1])?.data;
        let out_bias = take("model.decoder.decoder.2.bias", &[1])?.data[0];
        Ok(Network {
            window,
            fft: RealFftPlanner::<f32>::new().plan_fft_forward(FFT_LEN),
            encoder,
            lstm_rows,
            lstm_bias: bias_ih.iter().zip(&bias_hh).map(|(a, b)| a + b).collect(),
            out_weight,
            out_bias,
        })
    }

    fn scratch(&self) -> Scratch {
        Scratch {
            padded: Vec::with_capacity(CONTEXT + CHUNK + REFLECT_PAD),
            frame: self.fft.make_input_vec(),
            spectrum: self.fft.make_output_vec(),
            fft_scratch: self.fft.make_scratch_vec(),
            a: Vec::with_capacity(FRAMES * BINS),
            b: Vec::with_capacity(FRAMES * BINS),
            conv_in: Vec::with_capacity((FRAMES + 2) * BINS),
            lstm_in: vec![0.0; 2 * HIDDEN],
            gates: vec![0.0; 4 * HIDDEN],
        }
    }

    /// The speech probability of `input` (`CONTEXT + CHUNK` samples); `state` (`[h, c]`,
    /// `2·HIDDEN`) is carried to the next chunk.
    fn forward(&self, input: &[f32], state: &mut [f32], s: &mut Scratch) -> f32 {
        // The STFT magnitude, frame-major, of the input with its end mirrored.
        s.padded.clear();
        s.padded.extend_from_slice(input);
        let last = input.len() - 1;
        s.padded.extend((1..=REFLECT_PAD).map(|k| input[last - k]));
        s.a.clear();
        for f in 0..FRAMES {
            let samples = &s.padded[f * HOP..][..FFT_LEN];
            for ((x, &v), &w) in s.frame.iter_mut().zip(samples).zip(&self.window) {
                *x = v * w;
            }
            self.fft
                .process_with_scratch(&mut s.frame, &mut s.spectrum, &mut s.fft_scratch)
                .expect("buffers made by the plan");
            s.a.extend(s.spectrum.iter().map(|c| c.norm_sqr().sqrt()));
        }
        for (n, conv) in self.encoder.iter().enumerate() {
            let (x, out) = if n % 2 == 0 {
                (&s.a, &mut s.b)
            } else {
                (&s.b, &mut s.a)
            };
            conv.forward(x, &mut s.conv_in, out);
        }
        // Four layers end in `a`, one frame of HIDDEN features.
        let (h, c) = state.split_at_mut(HIDDEN);
        s.lstm_in[..HIDDEN].copy_from_slice(&s.a[..HIDDEN]);
        s.lstm_in[HIDDEN..].copy_from_slice(h);
        s.gates.copy_from_slice(&self.lstm_bias);
        add_scaled_rows(&mut s.gates, 4 * HIDDEN, &self.lstm_rows, &s.lstm_in, 0);
        let (input_gate, rest) = s.gates.split_at(HIDDEN);
        let (forget_gate, rest) = rest.split_at(HIDDEN);
        let (cell_gate, output_gate) = rest.split_at(HIDDEN);
        for u in 0..HIDDEN {
            c[u] = sigmoid(forget_gate[u]) * c[u] + sigmoid(input_gate[u]) * tanh(cell_gate[u]);
            h[u] = sigmoid(output_gate[u]) * tanh(c[u]);
        }
        let logit = self.out_bias
            + h.iter()
                .zip(&self.out_weight)
                .map(|(&v, w)| v.max(0.0) * w)
                .sum::<f32>();
        sigmoid(logit)
    }
}

/// The model's STFT is a convolution with a basis of windowed cosines (rows `0..BINS`) and
/// sines; we take it by FFT, which is the same only if the basis is exactly that.
fn check_stft_basis(basis: &[f32], window: &[f32]) -> Result<(), String> {
    let worst = (0..2 * BINS)
        .flat_map(|row| (0..FFT_LEN).map(move |n| (row, n)))
        .map(|(row, n)| {
            let phase = std::f64::consts::TAU * (row % BINS) as f64 * n as f64 / FFT_LEN as f64;
            let expected = if row < BINS {
                phase.cos()
            } else {
                -phase.sin()
            } * window[n] as f64;
            (basis[row * FFT_LEN + n] as f64 - expected).abs()
        })
        .fold(0.0, f64::max);
    if worst > 1e-5 {
        return Err(format!(
            "not the Silero VAD 16 kHz model: its STFT basis is not a Hann-windowed DFT \
             (off by {worst:.2e})"
        ));
    }
    Ok(())
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// tanh by one `exp`, of the magnitude so that it cannot overflow: glibc's `tanhf` took a
/// sixth of the network's time. Near 0 it is off by about 1e-7, as float rounding is.
fn tanh(x: f32) -> f32 {
    let e = (-2.0 * x.abs()).exp();
    ((1.0 - e) / (1.0 + e)).copysign(x)
}

/// For each of the vectors `sums` holds (`width` long each), `sums[v] += Σ_i s_v[i]·rows[i]`,
/// where `s_v` is the `rows.len() / width` values of `scales` from `v·step` on. Matrices times
/// vectors taken by rows rather than by dot products: every output is its own sum, so the
/// compiler keeps a block of them in vector registers and no dot product ends in a horizontal
/// sum across lanes (a quarter of the dot-product form's time); and each block of a row is read
/// once for all the vectors, not once per vector (docs/benchmarks.md, "Silero's forward pass").
fn add_scaled_rows(sums: &mut [f32], width: usize, rows: &[f32], scales: &[f32], step: usize) {
    let vectors = sums.len() / width;
    assert!((vectors - 1) * step + rows.len() / width <= scales.len());
    // The count of vectors and the outputs summed at a time are known when compiled, which
    // keeps the sums in vector registers: eight of them (64 floats under AVX2, 128 under
    // AVX-512), as a block's length must divide every layer's width (64, 128, 512).
    const FOUR_BLOCK: usize = if cfg!(target_feature = "avx512f") {
        32
    } else {
        16
    };
    match vectors {
        1 => add_scaled_rows_to::<1, 64>(sums, width, rows, scales, step),
        2 => add_scaled_rows_to::<2, 32>(sums, width, rows, scales, step),
        4 => add_scaled_rows_to::<4, FOUR_BLOCK>(sums, width, rows, scales, step),
        // The layers' frame counts follow from the fixed chunk (FRAMES, strides 1 and 2).
        n => unreachable!("Silero's layers have 1, 2 or 4 output frames, not {n}"),
    }
}

/// [`add_scaled_rows`] for `V` vectors, `BLOCK` outputs at a time.
fn add_scaled_rows_to<const V: usize, const BLOCK: usize>(
    sums: &mut [f32],
    width: usize,
    rows: &[f32],
    scales: &[f32],
    step: usize,
) {
    assert_eq!(width % BLOCK, 0, "a layer {width} wide");
    let block = |v: &[f32], start: usize| -> [f32; BLOCK] {
        v[start..][..BLOCK].try_into().expect("BLOCK long")
    };
    for start in (0..width).step_by(BLOCK) {
        let mut acc: [[f32; BLOCK]; V] = std::array::from_fn(|v| block(sums, v * width + start));
        for (i, row) in rows.chunks_exact(width).enumerate() {
            let row = block(row, start);
            for (v, a) in acc.iter_mut().enumerate() {
                let x = scales[v * step + i];
                for l in 0..BLOCK {
                    a[l] += row[l] * x;
                }
            }
        }
        for (v, a) in acc.iter().enumerate() {
            sums[v * width + start..][..BLOCK].copy_from_slice(a);
        }
    }
}

/// A clone shares the network and copies the state.
#[derive(Clone)]
pub struct SileroVad {
    network: Arc<Network>,
    scratch: Scratch,
    /// The recurrent state, `[h, c]`.
    state: Vec<f32>,
    /// The last `CONTEXT` samples of the previous chunk, then the samples of this one so far.
    input: Vec<f32>,
    probability: f32,
}

impl SileroVad {
    pub fn load(path: &Path) -> Result<Self, String> {
        let network = network(path)?;
        Ok(SileroVad {
            scratch: network.scratch(),
            network,
            state: vec![0.0; 2 * HIDDEN],
            input: vec![0.0; CONTEXT],
            probability: 0.0,
        })
    }

    /// Forgets everything heard: the next chunk is scored as the first of a stream.
    pub fn reset(&mut self) {
        self.state.iter_mut().for_each(|x| *x = 0.0);
        self.input.clear();
        self.input.resize(CONTEXT, 0.0);
        self.probability = 0.0;
    }

    /// Takes the next samples (16 kHz mono) and gives the speech probability of the last whole
    /// chunk (0 before the first).
    pub fn push(&mut self, samples: &[f32]) -> f32 {
        for &x in samples {
            self.input.push(x);
            if self.input.len() == CONTEXT + CHUNK {
                self.probability =
                    self.network
                        .forward(&self.input, &mut self.state, &mut self.scratch);
                self.input.drain(..CHUNK);
            }
        }
        self.probability
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The share of 32-ms chunks with some sound in them that Silero calls speech.
    fn speech_share(clip: &[f32]) -> f64 {
        let mut vad = SileroVad::load(&default_model_path()).expect("model fetched by setup");
        let (mut loud, mut speech) = (0, 0);
        for chunk in clip.chunks_exact(CHUNK) {
            let p = vad.push(chunk);
            if chunk.iter().map(|x| x * x).sum::<f32>() / CHUNK as f32 > 1e-5 {
                loud += 1;
                speech += usize::from(p >= 0.5);
            }
        }
        speech as f64 / loud.max(1) as f64
    }

    #[test]
    fn the_forward_pass_gives_onnxruntimes_probabilities_on_a_fixture_voice() {
        let reference = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("fixtures/reference/silero_alsa_front_left.tsv"),
        )
        .expect("reference file in the repository");
        let expected: Vec<f32> = reference
            .lines()
            .filter(|l| !l.starts_with('#'))
            .map(|l| l.split('\t').nth(1).and_then(|p| p.parse().ok()))
            .collect::<Option<_>>()
            .expect("chunk<TAB>probability lines");
        // The file's samples as onnxruntime read them (the fixture loader takes their offset
        // out, as a room would).
        let voice = crate::audio::wav::read_planar(
            &crate::fixtures::cache_dir().join("speech/alsa_front_left.wav"),
        )
        .expect("fixture fetched by setup")
        .channels
        .swap_remove(0);
        let mut vad = SileroVad::load(&default_model_path()).expect("model fetched by setup");
        let got: Vec<f32> = voice.chunks_exact(CHUNK).map(|c| vad.push(c)).collect();
        assert_eq!(got.len(), expected.len());
        // The reference spans probabilities from 0.005 to 0.9998: a wrong gate order, state
        // or padding moves them by far more than float rounding does.
        for (n, (g, e)) in got.iter().zip(&expected).enumerate() {
            assert!(
                (g - e).abs() < 1e-4,
                "chunk {n}: {g} where onnxruntime gave {e}"
            );
        }
    }

    #[test]
    fn silero_calls_the_fixture_voices_speech_and_a_held_organ_chord_not() {
        // Every voice is called speech in a good part of its sounding chunks (the rest are
        // pauses between words, breaths and consonants).
        for (name, voice) in crate::fixtures::clips("speech").expect("speech fixtures") {
            let share = speech_share(&voice);
            assert!(share > 0.25, "{name} called speech in {share:.2} of chunks");
        }
        // Three harmonic notes held for two seconds, as an organ plays a chord: the kind of
        // sound earshot and the voicing check pass.
        let chord: Vec<f32> = (0..32_000)
            .map(|n| {
                let t = n as f32 / 16_000.0;
                [220.0f32, 277.2, 329.6]
                    .iter()
                    .flat_map(|f| (1..6).map(move |k| (f * k as f32, 0.02 / k as f32)))
                    .map(|(hz, a)| a * (std::f32::consts::TAU * hz * t).sin())
                    .sum()
            })
            .collect();
        let share = speech_share(&chord);
        assert!(
            share < 0.05,
            "a held chord called speech in {share:.2} of chunks"
        );
    }

    #[test]
    fn a_missing_model_is_named_with_what_fetches_it() {
        let err = SileroVad::load(Path::new("/nonexistent/silero.onnx"))
            .err()
            .expect("no model there");
        assert!(
            err.contains("/nonexistent/silero.onnx") && err.contains("setup"),
            "{err}"
        );
    }

    #[test]
    fn a_file_that_is_not_the_model_is_named_with_what_it_lacks() {
        let dir = tempfile::tempdir().unwrap();
        // YuNet's face model: a valid ONNX file without Silero's weights.
        let other = crate::fixtures::cache_dir().join("models/face_detection_yunet_2023mar.onnx");
        let garbage = dir.path().join("garbage.onnx");
        std::fs::write(&garbage, b"\xff\xff\xff\xff not protobuf").unwrap();
        for (path, expected) in [
            (other, "no weight model.stft.forward_basis_buffer"),
            (garbage.clone(), "not an ONNX model"),
        ] {
            let err = SileroVad::load(&path).err().expect("not the model");
            assert!(
                err.contains(&*path.to_string_lossy()) && err.contains(expected),
                "{err}"
            );
        }
    }
}
