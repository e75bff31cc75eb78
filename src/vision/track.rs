//! Stable face ids across frames, and the bearing of a pixel column. Pure.
//!
//! [`FaceTracker`] matches each frame's detections to the tracks of the last frames by box
//! overlap (greedy, best overlap first), keeps a track through `max_missed` frames without a
//! match, and gives new faces new ids.

use super::yunet::iou;

/// Bearing of pixel column `x` in an image `width` wide with horizontal field of view `hfov`:
/// atan((W/2 − x) / f), f = (W/2) / tan(HFOV/2); positive = left of center (docs/design.md section 2).
pub fn bearing_deg(x: f64, width: f64, hfov_deg: f64) -> f64 {
    let f = (width / 2.0) / (hfov_deg.to_radians() / 2.0).tan();
    ((width / 2.0 - x) / f).atan().to_degrees()
}

/// The pixel column at `bearing_deg` (the inverse of [`bearing_deg`]).
pub fn column_at(bearing_deg: f64, width: f64, hfov_deg: f64) -> f64 {
    let f = (width / 2.0) / (hfov_deg.to_radians() / 2.0).tan();
    width / 2.0 - f * bearing_deg.to_radians().tan()
}

#[derive(Clone, Debug)]
struct Track {
    id: u64,
    boxed: (f32, f32, f32, f32),
    missed: usize,
}

pub struct FaceTracker {
    tracks: Vec<Track>,
    next_id: u64,
    min_iou: f32,
    max_missed: usize,
}

impl FaceTracker {
    pub fn new(min_iou: f32, max_missed: usize) -> Self {
        FaceTracker {
            tracks: Vec::new(),
            next_id: 1,
            min_iou,
            max_missed,
        }
    }

    /// Ids for this frame's boxes `(x, y, w, h)`, in their order.
    pub fn update(&mut self, boxes: &[(f32, f32, f32, f32)]) -> Vec<u64> {
        let mut pairs: Vec<(f32, usize, usize)> = Vec::new();
        for (ti, t) in self.tracks.iter().enumerate() {
            for (bi, b) in boxes.iter().enumerate() {
                let o = iou(t.boxed, *b);
                if o >= self.min_iou {
                    pairs.push((o, ti, bi));
                }
            }
        }
        pairs.sort_by(|a, b| b.0.total_cmp(&a.0));
        let mut ids = vec![0u64; boxes.len()];
        let mut track_used = vec![false; self.tracks.len()];
        for (_, ti, bi) in pairs {
            if track_used[ti] || ids[bi] != 0 {
                continue;
            }
            track_used[ti] = true;
            ids[bi] = self.tracks[ti].id;
            self.tracks[ti].boxed = boxes[bi];
            self.tracks[ti].missed = 0;
        }
        for (t, used) in self.tracks.iter_mut().zip(&track_used) {
            if !used {
                t.missed += 1;
            }
        }
        let max_missed = self.max_missed;
        self.tracks.retain(|t| t.missed <= max_missed);
        for (bi, id) in ids.iter_mut().enumerate() {
            if *id == 0 {
                *id = self.next_id;
                self.next_id += 1;
                self.tracks.push(Track {
                    id: *id,
                    boxed: boxes[bi],
                    missed: 0,
                });
            }
        }
        ids
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bearing_follows_the_pinhole_model() {
        assert!(bearing_deg(320.0, 640.0, 60.0).abs() < 1e-12);
        // The image edge is half the field of view away.
        assert!((bearing_deg(0.0, 640.0, 60.0) - 30.0).abs() < 1e-9);
        assert!((bearing_deg(640.0, 640.0, 60.0) + 30.0).abs() < 1e-9);
        for b in [-25.0, -3.0, 0.5, 17.0] {
            assert!((bearing_deg(column_at(b, 640.0, 60.0), 640.0, 60.0) - b).abs() < 1e-9);
        }
    }

    #[test]
    fn moving_faces_keep_their_ids_and_new_ones_get_new_ids() {
        let mut t = FaceTracker::new(0.3, 2);
        let a = t.update(&[(100.0, 100.0, 50.0, 50.0), (300.0, 100.0, 50.0, 50.0)]);
        assert_eq!(a, vec![1, 2]);
        // Both move a little, listed in the other order, and a third appears.
        let b = t.update(&[
            (305.0, 102.0, 50.0, 50.0),
            (500.0, 90.0, 40.0, 40.0),
            (104.0, 98.0, 50.0, 50.0),
        ]);
        assert_eq!(b, vec![2, 3, 1]);
    }

    #[test]
    fn a_face_missed_for_a_frame_or_two_keeps_its_id() {
        let mut t = FaceTracker::new(0.3, 2);
        t.update(&[(100.0, 100.0, 50.0, 50.0)]);
        t.update(&[]);
        t.update(&[]);
        assert_eq!(t.update(&[(102.0, 100.0, 50.0, 50.0)]), vec![1]);
        t.update(&[]);
        t.update(&[]);
        t.update(&[]);
        assert_eq!(t.update(&[(102.0, 100.0, 50.0, 50.0)]), vec![2]);
    }
}
