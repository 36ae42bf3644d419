//! `ocular statics`: the least-effort activations holding the gaze on a target.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args as ClapArgs;
use ocular_control::{gaze_pose, StaticOptimizer};
use ocular_env::{Fixation, FixationConfig};

/// Static optimisation at the pose that fixates a target.
#[derive(Debug, ClapArgs)]
pub struct Args {
    /// Target offset from the nominal target 1 m ahead, "dy,dz" in metres,
    /// as the fixation task's (dy up, dz along the interocular axis).
    #[arg(long, value_parser = parse_pair, allow_hyphen_values = true)]
    pub target: [f64; 2],
    /// Activation exponent p of the objective Σ aᵖ (OpenSim's
    /// `activation_exponent`; ≥ 1).
    #[arg(long, default_value_t = 2.0)]
    pub exponent: f64,
    /// Model file (.osim); default: the embedded paper model.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Print JSON: {"pose_deg", "muscles": [{"name", "activation",
    /// "force_n"}], "residual_moment_nm"}.
    #[arg(long)]
    pub json: bool,
}

fn parse_pair(s: &str) -> Result<[f64; 2], String> {
    let v: Vec<&str> = s.split(',').collect();
    match v.as_slice() {
        [a, b] => {
            let p = |x: &str| {
                x.trim()
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| format!("{x:?} is not a finite number"))
            };
            Ok([p(a)?, p(b)?])
        }
        _ => Err(format!("{s:?}: expected dy,dz (two numbers)")),
    }
}

/// Runs `ocular statics`.
pub fn run(args: &Args) -> Result<()> {
    let model = crate::load_model(args.model.as_deref())?;
    let task = Fixation::new(&model, &FixationConfig::default())
        .context("the model lacks the fixation task's markers and coordinates")?;
    let target = task.target_at_offset(args.target);
    let pose = gaze_pose(&model, target)?;
    let s = StaticOptimizer::new(&model)
        .with_exponent(args.exponent)?
        .solve(&pose.q)?;
    let coords: Vec<(&str, usize)> = model
        .coordinates
        .iter()
        .filter_map(|c| c.dof.map(|k| (c.name.as_str(), k)))
        .collect();
    if args.json {
        let pose_deg: serde_json::Map<String, serde_json::Value> = coords
            .iter()
            .map(|&(n, k)| (n.to_string(), s.q[k].to_degrees().into()))
            .collect();
        let muscles: Vec<serde_json::Value> = model
            .muscles
            .iter()
            .enumerate()
            .map(|(i, m)| {
                serde_json::json!({
                    "name": m.name,
                    "activation": s.activations[i],
                    "force_n": s.forces_n[i],
                })
            })
            .collect();
        let out = serde_json::json!({
            "pose_deg": pose_deg,
            "muscles": muscles,
            "residual_moment_nm": s.residual_nm,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    println!(
        "target ({:.3}, {:.3}, {:.3}) m; gaze error right {:.1e}°, left {:.1e}°",
        target.x,
        target.y,
        target.z,
        pose.gaze_error_rad[0].to_degrees(),
        pose.gaze_error_rad[1].to_degrees()
    );
    println!("{:<24} {:>10}", "coordinate", "angle (°)");
    for &(n, k) in &coords {
        println!("{n:<24} {:>10.4}", s.q[k].to_degrees());
    }
    println!("{:<8} {:>12} {:>12}", "muscle", "activation", "force (N)");
    for (i, m) in model.muscles.iter().enumerate() {
        println!(
            "{:<8} {:>12.6} {:>12.6}",
            m.name, s.activations[i], s.forces_n[i]
        );
    }
    let worst = s.residual_nm.iter().fold(0.0f64, |w, r| w.max(r.abs()));
    println!(
        "Σ a^{} = {:.6}; largest residual moment {worst:.2e} N·m",
        args.exponent, s.objective
    );
    Ok(())
}
