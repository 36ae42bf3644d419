//! Tabulated muscle paths: each path's length, its lengthening speed per unit
//! globe angular velocity and its generalised force per newton of tension, as
//! functions of its globe's three angles — sampled from the exact geometry
//! ([`crate::path`]) on a grid over the coordinates' ranges and interpolated
//! tricubically (Catmull–Rom, C¹ across cells).
//!
//! Why: the exact path (moving pulley points, sphere wrapping, segments) is
//! about 70 % of an evaluation, while a path of this model depends only on its
//! globe's pose, a smooth function of three angles away from the surfaces
//! where its wrapping starts or stops. Where a cell's stencil straddles the
//! start of wrapping, both sides are smooth functions too: the straight path,
//! and the wrapped path continued past its start
//! ([`crate::wrap::continued_wrap`]); the table holds both there and picks
//! one by the sign of the interpolated, continued arc. Where the stencil sees
//! any other change (the wrap moves to another segment or jumps sides, a
//! clamped pulley reaches its range end), or the globe leaves the grid, that
//! muscle's path is computed exactly, so a table never interpolates across a
//! kink. OpenSim has the same idea as `FunctionBasedPath`; here the functions
//! are sampled, not fitted.

use std::fmt;
use std::str::FromStr;
use std::sync::{Arc, Mutex};

use glam::DVec3;
use ocular_model::{BodyMotion, JointRotation, Model, PointLocation};

use crate::error::SimError;
use crate::path::{
    accumulate_tension, compute_branch, compute_path, BodyKin, Branch, CoordValue, Node, PathState,
    SphereKin,
};

/// Values per muscle and grid node: length (m), speed per unit angular
/// velocity (3, m/rad), generalised force per unit tension (3, m).
pub(crate) const PER_MUSCLE: usize = 7;

/// How far the grid reaches beyond each coordinate's range, rad (20°): the
/// paper's model integrates past its ±40° ranges (OpenSim does not enforce
/// them), and random excitations drive the globes there.
const MARGIN: f64 = 20.0 * std::f64::consts::PI / 180.0;

/// Largest interpolation error a cell may show at its centre: path length,
/// m (0.0025 % of a 40 mm path) ...
const LENGTH_TOLERANCE: f64 = 1e-6;
/// ... and speed per angular velocity or force per tension, m (0.1 % of a
/// 10 mm moment arm).
const ARM_TOLERANCE: f64 = 1e-5;

/// Largest |force per tension + speed gradient| on an axis without moving
/// points for which the force is not stored, m (round-off is ~1e-19).
const IDENTITY_TOLERANCE: f64 = 1e-12;

/// Most muscles one globe's table holds (one bit each in a cell mask).
const MAX_SLOTS: usize = 64;

/// Tabulated paths of a [`Model`] (see the module docs). Build it once with
/// [`PathTable::build`] and share it between [`crate::Data`]s of that model
/// with [`crate::Data::set_path_table`].
#[derive(Debug, PartialEq)]
pub struct PathTable {
    pub(crate) joints: Vec<JointTable>,
    /// Per muscle: (joint table, slot), when its path is tabulated.
    pub(crate) slot: Vec<Option<(usize, usize)>>,
    /// Offset of each joint table's interpolated values in a scratch buffer.
    pub(crate) offset: Vec<usize>,
    /// Total scratch length.
    pub(crate) scratch_len: usize,
    /// The model it was built for.
    model: Model,
    nodes_per_axis: usize,
}

/// How each evaluation computes the muscle paths.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Paths {
    /// The exact geometry (OpenSim's computation), every evaluation.
    #[default]
    Exact,
    /// A [`PathTable`] with this many grid nodes along each coordinate range.
    Table {
        /// Nodes along each coordinate's range (4..=200).
        nodes_per_axis: usize,
    },
}

impl Paths {
    /// The table ocular uses by default for speed: 25 nodes over ±40°
    /// (3.3° spacing).
    pub const TABLE: Paths = Paths::Table {
        nodes_per_axis: Paths::DEFAULT_NODES,
    };
    /// Nodes per axis of [`Paths::TABLE`].
    pub const DEFAULT_NODES: usize = 25;

    /// The shared table this setting needs for `model` (`None` for exact).
    pub fn table(&self, model: &Model) -> Result<Option<SharedPathTable>, SimError> {
        match *self {
            Paths::Exact => Ok(None),
            Paths::Table { nodes_per_axis } => PathTable::shared(model, nodes_per_axis).map(Some),
        }
    }
}

impl fmt::Display for Paths {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Paths::Exact => write!(f, "exact"),
            Paths::Table { nodes_per_axis } => write!(f, "table:{nodes_per_axis}"),
        }
    }
}

impl FromStr for Paths {
    type Err = SimError;

    /// `exact`, `table` ([`Paths::TABLE`]) or `table:N`.
    fn from_str(s: &str) -> Result<Self, SimError> {
        let bad =
            || SimError::InvalidPathTable(format!("unknown paths '{s}' (exact, table or table:N)"));
        match s.split_once(':') {
            None if s == "exact" => Ok(Paths::Exact),
            None if s == "table" => Ok(Paths::TABLE),
            Some(("table", n)) => {
                let nodes_per_axis: usize = n.parse().map_err(|_| bad())?;
                check_nodes(nodes_per_axis)?;
                Ok(Paths::Table { nodes_per_axis })
            }
            _ => Err(bad()),
        }
    }
}

serde_as_spec!(Paths);

/// The table of one rotating joint's muscles.
#[derive(Debug, PartialEq)]
pub(crate) struct JointTable {
    pub first_dof: usize,
    lo: [f64; 3],
    inv_h: [f64; 3],
    /// Nodes per axis (the stored grid adds one extrapolated node at each end).
    n: [usize; 3],
    /// Values the contraction sums per node: `pitch` rounded up to whole
    /// `LANES` (those past `pitch` are the next node's, and unused).
    pub stride: usize,
    /// Spacing of nodes in `values`: the values a node uses, unpadded, so an
    /// evaluation's stencils span fewer cache lines (L1 misses −14 %).
    pitch: usize,
    /// Where each slot's values sit in a node (see [`SlotLayout`]).
    layout: Vec<SlotLayout>,
    /// Per slot: the length at the grid's centre node, m; the table stores
    /// lengths relative to it so that the f32 interpolant keeps ~1e-9 m.
    pub length_ref: Vec<f64>,
    /// Node-major values on the extended grid, each in its `units`: half
    /// of f32's memory traffic (a stencil spans 3.7 KB instead of 7.4 KB;
    /// L1 misses per bench step −35 %), at a rounding of half a unit (for
    /// the paper's model ≤ 0.23 µm of length, under a quarter of
    /// `LENGTH_TOLERANCE`), which the build's cell checks include.
    values: Vec<i16>,
    /// Per value of a node (`stride` long): how it is stored.
    units: Vec<Unit>,
    /// Per cell, bit s: slot s is interpolated there (its stencil is one
    /// smooth branch, or two in `branched`, and passed the build's checks).
    smooth: Vec<u64>,
    /// Per cell, bit s: slot s wraps at the cell's first node.
    wrapped: Vec<u64>,
    /// Slots (muscles) per node.
    slots: usize,
    /// Per cell, bit s: slot s's stencil spans where its wrapping starts or
    /// stops, and it is interpolated on each smooth branch (`wrapped_branch`
    /// and `straight_branch`).
    branched: Vec<u64>,
    /// Per node of the extended grid and slot, its record in the branches
    /// (0, a record of zeros, where no two-branch cell needs one).
    branch_index: Vec<u32>,
    /// Records of `BRANCH_VALUES` values: the continued wrapped path's length
    /// (relative to `length_ref`), speed gradient (3) and force per tension
    /// (3), then the continued wrap's signed arc, m.
    wrapped_branch: Vec<i16>,
    /// The same for the straight path (the same arc last): an evaluation
    /// reads the branch its cell's first node is on and, only where the arc
    /// says otherwise, the other one. Half the bytes of a record of both
    /// keep an evaluation's working set nearer the L1 cache.
    straight_branch: Vec<i16>,
    /// Per slot: how each value of both branches' records is stored.
    branch_units: Vec<[Unit; BRANCH_VALUES]>,
}

