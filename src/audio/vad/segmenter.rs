//! From per-frame verdicts to voiced segments ([`Segmenter`]), each dated from the onset of its
//! sound ([`OnsetFinder`]).

use crate::messages::{SegmentEdge, VoiceActivity, VoicedSegment};

/// Turns per-frame verdicts into voiced segments.
#[derive(Clone, Debug)]
pub struct Segmenter {
    hangover_s: f64,
    min_segment_s: f64,
    speech_activity_s: f64,
    next_id: u64,
    state: SegState,
}

#[derive(Clone, Copy, Debug)]
enum SegState {
    Idle,
    Candidate {
        start: f64,
        voiced_s: f64,
        last_voiced: f64,
    },
    Active {
        id: u64,
        start: f64,
        last_voiced: f64,
    },
}

impl Segmenter {
    pub fn new(hangover_s: f64, min_segment_s: f64, speech_activity_s: f64) -> Self {
        Segmenter {
            hangover_s,
            min_segment_s,
            speech_activity_s,
            next_id: 1,
            state: SegState::Idle,
        }
    }

    /// Whether a confirmed segment is going on (in its hangover too).
    pub fn is_confirmed(&self) -> bool {
        matches!(self.state, SegState::Active { .. })
    }

    fn segment(&self, id: u64, start: f64, end: f64) -> VoicedSegment {
        let length_s = end - start;
        VoicedSegment {
            id,
            start,
            length_s,
            speech_activity: length_s > self.speech_activity_s,
        }
    }

    /// The verdict on the frame `[t, t_end)`; `onset` (at most `t`) is where the sound this
    /// frame belongs to began, where a segment it starts is dated from.
    pub fn push(&mut self, t: f64, t_end: f64, voiced: bool, onset: f64) -> VoiceActivity {
        let mut edge = SegmentEdge::None;
        let mut segment = None;
        self.state = match (self.state, voiced) {
            (SegState::Idle, false) => SegState::Idle,
            (SegState::Idle, true) => {
                self.confirm(onset.min(t), t_end - t, t_end, &mut edge, &mut segment)
            }
            (
                SegState::Candidate {
                    start, voiced_s, ..
                },
                true,
            ) => self.confirm(
                start,
                voiced_s + (t_end - t),
                t_end,
                &mut edge,
                &mut segment,
            ),
            (SegState::Candidate { last_voiced, .. }, false)
                if t_end - last_voiced > self.hangover_s =>
            {
                SegState::Idle
            }
            (s @ SegState::Candidate { .. }, false) => s,
            (SegState::Active { id, start, .. }, true) => {
                segment = Some(self.segment(id, start, t_end));
                SegState::Active {
                    id,
                    start,
                    last_voiced: t_end,
                }
            }
            (
                SegState::Active {
                    id,
                    start,
                    last_voiced,
                },
                false,
            ) => {
                segment = Some(self.segment(id, start, last_voiced));
                if t_end - last_voiced > self.hangover_s {
                    edge = SegmentEdge::Ended;
                    SegState::Idle
                } else {
                    SegState::Active {
                        id,
                        start,
                        last_voiced,
                    }
                }
            }
        };
        VoiceActivity {
            t,
            t_end,
            voiced,
            segment,
            edge,
        }
    }

    fn confirm(
        &mut self,
        start: f64,
        voiced_s: f64,
        t_end: f64,
        edge: &mut SegmentEdge,
        segment: &mut Option<VoicedSegment>,
    ) -> SegState {
        if voiced_s + 1e-9 < self.min_segment_s {
            return SegState::Candidate {
                start,
                voiced_s,
                last_voiced: t_end,
            };
        }
        let id = self.next_id;
        self.next_id += 1;
        *edge = SegmentEdge::Started;
        *segment = Some(self.segment(id, start, t_end));
        SegState::Active {
            id,
            start,
            last_voiced: t_end,
        }
    }
}

/// Mean power per sample under which a frame is digital silence: -120 dBFS, 20 dB under the
/// quantisation noise of 16-bit samples, which any analog capture exceeds.
const DIGITAL_SILENCE: f32 = 1e-12;

/// Where a sound began: frame energies against a tracked noise floor.
///
/// The VAD engine and the voicing check call a frame voice some frames into a word (a median of
/// 50 ms, up to 270 ms after a soft consonant, on the fixture voices), so a segment dated from
/// its first voiced frame starts late, and so does its first DOA. The onset is the first frame
/// of the run of frames, ending at the current one, that stand `rise` above the floor. The
/// floor follows the quietest frames: down at once, up by 3 dB a second, so speech does not
/// lift it. Frames of digital silence (a device that starts or is muted, a canceller filling its
/// delay line) are no measure of the room: held as the floor, they would keep it at zero for
/// good, since it rises by a factor.
#[derive(Clone, Debug)]
pub struct OnsetFinder {
    rise: f32,
    floor_rise_per_frame: f32,
    floor: Option<f32>,
    /// Start of the current loud run, if the current frame is loud.
    run_start: Option<f64>,
    max_pre_roll_s: f64,
}

impl OnsetFinder {
    pub fn new(rise_db: f64, max_pre_roll_s: f64, frame_s: f64) -> Self {
        OnsetFinder {
            rise: 10f32.powf(rise_db as f32 / 10.0),
            floor_rise_per_frame: 10f32.powf(0.3 * frame_s as f32),
            floor: None,
            run_start: None,
            max_pre_roll_s,
        }
    }

    /// The noise floor (mean power per sample) so far, once a frame has been seen.
    pub fn floor(&self) -> Option<f32> {
        self.floor
    }

