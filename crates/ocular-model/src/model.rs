//! The immutable Model: bodies, joints, coordinates, muscles, passive forces,
//! markers. Built once (normally by [`crate::osim`]), validated, then shared
//! by `&` across any number of simulations. SI units throughout (m, kg, s, N, rad).

use glam::{DMat3, DVec3};

use crate::curves::SmoothCurve;
use crate::func::{Func1, Spline3};

/// A rigid transform: a point p in the child frame is `rotation·p + translation`
/// in the parent frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transform {
    /// Orientation of the child frame in the parent frame.
    pub rotation: DMat3,
    /// Origin of the child frame in the parent frame (m).
    pub translation: DVec3,
}

impl Transform {
    /// The identity transform.
    pub const IDENTITY: Self = Self {
        rotation: DMat3::IDENTITY,
        translation: DVec3::ZERO,
    };

    /// From body-fixed X-Y-Z Euler angles (rad) and a translation (m).
    pub fn from_xyz_body_fixed(angles: DVec3, translation: DVec3) -> Self {
        Self {
            rotation: rotation_xyz_body_fixed(angles),
            translation,
        }
    }

    /// `self ∘ other`: maps other's child frame into self's parent frame.
    #[inline]
    pub fn compose(&self, other: &Transform) -> Transform {
        Transform {
            rotation: self.rotation * other.rotation,
            translation: self.translation + self.rotation * other.translation,
        }
    }

    /// The inverse transform.
    pub fn inverse(&self) -> Transform {
        let rt = self.rotation.transpose();
        Transform {
            rotation: rt,
            translation: -(rt * self.translation),
        }
    }

    /// Maps a point of the child frame into the parent frame.
    #[inline]
    pub fn apply(&self, p: DVec3) -> DVec3 {
        self.rotation * p + self.translation
    }
}

/// R = Rx(a)·Ry(b)·Rz(c): OpenSim's body-fixed X-Y-Z sequence.
#[inline]
pub fn rotation_xyz_body_fixed(a: DVec3) -> DMat3 {
    DMat3::from_rotation_x(a.x) * DMat3::from_rotation_y(a.y) * DMat3::from_rotation_z(a.z)
}

/// Whether a coordinate is an angle (rad) or a distance (m).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MotionType {
    /// Angle, rad.
    Rotational,
    /// Distance, m.
    Translational,
}

/// A generalised coordinate of a joint.
#[derive(Debug, Clone, PartialEq)]
pub struct Coordinate {
    /// Name as in the model file.
    pub name: String,
    /// Angle or distance.
    pub motion_type: MotionType,
    /// Value at `initializeState()` (rad or m).
    pub default_value: f64,
    /// Default speed (rad/s or m/s). OpenSim's default is 0.
    pub default_speed: f64,
    /// [min, max] range (rad or m). Used to clamp moving-path-point functions.
    pub range: [f64; 2],
    /// OpenSim's `clamped` flag. Like OpenSim, a forward simulation does not
    /// enforce the range; the flag is kept for tools that do.
    pub clamped: bool,
    /// Held at its default value throughout.
    pub locked: bool,
    /// Joint that owns it.
    pub joint: usize,
    /// Index among the joint's coordinates (FreeJoint: 0–2 rotations x, y, z; 3–5 translations).
    pub axis: usize,
    /// Index of this coordinate's rotational DoF in the state vector, if it has one.
    pub dof: Option<usize>,
    /// The coordinate it follows, if a `CoordinateCouplerConstraint` holds
    /// it (its DoF's state then follows that coordinate's).
    pub coupling: Option<CoordinateCoupling>,
}

/// How a body is attached.
#[derive(Debug, Clone, PartialEq)]
pub enum BodyMotion {
    /// The ground frame itself.
    Ground,
    /// Rigidly fixed in ground (welded, or every coordinate locked).
    Fixed(Transform),
    /// Rotates about a point fixed in ground, through a rotating joint.
    Rotating(usize),
}

