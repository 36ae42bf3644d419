//! `ocular render`: an episode of the fixation task drawn frame by frame.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use ocular_env::{Env, EyeEnv, FixationConfig, ObsLayout, ObservationKind, ResetOptions};
use ocular_rl::Policy;

use crate::simulate::read_excitations;

/// Arguments of `ocular render`.
#[derive(clap::Args)]
pub struct Args {
    /// Excitations CSV driving the eyes open loop (header of muscle names,
    /// one row per 10 ms step, values in [0, 1]).
    #[arg(long, conflicts_with = "policy", required_unless_present = "policy")]
    excitations: Option<PathBuf>,
    /// Policy closing the loop: an ocular actor file (a milestone or
    /// `actor.safetensors`), a training run directory, `jeyerl:FILE.safetensors`
    /// (the paper's actor format) or `jeyerl:paper` (its trained actor, embedded).
    #[arg(long)]
    policy: Option<String>,
    /// Steps to run a policy for.
    #[arg(long, default_value_t = 100)]
    steps: usize,
    /// Target offset "dy,dz" in metres (up, right) from 1 m straight ahead.
    #[arg(long, default_value = "0,0", allow_hyphen_values = true)]
    target: String,
    /// Output: .gif (one frame per step) or .png (the frame given by --frame).
    #[arg(long)]
    out: PathBuf,
    /// Frames per second of the GIF (default: the control rate, 100).
    #[arg(long, default_value_t = 100.0)]
    fps: f64,
    /// Step whose frame a .png output shows (default: the last).
    #[arg(long)]
    frame: Option<usize>,
    /// Model file (.osim); default: the embedded paper model. Its controllers
    /// (ControllerSet) are ignored with a warning: ocular drives the muscles.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Clinical variant of the model, repeatable, applied in order:
    /// weaken:MUSCLE:FACTOR, palsy:MUSCLE, cn3|cn4|cn6:right|left,
    /// resect:MUSCLE:MM, recess:MUSCLE:MM (see `ocular model --help`).
    #[arg(long = "variant", value_name = "SPEC")]
    pub variant: Vec<String>,
}

/// Runs the subcommand.
pub fn run(a: &Args) -> Result<()> {
    let model = Arc::new(crate::load_model(a.model.as_deref(), &a.variant)?);
    let (rows, actor) = match (&a.excitations, &a.policy) {
        (Some(p), _) => (read_excitations(&model, p)?, None),
        (None, Some(spec)) => (vec![Vec::new(); a.steps.max(1)], Some(Policy::load(spec)?)),
        (None, None) => bail!("give --excitations or --policy"),
    };
    let (dy, dz) = a
        .target
        .split_once(',')
        .and_then(|(y, z)| Some((y.trim().parse::<f64>().ok()?, z.trim().parse::<f64>().ok()?)))
        .with_context(|| format!("--target must be 'dy,dz' in metres, got '{}'", a.target))?;
    let config = FixationConfig {
        max_steps: rows.len().max(1),
        layout: actor.as_ref().map_or(ObsLayout::Paper, |p| p.layout),
        observation: actor
            .as_ref()
            .map_or(ObservationKind::Paper, |p| p.observation),
        ..Default::default()
    };
    let mut env = EyeEnv::new(model, config)?;
    let offset = ResetOptions {
        offset: Some([dy, dz]),
        ..Default::default()
    };
    let (mut obs, _) = env.reset(Some(0), Some(&offset))?;
    let ext = a
        .out
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let mut frames = Vec::with_capacity(rows.len());
    for r in &rows {
        let action: Vec<f32> = match &actor {
            Some(p) => p.act_env(&env, &obs)?.to_vec(),
            None => r.iter().map(|&v| v as f32).collect(),
        };
        obs = env.step(&action)?.obs;
        frames.push(env.render());
    }
    match ext.as_str() {
        "gif" => {
            ocular_render::write_gif(&a.out, &frames, a.fps)?;
            eprintln!("{} frames -> {}", frames.len(), a.out.display());
        }
        "png" => {
            let k = a.frame.unwrap_or(frames.len());
            if k == 0 || k > frames.len() {
                bail!("--frame must be in 1..={}", frames.len());
            }
            frames[k - 1].write_png(&a.out)?;
            eprintln!("frame {k} -> {}", a.out.display());
        }
        _ => bail!("--out must end in .gif or .png"),
    }
    Ok(())
}
