//! Audio cores: WAV decoding, voice activity, direction of arrival. Pure: no devices, no clock.

pub mod wav;
