//! The station's sound as Opus (docs/design.md section 10): the room's beam to the remote
//! attendee in 20 ms packets, and the attendee's microphone back to samples for the robot's
//! loudspeaker, with the decoder's concealment filling packets the network lost.
//!
//! Opus is libopus (Debian's `libopus-dev`) through the `opus` crate. WebRTC's Opus always
//! counts RTP time at 48 kHz, whatever rate the samples have.

use opus::{Application, Bitrate, Channels, Decoder, Encoder};
use std::sync::Arc;

/// WebRTC's packet length: what browsers send and expect.
const PACKET_S: f64 = 0.02;
/// Opus's RTP clock (RFC 7587), at any sample rate.
pub const RTP_RATE: u32 = 48_000;
/// Longest packet Opus makes at the rates used here.
const MAX_PACKET_BYTES: usize = 1500;
/// Losses longer than this are a new stream, not a gap to conceal.
const MAX_CONCEALED_PACKETS: u64 = 5;

/// One Opus packet and where it starts, in RTP time (48 kHz ticks).
#[derive(Clone, Debug)]
pub struct VoicePacket {
    pub rtp_time: u64,
    pub data: Arc<[u8]>,
}

/// `sample_rate` if Opus takes it, else why not.
pub fn opus_rate(sample_rate: u32) -> Result<u32, String> {
    match sample_rate {
        8000 | 12000 | 16000 | 24000 | 48000 => Ok(sample_rate),
        _ => Err(format!(
            "Opus takes audio at 8, 12, 16, 24 or 48 kHz, not {sample_rate} Hz"
        )),
    }
}

/// Mono samples to 20 ms Opus packets; made again when the rate changes.
pub struct VoiceEncoder {
    bitrate_bps: i32,
    encoder: Option<(Encoder, u32)>,
    pending: Vec<f32>,
    /// Samples encoded so far, the packets' clock.
    sent: u64,
}

impl VoiceEncoder {
    pub fn new(bitrate_bps: i32) -> Self {
        VoiceEncoder {
            bitrate_bps,
            encoder: None,
            pending: Vec::new(),
            sent: 0,
        }
    }

    /// Takes samples at `sample_rate`; every whole packet they complete comes back.
    pub fn push(&mut self, samples: &[f32], sample_rate: u32) -> Result<Vec<VoicePacket>, String> {
        let rate = opus_rate(sample_rate)?;
        if !matches!(&self.encoder, Some((_, r)) if *r == rate) {
            let mut encoder = Encoder::new(rate, Channels::Mono, Application::Voip)
                .map_err(|e| format!("cannot start the Opus encoder: {e}"))?;
            encoder
                .set_bitrate(Bitrate::Bits(self.bitrate_bps))
                .map_err(|e| format!("Opus refused {} bit/s: {e}", self.bitrate_bps))?;
            self.encoder = Some((encoder, rate));
            self.pending.clear();
        }
        let (encoder, _) = self.encoder.as_mut().expect("made above");
        let per_packet = (rate as f64 * PACKET_S) as usize;
        self.pending.extend_from_slice(samples);
        let mut packets = Vec::new();
        let mut buf = [0u8; MAX_PACKET_BYTES];
        let mut start = 0;
        while self.pending.len() - start >= per_packet {
            let n = encoder
                .encode_float(&self.pending[start..start + per_packet], &mut buf)
                .map_err(|e| format!("Opus encoding failed: {e}"))?;
            packets.push(VoicePacket {
                rtp_time: self.sent * (RTP_RATE / rate) as u64,
                data: buf[..n].into(),
            });
            self.sent += per_packet as u64;
            start += per_packet;
        }
        self.pending.drain(..start);
        Ok(packets)
    }
}

/// Opus packets to mono samples at a fixed rate, concealing short losses.
pub struct VoiceDecoder {
    decoder: Decoder,
    sample_rate: u32,
    /// RTP time the next packet should start at.
    expected: Option<u64>,
}

impl VoiceDecoder {
    pub fn new(sample_rate: u32) -> Result<Self, String> {
        let rate = opus_rate(sample_rate)?;
        let decoder = Decoder::new(rate, Channels::Mono)
            .map_err(|e| format!("cannot start the Opus decoder: {e}"))?;
        Ok(VoiceDecoder {
            decoder,
            sample_rate: rate,
            expected: None,
        })
    }