/// The current cell of a [`JointTable`]: its slot masks, and its stencil
/// (first node of each run of four, and the 64 weights) for
/// [`JointTable::branch_values`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct Stencil {
    pub smooth: u64,
    pub wrapped: u64,
    pub branched: u64,
    nodes: [u32; 16],
    w: [f32; 64],
}

impl Default for Stencil {
    fn default() -> Self {
        Stencil {
            smooth: 0,
            wrapped: 0,
            branched: 0,
            nodes: [0; 16],
            w: [0.0; 64],
        }
    }
}

/// Values per slot and node in each branch's records.
const BRANCH_VALUES: usize = 8;

/// A slot's values in a node: length and speed gradient at `offset`..+4,
/// then the force per tension of each axis whose coordinate drives one of its
/// moving points. On the other axes the force per tension is minus the speed
/// gradient (virtual work; checked on every sample at build), so it is not
/// stored: fewer values, a narrower kernel.
#[derive(Debug, Clone, PartialEq)]
struct SlotLayout {
    offset: usize,
    force: [Option<usize>; 3],
}

/// SIMD width of the interpolation kernel, f32 lanes.
pub(crate) const LANES: usize = 16;

/// `a + w·x`, fused where the CPU has FMA (one rounding; an FMA machine's
/// bits then differ from an older one's, as its libm's do).
#[inline(always)]
fn madd<const FMA: bool>(a: f32, w: f32, x: f32) -> f32 {
    if FMA {
        w.mul_add(x, a)
    } else {
        a + w * x
    }
}

/// Weighted sum of the 64 stencil nodes' values: `rows` are the offsets of
/// the 16 runs of 4 consecutive nodes. A fixed order (even runs, odd runs,
/// then their sum) on every target.
#[multiversion::multiversion(targets("x86_64+avx512f", "x86_64+avx2+fma", "x86_64+avx"))]
fn contract(
    values: &[i16],
    units: &[Unit],
    rows: &[usize; 16],
    w: &[f32; 64],
    pitch: usize,
    out: &mut [f32],
) {
    if multiversion::target::target_cfg_f!(target_feature = "fma") {
        contract_with::<true>(values, units, rows, w, pitch, out);
    } else {
        contract_with::<false>(values, units, rows, w, pitch, out);
    }
}

#[inline(always)]
fn contract_with<const FMA: bool>(
    values: &[i16],
    units: &[Unit],
    rows: &[usize; 16],
    w: &[f32; 64],
    pitch: usize,
    out: &mut [f32],
) {
    let stride = units.len();
    // Two LANES-wide chunks at a time, each summed in two halves: four
    // independent add chains per lane hide the adds' latency (one chain
    // per lane was latency-bound). A fixed-size accumulator stays in
    // registers where a wider or runtime-sized one gets split into odd pieces.
    let mut c = 0;
    while c + 2 * LANES <= stride {
        let acc = weighted_sum::<{ 2 * LANES }, FMA>(values, rows, w, pitch, c);
        for ((o, a), s) in out[c..c + 2 * LANES].iter_mut().zip(acc).zip(&units[c..]) {
            *o = madd::<FMA>(s.mid, a, s.unit);
        }
        c += 2 * LANES;
    }
    if c < stride {
        let acc = weighted_sum::<LANES, FMA>(values, rows, w, pitch, c);
        for ((o, a), s) in out[c..c + LANES].iter_mut().zip(acc).zip(&units[c..]) {
            *o = madd::<FMA>(s.mid, a, s.unit);
        }
    }
}

/// [`contract`]'s sum for the `W` values from offset `c` of each node.
#[inline(always)]
fn weighted_sum<const W: usize, const FMA: bool>(
    values: &[i16],
    rows: &[usize; 16],
    w: &[f32; 64],
    stride: usize,
    c: usize,
) -> [f32; W] {
    let run = |r: usize| &values[rows[r] + c..rows[r] + c + 3 * stride + W];
    stencil_sum::<W, FMA>(run, stride, w)
}

/// The sum over the 16 runs of 4 nodes (`run(r)`: run r's values, a node's
/// `W` every `spacing`) weighted by `w`: even runs, odd runs, then the two.
#[inline(always)]
fn stencil_sum<'a, const W: usize, const FMA: bool>(
    run: impl Fn(usize) -> &'a [i16],
    spacing: usize,
    w: &[f32; 64],
) -> [f32; W] {
    let mut even = [0f32; W];
    let mut odd = [0f32; W];
    for pair in 0..8 {
        let (r0, r1) = (2 * pair, 2 * pair + 1);
        let (b0, b1) = (run(r0), run(r1));
        for k in 0..4 {
            let (w0, w1) = (w[4 * r0 + k], w[4 * r1 + k]);
            let v0 = &b0[k * spacing..k * spacing + W];
            let v1 = &b1[k * spacing..k * spacing + W];
            for l in 0..W {
                even[l] = madd::<FMA>(even[l], w0, f32::from(v0[l]));
                odd[l] = madd::<FMA>(odd[l], w1, f32::from(v1[l]));
            }
        }
    }
    for (e, o) in even.iter_mut().zip(odd) {
        *e += o;
    }
    even
}

/// Weighted sum over the 64 stencil nodes of slot `s`'s branch records
/// (`index` per node and slot, `slots` per node; the four nodes of a run
/// have consecutive records), in the same fixed order as [`contract`].
#[multiversion::multiversion(targets("x86_64+avx512f", "x86_64+avx2+fma", "x86_64+avx"))]
fn contract_branch(
    records: &[i16],
    index: &[u32],
    nodes: &[u32; 16],
    w: &[f32; 64],
    slots: usize,
    s: usize,
    out: &mut [f32; BRANCH_VALUES],
) {
    if multiversion::target::target_cfg_f!(target_feature = "fma") {
        contract_branch_with::<true>(records, index, nodes, w, slots, s, out);
    } else {
        contract_branch_with::<false>(records, index, nodes, w, slots, s, out);
    }
}

#[inline(always)]
fn contract_branch_with<const FMA: bool>(
    records: &[i16],
    index: &[u32],
    nodes: &[u32; 16],
    w: &[f32; 64],
    slots: usize,
    s: usize,
    out: &mut [f32; BRANCH_VALUES],
) {
    let run = |r: usize| {
        let rec = index[nodes[r] as usize * slots + s] as usize * BRANCH_VALUES;
        &records[rec..rec + 4 * BRANCH_VALUES]
    };
    *out = stencil_sum::<BRANCH_VALUES, FMA>(run, BRANCH_VALUES, w);
}

/// How a value is stored in an `i16`: `mid + q·unit`, from the range it
/// takes over the table.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Unit {
    mid: f32,
    unit: f32,
}

impl Unit {
    const NONE: Unit = Unit {
        mid: 0.0,
        unit: 1.0,
    };

