//! `avatar bench`: the figures the README quotes, measured on simulated rooms and the fixture
//! data. Benchmarks, not tests: they print medians and ratios from one run and assert nothing.

pub mod audio;
pub mod base;
pub mod pipeline;
pub mod vision;
