//! Builds the default path table and reports its cost.
//!
//!     cargo run --release -p ocular-sim --example path_table_build [-- N]

use ocular_model::default_model;
use ocular_sim::{PathTable, Paths};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let n: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(Paths::DEFAULT_NODES);
    let model = default_model()?;
    let t0 = std::time::Instant::now();
    let table = PathTable::build(&model, n)?;
    println!(
        "{n} nodes per range: built in {:.2} s, {:.1} MB, {} paths tabulated",
        t0.elapsed().as_secs_f64(),
        table.memory_bytes() as f64 / 1e6,
        table.tabulated_muscles()
    );
    Ok(())
}
