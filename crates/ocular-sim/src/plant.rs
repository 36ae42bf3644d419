//! Data, the derivative evaluation and the integrator.

use glam::{DMat3, DVec3};
use ocular_model::{Model, MotionType, Transform};
use thiserror::Error;

use crate::muscle::{
    activation_at, activation_derivative, activation_path, effective_activation, elastic_tendon,
    rigid_tendon, static_equilibrium, MuscleState,
};
use crate::parts::{independent_parts, Part};
use crate::path::{
    accumulate_tension, compute_path, BodyKin, CoordValue, Node, PathState, SphereKin,
};
use crate::path_table::SharedPathTable;

/// The paper's control interval, s.
pub const CONTROL_STEP: f64 = 0.01;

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
    /// ([`Data::equilibrate_muscles`]); the state is unchanged.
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
    /// An integrator spec that does not parse ([`Integrator`]'s `FromStr`).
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

/// Tolerance of the default integrator ([`Integrator::Tsit5`]).
pub const DEFAULT_TOLERANCE: f64 = 1e-4;

/// Explicit integrators. Fixed-step ones split each control interval into
/// `substeps` equal steps, and hand an interval to the default integrator
/// when an eye starts or ends it within 20° of the Euler singularity or
/// turning more than 0.1 rad per substep; they take activations from their
/// closed-form solution ([`crate::activation_path`]), not from their
/// stages. The adaptive ones control the local error of the mechanical state
/// (activations come from the same closed form at every stage), 100× tighter
/// within 20° of the Euler pole, and reject a step whose stage samples a
/// tissue ramp that the step crosses in a fraction of its length. Fixed steps are for
/// rigid-tendon models: the fibre-length ODE of an elastic tendon is stiff
/// (`rk4:4` missed OpenSim by degrees on the elastic golden variants), so
/// a globe with an elastic-tendon muscle always runs with error control.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Integrator {
    /// Classic 4th-order Runge–Kutta (4 evaluations per substep).
    Rk4 {
        /// Substeps per control interval.
        substeps: u32,
    },
    /// RK4 with as few substeps as each eye's speed allows: `fewest` while
    /// the eye turns at most 0.1 rad per substep at both ends of the
    /// interval, more up to `most`, which is kept while the turn is at most
    /// 0.2 rad per substep; faster intervals go to the default integrator.
    /// Like every fixed-step method it paces each globe (each independent
    /// part of the plant) on its own. `rk4:2-3` takes 11.2 evaluations per
    /// bench-load step, against 16.1 for `rk4:3` and 18.1 for `rk4:4`, but
    /// misses the accuracy limits after a pass near the Euler pole (README,
    /// Accuracy / speed trade-off).
    Rk4Paced {
        /// Fewest substeps per control interval.
        fewest: u32,
        /// Most substeps per control interval.
        most: u32,
    },
    /// Kutta's 3rd-order method (3 evaluations per substep).
    Rk3 {
        /// Substeps per control interval.
        substeps: u32,
    },
    /// Dormand–Prince 5(4) with error control: the RMS over the mechanical
    /// state of each component's local error per step, divided by its scale,
    /// is kept below `tolerance`. The scales are absolute: 1 rad for angles,
    /// 1 rad/s for speeds, and a tenth of the tendon's toe stretch (m) for
    /// fibre lengths; activations are exact.
    Dp5 {
        /// Absolute local error tolerance, in units of each component's scale.
        tolerance: f64,
    },
    /// Tsitouras 5(4) (Tsitouras 2011, Comput Math Appl 62:770): the same
    /// seven-stage, first-same-as-last form and error control as [`Integrator::Dp5`],
    /// with coefficients chosen for a smaller principal error.
    Tsit5 {
        /// Absolute local error tolerance, in units of each component's scale.
        tolerance: f64,
    },
}

impl Default for Integrator {
    /// Tsitouras 5(4) at tolerance 1e-4. On the committed suite and the 48
    /// generated sequences (`tools/opensim_golden.py --family`) it stays
    /// within 0.05° RMS / 0.2° max / 1 % F_max of OpenSim, and within half
    /// that before any pass near the Euler pole, at this tolerance and at
    /// 0.6–1.25 times it, exact or tabulated (test
    /// `the_default_meets_the_limits_at_neighbouring_tolerances_too`).
    fn default() -> Self {
        Integrator::adaptive(DEFAULT_TOLERANCE)
    }
}

impl Integrator {
    /// The default method ([`Integrator::Tsit5`]) at another tolerance.
    pub fn adaptive(tolerance: f64) -> Self {
        Integrator::Tsit5 { tolerance }
    }

    /// The embedded pair and tolerance of an adaptive integrator.
    fn pair(&self) -> Option<(&'static Tableau, f64)> {
        match *self {
            Integrator::Dp5 { tolerance } => Some((&DOPRI5, tolerance)),
            Integrator::Tsit5 { tolerance } => Some((&TSIT5, tolerance)),
            Integrator::Rk4 { .. } | Integrator::Rk4Paced { .. } | Integrator::Rk3 { .. } => None,
        }
    }

    /// Fixed substep counts to try, fewest first, and the turn per substep
    /// (rad) allowed at the most.
    fn substeps(&self) -> (u32, u32, f64) {
        match *self {
            Integrator::Rk4 { substeps } | Integrator::Rk3 { substeps } => {
                (substeps.max(1), substeps.max(1), MAX_TURN)
            }
            Integrator::Rk4Paced { fewest, most } => {
                (fewest.max(1), most.max(fewest).max(1), PACED_MAX_TURN)
            }
            Integrator::Dp5 { .. } | Integrator::Tsit5 { .. } => (1, 1, MAX_TURN),
        }
    }
}

impl std::fmt::Display for Integrator {
    /// The spec that [`Integrator`]'s `FromStr` reads back.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Integrator::Rk4 { substeps } => write!(f, "rk4:{substeps}"),
            Integrator::Rk4Paced { fewest, most } => write!(f, "rk4:{fewest}-{most}"),
            Integrator::Rk3 { substeps } => write!(f, "rk3:{substeps}"),
            Integrator::Dp5 { tolerance } => write!(f, "dp5:{tolerance:e}"),
            Integrator::Tsit5 { tolerance } => write!(f, "tsit5:{tolerance:e}"),
        }
    }
}

/// Most substeps per control step an integrator spec may ask for: 10 µs
/// substeps, far finer than this plant needs (`rk4:6` is within 0.02° of
/// OpenSim); `rk4:1000000` would take about 9 s per control step (at the
/// README's 2.2 µs per exact evaluation).
pub const MAX_SUBSTEPS: u32 = 1000;

impl std::str::FromStr for Integrator {
    type Err = SimError;

