//! A model-based fixation controller: static optimisation at a commanded
//! turning speed, with the activation dynamics inverted.

use glam::DVec3;
use ocular_model::Model;
use ocular_sim::{activation_at, Data, CONTROL_STEP};

use crate::listing::rotation_vector;

use crate::{gaze_pose, ControlError, StaticOptimizer};

/// Drives both eyes onto a target through their twelve excitations.
///
/// Each control step, from the plant's state (angles q, speeds u,
/// activations):
/// 1. the goal pose fixating the target, with Listing's torsion
///    ([`gaze_pose`]);
/// 2. a commanded angular velocity per globe, u* = k·e, with e the rotation
///    vector from the current orientation to the goal's (in the joint's
///    parent frame), so that the gaze error decays with time constant 1/k;
/// 3. the least-effort activations a* that balance every moment at the
///    current pose while the globes turn at u* ([`StaticOptimizer::solve_moving`]:
///    the globes' inertia is tiny beside the muscles' and tissue's
///    velocity dependence, so balancing at u* makes them turn at about u*;
///    at the goal u* = 0 and a* is the static optimisation of the pose),
///    each globe on its own (its muscles pull on it alone): where no
///    activations reach its u*, its u* is halved until they do; where not
///    even holding still can be balanced (a target beyond the muscles'
///    reach, a palsied muscle), the activations in the bounds whose moments
///    come nearest, in least squares, to those u* asks for;
/// 4. the excitations whose activation dynamics bring each activation from
///    its current value to a* half way through the step (OpenSim's
///    first-order dynamics, solved exactly by [`activation_at`], inverted
///    by regula falsi).
#[derive(Debug, Clone)]
pub struct FixationController<'m> {
    model: &'m Model,
    statics: StaticOptimizer<'m>,
    gain: f64,
    control_step: f64,
}

impl<'m> FixationController<'m> {
    /// Speed gain k (1/s) by default: the gaze error's time constant is 1/k.
    pub const DEFAULT_GAIN: f64 = 100.0;

    /// The controller for `model` (the paper's markers and joints: see
    /// [`gaze_pose`]).
    pub fn new(model: &'m Model) -> Self {
        Self {
            model,
            statics: StaticOptimizer::new(model).with_moment_arms(true),
            gain: Self::DEFAULT_GAIN,
            control_step: CONTROL_STEP,
        }
    }

