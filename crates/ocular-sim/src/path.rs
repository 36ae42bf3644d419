//! Muscle paths: point positions and velocities in ground, sphere wrapping,
//! length, lengthening speed and the forces a tension produces. Knows nothing
//! of muscle physiology.

use glam::{DMat3, DVec3};
use ocular_model::{BodyMotion, GeometryPath, Model, PathPoint, PointLocation};

use crate::wrap::{
    continued_wrap, ellipsoid_polyline_arc, wrap_sphere, wrap_spherical_ellipsoid, WrapOutcome,
};

/// Pose and motion of one body at the current state.
#[derive(Debug, Clone, Copy)]
pub(crate) struct BodyKin {
    pub rotation: DMat3,
    pub origin: DVec3,
    pub omega: DVec3,
    /// Point about which the body rotates (its joint centre), ground.
    pub pivot: DVec3,
    /// Rotating joint index, if any.
    pub joint: Option<usize>,
}

impl BodyKin {
    pub const FIXED: BodyKin = BodyKin {
        rotation: DMat3::IDENTITY,
        origin: DVec3::ZERO,
        omega: DVec3::ZERO,
        pivot: DVec3::ZERO,
        joint: None,
    };

    /// Every body's kinematics before the first evaluation: bodies fixed in
    /// ground at their pose, the rest at [`BodyKin::FIXED`] until evaluated.
    pub fn initial(model: &Model) -> Vec<BodyKin> {
        model
            .bodies
            .iter()
            .map(|b| match &b.motion {
                BodyMotion::Fixed(x) => BodyKin {
                    rotation: x.rotation,
                    origin: x.translation,
                    omega: DVec3::ZERO,
                    pivot: x.translation,
                    joint: None,
                },
                _ => BodyKin::FIXED,
            })
            .collect()
    }

    #[inline]
    pub fn point(&self, p_body: DVec3) -> DVec3 {
        self.rotation * p_body + self.origin
    }

    #[inline]
    pub fn velocity_of(&self, p_ground: DVec3) -> DVec3 {
        self.omega.cross(p_ground - self.pivot)
    }
}

/// Pose of one wrap sphere at the current state: rotation of its frame in
/// ground, its transpose, and its centre, m.
#[derive(Debug, Clone, Copy)]
pub(crate) struct SphereKin {
    pub rotation: DMat3,
    pub rotation_t: DMat3,
    pub centre: DVec3,
}

impl SphereKin {
    /// The pose of `sphere` on its body's current pose `kb`.
    pub fn new(model: &Model, sphere: usize, bodies: &[BodyKin]) -> Self {
        let s = &model.wrap_spheres[sphere];
        let kb = &bodies[s.body];
        let rotation = kb.rotation * s.pose.rotation;
        SphereKin {
            rotation,
            rotation_t: rotation.transpose(),
            centre: kb.point(s.pose.translation),
        }
    }
}

/// One point of the current (wrapped) path.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Node {
    pub body: usize,
    pub pos: DVec3,
    pub vel: DVec3,
    /// dP/dq in ground and the coordinate, for moving points.
    pub moving: Option<(DVec3, usize)>,
    /// Index of the wrap sphere for tangent points.
    pub wrap: Option<usize>,
    /// Unit vector and length of the straight segment to the next node.
    pub dir: DVec3,
    pub len: f64,
}

/// Geometry of one path at the current state.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PathState {
    /// Length, m.
    pub length: f64,
    /// Lengthening speed, m/s.
    pub speed: f64,
    /// Whether the path wraps over its sphere (with a path table, in a cell
    /// where no wrap starts or stops, whether it wraps at the cell's first
    /// grid node).
    pub wrapped: bool,
    /// Previous tangent points in the sphere frame (OpenSim's fallback for a
    /// segment through the centre).
    pub(crate) previous: Option<(DVec3, DVec3)>,
}