    /// `default` (`tsit5:1e-4`), `tsit5:TOL`, `dp5:TOL` (absolute
    /// tolerance in (0, 1); 1e-6 without one), `rk4:N`, `rk3:N` (1 ≤ N ≤
    /// [`MAX_SUBSTEPS`] substeps per control step; 4 without one) or
    /// `rk4:M-N` ([`Integrator::Rk4Paced`], 1 ≤ M ≤ N ≤ [`MAX_SUBSTEPS`]).
    fn from_str(s: &str) -> Result<Self, SimError> {
        let bad = |why: &str| SimError::InvalidIntegrator(format!("'{s}': {why}"));
        if s == "default" {
            return Ok(Integrator::default());
        }
        let (name, arg) = s.split_once(':').unwrap_or((s, ""));
        let count = |v: &str| -> Result<u32, SimError> {
            match v.parse::<u32>() {
                Ok(n) if (1..=MAX_SUBSTEPS).contains(&n) => Ok(n),
                _ => Err(bad(&format!(
                    "substeps must be a whole number from 1 to {MAX_SUBSTEPS}"
                ))),
            }
        };
        match name {
            "rk4" if arg.contains('-') => {
                let (a, b) = arg.split_once('-').unwrap_or((arg, ""));
                let (fewest, most) = (count(a)?, count(b)?);
                if most < fewest {
                    return Err(bad("a substep range M-N needs M <= N"));
                }
                Ok(Integrator::Rk4Paced { fewest, most })
            }
            "rk4" | "rk3" => {
                let substeps = if arg.is_empty() { 4 } else { count(arg)? };
                Ok(if name == "rk4" {
                    Integrator::Rk4 { substeps }
                } else {
                    Integrator::Rk3 { substeps }
                })
            }
            "dp5" | "tsit5" => {
                let tolerance = if arg.is_empty() {
                    1e-6
                } else {
                    arg.parse::<f64>()
                        .map_err(|_| bad("the tolerance is not a number"))?
                };
                if !(tolerance > 0.0 && tolerance < 1.0) {
                    return Err(bad("the tolerance must be in (0, 1)"));
                }
                Ok(if name == "dp5" {
                    Integrator::Dp5 { tolerance }
                } else {
                    Integrator::Tsit5 { tolerance }
                })
            }
            _ => Err(bad(
                "unknown integrator (default, tsit5:TOL, dp5:TOL, rk4:N, rk4:M-N or rk3:N)",
            )),
        }
    }
}

/// The serialisable part of [`Data`]: enough to continue a simulation exactly.
#[derive(Debug, Clone, PartialEq)]
pub struct DataState {
    /// Time, s.
    pub time: f64,
    /// State vector [q, u, activation].
    pub state: Vec<f64>,
    /// Excitations held over the next step.
    pub excitation: Vec<f64>,
    /// The adaptive integrator's next first step size, s.
    pub h_last: f64,
}

/// Everything that changes during a simulation of one [`Model`].
///
/// State layout: `q` (3 per rotating joint, rad), `u` (3 per joint, rad/s,
/// angular velocity in the parent joint frame), `activation` (one per muscle,
/// the raw state; force uses it clamped to [a_min, 1]), then `fiber_length`
/// (m, one per elastic-tendon muscle, in muscle order; none for rigid ones).
#[derive(Debug, Clone)]
pub struct Data {
    /// Time, s.
    pub time: f64,
    /// Integrator used by [`step`].
    pub integrator: Integrator,
    /// Derivative evaluations so far, in whole-plant evaluations (for cost
    /// accounting): fixed steps evaluate each independent part of the plant
    /// on its own (see [`Integrator::Rk4Paced`]), counted as its share of
    /// the muscles.
    pub evaluations: f64,
    /// Muscle paths evaluated from the path table so far (the rest of
    /// `evaluations × muscles` used the exact geometry).
    pub tabulated_paths: u64,
    /// Adaptive steps accepted so far.
    pub steps_accepted: u64,
    /// Adaptive steps rejected so far.
    pub steps_rejected: u64,
    state: Vec<f64>,
    excitation: Vec<f64>,
    n_dof: usize,
    /// State index of each muscle's fibre length (elastic tendons only).
    fiber_state: Vec<Option<usize>>,
    /// Per state: the adaptive integrator's weight of its error, the inverse
    /// of an absolute scale: 1 rad for angles, 1 rad/s for speeds, a tenth of
    /// the tendon's toe stretch for fibre lengths (whose errors matter on the
    /// tendon's scale, not the fibre's); 0 for activations, which the
    /// integrators take from their closed form.
    error_weight: Vec<f64>,
    /// State entries with a non-zero error weight.
    controlled: usize,
    // Per-evaluation caches (preallocated; the step allocates nothing).
    bodies: Vec<BodyKin>,
    spheres: Vec<SphereKin>,
    paths: Vec<PathState>,
    muscles: Vec<MuscleState>,
    nodes: Vec<Node>,
    torque: Vec<DVec3>,
    // Integrator scratch.
    k: [Vec<f64>; 7],
    /// Last accepted adaptive step size, s (first guess for the next interval).
    h_last: f64,
    tmp: Vec<f64>,
    /// The adaptive step's error estimate per state entry.
    err: Vec<f64>,
    start: Vec<f64>,
    /// Fixed steps: each muscle's activation at every half substep of the
    /// interval, muscle-major.
    activation_path: Vec<f64>,
    /// The fixed substep being taken, s (0 otherwise).
    fixed_substep: f64,
    /// The adaptive step being tried, s (0 otherwise).
    adaptive_step: f64,
    /// Whether a stage of the adaptive step being tried sampled a tissue
    /// ramp that the step crosses in a fraction of its length.
    ramp_sampled: bool,
    outputs_valid: bool,
    /// Per joint: the joint frame M in the body frame (`body_to_m` inverted once).
    m_to_body: Vec<Transform>,
    /// Per joint: the moment of inertia about the pivot, kg·m², when it is
    /// the same about every axis (a globe); then ω̇ = τ / I, with no frame
    /// changes and no gyroscopic term.
    isotropic_inertia: Vec<Option<f64>>,
    /// Per joint: (sin, cos) of its three angles at the current evaluation.
    joint_sin_cos: Vec<[(f64, f64); 3]>,
    /// Tabulated paths, when enabled ([`Data::set_path_table`]).
    path_table: Option<SharedPathTable>,
    /// Interpolated table values of the current evaluation.
    table_values: Vec<f32>,
    /// Per joint table: the current cell's slot masks and stencil.
    table_cells: Vec<crate::path_table::Stencil>,
    /// Whether `k[0]` holds the derivative at the current state (with the
    /// excitations of its time in the activation entries): the adaptive
    /// integrator's last stage, reused as the next control step's first.
    fsal_valid: bool,
    /// The whole plant, then its independent parts if it has several
    /// ([`crate::parts`]).
    parts: Vec<Part>,
    /// The state at the start of a control step taken part by part.
    step_start: Vec<f64>,
}

