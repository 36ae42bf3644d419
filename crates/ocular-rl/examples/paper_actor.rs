//! The paper's trained actor (embedded) on the paper's 3 × 3 grid of target
//! offsets, one episode per cell, in ocular's plant: each cell's mean
//! deviation of both eyes after step 20, the paper's statistic. (`ocular
//! eval --policy jeyerl:paper --protocol grid` runs the full phase 2.)
//!
//!     cargo run --release -p ocular-rl --example paper_actor

use std::sync::Arc;

use ocular_env::{Env, EyeEnv, FixationConfig, ResetOptions};
use ocular_rl::Policy;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let policy = Policy::load("jeyerl:paper")?;
    let config = FixationConfig {
        layout: policy.layout,
        ..FixationConfig::default()
    };
    let mut env = EyeEnv::new(Arc::new(ocular_model::default_model()?), config)?;
    println!("dy (m)  dz (m)  right (°)  left (°)");
    for dy in [-0.1, 0.0, 0.1] {
        for dz in [-0.1, 0.0, 0.1] {
            let options = ResetOptions {
                offset: Some([dy, dz]),
                ..Default::default()
            };
            let (mut obs, _) = env.reset(Some(0), Some(&options))?;
            let (mut sum, mut n) = ([0.0; 2], 0.0);
            for k in 1..=100 {
                let s = env.step(&policy.act(&obs)?)?;
                if k > 20 {
                    sum[0] += s.info.deviation_deg[0];
                    sum[1] += s.info.deviation_deg[1];
                    n += 1.0;
                }
                obs = s.obs;
            }
            println!("{dy:6.2}  {dz:6.2}  {:9.2}  {:8.2}", sum[0] / n, sum[1] / n);
        }
    }
    Ok(())
}
