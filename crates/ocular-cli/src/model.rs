//! `ocular model`: a model with clinical variants, summarised or written as
//! an `.osim` file.

use std::path::PathBuf;

use anyhow::{Context, Result};
use ocular_sim::variant;

/// Arguments of `ocular model`.
#[derive(clap::Args)]
pub struct Args {
    /// Model file (.osim); default: the paper's model (its OpenSim 4 form).
    /// Its controllers (ControllerSet) are ignored with a warning.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Clinical variant, repeatable, applied in order:
    /// `weaken:MUSCLE:FACTOR` (max_isometric_force × FACTOR);
    /// `palsy:MUSCLE` (never excited: min_control = max_control =
    /// minimum_activation, its passive force stays; OpenSim's forward simulation does not clamp
    /// controls, so give it 0 there); `cn3:right|left` (MR, SR, IR, IO),
    /// `cn4:right|left` (SO), `cn6:right|left` (LR);
    /// `resect:MUSCLE:MM` (the unit shortened by MM mm: tendon first, down
    /// to 0.1 mm, then fibre, optimal_fiber_length scaled by the share of
    /// the fibre removed); `recess:MUSCLE:MM` (the insertion moved MM mm
    /// back along the muscle's path over the globe; not behind the equator).
    /// MUSCLE is the model's name, e.g. rLR or lSO.
    #[arg(long = "variant", value_name = "SPEC")]
    pub variant: Vec<String>,
    /// Write the edited model here (the input's OpenSim format; OpenSim 4
    /// for the paper's model). Loaded by ocular it is the same model, bit
    /// for bit, as the input with the variants.
    #[arg(long, value_name = "OUT.osim")]
    pub write: Option<PathBuf>,
}

/// Runs the subcommand: prints each muscle's parameters and writes the file.
pub fn run(a: &Args) -> Result<()> {
    let v = variant::parse_specs(&a.variant)?;
    let edited = variant::apply_to_file(a.model.as_deref(), &v)?;
    let m = &edited.model;
    println!(
        "{:<6} {:>10} {:>12} {:>12}  {:<28} state",
        "muscle", "F_max (N)", "l_opt (mm)", "l_ts (mm)", "insertion (mm, globe frame)"
    );
    for mu in &m.muscles {
        let ins = match mu.path.points.last().map(|p| &p.location) {
            Some(ocular_model::PointLocation::Fixed(p)) => {
                format!("{:+.2} {:+.2} {:+.2}", p.x * 1e3, p.y * 1e3, p.z * 1e3)
            }
            Some(_) => "moving".to_owned(),
            None => "-".to_owned(),
        };
        println!(
            "{:<6} {:>10.4} {:>12.3} {:>12.3}  {:<28} {}",
            mu.name,
            mu.max_isometric_force,
            mu.optimal_fiber_length * 1e3,
            mu.tendon_slack_length * 1e3,
            ins,
            if mu.palsied() { "palsied" } else { "" }
        );
    }
    for w in &m.warnings {
        eprintln!("warning: {w}");
    }
    if let Some(out) = &a.write {
        let tmp = out.with_extension("osim.part");
        std::fs::write(&tmp, &edited.text).with_context(|| format!("writing {}", tmp.display()))?;
        std::fs::rename(&tmp, out).with_context(|| format!("writing {}", out.display()))?;
        println!("-> {}", out.display());
    }
    Ok(())
}