impl Data {
    /// The default state, as OpenSim's `initializeState()` gives it: default
    /// coordinate values, default speeds, each muscle's `default_activation`;
    /// excitations start at the default activations.
    pub fn new(model: &Model) -> Self {
        let n_dof = model.dof_count();
        let nm = model.muscles.len();
        let mut fiber_state = Vec::with_capacity(nm);
        let mut next = 2 * n_dof + nm;
        for m in &model.muscles {
            if m.ignore_tendon_compliance {
                fiber_state.push(None);
            } else {
                fiber_state.push(Some(next));
                next += 1;
            }
        }
        let mut state = vec![0.0; next];
        // Absolute scales: a relative part would loosen control exactly where
        // an eye spins fast near the Euler singularity and needs it most.
        let mut error_weight = vec![1.0; next];
        error_weight[2 * n_dof..2 * n_dof + nm].fill(0.0);
        for c in &model.coordinates {
            if let Some(d) = c.dof {
                state[d] = c.default_value;
                state[n_dof + d] = c.default_speed;
            }
        }
        for (i, m) in model.muscles.iter().enumerate() {
            state[2 * n_dof + i] = m.default_activation;
            if let Some(k) = fiber_state[i] {
                // OpenSim's setFiberLength clamps to the minimum.
                state[k] = m.default_fiber_length.max(m.minimum_fiber_length);
                let toe = m.tendon_force_length.domain().1 - 1.0;
                error_weight[k] = 1.0 / (FIBRE_SCALE * toe * m.tendon_slack_length).max(1e-12);
            }
        }
        let n = state.len();
        let parts = independent_parts(model, &fiber_state);
        let max_nodes = model
            .muscles
            .iter()
            .map(|m| m.path.points.len() + 2)
            .max()
            .unwrap_or(2);
        let d = Self {
            time: 0.0,
            integrator: Integrator::default(),
            evaluations: 0.0,
            tabulated_paths: 0,
            steps_accepted: 0,
            steps_rejected: 0,
            excitation: model.muscles.iter().map(|m| m.default_activation).collect(),
            state,
            n_dof,
            fiber_state,
            controlled: error_weight.iter().filter(|&&w| w != 0.0).count(),
            error_weight,
            bodies: BodyKin::initial(model),
            spheres: Vec::with_capacity(model.wrap_spheres.len()),
            paths: vec![PathState::default(); nm],
            muscles: vec![MuscleState::default(); nm],
            nodes: Vec::with_capacity(max_nodes),
            torque: vec![DVec3::ZERO; model.joints.len()],
            k: std::array::from_fn(|_| vec![0.0; n]),
            h_last: 0.0,
            tmp: vec![0.0; n],
            err: vec![0.0; n],
            start: vec![0.0; n],
            activation_path: Vec::new(),
            fixed_substep: 0.0,
            adaptive_step: 0.0,
            ramp_sampled: false,
            outputs_valid: false,
            m_to_body: model.joints.iter().map(|j| j.body_to_m.inverse()).collect(),
            isotropic_inertia: model
                .joints
                .iter()
                .map(|j| {
                    let i = j.pivot_inertia;
                    let k = i.x_axis.x;
                    (k > 0.0 && i == DMat3::from_diagonal(DVec3::splat(k))).then_some(k)
                })
                .collect(),
            joint_sin_cos: vec![[(0.0, 1.0); 3]; model.joints.len()],
            path_table: None,
            table_values: Vec::new(),
            table_cells: Vec::new(),
            fsal_valid: false,
            parts,
            step_start: vec![0.0; n],
        };
        d
    }

    /// Saves what is needed to continue this simulation exactly.
    pub fn save(&self) -> DataState {
        DataState {
            time: self.time,
            state: self.state.clone(),
            excitation: self.excitation.clone(),
            h_last: self.h_last,
        }
    }

    /// Restores a [`DataState`] saved from a `Data` of the same model.
    pub fn load(&mut self, model: &Model, s: &DataState) -> Result<(), SimError> {
        if !(s.time.is_finite() && s.h_last.is_finite() && s.h_last >= 0.0) {
            return Err(SimError::NonFiniteState { time: s.time });
        }
        self.set_state(&s.state)?;
        self.set_excitations(model, &s.excitation)?;
        self.time = s.time;
        self.h_last = s.h_last;
        Ok(())
    }

    /// Uses tabulated paths ([`crate::PathTable`]) in every later evaluation,
    /// or the exact geometry again with `None`. The table must have been
    /// built for `model`.
    pub fn set_path_table(
        &mut self,
        model: &Model,
        table: Option<SharedPathTable>,
    ) -> Result<(), SimError> {
        if let Some(t) = &table {
            if !t.fits(model) {
                return Err(SimError::InvalidPathTable(
                    "built for a different model".into(),
                ));
            }
            self.table_values = vec![0.0; t.scratch_len];
            self.table_cells = vec![Default::default(); t.joints.len()];
        }
        self.path_table = table;
        self.outputs_valid = false;
        self.fsal_valid = false;
        Ok(())
    }

    /// Uses `paths` in every later evaluation (a table comes from
    /// [`crate::PathTable::shared`]).
    pub fn set_paths(&mut self, model: &Model, paths: crate::Paths) -> Result<(), SimError> {
        let table = paths.table(model)?;
        self.set_path_table(model, table)
    }

    /// The path table in use, if any.
    pub fn path_table(&self) -> Option<&SharedPathTable> {
        self.path_table.as_ref()
    }

    /// The full state vector [q, u, activation].
    pub fn state(&self) -> &[f64] {
        &self.state
    }

    /// Overwrites the full state vector (same layout as [`Data::state`]).
    pub fn set_state(&mut self, state: &[f64]) -> Result<(), SimError> {
        if state.len() != self.state.len() {
            return Err(SimError::StateLength {
                expected: self.state.len(),
                got: state.len(),
            });
        }
        if state.iter().any(|v| !v.is_finite()) {
            return Err(SimError::NonFiniteState { time: self.time });
        }
        self.state.copy_from_slice(state);
        self.outputs_valid = false;
        self.fsal_valid = false;
        Ok(())
    }

    /// Rotation angles of all joints, rad (3 per joint).
    pub fn q(&self) -> &[f64] {
        &self.state[..self.n_dof]
    }

    /// Angular velocities of all joints in their parent frames, rad/s.
    pub fn u(&self) -> &[f64] {
        &self.state[self.n_dof..2 * self.n_dof]
    }

    /// Raw activation states.
    pub fn activation_state(&self) -> &[f64] {
        &self.state[2 * self.n_dof..2 * self.n_dof + self.excitation.len()]
    }

    /// Fibre-length state of muscle `i`, m (`None` for a rigid tendon, whose
    /// fibre length follows from the path).
    pub fn fiber_length_state(&self, i: usize) -> Option<f64> {
        self.fiber_state
            .get(i)
            .copied()
            .flatten()
            .map(|k| self.state[k])
    }

    /// Current excitations.
    pub fn excitations(&self) -> &[f64] {
        &self.excitation
    }

    /// Sets the excitations held over the next step. Checks the count, that
    /// each value is finite and inside the muscle's [min_control, max_control];
    /// on error nothing changes.
    pub fn set_excitations(&mut self, model: &Model, u: &[f64]) -> Result<(), SimError> {
        if u.len() != model.muscles.len() {
            return Err(SimError::ExcitationCount {
                expected: model.muscles.len(),
                got: u.len(),
            });
        }
        for (m, &v) in model.muscles.iter().zip(u) {
            if !v.is_finite() {
                return Err(SimError::NonFiniteExcitation {
                    muscle: m.name.clone(),
                    value: v,
                });
            }
            if v < m.min_control.min(0.0) || v > m.max_control {
                return Err(SimError::ExcitationOutOfRange {
                    muscle: m.name.clone(),
                    value: v,
                    min: m.min_control.min(0.0),
                    max: m.max_control,
                });
            }
        }
        self.excitation.copy_from_slice(u);
        Ok(())
    }

