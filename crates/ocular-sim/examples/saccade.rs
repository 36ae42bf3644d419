//! A pulse-step saccade to the right: both eyes' agonists (right LR, left
//! MR) get a 40 ms pulse, then a lower step holds the new gaze; the
//! antagonists pause during the pulse. Prints both eyes' gaze every 10 ms:
//! the overshoot and the slow drift to the step's position are the plant's.
//!
//!     cargo run --release -p ocular-sim --example saccade

use ocular_sim::actions::eye_angles;
use ocular_sim::{step, Data, Model};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let model: Model = ocular_model::default_model()?;
    let idx = |name: &str| {
        model
            .muscle_index(name)
            .ok_or_else(|| format!("the model has no muscle {name}"))
    };
    let (agonists, antagonists) = ([idx("rLR")?, idx("lMR")?], [idx("rMR")?, idx("lLR")?]);
    let mut data = Data::new(&model);
    // Gaze to the right is the right eye's abduction and the left eye's adduction.
    println!("t (ms)  right eye: right (°)  up (°)   left eye: right (°)  up (°)");
    for k in 0..40 {
        // 10 ms of rest, a 40 ms pulse, then the step.
        let (agonist, antagonist) = match k {
            0 => (0.05, 0.05),
            1..=4 => (1.0, 0.0),
            _ => (0.35, 0.02),
        };
        let mut u = vec![0.05; model.muscles.len()];
        for i in agonists {
            u[i] = agonist;
        }
        for i in antagonists {
            u[i] = antagonist;
        }
        data.set_excitations(&model, &u)?;
        step(&model, &mut data)?;
        let (r, l) = eye_angles(&model, &data).ok_or("not the paper's coordinates")?;
        println!(
            "{:6.0}  {:20.2}  {:6.2}   {:19.2}  {:6.2}",
            data.time * 1e3,
            r.abduction_deg,
            r.elevation_deg,
            -l.abduction_deg,
            l.elevation_deg
        );
    }
    Ok(())
}
