//! Soak test: 10⁶ control steps (≈ 2.8 h of simulated time) of random
//! excitations in [0, 1], checking that the state stays finite.
//!
//!     cargo run --release -p ocular-sim --example soak [-- STEPS]

use ocular_model::default_model;
use ocular_sim::{step, Data};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let steps: u64 = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(1_000_000);
    let model = default_model()?;
    let mut d = Data::new(&model);
    // A small deterministic generator (xorshift) keeps the example dependency-free.
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut next = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut u = vec![0.0; model.muscles.len()];
    let t0 = std::time::Instant::now();
    let mut worst_angle: f64 = 0.0;
    for k in 0..steps {
        // Hold each random pattern for 1–20 steps, sometimes on the rails.
        if k % 7 == 0 {
            for v in u.iter_mut() {
                let r = next();
                *v = if r < 0.1 {
                    0.0
                } else if r > 0.9 {
                    1.0
                } else {
                    r
                };
            }
        }
        d.set_excitations(&model, &u)?;
        step(&model, &mut d)?;
        if d.state().iter().any(|v| !v.is_finite()) {
            return Err(format!("non-finite state at step {k}").into());
        }
        worst_angle = d.q().iter().fold(worst_angle, |w, q| w.max(q.abs()));
        if k % 100_000 == 99_999 {
            eprintln!(
                "{} steps, {:.0} steps/s, largest |q| {:.1}°",
                k + 1,
                (k + 1) as f64 / t0.elapsed().as_secs_f64(),
                worst_angle.to_degrees()
            );
        }
    }
    println!(
        "{steps} steps finite; largest |q| {:.1}°",
        worst_angle.to_degrees()
    );
    Ok(())
}
