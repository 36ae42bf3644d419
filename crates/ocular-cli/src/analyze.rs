//! `ocular analyze`: eye-movement metrics of a trajectory CSV.

use std::path::PathBuf;

use anyhow::{Context, Result};
use ocular_analysis::{analyze_csv_to_dir, AnalysisOptions};

/// Arguments of `ocular analyze`.
#[derive(clap::Args)]
pub struct Args {
    /// Trajectory CSV with `ocular simulate`'s columns (time, the eye
    /// coordinates, the REye/LEye/RPOG/LPOG markers; `target.x/y/z` when a
    /// target moved, as `ocular eval --task` writes): sampled finely
    /// enough for saccades (`simulate --sample-ms 1`). OpenSim trajectories
    /// with the same columns work too.
    #[arg(long)]
    pub trajectory: PathBuf,
    /// Output directory: saccades.json, listing.json, hering.json,
    /// vergence.json, summary.json, main_sequence.png, listing.png, and
    /// with a target pursuit.json and pursuit.png (nothing is written if
    /// the trajectory is invalid).
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs the subcommand.
pub fn run(a: &Args) -> Result<()> {
    let s = analyze_csv_to_dir(&a.trajectory, &a.out, &AnalysisOptions::default())
        .with_context(|| format!("analysing {}", a.trajectory.display()))?;
    println!(
        "{} samples over {:.3} s: {} right and {} left saccades ({} and {} inside the human main sequence), {} pairs -> {}",
        s.samples,
        s.duration_s,
        s.right.saccades,
        s.left.saccades,
        s.right.in_main_sequence,
        s.left.in_main_sequence,
        s.hering_pairs,
        a.out.display()
    );
    Ok(())
}
