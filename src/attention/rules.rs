//! The paper's four rules, as docs/design.md section 4 reads them: which DOAs qualify for a turn,
//! and to where. Pure: decisions depend only on the DOAs' capture times and directions.
//!
//! For each DOA `d` (room frame), against the last one heard `p` and the current attention target:
//! a DOA captured while turning, or below `min_confidence`, never turns the robot, but it was still
//! heard: it counts for the timing of the next one and for who took part in the last `gap_s`
//! seconds (otherwise a turn's own smeared DOAs would make every reply look like a lone speaker
//! after silence). Rule 4 (speech activity from a cluster of two or more people, or from two people
//! heard talking at once who fit in the view together) aims at the middle of the cluster's talkers
//! (each one's mean counted once, as Rule 2 counts clusters), or of the two clusters; Rule 1 (more
//! than `gap_s` since `p`, or the same segment continuing, its last DOA within `gap_s`) aims at
//! `d`; Rule 2 (a different segment within `gap_s`) aims at the neutral direction: the circular
//! mean of the last `gap_s` seconds of DOAs, taken per cluster first so that a talker who speaks
//! twice does not pull the middle toward them (A, B, A looks between A and B, and stays there), but
//! only when everyone involved fits in the camera's view together (their spread at most
//! `fit_spread_deg`, the HFOV less 10°): people farther apart cannot be framed together, and then
//! the current speaker is followed (Rule 1). Rule 4's clusters always fit (their members lie within
//! the clusterer's radius, 20°, of the mean). Rule 3 then vetoes the turn if `d`, or the aim, is
//! within `min_turn_deg` of the current target, or if `d` comes from the cluster that set the
//! target while that cluster's mean is still within `min_turn_deg` of it (two people close together
//! in one cluster are both in view from there: turning between them is fidgeting), or if, while one
//! voice segment goes on, two talk at once and the robot already looks at the weaker (turning to
//! the other, then back as their levels cross, would be swinging).

use crate::angles::{arc_spread, circular_mean, wrap_delta};
use crate::messages::events::Verdict;
use crate::messages::{ClusteredDoa, DoaEstimate, QualifiedDoa, QualifiedKind};
use std::collections::VecDeque;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RuleConfig {
    pub min_turn_deg: f64,
    pub gap_s: f64,
    pub min_confidence: f64,
    /// The widest spread of people a middle aim (Rule 2) still frames: the HFOV less 10°.
    pub fit_spread_deg: f64,
}

