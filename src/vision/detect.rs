//! Face detection with OpenCV: YuNet through the DNN module (decoded by `yunet`), or the
//! paper's Haar cascade as the baseline. Also the conversions between our [`Frame`]s and
//! OpenCV's matrices, and image loading.

use super::track::{FaceTracker, bearing_deg};
use super::yunet::{self, Detection, StrideOutputs};
use crate::messages::{Face, Frame};
use opencv::core::{self, Mat, Rect, Scalar, Size, Vector};
use opencv::prelude::*;
use opencv::{dnn, imgcodecs, imgproc, objdetect};
use std::path::Path;
use std::sync::Arc;

fn cv(what: &str) -> impl FnOnce(opencv::Error) -> String + '_ {
    move |e| format!("{what}: {}", e.message)
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FaceModel {
    Yunet,
    Haar,
}

/// A detector and a tracker together: the faces of each frame with stable ids and bearings,
/// as the FaceDetector actor publishes them and `avatar faces` reports them.
pub struct TrackedFaces {
    detector: FaceDetector,
    tracker: FaceTracker,
    hfov_deg: f64,
}

impl TrackedFaces {
    pub fn new(detector: FaceDetector, hfov_deg: f64) -> Self {
        TrackedFaces {
            detector,
            tracker: FaceTracker::new(0.3, 3),
            hfov_deg,
        }
    }

    pub fn faces(&mut self, frame: &Frame) -> Result<Vec<Face>, String> {
        let dets = self.detector.detect(&to_mat(frame)?)?;
        let ids = self.tracker.update(
            &dets
                .iter()
                .map(|d| (d.x, d.y, d.w, d.h))
                .collect::<Vec<_>>(),
        );
        let landmarks = self.detector.has_landmarks();
        Ok(dets
            .iter()
            .zip(ids)
            .map(|(d, id)| Face {
                id,
                x: d.x,
                y: d.y,
                w: d.w,
                h: d.h,
                landmarks: landmarks.then_some(d.landmarks),
                score: d.score,
                bearing_deg: bearing_deg(
                    (d.x + d.w / 2.0) as f64,
                    frame.width as f64,
                    self.hfov_deg,
                ),
            })
            .collect())
    }
}

/// Our frame as an OpenCV BGR matrix (a copy: OpenCV may keep it after we return).
pub fn to_mat(f: &Frame) -> Result<Mat, String> {
    let flat =
        Mat::new_rows_cols_with_data(f.height as i32, (f.width * 3) as i32, f.bgr.as_slice())
            .map_err(cv("frame"))?;
    let bgr = flat.reshape(3, f.height as i32).map_err(cv("frame"))?;
    bgr.try_clone().map_err(cv("frame"))
}

/// An OpenCV BGR matrix as our frame, stamped `t`.
pub fn from_mat(m: &Mat, t: f64) -> Result<Frame, String> {
    let m = if m.is_continuous() {
        m.clone()
    } else {
        m.try_clone().map_err(cv("frame"))?
    };
    let bytes = m.data_bytes().map_err(cv("frame"))?.to_vec();
    Ok(Frame {
        t,
        width: m.cols() as u32,
        height: m.rows() as u32,
        bgr: Arc::new(bytes),
    })
}

/// Reads an image file as a frame.
pub fn read_image(path: &Path, t: f64) -> Result<Frame, String> {
    let m = imgcodecs::imread(path.to_string_lossy().as_ref(), imgcodecs::IMREAD_COLOR)
        .map_err(cv("imread"))?;
    if m.empty() {
        return Err(format!("{}: not a readable image", path.display()));
    }
    from_mat(&m, t)
}

pub fn write_image(path: &Path, f: &Frame) -> Result<(), String> {
    let m = to_mat(f)?;
    match imgcodecs::imwrite(path.to_string_lossy().as_ref(), &m, &Vector::new()) {
        Ok(true) => Ok(()),
        Ok(false) => Err(format!("{}: could not write the image", path.display())),
        Err(e) => Err(format!("{}: {}", path.display(), e.message)),
    }
}

/// A detector of either kind; one OpenCV thread, as the 2-core budget assumes.
pub enum FaceDetector {
    Yunet {
        net: dnn::Net,
        names: Vector<String>,
        score_threshold: f32,
        nms_threshold: f32,
        /// The image is shrunk by this before the network sees it (speed; faces at meeting
        /// distances stay well above YuNet's smallest size).
        scale: f32,
    },
    Haar(objdetect::CascadeClassifier),
}

impl FaceDetector {
    pub fn open(
        model: FaceModel,
        path: &Path,
        score_threshold: f32,
        scale: f32,
    ) -> Result<Self, String> {
        let _ = core::set_num_threads(1);
        let p = path.to_string_lossy().into_owned();
        if !path.is_file() {
            return Err(format!(
                "model file {p} is missing (run scripts/fetch-fixtures.sh)"
            ));
        }
        match model {
            FaceModel::Yunet => {
                let mut net = dnn::read_net_from_onnx(&p)
                    .map_err(|e| format!("YuNet model {p}: {}", e.message))?;
                net.set_preferable_backend(dnn::DNN_BACKEND_OPENCV)
                    .map_err(cv("dnn backend"))?;
                net.set_preferable_target(dnn::DNN_TARGET_CPU)
                    .map_err(cv("dnn target"))?;
                let mut names = Vector::new();
                for kind in ["cls", "obj", "bbox", "kps"] {
                    for s in yunet::STRIDES {
                        names.push(format!("{kind}_{s}").as_str());
                    }
                }
                Ok(FaceDetector::Yunet {
                    net,
                    names,
                    score_threshold,
                    nms_threshold: 0.3,
                    scale: scale.clamp(0.1, 1.0),
                })
            }
            FaceModel::Haar => {
                let c = objdetect::CascadeClassifier::new(&p)
                    .map_err(|e| format!("Haar cascade {p}: {}", e.message))?;
                if c.empty().unwrap_or(true) {
                    return Err(format!("Haar cascade {p}: not a cascade file"));
                }
                Ok(FaceDetector::Haar(c))
            }
        }
    }

