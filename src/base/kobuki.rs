//! The Kobuki serial protocol (docs/design.md section 2), both directions, pure: bytes in, values out.
//!
//! A frame is `AA 55 LEN payload CS` with CS the XOR of LEN and the payload; a payload is a list
//! of sub-payloads `[id][len][data]`. [`FrameDecoder`] takes bytes as they come off the wire and
//! yields whole payloads, resynchronising on the next `AA 55` after garbage, a bad checksum or a
//! frame that can never complete; it never panics, whatever it is fed. [`parse_feedback`] and
//! [`parse_commands`] read the payloads the robot and the host send; unknown sub-payloads are
//! skipped by their length.

pub const HEADER: [u8; 2] = [0xAA, 0x55];

/// Sub-payload ids, host to robot.
pub const CMD_BASE_CONTROL: u8 = 0x01;
/// Sub-payload ids, robot to host.
pub const FB_BASIC_SENSOR_DATA: u8 = 0x01;
pub const FB_INERTIAL_SENSOR: u8 = 0x04;

const BASIC_SENSOR_LEN: usize = 15;
const INERTIAL_LEN: usize = 7;

/// Wheel base of the Kobuki: spin speed (mm/s of each wheel) = 1000 · 0.230 · ω / 2.
pub const MM_PER_S_PER_RAD_S: f64 = 115.0;

/// Wraps a payload into a frame.
pub fn encode_frame(payload: &[u8]) -> Vec<u8> {
    let len = u8::try_from(payload.len()).expect("a Kobuki payload is at most 255 bytes");
    let mut out = Vec::with_capacity(payload.len() + 4);
    out.extend_from_slice(&HEADER);
    out.push(len);
    out.extend_from_slice(payload);
    out.push(payload.iter().fold(len, |cs, b| cs ^ b));
    out
}

/// Base Control: wheel speed in mm/s and turn radius in mm (0 straight, 1 spin in place).
pub fn base_control(speed_mm_s: i16, radius_mm: i16) -> Vec<u8> {
    let [s0, s1] = speed_mm_s.to_le_bytes();
    let [r0, r1] = radius_mm.to_le_bytes();
    encode_frame(&[CMD_BASE_CONTROL, 4, s0, s1, r0, r1])
}

/// Spin in place at `omega` rad/s, counter-clockwise positive; 0 sends a full stop.
pub fn spin(omega_rad_s: f64) -> Vec<u8> {
    let speed = (MM_PER_S_PER_RAD_S * omega_rad_s)
        .round()
        .clamp(i16::MIN as f64, i16::MAX as f64) as i16;
    if speed == 0 {
        base_control(0, 0)
    } else {
        base_control(speed, 1)
    }
}

/// Basic Sensor Data (id 0x01).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BasicSensorData {
    pub timestamp_ms: u16,
    /// 1 right, 2 centre, 4 left.
    pub bumper: u8,
    /// 1 right, 2 left.
    pub wheel_drop: u8,
    pub cliff: u8,
    pub left_encoder: u16,
    pub right_encoder: u16,
    pub left_pwm: i8,
    pub right_pwm: i8,
    pub buttons: u8,
    pub charger: u8,
    /// Tenths of a volt.
    pub battery: u8,
    pub overcurrent: u8,
}

/// Inertial Sensor (id 0x04): the gyro's heading and rate.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct InertialSensor {
    /// Hundredths of a degree, counter-clockwise positive.
    pub angle: i16,
    /// Hundredths of a degree per second.
    pub angle_rate: i16,
}

/// What one feedback frame carried.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Feedback {
    pub basic: Option<BasicSensorData>,
    pub inertial: Option<InertialSensor>,
    /// Ids of sub-payloads that were skipped.
    pub skipped: Vec<u8>,
}

/// A Base Control command as the robot receives it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BaseControl {
    pub speed_mm_s: i16,
    pub radius_mm: i16,
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub enum PayloadError {
    /// A sub-payload claims more bytes than the payload has left.
    Truncated { id: u8, claimed: usize, left: usize },
    /// A known sub-payload is shorter than its fields.
    TooShort { id: u8, len: usize, expected: usize },
}