    /// Value of coordinate `ci` (rad or m).
    pub fn coordinate_value(&self, model: &Model, ci: usize) -> f64 {
        let c = &model.coordinates[ci];
        c.dof.map_or(c.default_value, |d| self.state[d])
    }

    /// Speed of coordinate `ci` (rad/s or m/s); for joint rotations this is the
    /// angular-velocity component, as in OpenSim.
    pub fn coordinate_speed(&self, model: &Model, ci: usize) -> f64 {
        model.coordinates[ci]
            .dof
            .map_or(0.0, |d| self.state[self.n_dof + d])
    }

    /// Brings the output caches (paths, muscles, body poses) up to the current state.
    pub fn refresh(&mut self, model: &Model) {
        if !self.outputs_valid {
            let mut s = std::mem::take(&mut self.tmp);
            s.copy_from_slice(&self.state);
            let mut deriv = std::mem::take(&mut self.k[0]);
            evaluate(model, self, &s, &mut deriv, WHOLE);
            self.tmp = s;
            self.k[0] = deriv;
            self.outputs_valid = true;
            self.fsal_valid = true;
        }
    }

    /// The state derivative at the current state and excitations, in the
    /// layout of [`Data::state`] (rad/s, rad/s², 1/s). Also refreshes the
    /// output caches.
    pub fn state_derivative(&mut self, model: &Model) -> Vec<f64> {
        let s = self.state.clone();
        let mut out = vec![0.0; s.len()];
        evaluate(model, self, &s, &mut out, WHOLE);
        self.outputs_valid = true;
        out
    }

    /// Sets every elastic-tendon muscle's fibre length to its static
    /// equilibrium at the current pose and activation, as OpenSim's
    /// `Model::equilibrateMuscles` does (osim-rl calls it at each reset; the
    /// default state of [`Data::new`] is `initializeState()`'s, before it).
    /// Rigid-tendon muscles are untouched. On error nothing changes.
    pub fn equilibrate_muscles(&mut self, model: &Model) -> Result<(), SimError> {
        if self.fiber_state.iter().all(Option::is_none) {
            return Ok(());
        }
        self.outputs_valid = false;
        self.refresh(model);
        let nd = self.n_dof;
        let mut found = Vec::new();
        for (i, m) in model.muscles.iter().enumerate() {
            let Some(k) = self.fiber_state[i] else {
                continue;
            };
            let a = effective_activation(m, self.state[2 * nd + i], self.excitation[i]);
            match static_equilibrium(m, self.paths[i].length, a) {
                Ok(lf) => found.push((k, lf)),
                Err(e) => {
                    return Err(SimError::NoMuscleEquilibrium {
                        muscle: m.name.clone(),
                        error: e.error,
                        fiber_length: e.fiber_length,
                    })
                }
            }
        }
        for (k, lf) in found {
            self.state[k] = lf;
        }
        self.outputs_valid = false;
        self.fsal_valid = false;
        Ok(())
    }

    /// Path state of muscle `i` (call [`Data::refresh`] first).
    pub fn path(&self, i: usize) -> &PathState {
        &self.paths[i]
    }

    /// Muscle state of muscle `i` (call [`Data::refresh`] first).
    pub fn muscle(&self, i: usize) -> &MuscleState {
        &self.muscles[i]
    }

    /// Ground position of marker `i`, m (call [`Data::refresh`] first).
    pub fn marker_position(&self, model: &Model, i: usize) -> DVec3 {
        let mk = &model.markers[i];
        self.bodies[mk.body].point(mk.location)
    }

    /// Pose of body `i` in ground: (rotation, origin) (call [`Data::refresh`] first).
    pub fn body_pose(&self, i: usize) -> (DMat3, DVec3) {
        (self.bodies[i].rotation, self.bodies[i].origin)
    }

    /// Generalised force on every DoF per newton of tension in muscle `i`'s
    /// path, as the plant applies it (m, i.e. N·m/N): the moment arms. Entry
    /// `3j + k` is about axis k of joint j's parent frame.
    pub fn moment_arms(&mut self, model: &Model, i: usize) -> Vec<f64> {
        self.refresh(model);
        let nd = self.n_dof;
        let q = self.state[..nd].to_vec();
        let u = self.state[nd..2 * nd].to_vec();
        let coord = |ci: usize| coordinate_at(model, &q, &u, ci);
        let mut nodes = Vec::new();
        let mut path = self.paths[i].clone();
        let spheres: Vec<SphereKin> = (0..model.wrap_spheres.len())
            .map(|k| SphereKin::new(model, k, &self.bodies))
            .collect();
        compute_path(
            model,
            i,
            &self.bodies,
            &spheres,
            &coord,
            &mut nodes,
            &mut path,
        );
        let mut out = vec![0.0; nd];
        let mut torque = vec![DVec3::ZERO; model.joints.len()];
        let mut gen = vec![0.0; nd];
        accumulate_tension(model, &self.bodies, &nodes, 1.0, &mut torque, &mut gen);
        for (j, joint) in model.joints.iter().enumerate() {
            let t = joint.ground_to_f.rotation.transpose() * torque[j];
            for k in 0..3 {
                out[3 * j + k] = t[k] + gen[3 * j + k];
            }
        }
        out
    }
}

/// Value and speed of coordinate `ci` for state slices `q`, `u` (locked
/// coordinates sit at their default value with zero speed).
#[inline]
fn coordinate_at(model: &Model, q: &[f64], u: &[f64], ci: usize) -> CoordValue {
    let c = &model.coordinates[ci];
    match c.dof {
        Some(k) => CoordValue { q: q[k], u: u[k] },
        None => CoordValue {
            q: c.default_value,
            u: 0.0,
        },
    }
}

/// Smooth step from y0 at x0 to y1 at x1 (Simbody's quintic `Function::Step`).
#[inline]
fn smooth_step(y0: f64, y1: f64, x0: f64, x1: f64, x: f64) -> f64 {
    if x <= x0 {
        return y0;
    }
    if x >= x1 {
        return y1;
    }
    let t = (x - x0) / (x1 - x0);
    y0 + (y1 - y0) * t * t * t * (10.0 + t * (6.0 * t - 15.0))
}

/// Index of the whole plant in `Data::parts`.
const WHOLE: usize = 0;

/// Evaluates the state derivative at `s` of part `part` of the plant
/// (`WHOLE` or one of its independent parts), filling the caches of `d` for
/// that part. Another part's entries of `out` are zero.
fn evaluate(model: &Model, d: &mut Data, s: &[f64], out: &mut [f64], part: usize) {
    let parts = std::mem::take(&mut d.parts);
    evaluate_part(model, d, s, out, &parts[part], part == WHOLE);
    d.parts = parts;
}

/// [`evaluate`] of part `p` (`whole`: the whole plant, with no part masks
/// in its loops).
#[inline(always)]
fn evaluate_part(model: &Model, d: &mut Data, s: &[f64], out: &mut [f64], p: &Part, whole: bool) {
    if whole {
        evaluate_masked::<true>(model, d, s, out, p);
    } else {
        evaluate_masked::<false>(model, d, s, out, p);
    }
}