/// A rigid body.
#[derive(Debug, Clone, PartialEq)]
pub struct Body {
    /// Name as in the model file.
    pub name: String,
    /// Mass, kg.
    pub mass: f64,
    /// Mass centre in the body frame, m.
    pub mass_center: DVec3,
    /// Inertia about the mass centre in body axes, kg·m².
    pub inertia: DMat3,
    /// How it moves.
    pub motion: BodyMotion,
}

/// How a rotating joint's three coordinates turn its body, and what its
/// generalised speeds are.
#[derive(Debug, Clone, PartialEq)]
pub enum JointRotation {
    /// FreeJoint or BallJoint: body-fixed X-Y-Z angles q; the speeds u are
    /// the angular velocity ω in the parent joint frame F (u ≠ q̇).
    EulerXyz,
    /// CustomJoint (Simbody's function-based mobilizer):
    /// R_FM = Rot(â₀, v₀)·Rot(â₁, v₁)·Rot(â₂, v₂), body-fixed, with
    /// vᵢ = fᵢ(q) of one of the joint's coordinates; the speeds are u = q̇.
    Axes(Box<RotationAxes>),
}

/// The three rotations of a CustomJoint's SpatialTransform.
#[derive(Debug, Clone, PartialEq)]
pub struct RotationAxes {
    /// Unit axis of each rotation, in the frame the previous rotations leave.
    pub axes: [DVec3; 3],
    /// Angle of each rotation (rad) as a function of one coordinate.
    pub functions: [Func1; 3],
    /// Which of the joint's three coordinates (0–2) each function reads.
    pub coordinate: [usize; 3],
    /// The joint's coordinates (0–2) in Simbody's mobility order: by first
    /// appearance in rotation1–3, translation1–3 (OpenSim's order).
    pub mobility: [usize; 3],
}

impl RotationAxes {
    /// The rotation R_FM (the three partial products R₀, R₀R₁, R₀R₁R₂ are
    /// the last), the axes â₀, R₀â₁, R₀R₁â₂ in F, the angles' first and
    /// second derivatives for joint coordinates `q`.
    #[inline]
    pub fn kinematics(&self, q: DVec3) -> AxesKinematics {
        let mut r = DMat3::IDENTITY;
        let mut axis_f = [DVec3::ZERO; 3];
        let mut slope = [0.0; 3];
        let mut curvature = [0.0; 3];
        for i in 0..3 {
            let x = q[self.coordinate[i]];
            let f = &self.functions[i];
            axis_f[i] = r * self.axes[i];
            slope[i] = f.derivative(x);
            curvature[i] = f.second_derivative(x);
            r *= DMat3::from_axis_angle(self.axes[i], f.value(x));
        }
        AxesKinematics {
            rotation: r,
            axis_f,
            slope,
            curvature,
        }
    }
}

/// [`RotationAxes::kinematics`] at one pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxesKinematics {
    /// R_FM.
    pub rotation: DMat3,
    /// The rotation axes in F.
    pub axis_f: [DVec3; 3],
    /// dvᵢ/dq of each rotation's coordinate.
    pub slope: [f64; 3],
    /// d²vᵢ/dq².
    pub curvature: [f64; 3],
}

