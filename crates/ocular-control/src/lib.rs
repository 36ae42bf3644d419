//! Model-based control of the eye plant.
//!
//! * [`gaze_pose`]: the pose of both globes that fixates a target, with
//!   torsion by Listing's law (each eye rotated from its primary position
//!   about an axis perpendicular to its primary line of sight).
//! * [`StaticOptimizer`]: OpenSim-style static optimisation — at a pose at
//!   rest, the activations in [a_min, 1] that make the net moment on every
//!   globe zero at the least Σ aᵖ, from the plant's own forces (rigid
//!   tendons at zero fibre velocity, passive fibres, orbital tissue).
//! * [`FixationController`]: drives both eyes onto a target, each control
//!   step a static optimisation at a commanded turning speed, through the
//!   inverted activation dynamics.
//!
//! ```
//! use ocular_control::{gaze_pose, StaticOptimizer, Statics};
//! use glam::DVec3;
//!
//! let model = ocular_model::default_model()?;
//! // A target 1 m ahead of the right eye (+x), 5 cm up (+y), 10 cm
//! // towards the left eye's side (−z).
//! let mut rest = ocular_sim::Data::new(&model);
//! rest.refresh(&model);
//! let eye = rest.marker_position(&model, model.marker_index("REye").ok_or("no REye")?);
//! let pose = gaze_pose(&model, eye + DVec3::new(1.0, 0.05, -0.1))?;
//! let statics: Statics = StaticOptimizer::new(&model).solve(&pose.q)?;
//! assert!(statics.residual_nm.iter().all(|r| r.abs() < 1e-9));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod fixation;
mod listing;
mod statics;

pub use fixation::FixationController;
pub use listing::{gaze_pose, GazePose};
pub use statics::{StaticOptimizer, Statics};

/// What static optimisation and gaze poses can refuse.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// The model lacks what the computation needs.
    #[error("the model has no {0}")]
    Model(String),
    /// A pose of the wrong length or with non-finite angles.
    #[error("pose: {0}")]
    Pose(String),
    /// No pose fixates the target (behind an eye, or beyond the
    /// coordinates' ranges).
    #[error("no pose fixates the target: {0}")]
    Target(String),
    /// No activations in [a_min, 1] balance the moments at the pose.
    #[error("the moment about {coordinates} cannot be balanced by activations in [a_min, 1] at this pose (the muscles reach {range_nm:?} N·m there)")]
    Infeasible {
        /// The coordinate(s) whose moment cannot be balanced.
        coordinates: String,
        /// The range of that moment the muscles reach over their
        /// activation bounds, N·m (for one coordinate; empty when several
        /// are only jointly infeasible).
        range_nm: Vec<f64>,
    },
    /// The solver stopped without a solution.
    #[error("static optimisation: the solver stopped with {0}")]
    Solver(String),
    /// The plant refused a state.
    #[error(transparent)]
    Sim(#[from] ocular_sim::SimError),
}