impl Default for RuleConfig {
    fn default() -> Self {
        RuleConfig {
            min_turn_deg: 5.0,
            gap_s: 2.0,
            min_confidence: 0.0,
            fit_spread_deg: 50.0,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RuleDecision {
    pub verdict: Verdict,
    /// Set when the DOA qualifies a turn.
    pub qualified: Option<QualifiedDoa>,
    /// Where the rule aimed (also when Rule 3 vetoed it).
    pub aim_deg: Option<f64>,
}

pub struct RuleGate {
    cfg: RuleConfig,
    last: Option<DoaEstimate>,
    /// DOAs heard in the last `gap_s` seconds: (capture time, cluster id, cluster mean).
    recent: VecDeque<(f64, u64, f64)>,
    target: Option<f64>,
    /// What kind of aim the current target is.
    target_kind: Option<QualifiedKind>,
    /// The cluster of the DOA that set the current target.
    target_cluster: Option<u64>,
}

impl RuleGate {
    pub fn new(cfg: RuleConfig) -> Self {
        RuleGate {
            cfg,
            last: None,
            recent: VecDeque::new(),
            target: None,
            target_kind: None,
            target_cluster: None,
        }
    }

    pub fn target(&self) -> Option<f64> {
        self.target
    }

    /// The clusters heard in the last `gap_s`, each once (at its latest mean).
    fn recent_clusters(&self) -> Vec<f64> {
        let mut ids: Vec<u64> = self.recent.iter().map(|r| r.1).collect();
        ids.sort_unstable();
        ids.dedup();
        ids.iter()
            .filter_map(|&id| self.recent.iter().rev().find(|r| r.1 == id).map(|r| r.2))
            .collect()
    }

    pub fn handle_doa(&mut self, c: &ClusteredDoa) -> RuleDecision {
        let d = c.doa;
        let reject = |verdict| RuleDecision {
            verdict,
            qualified: None,
            aim_deg: None,
        };
        let lone = self.last.is_none_or(|p| d.t - p.t > self.cfg.gap_s);
        // A segment whose DOAs stopped reaching the rules for more than `gap_s` (held back
        // as the robot's own loudspeaker's, which can hold a segment open across the room's
        // turns) starts afresh.
        let continuing = !lone && self.last.is_some_and(|p| p.segment_id == d.segment_id);
        self.last = Some(d);
        while self
            .recent
            .front()
            .is_some_and(|r| d.t - r.0 > self.cfg.gap_s)
        {
            self.recent.pop_front();
        }
        self.recent
            .push_back((d.t, c.cluster.id, c.cluster.mean_deg));
        if d.while_turning {
            return reject(Verdict::WhileTurning);
        }
        if d.confidence < self.cfg.min_confidence {
            return reject(Verdict::LowConfidence);
        }
        // Carrying on inside a middle's framing needs no turn; a DOA beyond it is someone
        // else, whose turn the VAD heard as the same segment.
        if continuing
            && matches!(
                self.target_kind,
                Some(QualifiedKind::Neutral | QualifiedKind::Group)
            )
            && self.target.is_some_and(|t| {
                wrap_delta(d.room_azimuth_deg, t).abs() <= self.cfg.fit_spread_deg / 2.0
            })
        {
            return RuleDecision {
                verdict: Verdict::Continuing,
                qualified: None,
                aim_deg: self.target,
            };
        }
        let involved = self.recent_clusters();
        let fits = arc_spread(involved.iter().copied()) <= self.cfg.fit_spread_deg;
        // Two people talking at once, heard in one window, in two clusters.
        let together = c
            .second
            .filter(|s| s.id != 0 && s.id != c.cluster.id)
            .map(|s| [c.cluster.middle_deg, s.middle_deg])
            .filter(|two| arc_spread(two.iter().copied()) <= self.cfg.fit_spread_deg);
        let (verdict, kind, aim) = if d.speech_activity && c.cluster.people >= 2 {
            (Verdict::Rule4, QualifiedKind::Group, c.cluster.middle_deg)
        } else if let Some(two) = together.filter(|_| d.speech_activity) {
            (
                Verdict::Rule4,
                QualifiedKind::Group,
                circular_mean(two).unwrap_or(d.room_azimuth_deg),
            )
        } else if lone || continuing || !fits {
            (Verdict::Rule1, QualifiedKind::Speaker, d.room_azimuth_deg)
        } else {
            (
                Verdict::Rule2,
                QualifiedKind::Neutral,
                circular_mean(involved).unwrap_or(d.room_azimuth_deg),
            )
        };
        let near = |a: f64| {
            self.target
                .is_some_and(|t| wrap_delta(a, t).abs() <= self.cfg.min_turn_deg)
        };
        // The robot already looks at this DOA's cluster (whose mean is near the target): its
        // members jitter within the cluster's radius, or are people sitting close together,
        // all in view from here.
        let same_cluster = self.target_cluster == Some(c.cluster.id) && near(c.cluster.mean_deg);
        // Two talking at once in one voice segment, the robot already looking at one of them:
        // turning to the other, then back as their levels cross, would be swinging. (A new
        // segment over the last talker's end is a new speaker, and turns.)
        let looks_at_second = continuing
            && (d.second.is_some_and(|s| near(s.room_azimuth_deg))
                || c.second
                    .is_some_and(|s| self.target_cluster == Some(s.id) && near(s.mean_deg)));
        if near(d.room_azimuth_deg) || near(aim) || same_cluster || looks_at_second {
            return RuleDecision {
                verdict: Verdict::Rule3,
                qualified: None,
                aim_deg: Some(aim),
            };
        }
        self.target = Some(aim);
        self.target_kind = Some(kind);
        self.target_cluster = Some(c.cluster.id);
        RuleDecision {
            verdict,
            qualified: Some(QualifiedDoa {
                t: d.t,
                kind,
                target_room_deg: aim,
                doa: d,
            }),
            aim_deg: Some(aim),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::ClusterInfo;

    /// A DOA at time t from azimuth az, in segment seg, with speech activity and cluster people.
    fn doa(t: f64, az: f64, seg: u64, speech: bool, people: usize, mean: f64) -> ClusteredDoa {
        person(t, az, seg, speech, people, mean, 1)
    }

    fn person(
        t: f64,
        az: f64,
        seg: u64,
        speech: bool,
        people: usize,
        mean: f64,
        cluster: u64,
    ) -> ClusteredDoa {
        ClusteredDoa {
            doa: DoaEstimate {
                t,
                window_start: t - 0.3,
                robot_azimuth_deg: az,
                room_azimuth_deg: az,
                heading_deg: 0.0,
                confidence: 0.8,
                segment_id: seg,
                segment_start: t - 0.3,
                speech_activity: speech,
                while_turning: false,
                second: None,
            },
            cluster: ClusterInfo {
                id: cluster,
                mean_deg: mean,
                members: people,
                people,
                middle_deg: mean,
            },
            second: None,
        }
    }

    /// A lone talker's DOA; the talker's cluster is numbered after their azimuth's tens.
    fn lone(t: f64, az: f64, seg: u64) -> ClusteredDoa {
        person(t, az, seg, false, 1, az, (az / 10.0).round() as u64)
    }

    /// Feeds DOAs in order; each expected entry is (verdict, Some(aim) if a turn qualifies).
    fn check(name: &str, doas: &[ClusteredDoa], expected: &[(Verdict, Option<f64>)]) {
        let mut g = RuleGate::new(RuleConfig::default());
        for (i, (d, &(verdict, aim))) in doas.iter().zip(expected).enumerate() {
            let r = g.handle_doa(d);
            assert_eq!(r.verdict, verdict, "{name}: doa {i}");
            match (r.qualified, aim) {
                (None, None) => {}
                (Some(q), Some(a)) => assert!(
                    wrap_delta(q.target_room_deg, a).abs() < 0.01,
                    "{name}: doa {i}: aim {} vs {a}",
                    q.target_room_deg
                ),
                (q, a) => panic!("{name}: doa {i}: qualified {q:?}, expected {a:?}"),
            }
        }
    }

    #[test]
    fn rule1_a_lone_speaker_after_silence_is_faced() {
        check(
            "first ever",
            &[lone(1.0, 90.0, 1)],
            &[(Verdict::Rule1, Some(90.0))],
        );
        check(
            "after a silence",
            &[lone(1.0, 90.0, 1), lone(5.0, 200.0, 2)],
            &[(Verdict::Rule1, Some(90.0)), (Verdict::Rule1, Some(200.0))],
        );
    }

    #[test]
    fn rule2_a_quick_exchange_looks_at_the_middle() {
        check(
            "two speakers 1 s apart",
            &[lone(1.0, 70.0, 1), lone(2.0, 110.0, 2)],
            &[(Verdict::Rule1, Some(70.0)), (Verdict::Rule2, Some(90.0))],
        );
        // Back and forth: the aim stays near the middle, so Rule 3 keeps the robot still.
        check(
            "back and forth",
            &[
                lone(1.0, 70.0, 1),
                lone(2.0, 110.0, 2),
                lone(3.0, 72.0, 7),
                lone(3.9, 108.0, 11),
            ],
            &[
                (Verdict::Rule1, Some(70.0)),
                (Verdict::Rule2, Some(90.0)),
                (Verdict::Rule3, None),
                (Verdict::Rule3, None),
            ],
        );
    }

    #[test]
    fn people_too_far_apart_to_frame_together_are_followed_in_turn() {
        // 95° apart: no middle shows either of them (docs/design.md section 4).
        check(
            "95° apart, 1 s between",
            &[lone(1.0, 40.0, 1), lone(2.0, 135.0, 2), lone(3.0, 41.0, 3)],
            &[
                (Verdict::Rule1, Some(40.0)),
                (Verdict::Rule1, Some(135.0)),
                (Verdict::Rule1, Some(41.0)),
            ],
        );
        let mut wide = RuleGate::new(RuleConfig {
            fit_spread_deg: 100.0,
            ..Default::default()
        });
        wide.handle_doa(&lone(1.0, 40.0, 1));
        let r = wide.handle_doa(&lone(2.0, 135.0, 2));
        assert_eq!(r.verdict, Verdict::Rule2, "a wider lens frames both");
    }

    #[test]
    fn rule3_small_changes_never_turn() {
        check(
            "same direction again",
            &[lone(1.0, 90.0, 1), lone(5.0, 93.0, 2), lone(9.0, 86.0, 3)],
            &[
                (Verdict::Rule1, Some(90.0)),
                (Verdict::Rule3, None),
                (Verdict::Rule3, None),
            ],
        );
    }

    #[test]
    fn rule3_holds_on_a_cluster_already_looked_at() {
        // Two people 16° apart in one cluster (mean 183°): the robot looks at the first, and the
        // second's DOAs, 10° from the target but from the same cluster, do not swing it.
        check(
            "close pair",
            &[
                person(1.0, 186.0, 1, false, 1, 185.0, 1),
                person(5.0, 175.0, 2, false, 2, 183.0, 1),
                person(9.0, 191.0, 3, false, 2, 183.0, 1),
            ],
            &[
                (Verdict::Rule1, Some(186.0)),
                (Verdict::Rule3, None),
                (Verdict::Rule3, None),
            ],
        );
    }

    #[test]
    fn rule3_wraps_at_zero() {
        check(
            "across 0°",
            &[lone(1.0, 358.0, 1), lone(5.0, 2.0, 2), lone(9.0, 10.0, 3)],
            &[
                (Verdict::Rule1, Some(358.0)),
                (Verdict::Rule3, None),
                (Verdict::Rule1, Some(10.0)),
            ],
        );
    }

    #[test]
    fn a_continuing_segment_never_triggers_rule2_against_itself() {
        check(
            "monologue drifting",
            &[lone(1.0, 90.0, 1), lone(2.0, 97.0, 1), lone(3.0, 104.0, 1)],
            &[
                (Verdict::Rule1, Some(90.0)),
                (Verdict::Rule1, Some(97.0)),
                (Verdict::Rule1, Some(104.0)),
            ],
        );
    }

    #[test]
    fn a_talker_carrying_on_does_not_pull_the_robot_out_of_an_exchange() {
        check(
            "exchange, then B goes on",
            &[
                lone(1.0, 70.0, 1),
                lone(2.0, 110.0, 2),
                lone(3.0, 111.0, 2),
                lone(4.0, 109.0, 2),
            ],
            &[
                (Verdict::Rule1, Some(70.0)),
                (Verdict::Rule2, Some(90.0)),
                (Verdict::Continuing, None),
                (Verdict::Continuing, None),
            ],
        );
    }

    /// An exchange of A (70°) and B (110°) that sets the middle (90°), B carrying on in its
    /// segment, then `next` in the same segment: `next_aim` is where it turns.
    fn exchange_then(name: &str, next: ClusteredDoa, next_aim: f64) {
        check(
            name,
            &[
                lone(1.0, 70.0, 1),
                lone(2.0, 110.0, 2),
                lone(3.0, 111.0, 2),
                next,
            ],
            &[
                (Verdict::Rule1, Some(70.0)),
                (Verdict::Rule2, Some(90.0)),
                (Verdict::Continuing, None),
                (Verdict::Rule1, Some(next_aim)),
            ],
        );
    }

    #[test]
    fn someone_beyond_the_middles_framing_in_the_same_segment_is_turned_to() {
        // The VAD heard C's reply as B's segment going on.
        exchange_then("exchange, then C far off", lone(4.0, 250.0, 2), 250.0);
    }

    #[test]
    fn a_segment_whose_doas_paused_longer_than_the_gap_starts_afresh() {
        // The loudspeaker held the segment open from 4 s to 8 s, its DOAs held back; then C,
        // inside the middle's framing but 15° off it, speaks in the same segment.
        exchange_then(
            "exchange, the loudspeaker, then C",
            lone(8.0, 105.0, 2),
            105.0,
        );
    }

    #[test]
    fn rule4_speech_from_a_group_aims_at_its_mean() {
        check(
            "group",
            &[
                lone(1.0, 80.0, 1),
                doa(6.0, 100.0, 2, true, 3, 92.0),
                doa(7.0, 84.0, 3, true, 3, 91.0),
            ],
            &[
                (Verdict::Rule1, Some(80.0)),
                (Verdict::Rule4, Some(92.0)),
                (Verdict::Rule3, None),
            ],
        );
        // Speech activity from a single person is Rule 1, not a group.
        check(
            "one person talking long",
            &[doa(1.0, 80.0, 1, true, 1, 80.0)],
            &[(Verdict::Rule1, Some(80.0))],
        );
    }

    /// `d` with a second talker heard at once, from their own one-person cluster.
    fn with_second(mut d: ClusteredDoa, az: f64, cluster: u64) -> ClusteredDoa {
        d.doa.second = Some(crate::messages::SecondDoa {
            robot_azimuth_deg: az,
            room_azimuth_deg: az,
            confidence: 0.3,
        });
        d.second = Some(ClusterInfo {
            id: cluster,
            mean_deg: az,
            members: 1,
            people: 1,
            middle_deg: az,
        });
        d
    }

    #[test]
    fn rule4_two_people_talking_at_once_are_framed_together_when_they_fit() {
        check(
            "two at once, 40° apart",
            &[with_second(
                person(1.0, 60.0, 1, true, 1, 60.0, 6),
                100.0,
                10,
            )],
            &[(Verdict::Rule4, Some(80.0))],
        );
        check(
            "two at once, too far apart to frame: the stronger is followed",
            &[with_second(
                person(1.0, 60.0, 1, true, 1, 60.0, 6),
                150.0,
                15,
            )],
            &[(Verdict::Rule1, Some(60.0))],
        );
        check(
            "two at once before the segment is speech activity",
            &[with_second(
                person(1.0, 60.0, 1, false, 1, 60.0, 6),
                100.0,
                10,
            )],
            &[(Verdict::Rule1, Some(60.0))],
        );
    }

    #[test]
    fn doas_heard_while_turning_or_unsure_never_qualify() {
        let mut turning = lone(1.0, 90.0, 1);
        turning.doa.while_turning = true;
        let mut g = RuleGate::new(RuleConfig {
            min_confidence: 0.5,
            ..Default::default()
        });
        assert_eq!(g.handle_doa(&turning).verdict, Verdict::WhileTurning);
        let mut unsure = lone(2.0, 90.0, 2);
        unsure.doa.confidence = 0.2;
        assert_eq!(g.handle_doa(&unsure).verdict, Verdict::LowConfidence);
        // Both were heard, though: a different talker right after them is an exchange.
        let r = g.handle_doa(&lone(2.5, 130.0, 3));
        assert_eq!(r.verdict, Verdict::Rule2);
        assert!(wrap_delta(r.aim_deg.unwrap(), 110.0).abs() < 0.01, "{r:?}");
    }

    #[test]
    fn a_reply_heard_while_the_robot_still_turns_toward_the_first_speaker_is_an_exchange() {
        let mut g = RuleGate::new(RuleConfig::default());
        assert_eq!(g.handle_doa(&lone(1.0, 70.0, 7)).verdict, Verdict::Rule1);
        let mut turning = lone(2.0, 71.0, 7);
        turning.doa.while_turning = true;
        assert_eq!(g.handle_doa(&turning).verdict, Verdict::WhileTurning);
        // 2.6 s after the first accepted DOA, but 0.6 s after the last one heard.
        let r = g.handle_doa(&lone(2.6, 110.0, 11));
        assert_eq!(r.verdict, Verdict::Rule2);
        assert!(wrap_delta(r.aim_deg.unwrap(), 90.0).abs() < 0.6, "{r:?}");
    }
}