impl AxesKinematics {
    /// H with ω_F = H·q̇ (columns per coordinate), and the bias b with
    /// ω̇_F = H·q̈ + b as Simbody computes it, for `axes`' coordinate
    /// indices and mobility order.
    #[inline]
    pub fn velocity_map(&self, axes: &RotationAxes, qdot: DVec3) -> (DMat3, DVec3) {
        let coordinate = &axes.coordinate;
        let mut cols = [DVec3::ZERO; 3];
        let mut vdot = [0.0; 3];
        let mut bias = DVec3::ZERO;
        for i in 0..3 {
            let k = coordinate[i];
            cols[k] += self.axis_f[i] * self.slope[i];
            vdot[i] = self.slope[i] * qdot[k];
            bias += self.axis_f[i] * (self.curvature[i] * qdot[k] * qdot[k]);
        }
        // The axes turn with the rotations before them: ȧ₁ = ω₁ × a₁,
        // ȧ₂ = ω₂ × a₂. Simbody (FunctionBased's buildHdot) takes ω₁ as
        // H·u with only the first mobility's speed and ω₂ with the first
        // two's: the exact â₀·v̇₀ and â₀·v̇₀ + a₁·v̇₁ when rotation k is driven
        // by mobility k, not when one coordinate drives several axes.
        // OpenSim 4.6 integrates that; so does ocular.
        let [m0, m1, _] = axes.mobility;
        let w1 = cols[m0] * qdot[m0];
        let w2 = w1 + cols[m1] * qdot[m1];
        bias += w1.cross(self.axis_f[1]) * vdot[1] + w2.cross(self.axis_f[2]) * vdot[2];
        (DMat3::from_cols(cols[0], cols[1], cols[2]), bias)
    }
}

/// A coordinate held to a function of another by OpenSim's
/// `CoordinateCouplerConstraint`: q_dep = scale·f(q_indep).
#[derive(Debug, Clone, PartialEq)]
pub struct CoordinateCoupling {
    /// Name of the constraint.
    pub name: String,
    /// The independent coordinate's index.
    pub independent: usize,
    /// f.
    pub function: Func1,
    /// scale.
    pub scale: f64,
}

/// OpenSim's `ExpressionBasedCoordinateForce`: a generalised force (N·m on
/// a rotational coordinate) given by an expression of `q` (rad) and `qdot`
/// (rad/s), compiled once at import.
#[derive(Debug, Clone, PartialEq)]
pub struct ExpressionForce {
    /// Name as in the model file.
    pub name: String,
    /// Coordinate it acts on.
    pub coordinate: usize,
    /// The compiled expression, variables `[q, qdot]` (its text:
    /// [`crate::expr::Expr::text`]).
    pub expression: crate::expr::Expr,
}

/// A three-rotation joint whose parent is fixed in ground: a FreeJoint with
/// locked translations or a BallJoint (body-fixed X-Y-Z angles, speeds the
/// angular velocity in the parent joint frame F, OpenSim/Simbody semantics,
/// u ≠ q̇), or a CustomJoint of three rotations (speeds u = q̇); see
/// [`JointRotation`].
#[derive(Debug, Clone, PartialEq)]
pub struct RotatingJoint {
    /// Name as in the model file.
    pub name: String,
    /// Child body index.
    pub body: usize,
    /// Pose of the parent joint frame F in ground.
    pub ground_to_f: Transform,
    /// Translation of M in F from the (locked) translation coordinates, m.
    pub locked_translation: DVec3,
    /// Pose of the child joint frame M in the body frame.
    pub body_to_m: Transform,
    /// Coordinate indices of the three rotations (x, y, z).
    pub rotation_coords: [usize; 3],
    /// First state index of this joint's three DoFs.
    pub first_dof: usize,
    /// Inertia about the rotation centre, in body axes (kg·m²).
    pub pivot_inertia: DMat3,
    /// Mass centre relative to the rotation centre, in body axes (m).
    pub pivot_to_com: DVec3,
    /// How its coordinates turn the body.
    pub rotation: JointRotation,
    /// The joint whose coordinates all of this joint's coordinates follow
    /// by [`CoordinateCoupling`] (its own state then follows theirs).
    pub follows: Option<usize>,
}

impl RotatingJoint {
    /// R_FM for the joint's coordinates `q` (rad).
    #[inline]
    pub fn rotation_fm(&self, q: DVec3) -> DMat3 {
        match &self.rotation {
            JointRotation::EulerXyz => rotation_xyz_body_fixed(q),
            JointRotation::Axes(a) => a.kinematics(q).rotation,
        }
    }