    /// Takes the frame `[t, …)` of mean power `power`; returns where its sound began (`t` when
    /// the frame is not above the floor).
    pub fn push(&mut self, t: f64, power: f32) -> f64 {
        if power < DIGITAL_SILENCE {
            self.run_start = None;
            return t;
        }
        let floor = self.floor.get_or_insert(power);
        let loud = power > *floor * self.rise;
        *floor = if power < *floor {
            power
        } else {
            *floor * self.floor_rise_per_frame
        };
        self.run_start = if loud {
            Some(self.run_start.unwrap_or(t))
        } else {
            None
        };
        self.run_start
            .map_or(t, |start| start.max(t - self.max_pre_roll_s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Frames of 10 ms from a string: '#' voiced, '.' not.
    fn run(pattern: &str) -> Vec<VoiceActivity> {
        let mut s = Segmenter::new(0.05, 0.03, 0.1);
        pattern
            .chars()
            .enumerate()
            .map(|(i, c)| {
                let t = i as f64 * 0.01;
                s.push(t, t + 0.01, c == '#', t)
            })
            .collect()
    }

    fn edges(v: &[VoiceActivity]) -> Vec<(usize, SegmentEdge)> {
        v.iter()
            .enumerate()
            .filter(|(_, a)| a.edge != SegmentEdge::None)
            .map(|(i, a)| (i, a.edge))
            .collect()
    }

    #[test]
    fn a_click_shorter_than_the_minimum_is_never_a_segment() {
        let v = run("..##........");
        assert!(edges(&v).is_empty());
        assert!(v.iter().all(|a| a.segment.is_none()));
    }

    #[test]
    fn a_segment_starts_once_confirmed_and_ends_after_the_hangover() {
        let v = run("..######.......");
        // Confirmed at the third voiced frame (30 ms); ends 6 frames after the last voiced one.
        assert_eq!(
            edges(&v),
            vec![(4, SegmentEdge::Started), (13, SegmentEdge::Ended)]
        );
        let seg = v[4].segment.unwrap();
        assert!((seg.start - 0.02).abs() < 1e-9);
        let end = v[13].segment.unwrap();
        assert!((end.length_s - 0.06).abs() < 1e-9, "{end:?}");
    }

    #[test]
    fn gaps_shorter_than_the_hangover_do_not_split_a_segment() {
        let v = run("####...####..####........");
        let e = edges(&v);
        assert_eq!(e.len(), 2);
        let ids: std::collections::BTreeSet<u64> =
            v.iter().filter_map(|a| a.segment.map(|s| s.id)).collect();
        assert_eq!(ids.len(), 1);
    }

    #[test]
    fn speech_activity_is_flagged_once_longer_than_its_threshold() {
        let v = run("##############......");
        assert!(!v[8].segment.unwrap().speech_activity);
        assert!(v[12].segment.unwrap().speech_activity);
    }

    #[test]
    fn a_segment_is_dated_from_the_onset_of_its_sound() {
        let mut s = Segmenter::new(0.05, 0.03, 0.1);
        assert!(s.push(0.00, 0.01, false, 0.00).segment.is_none());
        s.push(0.01, 0.02, true, 0.005);
        s.push(0.02, 0.03, true, 0.005);
        let v = s.push(0.03, 0.04, true, 0.005);
        assert_eq!(v.edge, SegmentEdge::Started);
        assert_eq!(v.segment.unwrap().start, 0.005);
    }

    /// Onsets found over frames of 10 ms with these powers in dB (noise floor at 0 dB).
    fn onsets(powers_db: &[f32], max_pre_roll_s: f64) -> Vec<f64> {
        let mut f = OnsetFinder::new(6.0, max_pre_roll_s, 0.01);
        powers_db
            .iter()
            .enumerate()
            .map(|(i, db)| f.push(i as f64 * 0.01, 10f32.powf(db / 10.0)))
            .map(|t| (t * 100.0).round() / 100.0)
            .collect()
    }

    #[test]
    fn the_onset_is_where_the_sound_rose_above_the_floor() {
        let o = onsets(&[0.0, 1.0, 0.0, 10.0, 20.0, 25.0, 0.0, 12.0], 1.0);
        assert_eq!(o, vec![0.0, 0.01, 0.02, 0.03, 0.03, 0.03, 0.06, 0.07]);
    }

    #[test]
    fn the_onset_is_at_most_the_pre_roll_back() {
        let o = onsets(&[0.0, 20.0, 20.0, 20.0, 20.0, 20.0], 0.02);
        assert_eq!(o, vec![0.0, 0.01, 0.01, 0.01, 0.02, 0.03]);
    }

    #[test]
    fn digital_silence_does_not_hold_the_floor_down() {
        let mut p = vec![f32::NEG_INFINITY; 5];
        p.extend(std::iter::repeat_n(0.0, 100));
        p.push(20.0);
        let o = onsets(&p, 1.0);
        // The room's own level is no sound; the louder frame is one, from itself on.
        assert_eq!((o[4], o[50], o[104]), (0.04, 0.5, 1.04));
        assert_eq!(o[105], 1.05);
    }

    #[test]
    fn the_floor_follows_a_quieter_room_at_once_and_a_louder_one_slowly() {
        // The room falls 20 dB quieter: the old level is now a sound.
        let o = onsets(&[20.0, 0.0, 20.0], 1.0);
        assert_eq!(o[2], 0.02);
        // The room turns 10 dB louder for good (a fan starts): a sound at first, then, once
        // the floor has risen 3 dB a second to within 6 dB of it (after about 1.3 s), not.
        let mut p = vec![0.0];
        p.extend(std::iter::repeat_n(10.0, 300));
        let o = onsets(&p, 1.0);
        assert_eq!((o[1], o[100]), (0.01, 0.01));
        assert_eq!((o[200], o[300]), (2.0, 3.0));
    }
}
