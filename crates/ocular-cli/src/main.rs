//! `ocular`: the command line of the ocular eye-plant simulator.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use ocular_model::{default_model, load_osim, Model};
use ocular_sim::{step, Data, Integrator};

mod bench;
mod simulate;

#[derive(Parser)]
#[command(
    name = "ocular",
    version,
    about = "Binocular eye-plant simulator (OpenSim's Millard-muscle eye model, natively)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Forward simulation of an excitation file, like OpenSim's Forward tool.
    Simulate(simulate::Args),
    /// Measure plant speed (steps per second).
    Bench(bench::Args),
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Simulate(a) => simulate::run(&a),
        Command::Bench(a) => bench::run(&a),
    }
}

/// Loads `path`, or the embedded default model, printing import warnings.
pub(crate) fn load_model(path: Option<&Path>) -> Result<Model> {
    let model = match path {
        Some(p) => load_osim(p).with_context(|| format!("loading model {}", p.display()))?,
        None => default_model().context("loading the embedded default model")?,
    };
    for w in &model.warnings {
        eprintln!("warning: {w}");
    }
    Ok(model)
}

/// Parses "rk4:4" / "rk3:8" into an integrator.
pub(crate) fn parse_integrator(s: &str) -> Result<Integrator> {
    let (name, n) = s.split_once(':').unwrap_or((s, "4"));
    let substeps: u32 = n
        .parse()
        .with_context(|| format!("bad substep count in '{s}'"))?;
    if substeps == 0 {
        bail!("substeps must be at least 1");
    }
    Ok(match name {
        "rk4" => Integrator::Rk4 { substeps },
        "rk3" => Integrator::Rk3 { substeps },
        _ => bail!("unknown integrator '{name}' (rk4:N or rk3:N)"),
    })
}

#[allow(dead_code)]
pub(crate) fn output_dir(p: &Path) -> PathBuf {
    p.to_path_buf()
}

#[allow(dead_code)]
fn _keep(model: &Model, d: &mut Data) {
    let _ = step(model, d);
}
