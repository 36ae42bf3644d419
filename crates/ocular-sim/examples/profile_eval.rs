//! Repeated single evaluations, for profiling the step pipeline.
//!
//!     cargo run --release -p ocular-sim --example profile_eval [-- N [table]]
//!
//! With `table`, paths come from a [`PathTable`] of 33 nodes per axis.

use std::sync::Arc;

use ocular_model::default_model;
use ocular_sim::{step, Data, PathTable};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let n: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(100_000);
    let model = default_model()?;
    let mut d = Data::new(&model);
    if std::env::args().nth(2).as_deref() == Some("table") {
        d.set_path_table(&model, Some(Arc::new(PathTable::build(&model, 33)?)))?;
    }
    let u: Vec<f64> = (0..12).map(|i| 0.2 + 0.05 * i as f64).collect();
    d.set_excitations(&model, &u)?;
    for _ in 0..10 {
        step(&model, &mut d)?;
    }
    let s = d.state().to_vec();
    let t0 = std::time::Instant::now();
    for _ in 0..n {
        d.set_state(&s)?;
        d.refresh(&model);
    }
    println!(
        "{:.3} µs per evaluation, {} of {} paths tabulated",
        t0.elapsed().as_secs_f64() * 1e6 / n as f64,
        d.tabulated_paths,
        d.evaluations * model.muscles.len() as f64
    );
    println!("q = {:?}", &d.state()[..6]);
    Ok(())
}
