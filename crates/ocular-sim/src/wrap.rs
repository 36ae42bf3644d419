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
    // A point on the surface (to round-off, or within an ellipsoid's
    // tolerance of it) is its own tangent point.
    let ca = (1.0 - sa * sa).max(0.0).sqrt();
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
    if !pierces(p1, p2, s2, r2) {
        return WrapOutcome::NoWrap;
    }
    let (r1, r2) = match closest_tangent_pair(p1, p2, radius) {
        Some(pair) => pair,
        None => match previous {
            Some(prev) => prev,
            None => return WrapOutcome::NoWrap,
        },
    };
    WrapOutcome::Wrapped {
        r1,
        r2,
        arc: radius * unit_angle(r1, r2),
    }
}

/// The pair of tangent points, one from each end, in the plane through both
/// ends and the centre that are closest to each other (the shortest wrap);
/// `None` where that plane is undefined (a segment through the centre).
/// OpenSim's `WrapEllipsoid::wrapLine` on an ellipsoid of three equal
/// dimensions `radius`: the sphere's great-circle path (the plane every
/// wrap method picks contains the centre), with the ellipsoid's tests (a
/// point inside when |p|² < 0.9999·R², no wrap when the points lie within
/// ~0.8° of one direction from the centre, a point within that tolerance of
/// the surface its own tangent point) and its arc length
/// ([`ellipsoid_polyline_arc`]). OpenSim solves for the tangent points
/// iteratively to ~1e-6 m; the closed form changes the length by < 1e-8 m.
#[inline(always)]
pub fn wrap_spherical_ellipsoid(
    p1: DVec3,
    p2: DVec3,
    radius: f64,
    previous: Option<(DVec3, DVec3)>,
) -> WrapOutcome {
    // Normalised ellipsoid function |p|²/R² − 1 and OpenSim's tolerances.
    const TOL: f64 = 1e-4;
    let r2 = radius * radius;
    let (e1, e2) = (
        p1.length_squared() / r2 - 1.0,
        p2.length_squared() / r2 - 1.0,
    );
    if e1 < -TOL || e2 < -TOL {
        return WrapOutcome::InsideRadius;
    }
    if (normalize_or_zero(p1).dot(normalize_or_zero(p2)) - 1.0).abs() < TOL {
        return WrapOutcome::NoWrap;
    }
    if !pierces(p1, p2, p2.length_squared(), r2) {
        return WrapOutcome::NoWrap;
    }
    let (mut r1, mut r2) = match closest_tangent_pair(p1, p2, radius) {
        Some(pair) => pair,
        None => match previous {
            Some(prev) => prev,
            None => return WrapOutcome::NoWrap,
        },
    };
    if e1.abs() < TOL {
        r1 = p1;
    }
    if e2.abs() < TOL {
        r2 = p2;
    }
    WrapOutcome::Wrapped {
        r1,
        r2,
        arc: ellipsoid_polyline_arc(r1, r2, radius),
    }
}

/// Whether the segment p1–p2 crosses the sphere of squared radius `r2`
/// twice: both intersections of the line p2 + l·(p1 − p2) with l in (0, 1)
/// (`s2` = |p2|²).
#[inline(always)]
fn pierces(p1: DVec3, p2: DVec3, s2: f64, r2: f64) -> bool {
    let ri = p1 - p2;
    let a = ri.dot(ri);
    let b = 2.0 * p2.dot(ri);
    let c = s2 - r2;
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return false;
    }
    let sq = disc.sqrt();
    let l1 = (-b + sq) / (2.0 * a);
    let l2 = (-b - sq) / (2.0 * a);
    0.0 < l1 && l1 < 1.0 && 0.0 < l2 && l2 < 1.0
}

/// The length OpenSim gives an ellipsoid's wrap arc between tangent points
/// `r1` and `r2` on a sphere of `radius` (m): the chord below 1 mm, else
/// N = ⌊chord / 1 mm⌋ (at most 499) chords of equal angle,
/// 2·N·R·sin(φ/2N) (`WrapEllipsoid::CalcDistanceOnEllipsoid`).
#[inline]
pub fn ellipsoid_polyline_arc(r1: DVec3, r2: DVec3, radius: f64) -> f64 {
    const SEGMENT: f64 = 0.001;
    let chord = (r1 - r2).length();
    if chord < SEGMENT {
        return chord;
    }
    let n = (chord / SEGMENT).floor().min(499.0);
    2.0 * n * radius * (unit_angle(r1, r2) / (2.0 * n)).sin()
}