    /// The unit spanning `values`.
    fn spanning(values: impl Iterator<Item = f64>) -> Unit {
        let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
        if hi <= lo {
            return Unit {
                mid: if lo.is_finite() { lo as f32 } else { 0.0 },
                unit: 1.0,
            };
        }
        let mid = (0.5 * (lo + hi)) as f32;
        let half = (hi - f64::from(mid)).max(f64::from(mid) - lo);
        Unit {
            mid,
            unit: (half / f64::from(i16::MAX)) as f32,
        }
    }

    fn quantize(self, v: f64) -> i16 {
        let x = ((v - f64::from(self.mid)) / f64::from(self.unit)).round();
        x.clamp(-f64::from(i16::MAX), f64::from(i16::MAX)) as i16
    }
}

/// `values` (`pitch` per node) quantized per value (units `stride` long,
/// the padding's `Unit::NONE`), padded for the contraction's last node.
fn quantize(values: &[f64], pitch: usize, stride: usize) -> (Vec<i16>, Vec<Unit>) {
    let mut units = vec![Unit::NONE; stride];
    for (c, u) in units.iter_mut().enumerate().take(pitch) {
        *u = Unit::spanning(values.iter().skip(c).step_by(pitch).copied());
    }
    let mut q: Vec<i16> = values
        .iter()
        .enumerate()
        .map(|(i, &v)| units[i % pitch].quantize(v))
        .collect();
    q.resize(values.len() + stride - pitch, 0);
    (q, units)
}

/// Grid nodes per axis a table accepts: at least a cubic stencil.
fn check_nodes(nodes_per_axis: usize) -> Result<(), SimError> {
    if (4..=200).contains(&nodes_per_axis) {
        Ok(())
    } else {
        Err(SimError::InvalidPathTable(format!(
            "nodes per axis must be in 4..=200, got {nodes_per_axis}"
        )))
    }
}

/// Which rotating joint a muscle's path depends on, if it depends on one only
/// (points and wrap spheres on fixed bodies or that joint's body, moving
/// points driven by that joint's coordinates).
fn path_joint(model: &Model, muscle: usize) -> Option<usize> {
    let path = &model.muscles[muscle].path;
    let mut joint = None;
    let mut on = |body: usize| -> bool {
        match model.bodies[body].motion {
            BodyMotion::Ground | BodyMotion::Fixed(_) => true,
            BodyMotion::Rotating(j) => *joint.get_or_insert(j) == j,
        }
    };
    for p in &path.points {
        if !on(p.body) {
            return None;
        }
    }
    for w in &path.wraps {
        if !on(model.wrap_spheres[w.sphere].body) {
            return None;
        }
    }
    let joint = joint?;
    // A coupled joint's paths depend on its leader's coordinates.
    if model.joints[joint].follows.is_some() {
        return None;
    }
    for p in &path.points {
        if let PointLocation::Moving {
            coordinate: Some(ci),
            ..
        } = &p.location
        {
            if model.coordinates[*ci].joint != joint || model.coordinates[*ci].dof.is_none() {
                return None;
            }
        }
    }
    Some(joint)
}

/// Catmull–Rom weights of the four stencil nodes at fraction `t` of a cell.
#[inline]
fn weights(t: f64) -> [f64; 4] {
    let t2 = t * t;
    let t3 = t2 * t;
    [
        0.5 * (-t3 + 2.0 * t2 - t),
        0.5 * (3.0 * t3 - 5.0 * t2 + 2.0),
        0.5 * (-3.0 * t3 + 4.0 * t2 + t),
        0.5 * (t3 - t2),
    ]
}

/// One exact sample: per slot the `PER_MUSCLE` values and the wrap flag
/// (0: not wrapped, otherwise 1 + the index of the first tangent node).
struct Sampler<'a> {
    model: &'a Model,
    joint: usize,
    muscles: &'a [usize],
    bodies: Vec<BodyKin>,
    spheres: Vec<SphereKin>,
    nodes: Vec<Node>,
    torque: Vec<DVec3>,
    gen: Vec<f64>,
}

impl<'a> Sampler<'a> {
    fn new(model: &'a Model, joint: usize, muscles: &'a [usize]) -> Self {
        let bodies = BodyKin::initial(model);
        Sampler {
            model,
            joint,
            muscles,
            bodies,
            spheres: Vec::with_capacity(model.wrap_spheres.len()),
            nodes: Vec::new(),
            torque: vec![DVec3::ZERO; model.joints.len()],
            gen: vec![0.0; model.dof_count()],
        }
    }

    /// Puts the globe at angles `q`.
    fn set_pose(&mut self, q: [f64; 3]) -> BodyKin {
        let model = self.model;
        let jt = &model.joints[self.joint];
        let pose = jt.body_pose(DVec3::from_array(q));
        self.spheres.clear();
        let kin = BodyKin {
            rotation: pose.rotation,
            origin: pose.translation,
            omega: DVec3::ZERO,
            pivot: jt.center(),
            joint: Some(self.joint),
        };
        self.bodies[jt.body] = kin;
        for k in 0..model.wrap_spheres.len() {
            self.spheres.push(SphereKin::new(model, k, &self.bodies));
        }
        kin
    }

    /// The `PER_MUSCLE` values of one path at angles `q` into `v`, from
    /// `path` (which computes the nodes for one unit angular velocity);
    /// returns what the last `path` call returned.
    fn values<T>(
        &mut self,
        q: [f64; 3],
        v: &mut [f64],
        mut path: impl FnMut(&Self, &dyn Fn(usize) -> CoordValue, &mut Vec<Node>, &mut PathState) -> T,
    ) -> (T, PathState) {
        let model = self.model;
        let jt = &model.joints[self.joint];
        let b = jt.first_dof;
        let mut kin = self.set_pose(q);
        // ω_F = h·u: the identity for Euler angles (u = ω), the axes for a
        // CustomJoint (u = q̇).
        let h = match &jt.rotation {
            JointRotation::EulerXyz => None,
            JointRotation::Axes(a) => Some(
                a.kinematics(DVec3::from_array(q))
                    .velocity_map(a, DVec3::ZERO)
                    .0,
            ),
        };
        let mut state = PathState::default();
        let mut nodes = std::mem::take(&mut self.nodes);
        let mut last = None;
        for axis in 0..3 {
            let mut u = [0.0; 3];
            u[axis] = 1.0;
            let w = DVec3::from_array(u);
            kin.omega = jt.ground_to_f.rotation * h.map_or(w, |h| h * w);
            self.bodies[jt.body] = kin;
            let coord = |ci: usize| {
                let c = &model.coordinates[ci];
                match c.dof {
                    Some(d) if d >= b && d < b + 3 => CoordValue {
                        q: q[d - b],
                        u: u[d - b],
                    },
                    _ => CoordValue {
                        q: c.default_value,
                        u: 0.0,
                    },
                }
            };
            state.previous = None;
            last = Some(path(self, &coord, &mut nodes, &mut state));
            v[0] = state.length;
            v[1 + axis] = state.speed;
        }
        self.torque.iter_mut().for_each(|t| *t = DVec3::ZERO);
        self.gen.iter_mut().for_each(|g| *g = 0.0);
        accumulate_tension(
            model,
            &self.bodies,
            &nodes,
            1.0,
            &mut self.torque,
            &mut self.gen,
        );
        let mut t = jt.ground_to_f.rotation.transpose() * self.torque[self.joint];
        if let Some(h) = h {
            t = h.transpose() * t;
        }
        for k in 0..3 {
            v[4 + k] = t[k] + self.gen[b + k];
        }
        self.nodes = nodes;
        let Some(last) = last else {
            unreachable!("three axes")
        };
        (last, state)
    }

