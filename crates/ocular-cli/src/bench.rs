//! `ocular bench`: plant speed.

use std::time::Instant;

use anyhow::Result;
use ocular_sim::{step, Data, Integrator};

/// Arguments of `ocular bench`.
#[derive(clap::Args)]
pub struct Args {
    /// Control steps to time.
    #[arg(long, default_value_t = 20_000)]
    steps: usize,
    /// Integrator spec (dp5:TOL, rk4:N, rk3:N) or "default".
    #[arg(long, default_value = "default")]
    integrator: String,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// Runs the subcommand.
pub fn run(a: &Args) -> Result<()> {
    let model = crate::load_model(None)?;
    let integrator = if a.integrator == "default" {
        Integrator::default()
    } else {
        crate::parse_integrator(&a.integrator)?
    };
    let mut d = Data::new(&model);
    d.integrator = integrator;
    // RL-like load: episodes of 100 steps from rest, uniform random
    // excitations in [0, 1] held for 5 steps (a fixed xorshift stream).
    let n = model.muscles.len();
    let mut u = vec![0.05; n];
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut next = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x >> 11) as f64 / (1u64 << 53) as f64
    };
    let t0 = Instant::now();
    let mut evals = 0u64;
    for k in 0..a.steps {
        if k % 100 == 0 {
            evals += d.evaluations;
            d = Data::new(&model);
            d.integrator = integrator;
        }
        if k % 5 == 0 {
            for v in u.iter_mut() {
                *v = next();
            }
        }
        d.set_excitations(&model, &u)?;
        step(&model, &mut d)?;
    }
    let secs = t0.elapsed().as_secs_f64();
    evals += d.evaluations;
    let per_step = evals as f64 / a.steps as f64;
    let rate = a.steps as f64 / secs;
    if a.json {
        println!(
            "{{\"plant_steps_per_s\": {rate:.1}, \"integrator\": \"{}\", \"threads\": 1}}",
            a.integrator
        );
    } else {
        println!(
            "plant: {rate:.0} control steps/s ({:.2} µs/step, {per_step:.1} evaluations/step, {})",
            1e6 / rate,
            a.integrator
        );
    }
    Ok(())
}
