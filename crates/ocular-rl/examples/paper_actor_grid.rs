//! The paper's trained actor in ocular's plant, on the paper's 3×3 test grid:
//! targets 1 m ahead offset by dy, dz ∈ {−0.1, 0, 0.1} m, with the paper code's
//! jitter (x ∈ [0.99, 1.01] m, y and z within ±0.01 m of the cell), 100 steps
//! per episode, statistics after the first 20 steps.
//!
//!     cargo run --release -p ocular-rl --example paper_actor_grid [-- EPISODES_PER_CELL]

use std::sync::Arc;

use ocular_env::{Env, EyeEnv, FixationConfig, ObsLayout, ResetOptions};
use ocular_rl::JEyeRLActor;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let per_cell: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(10);
    let model = Arc::new(ocular_model::default_model()?);
    let actor = JEyeRLActor::paper()?;
    let config = FixationConfig {
        layout: ObsLayout::JEyeRL,
        ..Default::default()
    };
    let mut env = EyeEnv::new(model, config)?;
    let mut rng = ChaCha8Rng::seed_from_u64(2022);
    println!("| dy (m) | dz (m) | R dist mean (cm) | L dist mean (cm) | R dev (°) | L dev (°) |");
    println!("|---:|---:|---:|---:|---:|---:|");
    let (mut all_r, mut all_l, mut all_dr, mut all_dl) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for dy in [-0.1, 0.0, 0.1] {
        for dz in [-0.1, 0.0, 0.1] {
            let (mut r, mut l, mut dr, mut dl) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
            for _ in 0..per_cell {
                let target = [
                    rng.random_range(0.99..=1.01),
                    dy + rng.random_range(-0.01..=0.01),
                    dz + rng.random_range(-0.01..=0.01),
                ];
                let (mut obs, _) = env.reset(
                    None,
                    Some(&ResetOptions {
                        target: Some(target),
                        ..Default::default()
                    }),
                )?;
                for k in 0..100 {
                    let s = env.step(&actor.act(&obs)?)?;
                    obs = s.obs;
                    if k >= 20 {
                        r.push(100.0 * s.info.distance_m[0]);
                        l.push(100.0 * s.info.distance_m[1]);
                        dr.push(s.info.deviation_deg[0]);
                        dl.push(s.info.deviation_deg[1]);
                    }
                }
            }
            let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
            println!(
                "| {dy:+.1} | {dz:+.1} | {:.2} | {:.2} | {:.2} | {:.2} |",
                mean(&r),
                mean(&l),
                mean(&dr),
                mean(&dl)
            );
            all_r.extend(r);
            all_l.extend(l);
            all_dr.extend(dr);
            all_dl.extend(dl);
        }
    }
    let stats = |v: &[f64]| {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        let sd = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
        (m, sd)
    };
    let both: Vec<f64> = all_dr.iter().chain(&all_dl).copied().collect();
    let (m, sd) = stats(&both);
    let (rm, _) = stats(&all_r);
    let (lm, _) = stats(&all_l);
    println!("\noverall: distance R {rm:.2} cm, L {lm:.2} cm; deviation (both eyes) {m:.2}° ± {sd:.2}° ({per_cell} episodes per cell)");
    Ok(())
}