    /// Samples the slots in mask `slots` at angles `q`: their values into
    /// `out`, their wrap flags into `flags`.
    fn sample(&mut self, q: [f64; 3], slots: u64, out: &mut [f64], flags: &mut [u8]) {
        let (model, muscles) = (self.model, self.muscles);
        for (s, &m) in muscles.iter().enumerate() {
            if slots >> s & 1 == 0 {
                continue;
            }
            let v = &mut out[s * PER_MUSCLE..(s + 1) * PER_MUSCLE];
            let (first, state) = self.values(q, v, |me, coord, nodes, state| {
                compute_path(model, m, &me.bodies, &me.spheres, &coord, nodes, state);
                nodes.iter().position(|n| n.wrap.is_some())
            });
            flags[s] = if state.wrapped {
                first.map_or(1, |i| (i + 1).min(255) as u8)
            } else {
                0
            };
        }
    }

    /// Slot `s`'s values on one `branch` at angles `q` into `v`, and the
    /// signed arc, m; `None` where the branch is undefined.
    fn sample_branch(
        &mut self,
        q: [f64; 3],
        s: usize,
        branch: Branch,
        v: &mut [f64],
    ) -> Option<f64> {
        let (model, m) = (self.model, self.muscles[s]);
        let (arc, _) = self.values(q, v, |me, coord, nodes, state| {
            let (b, arc) =
                compute_branch(model, m, &me.bodies, &me.spheres, &coord, nodes, branch)?;
            *state = b;
            Some(arc)
        });
        arc
    }
}

impl PathTable {
    /// Samples every path that depends on one globe only, on a grid of
    /// `nodes_per_axis` nodes along each of that globe's coordinate ranges
    /// (at least 4). Costs `nodes_per_axis³` exact path evaluations per
    /// globe, spread over up to one thread per globe.
    pub fn build(model: &Model, nodes_per_axis: usize) -> Result<PathTable, SimError> {
        check_nodes(nodes_per_axis)?;
        let mut per_joint: Vec<Vec<usize>> = vec![Vec::new(); model.joints.len()];
        for m in 0..model.muscles.len() {
            if let Some(j) = path_joint(model, m) {
                if per_joint[j].len() < MAX_SLOTS {
                    per_joint[j].push(m);
                }
            }
        }
        let mut ranges = Vec::new();
        for (j, jt) in model.joints.iter().enumerate() {
            let mut lo = [0.0; 3];
            let mut hi = [0.0; 3];
            for a in 0..3 {
                let c = &model.coordinates[jt.rotation_coords[a]];
                lo[a] = c.range[0];
                hi[a] = c.range[1];
                if !(lo[a].is_finite() && hi[a].is_finite() && hi[a] > lo[a]) {
                    per_joint[j].clear();
                }
            }
            ranges.push((lo, hi));
        }
        let built: Result<Vec<Option<JointTable>>, SimError> = std::thread::scope(|scope| {
            let handles: Vec<_> = per_joint
                .iter()
                .enumerate()
                .map(|(j, muscles)| {
                    let (lo, hi) = ranges[j];
                    scope.spawn(move || {
                        (!muscles.is_empty())
                            .then(|| JointTable::build(model, j, muscles, lo, hi, nodes_per_axis))
                    })
                })
                .collect();
            // A failed build is an error, not a silent fall-back to exact paths.
            handles
                .into_iter()
                .enumerate()
                .map(|(j, h)| {
                    h.join().map_err(|_| {
                        SimError::InvalidPathTable(format!(
                            "building the table of joint {} failed",
                            model.joints[j].name
                        ))
                    })
                })
                .collect()
        });
        let built = built?;
        let mut joints = Vec::new();
        let mut slot = vec![None; model.muscles.len()];
        let mut offset = Vec::new();
        let mut scratch_len = 0;
        for (j, t) in built.into_iter().enumerate() {
            let Some(t) = t else { continue };
            for (s, &m) in per_joint[j].iter().enumerate() {
                slot[m] = Some((joints.len(), s));
            }
            offset.push(scratch_len);
            scratch_len += t.stride;
            joints.push(t);
        }
        Ok(PathTable {
            joints,
            slot,
            offset,
            scratch_len,
            model: model.clone(),
            nodes_per_axis,
        })
    }

    /// The table of `model` at `nodes_per_axis`, built once per process and
    /// shared (environments created one by one, e.g. from Python, share one
    /// table). The process keeps the last few tables it built.
    pub fn shared(model: &Model, nodes_per_axis: usize) -> Result<SharedPathTable, SimError> {
        const KEEP: usize = 4;
        static CACHE: Mutex<Vec<SharedPathTable>> = Mutex::new(Vec::new());
        let mut cache = CACHE.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(i) = cache
            .iter()
            .position(|t| t.nodes_per_axis == nodes_per_axis && t.model == *model)
        {
            let t = cache.remove(i);
            cache.push(t.clone());
            return Ok(t);
        }
        let t = Arc::new(PathTable::build(model, nodes_per_axis)?);
        if cache.len() >= KEEP {
            cache.remove(0);
        }
        cache.push(t.clone());
        Ok(t)
    }

    /// Nodes per axis of the grid.
    pub fn nodes_per_axis(&self) -> usize {
        self.nodes_per_axis
    }

    /// Memory the tables hold, bytes.
    pub fn memory_bytes(&self) -> usize {
        self.joints
            .iter()
            .map(|j| {
                (j.values.len() + j.wrapped_branch.len() + j.straight_branch.len()) * 2
                    + j.branch_index.len() * 4
                    + (j.smooth.len() + j.wrapped.len() + j.branched.len()) * 8
            })
            .sum()
    }

    /// How many muscle paths are tabulated.
    pub fn tabulated_muscles(&self) -> usize {
        self.slot.iter().filter(|s| s.is_some()).count()
    }

    /// Whether this table was built for `model`.
    pub(crate) fn fits(&self, model: &Model) -> bool {
        self.model == *model
    }
}

