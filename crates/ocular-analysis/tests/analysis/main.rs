//! Tests of ocular-analysis on synthetic trajectories with known answers.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

mod csv_input;
mod listing;
mod pursuit;
mod report;
mod saccades;
mod synth;
