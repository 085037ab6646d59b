//! System tests: they run the real binaries (`cargo build --workspace --all-targets` first, as
//! the README's test command does).

#![allow(clippy::unwrap_used, clippy::expect_used)] // Test code: a panic is the failure report.

mod bench;
mod cli;
mod faults;
mod hosts;
mod mcap_export;
mod plot;
mod run;
mod top;
mod util;
mod view;
