//! Silero VAD, a second opinion on voice: a small recurrent network trained to tell speech from
//! music and noise, run in pure Rust by tract.
//!
//! earshot and our voicing check call harmonic sounds voice (organ and string notes, guitars,
//! synth leads, chimes: the hearing corpus's false alarms are nearly all of them); Silero was
//! trained against exactly such sounds. The model is the 16 kHz one of PyPI's `silero-vad`
//! (MIT), fetched at setup (`fixtures/manifest.tsv`). It takes 512 new samples (32 ms) behind the
//! last 64 of the chunk before and a recurrent state, and gives the probability that the chunk
//! holds speech.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};
use tract_onnx::prelude::*;

const CHUNK: usize = 512;
const CONTEXT: usize = 64;
const SAMPLE_RATE: i64 = 16_000;

type Plan = TypedSimplePlan<TypedModel>;

/// The model file as setup fetches it.
pub fn default_model_path() -> PathBuf {
    crate::fixtures::cache_dir().join("models/silero_vad_16k_op15.onnx")
}

/// The optimised plan of the model at `path`, loaded once per process: optimising takes longer
/// than a minute of audio does to run, and benches build hundreds of VADs.
fn plan(path: &Path) -> Result<Arc<Plan>, String> {
    static PLANS: OnceLock<Mutex<HashMap<PathBuf, Arc<Plan>>>> = OnceLock::new();
    let plans = PLANS.get_or_init(Default::default);
    let mut plans = plans.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(p) = plans.get(path) {
        return Ok(p.clone());
    }
    if !path.is_file() {
        return Err(format!(
            "{}: the Silero VAD model is missing (scripts/setup.sh fetches it)",
            path.display()
        ));
    }
    let load = || -> TractResult<Plan> {
        tract_onnx::onnx()
            .model_for_path(path)?
            .with_input_fact(0, f32::fact([1, CONTEXT + CHUNK]).into())?
            .with_input_fact(1, f32::fact([2, 1, 128]).into())?
            .with_input_fact(2, i64::scalar_fact().into())?
            .into_optimized()?
            .into_runnable()
    };
    let p = Arc::new(load().map_err(|e| {
        format!(
            "{}: not a Silero VAD model tract can run ({e})",
            path.display()
        )
    })?);
    plans.insert(path.to_path_buf(), p.clone());
    Ok(p)
}

pub struct SileroVad {
    plan: Arc<Plan>,
    /// The recurrent state, `[2, 1, 128]`.
    state: Tensor,
    /// The last `CONTEXT` samples of the previous chunk, then the samples of this one so far.
    input: Vec<f32>,
    probability: f32,
}

impl SileroVad {
    pub fn load(path: &Path) -> Result<Self, String> {
        Ok(SileroVad {
            plan: plan(path)?,
            state: Tensor::zero::<f32>(&[2, 1, 128]).map_err(|e| e.to_string())?,
            input: vec![0.0; CONTEXT],
            probability: 0.0,
        })
    }

    /// Takes the next samples (16 kHz mono) and gives the speech probability of the last whole
    /// chunk (0 before the first). The shapes are fixed at load, so a run cannot fail on its
    /// input; should tract fail anyway, the chunk counts as no speech and the error is logged.
    pub fn push(&mut self, samples: &[f32]) -> f32 {
        for &x in samples {
            self.input.push(x);
            if self.input.len() == CONTEXT + CHUNK {
                if let Err(e) = self.run() {
                    tracing::error!("Silero VAD: {e}");
                    self.probability = 0.0;
                }
                self.input.drain(..CHUNK);
            }
        }
        self.probability
    }

    fn run(&mut self) -> TractResult<()> {
        let chunk = Tensor::from_shape(&[1, CONTEXT + CHUNK], &self.input)?;
        let state = std::mem::replace(&mut self.state, Tensor::zero::<f32>(&[0])?);
        let mut out = self.plan.run(tvec!(
            chunk.into(),
            state.into(),
            tensor0(SAMPLE_RATE).into()
        ))?;
        self.probability = out[0].as_slice::<f32>()?.first().copied().unwrap_or(0.0);
        // The new state moves out of the outputs: no copy.
        self.state = out.remove(1).into_tensor();
        Ok(())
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
}
