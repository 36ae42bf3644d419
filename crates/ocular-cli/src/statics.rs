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
    #[arg(long, value_parser = parse_pair, allow_hyphen_values = true, required_unless_present = "map")]
    pub target: Option<[f64; 2]>,
    /// Instead of one target: the statics over the fixation task's whole
    /// target range (dy ±0.16 m, dz ±0.32 m, a 17 × 33 grid) into this
    /// directory: `statics_map.json` and `statics_map.png` (one heat map
    /// of activation per muscle).
    #[arg(long, conflicts_with = "target")]
    pub map: Option<PathBuf>,
    /// Activation exponent p of the objective Σ aᵖ (OpenSim's
    /// `activation_exponent`; > 1).
    #[arg(long, default_value_t = 2.0)]
    pub exponent: f64,
    /// Model file (.osim); default: the embedded paper model. Its controllers
    /// (ControllerSet) are ignored with a warning: ocular drives the muscles.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Clinical variant of the model, repeatable, applied in order:
    /// weaken:MUSCLE:FACTOR, palsy:MUSCLE, cn3|cn4|cn6:right|left,
    /// resect:MUSCLE:MM, recess:MUSCLE:MM (see `ocular model --help`).
    #[arg(long = "variant", value_name = "SPEC")]
    pub variant: Vec<String>,
    /// Print JSON: `{"pose_deg": {coordinate: angle}, "muscles": [{"name",
    /// "activation", "force_n"}], "coordinates": [names],
    /// "residual_moment_nm": [one per coordinate, in that order]}`.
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
    let model = crate::load_model(args.model.as_deref(), &args.variant)?;
    let task = Fixation::new(&model, &FixationConfig::default())
        .context("the model lacks the fixation task's markers and coordinates")?;
    if let Some(dir) = &args.map {
        return map(&model, &task, args.exponent, dir);
    }
    let Some(offset) = args.target else {
        anyhow::bail!("give --target dy,dz or --map DIR");
    };
    let target = task.target_at_offset(offset);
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
            "coordinates": coords.iter().map(|&(n, _)| n).collect::<Vec<_>>(),
            "residual_moment_nm": coords.iter().map(|&(_, k)| s.residual_nm[k]).collect::<Vec<_>>(),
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
    let w = model
        .muscles
        .iter()
        .map(|m| m.name.len())
        .max()
        .unwrap_or(0)
        .max(8);
    println!("{:<w$} {:>12} {:>12}", "muscle", "activation", "force (N)");
    for (i, m) in model.muscles.iter().enumerate() {
        println!(
            "{:<w$} {:>12.6} {:>12.6}",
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

/// The statics over the task's target range: JSON and one heat map per muscle.
fn map(
    model: &ocular_model::Model,
    task: &Fixation,
    exponent: f64,
    dir: &std::path::Path,
) -> Result<()> {
    use rayon::prelude::*;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let c = task.config();
    let (ny, nz) = (17usize, 33usize);
    let axis = |n: usize, half: f64| -> Vec<f64> {
        (0..n)
            .map(|k| -half + 2.0 * half * k as f64 / (n - 1) as f64)
            .collect()
    };
    let (dys, dzs) = (axis(ny, c.dy_range), axis(nz, c.dz_range));
    let opt = StaticOptimizer::new(model).with_exponent(exponent)?;
    let t0 = std::time::Instant::now();
    let cells: Vec<(f64, f64)> = dys
        .iter()
        .flat_map(|&y| dzs.iter().map(move |&z| (y, z)))
        .collect();
    let solved: Vec<Result<ocular_control::Statics, String>> = cells
        .par_iter()
        .map(|&(dy, dz)| {
            let pose =
                gaze_pose(model, task.target_at_offset([dy, dz])).map_err(|e| e.to_string())?;
            opt.solve(&pose.q).map_err(|e| e.to_string())
        })
        .collect();
    let elapsed = t0.elapsed().as_secs_f64();
    let nm = model.muscles.len();
    let mut values = vec![vec![vec![f64::NAN; nz]; ny]; nm];
    let mut rows = Vec::new();
    let mut worst = 0.0f64;
    for (k, (&(dy, dz), s)) in cells.iter().zip(&solved).enumerate() {
        let (r, col) = (k / nz, k % nz);
        match s {
            Ok(s) => {
                for (v, a) in values.iter_mut().zip(&s.activations) {
                    v[r][col] = *a;
                }
                worst = s.residual_nm.iter().fold(worst, |w, v| w.max(v.abs()));
                rows.push(serde_json::json!({"dy": dy, "dz": dz, "activations": s.activations, "forces_n": s.forces_n, "objective": s.objective}));
            }
            Err(e) => rows.push(serde_json::json!({"dy": dy, "dz": dz, "error": e})),
        }
    }
    let names: Vec<&str> = model.muscles.iter().map(|m| m.name.as_str()).collect();
    let json = serde_json::json!({
        "muscles": names,
        "exponent": exponent,
        "cells": rows,
        "largest_residual_moment_nm": worst,
    });
    std::fs::write(
        dir.join("statics_map.json"),
        serde_json::to_string_pretty(&json)?,
    )?;
    let hi = values
        .iter()
        .flatten()
        .flatten()
        .filter(|v| v.is_finite())
        .fold(0.0f64, |a, &b| a.max(b));
    let maps: Vec<crate::figures::HeatMap> = (0..nm)
        .map(|m| crate::figures::HeatMap {
            title: names[m].to_string(),
            x: dzs.clone(),
            y: dys.clone(),
            values: values[m].clone(),
        })
        .collect();
    crate::figures::heat_maps(
        &dir.join("statics_map.png"),
        &format!("Static optimisation (Σ a^{exponent}): activation over the target range"),
        &maps,
        2,
        6,
        ("dz (m)", "dy (m)"),
        (0.0, hi.max(1e-3)),
        "activation",
    )?;
    let failed = solved.iter().filter(|s| s.is_err()).count();
    println!(
        "{} targets in {elapsed:.2} s ({:.2} ms each on {} threads), {failed} without a solution; largest residual moment {worst:.2e} N·m -> {}",
        cells.len(),
        1e3 * elapsed / cells.len() as f64 * rayon::current_num_threads() as f64,
        rayon::current_num_threads(),
        dir.display()
    );
    Ok(())
}
