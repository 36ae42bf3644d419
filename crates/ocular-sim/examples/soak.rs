//! Soak test: 10⁶ control steps (≈ 2.8 h of simulated time) of random
//! excitations in [0, 1], checking that the state stays finite.
//!
//!     cargo run --release -p ocular-sim --example soak [-- STEPS [episodes|continuous [INTEGRATOR]]]
//!
//! One continuous run by default, which stops at the first error; with
//! `episodes`, the plant restarts from the default state every 100 steps, as
//! the environment's episodes do, and an error (the state left finite and
//! unchanged) ends its episode early, as the environment's truncation does.
//! INTEGRATOR is a spec as `ocular simulate --integrator` (default `default`).

use ocular_model::default_model;
use ocular_sim::{step, Data, Integrator};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let steps: u64 = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(1_000_000);
    let episodic = std::env::args().nth(2).as_deref() == Some("episodes");
    let integrator: Integrator = std::env::args()
        .nth(3)
        .as_deref()
        .unwrap_or("default")
        .parse()?;
    let model = default_model()?;
    let fresh = || {
        let mut d = Data::new(&model);
        d.integrator = integrator;
        d
    };
    let mut d = fresh();
    let mut rng = ocular_sim::load::XorShift64::new(0x9E37_79B9_7F4A_7C15);
    let mut next = || rng.unit();
    let mut u = vec![0.0; model.muscles.len()];
    let t0 = std::time::Instant::now();
    let mut worst_angle: f64 = 0.0;
    let mut failed = 0u64;
    let mut taken = 0u64;
    let mut skip = false;
    for k in 0..steps {
        if episodic && k % 100 == 0 {
            d = fresh();
            skip = false;
        }
        // Hold each random pattern for 7 steps, a fifth of values on the rails.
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
        if skip {
            continue;
        }
        d.set_excitations(&model, &u)?;
        if let Err(e) = step(&model, &mut d) {
            if !episodic {
                return Err(e.into());
            }
            eprintln!("episode {} ends at step {}: {e}", k / 100, k % 100);
            failed += 1;
            skip = true;
        } else {
            taken += 1;
        }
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
        "{taken} steps finite; largest |q| {:.1}°; {failed} episodes ended early by a plant failure",
        worst_angle.to_degrees()
    );
    Ok(())
}
