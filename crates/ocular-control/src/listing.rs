//! The pose that fixates a target, with torsion by Listing's law.

use glam::{DMat3, DQuat, DVec3};
use ocular_model::Model;

use crate::ControlError;

/// Both globes' pose fixating a target.
#[derive(Debug, Clone, PartialEq)]
pub struct GazePose {
    /// Every DoF's angle in the plant's layout ([`ocular_sim::Data::q`]), rad.
    pub q: Vec<f64>,
    /// Per eye (right, left): the rotation from primary position as a
    /// rotation vector in ground, rad (perpendicular to the primary line
    /// of sight: Listing's law).
    pub rotation_vector: [DVec3; 2],
    /// Per eye: the angle between its line of sight and the target, rad
    /// (zero up to the solve's tolerance).
    pub gaze_error_rad: [f64; 2],
}

/// The pose of both eyes fixating `target` (ground, m): each eye's line of
/// sight ([`ocular_model::Model::lines_of_sight`]: the paper's `REye` →
/// `RPOG`, `LEye` → `LPOG`) through the target, reached from the primary
/// position (every coordinate at zero) by a rotation about an axis
/// perpendicular to the primary line of sight. Every other DoF stays at
/// its coordinate's default value. An eye that follows the other by
/// coupling constraints (the UPAT model's left eye) takes the pose the
/// coupling gives it, and its gaze error is what that leaves.
pub fn gaze_pose(model: &Model, target: DVec3) -> Result<GazePose, ControlError> {
    if !target.is_finite() {
        return Err(ControlError::Target("the target is not finite".into()));
    }
    let mut q = vec![0.0; model.dof_count()];
    for c in &model.coordinates {
        if let Some(k) = c.dof {
            q[k] = c.default_value;
        }
    }
    let mut rotations = [DVec3::ZERO; 2];
    let mut gaze_error_rad = [0.0; 2];
    let los = model
        .lines_of_sight()
        .map_err(|e| ControlError::Model(e.to_string().replacen("the model has no ", "", 1)))?;
    // Leaders first: a follower's pose comes from its leader's.
    let mut eyes = [0, 1];
    eyes.sort_by_key(|&e| model.joints[los[e].joint].follows.is_some());
    for e in eyes {
        let line = &los[e];
        let joint = &model.joints[line.joint];
        let centre = line.centre_marker.map_or_else(
            || model.bodies[joint.body].name.clone(),
            |m| model.markers[m].name.clone(),
        );
        let (c_loc, p_loc) = (line.centre, model.markers[line.pog].location);
        let pose = |q: DVec3| joint.body_pose(q);
        let rest = pose(DVec3::ZERO);
        if joint.follows.is_some() {
            let mut qe = DVec3::ZERO;
            for (k, &ci) in joint.rotation_coords.iter().enumerate() {
                let cp = model.coordinates[ci]
                    .coupling
                    .as_ref()
                    .ok_or_else(|| ControlError::Model(format!("coupling of {centre}")))?;
                let ind = &model.coordinates[cp.independent];
                let x = ind.dof.map_or(ind.default_value, |d| q[d]);
                qe[k] = cp.scale * cp.function.value(x);
                if let Some(dof) = model.coordinates[ci].dof {
                    q[dof] = qe[k];
                }
            }
            let now = pose(qe);
            let los = now.apply(p_loc) - now.apply(c_loc);
            gaze_error_rad[e] = angle(los, target - now.apply(c_loc));
            rotations[e] = rotation_vector(now.rotation * rest.rotation.transpose());
            continue;
        }
        let (c0, p0) = (rest.apply(c_loc), rest.apply(p_loc));
        let f0 = (p0 - c0).normalize_or_zero();
        let to_target = target - c0;
        if f0 == DVec3::ZERO || to_target.dot(f0) <= 0.0 {
            return Err(ControlError::Target(format!(
                "the target is not in front of {centre}"
            )));
        }
        // Listing: the shortest rotation from the primary line of sight to
        // the target's direction, about f0 × t̂. With the centre marker at
        // the pivot this is exact; otherwise the centre moves with the eye
        // and a few fixed-point passes re-aim from where it lands.
        let mut rot = DQuat::IDENTITY;
        let mut aim = DVec3::ZERO;
        for _ in 0..20 {
            let centre_now = pose_from_rotation(joint, rest, rot).apply(c_loc);
            let t = (target - centre_now).normalize_or_zero();
            if (t - aim).length() < 1e-15 {
                break;
            }
            aim = t;
            rot = DQuat::from_rotation_arc(f0, t);
        }
        let want = DMat3::from_quat(rot) * rest.rotation;
        let qe = solve_angles(joint, want)?;
        for (k, &ci) in joint.rotation_coords.iter().enumerate() {
            let coord = &model.coordinates[ci];
            let (lo, hi) = (coord.range[0], coord.range[1]);
            if !(lo..=hi).contains(&qe[k]) {
                return Err(ControlError::Target(format!(
                    "{} would be {:.2}°, outside its range [{:.2}°, {:.2}°]",
                    coord.name,
                    qe[k].to_degrees(),
                    lo.to_degrees(),
                    hi.to_degrees()
                )));
            }
            if let Some(dof) = coord.dof {
                q[dof] = qe[k];
            }
        }
        let now = pose(qe);
        let los = now.apply(p_loc) - now.apply(c_loc);
        let t = target - now.apply(c_loc);
        gaze_error_rad[e] = angle(los, t);
        rotations[e] = rotation_vector(now.rotation * rest.rotation.transpose());
    }
    Ok(GazePose {
        q,
        rotation_vector: rotations,
        gaze_error_rad,
    })
}