/// Value and speed of a coordinate at the current state.
pub(crate) struct CoordValue {
    pub q: f64,
    pub u: f64,
}

/// Computes the current path nodes, length and speed.
pub(crate) fn compute_path(
    model: &Model,
    muscle: usize,
    bodies: &[BodyKin],
    spheres: &[SphereKin],
    coord: &impl Fn(usize) -> CoordValue,
    nodes: &mut Vec<Node>,
    state: &mut PathState,
) {
    let path = point_nodes(model, muscle, bodies, coord, nodes);
    state.wrapped = false;
    if let Some(w) = path.wraps.first() {
        let sphere = &model.wrap_spheres[w.sphere];
        let kb = &bodies[sphere.body];
        let SphereKin {
            rotation: rot,
            rotation_t: rot_t,
            centre,
        } = spheres[w.sphere];
        let to_sphere = |p: DVec3| rot_t * (p - centre);
        // Usually one segment wraps; the shortest detour decides otherwise.
        let mut best: Option<(usize, DVec3, DVec3, f64)> = None;
        let mut best_change = f64::INFINITY;
        let mut candidates = 0;
        let mut a_local = to_sphere(nodes[w.start].pos);
        for i in w.start..w.end {
            let b_local = to_sphere(nodes[i + 1].pos);
            let outcome = if sphere.ellipsoid {
                wrap_spherical_ellipsoid(a_local, b_local, sphere.radius, state.previous)
            } else {
                wrap_sphere(a_local, b_local, sphere.radius, state.previous)
            };
            if let WrapOutcome::Wrapped { r1, r2, arc } = outcome {
                candidates += 1;
                if candidates == 1 {
                    best = Some((i, r1, r2, arc));
                    // An ellipsoid's wrap is mandatory: OpenSim takes the
                    // first segment that wraps.
                    if sphere.ellipsoid {
                        break;
                    }
                } else {
                    let change = |(j, r1, r2, arc): (usize, DVec3, DVec3, f64)| {
                        let (a, b) = (nodes[j].pos, nodes[j + 1].pos);
                        let g1 = rot * r1 + centre;
                        let g2 = rot * r2 + centre;
                        (g1 - a).length() + arc + (b - g2).length() - (b - a).length()
                    };
                    if candidates == 2 {
                        best_change = best.map_or(f64::INFINITY, change);
                    }
                    let c = change((i, r1, r2, arc));
                    if c < best_change {
                        best_change = c;
                        best = Some((i, r1, r2, arc));
                    }
                }
            }
            a_local = b_local;
        }
        if let Some((i, r1, r2, _)) = best {
            state.previous = Some((r1, r2));
            state.wrapped = true;
            insert_tangent_points(
                nodes,
                i,
                [r1, r2],
                (rot, centre),
                (sphere.body, kb),
                w.sphere,
            );
            let arc = best.map_or(0.0, |b| b.3);
            segments(nodes, arc, state);
        } else {
            state.previous = None;
            segments(nodes, 0.0, state);
        }
    } else {
        segments(nodes, 0.0, state);
    }
}

/// One smooth branch of a path near where its wrapping starts or stops.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Branch {
    /// Straight segments, as if there were no wrap sphere.
    Straight,
    /// Wrapping the segment from point `segment` to the next, continued
    /// past where it stops ([`continued_wrap`]).
    Wrapped { segment: usize },
}

