//! Simulation of an ocular [`Model`]: the mutable [`Data`] and the step.
//!
//! `step(&Model, &mut Data)` advances one control interval with the
//! excitations held constant (zero-order hold), integrating
//!
//! * q̇ = N(q)·u — body-fixed X-Y-Z angles q of each globe, angular velocity u
//!   in the parent joint frame (OpenSim's FreeJoint/BallJoint with Euler angles);
//! * I·u̇ = τ − u × I·u — muscle, passive-tissue and gravity moments about the
//!   globe centre;
//! * ȧ = f(u, a) — OpenSim's first-order activation dynamics.
//!
//! Each evaluation runs in stages: body kinematics → paths (moving points,
//! sphere wrapping, length and lengthening speed) → muscles → forces →
//! accelerations. Muscle forces reach the bodies as OpenSim applies them:
//! point forces where the path crosses between bodies, plus a generalised
//! force on the coordinate that drives each moving path point.
//!
//! ```
//! use ocular_sim::{step, Data, Model};
//!
//! let model: Model = ocular_model::default_model()?;
//! let mut data = Data::new(&model);
//! // The right lateral rectus fully on, the rest at 0.05, for 0.1 s.
//! let mut u = vec![0.05; model.muscles.len()];
//! u[model.muscle_index("rLR").expect("the paper's model has rLR")] = 1.0;
//! data.set_excitations(&model, &u)?;
//! for _ in 0..10 {
//!     step(&model, &mut data)?;
//! }
//! let (right, _left) = ocular_sim::actions::eye_angles(&model, &data).expect("paper model");
//! assert!(right.abduction_deg > 1.0, "the right eye turns out");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

/// serde for a setting as its spec string (`"rk4:4"`, `"table:25"`):
/// `Display` out, `FromStr` in, as a config file writes it.
macro_rules! serde_as_spec {
    ($t:ty) => {
        impl serde::Serialize for $t {
            fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                s.collect_str(self)
            }
        }

        impl<'de> serde::Deserialize<'de> for $t {
            fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                let spec = String::deserialize(d)?;
                spec.parse().map_err(serde::de::Error::custom)
            }
        }
    };
}

pub mod actions;
mod adaptive;
mod data;
mod error;
mod fixed;
mod forward;
mod integrator;
pub mod load;
mod muscle;
pub mod output;
mod parts;
mod path;
mod path_table;
mod step;
pub mod variant;
pub mod wrap;

pub use data::{Data, DataState};
pub use error::SimError;
pub use integrator::{Integrator, DEFAULT_TOLERANCE, MAX_SUBSTEPS};
pub use muscle::{activation_at, activation_path, MuscleState};
pub use path::PathState;
pub use path_table::{PathTable, Paths, SharedPathTable};
pub use step::{step, step_for, CONTROL_STEP};

pub use ocular_model::Model;