/// Walks `[id][len][data]` sub-payloads.
fn sub_payloads(payload: &[u8]) -> impl Iterator<Item = Result<(u8, &[u8]), PayloadError>> {
    let mut rest = payload;
    std::iter::from_fn(move || {
        if rest.is_empty() {
            return None;
        }
        if rest.len() < 2 {
            let id = rest[0];
            rest = &[];
            return Some(Err(PayloadError::Truncated {
                id,
                claimed: 1,
                left: 0,
            }));
        }
        let (id, len) = (rest[0], rest[1] as usize);
        if rest.len() - 2 < len {
            let left = rest.len() - 2;
            rest = &[];
            return Some(Err(PayloadError::Truncated {
                id,
                claimed: len,
                left,
            }));
        }
        let data = &rest[2..2 + len];
        rest = &rest[2 + len..];
        Some(Ok((id, data)))
    })
}

fn u16_at(d: &[u8], i: usize) -> u16 {
    u16::from_le_bytes([d[i], d[i + 1]])
}

pub fn parse_feedback(payload: &[u8]) -> Result<Feedback, PayloadError> {
    let mut fb = Feedback::default();
    for sub in sub_payloads(payload) {
        let (id, d) = sub?;
        match id {
            FB_BASIC_SENSOR_DATA => {
                if d.len() < BASIC_SENSOR_LEN {
                    return Err(PayloadError::TooShort {
                        id,
                        len: d.len(),
                        expected: BASIC_SENSOR_LEN,
                    });
                }
                fb.basic = Some(BasicSensorData {
                    timestamp_ms: u16_at(d, 0),
                    bumper: d[2],
                    wheel_drop: d[3],
                    cliff: d[4],
                    left_encoder: u16_at(d, 5),
                    right_encoder: u16_at(d, 7),
                    left_pwm: d[9] as i8,
                    right_pwm: d[10] as i8,
                    buttons: d[11],
                    charger: d[12],
                    battery: d[13],
                    overcurrent: d[14],
                });
            }
            FB_INERTIAL_SENSOR => {
                if d.len() < INERTIAL_LEN {
                    return Err(PayloadError::TooShort {
                        id,
                        len: d.len(),
                        expected: INERTIAL_LEN,
                    });
                }
                fb.inertial = Some(InertialSensor {
                    angle: u16_at(d, 0) as i16,
                    angle_rate: u16_at(d, 2) as i16,
                });
            }
            other => fb.skipped.push(other),
        }
    }
    Ok(fb)
}

/// The Base Control commands in a host-to-robot payload; other commands are skipped.
pub fn parse_commands(payload: &[u8]) -> Result<Vec<BaseControl>, PayloadError> {
    let mut out = Vec::new();
    for sub in sub_payloads(payload) {
        let (id, d) = sub?;
        if id == CMD_BASE_CONTROL {
            if d.len() < 4 {
                return Err(PayloadError::TooShort {
                    id,
                    len: d.len(),
                    expected: 4,
                });
            }
            out.push(BaseControl {
                speed_mm_s: u16_at(d, 0) as i16,
                radius_mm: u16_at(d, 2) as i16,
            });
        }
    }
    Ok(out)
}

/// Encodes a feedback payload with both sub-payloads the driver reads, as the robot sends it.
pub fn encode_feedback(basic: &BasicSensorData, inertial: &InertialSensor) -> Vec<u8> {
    let mut p = Vec::with_capacity(2 + BASIC_SENSOR_LEN + 2 + INERTIAL_LEN);
    p.extend_from_slice(&[FB_BASIC_SENSOR_DATA, BASIC_SENSOR_LEN as u8]);
    p.extend_from_slice(&basic.timestamp_ms.to_le_bytes());
    p.extend_from_slice(&[basic.bumper, basic.wheel_drop, basic.cliff]);
    p.extend_from_slice(&basic.left_encoder.to_le_bytes());
    p.extend_from_slice(&basic.right_encoder.to_le_bytes());
    p.extend_from_slice(&[
        basic.left_pwm as u8,
        basic.right_pwm as u8,
        basic.buttons,
        basic.charger,
        basic.battery,
        basic.overcurrent,
    ]);
    p.extend_from_slice(&[FB_INERTIAL_SENSOR, INERTIAL_LEN as u8]);
    p.extend_from_slice(&inertial.angle.to_le_bytes());
    p.extend_from_slice(&inertial.angle_rate.to_le_bytes());
    p.extend_from_slice(&[0, 0, 0]);
    encode_frame(&p)
}

/// Counters of what the decoder threw away.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DecodeStats {
    pub frames: u64,
    /// Bytes skipped while looking for a header.
    pub garbage_bytes: u64,
    pub bad_checksums: u64,
}

/// Reassembles frames from a byte stream.
#[derive(Default)]
pub struct FrameDecoder {
    buf: Vec<u8>,
    pub stats: DecodeStats,
}

