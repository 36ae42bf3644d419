//! Library side of the `ocular` command: each subcommand is a module with its
//! `Args` and `run`, so tests can drive them directly.

use std::path::Path;

use anyhow::{Context, Result};
use ocular_model::{default_model, load_osim, Model};
use ocular_sim::{Data, Integrator, Paths};

pub mod analyze;
pub mod bench;
pub mod eval;
pub mod figures;
pub mod hess;
pub mod model;
pub mod movement;
pub mod render;
pub mod reproduce;
pub mod simulate;
pub mod statics;
pub mod train;
pub mod validate;

/// Loads `path`, or the embedded default model, with the clinical
/// `variants` applied in order (`ocular_sim::variant`), printing import
/// warnings.
pub fn load_model(path: Option<&Path>, variants: &[String]) -> Result<Model> {
    let model = if !variants.is_empty() {
        let v = ocular_sim::variant::parse_specs(variants)?;
        ocular_sim::variant::apply_to_file(path, &v)?.model
    } else {
        match path {
            Some(p) => load_osim(p).with_context(|| format!("loading model {}", p.display()))?,
            None => default_model().context("loading the embedded default model")?,
        }
    };
    for w in &model.warnings {
        eprintln!("warning: {w}");
    }
    Ok(model)
}

/// A learner precision from the command line (`f32` or `bf16`), checked
/// against this CPU.
pub fn parse_precision(s: &str) -> Result<ocular_rl::mlp::Precision> {
    let p = match s {
        "f32" => ocular_rl::mlp::Precision::F32,
        "bf16" => ocular_rl::mlp::Precision::Bf16,
        other => anyhow::bail!("--precision must be f32 or bf16, got {other:?}"),
    };
    p.check()?;
    Ok(p)
}

/// Parses an integrator spec (see [`Integrator`]'s `FromStr`): `default`,
/// `tsit5:TOL`, `dp5:TOL`, `rk4:N`, `rk3:N` (N substeps per 10 ms) or
/// `rk4:M-N` (M to N substeps by the eyes' speed).
pub fn parse_integrator(s: &str) -> Result<Integrator> {
    Ok(s.parse()?)
}

/// How the plant is run: its integrator and how muscle paths are evaluated.
#[derive(Debug, Clone, Copy, Default)]
pub struct PlantSetup {
    /// Integrator of each control step.
    pub integrator: Integrator,
    /// Exact or tabulated paths.
    pub paths: Paths,
}

impl PlantSetup {
    /// Exact paths with `integrator`.
    pub fn exact(integrator: Integrator) -> Self {
        PlantSetup {
            integrator,
            paths: Paths::Exact,
        }
    }

    /// Parses `--integrator` and `--paths` specs.
    pub fn parse(integrator: &str, paths: &str) -> Result<Self> {
        Ok(PlantSetup {
            integrator: parse_integrator(integrator)?,
            paths: paths.parse()?,
        })
    }

    /// Configures `d` (a `Data` of `model`) this way (a path table is built
    /// once per model and shared).
    pub fn apply(&self, model: &Model, d: &mut Data) -> Result<()> {
        d.integrator = self.integrator;
        d.set_paths(model, self.paths)?;
        Ok(())
    }

    /// Short description, e.g. `Tsit5 { tolerance: 0.001 }, paths table:25`.
    pub fn describe(&self) -> String {
        format!("{:?}, paths {}", self.integrator, self.paths)
    }
}

/// The task names of `--task`: "fixation" is the paper's fixed target,
/// the others the moving targets of `ocular_env::Motion`.
pub fn parse_task(name: &str) -> anyhow::Result<ocular_env::Motion> {
    match name {
        "fixation" => Ok(ocular_env::Motion::Fixed),
        "saccade" | "pursuit" | "vergence" => Ok(name.parse()?),
        other => anyhow::bail!("--task {other}: must be fixation, saccade, pursuit or vergence"),
    }
}
