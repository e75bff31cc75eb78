//! Vision cores: YuNet output decoding, face tracking and bearings, lip activity. Pure over
//! pixels and tensors; the OpenCV calls are in `detect`.

pub mod composite;
pub mod detect;
pub mod lips;
pub mod offline;
pub mod track;
pub mod yunet;
