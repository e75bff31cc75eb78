//! Online clustering of DOAs in the room frame (Rascon et al. 2015, docs/design.md section 4).
//!
//! A new DOA joins the nearest cluster whose circular mean is within `radius_deg`, and the mean
//! is updated; otherwise it starts a cluster. Members older than `forget_s` fade out, and a
//! cluster with no members left is gone. The number of people in a cluster is the number of
//! groups its members form when split wherever two neighbouring azimuths are more than
//! `person_gap_deg` apart: one talker's DOAs scatter by a few degrees, neighbours at a table sit
//! 15° or more apart. DOAs heard while the robot turns are labelled but never members.

use crate::angles::{circular_mean, wrap_delta};
use crate::messages::{ClusterInfo, ClusteredDoa, DoaEstimate};

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClusterConfig {
    pub radius_deg: f64,
    pub forget_s: f64,
    pub person_gap_deg: f64,
}

impl Default for ClusterConfig {
    fn default() -> Self {
        ClusterConfig {
            radius_deg: 20.0,
            forget_s: 30.0,
            person_gap_deg: 8.0,
        }
    }
}

#[derive(Clone, Debug)]
struct Cluster {
    id: u64,
    mean_deg: f64,
    /// (capture time, room azimuth).
    members: Vec<(f64, f64)>,
}

impl Cluster {
    fn info(&self, gap_deg: f64) -> ClusterInfo {
        let people = self.people(gap_deg);
        ClusterInfo {
            id: self.id,
            mean_deg: self.mean_deg,
            members: self.members.len(),
            people: people.len(),
            middle_deg: circular_mean(people).unwrap_or(self.mean_deg),
        }
    }

    /// Each talker's mean azimuth.
    fn people(&self, gap_deg: f64) -> Vec<f64> {
        // Members lie within ±radius of the mean, so their signed offsets sort without wrapping.
        let mut az: Vec<f64> = self
            .members
            .iter()
            .map(|&(_, a)| wrap_delta(a, self.mean_deg))
            .collect();
        az.sort_by(f64::total_cmp);
        az.chunk_by(|a, b| b - a <= gap_deg)
            .map(|person| self.mean_deg + person.iter().sum::<f64>() / person.len() as f64)
            .collect()
    }
}

pub struct Clusterer {
    cfg: ClusterConfig,
    clusters: Vec<Cluster>,
    next_id: u64,
}

impl Clusterer {
    pub fn new(cfg: ClusterConfig) -> Self {
        Clusterer {
            cfg,
            clusters: Vec::new(),
            next_id: 1,
        }
    }

    /// Assigns a DOA to a cluster and says which, with the cluster after the update.
    pub fn add(&mut self, d: &DoaEstimate) -> ClusterInfo {
        let now = d.t;
        for c in &mut self.clusters {
            c.members.retain(|&(t, _)| now - t <= self.cfg.forget_s);
            if let Some(m) = circular_mean(c.members.iter().map(|&(_, a)| a)) {
                c.mean_deg = m;
            }
        }
        self.clusters.retain(|c| !c.members.is_empty());
        let az = d.room_azimuth_deg;
        if d.while_turning {
            // Heard while turning: its bearing is smeared by the turn (more so the more its
            // estimate leans on a few onset frames), so it says which cluster it is near but
            // moves no mean and starts none.
            return self.near(az);
        }
        let cluster = match self.nearest(az) {
            Some(i) => &mut self.clusters[i],
            None => {
                self.clusters.push(Cluster {
                    id: self.next_id,
                    mean_deg: az,
                    members: Vec::new(),
                });
                self.next_id += 1;
                self.clusters.last_mut().expect("just pushed")
            }
        };
        cluster.members.push((now, az));
        cluster.mean_deg = circular_mean(cluster.members.iter().map(|&(_, a)| a)).unwrap_or(az);
        // A moved mean may leave old members outside the radius: they leave the cluster.
        let (mean, radius) = (cluster.mean_deg, self.cfg.radius_deg);
        cluster
            .members
            .retain(|&(_, a)| wrap_delta(a, mean).abs() <= radius);
        cluster.info(self.cfg.person_gap_deg)
    }

