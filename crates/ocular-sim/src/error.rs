//! The simulation's error type.

use thiserror::Error;

/// Errors of a simulation step. The state is left as it was before the call.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum SimError {
    /// Wrong number of excitations.
    #[error("expected {expected} excitations, got {got}")]
    ExcitationCount {
        /// Muscles in the model.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// An excitation is NaN or infinite.
    #[error("excitation of {muscle} is not finite ({value})")]
    NonFiniteExcitation {
        /// Muscle name.
        muscle: String,
        /// The value.
        value: f64,
    },
    /// An excitation is outside the muscle's control range.
    #[error("excitation of {muscle} = {value} is outside [{min}, {max}]")]
    ExcitationOutOfRange {
        /// Muscle name.
        muscle: String,
        /// The value.
        value: f64,
        /// Lower bound.
        min: f64,
        /// Upper bound.
        max: f64,
    },
    /// The integration produced a non-finite state (e.g. a globe reached the
    /// Euler-angle singularity at 90° of its second rotation).
    #[error("state became non-finite at t = {time} s")]
    NonFiniteState {
        /// Time at the start of the failed step, s.
        time: f64,
    },
    /// A state vector of the wrong length.
    #[error("state has {got} values, expected {expected}")]
    StateLength {
        /// Length of this model's state.
        expected: usize,
        /// Length given.
        got: usize,
    },
    /// A step length that is not positive and finite.
    #[error("invalid step length {0} s")]
    InvalidStep(f64),
    /// No fibre length puts an elastic-tendon muscle in equilibrium
    /// ([`crate::Data::equilibrate_muscles`]); the state is unchanged.
    #[error("{muscle}: no fibre-tendon equilibrium (force error {error} N at fibre length {fiber_length} m)")]
    NoMuscleEquilibrium {
        /// Muscle name.
        muscle: String,
        /// Remaining force error, N.
        error: f64,
        /// Fibre length reached, m.
        fiber_length: f64,
    },
    /// A path table that cannot be built, or was built for another model.
    #[error("path table: {0}")]
    InvalidPathTable(String),
    /// An integrator spec that does not parse ([`crate::Integrator`]'s `FromStr`).
    #[error("integrator: {0}")]
    InvalidIntegrator(String),
    /// The adaptive integrator could not meet its tolerance.
    #[error("integrator step size fell below {h} s at t = {time} s")]
    StepTooSmall {
        /// Time at the start of the failed control step, s.
        time: f64,
        /// Step size reached, s.
        h: f64,
    },
}