impl JointTable {
    fn build(
        model: &Model,
        joint: usize,
        muscles: &[usize],
        lo: [f64; 3],
        hi: [f64; 3],
        nodes: usize,
    ) -> JointTable {
        let ns = muscles.len();
        let used = ns * PER_MUSCLE;
        let jt = &model.joints[joint];
        // Grid: `nodes` over each range, extended by MARGIN on each side with
        // a node on each range end, where clamped pulleys kink the paths.
        let mut start = [0.0; 3];
        let mut h = [0.0; 3];
        let mut n = [0usize; 3];
        for a in 0..3 {
            h[a] = (hi[a] - lo[a]) / (nodes - 1) as f64;
            let extra = (MARGIN / h[a]).ceil() as usize;
            start[a] = lo[a] - extra as f64 * h[a];
            n[a] = nodes + 2 * extra;
        }
        // Axes whose coordinate drives a moving point of each slot.
        let moving: Vec<[bool; 3]> = muscles
            .iter()
            .map(|&m| {
                let mut axes = [false; 3];
                for p in &model.muscles[m].path.points {
                    if let PointLocation::Moving {
                        coordinate: Some(ci),
                        ..
                    } = &p.location
                    {
                        if let Some(a) = jt.rotation_coords.iter().position(|c| c == ci) {
                            axes[a] = true;
                        }
                    }
                }
                axes
            })
            .collect();
        let total = n[0] * n[1] * n[2];
        let index = |i: usize, j: usize, k: usize| (i * n[1] + j) * n[2] + k;
        let mut real = vec![0.0; total * used];
        let mut flags = vec![0u16; total * ns];
        let mut wrap = vec![0u8; ns];
        let mut sampler = Sampler::new(model, joint, muscles);
        for i in 0..n[0] {
            for j in 0..n[1] {
                for k in 0..n[2] {
                    let node = index(i, j, k);
                    let q = [
                        start[0] + i as f64 * h[0],
                        start[1] + j as f64 * h[1],
                        start[2] + k as f64 * h[2],
                    ];
                    sampler.sample(
                        q,
                        u64::MAX,
                        &mut real[node * used..(node + 1) * used],
                        &mut wrap,
                    );
                    // Flag: the wrapping, and the side of each range its
                    // moving points are clamped to (tolerant of the node
                    // that sits on the range end).
                    for s in 0..ns {
                        let mut f = u16::from(wrap[s]);
                        for a in 0..3 {
                            if moving[s][a] {
                                let tol = 1e-9 * h[a];
                                let side = if q[a] < lo[a] - tol {
                                    1
                                } else if q[a] > hi[a] + tol {
                                    2
                                } else {
                                    0
                                };
                                f |= side << (8 + 2 * a);
                            }
                        }
                        flags[node * ns + s] = f;
                    }
                }
            }
        }
        // Axes where the force per tension must be stored: those driving
        // moving points, and any where it is not minus the speed gradient.
        let mut explicit: Vec<[bool; 3]> = moving.clone();
        for node in 0..total {
            for (s, e) in explicit.iter_mut().enumerate() {
                let v = &real[node * used + s * PER_MUSCLE..][..PER_MUSCLE];
                for a in 0..3 {
                    if (v[4 + a] + v[1 + a]).abs() > IDENTITY_TOLERANCE {
                        e[a] = true;
                    }
                }
            }
        }
        let mut layout = Vec::with_capacity(ns);
        let mut width = 0;
        for e in &explicit {
            let offset = width;
            width += 4;
            let mut force = [None; 3];
            for a in 0..3 {
                if e[a] {
                    force[a] = Some(width - offset);
                    width += 1;
                }
            }
            layout.push(SlotLayout { offset, force });
        }
        let stride = width.div_ceil(LANES) * LANES;
        let pack = |src: &[f64], dst: &mut [f64]| {
            for (s, l) in layout.iter().enumerate() {
                let v = &src[s * PER_MUSCLE..(s + 1) * PER_MUSCLE];
                dst[l.offset..l.offset + 4].copy_from_slice(&v[..4]);
                for a in 0..3 {
                    if let Some(i) = l.force[a] {
                        dst[l.offset + i] = v[4 + a];
                    }
                }
            }
        };
        let centre = index(n[0] / 2, n[1] / 2, n[2] / 2) * used;
        let length_ref: Vec<f64> = (0..ns).map(|s| real[centre + s * PER_MUSCLE]).collect();
        for node in 0..total {
            for (s, l) in length_ref.iter().enumerate() {
                real[node * used + s * PER_MUSCLE] -= l;
            }
        }
        // Ghost nodes extend each axis by cubic extrapolation, so the end
        // cells use one-sided cubic stencils.
        let m = [n[0] + 2, n[1] + 2, n[2] + 2];
        let taps = |a: usize, g: usize| -> Vec<(f64, usize)> {
            let na = n[a];
            if g == 0 {
                vec![(3.0, 0), (-3.0, 1), (1.0, 2)]
            } else if g == na + 1 {
                vec![(3.0, na - 1), (-3.0, na - 2), (1.0, na - 3)]
            } else {
                vec![(1.0, g - 1)]
            }
        };
        let pitch = width;
        let mut real_values = vec![0.0; m[0] * m[1] * m[2] * pitch];
        let mut acc = vec![0.0f64; used];
        for gi in 0..m[0] {
            for gj in 0..m[1] {
                for gk in 0..m[2] {
                    acc.iter_mut().for_each(|a| *a = 0.0);
                    for &(ci, ri) in &taps(0, gi) {
                        for &(cj, rj) in &taps(1, gj) {
                            for &(ck, rk) in &taps(2, gk) {
                                let c = ci * cj * ck;
                                let src = index(ri, rj, rk) * used;
                                for (a, r) in acc.iter_mut().zip(&real[src..src + used]) {
                                    *a += c * r;
                                }
                            }
                        }
                    }
                    let dst = ((gi * m[1] + gj) * m[2] + gk) * pitch;
                    pack(&acc, &mut real_values[dst..dst + pitch]);
                }
            }
        }
        let (values, units) = quantize(&real_values, pitch, stride);
        let cells = [n[0] - 1, n[1] - 1, n[2] - 1];
        let n_cells = cells[0] * cells[1] * cells[2];
        let mut smooth = vec![0u64; n_cells];
        let mut wrapped = vec![0u64; n_cells];
        // Stencils that see a slot's wrapping start or stop on one segment,
        // with the same pulley clamping throughout, away from the ghost
        // nodes: (cell, slot, segment) candidates for two-branch
        // interpolation, and for each (node, slot) the segment it serves.
        let mut candidates = Vec::new();
        let mut segment_of = vec![0u8; total * ns];
        let span = |a: usize, c: usize| c.saturating_sub(1)..=(c + 2).min(n[a] - 1);
        for ci in 0..cells[0] {
            for cj in 0..cells[1] {
                for ck in 0..cells[2] {
                    let cell = (ci * cells[1] + cj) * cells[2] + ck;
                    let first = index(ci, cj, ck) * ns;
                    let mut same = u64::MAX >> (64 - ns);
                    // Per slot: the wrap flag seen on the stencil's wrapped
                    // nodes (0 none yet, u16::MAX more than one).
                    let mut onset = [0u16; MAX_SLOTS];
                    for i in span(0, ci) {
                        for j in span(1, cj) {
                            for k in span(2, ck) {
                                let node = index(i, j, k) * ns;
                                for s in 0..ns {
                                    let (f, f0) = (flags[node + s], flags[first + s]);
                                    if f != f0 {
                                        same &= !(1u64 << s);
                                    }
                                    let w = f & 0xff;
                                    if f >> 8 != f0 >> 8 {
                                        onset[s] = u16::MAX;
                                    } else if w != 0 && onset[s] != w {
                                        onset[s] = if onset[s] == 0 { w } else { u16::MAX };
                                    }
                                }
                            }
                        }
                    }
                    smooth[cell] = same;
                    let inner = (0..3).all(|a| {
                        let c = [ci, cj, ck][a];
                        c >= 1 && c + 2 < n[a]
                    });
                    for s in 0..ns {
                        if flags[first + s] & 0xff != 0 {
                            wrapped[cell] |= 1u64 << s;
                        }
                        let w = onset[s];
                        if same >> s & 1 == 1 || !inner || !(2..=255).contains(&w) {
                            continue;
                        }
                        let seg = (w - 2) as u8;
                        let mut free = true;
                        for i in span(0, ci) {
                            for j in span(1, cj) {
                                for k in span(2, ck) {
                                    let e = segment_of[index(i, j, k) * ns + s];
                                    free &= e == 0 || e == seg + 1;
                                }
                            }
                        }
                        if free {
                            for i in span(0, ci) {
                                for j in span(1, cj) {
                                    for k in span(2, ck) {
                                        segment_of[index(i, j, k) * ns + s] = seg + 1;
                                    }
                                }
                            }
                            candidates.push((cell, s, [ci, cj, ck]));
                        }
                    }
                }
            }
        }
        // Both branches at every node a candidate needs. A node is usable
        // when the branch it sits on is the path it has (the wrap chosen
        // there is this continuation, on the side the arc's sign says).
        let mut branch_index = vec![0u32; m[0] * m[1] * m[2] * ns];
        let mut wrapped_real = vec![0.0; BRANCH_VALUES];
        let mut straight_real = vec![0.0; BRANCH_VALUES];
        // The slot of each record (the first, of zeros, serves none).
        let mut record_slot = vec![usize::MAX];
        let mut usable = vec![false; total * ns];
        let mut wv = [0.0; PER_MUSCLE];
        let mut sv = [0.0; PER_MUSCLE];
        // Slot-major, so that a slot's records of nodes consecutive along the
        // last axis are consecutive too: one index lookup per run of four.
        for s in 0..ns {
            for i in 0..n[0] {
                for j in 0..n[1] {
                    for k in 0..n[2] {
                        let node = index(i, j, k);
                        let seg = segment_of[node * ns + s];
                        if seg == 0 {
                            continue;
                        }
                        let q = [
                            start[0] + i as f64 * h[0],
                            start[1] + j as f64 * h[1],
                            start[2] + k as f64 * h[2],
                        ];
                        let branch = Branch::Wrapped {
                            segment: usize::from(seg - 1),
                        };
                        let Some(arc) = sampler.sample_branch(q, s, branch, &mut wv) else {
                            continue;
                        };
                        sampler.sample_branch(q, s, Branch::Straight, &mut sv);
                        let is_wrapped = flags[node * ns + s] & 0xff != 0;
                        let actual = &real[node * used + s * PER_MUSCLE..][..PER_MUSCLE];
                        let own = if is_wrapped { &wv } else { &sv };
                        let agree = (0..PER_MUSCLE).all(|c| {
                            let a = if c == 0 {
                                actual[0] + length_ref[s]
                            } else {
                                actual[c]
                            };
                            (a - own[c]).abs() <= 1e-12
                        });
                        if !agree || is_wrapped != (arc > 0.0) {
                            continue;
                        }
                        usable[node * ns + s] = true;
                        let ext = (((i + 1) * m[1] + j + 1) * m[2] + k + 1) * ns + s;
                        branch_index[ext] = record_slot.len() as u32;
                        record_slot.push(s);
                        for c in 0..PER_MUSCLE {
                            let rel = if c == 0 { length_ref[s] } else { 0.0 };
                            wrapped_real.push(wv[c] - rel);
                            straight_real.push(sv[c] - rel);
                        }
                        wrapped_real.push(arc);
                        straight_real.push(arc);
                    }
                }
            }
        }
        // One unit per slot and value, for both branches.
        let branch_units: Vec<[Unit; BRANCH_VALUES]> = (0..ns)
            .map(|s| {
                std::array::from_fn(|c| {
                    Unit::spanning(
                        record_slot
                            .iter()
                            .enumerate()
                            .filter(|&(_, &rs)| rs == s)
                            .flat_map(|(r, _)| {
                                let i = r * BRANCH_VALUES + c;
                                [wrapped_real[i], straight_real[i]]
                            }),
                    )
                })
            })
            .collect();
        let quantize_records = |real: &[f64]| -> Vec<i16> {
            real.iter()
                .enumerate()
                .map(|(i, &v)| {
                    let s = record_slot[i / BRANCH_VALUES];
                    branch_units
                        .get(s)
                        .map_or(0, |u| u[i % BRANCH_VALUES].quantize(v))
                })
                .collect()
        };
        let wrapped_branch = quantize_records(&wrapped_real);
        let straight_branch = quantize_records(&straight_real);
        let mut branched = vec![0u64; n_cells];
        for &(cell, s, [ci, cj, ck]) in &candidates {
            // Every node usable, each run's records consecutive (as
            // `contract_branch` reads them).
            let mut ok = true;
            for i in span(0, ci) {
                for j in span(1, cj) {
                    let ext = |k: usize| (((i + 1) * m[1] + j + 1) * m[2] + k + 1) * ns + s;
                    let first = branch_index[ext(ck - 1)];
                    for k in span(2, ck) {
                        ok &= usable[index(i, j, k) * ns + s]
                            && branch_index[ext(k)] == first + (k + 1 - ck) as u32;
                    }
                }
            }
            if ok {
                branched[cell] |= 1u64 << s;
                smooth[cell] |= 1u64 << s;
            }
        }
        let mut table = JointTable {
            first_dof: jt.first_dof,
            lo: start,
            inv_h: std::array::from_fn(|a| 1.0 / h[a]),
            n,
            stride,
            pitch,
            layout,
            length_ref,
            values,
            units,
            smooth,
            wrapped,
            slots: ns,
            branched,
            branch_index,
            wrapped_branch,
            straight_branch,
            branch_units,
        };
        // Check each cell at its centre, where the interpolation error of a
        // smooth function peaks; where it exceeds the tolerance (large
        // curvature, e.g. long wraps at extreme poses) that muscle is computed
        // exactly in that cell. Two-branch slots are also checked at the
        // eight points a quarter cell in from the corners, as the switch
        // between branches may fall anywhere in the cell.
        let mut exact = vec![0.0; used];
        let mut interp = vec![0f32; stride];
        let mut stencil = Stencil::default();
        for ci in 0..cells[0] {
            for cj in 0..cells[1] {
                for ck in 0..cells[2] {
                    let cell = (ci * cells[1] + cj) * cells[2] + ck;
                    let points = if table.branched[cell] == 0 { 1 } else { 9 };
                    for p in 0..points {
                        let slots = if p == 0 {
                            table.smooth[cell]
                        } else {
                            table.smooth[cell] & table.branched[cell]
                        };
                        if slots == 0 {
                            break;
                        }
                        let f = |a: usize| match p {
                            0 => 0.5,
                            _ if (p - 1) >> a & 1 == 1 => 0.75,
                            _ => 0.25,
                        };
                        let q = [
                            start[0] + (ci as f64 + f(0)) * h[0],
                            start[1] + (cj as f64 + f(1)) * h[1],
                            start[2] + (ck as f64 + f(2)) * h[2],
                        ];
                        sampler.sample(q, slots, &mut exact, &mut wrap);
                        if !table.interpolate(q, &mut interp, &mut stencil) {
                            table.smooth[cell] = 0;
                            break;
                        }
                        for s in (0..ns).filter(|s| slots >> s & 1 == 1) {
                            let off = s * PER_MUSCLE;
                            let got = if stencil.branched >> s & 1 == 1 {
                                table.branch_values(s, &stencil).0
                            } else {
                                table.unpack(s, &interp)
                            };
                            let bad = (0..PER_MUSCLE).any(|c| {
                                let e = (exact[off + c] - got[c]).abs();
                                e > if c == 0 {
                                    LENGTH_TOLERANCE
                                } else {
                                    ARM_TOLERANCE
                                }
                            });
                            if bad {
                                table.smooth[cell] &= !(1u64 << s);
                                table.branched[cell] &= !(1u64 << s);
                            }
                        }
                    }
                }
            }
        }
        table
    }