    /// Pose of the body frame in ground for coordinates `q` (rad).
    #[inline]
    pub fn body_pose(&self, q: DVec3) -> Transform {
        let x_fm = Transform {
            rotation: self.rotation_fm(q),
            translation: self.locked_translation,
        };
        self.ground_to_f
            .compose(&x_fm)
            .compose(&self.body_to_m.inverse())
    }

    /// The rotation centre in ground, m.
    #[inline]
    pub fn center(&self) -> DVec3 {
        self.ground_to_f.apply(self.locked_translation)
    }
}

/// Where a path point sits on its body.
#[derive(Debug, Clone, PartialEq)]
#[allow(clippy::large_enum_variant)] // few points per path; boxing would add an indirection in the hot loop
pub enum PointLocation {
    /// Fixed in the body frame, m.
    Fixed(DVec3),
    /// Each component a function of one coordinate (OpenSim `MovingPathPoint`).
    Moving {
        /// x(q), y(q), z(q) in the body frame, m.
        functions: [Func1; 3],
        /// The coordinate all three depend on; `None` when all are constants.
        coordinate: Option<usize>,
        /// The three as one packed spline when they share knots (fast path).
        packed: Option<Spline3>,
    },
}

/// A point of a muscle path.
#[derive(Debug, Clone, PartialEq)]
pub struct PathPoint {
    /// Name as in the model file.
    pub name: String,
    /// Body index.
    pub body: usize,
    /// Location on the body.
    pub location: PointLocation,
}

/// A sphere the path may wrap over (OpenSim `WrapSphere`, all quadrants).
#[derive(Debug, Clone, PartialEq)]
pub struct WrapSphere {
    /// Name as in the model file.
    pub name: String,
    /// Body it is fixed to.
    pub body: usize,
    /// Pose of the sphere frame in the body frame.
    pub pose: Transform,
    /// Radius, m.
    pub radius: f64,
    /// An OpenSim `WrapEllipsoid` with three equal dimensions: the same
    /// great-circle path as a sphere (for every wrap method), with the
    /// ellipsoid's own tests and its arc measured as OpenSim measures an
    /// ellipsoid's, a polyline of ⌊chord / 1 mm⌋ segments (at most 499).
    pub ellipsoid: bool,
}

/// A wrap applied to a path.
#[derive(Debug, Clone, PartialEq)]
pub struct PathWrap {
    /// Index into [`Model::wrap_spheres`].
    pub sphere: usize,
    /// First path point considered (0-based, inclusive).
    pub start: usize,
    /// Last path point considered (0-based, inclusive).
    pub end: usize,
}

/// A muscle's line of action.
#[derive(Debug, Clone, PartialEq)]
pub struct GeometryPath {
    /// Points from origin to insertion.
    pub points: Vec<PathPoint>,
    /// Wrap objects, in order.
    pub wraps: Vec<PathWrap>,
}