/// Computes the nodes, length and speed of one `branch` of a path (what a
/// path table samples on both sides of a wrap onset), and the signed arc
/// length, m (zero when straight); `None` where the branch is undefined.
pub(crate) fn compute_branch(
    model: &Model,
    muscle: usize,
    bodies: &[BodyKin],
    spheres: &[SphereKin],
    coord: &impl Fn(usize) -> CoordValue,
    nodes: &mut Vec<Node>,
    branch: Branch,
) -> Option<(PathState, f64)> {
    let mut state = PathState::default();
    let path = point_nodes(model, muscle, bodies, coord, nodes);
    let Branch::Wrapped { segment: i } = branch else {
        segments(nodes, 0.0, &mut state);
        return Some((state, 0.0));
    };
    let w = path.wraps.first()?;
    if i + 1 >= nodes.len() {
        return None;
    }
    let sphere = &model.wrap_spheres[w.sphere];
    let kb = &bodies[sphere.body];
    let sk = &spheres[w.sphere];
    let (r1, r2, mut arc) = continued_wrap(
        sk.rotation_t * (nodes[i].pos - sk.centre),
        sk.rotation_t * (nodes[i + 1].pos - sk.centre),
        sphere.radius,
    )?;
    if sphere.ellipsoid {
        arc = arc.signum() * ellipsoid_polyline_arc(r1, r2, sphere.radius);
    }
    insert_tangent_points(
        nodes,
        i,
        [r1, r2],
        (sk.rotation, sk.centre),
        (sphere.body, kb),
        w.sphere,
    );
    state.wrapped = arc > 0.0;
    segments(nodes, arc, &mut state);
    Some((state, arc))
}

/// Fills `nodes` with the path points of `muscle` (before any wrapping) and
/// returns its path.
#[inline(always)] // in compute_path's hot loop
fn point_nodes<'m>(
    model: &'m Model,
    muscle: usize,
    bodies: &[BodyKin],
    coord: &impl Fn(usize) -> CoordValue,
    nodes: &mut Vec<Node>,
) -> &'m GeometryPath {
    let path = &model.muscles[muscle].path;
    nodes.clear();
    for p in &path.points {
        nodes.push(point_node(model, p, bodies, coord));
    }
    path
}

/// Inserts tangent points `r` (sphere frame, at `centre` with `rotation` in
/// ground) of wrap sphere `index`, which rides on `body` with kinematics
/// `kb`, after path node `i`.
#[inline(always)] // in compute_path's hot loop
fn insert_tangent_points(
    nodes: &mut Vec<Node>,
    i: usize,
    r: [DVec3; 2],
    (rotation, centre): (DMat3, DVec3),
    (body, kb): (usize, &BodyKin),
    index: usize,
) {
    for (k, r) in r.into_iter().enumerate() {
        let pos = rotation * r + centre;
        nodes.insert(
            i + 1 + k,
            Node {
                body,
                pos,
                vel: kb.velocity_of(pos),
                moving: None,
                wrap: Some(index),
                dir: DVec3::ZERO,
                len: 0.0,
            },
        );
    }
}

/// Segment directions and lengths, then path length and lengthening speed
/// (the speed treats the wrapped arc as its chord, as OpenSim does: both ends
/// ride on the same body, so the chord does not stretch).
fn segments(nodes: &mut [Node], arc: f64, state: &mut PathState) {
    let (mut length, mut speed) = (0.0, 0.0);
    for i in 0..nodes.len() - 1 {
        let r = nodes[i + 1].pos - nodes[i].pos;
        let d = r.length();
        let v = nodes[i + 1].vel - nodes[i].vel;
        let dir = if d > 0.0 { r / d } else { DVec3::ZERO };
        nodes[i].dir = dir;
        nodes[i].len = d;
        speed += if d < f64::EPSILON {
            v.length()
        } else {
            v.dot(dir)
        };
        length += if nodes[i].wrap.is_some() && nodes[i].wrap == nodes[i + 1].wrap {
            arc
        } else {
            d
        };
    }
    state.length = length;
    state.speed = speed;
}