    /// Slot `s`'s values on the branch its interpolated arc selects in a
    /// two-branch cell (`stencil` from [`JointTable::interpolate`]), and
    /// whether that is the wrapped one.
    #[inline]
    pub(crate) fn branch_values(&self, s: usize, stencil: &Stencil) -> ([f64; PER_MUSCLE], bool) {
        let sum = |records: &[i16]| {
            let mut acc = [0f32; BRANCH_VALUES];
            contract_branch(
                records,
                &self.branch_index,
                &stencil.nodes,
                &stencil.w,
                self.slots,
                s,
                &mut acc,
            );
            acc
        };
        let unit = &self.branch_units[s];
        let value = |acc: &[f32; BRANCH_VALUES], c: usize| {
            f64::from(unit[c].mid) + f64::from(acc[c]) * f64::from(unit[c].unit)
        };
        let first_wrapped = stencil.wrapped >> s & 1 == 1;
        let guess = sum(if first_wrapped {
            &self.wrapped_branch
        } else {
            &self.straight_branch
        });
        let wrapped = value(&guess, PER_MUSCLE) > 0.0;
        let acc = if wrapped == first_wrapped {
            guess
        } else if wrapped {
            sum(&self.wrapped_branch)
        } else {
            sum(&self.straight_branch)
        };
        let mut out: [f64; PER_MUSCLE] = std::array::from_fn(|c| value(&acc, c));
        out[0] += self.length_ref[s];
        (out, wrapped)
    }