    /// Index of the cluster within the radius of `az` nearest to it.
    fn nearest(&self, az: f64) -> Option<usize> {
        self.clusters
            .iter()
            .enumerate()
            .map(|(i, c)| (wrap_delta(az, c.mean_deg).abs(), i))
            .filter(|(dist, _)| *dist <= self.cfg.radius_deg)
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, i)| i)
    }

    /// The cluster within the radius of `az` nearest to it, as it is; id 0 when none is.
    fn near(&self, az: f64) -> ClusterInfo {
        self.nearest(az).map_or(
            ClusterInfo {
                id: 0,
                mean_deg: az,
                members: 0,
                people: 0,
                middle_deg: az,
            },
            |i| self.clusters[i].info(self.cfg.person_gap_deg),
        )
    }

    /// Clusters an estimate's strongest source and says which cluster its second, when two
    /// talked at once, is near. The second moves no mean and starts none: a weaker peak is
    /// more often a reflection than the strongest is, and as members they split and merged
    /// people (development meetings: UEI 8.98 with them as members, 9.10 so, 9.03 with no second
    /// source at all).
    pub fn cluster(&mut self, d: &DoaEstimate) -> ClusteredDoa {
        let cluster = self.add(d);
        ClusteredDoa {
            doa: *d,
            cluster,
            second: d.second.map(|s| self.near(s.room_azimuth_deg)),
        }
    }

    pub fn len(&self) -> usize {
        self.clusters.len()
    }

    pub fn is_empty(&self) -> bool {
        self.clusters.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub fn doa(t: f64, az: f64) -> DoaEstimate {
        DoaEstimate {
            t,
            window_start: t - 0.3,
            robot_azimuth_deg: az,
            room_azimuth_deg: az,
            heading_deg: 0.0,
            confidence: 0.9,
            segment_id: t as u64,
            segment_start: t - 0.3,
            speech_activity: false,
            while_turning: false,
            second: None,
        }
    }

    fn check(doas: &[(f64, f64)], expected: &[(u64, f64, usize, usize)]) {
        let mut c = Clusterer::new(ClusterConfig::default());
        for (i, (&(t, az), &(id, mean, members, people))) in doas.iter().zip(expected).enumerate() {
            let info = c.add(&doa(t, az));
            assert_eq!(
                (info.id, info.members, info.people),
                (id, members, people),
                "doa {i} ({az}°)"
            );
            assert!(
                wrap_delta(info.mean_deg, mean).abs() < 0.01,
                "doa {i}: mean {} vs {mean}",
                info.mean_deg
            );
        }
    }

    #[test]
    fn nearby_doas_share_a_cluster_and_far_ones_start_their_own() {
        check(
            &[(0.0, 30.0), (1.0, 34.0), (2.0, 120.0), (3.0, 26.0)],
            &[
                (1, 30.0, 1, 1),
                (1, 32.0, 2, 1),
                (2, 120.0, 1, 1),
                (1, 30.0, 3, 1),
            ],
        );
    }

    #[test]
    fn clusters_wrap_across_zero() {
        check(
            &[(0.0, 358.0), (1.0, 2.0), (2.0, 14.0)],
            &[(1, 358.0, 1, 1), (1, 0.0, 2, 1), (1, 4.658, 3, 2)],
        );
    }

    #[test]
    fn two_people_side_by_side_are_one_cluster_of_two() {
        check(
            &[(0.0, 80.0), (1.0, 81.0), (2.0, 96.0), (3.0, 95.0)],
            &[
                (1, 80.0, 1, 1),
                (1, 80.5, 2, 1),
                (1, 85.653, 3, 2),
                (1, 88.0, 4, 2),
            ],
        );
    }

    #[test]
    fn a_clusters_middle_weighs_each_talker_once_however_much_they_spoke() {
        let mut c = Clusterer::new(ClusterConfig::default());
        for (t, az) in [(0.0, 109.0), (1.0, 111.0), (2.0, 110.0), (3.0, 110.0)] {
            c.add(&doa(t, az));
        }
        let info = c.add(&doa(4.0, 129.0));
        assert_eq!((info.members, info.people), (5, 2));
        // The members' mean leans toward the one who spoke four times (about 113.8°).
        assert!(wrap_delta(info.mean_deg, 113.8).abs() < 0.1, "{info:?}");
        assert!(wrap_delta(info.middle_deg, 119.5).abs() < 0.01, "{info:?}");
    }

    #[test]
    fn a_second_talker_heard_at_once_is_placed_in_their_cluster_but_moves_none() {
        let mut c = Clusterer::new(ClusterConfig::default());
        let both = |t: f64, second: f64| DoaEstimate {
            second: Some(crate::messages::SecondDoa {
                robot_azimuth_deg: second,
                room_azimuth_deg: second,
                confidence: 0.3,
            }),
            ..doa(t, 30.0)
        };
        let first = c.cluster(&both(0.0, 120.0));
        assert_eq!((first.cluster.id, first.cluster.members), (1, 1));
        assert_eq!(first.second.map(|s| s.id), Some(0), "near no cluster yet");
        assert_eq!(c.len(), 1, "the second started none");
        c.cluster(&doa(1.0, 118.0));
        let later = c.cluster(&both(2.0, 125.0));
        let second = later.second.expect("a second source");
        assert_eq!((second.id, second.members), (2, 1));
        assert!(
            wrap_delta(second.mean_deg, 118.0).abs() < 1e-9,
            "{second:?}"
        );
    }

    #[test]
    fn doas_heard_while_turning_are_labelled_but_move_nothing() {
        let mut c = Clusterer::new(ClusterConfig::default());
        c.add(&doa(0.0, 250.0));
        let turning = |t, az| DoaEstimate {
            while_turning: true,
            ..doa(t, az)
        };
        let near = c.add(&turning(1.0, 236.0));
        assert_eq!((near.id, near.members, near.mean_deg), (1, 1, 250.0));
        let far = c.add(&turning(2.0, 100.0));
        assert_eq!((far.id, far.members, c.len()), (0, 0, 1));
        // The next steady DOA finds the cluster as it was.
        let next = c.add(&doa(3.0, 266.0));
        assert_eq!((next.id, next.members, next.mean_deg), (1, 2, 258.0));
    }

    #[test]
    fn people_who_stopped_speaking_fade_out() {
        let mut c = Clusterer::new(ClusterConfig::default());
        c.add(&doa(0.0, 40.0));
        c.add(&doa(1.0, 200.0));
        assert_eq!(c.len(), 2);
        let info = c.add(&doa(31.5, 200.0));
        assert_eq!(c.len(), 1);
        assert_eq!(info.members, 1);
    }
}
