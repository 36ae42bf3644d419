//! Listing's plane.
//!
//! Each sample's eye orientation relative to the zero-angle (primary)
//! position is `R = Rx(q1)·Ry(q2)·Rz(q3)` (the globe joint's body-fixed
//! X-Y-Z angles). Its rotation vector is axis × angle, from the unit
//! quaternion `(w, v)` as `2·atan2(|v|, w)·v/|v|` (accurate for small
//! angles), in degrees. Its x component is torsion about the primary line
//! of sight; y rotates the gaze horizontally (about the vertical axis), z
//! vertically.
//!
//! Listing's law says the rotation vectors lie in a plane. The fitted plane
//! is the least-squares one: through the centroid, with the normal the
//! eigenvector of the smallest eigenvalue of the vectors' covariance,
//! oriented towards +x. Its thickness is the standard deviation of the
//! vectors' components along the normal (population SD, dividing by N),
//! i.e. the square root of that eigenvalue.

use glam::{DQuat, DVec3};
use serde::{Deserialize, Serialize};

use crate::trajectory::Trajectory;
use crate::Eye;

/// A plane fitted through an eye's rotation vectors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ListingPlane {
    /// Unit normal (unitless, x ≥ 0); `[1, 0, 0]` for Listing's law at
    /// primary position.
    pub normal: [f64; 3],
    /// Signed distance of the plane from the origin along `normal` (deg).
    pub offset_deg: f64,
    /// SD of the rotation vectors' components along the normal (deg).
    pub thickness_deg: f64,
    /// Number of samples fitted.
    pub samples: usize,
}

impl ListingPlane {
    /// The plane's torsional coordinate (deg) at the rotation vector's
    /// horizontal (`y_deg`) and vertical (`z_deg`) components (deg); `None`
    /// where the plane contains the torsional axis.
    pub fn torsion_at_deg(&self, y_deg: f64, z_deg: f64) -> Option<f64> {
        let [nx, ny, nz] = self.normal;
        (nx.abs() > 1e-12).then(|| (self.offset_deg - ny * y_deg - nz * z_deg) / nx)
    }
}

/// Both eyes' planes, as in `listing.json`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Listing {
    /// The right eye's plane, if it has joint angles.
    pub right: Option<ListingPlane>,
    /// The left eye's plane, if it has joint angles.
    pub left: Option<ListingPlane>,
}

/// The rotation vector (deg) of the body-fixed X-Y-Z rotation by `angles_rad`
/// (rad): axis × angle, angle in (−180°, 180°].
pub fn rotation_vector_deg(angles_rad: [f64; 3]) -> [f64; 3] {
    let [a, b, c] = angles_rad;
    let mut q = DQuat::from_rotation_x(a) * DQuat::from_rotation_y(b) * DQuat::from_rotation_z(c);
    if q.w < 0.0 {
        q = -q;
    }
    let v = DVec3::new(q.x, q.y, q.z);
    let s = v.length();
    if s == 0.0 {
        return [0.0; 3];
    }
    (v * (2.0 * s.atan2(q.w)).to_degrees() / s).to_array()
}

/// The eye's rotation vectors (deg), one per sample, or `None` without
/// joint angles.
pub fn rotation_vectors_deg(traj: &Trajectory, eye: Eye) -> Option<Vec<[f64; 3]>> {
    traj.angles_rad(eye)
        .map(|a| a.iter().map(|&q| rotation_vector_deg(q)).collect())
}

/// The least-squares plane through the eye's rotation vectors, or `None`
/// without joint angles.
pub fn listing_plane(traj: &Trajectory, eye: Eye) -> Option<ListingPlane> {
    fit_plane(&rotation_vectors_deg(traj, eye)?)
}

