//! Analytic wrapping of a straight path segment over a sphere, with the
//! semantics of OpenSim's `WrapSphere` (quadrant "all"): a segment wraps only
//! when the straight line between its end points crosses the sphere; no wrap
//! when either end point lies inside it; the tangent points are taken in the
//! plane through both end points and the centre, choosing the shorter arc.
//! All vectors are in the sphere's frame (centre at the origin), m.

use glam::DVec3;

/// Outcome of wrapping one segment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WrapOutcome {
    /// The segment misses the sphere.
    NoWrap,
    /// An end point lies inside the sphere; OpenSim then does not wrap.
    InsideRadius,
    /// The path leaves the segment's first point, touches the sphere at `r1`,
    /// follows a great-circle arc of length `arc` to `r2`, then goes straight
    /// to the segment's second point.
    Wrapped {
        /// First tangent point.
        r1: DVec3,
        /// Second tangent point.
        r2: DVec3,
        /// Arc length on the sphere, m.
        arc: f64,
    },
}

/// The two tangent points from `p` in the plane with unit normal `n`
/// (OpenSim's candidates "a" and "b").
#[inline]
fn tangent_points(p: DVec3, dist: f64, n: DVec3, radius: f64) -> (DVec3, DVec3) {
    let y = -p / dist;
    let z = n.cross(y);
    // Angle between the line to the centre and the tangent line: sin a = R/|p|.
    let sa = radius / dist;
    let ca = (1.0 - sa * sa).sqrt();
    let base = p + (dist * ca * ca) * y;
    let off = (dist * ca * sa) * z;
    (base - off, base + off)
}

/// Wraps the segment p1→p2 over a sphere of `radius` at the origin.
/// `previous` supplies the tangent points when the segment passes through the
/// centre and the wrap plane is undefined (OpenSim reuses the last wrap there).
#[inline(always)] // hot: keep it in the evaluation loop when the path table also calls it
pub fn wrap_sphere(
    p1: DVec3,
    p2: DVec3,
    radius: f64,
    previous: Option<(DVec3, DVec3)>,
) -> WrapOutcome {
    let r2 = radius * radius;
    let (s1, s2) = (p1.length_squared(), p2.length_squared());
    if s1 < r2 || s2 < r2 {
        return WrapOutcome::InsideRadius;
    }
    // Intersections of the line p2 + l (p1 − p2) with the sphere; both in (0, 1).
    let ri = p1 - p2;
    let a = ri.dot(ri);
    let b = 2.0 * p2.dot(ri);
    let c = s2 - r2;
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return WrapOutcome::NoWrap;
    }
    let sq = disc.sqrt();
    let l1 = (-b + sq) / (2.0 * a);
    let l2 = (-b - sq) / (2.0 * a);
    if !(0.0 < l1 && l1 < 1.0 && 0.0 < l2 && l2 < 1.0) {
        return WrapOutcome::NoWrap;
    }
    let (n1, n2) = (s1.sqrt(), s2.sqrt());
    let hp2 = (ri / a.sqrt()).cross(p2 / n2);
    let hl = hp2.length();
    let (r1, r2) = if hl < 1e-5 {
        match previous {
            Some(prev) => prev,
            None => return WrapOutcome::NoWrap,
        }
    } else {
        let n = hp2 / hl;
        let (r1a, r1b) = tangent_points(p1, n1, n, radius);
        let (r2a, r2b) = tangent_points(p2, n2, n, radius);
        // Tangent points lie on the sphere: their dot products over R² are the
        // cosines between them. The closest pair gives the shortest wrap.
        let j1 = r1a.dot(r2a);
        let j2 = r1a.dot(r2b);
        let j3 = r1b.dot(r2a);
        let j4 = r1b.dot(r2b);
        if j1 > j2 && j1 > j3 && j1 > j4 {
            (r1a, r2a)
        } else if j2 > j3 && j2 > j4 {
            (r1a, r2b)
        } else if j3 > j4 {
            (r1b, r2a)
        } else {
            (r1b, r2b)
        }
    };
    let cos_angle = normalize_or_zero(r1)
        .dot(normalize_or_zero(r2))
        .clamp(-1.0, 1.0);
    WrapOutcome::Wrapped {
        r1,
        r2,
        arc: radius * cos_angle.acos(),
    }
}

#[inline]
fn normalize_or_zero(v: DVec3) -> DVec3 {
    let l = v.length();
    if l > 0.0 {
        v / l
    } else {
        DVec3::ZERO
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn planar_wrap_has_the_textbook_length() {
        // In the plane through both points and the centre: tangent lengths
        // sqrt(|p|² − R²), arc R·(∠(p1, p2) − acos(R/|p1|) − acos(R/|p2|)).
        let r = 0.012;
        let (p1, p2) = (DVec3::new(-0.03, 0.001, 0.0), DVec3::new(0.025, 0.002, 0.0));
        let WrapOutcome::Wrapped { r1, r2, arc } = wrap_sphere(p1, p2, r, None) else {
            panic!("should wrap")
        };
        assert!((r1.length() - r).abs() < 1e-15 && (r2.length() - r).abs() < 1e-15);
        assert!(r1.dot(p1 - r1).abs() < 1e-15, "tangent at r1");
        assert!(r2.dot(p2 - r2).abs() < 1e-15, "tangent at r2");
        let angle = p1.angle_between(p2);
        let expect = r * (angle - (r / p1.length()).acos() - (r / p2.length()).acos());
        assert!((arc - expect).abs() < 1e-14, "{arc} vs {expect}");
        assert!(r1.y > 0.0 && r2.y > 0.0, "wraps the short way, over +y");
    }

    #[test]
    fn segment_missing_the_sphere_does_not_wrap() {
        let out = wrap_sphere(
            DVec3::new(-0.03, 0.02, 0.0),
            DVec3::new(0.03, 0.02, 0.0),
            0.012,
            None,
        );
        assert_eq!(out, WrapOutcome::NoWrap);
    }

    #[test]
    fn point_inside_does_not_wrap() {
        let out = wrap_sphere(
            DVec3::new(-0.03, 0.0, 0.0),
            DVec3::new(0.011, 0.0, 0.0),
            0.012,
            None,
        );
        assert_eq!(out, WrapOutcome::InsideRadius);
    }

    #[test]
    fn wrapped_path_is_never_shorter_than_the_chord() {
        let p1 = DVec3::new(-0.03, 0.004, 0.002);
        let p2 = DVec3::new(0.02, 0.003, -0.004);
        if let WrapOutcome::Wrapped { r1, r2, arc } = wrap_sphere(p1, p2, 0.012, None) {
            let wrapped = (r1 - p1).length() + arc + (p2 - r2).length();
            assert!(wrapped > (p2 - p1).length());
        } else {
            panic!("should wrap");
        }
    }
}