/// [`evaluate_part`] (`WHOLE`: `p` is the whole plant). Out of line:
/// inlined into each integrator stage, the code grew and its callees were
/// no longer inlined (+7 % instructions per step).
#[inline(never)]
fn evaluate_masked<const WHOLE: bool>(
    model: &Model,
    d: &mut Data,
    s: &[f64],
    out: &mut [f64],
    p: &Part,
) {
    d.evaluations += p.weight;
    let nd = d.n_dof;
    let (q, rest) = s.split_at(nd);
    let (u, act) = rest.split_at(nd);
    let act = &act[..model.muscles.len()];
    if !WHOLE {
        out.fill(0.0);
    }

    // Stage 1: body kinematics (as RotatingJoint::body_pose, keeping the
    // sines and cosines for q̇ = N(q)·ω below).
    for (j, joint) in model.joints.iter().enumerate() {
        if !WHOLE && !p.joint[j] {
            continue;
        }
        let b = 3 * j;
        let sc = [q[b].sin_cos(), q[b + 1].sin_cos(), q[b + 2].sin_cos()];
        d.joint_sin_cos[j] = sc;
        let (rx, ry, rz) = (sc[0], sc[1], sc[2]);
        let rotation = DMat3::from_cols(
            DVec3::X,
            DVec3::new(0.0, rx.1, rx.0),
            DVec3::new(0.0, -rx.0, rx.1),
        ) * DMat3::from_cols(
            DVec3::new(ry.1, 0.0, -ry.0),
            DVec3::Y,
            DVec3::new(ry.0, 0.0, ry.1),
        ) * DMat3::from_cols(
            DVec3::new(rz.1, rz.0, 0.0),
            DVec3::new(-rz.0, rz.1, 0.0),
            DVec3::Z,
        );
        let x_fm = Transform {
            rotation,
            translation: joint.locked_translation,
        };
        let pose = joint.ground_to_f.compose(&x_fm).compose(&d.m_to_body[j]);
        let omega = joint.ground_to_f.rotation * DVec3::new(u[b], u[b + 1], u[b + 2]);
        d.bodies[joint.body] = BodyKin {
            rotation: pose.rotation,
            origin: pose.translation,
            omega,
            pivot: joint.center(),
            joint: Some(j),
        };
        d.torque[j] = DVec3::ZERO;
    }
    let coord = |ci: usize| coordinate_at(model, q, u, ci);
    // Generalised forces on DoFs, accumulated in out[nd..] before the solve.
    for g in out[nd..2 * nd].iter_mut() {
        *g = 0.0;
    }

    // Sphere poses are computed when the first exact path needs them.
    d.spheres.clear();

    let table = d.path_table.as_deref();
    if let Some(t) = table {
        for (ti, jt) in t.joints.iter().enumerate() {
            let b = jt.first_dof;
            if !WHOLE && !p.joint[b / 3] {
                continue;
            }
            let off = t.offset[ti];
            let cell = &mut d.table_cells[ti];
            if !jt.interpolate(
                [q[b], q[b + 1], q[b + 2]],
                &mut d.table_values[off..off + jt.stride],
                cell,
            ) {
                cell.smooth = 0;
            }
        }
    }

    // Fixed steps take each stage's activations from the closed form
    // (`fixed_interval`), so activation rates would only be overwritten.
    let activation_rates = d.fixed_substep == 0.0;

    // Stages 2–4: paths, muscles, forces.
    let bodies = &d.bodies;
    let torque = &mut d.torque;
    for (i, m) in model.muscles.iter().enumerate() {
        if !WHOLE && !p.muscle[i] {
            continue;
        }
        let tabulated = table.and_then(|t| {
            let (ti, s) = t.slot[i]?;
            let cell = &d.table_cells[ti];
            (cell.smooth >> s & 1 == 1).then(|| {
                let jt = &t.joints[ti];
                let (v, wrapped) = if cell.branched >> s & 1 == 1 {
                    jt.branch_values(s, cell)
                } else {
                    let v = jt.unpack(s, &d.table_values[t.offset[ti]..]);
                    (v, cell.wrapped >> s & 1 == 1)
                };
                (jt.first_dof, v, wrapped)
            })
        });
        if let Some((b, v, wrapped)) = tabulated {
            d.tabulated_paths += 1;
            let path = &mut d.paths[i];
            path.length = v[0];
            path.speed = v[1] * u[b] + v[2] * u[b + 1] + v[3] * u[b + 2];
            path.wrapped = wrapped;
        } else {
            if d.spheres.is_empty() {
                for k in 0..model.wrap_spheres.len() {
                    d.spheres.push(SphereKin::new(model, k, bodies));
                }
            }
            compute_path(
                model,
                i,
                bodies,
                &d.spheres,
                &coord,
                &mut d.nodes,
                &mut d.paths[i],
            );
        }
        let a = effective_activation(m, act[i], d.excitation[i]);
        let ms = match (d.fiber_state[i], &m.force_velocity_inverse) {
            (Some(k), Some(fv_inv)) => {
                let ms = elastic_tendon(m, fv_inv, d.paths[i].length, a, s[k]);
                out[k] = ms.fiber_velocity;
                ms
            }
            _ => rigid_tendon(m, d.paths[i].length, d.paths[i].speed, a),
        };
        d.muscles[i] = ms;
        out[2 * nd + i] = if activation_rates {
            activation_derivative(m, act[i], d.excitation[i])
        } else {
            0.0
        };
        if let Some((b, v, _)) = tabulated {
            let t = ms.tendon_force;
            out[nd + b] += t * v[4];
            out[nd + b + 1] += t * v[5];
            out[nd + b + 2] += t * v[6];
        } else if ms.tendon_force != 0.0 {
            accumulate_tension(
                model,
                bodies,
                &d.nodes,
                ms.tendon_force,
                torque,
                &mut out[nd..2 * nd],
            );
        }
    }

    // Passive tissue (CoordinateLimitForce).
    for (f, lf) in model.limit_forces.iter().enumerate() {
        if !WHOLE && !p.limit_force[f] {
            continue;
        }
        let c = &model.coordinates[lf.coordinate];
        let Some(k) = c.dof else { continue };
        let (qv, qd) = (q[k], u[k]);
        let mut k_up = smooth_step(
            0.0,
            lf.upper_stiffness,
            lf.upper_limit,
            lf.upper_limit + lf.transition,
            qv,
        );
        let mut k_low = smooth_step(
            lf.lower_stiffness,
            0.0,
            lf.lower_limit - lf.transition,
            lf.lower_limit,
            qv,
        );
        // A fixed step cannot sample a stiffness ramp that the coordinate
        // crosses within a fraction of a substep (the paper's tissue ramps
        // over 0.01° on both sides of 0°, with no damping between): a stage
        // landing in it stands for a third of the substep, and missed the
        // damping by up to 30°/s of globe speed (random_iid). The ramp's far
        // side stands for it instead. That omits the crossing's own effect,
        // damping missing over one ramp width (a globe speed change of
        // d·transition/I, 1.4°/s here), which beyond three ramp widths per
        // substep is smaller than a mid stage's sampling error.
        // An adaptive step rejects such a sample instead: its error
        // estimate weighs a stage up to 61 times less than its solution does
        // (Tsit5's third stage), so it did not see one (0.09° in one
        // control step at a torsion crossing).
        let inside = (k_up > 0.0 && k_up < lf.upper_stiffness)
            || (k_low > 0.0 && k_low < lf.lower_stiffness);
        if inside && qd.abs() * d.adaptive_step > RAMP_WIDTHS * lf.transition {
            d.ramp_sampled = true;
        }
        if qd.abs() * d.fixed_substep > RAMP_WIDTHS * lf.transition {
            if k_up > 0.0 && k_up < lf.upper_stiffness {
                k_up = lf.upper_stiffness;
            }
            if k_low > 0.0 && k_low < lf.lower_stiffness {
                k_low = lf.lower_stiffness;
            }
        }
        let f_up = -k_up * (qv - lf.upper_limit);
        let f_low = k_low * (lf.lower_limit - qv);
        let f_damp = -lf.damping * (k_up / lf.upper_stiffness + k_low / lf.lower_stiffness) * qd;
        out[nd + k] += f_up + f_low + f_damp;
        debug_assert_eq!(c.motion_type, MotionType::Rotational);
    }

    // Stage 5: accelerations and kinematic derivatives.
    for (j, joint) in model.joints.iter().enumerate() {
        if !WHOLE && !p.joint[j] {
            continue;
        }
        let b = 3 * j;
        let kb = &d.bodies[joint.body];
        let r_gf = joint.ground_to_f.rotation;
        let mut tau_g = torque[j];
        if joint.pivot_to_com != DVec3::ZERO {
            let body = &model.bodies[joint.body];
            tau_g += (kb.rotation * joint.pivot_to_com).cross(model.gravity * body.mass);
        }
        let gen = DVec3::new(out[nd + b], out[nd + b + 1], out[nd + b + 2]);
        let tau_f = r_gf.transpose() * tau_g + gen;
        let w = DVec3::new(u[b], u[b + 1], u[b + 2]);
        let wdot = match d.isotropic_inertia[j] {
            Some(i) => tau_f / i,
            None => {
                let r_fb = r_gf.transpose() * kb.rotation;
                let i_f = r_fb * joint.pivot_inertia * r_fb.transpose();
                i_f.inverse() * (tau_f - w.cross(i_f * w))
            }
        };
        out[nd + b] = wdot.x;
        out[nd + b + 1] = wdot.y;
        out[nd + b + 2] = wdot.z;
        // q̇ = N(q)·ω for body-fixed X-Y-Z angles, ω in the parent frame.
        let [(s1, c1), (s2, c2), _] = d.joint_sin_cos[j];
        let q3dot = (-s1 * w.y + c1 * w.z) / c2;
        out[b] = w.x - s2 * q3dot;
        out[b + 1] = c1 * w.y + s1 * w.z;
        out[b + 2] = q3dot;
    }
}