/// Both eyes' [`listing_plane`]s, or `None` if neither eye has joint angles.
pub fn listing(traj: &Trajectory) -> Option<Listing> {
    let l = Listing {
        right: listing_plane(traj, Eye::Right),
        left: listing_plane(traj, Eye::Left),
    };
    (l.right.is_some() || l.left.is_some()).then_some(l)
}

/// The least-squares plane through `points` (deg); `None` for fewer than 3.
pub(crate) fn fit_plane(points: &[[f64; 3]]) -> Option<ListingPlane> {
    let n = points.len();
    if n < 3 {
        return None;
    }
    let c = points
        .iter()
        .fold(DVec3::ZERO, |s, &p| s + DVec3::from_array(p))
        / n as f64;
    let mut cov = [[0.0; 3]; 3];
    for &p in points {
        let d = DVec3::from_array(p) - c;
        let d = d.to_array();
        for (i, row) in cov.iter_mut().enumerate() {
            for (j, x) in row.iter_mut().enumerate() {
                *x += d[i] * d[j];
            }
        }
    }
    for row in &mut cov {
        for x in row.iter_mut() {
            *x /= n as f64;
        }
    }
    let (vals, vecs) = sym_eigen3(cov);
    let mut k = 0;
    for i in 1..3 {
        if vals[i] < vals[k] {
            k = i;
        }
    }
    let mut normal = DVec3::new(vecs[0][k], vecs[1][k], vecs[2][k]).normalize_or_zero();
    if normal.x < 0.0 {
        normal = -normal;
    }
    Some(ListingPlane {
        normal: normal.to_array(),
        offset_deg: normal.dot(c),
        thickness_deg: vals[k].max(0.0).sqrt(),
        samples: n,
    })
}

/// Eigenvalues and eigenvectors (columns) of a symmetric 3×3 matrix by
/// cyclic Jacobi rotations.
fn sym_eigen3(mut a: [[f64; 3]; 3]) -> ([f64; 3], [[f64; 3]; 3]) {
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _ in 0..64 {
        let off = a[0][1].abs() + a[0][2].abs() + a[1][2].abs();
        let scale = a[0][0].abs() + a[1][1].abs() + a[2][2].abs();
        if off <= 1e-300 || off <= 1e-16 * scale {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if a[p][q] == 0.0 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            // A ← Jᵀ A J with J the rotation in the (p, q) plane.
            for row in &mut a {
                let (rp, rq) = (row[p], row[q]);
                row[p] = c * rp - s * rq;
                row[q] = s * rp + c * rq;
            }
            let (rp, rq) = (a[p], a[q]);
            a[p] = std::array::from_fn(|k| c * rp[k] - s * rq[k]);
            a[q] = std::array::from_fn(|k| s * rp[k] + c * rq[k]);
            for row in &mut v {
                let vp = row[p];
                let vq = row[q];
                row[p] = c * vp - s * vq;
                row[q] = s * vp + c * vq;
            }
        }
    }
    ([a[0][0], a[1][1], a[2][2]], v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eigen_reconstructs_matrix() {
        let m = [[4.0, 1.0, -2.0], [1.0, 3.0, 0.5], [-2.0, 0.5, 1.0]];
        let (vals, vecs) = sym_eigen3(m);
        for k in 0..3 {
            let x = [vecs[0][k], vecs[1][k], vecs[2][k]];
            for i in 0..3 {
                let mx: f64 = (0..3).map(|j| m[i][j] * x[j]).sum();
                assert!((mx - vals[k] * x[i]).abs() < 1e-12, "{k} {i}");
            }
        }
    }

    #[test]
    fn rotation_vector_of_single_axes() {
        let r = rotation_vector_deg([0.0, 0.2, 0.0]);
        assert!((r[1] - 0.2f64.to_degrees()).abs() < 1e-12 && r[0] == 0.0 && r[2] == 0.0);
        let r = rotation_vector_deg([-1e-9, 0.0, 0.0]);
        assert!((r[0] + 1e-9f64.to_degrees()).abs() < 1e-20);
    }
}
