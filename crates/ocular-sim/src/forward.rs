//! The forward dynamics: the state derivative of the plant, evaluated in
//! stages (body kinematics → paths → muscles → tissue → accelerations).

use std::sync::Arc;

use glam::{DMat3, DVec3};
use ocular_model::{JointRotation, Model, MotionType, Transform};

use crate::data::Data;
use crate::error::SimError;
use crate::muscle::{
    activation_derivative, effective_activation, elastic_tendon, rigid_tendon, static_equilibrium,
};
use crate::parts::Part;
use crate::path::{accumulate_tension, compute_path, BodyKin, CoordValue, SphereKin};

impl Data {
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
        if self.c.fiber_state.iter().all(Option::is_none) {
            return Ok(());
        }
        self.outputs_valid = false;
        self.refresh(model);
        let nd = self.c.n_dof;
        let mut found = Vec::new();
        for (i, m) in model.muscles.iter().enumerate() {
            let Some(k) = self.c.fiber_state[i] else {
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

    /// Generalised force on every DoF per newton of tension in muscle `i`'s
    /// path, as the plant applies it (m, i.e. N·m/N): the moment arms. Entry
    /// `3j + k` is about axis k of joint j's parent frame.
    pub fn moment_arms(&mut self, model: &Model, i: usize) -> Vec<f64> {
        self.refresh(model);
        let nd = self.c.n_dof;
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
        let moment_f = |l: usize| model.joints[l].ground_to_f.rotation.transpose() * torque[l];
        for (j, joint) in model.joints.iter().enumerate() {
            let t = match (&joint.rotation, joint.follows) {
                (JointRotation::EulerXyz, _) => {
                    let t = moment_f(j);
                    DVec3::new(t.x + gen[3 * j], t.y + gen[3 * j + 1], t.z + gen[3 * j + 2])
                }
                // A follower's forces act on its leader's speeds.
                (JointRotation::Axes(_), Some(_)) => DVec3::ZERO,
                (JointRotation::Axes(_), None) => leader_force(self, j, moment_f, |l| {
                    DVec3::new(gen[3 * l], gen[3 * l + 1], gen[3 * l + 2])
                }),
            };
            out[3 * j..3 * j + 3].copy_from_slice(&t.to_array());
        }
        out
    }

    /// The net generalised force on every DoF at the current state and
    /// excitations, what accelerates the plant (zero where it is balanced):
    /// for a FreeJoint or BallJoint I·u̇ + u × I·u about its parent frame's
    /// axes (N·m); for a CustomJoint M·u̇ plus the inertial force, in the
    /// reduced coordinates of it and its followers (a follower's entries
    /// are 0). Also refreshes the output caches.
    pub fn net_generalized_forces(&mut self, model: &Model) -> Vec<f64> {
        let d = self.state_derivative(model);
        let nd = self.c.n_dof;
        let u = &self.state[nd..2 * nd];
        let mut tau = vec![0.0; nd];
        for (j, joint) in model.joints.iter().enumerate() {
            let b = joint.first_dof;
            let udot = DVec3::new(d[nd + b], d[nd + b + 1], d[nd + b + 2]);
            let t = match (&joint.rotation, joint.follows) {
                (JointRotation::EulerXyz, _) => {
                    let r_fb =
                        joint.ground_to_f.rotation.transpose() * self.bodies[joint.body].rotation;
                    let inertia = r_fb * joint.pivot_inertia * r_fb.transpose();
                    let w = DVec3::new(u[b], u[b + 1], u[b + 2]);
                    inertia * udot + w.cross(inertia * w)
                }
                (JointRotation::Axes(_), Some(_)) => DVec3::ZERO,
                (JointRotation::Axes(_), None) => {
                    let (m, inertial) = reduced_inertia(model, self, j);
                    m * udot + inertial
                }
            };
            tau[b..b + 3].copy_from_slice(&t.to_array());
        }
        tau
    }

    /// Every muscle's moment arms (model order; each as in
    /// [`Data::moment_arms`]) as the plant applies them at the current
    /// state: the path table's values where the table gives that muscle's
    /// path, the exact geometry's elsewhere. With a path table the plant's
    /// moment of muscle `i` is then exactly its tendon force times entry
    /// `i`, which [`Data::moment_arms`] (always exact) matches only to the
    /// table's interpolation error.
    pub fn applied_moment_arms(&mut self, model: &Model) -> Vec<Vec<f64>> {
        self.refresh(model);
        let nd = self.c.n_dof;
        let table = self.path_table.clone();
        (0..model.muscles.len())
            .map(|i| {
                let tabulated = table.as_deref().and_then(|t| {
                    let (ti, s) = t.slot[i]?;
                    let cell = &self.table_cells[ti];
                    (cell.smooth >> s & 1 == 1).then(|| {
                        let jt = &t.joints[ti];
                        let v = if cell.branched >> s & 1 == 1 {
                            jt.branch_values(s, cell).0
                        } else {
                            jt.unpack(s, &self.table_values[t.offset[ti]..])
                        };
                        (jt.first_dof, v)
                    })
                });
                match tabulated {
                    Some((b, v)) => {
                        let mut out = vec![0.0; nd];
                        out[b..b + 3].copy_from_slice(&v[4..7]);
                        out
                    }
                    None => self.moment_arms(model, i),
                }
            })
            .collect()
    }
}

/// Value and speed of coordinate `ci` for state slices `q`, `u` (locked
/// coordinates sit at their default value with zero speed).
#[inline]
pub(crate) fn coordinate_at(model: &Model, q: &[f64], u: &[f64], ci: usize) -> CoordValue {
    let c = &model.coordinates[ci];
    if let Some(cp) = &c.coupling {
        let x = coordinate_at(model, q, u, cp.independent);
        let (v, slope) = cp.function.value_and_derivative(x.q, x.q);
        return CoordValue {
            q: cp.scale * v,
            u: cp.scale * slope * x.u,
        };
    }
    match c.dof {
        Some(k) => CoordValue { q: q[k], u: u[k] },
        None => CoordValue {
            q: c.default_value,
            u: 0.0,
        },
    }
}

/// A CustomJoint's coordinates and velocity map at one evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct JointKin {
    /// Coordinates (rad) and their speeds (rad/s).
    pub q: DVec3,
    pub u: DVec3,
    /// ω_F = h·u and ω̇_F = h·u̇ + bias.
    pub h: DMat3,
    pub bias: DVec3,
    /// A follower's coupling: u = p·u_leader, u̇ = p·u̇_leader + p_bias.
    pub p: DMat3,
    pub p_bias: DVec3,
}

impl Default for JointKin {
    fn default() -> Self {
        Self {
            q: DVec3::ZERO,
            u: DVec3::ZERO,
            h: DMat3::IDENTITY,
            bias: DVec3::ZERO,
            p: DMat3::ZERO,
            p_bias: DVec3::ZERO,
        }
    }
}

/// Sets each following joint's coordinates and speeds from its leader's
/// (the coupling constraints hold exactly: OpenSim's projection onto the
/// constraint manifold, which the reduced dynamics never leave).
pub(crate) fn project_followers(model: &Model, nd: usize, state: &mut [f64]) {
    for joint in model.joints.iter().filter(|j| j.follows.is_some()) {
        for &ci in &joint.rotation_coords {
            let c = &model.coordinates[ci];
            let (Some(d), Some(cp)) = (c.dof, &c.coupling) else {
                continue;
            };
            let Some(k) = model.coordinates[cp.independent].dof else {
                continue;
            };
            let (v, slope) = cp.function.value_and_derivative(state[k], state[k]);
            state[d] = cp.scale * v;
            state[nd + d] = cp.scale * slope * state[nd + k];
        }
    }
}

/// A follower's coordinates, speeds, P and p (see [`JointKin`]) from its
/// leader's state.
fn follower_coordinates(
    model: &Model,
    joint: &ocular_model::RotatingJoint,
    q: &[f64],
    u: &[f64],
) -> (DVec3, DVec3, DMat3, DVec3) {
    let (mut qj, mut uj, mut pb) = (DVec3::ZERO, DVec3::ZERO, DVec3::ZERO);
    let mut p = DMat3::ZERO;
    for (k, &ci) in joint.rotation_coords.iter().enumerate() {
        let Some(cp) = &model.coordinates[ci].coupling else {
            continue;
        };
        let ind = &model.coordinates[cp.independent];
        let Some(d) = ind.dof else { continue };
        let (x, xd) = (q[d], u[d]);
        let (v, slope) = cp.function.value_and_derivative(x, x);
        qj[k] = cp.scale * v;
        uj[k] = cp.scale * slope * xd;
        pb[k] = cp.scale * cp.function.second_derivative(x) * xd * xd;
        // Row k of P: column `ind.axis` (the leader's local coordinate).
        let col = p.col_mut(ind.axis);
        col[k] = cp.scale * slope;
    }
    (qj, uj, p, pb)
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
pub(crate) const WHOLE: usize = 0;

/// Evaluates the state derivative at `s` of part `part` of the plant
/// (`WHOLE` or one of its independent parts), filling the caches of `d` for
/// that part. Another part's entries of `out` are zero.
pub(crate) fn evaluate(model: &Model, d: &mut Data, s: &[f64], out: &mut [f64], part: usize) {
    let c = Arc::clone(&d.c);
    let parts = &c.parts;
    evaluate_part(model, d, s, out, &parts[part], part == WHOLE);
}

/// [`evaluate`] of part `p` (`whole`: the whole plant, with no part masks
/// in its loops).
#[inline(always)]
pub(crate) fn evaluate_part(
    model: &Model,
    d: &mut Data,
    s: &[f64],
    out: &mut [f64],
    p: &Part,
    whole: bool,
) {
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
    let nd = d.c.n_dof;
    let (q, rest) = s.split_at(nd);
    let u = &rest[..nd];
    if !WHOLE {
        out.fill(0.0);
    }
    kinematics::<WHOLE>(model, d, q, u, p);
    // Generalised forces on DoFs, accumulated in out[nd..] before the solve.
    for g in out[nd..2 * nd].iter_mut() {
        *g = 0.0;
    }
    interpolate_paths::<WHOLE>(d, q, p);
    muscles::<WHOLE>(model, d, s, out, p);
    tissue::<WHOLE>(model, d, q, u, out, p);
    expression_forces::<WHOLE>(model, d, q, u, out, p);
    accelerations::<WHOLE>(model, d, u, out, p);
}

/// Stage 1: body kinematics (as RotatingJoint::body_pose, keeping the sines
/// and cosines for q̇ = N(q)·ω in [`accelerations`]).
#[inline(always)]
fn kinematics<const WHOLE: bool>(model: &Model, d: &mut Data, q: &[f64], u: &[f64], p: &Part) {
    for (j, joint) in model.joints.iter().enumerate() {
        if !WHOLE && !p.joint[j] {
            continue;
        }
        let b = 3 * j;
        if let JointRotation::Axes(axes) = &joint.rotation {
            let (qj, uj, pm, pb) = match joint.follows {
                Some(_) => follower_coordinates(model, joint, q, u),
                None => (
                    DVec3::new(q[b], q[b + 1], q[b + 2]),
                    DVec3::new(u[b], u[b + 1], u[b + 2]),
                    DMat3::ZERO,
                    DVec3::ZERO,
                ),
            };
            let ak = axes.kinematics(qj);
            let (h, bias) = ak.velocity_map(axes, uj);
            d.joint_kin[j] = JointKin {
                q: qj,
                u: uj,
                h,
                bias,
                p: pm,
                p_bias: pb,
            };
            let x_fm = Transform {
                rotation: ak.rotation,
                translation: joint.locked_translation,
            };
            let pose = joint.ground_to_f.compose(&x_fm).compose(&d.c.m_to_body[j]);
            d.bodies[joint.body] = BodyKin {
                rotation: pose.rotation,
                origin: pose.translation,
                omega: joint.ground_to_f.rotation * (h * uj),
                pivot: joint.center(),
                joint: Some(j),
            };
            d.torque[j] = DVec3::ZERO;
            continue;
        }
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
        let pose = joint.ground_to_f.compose(&x_fm).compose(&d.c.m_to_body[j]);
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
}

/// Stage 2a: each globe's path table cell and interpolated values.
#[inline(always)]
fn interpolate_paths<const WHOLE: bool>(d: &mut Data, q: &[f64], p: &Part) {
    // Sphere poses are computed when the first exact path needs them.
    d.spheres.clear();

    if let Some(t) = d.path_table.as_deref() {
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
}

/// Stages 2b–4: the paths that the table does not give, the muscles, and
/// their forces on the bodies and coordinates (accumulated in `out[nd..2nd]`
/// and in the joint torques).
#[inline(always)]
fn muscles<const WHOLE: bool>(model: &Model, d: &mut Data, s: &[f64], out: &mut [f64], p: &Part) {
    let nd = d.c.n_dof;
    let (q, rest) = s.split_at(nd);
    let (u, act) = rest.split_at(nd);
    let act = &act[..model.muscles.len()];
    let coord = |ci: usize| coordinate_at(model, q, u, ci);
    // Fixed steps take each stage's activations from the closed form
    // (`fixed_interval`), so activation rates would only be overwritten.
    let activation_rates = d.fixed_substep == 0.0;

    let table = d.path_table.as_deref();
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
        let ms = match (d.c.fiber_state[i], &m.force_velocity_inverse) {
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
}

/// Stage 4b: passive tissue (OpenSim's CoordinateLimitForce).
#[inline(always)]
fn tissue<const WHOLE: bool>(
    model: &Model,
    d: &mut Data,
    q: &[f64],
    u: &[f64],
    out: &mut [f64],
    p: &Part,
) {
    let nd = d.c.n_dof;
    for (f, lf) in model.limit_forces.iter().enumerate() {
        if !WHOLE && !p.limit_force[f] {
            continue;
        }
        let c = &model.coordinates[lf.coordinate];
        let Some(k) = c.dof else { continue };
        let (qv, qd) = if c.coupling.is_some() {
            let x = coordinate_at(model, q, u, lf.coordinate);
            (x.q, x.u)
        } else {
            (q[k], u[k])
        };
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
}

/// Stage 4c: OpenSim's ExpressionBasedCoordinateForce, a mobility force on
/// its coordinate's speed.
#[inline(always)]
fn expression_forces<const WHOLE: bool>(
    model: &Model,
    d: &Data,
    q: &[f64],
    u: &[f64],
    out: &mut [f64],
    p: &Part,
) {
    let nd = d.c.n_dof;
    for f in &model.expression_forces {
        let c = &model.coordinates[f.coordinate];
        let Some(k) = c.dof else { continue };
        if !WHOLE && !p.joint[c.joint] {
            continue;
        }
        let x = coordinate_at(model, q, u, f.coordinate);
        out[nd + k] += f.expression.eval(&[x.q, x.u]);
    }
}

/// Inertia about the pivot in F, and the moment about the pivot in F of
/// the body's applied forces and gravity.
#[inline]
fn joint_inertia_and_moment(model: &Model, d: &Data, j: usize) -> (DMat3, DVec3) {
    let joint = &model.joints[j];
    let kb = &d.bodies[joint.body];
    let r_gf = joint.ground_to_f.rotation;
    let mut tau_g = d.torque[j];
    if joint.pivot_to_com != DVec3::ZERO {
        let body = &model.bodies[joint.body];
        tau_g += (kb.rotation * joint.pivot_to_com).cross(model.gravity * body.mass);
    }
    let r_fb = r_gf.transpose() * kb.rotation;
    (
        r_fb * joint.pivot_inertia * r_fb.transpose(),
        r_gf.transpose() * tau_g,
    )
}

/// The generalised force on CustomJoint `j`'s speeds (its own and its
/// followers' mapped through A = h·P, P): from `moment_f(l)`, the moment
/// about joint l's pivot in its F, and `gen(l)`, the mobility forces on
/// joint l's speeds.
#[inline]
fn leader_force(
    d: &Data,
    j: usize,
    moment_f: impl Fn(usize) -> DVec3,
    gen: impl Fn(usize) -> DVec3,
) -> DVec3 {
    let jk = &d.joint_kin[j];
    let mut f = jk.h.transpose() * moment_f(j) + gen(j);
    for &l in &d.c.followers[j] {
        let fk = &d.joint_kin[l];
        f += (fk.h * fk.p).transpose() * moment_f(l) + fk.p.transpose() * gen(l);
    }
    f
}

/// CustomJoint `j` with its followers in reduced coordinates: the mass
/// matrix M = Σ Aᵀ·I·A and the inertial force Σ Aᵀ(ω×Iω + I·ω̇₀) (ω̇₀: the
/// angular acceleration at u̇ = 0), so that M·u̇ = applied − inertial.
#[inline]
fn reduced_inertia(model: &Model, d: &Data, j: usize) -> (DMat3, DVec3) {
    let jk = &d.joint_kin[j];
    let (i_f, _) = joint_inertia_and_moment(model, d, j);
    let w = jk.h * jk.u;
    let ht = jk.h.transpose();
    let mut m = ht * i_f * jk.h;
    let mut inertial = ht * (w.cross(i_f * w) + i_f * jk.bias);
    for &l in &d.c.followers[j] {
        let fk = &d.joint_kin[l];
        let (i_l, _) = joint_inertia_and_moment(model, d, l);
        let a = fk.h * fk.p;
        let w_l = fk.h * fk.u;
        let at = a.transpose();
        m += at * i_l * a;
        inertial += at * (w_l.cross(i_l * w_l) + i_l * (fk.h * fk.p_bias + fk.bias));
    }
    (m, inertial)
}

/// Accelerations of a CustomJoint and of the joints that follow it, in
/// reduced coordinates (see [`reduced_inertia`]): the same as OpenSim's
/// Lagrange multipliers for a constraint that holds.
#[inline(always)]
fn custom_accelerations(model: &Model, d: &Data, j: usize, out: &mut [f64]) {
    let nd = d.c.n_dof;
    let b = 3 * j;
    let gen = |l: usize| DVec3::new(out[nd + 3 * l], out[nd + 3 * l + 1], out[nd + 3 * l + 2]);
    let applied = leader_force(d, j, |l| joint_inertia_and_moment(model, d, l).1, gen);
    let (m, inertial) = reduced_inertia(model, d, j);
    let udot = m.inverse() * (applied - inertial);
    let jk = &d.joint_kin[j];
    for k in 0..3 {
        out[b + k] = jk.u[k];
        out[nd + b + k] = udot[k];
    }
    for &l in &d.c.followers[j] {
        let fk = &d.joint_kin[l];
        let udot_l = fk.p * udot + fk.p_bias;
        for k in 0..3 {
            out[3 * l + k] = fk.u[k];
            out[nd + 3 * l + k] = udot_l[k];
        }
    }
}

/// Stage 5: accelerations and kinematic derivatives.
#[inline(always)]
fn accelerations<const WHOLE: bool>(model: &Model, d: &Data, u: &[f64], out: &mut [f64], p: &Part) {
    let nd = d.c.n_dof;
    let torque = &d.torque;
    for (j, joint) in model.joints.iter().enumerate() {
        if !WHOLE && !p.joint[j] {
            continue;
        }
        if let JointRotation::Axes(_) = joint.rotation {
            if joint.follows.is_none() {
                custom_accelerations(model, d, j, out);
            }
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
        let wdot = match d.c.isotropic_inertia[j] {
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

/// Ramp widths per fixed substep above which a tissue ramp is stepped over
/// (see [`tissue`]).
pub(crate) const RAMP_WIDTHS: f64 = 3.0;