    pub fn sample_rate(&self) -> u32 {
        self.sample_rate
    }

    /// The samples of one packet, after concealment for any packets lost just before it.
    pub fn decode(&mut self, rtp_time: u64, packet: &[u8]) -> Result<Vec<f32>, String> {
        let ticks_per_packet = (RTP_RATE as f64 * PACKET_S) as u64;
        let per_packet = (self.sample_rate as f64 * PACKET_S) as usize;
        // 120 ms, Opus's longest packet.
        let mut buf = vec![0f32; per_packet * 6];
        let mut out = Vec::new();
        let lost = self
            .expected
            .filter(|&e| rtp_time > e)
            .map_or(0, |e| (rtp_time - e) / ticks_per_packet);
        if lost <= MAX_CONCEALED_PACKETS {
            for _ in 0..lost {
                let n = self
                    .decoder
                    .decode_float(&[], &mut buf[..per_packet], false)
                    .map_err(|e| format!("Opus concealment failed: {e}"))?;
                out.extend_from_slice(&buf[..n]);
            }
        }
        let n = self
            .decoder
            .decode_float(packet, &mut buf, false)
            .map_err(|e| format!("a broken Opus packet: {e}"))?;
        out.extend_from_slice(&buf[..n]);
        let ticks = n as u64 * (RTP_RATE / self.sample_rate) as u64;
        self.expected = Some(rtp_time + ticks);
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tone(n: usize, rate: u32, hz: f64) -> Vec<f32> {
        (0..n)
            .map(|i| {
                (0.3 * (2.0 * std::f64::consts::PI * hz * i as f64 / rate as f64).sin()) as f32
            })
            .collect()
    }

    #[test]
    fn samples_come_back_through_opus_as_the_same_tone_in_20_ms_packets() {
        let rate = 16_000;
        let mut enc = VoiceEncoder::new(24_000);
        // Frames of 30 ms: packets straddle them.
        let input = tone(rate as usize, rate, 440.0);
        let packets: Vec<VoicePacket> = input
            .chunks(480)
            .flat_map(|c| enc.push(c, rate).unwrap())
            .collect();
        assert_eq!(packets.len(), 50);
        let ticks: Vec<u64> = packets.iter().map(|p| p.rtp_time).collect();
        assert!(ticks.windows(2).all(|w| w[1] - w[0] == 960), "{ticks:?}");
        let mut dec = VoiceDecoder::new(rate).unwrap();
        let out: Vec<f32> = packets
            .iter()
            .flat_map(|p| dec.decode(p.rtp_time, &p.data).unwrap())
            .collect();
        assert_eq!(out.len(), input.len());
        // Opus delays by its look-ahead; compare the tone's power and its pitch by the
        // correlation at one period, away from the start.
        let steady = &out[4000..];
        let power = steady.iter().map(|x| x * x).sum::<f32>() / steady.len() as f32;
        assert!((power - 0.045).abs() < 0.01, "power {power}");
        let period = (rate as f64 / 440.0).round() as usize;
        let corr: f32 = steady
            .iter()
            .zip(&steady[period..])
            .map(|(a, b)| a * b)
            .sum::<f32>()
            / steady[period..].len() as f32;
        assert!(corr > 0.8 * power, "correlation {corr} of power {power}");
    }

    #[test]
    fn a_lost_packet_is_concealed_so_the_stream_keeps_its_length() {
        let rate = 16_000;
        let mut enc = VoiceEncoder::new(24_000);
        let packets = enc.push(&tone(3200, rate, 300.0), rate).unwrap();
        let mut dec = VoiceDecoder::new(rate).unwrap();
        let kept: Vec<&VoicePacket> = packets
            .iter()
            .enumerate()
            .filter(|(i, _)| *i != 4)
            .map(|(_, p)| p)
            .collect();
        let total: usize = kept
            .iter()
            .map(|p| dec.decode(p.rtp_time, &p.data).unwrap().len())
            .sum();
        assert_eq!(total, 3200);
    }

    #[test]
    fn rates_opus_cannot_take_are_refused_by_name() {
        let err = VoiceEncoder::new(24_000)
            .push(&[0.0; 441], 44_100)
            .unwrap_err();
        assert!(err.contains("44100 Hz"), "{err}");
        assert!(VoiceDecoder::new(44_100).is_err());
    }
}