    /// Slot `s`'s length (m), speed per unit angular velocity (3, m/rad) and
    /// force per tension (3, m) from interpolated values `v`.
    #[inline(always)]
    pub fn unpack(&self, s: usize, v: &[f32]) -> [f64; PER_MUSCLE] {
        let l = &self.layout[s];
        let v = &v[l.offset..];
        let speed = [f64::from(v[1]), f64::from(v[2]), f64::from(v[3])];
        let force = |a: usize| l.force[a].map_or(-speed[a], |i| f64::from(v[i]));
        [
            self.length_ref[s] + f64::from(v[0]),
            speed[0],
            speed[1],
            speed[2],
            force(0),
            force(1),
            force(2),
        ]
    }

    /// Interpolates every slot's values at angles `q` into `out` (`stride`
    /// long) and describes the cell in `stencil`. Returns false outside the
    /// grid (or for non-finite angles), where nothing is interpolated.
    #[inline(always)]
    pub(crate) fn interpolate(&self, q: [f64; 3], out: &mut [f32], stencil: &mut Stencil) -> bool {
        let n = self.n;
        let mut base = [0usize; 3];
        // f32: their rounding (~1e-7 relative) is far below the values'
        // 16-bit steps, and the 64 products vectorise.
        let mut w = [[0f32; 4]; 3];
        for a in 0..3 {
            let x = (q[a] - self.lo[a]) * self.inv_h[a];
            if !(0.0..=(n[a] - 1) as f64).contains(&x) {
                return false;
            }
            let c = (x as usize).min(n[a] - 2);
            base[a] = c;
            w[a] = weights(x - c as f64).map(|v| v as f32);
        }
        let cell = (base[0] * (n[1] - 1) + base[1]) * (n[2] - 1) + base[2];
        let m = [n[0] + 2, n[1] + 2, n[2] + 2];
        let stride = self.stride;
        let mut rows = [0usize; 16];
        for i in 0..4 {
            for j in 0..4 {
                let r = 4 * i + j;
                let node = ((base[0] + i) * m[1] + base[1] + j) * m[2] + base[2];
                stencil.nodes[r] = node as u32;
                rows[r] = node * self.pitch;
                let wij = w[0][i] * w[1][j];
                for (x, wk) in stencil.w[4 * r..4 * r + 4].iter_mut().zip(w[2]) {
                    *x = wij * wk;
                }
            }
        }
        contract(
            &self.values,
            &self.units,
            &rows,
            &stencil.w,
            self.pitch,
            &mut out[..stride],
        );
        stencil.smooth = self.smooth[cell];
        stencil.wrapped = self.wrapped[cell];
        stencil.branched = self.branched[cell];
        true
    }
}

/// A shared table, as [`crate::Data`] holds it.
pub type SharedPathTable = Arc<PathTable>;

#[cfg(test)]
mod tests {
    use super::*;

    fn paper_model() -> Model {
        ocular_model::default_model().expect("embedded model")
    }

    /// Largest interpolation errors over random poses in tabulated cells:
    /// (length m, speed gradient m/rad, force per tension m), and the share
    /// of (pose, muscle) pairs that fell back to the exact path.
    fn errors(model: &Model, table: &PathTable, samples: usize, reach: f64) -> ([f64; 3], f64) {
        let (worst, exact_share, _) = sampled_errors(model, table, samples, reach);
        (worst, exact_share)
    }

    /// As [`errors`], and of the pairs interpolated on two branches: how
    /// many, and how many of them chose a branch other than the exact path's.
    fn sampled_errors(
        model: &Model,
        table: &PathTable,
        samples: usize,
        reach: f64,
    ) -> ([f64; 3], f64, (usize, usize)) {
        let mut branched = (0usize, 0usize);
        let mut worst = [0.0f64; 3];
        let mut exact_share = 0usize;
        let mut total = 0usize;
        let mut rng = crate::load::XorShift64::new(0x9e37_79b9_7f4a_7c15);
        let mut rnd = || rng.unit();
        for (ti, jt) in table.joints.iter().enumerate() {
            let joint = (0..model.joints.len())
                .find(|&j| model.joints[j].first_dof == jt.first_dof)
                .unwrap();
            let muscles: Vec<usize> = (0..model.muscles.len())
                .filter(|&m| table.slot[m].map(|s| s.0) == Some(ti))
                .collect();
            let mut sampler = Sampler::new(model, joint, &muscles);
            let mut exact = vec![0.0; muscles.len() * PER_MUSCLE];
            let mut flags = vec![0u8; muscles.len()];
            let mut interp = vec![0f32; jt.stride];
            let mut stencil = Stencil::default();
            for _ in 0..samples {
                let q: [f64; 3] = std::array::from_fn(|a| {
                    let c = &model.coordinates[model.joints[joint].rotation_coords[a]];
                    reach * (c.range[0] + rnd() * (c.range[1] - c.range[0]))
                });
                sampler.sample(q, u64::MAX, &mut exact, &mut flags);
                if !jt.interpolate(q, &mut interp, &mut stencil) {
                    exact_share += muscles.len();
                    total += muscles.len();
                    continue;
                }
                for s in 0..muscles.len() {
                    total += 1;
                    if stencil.smooth >> s & 1 == 0 {
                        exact_share += 1;
                        continue;
                    }
                    let got = if stencil.branched >> s & 1 == 1 {
                        let (v, wrapped) = jt.branch_values(s, &stencil);
                        branched.0 += 1;
                        branched.1 += usize::from(wrapped != (flags[s] != 0));
                        v
                    } else {
                        jt.unpack(s, &interp)
                    };
                    for c in 0..PER_MUSCLE {
                        let e = (exact[s * PER_MUSCLE + c] - got[c]).abs();
                        let g = match c {
                            0 => 0,
                            1..=3 => 1,
                            _ => 2,
                        };
                        worst[g] = worst[g].max(e);
                    }
                }
            }
        }
        (worst, exact_share as f64 / total as f64, branched)
    }