/// Advances `data` by one control interval ([`CONTROL_STEP`]) with its
/// current excitations held constant.
pub fn step(model: &Model, data: &mut Data) -> Result<(), SimError> {
    step_for(model, data, CONTROL_STEP)
}

/// Advances `data` by `dt` seconds with its current excitations held constant.
/// On error the state is unchanged.
pub fn step_for(model: &Model, data: &mut Data, dt: f64) -> Result<(), SimError> {
    if !(dt.is_finite() && dt > 0.0) {
        return Err(SimError::InvalidStep(dt));
    }
    if let Some((tableau, tolerance)) = data.integrator.pair() {
        step_adaptive(model, data, dt, tableau, tolerance, WHOLE)?;
        data.time += dt;
        return Ok(());
    }
    let mut start = std::mem::take(&mut data.step_start);
    start.copy_from_slice(&data.state);
    let result = step_fixed(model, data, dt, &start);
    if result.is_err() {
        data.state.copy_from_slice(&start);
        data.outputs_valid = false;
        data.fsal_valid = false;
    } else {
        data.time += dt;
    }
    data.step_start = start;
    result
}

/// One control interval in fixed substeps from state `start`, each
/// independent part (each globe) at its own pace: the fewest substeps its
/// turn rate allows at both ends, or error control where none does. Parts
/// that start out alike run as one plant, which gives each part the same
/// bits as running it alone (they share no force), at the cost of one
/// evaluation instead of several. Alone, each part would read half the data
/// per evaluation (simulated L1 misses −38 %), but that ran ×0.972 under
/// `rk4:2-3` (docs/speed-history.md, session 16).
fn step_fixed(model: &Model, data: &mut Data, dt: f64, start: &[f64]) -> Result<(), SimError> {
    let (fewest, most, top_turn) = data.integrator.substeps();
    let turn = |steps: u32| if steps < most { MAX_TURN } else { top_turn };
    let nd = data.n_dof;
    // The first substep count from `from` that part `p` admits at the start.
    // A stiff fibre ODE is error-controlled throughout: fixed substeps missed
    // OpenSim by degrees on the elastic golden variants.
    let first = |data: &Data, p: usize, from: u32| {
        let part = &data.parts[p];
        if part.elastic {
            return None;
        }
        (from..=most).find(|&s| !near_singular(start, nd, &part.joints, dt / s as f64, turn(s)))
    };
    let singles = if data.parts.len() > 1 {
        1..data.parts.len()
    } else {
        WHOLE..WHOLE + 1
    };
    let mut joint_pass = None;
    if singles.len() > 1 {
        let s0 = first(data, singles.start, fewest);
        if s0.is_some() && singles.clone().all(|p| first(data, p, fewest) == s0) {
            joint_pass = s0;
        }
    }
    if let Some(steps) = joint_pass {
        fixed_interval(model, data, dt, steps, WHOLE);
    }
    for p in singles {
        let mut from = fewest;
        if let Some(steps) = joint_pass {
            // A later part's pass leaves this part's entries as they are.
            if part_ok(data, p, dt / steps as f64, turn(steps)) {
                continue;
            }
            restore(data, p, start);
            from = steps + 1;
        }
        loop {
            let Some(steps) = first(data, p, from) else {
                // Fixed steps cannot follow q̇ ~ 1/cos q₂ near the Euler-angle
                // singularity, nor a tumbling eye: this part's interval runs
                // with error control.
                hand_over(model, data, dt, p)?;
                break;
            };
            fixed_interval(model, data, dt, steps, p);
            if part_ok(data, p, dt / steps as f64, turn(steps)) {
                break;
            }
            restore(data, p, start);
            from = steps + 1;
        }
    }
    // Caches describe the last trial state; rebuild them for the kept one.
    data.outputs_valid = false;
    Ok(())
}

/// Whether part `p` of the state ended a fixed interval finite, away from
/// the singularity and turning at most `turn` rad per substep of `h` s.
fn part_ok(data: &Data, p: usize, h: f64, turn: f64) -> bool {
    let part = &data.parts[p];
    part.states.iter().all(|&i| data.state[i].is_finite())
        && !near_singular(&data.state, data.n_dof, &part.joints, h, turn)
}

/// Puts part `p` of the state back to `start`.
fn restore(data: &mut Data, p: usize, start: &[f64]) {
    for &i in &data.parts[p].states {
        data.state[i] = start[i];
    }
}

