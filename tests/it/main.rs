//! Integration tests, one binary: supervision, mailboxes, reload, pipeline files, the CLI, the
//! base over a pseudo-terminal, whole simulated meetings.

mod base;
mod browser;
mod cli;
mod files;
mod layout;
mod mailboxes;
mod meeting;
mod remote;
mod robot;
mod supervision;
mod support;
mod vision;