/// The rotation vector (axis × angle, rad, angle in [0, π]) of a rotation
/// matrix, accurate for small angles (2·atan2(|v|, w)·v/|v| of its unit
/// quaternion, → 2v/w as |v| → 0).
pub(crate) fn rotation_vector(r: DMat3) -> DVec3 {
    let mut q = DQuat::from_mat3(&r).normalize();
    if q.w < 0.0 {
        q = -q;
    }
    let v = DVec3::new(q.x, q.y, q.z);
    let s = v.length();
    if s < 1e-300 {
        return 2.0 * v / q.w.max(1e-300);
    }
    v * (2.0 * s.atan2(q.w) / s)
}

/// The angle between two vectors, rad, accurate near zero (unlike acos).
pub(crate) fn angle(a: DVec3, b: DVec3) -> f64 {
    a.cross(b).length().atan2(a.dot(b))
}

/// The body pose after rotating the rest pose by `rot` about the pivot.
fn pose_from_rotation(
    joint: &ocular_model::RotatingJoint,
    rest: ocular_model::Transform,
    rot: DQuat,
) -> ocular_model::Transform {
    let pivot = joint.center();
    let r = DMat3::from_quat(rot);
    ocular_model::Transform {
        rotation: r * rest.rotation,
        translation: pivot + r * (rest.translation - pivot),
    }
}

/// The joint angles whose body rotation is `want` (ground), in closed
/// form: the body's rotation is R_gf·Rx(q₁)·Ry(q₂)·Rz(q₃)·R_bmᵀ
/// ([`ocular_model::RotatingJoint::body_pose`]), so the X-Y-Z angles are
/// those of M = R_gfᵀ·want·R_bm, with M₀₂ = sin q₂, M₁₂ = −sin q₁ cos q₂,
/// M₂₂ = cos q₁ cos q₂, M₀₁ = −cos q₂ sin q₃, M₀₀ = cos q₂ cos q₃.
fn solve_angles(joint: &ocular_model::RotatingJoint, want: DMat3) -> Result<DVec3, ControlError> {
    let m = joint.ground_to_f.rotation.transpose() * want * joint.body_to_m.rotation;
    if let ocular_model::JointRotation::Axes(axes) = &joint.rotation {
        return solve_axes(axes, m);
    }
    // Element (row r, column c); glam's matrices are column-major.
    let at = |r: usize, c: usize| m.col(c)[r];
    let cos_q2 = at(1, 2).hypot(at(2, 2));
    if cos_q2 < 1e-9 {
        return Err(ControlError::Target(
            "the joint's angles are singular (gimbal lock) at this gaze".into(),
        ));
    }
    Ok(DVec3::new(
        (-at(1, 2)).atan2(at(2, 2)),
        at(0, 2).atan2(cos_q2),
        (-at(0, 1)).atan2(at(0, 0)),
    ))
}

/// A CustomJoint's coordinates whose R_FM is `m`, by Newton's method on
/// the rotation error: ω_F = H·q̇, so a small rotation e (in F) is
/// H·δq.
fn solve_axes(axes: &ocular_model::RotationAxes, m: DMat3) -> Result<DVec3, ControlError> {
    let mut q = DVec3::ZERO;
    for _ in 0..50 {
        let k = axes.kinematics(q);
        let e = rotation_vector(m * k.rotation.transpose());
        if e.length() < 1e-14 {
            return Ok(q);
        }
        let h = k.velocity_map(axes, DVec3::ZERO).0;
        if h.determinant().abs() < 1e-9 {
            return Err(ControlError::Target(
                "the joint's angles are singular (gimbal lock) at this gaze".into(),
            ));
        }
        q += h.inverse() * e;
    }
    let k = axes.kinematics(q);
    if rotation_vector(m * k.rotation.transpose()).length() < 1e-10 {
        return Ok(q);
    }
    Err(ControlError::Target(
        "no joint angles give this orientation".into(),
    ))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    /// The closed form inverts the joint's kinematics on both globes, over
    /// and beyond the coordinates' ranges.
    #[test]
    fn joint_angles_round_trip() {
        let model = ocular_model::default_model().unwrap();
        for joint in &model.joints {
            for i in 0..=8 {
                for j in 0..=8 {
                    let q = DVec3::new(
                        (i as f64 - 4.0) * 0.2,
                        (j as f64 - 4.0) * 0.3,
                        (i as f64 - j as f64) * 0.15,
                    );
                    let got = solve_angles(joint, joint.body_pose(q).rotation).unwrap();
                    assert!((got - q).abs().max_element() < 1e-13, "{q} → {got}");
                }
            }
        }
    }
}
