//! Adaptive-step statistics of the default integrator on an RL-like load.
//!
//!     cargo run --release -p ocular-sim --example step_stats [-- TOL]

use ocular_model::default_model;
use ocular_sim::{step, Data, Integrator};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let tol: f64 = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(ocular_sim::DEFAULT_TOLERANCE);
    let model = default_model()?;
    let mut rng = ocular_sim::load::XorShift64::new(0x9E37_79B9_7F4A_7C15);
    let mut u = vec![0.05; 12];
    let (mut acc, mut rej, mut ev, mut n) = (0, 0, 0.0, 0);
    for ep in 0..20 {
        let mut d = Data::new(&model);
        d.integrator = Integrator::adaptive(tol);
        for k in 0..100 {
            if k % 5 == 0 {
                for v in u.iter_mut() {
                    *v = rng.unit();
                }
            }
            d.set_excitations(&model, &u)?;
            step(&model, &mut d)?;
            n += 1;
        }
        acc += d.steps_accepted;
        rej += d.steps_rejected;
        ev += d.evaluations;
        let _ = ep;
    }
    println!(
        "tol {tol:e}: {:.2} accepted + {:.2} rejected steps and {:.1} evaluations per 10 ms",
        acc as f64 / n as f64,
        rej as f64 / n as f64,
        ev / n as f64
    );
    Ok(())
}