fn point_node(
    model: &Model,
    p: &PathPoint,
    bodies: &[BodyKin],
    coord: &impl Fn(usize) -> CoordValue,
) -> Node {
    let kb = &bodies[p.body];
    match &p.location {
        PointLocation::Fixed(loc) => {
            let pos = kb.point(*loc);
            Node {
                body: p.body,
                pos,
                vel: if kb.joint.is_some() {
                    kb.velocity_of(pos)
                } else {
                    DVec3::ZERO
                },
                moving: None,
                wrap: None,
                dir: DVec3::ZERO,
                len: 0.0,
            }
        }
        PointLocation::Moving {
            functions,
            coordinate,
            packed,
        } => {
            let (local, dpdq, ci, speed) = match coordinate {
                Some(ci) => {
                    let c = &model.coordinates[*ci];
                    let cv = coord(*ci);
                    // Location uses the clamped value; the derivative the raw one (OpenSim).
                    let qc = cv.q.clamp(c.range[0], c.range[1]);
                    if let Some(p3) = packed {
                        let (local, d) = p3.eval(qc, cv.q);
                        let pos = kb.point(local);
                        let dpdq_g = kb.rotation * d;
                        return Node {
                            body: p.body,
                            pos,
                            vel: kb.velocity_of(pos) + dpdq_g * cv.u,
                            moving: Some((dpdq_g, *ci)),
                            wrap: None,
                            dir: DVec3::ZERO,
                            len: 0.0,
                        };
                    }
                    let (x, dx) = functions[0].value_and_derivative(qc, cv.q);
                    let (y, dy) = functions[1].value_and_derivative(qc, cv.q);
                    let (z, dz) = functions[2].value_and_derivative(qc, cv.q);
                    let local = DVec3::new(x, y, z);
                    let d = DVec3::new(dx, dy, dz);
                    (local, d, Some(*ci), cv.u)
                }
                None => (
                    DVec3::new(
                        functions[0].value(0.0),
                        functions[1].value(0.0),
                        functions[2].value(0.0),
                    ),
                    DVec3::ZERO,
                    None,
                    0.0,
                ),
            };
            let pos = kb.point(local);
            let dpdq_g = kb.rotation * dpdq;
            Node {
                body: p.body,
                pos,
                vel: kb.velocity_of(pos) + dpdq_g * speed,
                moving: ci.map(|c| (dpdq_g, c)),
                wrap: None,
                dir: DVec3::ZERO,
                len: 0.0,
            }
        }
    }
}

/// Adds tension `t` of the path in `nodes` to the joint torques (about each
/// rotation centre, ground axes) and to the generalised forces on DoFs.
#[inline(always)] // as wrap_sphere
pub(crate) fn accumulate_tension(
    model: &Model,
    bodies: &[BodyKin],
    nodes: &[Node],
    t: f64,
    torque: &mut [DVec3],
    gen: &mut [f64],
) {
    apply_tension(
        nodes,
        t,
        |body, p, f| {
            let kb = &bodies[body];
            if let Some(j) = kb.joint {
                torque[j] += (p - kb.pivot).cross(f);
            }
        },
        |ci, f| {
            if let Some(k) = model.coordinates[ci].dof {
                gen[k] += f;
            }
        },
    );
}

/// Coincident path points (≈ Simbody's SignificantReal), m: no force direction.
const SIGNIFICANT_LENGTH: f64 = 1.8e-14;

/// Applies a path tension `t` (N) the way OpenSim's `GeometryPath` does:
/// a point force on each end of every segment that joins two bodies, and for
/// each moving end point the generalised force dP/dq·F on its coordinate.
pub(crate) fn apply_tension(
    nodes: &[Node],
    t: f64,
    mut point_force: impl FnMut(usize, DVec3, DVec3),
    mut generalized: impl FnMut(usize, f64),
) {
    for s in nodes.windows(2) {
        let (a, b) = (&s[0], &s[1]);
        if a.body == b.body {
            continue;
        }
        if a.len < SIGNIFICANT_LENGTH {
            continue;
        }
        let f = a.dir * t;
        point_force(a.body, a.pos, f);
        point_force(b.body, b.pos, -f);
        if let Some((dpdq, c)) = a.moving {
            generalized(c, dpdq.dot(f));
        }
        if let Some((dpdq, c)) = b.moving {
            generalized(c, dpdq.dot(-f));
        }
    }
}