/// A Millard 2012 equilibrium muscle (Millard et al. 2013).
///
/// Laid out with what an evaluation of a rigid-tendon muscle reads first,
/// from a cache-line boundary: three cache lines per muscle, not five.
#[derive(Debug, Clone, PartialEq)]
#[repr(C, align(64))]
pub struct Muscle {
    /// F_max, N.
    pub max_isometric_force: f64,
    /// l_opt, m.
    pub optimal_fiber_length: f64,
    /// l_ts, m.
    pub tendon_slack_length: f64,
    /// Largest pennation angle, rad (sets the minimum fibre length).
    pub maximum_pennation_angle: f64,
    /// v_max in l_opt per second.
    pub max_contraction_velocity: f64,
    /// Parallel damping, normalised (β); 0 selects the classic Hill model
    /// for an elastic tendon (values below 0.001 are read as 0, as OpenSim does).
    pub fiber_damping: f64,
    /// Floor of activation.
    pub minimum_activation: f64,
    /// Fibre length below which the fibre is clamped, m.
    pub minimum_fiber_length: f64,
    /// Fixed-width parallelogram height l_opt·sin α_opt, m.
    pub parallelogram_height: f64,
    /// Active force–length curve.
    pub active_force_length: SmoothCurve,
    /// Force–velocity curve.
    pub force_velocity: SmoothCurve,
    /// Passive fibre force–length curve.
    pub fiber_force_length: SmoothCurve,
    /// Activation equals the (clamped) excitation when true.
    pub ignore_activation_dynamics: bool,
    /// Name as in the model file.
    pub name: String,
    /// Line of action.
    pub path: GeometryPath,
    /// Pennation at l_opt, rad.
    pub pennation_angle_at_optimal: f64,
    /// Rigid tendon when true.
    pub ignore_tendon_compliance: bool,
    /// Activation at `initializeState()`.
    pub default_activation: f64,
    /// Fibre length at `initializeState()` (compliant tendon only), m.
    pub default_fiber_length: f64,
    /// τ_act, s.
    pub activation_time_constant: f64,
    /// τ_deact, s.
    pub deactivation_time_constant: f64,
    /// Smallest admissible excitation.
    pub min_control: f64,
    /// Largest admissible excitation.
    pub max_control: f64,
    /// Inverse force–velocity curve (elastic tendon only).
    pub force_velocity_inverse: Option<SmoothCurve>,
    /// Tendon force–length curve.
    pub tendon_force_length: SmoothCurve,
}

/// OpenSim's `CoordinateLimitForce`, in SI units (file values are per degree
/// for rotational coordinates and are converted on import).
#[derive(Debug, Clone, PartialEq)]
pub struct CoordinateLimitForce {
    /// Name as in the model file.
    pub name: String,
    /// Coordinate it acts on.
    pub coordinate: usize,
    /// Upper limit, rad or m.
    pub upper_limit: f64,
    /// Stiffness beyond the upper limit, N·m/rad or N/m.
    pub upper_stiffness: f64,
    /// Lower limit, rad or m.
    pub lower_limit: f64,
    /// Stiffness beyond the lower limit, N·m/rad or N/m.
    pub lower_stiffness: f64,
    /// Damping beyond the limits, N·m·s/rad or N·s/m.
    pub damping: f64,
    /// Width over which stiffness and damping ramp in, rad or m.
    pub transition: f64,
}

/// A point fixed on a body.
#[derive(Debug, Clone, PartialEq)]
pub struct Marker {
    /// Name as in the model file.
    pub name: String,
    /// Body index.
    pub body: usize,
    /// Location in the body frame, m.
    pub location: DVec3,
}

/// The validated eye plant.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    /// Model name.
    pub name: String,
    /// Gravity in ground, m/s².
    pub gravity: DVec3,
    /// Bodies; index 0 is ground.
    pub bodies: Vec<Body>,
    /// Rotating joints (the only joints with degrees of freedom).
    pub joints: Vec<RotatingJoint>,
    /// Every coordinate of every joint, in file order.
    pub coordinates: Vec<Coordinate>,
    /// Muscles in file order (this order is the control order).
    pub muscles: Vec<Muscle>,
    /// Passive coordinate limit forces.
    pub limit_forces: Vec<CoordinateLimitForce>,
    /// Expression-based coordinate forces.
    pub expression_forces: Vec<ExpressionForce>,
    /// Wrap spheres.
    pub wrap_spheres: Vec<WrapSphere>,
    /// Markers.
    pub markers: Vec<Marker>,
    /// Non-fatal findings of the import (e.g. forces with no effect).
    pub warnings: Vec<String>,
}