#[inline(always)]
fn closest_tangent_pair(p1: DVec3, p2: DVec3, radius: f64) -> Option<(DVec3, DVec3)> {
    let (n1, n2) = (p1.length(), p2.length());
    let ri = p1 - p2;
    let hp2 = (ri / ri.length()).cross(p2 / n2);
    let hl = hp2.length();
    if hl < 1e-5 {
        return None;
    }
    let n = hp2 / hl;
    let (r1a, r1b) = tangent_points(p1, n1, n, radius);
    let (r2a, r2b) = tangent_points(p2, n2, n, radius);
    // Tangent points lie on the sphere: their dot products over R² are the
    // cosines between them. The closest pair gives the shortest wrap.
    let j1 = r1a.dot(r2a);
    let j2 = r1a.dot(r2b);
    let j3 = r1b.dot(r2a);
    let j4 = r1b.dot(r2b);
    Some(if j1 > j2 && j1 > j3 && j1 > j4 {
        (r1a, r2a)
    } else if j2 > j3 && j2 > j4 {
        (r1a, r2b)
    } else if j3 > j4 {
        (r1b, r2a)
    } else {
        (r1b, r2b)
    })
}

/// Angle between two vectors, rad.
#[inline]
fn unit_angle(a: DVec3, b: DVec3) -> f64 {
    normalize_or_zero(a)
        .dot(normalize_or_zero(b))
        .clamp(-1.0, 1.0)
        .acos()
}

/// The wrapped path of p1→p2 continued analytically to where the segment
/// misses the sphere: the same tangent construction, with the arc's length
/// signed, negative once the tangent points pass each other (the segment
/// then clears the sphere). Where the segment crosses the sphere it is the
/// wrap [`wrap_sphere`] gives. Its length and force directions are smooth
/// through the start of wrapping, where the actual path only has a
/// continuous moment arm — what lets a path table interpolate the wrapped
/// and the straight path each on its own and switch between them there.
/// Returns (r1, r2, signed arc length m), or `None` with an end point inside
/// the sphere or the wrap plane undefined.
pub fn continued_wrap(p1: DVec3, p2: DVec3, radius: f64) -> Option<(DVec3, DVec3, f64)> {
    let r2 = radius * radius;
    if p1.length_squared() <= r2 || p2.length_squared() <= r2 {
        return None;
    }
    let (t1, t2) = closest_tangent_pair(p1, p2, radius)?;
    // The tangent points run the same way round as the ends while the wrap
    // is real, the other way once they have crossed.
    let sign = if t1.cross(t2).dot(p1.cross(p2)) >= 0.0 {
        1.0
    } else {
        -1.0
    };
    Some((t1, t2, sign * radius * unit_angle(t1, t2)))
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
    fn the_continued_wrap_is_the_wrap_where_it_wraps_and_smooth_where_it_stops() {
        let r = 0.012;
        let p1 = DVec3::new(-0.03, 0.004, 0.002);
        let p2 = DVec3::new(0.02, 0.003, -0.004);
        let WrapOutcome::Wrapped { r1, r2, arc } = wrap_sphere(p1, p2, r, None) else {
            panic!("should wrap")
        };
        let (c1, c2, carc) = continued_wrap(p1, p2, r).unwrap();
        assert!((c1 - r1).length() < 1e-15 && (c2 - r2).length() < 1e-15);
        assert!((carc - arc).abs() < 1e-15);
        // Lift the segment off the sphere (by h along +y): through the start
        // of wrapping the actual length's third differences jump (its moment
        // arm has a kink there), the continued length's stay small and the
        // continued arc turns negative.
        let lift = |h: f64| (p1 + DVec3::Y * h, p2 + DVec3::Y * h);
        let continued = |h: f64| {
            let (a, b) = lift(h);
            let (t1, t2, arc) = continued_wrap(a, b, r).unwrap();
            ((t1 - a).length() + arc + (b - t2).length(), arc)
        };
        let actual = |h: f64| {
            let (a, b) = lift(h);
            match wrap_sphere(a, b, r, None) {
                WrapOutcome::Wrapped { r1, r2, arc } => (r1 - a).length() + arc + (b - r2).length(),
                _ => (b - a).length(),
            }
        };
        let third = |f: &dyn Fn(f64) -> f64, h: f64, dh: f64| {
            f(h + 3.0 * dh) - 3.0 * f(h + 2.0 * dh) + 3.0 * f(h + dh) - f(h)
        };
        let (mut crossed, mut kink) = (false, 0.0f64);
        let dh = 2e-4;
        for i in 30..60 {
            let h = i as f64 * dh;
            if continued(h).1 < 0.0 {
                crossed = true;
                let (a, b) = lift(h);
                assert_eq!(wrap_sphere(a, b, r, None), WrapOutcome::NoWrap);
            } else {
                assert!((continued(h).0 - actual(h)).abs() < 1e-15);
            }
            let smooth = third(&|h| continued(h).0, h, dh);
            assert!(
                smooth.abs() < 3e-8,
                "third difference {smooth:e} m at h = {h}"
            );
            kink = kink.max(third(&actual, h, dh).abs());
        }
        assert!(kink > 1e-6, "the actual path shows no kink: {kink:e} m");
        assert!(crossed, "the segment never left the sphere");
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