/// One control interval of `part` in `steps` fixed substeps, in place (the
/// other parts' entries stay as they are).
fn fixed_interval(model: &Model, data: &mut Data, dt: f64, steps: u32, part: usize) {
    let n = data.state.len();
    let nd = data.n_dof;
    let nm = model.muscles.len();
    data.fsal_valid = false;
    let h = dt / steps as f64;
    let parts = std::mem::take(&mut data.parts);
    let (p, whole) = (&parts[part], part == WHOLE);
    let muscles = &p.muscles;
    // Activations at every half substep, solved exactly: the stages then
    // integrate the rest of the state with activation as a known input.
    let points = 2 * steps as usize + 1;
    let mut path = std::mem::take(&mut data.activation_path);
    path.resize(points * nm, 0.0);
    for &i in muscles {
        let muscle_path = &mut path[i * points..(i + 1) * points];
        let a0 = data.state[2 * nd + i];
        muscle_path[0] = a0;
        let m = &model.muscles[i];
        activation_path(m, a0, data.excitation[i], 0.5 * h, &mut muscle_path[1..]);
    }
    let at = |y: &mut [f64], j: usize| {
        for &i in muscles {
            y[2 * nd + i] = path[i * points + j];
        }
    };
    let mut y = std::mem::take(&mut data.tmp);
    let mut k = std::mem::take(&mut data.k);
    let mut x = std::mem::take(&mut data.state);
    data.fixed_substep = h;
    for sub in 0..steps as usize {
        let (mid, end) = (2 * sub + 1, 2 * sub + 2);
        match data.integrator {
            Integrator::Rk4 { .. } | Integrator::Rk4Paced { .. } => {
                // Whole-vector updates over zipped slices, which the compiler
                // vectorises (indexing four vectors at once it did not).
                let stage = |y: &mut [f64], x: &[f64], c: f64, k: &[f64]| {
                    for ((yv, xv), kv) in y.iter_mut().zip(x).zip(k) {
                        *yv = xv + c * kv;
                    }
                };
                evaluate_part(model, data, &x, &mut k[0], p, whole);
                stage(&mut y, &x, 0.5 * h, &k[0]);
                at(&mut y, mid);
                evaluate_part(model, data, &y, &mut k[1], p, whole);
                stage(&mut y, &x, 0.5 * h, &k[1]);
                at(&mut y, mid);
                evaluate_part(model, data, &y, &mut k[2], p, whole);
                stage(&mut y, &x, h, &k[2]);
                at(&mut y, end);
                evaluate_part(model, data, &y, &mut k[3], p, whole);
                let [k0, k1, k2, k3, ..] = &k;
                for ((((xv, a), b), c), d) in x.iter_mut().zip(k0).zip(k1).zip(k2).zip(k3) {
                    *xv += h / 6.0 * (a + 2.0 * b + 2.0 * c + d);
                }
            }
            Integrator::Dp5 { .. } | Integrator::Tsit5 { .. } => {
                unreachable!("adaptive integrators do not take fixed steps")
            }
            Integrator::Rk3 { .. } => {
                evaluate_part(model, data, &x, &mut k[0], p, whole);
                for i in 0..n {
                    y[i] = x[i] + 0.5 * h * k[0][i];
                }
                at(&mut y, mid);
                evaluate_part(model, data, &y, &mut k[1], p, whole);
                for i in 0..n {
                    y[i] = x[i] - h * k[0][i] + 2.0 * h * k[1][i];
                }
                at(&mut y, end);
                evaluate_part(model, data, &y, &mut k[2], p, whole);
                for i in 0..n {
                    x[i] += h / 6.0 * (k[0][i] + 4.0 * k[1][i] + k[2][i]);
                }
            }
        }
        at(&mut x, end);
    }
    data.activation_path = path;
    data.k = k;
    data.tmp = y;
    data.fixed_substep = 0.0;
    data.parts = parts;
    data.state = x;
}

/// Fibre-length error scale as a fraction of the tendon's toe stretch: the
/// fibre relaxes onto a stiff tendon, whose force follows its length closely.
const FIBRE_SCALE: f64 = 0.1;

/// |cos q₂| below which fixed-step integration hands over (q₂ ≈ 70°).
const SINGULAR_COS: f64 = 0.342;

/// Largest turn per fixed substep, rad, before the interval hands over: an
/// eye tumbling through the singularity spins at thousands of °/s, and fixed
/// steps there feed energy into it until it runs away.
const MAX_TURN: f64 = 0.1;

/// The same for the most substeps of [`Integrator::Rk4Paced`], rad: with
/// exact activations (before the tissue-ramp stepping) `rk4:3` met the limits
/// up to 0.3 rad on the golden suite; fewer substeps did not beyond 0.1 rad
/// (`rk4:2` reached 0.28° at 0.15).
const PACED_MAX_TURN: f64 = 0.2;

/// Ramp widths per fixed substep above which a tissue ramp is stepped over
/// (see the passive tissue in `evaluate`).
const RAMP_WIDTHS: f64 = 3.0;

/// Whether in state `x` one of `joints` is within 20° of the singularity or
/// turns faster than `turn` rad per step of `h` s.
fn near_singular(x: &[f64], n_dof: usize, joints: &[usize], h: f64, turn: f64) -> bool {
    joints.iter().any(|&j| {
        x[3 * j + 1].cos().abs() < SINGULAR_COS
            || x[n_dof + 3 * j..n_dof + 3 * j + 3]
                .iter()
                .any(|w| w.abs() * h > turn)
    })
}

/// A seven-stage, first-same-as-last embedded pair of order 5(4): stage
/// rows `a` (the last is the 5th-order weights) and error weights `e`
/// (5th- minus 4th-order weights).
struct Tableau {
    a: [[f64; 6]; 6],
    e: [f64; 7],
}

