//! Decoding YuNet's raw outputs into faces: pure arithmetic over the network's tensors.
//!
//! OpenCV 4.6's `FaceDetectorYN` cannot load the 2023mar model, so the 12 outputs (`cls`,
//! `obj`, `bbox`, `kps` at strides 8, 16 and 32) are decoded here, as docs/design.md section 6 says:
//! for every cell of each stride's grid, score = sqrt(cls · obj); the box is centred at
//! (column + dx, row + dy) · stride with size exp(dw, dh) · stride; the five landmarks are
//! (column + kx, row + ky) · stride. Then non-maximum suppression.

/// A detection in input-image pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Detection {
    pub x: f32,
    pub y: f32,
    pub w: f32,
    pub h: f32,
    pub landmarks: [(f32, f32); 5],
    pub score: f32,
}

pub const STRIDES: [usize; 3] = [8, 16, 32];

/// One stride's outputs, row-major over its grid: cls and obj (1 per cell), bbox (4), kps (10).
pub struct StrideOutputs<'a> {
    pub stride: usize,
    pub cls: &'a [f32],
    pub obj: &'a [f32],
    pub bbox: &'a [f32],
    pub kps: &'a [f32],
}

/// Decodes every cell scoring at least `score_threshold`, for an input of `width` × `height`
/// (multiples of 32).
pub fn decode(outputs: &[StrideOutputs<'_>], width: usize, score_threshold: f32) -> Vec<Detection> {
    let mut out = Vec::new();
    for o in outputs {
        let cols = width / o.stride;
        let cells = o
            .cls
            .len()
            .min(o.obj.len())
            .min(o.bbox.len() / 4)
            .min(o.kps.len() / 10);
        let s = o.stride as f32;
        for i in 0..cells {
            let score = (o.cls[i].clamp(0.0, 1.0) * o.obj[i].clamp(0.0, 1.0)).sqrt();
            if score < score_threshold {
                continue;
            }
            let (r, c) = ((i / cols) as f32, (i % cols) as f32);
            let b = &o.bbox[i * 4..i * 4 + 4];
            let (cx, cy) = ((c + b[0]) * s, (r + b[1]) * s);
            let (w, h) = (b[2].exp() * s, b[3].exp() * s);
            let k = &o.kps[i * 10..i * 10 + 10];
            let mut landmarks = [(0.0, 0.0); 5];
            for (n, l) in landmarks.iter_mut().enumerate() {
                *l = ((c + k[2 * n]) * s, (r + k[2 * n + 1]) * s);
            }
            out.push(Detection {
                x: cx - w / 2.0,
                y: cy - h / 2.0,
                w,
                h,
                landmarks,
                score,
            });
        }
    }
    out
}

/// Intersection over union of two boxes.
pub fn iou(a: (f32, f32, f32, f32), b: (f32, f32, f32, f32)) -> f32 {
    let (ax2, ay2, bx2, by2) = (a.0 + a.2, a.1 + a.3, b.0 + b.2, b.1 + b.3);
    let iw = (ax2.min(bx2) - a.0.max(b.0)).max(0.0);
    let ih = (ay2.min(by2) - a.1.max(b.1)).max(0.0);
    let inter = iw * ih;
    let union = a.2 * a.3 + b.2 * b.3 - inter;
    if union <= 0.0 { 0.0 } else { inter / union }
}

/// Greedy non-maximum suppression: strongest first, dropping boxes overlapping a kept one by
/// more than `iou_threshold`.
pub fn nms(mut dets: Vec<Detection>, iou_threshold: f32) -> Vec<Detection> {
    dets.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut kept: Vec<Detection> = Vec::new();
    for d in dets {
        if kept
            .iter()
            .all(|k| iou((k.x, k.y, k.w, k.h), (d.x, d.y, d.w, d.h)) <= iou_threshold)
        {
            kept.push(d);
        }
    }
    kept
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cell_decodes_to_the_box_and_landmarks_its_offsets_say() {
        // A 64 × 64 input: stride 32 has a 2 × 2 grid. Cell (row 1, col 0) holds a face.
        let (cls, obj) = (vec![0.0, 0.0, 0.81, 0.0], vec![0.0, 0.0, 1.0, 0.0]);
        let mut bbox = vec![0.0; 16];
        bbox[8..12].copy_from_slice(&[0.5, 0.25, 0.0, (2.0f32).ln()]);
        let mut kps = vec![0.0; 40];
        kps[20..30].copy_from_slice(&[0.1, 0.1, 0.9, 0.1, 0.5, 0.5, 0.2, 0.8, 0.8, 0.8]);
        let outs = [StrideOutputs {
            stride: 32,
            cls: &cls,
            obj: &obj,
            bbox: &bbox,
            kps: &kps,
        }];
        let d = decode(&outs, 64, 0.5);
        assert_eq!(d.len(), 1);
        let d = d[0];
        assert!((d.score - 0.9).abs() < 1e-6);
        // Center (0 + 0.5, 1 + 0.25) · 32 = (16, 40); size (1, 2) · 32.
        assert_eq!((d.x, d.y, d.w, d.h), (16.0 - 16.0, 40.0 - 32.0, 32.0, 64.0));
        assert_eq!(d.landmarks[0], (0.1 * 32.0, 1.1 * 32.0));
        assert_eq!(d.landmarks[4], (0.8 * 32.0, 1.8 * 32.0));
    }

    #[test]
    fn nms_keeps_the_strongest_of_overlapping_boxes() {
        let d = |x: f32, score: f32| Detection {
            x,
            y: 0.0,
            w: 10.0,
            h: 10.0,
            landmarks: [(0.0, 0.0); 5],
            score,
        };
        let kept = nms(vec![d(0.0, 0.8), d(1.0, 0.9), d(50.0, 0.7)], 0.3);
        assert_eq!(
            kept.iter().map(|k| k.x).collect::<Vec<_>>(),
            vec![1.0, 50.0]
        );
        assert!((iou((0.0, 0.0, 10.0, 10.0), (5.0, 0.0, 10.0, 10.0)) - 1.0 / 3.0).abs() < 1e-6);
    }
}
