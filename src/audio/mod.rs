//! Audio cores: WAV decoding, array geometry, echo cancellation, voice activity, direction of
//! arrival. Pure: no devices, no clock.

pub mod aec3;
pub mod beam;
pub mod doa;
pub mod echo;
pub mod geometry;
pub mod offline;
pub mod tdoa;
#[cfg(test)]
pub mod testing;
pub mod vad;
pub mod wav;