    /// Faces in a BGR image, in its pixels.
    pub fn detect(&mut self, bgr: &Mat) -> Result<Vec<Detection>, String> {
        match self {
            FaceDetector::Yunet {
                net,
                names,
                score_threshold,
                nms_threshold,
                scale,
            } => {
                let shrunk;
                let input = if *scale < 1.0 {
                    let mut small = Mat::default();
                    let size = Size::new(
                        (bgr.cols() as f32 * *scale).round() as i32,
                        (bgr.rows() as f32 * *scale).round() as i32,
                    );
                    imgproc::resize(bgr, &mut small, size, 0.0, 0.0, imgproc::INTER_AREA)
                        .map_err(cv("resize"))?;
                    shrunk = small;
                    &shrunk
                } else {
                    bgr
                };
                // Sides must be multiples of 32: pad right and bottom.
                let (w, h) = (input.cols(), input.rows());
                let (pw, ph) = ((w + 31) / 32 * 32, (h + 31) / 32 * 32);
                let mut padded = Mat::default();
                core::copy_make_border(
                    input,
                    &mut padded,
                    0,
                    ph - h,
                    0,
                    pw - w,
                    core::BORDER_CONSTANT,
                    Scalar::all(0.0),
                )
                .map_err(cv("pad"))?;
                let blob = dnn::blob_from_image(
                    &padded,
                    1.0,
                    Size::new(pw, ph),
                    Scalar::all(0.0),
                    false,
                    false,
                    core::CV_32F,
                )
                .map_err(cv("blob"))?;
                net.set_input(&blob, "", 1.0, Scalar::default())
                    .map_err(cv("dnn input"))?;
                let mut outs: Vector<Mat> = Vector::new();
                net.forward(&mut outs, names).map_err(cv("dnn forward"))?;
                let mats = outs.to_vec();
                if mats.len() != 12 {
                    return Err(format!(
                        "YuNet gave {} outputs, expected 12 (is this the 2023mar model?)",
                        mats.len()
                    ));
                }
                let owned: Vec<&[f32]> = mats
                    .iter()
                    .map(|m| m.data_typed::<f32>().unwrap_or(&[]))
                    .collect();
                let strides: Vec<StrideOutputs<'_>> = yunet::STRIDES
                    .iter()
                    .enumerate()
                    .map(|(i, &s)| StrideOutputs {
                        stride: s,
                        cls: owned[i],
                        obj: owned[3 + i],
                        bbox: owned[6 + i],
                        kps: owned[9 + i],
                    })
                    .collect();
                let dets = yunet::decode(&strides, pw as usize, *score_threshold);
                let back = 1.0 / *scale;
                Ok(yunet::nms(dets, *nms_threshold)
                    .into_iter()
                    .filter(|d| d.x < w as f32 && d.y < h as f32)
                    .map(|d| Detection {
                        x: d.x * back,
                        y: d.y * back,
                        w: d.w * back,
                        h: d.h * back,
                        landmarks: d.landmarks.map(|(x, y)| (x * back, y * back)),
                        score: d.score,
                    })
                    .collect())
            }
            FaceDetector::Haar(cascade) => {
                let mut gray = Mat::default();
                imgproc::cvt_color(bgr, &mut gray, imgproc::COLOR_BGR2GRAY, 0)
                    .map_err(cv("gray"))?;
                let mut eq = Mat::default();
                imgproc::equalize_hist(&gray, &mut eq).map_err(cv("equalize"))?;
                let mut rects: Vector<Rect> = Vector::new();
                cascade
                    .detect_multi_scale(
                        &eq,
                        &mut rects,
                        1.1,
                        4,
                        0,
                        Size::new(24, 24),
                        Size::new(0, 0),
                    )
                    .map_err(cv("haar"))?;
                Ok(rects
                    .iter()
                    .map(|r| Detection {
                        x: r.x as f32,
                        y: r.y as f32,
                        w: r.width as f32,
                        h: r.height as f32,
                        landmarks: [(0.0, 0.0); 5],
                        score: 1.0,
                    })
                    .collect())
            }
        }
    }

    pub fn has_landmarks(&self) -> bool {
        matches!(self, FaceDetector::Yunet { .. })
    }
}

/// The grayscale pixels of a frame, row-major.
pub fn gray_pixels(f: &Frame) -> Vec<u8> {
    // Pixels as arrays: the compiler then knows their length and unrolls the loop, which
    // `chunks_exact(3)` left stepping by a stride read at run time (2.8 % of a simulated
    // meeting's CPU, 0.3 % so).
    let (pixels, _) = f.bgr.as_chunks::<3>();
    pixels
        .iter()
        .map(|p| ((p[0] as u32 * 29 + p[1] as u32 * 150 + p[2] as u32 * 77) >> 8) as u8)
        .collect()
}