impl Muscle {
    /// A palsied muscle: one that can never be excited above its floor
    /// (`max_control` ≤ `minimum_activation`, as the `palsy` variant writes
    /// it). The plant holds its excitation at 0, so its activation rests at
    /// `minimum_activation`; its passive force stays. OpenSim's optimisers
    /// honour the bound; its forward simulation does not clamp controls,
    /// so give the muscle 0 there.
    pub fn palsied(&self) -> bool {
        self.max_control <= self.minimum_activation
    }
}

/// An eye's line of sight: from its centre through its point-of-gaze
/// marker, both fixed in the globe.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineOfSight {
    /// The globe's rotating joint.
    pub joint: usize,
    /// The point-of-gaze marker.
    pub pog: usize,
    /// The centre marker (the paper's `REye`, `LEye`), or `None` for the
    /// joint's pivot.
    pub centre_marker: Option<usize>,
    /// The centre in the globe's body frame, m.
    pub centre: DVec3,
}

impl Model {
    /// The two eyes' lines of sight, right then left: the paper's markers
    /// (`REye` → `RPOG`, `LEye` → `LPOG`) when the model has them; else its
    /// two rotating joints, the right eye the one further along ground +z
    /// (the paper's and the UPAT model's convention), each from its pivot
    /// through the first marker on its globe away from the pivot.
    pub fn lines_of_sight(&self) -> Result<[LineOfSight; 2], crate::ModelError> {
        let missing = |what: String| crate::ModelError::Missing(what);
        let joint_of = |body: usize| self.joints.iter().position(|j| j.body == body);
        let named = ["REye", "RPOG", "LEye", "LPOG"].map(|n| self.marker_index(n));
        if let [Some(rc), Some(rp), Some(lc), Some(lp)] = named {
            let eye = |c: usize, p: usize| {
                let (mc, mp) = (&self.markers[c], &self.markers[p]);
                let joint = joint_of(mc.body)
                    .filter(|_| mc.body == mp.body)
                    .ok_or_else(|| {
                        missing(format!(
                            "rotating globe carrying both markers {} and {}",
                            mc.name, mp.name
                        ))
                    })?;
                Ok(LineOfSight {
                    joint,
                    pog: p,
                    centre_marker: Some(c),
                    centre: mc.location,
                })
            };
            return Ok([eye(rc, rp)?, eye(lc, lp)?]);
        }
        if self.joints.len() != 2 {
            return Err(missing(format!(
                "two eyes: it has {} rotating joints",
                self.joints.len()
            )));
        }
        let mut order = [0, 1];
        if self.joints[1].center().z > self.joints[0].center().z {
            order = [1, 0];
        }
        let eye = |j: usize| {
            let joint = &self.joints[j];
            let pivot = joint.body_to_m.translation;
            let pog = self
                .markers
                .iter()
                .position(|m| m.body == joint.body && (m.location - pivot).length() > 1e-6)
                .ok_or_else(|| {
                    missing(format!(
                        "marker on {} away from its centre (the line of sight)",
                        self.bodies[joint.body].name
                    ))
                })?;
            Ok(LineOfSight {
                joint: j,
                pog,
                centre_marker: None,
                centre: pivot,
            })
        };
        Ok([eye(order[0])?, eye(order[1])?])
    }

    /// Number of rotational degrees of freedom (3 per rotating joint).
    pub fn dof_count(&self) -> usize {
        3 * self.joints.len()
    }

    /// Index of the muscle with this name.
    pub fn muscle_index(&self, name: &str) -> Option<usize> {
        self.muscles.iter().position(|m| m.name == name)
    }

    /// Index of the coordinate with this name.
    pub fn coordinate_index(&self, name: &str) -> Option<usize> {
        self.coordinates.iter().position(|c| c.name == name)
    }

    /// Index of the body with this name.
    pub fn body_index(&self, name: &str) -> Option<usize> {
        self.bodies.iter().position(|b| b.name == name)
    }

    /// Index of the marker with this name.
    pub fn marker_index(&self, name: &str) -> Option<usize> {
        self.markers.iter().position(|m| m.name == name)
    }
}
