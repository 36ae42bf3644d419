//! Library side of the `ocular` command: each subcommand is a module with its
//! `Args` and `run`, so tests can drive them directly.

use std::path::Path;

use anyhow::{bail, Context, Result};
use ocular_model::{default_model, load_osim, Model};
use ocular_sim::{Data, Integrator, Paths};

pub mod bench;
pub mod eval;
pub mod figures;
pub mod render;
pub mod reproduce;
pub mod simulate;
pub mod train;
pub mod validate;

/// Loads `path`, or the embedded default model, printing import warnings.
pub fn load_model(path: Option<&Path>) -> Result<Model> {
    let model = match path {
        Some(p) => load_osim(p).with_context(|| format!("loading model {}", p.display()))?,
        None => default_model().context("loading the embedded default model")?,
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

/// Parses an integrator spec: `rk4:N`, `rk3:N` (N substeps per 10 ms),
/// `rk4:M-N` (M to N substeps by the eyes' speed) or
/// `dp5:TOL` / `tsit5:TOL` (adaptive Dormand–Prince or Tsitouras 5(4) with
/// absolute tolerance TOL).
pub fn parse_integrator(s: &str) -> Result<Integrator> {
    if s == "default" {
        return Ok(Integrator::default());
    }
    let (name, n) = s.split_once(':').unwrap_or((s, ""));
    let substeps = || -> Result<u32> {
        let v: u32 = if n.is_empty() {
            4
        } else {
            n.parse()
                .with_context(|| format!("bad substep count in '{s}'"))?
        };
        if v == 0 {
            bail!("substeps must be at least 1");
        }
        Ok(v)
    };
    Ok(match name {
        "rk4" if n.contains('-') => {
            let (a, b) = n.split_once('-').unwrap_or((n, n));
            let count = |v: &str| -> Result<u32> {
                v.parse()
                    .with_context(|| format!("bad substep count in '{s}'"))
            };
            let (fewest, most) = (count(a)?, count(b)?);
            if fewest == 0 || most < fewest {
                bail!("substep range '{n}' must be M-N with 1 <= M <= N");
            }
            Integrator::Rk4Paced { fewest, most }
        }
        "rk4" => Integrator::Rk4 {
            substeps: substeps()?,
        },
        "rk3" => Integrator::Rk3 {
            substeps: substeps()?,
        },
        "dp5" | "tsit5" => {
            let tolerance: f64 = if n.is_empty() {
                1e-6
            } else {
                n.parse()
                    .with_context(|| format!("bad tolerance in '{s}'"))?
            };
            if !(tolerance > 0.0 && tolerance < 1.0) {
                bail!("tolerance must be in (0, 1)");
            }
            if name == "dp5" {
                Integrator::Dp5 { tolerance }
            } else {
                Integrator::Tsit5 { tolerance }
            }
        }
        _ => bail!("unknown integrator '{name}' (rk4:N, rk4:M-N, rk3:N, dp5:TOL or tsit5:TOL)"),
    })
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integrator_specs_parse_and_bad_ones_are_errors() {
        let ok = |s: &str| parse_integrator(s).unwrap_or_else(|e| panic!("{s}: {e}"));
        assert_eq!(ok("rk4:3"), Integrator::Rk4 { substeps: 3 });
        assert_eq!(ok("rk3:2"), Integrator::Rk3 { substeps: 2 });
        assert_eq!(ok("rk4:2-3"), Integrator::Rk4Paced { fewest: 2, most: 3 });
        assert_eq!(ok("rk4:3-3"), Integrator::Rk4Paced { fewest: 3, most: 3 });
        assert_eq!(ok("tsit5:1e-4"), Integrator::Tsit5 { tolerance: 1e-4 });
        assert_eq!(ok("default"), Integrator::default());
        for bad in [
            "rk4:3-2", "rk4:0-2", "rk4:a-3", "rk4:2-", "rk4:-3", "rk4:0", "rk5:3", "dp5:2",
        ] {
            assert!(parse_integrator(bad).is_err(), "{bad}");
        }
    }
}