    /// Whether the contractions' dispatch picks a fused multiply-add clone.
    fn fused() -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            std::arch::is_x86_feature_detected!("avx512f")
                || (std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma"))
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            false
        }
    }

    #[test]
    fn the_contraction_sums_in_the_same_order_at_every_stride() {
        // This model's tables have a stride of 32 (one two-chunk pass) at a
        // pitch of 29; other models reach the one-chunk remainder too.
        let mut rng = crate::load::XorShift64::new(0x2545_F491_4F6C_DD1D);
        let mut next = || (rng.next_u64() >> 40) as f32 / (1u64 << 24) as f32 - 0.5;
        for (stride, pitch) in [(16, 16), (16, 9), (32, 32), (32, 29), (48, 41), (64, 64)] {
            let values: Vec<i16> = (0..70 * stride)
                .map(|_| (next() * 60000.0) as i16)
                .collect();
            let units: Vec<Unit> = (0..stride)
                .map(|_| Unit {
                    mid: next(),
                    unit: next() + 1.0,
                })
                .collect();
            let rows: [usize; 16] = std::array::from_fn(|r| (r * 4 + r % 3) * pitch);
            let w: [f32; 64] = std::array::from_fn(|_| next());
            let mut out = vec![0f32; stride];
            contract(&values, &units, &rows, &w, pitch, &mut out);
            let fma = fused();
            for (l, &got) in out.iter().enumerate() {
                let mut half = [0f32; 2];
                for (r, &row) in rows.iter().enumerate() {
                    for k in 0..4 {
                        let (wk, x) = (w[4 * r + k], f32::from(values[row + k * pitch + l]));
                        let a = &mut half[r % 2];
                        *a = if fma { wk.mul_add(x, *a) } else { *a + wk * x };
                    }
                }
                let sum = half[0] + half[1];
                let Unit { mid, unit } = units[l];
                let want = if fma {
                    sum.mul_add(unit, mid)
                } else {
                    mid + sum * unit
                };
                assert_eq!(
                    got.to_bits(),
                    want.to_bits(),
                    "stride {stride} pitch {pitch} lane {l}"
                );
            }
        }
    }

    #[test]
    fn the_branch_contraction_sums_in_the_same_order() {
        let mut rng = crate::load::XorShift64::new(0x9E37_79B9_7F4A_7C15);
        let mut next = || rng.next_u64() >> 40;
        let (slots, s) = (3, 1);
        let nodes: [u32; 16] = std::array::from_fn(|r| 5 * r as u32 + 2);
        let index: Vec<u32> = (0..100 * slots).map(|_| (next() % 50) as u32).collect();
        let records: Vec<i16> = (0..60 * BRANCH_VALUES)
            .map(|_| (next() as i64 - (1 << 23)) as i16)
            .collect();
        let w: [f32; 64] = std::array::from_fn(|_| next() as f32 / (1u64 << 24) as f32);
        let mut out = [0f32; BRANCH_VALUES];
        contract_branch(&records, &index, &nodes, &w, slots, s, &mut out);
        let fma = fused();
        for (l, &got) in out.iter().enumerate() {
            let mut half = [0f32; 2];
            for (r, &first) in nodes.iter().enumerate() {
                let rec = index[first as usize * slots + s] as usize * BRANCH_VALUES;
                for k in 0..4 {
                    let (wk, v) = (
                        w[4 * r + k],
                        f32::from(records[rec + k * BRANCH_VALUES + l]),
                    );
                    let a = &mut half[r % 2];
                    *a = if fma { wk.mul_add(v, *a) } else { *a + wk * v };
                }
            }
            assert_eq!(got.to_bits(), (half[0] + half[1]).to_bits(), "lane {l}");
        }
    }

    #[test]
    fn interpolated_paths_match_the_exact_geometry() {
        // The build checks cell centres against LENGTH_TOLERANCE and
        // ARM_TOLERANCE; random poses anywhere on the grid must meet them too
        // (with a little room: the centre is where the error usually peaks).
        let model = paper_model();
        let table = PathTable::build(&model, Paths::DEFAULT_NODES).unwrap();
        assert_eq!(table.tabulated_muscles(), 12);
        let ([length, speed, force], exact_share) = errors(&model, &table, 3000, 1.5);
        assert!(length < 2.0 * LENGTH_TOLERANCE, "length error {length:e} m");
        assert!(
            speed < 2.0 * ARM_TOLERANCE,
            "speed gradient error {speed:e} m"
        );
        assert!(
            force < 2.0 * ARM_TOLERANCE,
            "force per tension error {force:e} m"
        );
        // Without two-branch cells it was 0.25.
        assert!(exact_share < 0.2, "exact share {exact_share}");
        // A finer grid meets the same bounds.
        let fine = PathTable::build(&model, 33).unwrap();
        let ([l2, s2, f2], fine_share) = errors(&model, &fine, 3000, 1.5);
        assert!(
            l2 < 2.0 * LENGTH_TOLERANCE && s2 < 2.0 * ARM_TOLERANCE && f2 < 2.0 * ARM_TOLERANCE
        );
        // Finer grids fall back to the exact path less often.
        assert!(fine_share < exact_share, "{fine_share} ≥ {exact_share}");
    }

    #[test]
    fn wrap_onsets_near_primary_gaze_are_interpolated_on_two_branches() {
        // MR, SR, IR and SO start or stop wrapping near primary gaze: there
        // the table switches between the continued wrap and the straight
        // path by the interpolated arc's sign, within the same tolerances,
        // and (nearly always) on the side the exact path is on.
        let model = paper_model();
        let table = PathTable::build(&model, Paths::DEFAULT_NODES).unwrap();
        for jt in &table.joints {
            let slots = jt.branched.iter().fold(0u64, |a, b| a | b);
            assert!(slots.count_ones() >= 4, "two-branch slots {slots:b}");
        }
        let ([length, speed, force], exact_share, (n, wrong_side)) =
            sampled_errors(&model, &table, 3000, 0.25);
        assert!(length < 2.0 * LENGTH_TOLERANCE, "length error {length:e} m");
        assert!(speed < 2.0 * ARM_TOLERANCE && force < 2.0 * ARM_TOLERANCE);
        assert!(n > 3000, "only {n} two-branch samples");
        assert!(
            wrong_side * 100 < n,
            "{wrong_side} of {n} on the other branch"
        );
        assert!(
            exact_share < 0.05,
            "exact share {exact_share} near primary gaze"
        );
    }

    #[test]
    fn poses_off_the_grid_or_non_finite_are_not_interpolated() {
        let model = paper_model();
        let table = PathTable::build(&model, 9).unwrap();
        let jt = &table.joints[0];
        let mut out = vec![0f32; jt.stride];
        let mut st = Stencil::default();
        assert!(jt.interpolate([0.1, 0.0, 0.0], &mut out, &mut st));
        assert!(!jt.interpolate([f64::NAN, 0.0, 0.0], &mut out, &mut st));
        assert!(!jt.interpolate([0.0, 1.5, 0.0], &mut out, &mut st));
        assert!(!jt.interpolate([0.0, 0.0, -1.5], &mut out, &mut st));
    }

    #[test]
    fn paths_specs_parse_and_print() {
        assert_eq!("exact".parse::<Paths>().unwrap(), Paths::Exact);
        assert_eq!("table".parse::<Paths>().unwrap(), Paths::TABLE);
        let t: Paths = "table:17".parse().unwrap();
        assert_eq!(t, Paths::Table { nodes_per_axis: 17 });
        assert_eq!(t.to_string(), "table:17");
        for bad in [
            "",
            "tabel",
            "table:",
            "table:x",
            "table:3",
            "table:1000",
            "exact:2",
        ] {
            assert!(bad.parse::<Paths>().is_err(), "{bad}");
        }
        assert!(PathTable::build(&paper_model(), 3).is_err());
    }

    #[test]
    fn shared_tables_are_built_once_per_model() {
        let model = paper_model();
        let a = PathTable::shared(&model, 9).unwrap();
        let b = PathTable::shared(&model, 9).unwrap();
        assert!(Arc::ptr_eq(&a, &b));
        let c = PathTable::shared(&model, 10).unwrap();
        assert!(!Arc::ptr_eq(&a, &c));
        let mut other = model.clone();
        other.muscles[0].path.points.pop();
        assert!(!a.fits(&other));
        assert!(a.fits(&model));
    }
}
