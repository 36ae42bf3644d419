//! Prints the table of muscle actions in docs/validation.md: each muscle excited alone
//! (excitation 1, others at their default activation) for 0.3 s from rest,
//! measured against the paper's Table 1.
//!
//!     cargo run --release -p ocular-sim --example muscle_actions

use ocular_model::default_model;
use ocular_sim::actions::{is_right, single_muscle_action};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let model = default_model()?;
    // Table 1 of the paper: (primary, secondary, tertiary) as (axis, sign);
    // axes: 0 abduction, 1 elevation, 2 intorsion.
    type Row = (&'static str, [(usize, f64); 3], &'static str);
    let table1: &[Row] = &[
        ("LR", [(0, 1.0), (9, 0.0), (9, 0.0)], "abduction"),
        ("MR", [(0, -1.0), (9, 0.0), (9, 0.0)], "adduction"),
        (
            "SR",
            [(1, 1.0), (2, 1.0), (0, -1.0)],
            "elevation, intorsion, adduction",
        ),
        (
            "IR",
            [(1, -1.0), (2, -1.0), (0, -1.0)],
            "depression, extorsion, adduction",
        ),
        (
            "SO",
            [(2, 1.0), (1, -1.0), (0, 1.0)],
            "intorsion, depression, abduction",
        ),
        (
            "IO",
            [(2, -1.0), (1, 1.0), (0, 1.0)],
            "extorsion, elevation, abduction",
        ),
    ];
    println!("| muscle | abduction (°) | elevation (°) | intorsion (°) | Table 1 (primary, secondary, tertiary) | agrees with Table 1 |");
    println!("|---|---:|---:|---:|---|---|");
    for (i, m) in model.muscles.iter().enumerate() {
        let Some((r, l)) = single_muscle_action(&model, i, 1.0, 30)? else {
            return Err("model lacks the paper's coordinates".into());
        };
        let a = if is_right(&m.name) { r } else { l };
        let v = [a.abduction_deg, a.elevation_deg, a.intorsion_deg];
        let key = &m.name[1..];
        let (_, expect, words) = table1.iter().find(|t| t.0 == key).ok_or("unknown muscle")?;
        let verdict: Vec<String> = expect
            .iter()
            .zip(["primary", "secondary", "tertiary"])
            .filter(|((axis, _), _)| *axis < 3)
            .map(|((axis, sign), rank)| {
                if v[*axis] * sign > 0.0 {
                    format!("{rank} ✓")
                } else {
                    format!("{rank} ✗")
                }
            })
            .collect();
        println!(
            "| {} | {:+.2} | {:+.2} | {:+.2} | {} | {} |",
            m.name,
            v[0],
            v[1],
            v[2],
            words,
            verdict.join(", ")
        );
    }
    Ok(())
}
