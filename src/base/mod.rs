//! The base: the Kobuki protocol codec and rotation control (pure), and the serial link shell.

pub mod drive;
pub mod kobuki;
pub mod link;
pub mod manual;
