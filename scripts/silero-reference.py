#!/usr/bin/env python3
"""Writes the speech probabilities onnxruntime gives for a fixture clip, chunk by chunk, fed as
`audio::vad::silero` feeds the network (512 new samples behind the last 64 of the chunk
before, the state carried). Our forward pass is tested against this file: a second,
independent implementation of the same model.

Usage: python3 scripts/silero-reference.py fixtures/cache/speech/alsa_front_left.wav \
         > fixtures/reference/silero_alsa_front_left.tsv
Needs `pip install onnxruntime numpy` (not needed to build or test avatar)."""
import sys
import wave

import numpy as np
import onnxruntime

MODEL = "fixtures/cache/models/silero_vad_16k_op15.onnx"
CHUNK, CONTEXT = 512, 64

with wave.open(sys.argv[1]) as w:
    assert w.getframerate() == 16000 and w.getsampwidth() == 2
    pcm = np.frombuffer(w.readframes(w.getnframes()), dtype="<i2")
    samples = pcm.reshape(-1, w.getnchannels())[:, 0].astype(np.float32) / 32768.0

session = onnxruntime.InferenceSession(MODEL, providers=["CPUExecutionProvider"])
state = np.zeros((2, 1, 128), dtype=np.float32)
context = np.zeros(CONTEXT, dtype=np.float32)
print(f"# onnxruntime {onnxruntime.__version__} on {sys.argv[1]}: chunk, speech probability")
for i in range(len(samples) // CHUNK):
    chunk = samples[i * CHUNK:(i + 1) * CHUNK]
    x = np.concatenate([context, chunk])[None, :]
    out, state = session.run(None, {"input": x, "state": state, "sr": np.array(16000, dtype=np.int64)})
    context = x[0, -CONTEXT:]
    print(f"{i}\t{out[0, 0]:.6f}")
