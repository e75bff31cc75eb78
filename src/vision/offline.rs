//! `avatar faces`: faces, their bearings, tracks and lip activity on an image, a video or a
//! folder of images, with the same detector, tracker and lip core as the pipeline.

use super::detect::{self, FaceDetector, FaceModel, TrackedFaces};
use super::lips::{Gray, LipConfig, LipCore, LipVerdict};
use crate::messages::{Face, Frame};
use opencv::prelude::*;
use opencv::videoio;
use std::path::{Path, PathBuf};

#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct FaceReport {
    pub x: f32,
    pub y: f32,
    pub w: f32,
    pub h: f32,
    pub score: f32,
    pub bearing_deg: f64,
    pub id: u64,
    /// `None`: cannot tell (a single image, or a face not yet seen long enough).
    pub speaking: Option<bool>,
    pub speaking_score: Option<f64>,
}

#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct FrameReport {
    pub frame: usize,
    pub t: f64,
    pub faces: Vec<FaceReport>,
}

const IMAGE_EXTENSIONS: [&str; 6] = ["png", "jpg", "jpeg", "bmp", "tif", "tiff"];

fn is_image(p: &Path) -> bool {
    p.extension()
        .is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.to_string_lossy().to_lowercase().as_str()))
}

/// The frames of `path`: one image, the images of a folder (sorted, 1 s apart), or a video.
pub fn frames(path: &Path) -> Result<Box<dyn Iterator<Item = Result<Frame, String>>>, String> {
    if path.is_dir() {
        let mut files: Vec<PathBuf> = std::fs::read_dir(path)
            .map_err(|e| format!("{}: {e}", path.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| is_image(p))
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(format!("{}: no images in the folder", path.display()));
        }
        return Ok(Box::new(
            files
                .into_iter()
                .enumerate()
                .map(|(i, f)| detect::read_image(&f, i as f64)),
        ));
    }
    if !path.is_file() {
        return Err(format!("{}: no such file or folder", path.display()));
    }
    if is_image(path) {
        return Ok(Box::new(std::iter::once(detect::read_image(path, 0.0))));
    }
    let mut cap =
        videoio::VideoCapture::from_file(path.to_string_lossy().as_ref(), videoio::CAP_ANY)
            .map_err(|e| format!("{}: {}", path.display(), e.message))?;
    if !cap.is_opened().unwrap_or(false) {
        return Err(format!("{}: not a readable image or video", path.display()));
    }
    let fps = cap.get(videoio::CAP_PROP_FPS).unwrap_or(0.0);
    let fps = if fps > 0.0 { fps } else { 25.0 };
    let mut i = 0usize;
    Ok(Box::new(std::iter::from_fn(move || {
        let mut m = opencv::core::Mat::default();
        match cap.read(&mut m) {
            Ok(true) if !m.empty() => {
                let f = detect::from_mat(&m, i as f64 / fps);
                i += 1;
                Some(f)
            }
            Ok(_) => None,
            Err(e) => Some(Err(e.message)),
        }
    })))
}

pub struct Options {
    pub model: FaceModel,
    pub model_path: PathBuf,
    pub hfov_deg: f64,
    pub score_threshold: f32,
    /// The frame is shrunk by this before detection (the pipeline's default: 0.5).
    pub input_scale: f32,
    pub annotate: Option<PathBuf>,
}

/// The tracked detector and the lip core chained as in the pipeline, one frame at a time.
pub struct FaceJudge {
    faces: TrackedFaces,
    /// Public so that a caller with voice activity can feed it (`LipCore::on_voice`).
    pub lips: LipCore,
}

/// One face of a frame and its lip verdict.
pub struct JudgedFace {
    pub face: Face,
    pub verdict: Option<LipVerdict>,
}

impl FaceJudge {
    pub fn new(detector: FaceDetector, hfov_deg: f64, lips: LipConfig) -> Self {
        FaceJudge {
            faces: TrackedFaces::new(detector, hfov_deg),
            lips: LipCore::new(lips),
        }
    }

    pub fn frame(&mut self, frame: &Frame) -> Result<Vec<JudgedFace>, String> {
        let faces = self.faces.faces(frame)?;
        let gray = detect::gray_pixels(frame);
        let verdicts = self.lips.on_frame(
            frame.t,
            &Gray {
                width: frame.width as usize,
                height: frame.height as usize,
                pixels: &gray,
            },
            &faces,
        );
        Ok(faces
            .into_iter()
            .map(|face| JudgedFace {
                verdict: verdicts.iter().find(|v| v.id == face.id).copied(),
                face,
            })
            .collect())
    }
}

/// Runs detection, tracking and (for videos and folders) motion-only lip activity.
pub fn analyse(
    path: &Path,
    opts: &Options,
    mut each: impl FnMut(&FrameReport),
) -> Result<usize, String> {
    let detector = FaceDetector::open(
        opts.model,
        &opts.model_path,
        opts.score_threshold,
        opts.input_scale,
    )?;
    let mut judge = FaceJudge::new(detector, opts.hfov_deg, LipConfig::motion_only());
    if let Some(dir) = &opts.annotate {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    let mut n = 0;
    let still_image = is_image(path);
    for (i, frame) in frames(path)?.enumerate() {
        let frame = frame?;
        let faces: Vec<FaceReport> = judge
            .frame(&frame)?
            .into_iter()
            .map(|j| {
                let f = j.face;
                let v = j.verdict.filter(|v| !still_image && v.known);
                FaceReport {
                    x: f.x,
                    y: f.y,
                    w: f.w,
                    h: f.h,
                    score: f.score,
                    bearing_deg: f.bearing_deg,
                    id: f.id,
                    speaking: v.map(|v| v.speaking),
                    speaking_score: v.map(|v| v.score),
                }
            })
            .collect();
        let report = FrameReport {
            frame: i,
            t: frame.t,
            faces,
        };
        if let Some(dir) = &opts.annotate {
            annotate(&frame, &report, &dir.join(format!("frame_{i:05}.png")))?;
        }
        each(&report);
        n += 1;
    }
    Ok(n)
}

fn annotate(frame: &Frame, report: &FrameReport, out: &Path) -> Result<(), String> {
    use opencv::core::{Point, Rect, Scalar};
    use opencv::imgproc;
    let mut m = detect::to_mat(frame)?;
    for f in &report.faces {
        let color = if f.speaking == Some(true) {
            Scalar::new(0.0, 0.0, 255.0, 0.0)
        } else {
            Scalar::new(0.0, 255.0, 0.0, 0.0)
        };
        let r = Rect::new(f.x as i32, f.y as i32, f.w as i32, f.h as i32);
        imgproc::rectangle(&mut m, r, color, 2, imgproc::LINE_8, 0).map_err(|e| e.message)?;
        let label = format!("#{} {:.0}deg", f.id, f.bearing_deg);
        imgproc::put_text(
            &mut m,
            &label,
            Point::new(r.x, (r.y - 4).max(10)),
            imgproc::FONT_HERSHEY_SIMPLEX,
            0.5,
            color,
            1,
            imgproc::LINE_8,
            false,
        )
        .map_err(|e| e.message)?;
    }
    let annotated = detect::from_mat(&m, frame.t)?;
    detect::write_image(out, &annotated)
}
