//! `ocular bench`: plant speed.

use std::time::Instant;

use anyhow::Result;
use ocular_sim::{step, Data};

/// Arguments of `ocular bench`.
#[derive(clap::Args)]
pub struct Args {
    /// Control steps to time.
    #[arg(long, default_value_t = 20_000)]
    steps: usize,
    /// Integrator and substeps, e.g. rk4:4.
    #[arg(long, default_value = "rk4:4")]
    integrator: String,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// Runs the subcommand.
pub fn run(a: &Args) -> Result<()> {
    let model = crate::load_model(None)?;
    let mut d = Data::new(&model);
    d.integrator = crate::parse_integrator(&a.integrator)?;
    // A deterministic excitation pattern that exercises every muscle.
    let n = model.muscles.len();
    let mut u = vec![0.05; n];
    let t0 = Instant::now();
    let mut evals = 0u64;
    for k in 0..a.steps {
        if k % 100 == 0 {
            evals += d.evaluations;
            d = Data::new(&model);
            d.integrator = crate::parse_integrator(&a.integrator)?;
        }
        for (i, x) in u.iter_mut().enumerate() {
            *x = 0.5 + 0.45 * ((k as f64) * 0.07 + i as f64).sin();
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