    /// For a plant stepped every `dt` seconds (the environment's
    /// `control_step`; default 10 ms): the activation dynamics are
    /// inverted over that step. With k·dt > 2 the loop would diverge, so
    /// the gain must stay below 2/dt.
    pub fn with_control_step(mut self, dt: f64) -> Result<Self, ControlError> {
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(ControlError::Pose(format!(
                "control step {dt} s: must be positive"
            )));
        }
        if self.gain * dt > 2.0 {
            return Err(ControlError::Pose(format!(
                "gain {} 1/s with a control step of {dt} s: k·dt must stay at most 2",
                self.gain
            )));
        }
        self.control_step = dt;
        Ok(self)
    }

    /// With speed gain `k`, 1/s (0 < k ≤ 200: a loop that reached u* at
    /// once would overshoot beyond k = 100 and diverge beyond 200 at the
    /// 10 ms control step).
    pub fn with_gain(mut self, k: f64) -> Result<Self, ControlError> {
        if !(k > 0.0 && k <= 200.0) {
            return Err(ControlError::Pose(format!(
                "gain {k}: must be in (0, 200] 1/s"
            )));
        }
        self.gain = k;
        Ok(self)
    }

    /// The excitations (model order, within each muscle's control bounds)
    /// to hold over the next control step of `data`'s plant so that both
    /// eyes fixate `target` (ground, m).
    pub fn excitations(&self, data: &Data, target: DVec3) -> Result<Vec<f64>, ControlError> {
        self.excitations_tracking(data, target, DVec3::ZERO)
    }

    /// [`Self::excitations`] for a target moving at `velocity` (ground,
    /// m/s): the commanded angular velocity adds the goal pose's own
    /// (Listing's torsion included), so that a target in smooth motion is
    /// followed without the k·e lag of v/k.
    pub fn excitations_tracking(
        &self,
        data: &Data,
        target: DVec3,
        velocity: DVec3,
    ) -> Result<Vec<f64>, ControlError> {
        let model = self.model;
        let nd = model.dof_count();
        if !velocity.is_finite() {
            return Err(ControlError::Target(
                "the target's velocity is not finite".into(),
            ));
        }
        // Aim where the target will be half way through the step, when the
        // activations reach the statics' values.
        let target = target + 0.5 * self.control_step * velocity;
        let goal = gaze_pose(model, target)?;
        // The goal's angular velocity, by a difference over 1 ms.
        const H: f64 = 1e-3;
        let ahead = if velocity == DVec3::ZERO {
            None
        } else {
            Some(gaze_pose(model, target + H * velocity)?)
        };
        if data.q().len() != nd || data.activation_state().len() != model.muscles.len() {
            return Err(ControlError::Pose(
                "the plant's data belongs to another model".into(),
            ));
        }
        let q = data.q().to_vec();
        let u = data.u().to_vec();
        if q.iter().chain(&u).any(|v| !v.is_finite()) {
            return Err(ControlError::Pose("the plant's state is not finite".into()));
        }
        let mut command = vec![0.0; nd];
        for joint in &model.joints {
            let b = joint.first_dof;
            let now = joint
                .body_pose(DVec3::new(q[b], q[b + 1], q[b + 2]))
                .rotation;
            let want = joint
                .body_pose(DVec3::new(goal.q[b], goal.q[b + 1], goal.q[b + 2]))
                .rotation;
            let e_ground = rotation_vector(want * now.transpose());
            let mut w_ground = self.gain * e_ground;
            if let Some(next) = &ahead {
                let later = joint
                    .body_pose(DVec3::new(next.q[b], next.q[b + 1], next.q[b + 2]))
                    .rotation;
                w_ground += rotation_vector(later * want.transpose()) / H;
            }
            let w = joint.ground_to_f.rotation.transpose() * w_ground;
            // The plant's speeds: ω_F for Euler angles, q̇ = H⁻¹·ω_F for a
            // CustomJoint; a follower's come from its leader's.
            let speeds = match (&joint.rotation, joint.follows) {
                (_, Some(_)) => DVec3::ZERO,
                (ocular_model::JointRotation::EulerXyz, None) => w,
                (ocular_model::JointRotation::Axes(axes), None) => {
                    let qj = DVec3::new(q[b], q[b + 1], q[b + 2]);
                    let h = axes.kinematics(qj).velocity_map(axes, DVec3::ZERO).0;
                    if h.determinant().abs() < 1e-9 {
                        return Err(ControlError::Pose(
                            "the joint's angles are singular (gimbal lock)".into(),
                        ));
                    }
                    h.inverse() * w
                }
            };
            command[b..b + 3].copy_from_slice(&speeds.to_array());
        }
        let mut probe = data.clone();
        let statics = self
            .statics
            .activations_per_globe(&mut probe, &q, &command)?;
        let bounds = self.statics.bounds()?;
        let now = data.activation_state();
        Ok(model
            .muscles
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let (lo, hi) = (m.min_control, m.max_control);
                let want = statics[i].clamp(bounds[i].0, bounds[i].1);
                excitation_for(m, now[i], want, 0.5 * self.control_step, lo, hi)
            })
            .collect())
    }
}

/// The excitation in [lo, hi] whose activation dynamics take `a0` to
/// `want` after `t` seconds (the nearest bound where none does). The
/// activation reached grows with the excitation, so the Illinois
/// variant of regula falsi on that bracket converges, to 10⁻¹² in
/// activation, in a handful of evaluations.
fn excitation_for(m: &ocular_model::Muscle, a0: f64, want: f64, t: f64, lo: f64, hi: f64) -> f64 {
    if m.ignore_activation_dynamics {
        return want.clamp(lo, hi);
    }
    let f = |e: f64| activation_at(m, a0, e, t) - want;
    let (mut a, mut b) = (lo, hi);
    let (mut fa, mut fb) = (f(a), f(b));
    if fa >= 0.0 {
        return lo;
    }
    if fb <= 0.0 {
        return hi;
    }
    let mut side = 0i8;
    for _ in 0..60 {
        let c = (a * fb - b * fa) / (fb - fa);
        let fc = f(c);
        if fc.abs() <= 1e-12 || (b - a) <= 1e-12 {
            return c;
        }
        if fc < 0.0 {
            a = c;
            fa = fc;
            if side == -1 {
                fb *= 0.5;
            }
            side = -1;
        } else {
            b = c;
            fb = fc;
            if side == 1 {
                fa *= 0.5;
            }
            side = 1;
        }
    }
    0.5 * (a + b)
}