/// Dormand–Prince 5(4) (Dormand & Prince 1980).
const DOPRI5: Tableau = Tableau {
    a: [
        [1.0 / 5.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
        [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
        [
            19372.0 / 6561.0,
            -25360.0 / 2187.0,
            64448.0 / 6561.0,
            -212.0 / 729.0,
            0.0,
            0.0,
        ],
        [
            9017.0 / 3168.0,
            -355.0 / 33.0,
            46732.0 / 5247.0,
            49.0 / 176.0,
            -5103.0 / 18656.0,
            0.0,
        ],
        [
            35.0 / 384.0,
            0.0,
            500.0 / 1113.0,
            125.0 / 192.0,
            -2187.0 / 6784.0,
            11.0 / 84.0,
        ],
    ],
    e: [
        71.0 / 57600.0,
        0.0,
        -71.0 / 16695.0,
        71.0 / 1920.0,
        -17253.0 / 339200.0,
        22.0 / 525.0,
        -1.0 / 40.0,
    ],
};

/// Tsitouras 5(4) (Tsitouras 2011, table 1).
const TSIT5: Tableau = Tableau {
    a: [
        [0.161, 0.0, 0.0, 0.0, 0.0, 0.0],
        [-0.008480655492356989, 0.335480655492357, 0.0, 0.0, 0.0, 0.0],
        [
            2.8971530571054935,
            -6.359448489975075,
            4.3622954328695815,
            0.0,
            0.0,
            0.0,
        ],
        [
            5.325864828439257,
            -11.748883564062828,
            7.4955393428898365,
            -0.09249506636175525,
            0.0,
            0.0,
        ],
        [
            5.86145544294642,
            -12.92096931784711,
            8.159367898576159,
            -0.071584973281401,
            -0.028269050394068383,
            0.0,
        ],
        [
            0.09646076681806523,
            0.01,
            0.4798896504144996,
            1.379008574103742,
            -3.290069515436081,
            2.324710524099774,
        ],
    ],
    e: [
        -0.001780011052225777,
        -0.0008164344596567469,
        0.007880878010261995,
        -0.1447110071732629,
        0.5823571654525552,
        -0.45808210592918697,
        1.0 / 66.0,
    ],
};

const MAX_ADAPTIVE_STEPS: usize = 100_000;

/// The adaptive tolerance's factor while a globe is within 20° of the Euler
/// pole (|cos q₂| < [`SINGULAR_COS`]).
const POLE_TOLERANCE_FACTOR: f64 = 0.01;

/// An interval that fixed steps hand over runs under the default integrator.
fn hand_over(model: &Model, data: &mut Data, dt: f64, part: usize) -> Result<(), SimError> {
    let (tableau, tolerance) = Integrator::default()
        .pair()
        .unwrap_or((&TSIT5, DEFAULT_TOLERANCE));
    step_adaptive(model, data, dt, tableau, tolerance, part)
}

/// One control interval of `part` with error control (its own entries'
/// RMS error), leaving the other parts' state as it is. The caller advances
/// the time.
fn step_adaptive(
    model: &Model,
    data: &mut Data,
    dt: f64,
    tableau: &Tableau,
    tol0: f64,
    part: usize,
) -> Result<(), SimError> {
    let parts = std::mem::take(&mut data.parts);
    let p = &parts[part];
    let whole = part == WHOLE;

    let mut k = std::mem::take(&mut data.k);
    let mut y = std::mem::take(&mut data.tmp);
    let mut x = std::mem::take(&mut data.state);
    let mut start = std::mem::take(&mut data.start);
    start.copy_from_slice(&x);
    let mut t = 0.0;
    let mut h = if data.h_last > 0.0 {
        data.h_last.min(dt)
    } else {
        dt / 4.0
    };
    let h_min = dt * 1e-9;
    let nd = data.n_dof;
    // k[0] holds f(x) at the current point (first-same-as-last afterwards).
    // A new control step changes only the excitations, which only the
    // activation derivatives read — unless a muscle's force takes them directly.
    // (A part's k[0] would hold the other parts' derivatives: not reused.)
    if whole && data.fsal_valid && model.muscles.iter().all(|m| !m.ignore_activation_dynamics) {
        let nd = data.n_dof;
        for (i, m) in model.muscles.iter().enumerate() {
            k[0][2 * nd + i] = activation_derivative(m, x[2 * nd + i], data.excitation[i]);
        }
    } else {
        evaluate_part(model, data, &x, &mut k[0], p, whole);
    }
    let mut result = Ok(());
    let mut count = 0;
    while t < dt {
        count += 1;
        if count > MAX_ADAPTIVE_STEPS || h < h_min {
            result = Err(SimError::StepTooSmall { time: data.time, h });
            break;
        }
        // Equal steps to the end of the interval, none longer than proposed:
        // no short last step wasting a stage set.
        let rest = dt - t;
        h = rest / (rest / h * (1.0 - 1e-9)).ceil().max(1.0);
        let last = t + h >= dt * (1.0 - 1e-12);
        if last {
            h = rest;
        }
        // Near the Euler pole the pulleys follow angles that are undefined at
        // it, and a passage amplifies every error made before and during it:
        // a globe there is held to a tighter tolerance.
        let tol = if near_singular(&x, nd, &p.joints, h, f64::INFINITY) {
            tol0 * POLE_TOLERANCE_FACTOR
        } else {
            tol0
        };
        // Stage by stage over whole vectors (the compiler vectorises these;
        // the sums keep the order of the scalar Σ_j a_j k_j, same bits).
        data.adaptive_step = h;
        data.ramp_sampled = false;
        for (s, a) in tableau.a.iter().enumerate() {
            y.iter_mut().for_each(|v| *v = 0.0);
            for (aj, kj) in a.iter().zip(k.iter()).take(s + 1) {
                for (v, kv) in y.iter_mut().zip(kj) {
                    *v += aj * kv;
                }
            }
            for (v, xv) in y.iter_mut().zip(&x) {
                *v = xv + h * *v;
            }
            // Activations from their closed form at the stage's time (the
            // last row's weights sum to one: the step's end).
            let c: f64 = a.iter().sum();
            for &i in &p.muscles {
                let m = &model.muscles[i];
                y[2 * nd + i] = activation_at(m, start[2 * nd + i], data.excitation[i], t + c * h);
            }
            evaluate_part(model, data, &y, &mut k[s + 1], p, whole);
        }
        data.adaptive_step = 0.0;
        let ramp_sampled = std::mem::take(&mut data.ramp_sampled);
        // y is now the 5th-order solution; estimate the error.
        let est = &mut data.err;
        est.iter_mut().for_each(|v| *v = 0.0);
        for (ej, kj) in tableau.e.iter().zip(k.iter()) {
            for (v, kv) in est.iter_mut().zip(kj) {
                *v += ej * kv;
            }
        }
        // Activations are exact: the error is that of the mechanical
        // state (and fibre lengths), entries whose scale is not zero.
        let mut err = 0.0;
        let mut finite = true;
        if whole {
            for ((e, w), yv) in est.iter().zip(&data.error_weight).zip(&y) {
                let r = h * e * w / tol;
                if !r.is_finite() || !yv.is_finite() {
                    finite = false;
                }
                err += r * r;
            }
        } else {
            for &i in &p.states {
                let r = h * est[i] * data.error_weight[i] / tol;
                if !r.is_finite() || !y[i].is_finite() {
                    finite = false;
                }
                err += r * r;
            }
        }
        // A part's error is measured as the whole plant's would be with the
        // other parts exact: the RMS over every controlled entry of the plant
        // (over the part's own, random_walk's tumbling eye took another step
        // sequence and ended 0.13° off under `rk4:3`, against 0.035°).
        let err = (err / data.controlled as f64).sqrt();
        if finite && err <= 1.0 && !ramp_sampled {
            data.steps_accepted += 1;
            t = if last { dt } else { t + h };
            x.copy_from_slice(&y);
            k.swap(0, 6);
            let grow = if err == 0.0 {
                5.0
            } else {
                (0.9 * err.powf(-0.2)).clamp(0.2, 5.0)
            };
            if !last {
                h *= grow;
            }
            data.h_last = if last { (h * grow).min(dt) } else { h };
        } else {
            data.steps_rejected += 1;
            let shrink = if !finite {
                0.25
            } else if ramp_sampled && err <= 1.0 {
                // Moves the stages off the ramp, or shrinks the step until
                // it resolves the ramp.
                0.5
            } else {
                (0.9 * err.powf(-0.2)).clamp(0.1, 0.9)
            };
            h *= shrink;
        }
    }
    data.k = k;
    data.tmp = y;
    data.parts = parts;
    data.outputs_valid = false;
    match result {
        Ok(()) => {
            data.state = x;
            data.start = start;
            data.fsal_valid = whole;
            Ok(())
        }
        Err(e) => {
            data.state = start;
            data.start = x;
            data.fsal_valid = false;
            Err(e)
        }
    }
}