impl FrameDecoder {
    pub fn new() -> Self {
        FrameDecoder::default()
    }

    pub fn feed(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// The next complete, checksum-valid payload, if the bytes so far hold one.
    pub fn next_payload(&mut self) -> Option<Vec<u8>> {
        loop {
            let start = self.buf.windows(2).position(|w| w == HEADER);
            match start {
                None => {
                    // Keep a trailing 0xAA: it may be the first half of a header.
                    let keep = usize::from(self.buf.last() == Some(&HEADER[0]));
                    let drop = self.buf.len() - keep;
                    self.stats.garbage_bytes += drop as u64;
                    self.buf.drain(..drop);
                    return None;
                }
                Some(i) if i > 0 => {
                    self.stats.garbage_bytes += i as u64;
                    self.buf.drain(..i);
                }
                Some(_) => {}
            }
            if self.buf.len() < 3 {
                return None;
            }
            let len = self.buf[2] as usize;
            if self.buf.len() < 3 + len + 1 {
                return None;
            }
            let payload = &self.buf[3..3 + len];
            let cs = payload.iter().fold(self.buf[2], |c, b| c ^ b);
            if cs == self.buf[3 + len] {
                let out = payload.to_vec();
                self.buf.drain(..3 + len + 1);
                self.stats.frames += 1;
                return Some(out);
            }
            // A false header or a corrupt frame: skip its first byte and search again, so a real
            // header inside it is not lost.
            self.stats.bad_checksums += 1;
            self.stats.garbage_bytes += 1;
            self.buf.drain(..1);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base_control_bytes_match_the_protocol_spec() {
        // docs/design.md section 2: a 1 rad/s spin.
        assert_eq!(
            spin(1.0),
            vec![0xAA, 0x55, 0x06, 0x01, 0x04, 0x73, 0x00, 0x01, 0x00, 0x71]
        );
        // Stop: speed 0, radius 0.
        assert_eq!(
            spin(0.0),
            vec![0xAA, 0x55, 0x06, 0x01, 0x04, 0x00, 0x00, 0x00, 0x00, 0x03]
        );
        // Clockwise 1 rad/s: speed -115 = 0xFF8D.
        assert_eq!(
            spin(-1.0),
            vec![
                0xAA,
                0x55,
                0x06,
                0x01,
                0x04,
                0x8D,
                0xFF,
                0x01,
                0x00,
                0x06 ^ 0x01 ^ 0x04 ^ 0x8D ^ 0xFF ^ 0x01
            ]
        );
        // Straight at 200 mm/s.
        assert_eq!(
            base_control(200, 0),
            vec![
                0xAA,
                0x55,
                0x06,
                0x01,
                0x04,
                0xC8,
                0x00,
                0x00,
                0x00,
                0x06 ^ 0x01 ^ 0x04 ^ 0xC8
            ]
        );
    }

    fn basic() -> BasicSensorData {
        BasicSensorData {
            timestamp_ms: 0x1234,
            bumper: 2,
            wheel_drop: 0,
            cliff: 0,
            left_encoder: 1000,
            right_encoder: 64000,
            left_pwm: -5,
            right_pwm: 7,
            buttons: 0,
            charger: 0,
            battery: 160,
            overcurrent: 0,
        }
    }

    #[test]
    fn feedback_is_read_field_by_field_from_hand_built_bytes() {
        #[rustfmt::skip]
        let payload = [
            0x01, 15, 0x34, 0x12, 2, 0, 0, 0xE8, 0x03, 0x00, 0xFA, 0xFB, 0x07, 0, 0, 160, 0,
            0x04, 7, 0x28, 0x23, 0x18, 0xFC, 0, 0, 0,
        ];
        let fb = parse_feedback(&payload).unwrap();
        assert_eq!(fb.basic, Some(basic()));
        // 0x2328 = 9000 = 90.00°, 0xFC18 = -1000 = -10.00°/s.
        assert_eq!(
            fb.inertial,
            Some(InertialSensor {
                angle: 9000,
                angle_rate: -1000
            })
        );
        assert_eq!(
            encode_feedback(
                &basic(),
                &InertialSensor {
                    angle: 9000,
                    angle_rate: -1000
                }
            ),
            encode_frame(&payload)
        );
    }

    #[test]
    fn unknown_sub_payloads_are_skipped_by_length() {
        let mut payload = vec![0x03, 3, 1, 2, 3];
        payload.extend_from_slice(&[0x04, 7, 0x10, 0x00, 0, 0, 0, 0, 0]);
        let fb = parse_feedback(&payload).unwrap();
        assert_eq!(fb.skipped, vec![0x03]);
        assert_eq!(fb.inertial.unwrap().angle, 16);
    }

    #[test]
    fn malformed_payloads_are_errors() {
        assert_eq!(
            parse_feedback(&[0x04, 7, 1, 2]),
            Err(PayloadError::Truncated {
                id: 4,
                claimed: 7,
                left: 2
            })
        );
        assert_eq!(
            parse_feedback(&[0x01, 3, 1, 2, 3]),
            Err(PayloadError::TooShort {
                id: 1,
                len: 3,
                expected: 15
            })
        );
        assert_eq!(
            parse_commands(&[0x01]),
            Err(PayloadError::Truncated {
                id: 1,
                claimed: 1,
                left: 0
            })
        );
    }

    fn decode_all(bytes: &[u8], chunk: usize) -> (Vec<Vec<u8>>, DecodeStats) {
        let mut d = FrameDecoder::new();
        let mut out = Vec::new();
        for c in bytes.chunks(chunk.max(1)) {
            d.feed(c);
            while let Some(p) = d.next_payload() {
                out.push(p);
            }
        }
        (out, d.stats)
    }

    #[test]
    fn decoder_resyncs_after_garbage_false_headers_and_corrupt_frames() {
        let good = encode_frame(&[1, 2, 3]);
        let mut corrupt = encode_frame(&[9, 9, 9]);
        *corrupt.last_mut().unwrap() ^= 0xFF;
        let mut stream = vec![0x00, 0xAA, 0x13, 0xAA, 0x55, 0x05];
        stream.extend_from_slice(&good);
        stream.extend_from_slice(&corrupt);
        stream.extend_from_slice(&good);
        for chunk in [1, 2, 3, 7, 100] {
            let (payloads, stats) = decode_all(&stream, chunk);
            // The false header (AA 55 05 ...) claims 5 bytes of the good frame and fails its
            // checksum; the corrupt frame fails too; both good frames still come through.
            assert_eq!(
                payloads,
                vec![vec![1, 2, 3], vec![1, 2, 3]],
                "chunk {chunk}"
            );
            assert_eq!(stats.frames, 2);
            assert!(stats.bad_checksums >= 1);
        }
    }

    #[test]
    fn a_truncated_frame_waits_for_the_rest() {
        let frame = base_control(100, 1);
        let mut d = FrameDecoder::new();
        d.feed(&frame[..5]);
        assert_eq!(d.next_payload(), None);
        d.feed(&frame[5..]);
        assert_eq!(
            parse_commands(&d.next_payload().unwrap()).unwrap(),
            vec![BaseControl {
                speed_mm_s: 100,
                radius_mm: 1
            }]
        );
    }

    /// xorshift64*: deterministic bytes for the robustness test.
    fn noise(seed: &mut u64) -> u8 {
        *seed ^= *seed >> 12;
        *seed ^= *seed << 25;
        *seed ^= *seed >> 27;
        (seed.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 56) as u8
    }

    #[test]
    fn arbitrary_bytes_never_panic_and_good_frames_survive_them() {
        let mut seed = 0x9E37_79B9_7F4A_7C15u64;
        let good = encode_feedback(
            &basic(),
            &InertialSensor {
                angle: -4500,
                angle_rate: 30,
            },
        );
        for round in 0..2000 {
            let n = (noise(&mut seed) as usize) * 4;
            let mut stream: Vec<u8> = (0..n)
                .map(|_| {
                    let b = noise(&mut seed);
                    // Plenty of header bytes, so false headers are common.
                    if b < 40 {
                        0xAA
                    } else if b < 80 {
                        0x55
                    } else {
                        b
                    }
                })
                .collect();
            let (payloads, _) = decode_all(&stream, 1 + round % 13);
            for p in payloads {
                let _ = parse_feedback(&p);
                let _ = parse_commands(&p);
            }
            // Noise, then good frames: the noise may end in a false header that claims up to
            // 255 bytes and swallows the first few, but the decoder resyncs and the last one is
            // always recovered.
            for _ in 0..10 {
                stream.extend_from_slice(&good);
            }
            let (payloads, _) = decode_all(&stream, 1 + round % 13);
            let last = payloads.last().expect("the final good frame is decoded");
            assert_eq!(parse_feedback(last).unwrap().inertial.unwrap().angle, -4500);
        }
    }
}
