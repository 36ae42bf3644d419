//! [`Data`]: the state of one simulation and the workspace its steps use.

use std::sync::Arc;

use glam::{DMat3, DVec3};
use ocular_model::{Model, Transform};

use crate::error::SimError;
use crate::integrator::Integrator;
use crate::muscle::MuscleState;
use crate::parts::{independent_parts, Part};
use crate::path::{BodyKin, Node, PathState, SphereKin};
use crate::path_table::SharedPathTable;

/// Fibre-length error scale as a fraction of the tendon's toe stretch: the
/// fibre relaxes onto a stiff tendon, whose force follows its length closely.
const FIBRE_SCALE: f64 = 0.1;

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

/// What the step needs from a [`Model`] beyond the model itself, computed
/// once by [`Data::new`] and shared by the clones of that `Data`.
#[derive(Debug)]
pub(crate) struct Constants {
    /// Rotational degrees of freedom (3 per joint).
    pub(crate) n_dof: usize,
    /// State index of each muscle's fibre length (elastic tendons only).
    pub(crate) fiber_state: Vec<Option<usize>>,
    /// Per state: the adaptive integrator's weight of its error, the inverse
    /// of an absolute scale: 1 rad for angles, 1 rad/s for speeds, a tenth of
    /// the tendon's toe stretch for fibre lengths (whose errors matter on the
    /// tendon's scale, not the fibre's); 0 for activations, which the
    /// integrators take from their closed form.
    pub(crate) error_weight: Vec<f64>,
    /// State entries with a non-zero error weight.
    pub(crate) controlled: usize,
    /// Per joint: the joint frame M in the body frame (`body_to_m` inverted once).
    pub(crate) m_to_body: Vec<Transform>,
    /// Per joint: the moment of inertia about the pivot, kg·m², when it is
    /// the same about every axis (a globe); then ω̇ = τ / I, with no frame
    /// changes and no gyroscopic term.
    pub(crate) isotropic_inertia: Vec<Option<f64>>,
    /// The whole plant, then its independent parts if it has several
    /// ([`crate::parts`]).
    pub(crate) parts: Vec<Part>,
    /// Per joint: the joints that follow it by coupling constraints.
    pub(crate) followers: Vec<Vec<usize>>,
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
    /// Integrator used by [`crate::step`].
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
    pub(crate) state: Vec<f64>,
    pub(crate) excitation: Vec<f64>,
    /// What depends only on the model, shared by every clone.
    pub(crate) c: Arc<Constants>,
    // Per-evaluation caches (preallocated; the step allocates nothing).
    pub(crate) bodies: Vec<BodyKin>,
    pub(crate) spheres: Vec<SphereKin>,
    pub(crate) paths: Vec<PathState>,
    pub(crate) muscles: Vec<MuscleState>,
    pub(crate) nodes: Vec<Node>,
    pub(crate) torque: Vec<DVec3>,
    // Integrator scratch.
    pub(crate) k: [Vec<f64>; 7],
    /// Last accepted adaptive step size, s (first guess for the next interval).
    pub(crate) h_last: f64,
    pub(crate) tmp: Vec<f64>,
    /// The adaptive step's error estimate per state entry.
    pub(crate) err: Vec<f64>,
    pub(crate) start: Vec<f64>,
    /// Fixed steps: each muscle's activation at every half substep of the
    /// interval, muscle-major.
    pub(crate) activation_path: Vec<f64>,
    /// The fixed substep being taken, s (0 otherwise).
    pub(crate) fixed_substep: f64,
    /// The adaptive step being tried, s (0 otherwise).
    pub(crate) adaptive_step: f64,
    /// Whether a stage of the adaptive step being tried sampled a tissue
    /// ramp that the step crosses in a fraction of its length.
    pub(crate) ramp_sampled: bool,
    pub(crate) outputs_valid: bool,
    /// Per joint: (sin, cos) of its three angles at the current evaluation.
    pub(crate) joint_sin_cos: Vec<[(f64, f64); 3]>,
    /// Per CustomJoint: its velocity map at the current evaluation.
    pub(crate) joint_kin: Vec<crate::forward::JointKin>,
    /// Tabulated paths, when enabled ([`Data::set_path_table`]).
    pub(crate) path_table: Option<SharedPathTable>,
    /// Interpolated table values of the current evaluation.
    pub(crate) table_values: Vec<f32>,
    /// Per joint table: the current cell's slot masks and stencil.
    pub(crate) table_cells: Vec<crate::path_table::Stencil>,
    /// Whether `k[0]` holds the derivative at the current state (with the
    /// excitations of its time in the activation entries): the adaptive
    /// integrator's last stage, reused as the next control step's first.
    pub(crate) fsal_valid: bool,
    /// The state at the start of a control step taken part by part.
    pub(crate) step_start: Vec<f64>,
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
        default_state(model, n_dof, &fiber_state, &mut state);
        // Absolute scales: a relative part would loosen control exactly where
        // an eye spins fast near the Euler singularity and needs it most.
        let mut error_weight = vec![1.0; next];
        error_weight[2 * n_dof..2 * n_dof + nm].fill(0.0);
        for (i, m) in model.muscles.iter().enumerate() {
            if let Some(k) = fiber_state[i] {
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
        Self {
            time: 0.0,
            integrator: Integrator::default(),
            evaluations: 0.0,
            tabulated_paths: 0,
            steps_accepted: 0,
            steps_rejected: 0,
            excitation: model.muscles.iter().map(|m| m.default_activation).collect(),
            state,
            c: Arc::new(Constants {
                n_dof,
                fiber_state,
                controlled: error_weight.iter().filter(|&&w| w != 0.0).count(),
                error_weight,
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
                parts,
                followers: (0..model.joints.len())
                    .map(|j| {
                        (0..model.joints.len())
                            .filter(|&l| model.joints[l].follows == Some(j))
                            .collect()
                    })
                    .collect(),
            }),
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
            joint_sin_cos: vec![[(0.0, 1.0); 3]; model.joints.len()],
            joint_kin: vec![crate::forward::JointKin::default(); model.joints.len()],
            path_table: None,
            table_values: Vec::new(),
            table_cells: Vec::new(),
            fsal_valid: false,
            step_start: vec![0.0; n],
        }
    }

    /// Back to the state of [`Data::new`] (time 0, default coordinates,
    /// speeds and activations, counters zeroed), keeping the integrator, the
    /// path table and the workspace: what a new episode needs, without
    /// rebuilding what depends only on the model. `model` must be the one
    /// this `Data` was made for.
    pub fn reset(&mut self, model: &Model) -> Result<(), SimError> {
        let c = &self.c;
        let elastic = model
            .muscles
            .iter()
            .filter(|m| !m.ignore_tendon_compliance)
            .count();
        let len = 2 * model.dof_count() + model.muscles.len() + elastic;
        if model.dof_count() != c.n_dof
            || model.muscles.len() != self.excitation.len()
            || len != self.state.len()
        {
            return Err(SimError::StateLength {
                expected: self.state.len(),
                got: len,
            });
        }
        default_state(model, c.n_dof, &c.fiber_state, &mut self.state);
        // The paths remember their last wrap tangents (for a segment through
        // a sphere's centre); a new Data has none.
        self.paths.fill(PathState::default());
        for (e, m) in self.excitation.iter_mut().zip(&model.muscles) {
            *e = m.default_activation;
        }
        self.time = 0.0;
        self.evaluations = 0.0;
        self.tabulated_paths = 0;
        self.steps_accepted = 0;
        self.steps_rejected = 0;
        self.h_last = 0.0;
        self.outputs_valid = false;
        self.fsal_valid = false;
        Ok(())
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

    /// [`Data::save`] into `out`, reusing its buffers.
    pub fn save_into(&self, out: &mut DataState) {
        out.time = self.time;
        out.state.clone_from(&self.state);
        out.excitation.clone_from(&self.excitation);
        out.h_last = self.h_last;
    }

    /// Goes back to a state saved from this `Data` ([`Data::save_into`]) as it
    /// was, without checking it again (its excitations were valid when
    /// saved); only the lengths are checked. The output caches must be
    /// refreshed ([`Data::refresh`]) before they are read.
    pub fn rewind(&mut self, s: &DataState) -> Result<(), SimError> {
        if s.state.len() != self.state.len() || s.excitation.len() != self.excitation.len() {
            return Err(SimError::StateLength {
                expected: self.state.len(),
                got: s.state.len(),
            });
        }
        self.time = s.time;
        self.state.copy_from_slice(&s.state);
        self.excitation.copy_from_slice(&s.excitation);
        self.h_last = s.h_last;
        self.outputs_valid = false;
        self.fsal_valid = false;
        Ok(())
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
        &self.state[..self.c.n_dof]
    }

    /// Angular velocities of all joints in their parent frames, rad/s.
    pub fn u(&self) -> &[f64] {
        &self.state[self.c.n_dof..2 * self.c.n_dof]
    }

    /// Raw activation states.
    pub fn activation_state(&self) -> &[f64] {
        &self.state[2 * self.c.n_dof..2 * self.c.n_dof + self.excitation.len()]
    }

    /// Fibre-length state of muscle `i`, m (`None` for a rigid tendon, whose
    /// fibre length follows from the path).
    pub fn fiber_length_state(&self, i: usize) -> Option<f64> {
        self.c
            .fiber_state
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
    /// each value is finite and inside the muscle's [min(min_control, 0),
    /// max_control] ([.., 1] for a palsied muscle, whose excitation is held
    /// at 0: [`ocular_model::Muscle::palsied`]); on error nothing changes.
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
            // A palsied muscle takes the commands a healthy one would.
            let max = if m.palsied() { 1.0 } else { m.max_control };
            if v < m.min_control.min(0.0) || v > max {
                return Err(SimError::ExcitationOutOfRange {
                    muscle: m.name.clone(),
                    value: v,
                    min: m.min_control.min(0.0),
                    max,
                });
            }
        }
        for ((e, m), &v) in self.excitation.iter_mut().zip(&model.muscles).zip(u) {
            *e = if m.palsied() { 0.0 } else { v };
        }
        Ok(())
    }

    /// Value of coordinate `ci` (rad or m).
    pub fn coordinate_value(&self, model: &Model, ci: usize) -> f64 {
        let c = &model.coordinates[ci];
        c.dof.map_or(c.default_value, |d| self.state[d])
    }

    /// Speed of coordinate `ci` (rad/s or m/s); for the rotations of a
    /// FreeJoint or BallJoint this is the angular-velocity component, as in
    /// OpenSim; for a CustomJoint's coordinates it is q̇.
    pub fn coordinate_speed(&self, model: &Model, ci: usize) -> f64 {
        model.coordinates[ci]
            .dof
            .map_or(0.0, |d| self.state[self.c.n_dof + d])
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
}

/// The default state, as OpenSim's `initializeState()` gives it, into `state`
/// (laid out by `n_dof` and `fiber_state`).
fn default_state(model: &Model, n_dof: usize, fiber_state: &[Option<usize>], state: &mut [f64]) {
    state.fill(0.0);
    for c in &model.coordinates {
        if let Some(d) = c.dof {
            state[d] = c.default_value;
            state[n_dof + d] = c.default_speed;
        }
    }
    crate::forward::project_followers(model, n_dof, state);
    for (i, m) in model.muscles.iter().enumerate() {
        state[2 * n_dof + i] = m.default_activation;
        if let Some(k) = fiber_state[i] {
            // OpenSim's setFiberLength clamps to the minimum.
            state[k] = m.default_fiber_length.max(m.minimum_fiber_length);
        }
    }
}
