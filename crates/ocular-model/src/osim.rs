//! Import of OpenSim `.osim` models: the 3.x format (`Version` < 40000, joints
//! inside bodies) and the 4.x format (`JointSet`, sockets, offset frames).
//!
//! Everything that changes the dynamics is either honoured or rejected with a
//! [`ModelError::Unsupported`] naming the element and its line. Display-only
//! content is ignored; forces that cannot act (contact forces whose geometry
//! is absent, disabled forces) become [`Model::warnings`].

use std::collections::HashMap;

use glam::{DMat3, DVec3};
use roxmltree::{Document, Node};

use crate::curves::{
    active_force_length, fiber_force_length, force_velocity, force_velocity_inverse,
    tendon_force_length, ActiveForceLengthParams, FiberForceLengthParams, ForceVelocityParams,
    SmoothCurve, TendonForceLengthParams,
};
use crate::func::{CubicSpline, Func1, Spline3};
use crate::model::*;
use crate::{Location, ModelError};

type Result<T> = std::result::Result<T, ModelError>;

/// The paper's model (Iskander & Hossny 2022; jEyeRL, MIT licence), embedded.
pub const DEFAULT_MODEL_XML: &str = include_str!("../../../models/EyeSkullModel_1.osim");

/// The paper's model in OpenSim 4 form, as OpenSim 4.6 writes it
/// (`tools/opensim_golden.py --write-v4`); it imports to the same model.
pub const DEFAULT_MODEL_V4_XML: &str = include_str!("../../../models/EyeSkullModel_1_v4.osim");

/// Loads the embedded default model (the paper's `EyeSkullModel_1.osim`).
pub fn default_model() -> Result<Model> {
    parse_osim(DEFAULT_MODEL_XML)
}

/// Reads and imports an `.osim` file.
pub fn load_osim(path: &std::path::Path) -> Result<Model> {
    let text = std::fs::read_to_string(path).map_err(|source| ModelError::Io {
        path: path.display().to_string(),
        source,
    })?;
    parse_osim(&text)
}

/// Imports an `.osim` document from text.
pub fn parse_osim(text: &str) -> Result<Model> {
    let doc = Document::parse(text).map_err(|e| ModelError::Xml(e.to_string()))?;
    let root = doc.root_element();
    if root.tag_name().name() != "OpenSimDocument" {
        return Err(ModelError::NotAModel(format!(
            "root element is <{}>",
            root.tag_name().name()
        )));
    }
    let version: i64 = root
        .attribute("Version")
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(40000);
    let model = children(root)
        .find(|n| n.tag_name().name() == "Model")
        .ok_or_else(|| ModelError::NotAModel("no <Model> element".into()))?;
    Importer {
        doc: &doc,
        v4: version >= 30500,
        warnings: Vec::new(),
        curves: HashMap::new(),
    }
    .import(model)
}

fn children<'a, 'i>(n: Node<'a, 'i>) -> impl Iterator<Item = Node<'a, 'i>> {
    n.children().filter(|c| c.is_element())
}

fn child<'a, 'i>(n: Node<'a, 'i>, tag: &str) -> Option<Node<'a, 'i>> {
    children(n).find(|c| c.tag_name().name() == tag)
}

fn name_of(n: Node) -> String {
    n.attribute("name").unwrap_or("").to_owned()
}

/// Objects of a set element (`<XSet><objects>…</objects></XSet>`).
fn set_objects<'a, 'i>(set: Option<Node<'a, 'i>>) -> Vec<Node<'a, 'i>> {
    set.and_then(|s| child(s, "objects"))
        .map(|o| children(o).collect())
        .unwrap_or_default()
}

struct RawCoord {
    name: String,
    default_value: f64,
    default_speed: f64,
    range: [f64; 2],
    clamped: bool,
    locked: bool,
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum JointKind {
    Weld,
    Free,
    Ball,
    Custom,
}

/// A CustomJoint's SpatialTransform: three rotations, a constant translation.
struct RawTransform {
    axes: [DVec3; 3],
    functions: [Func1; 3],
    /// Index into the joint's coordinates of each rotation's coordinate.
    coordinate: [usize; 3],
    /// The joint's coordinates in order of first appearance.
    mobility: [usize; 3],
    /// Σ tᵢ·axisᵢ in the parent frame, m.
    translation: DVec3,
}

struct RawJoint<'a, 'i> {
    node: Node<'a, 'i>,
    kind: JointKind,
    name: String,
    parent_body: String,
    child_body: String,
    parent_offset: Transform,
    child_offset: Transform,
    coords: Vec<RawCoord>,
    spatial: Option<RawTransform>,
}

struct RawBody<'a, 'i> {
    node: Node<'a, 'i>,
    name: String,
    mass: f64,
    com: DVec3,
    inertia: DMat3,
}

struct Importer<'d, 'i> {
    doc: &'d Document<'i>,
    v4: bool,
    warnings: Vec<String>,
    /// Curves already built, by their parameters: muscles with equal curve
    /// parameters share one set of tables.
    curves: HashMap<String, SmoothCurve>,
}

const IGNORED_MODEL_CHILDREN: &[&str] = &[
    "credits",
    "publications",
    "defaults",
    "ModelVisualPreferences",
    "Appearance",
    "assembly_accuracy",
    "attached_geometry",
    "validationLog",
    "ProbeSet",
];
const MUST_BE_EMPTY_SETS: &[&str] = &["ComponentSet"];
/// A SpatialTransform's TransformAxis names, in OpenSim's order.
const TRANSFORM_AXES: [&str; 6] = [
    "rotation1",
    "rotation2",
    "rotation3",
    "translation1",
    "translation2",
    "translation3",
];
/// Smallest |â × b̂| of two axes of a CustomJoint's rotations or
/// translations (OpenSim refuses axes closer to collinear).
const COLLINEAR: f64 = 1e-5;
/// OpenSim's smallest fibre damping; below it the undamped model is used.
const MIN_NONZERO_DAMPING: f64 = 0.001;

impl<'d, 'i> Importer<'d, 'i> {
    fn at(&self, n: Node) -> Location {
        let p = self.doc.text_pos_at(n.range().start);
        Location {
            line: p.row,
            column: p.col,
        }
    }

    fn unsupported(&self, n: Node, why: impl Into<String>) -> ModelError {
        ModelError::Unsupported {
            element: n.tag_name().name().to_owned(),
            name: name_of(n),
            at: self.at(n),
            why: why.into(),
        }
    }

    fn parse_err(&self, n: Node, expected: &str) -> ModelError {
        ModelError::Parse {
            element: n.tag_name().name().to_owned(),
            at: self.at(n),
            text: n.text().unwrap_or("").trim().to_owned(),
            expected: expected.to_owned(),
        }
    }

    fn numbers(&self, n: Node) -> Result<Vec<f64>> {
        n.text()
            .unwrap_or("")
            .split_whitespace()
            .map(|t| t.parse::<f64>().map_err(|_| self.parse_err(n, "numbers")))
            .collect()
    }

    fn f64_of(&self, n: Node) -> Result<f64> {
        match self.numbers(n)?.as_slice() {
            [v] if v.is_finite() => Ok(*v),
            _ => Err(self.parse_err(n, "one finite number")),
        }
    }

    /// An empty element is an unset (optional) property, as OpenSim reads it.
    fn opt_f64(&self, parent: Node, tag: &str) -> Result<Option<f64>> {
        child(parent, tag)
            .filter(|n| !n.text().unwrap_or("").trim().is_empty())
            .map(|n| self.f64_of(n))
            .transpose()
    }

    fn f64_or(&self, parent: Node, tag: &str, default: f64) -> Result<f64> {
        Ok(self.opt_f64(parent, tag)?.unwrap_or(default))
    }

    fn vec3_of(&self, n: Node) -> Result<DVec3> {
        match self.numbers(n)?.as_slice() {
            [x, y, z] if x.is_finite() && y.is_finite() && z.is_finite() => {
                Ok(DVec3::new(*x, *y, *z))
            }
            _ => Err(self.parse_err(n, "3 finite numbers")),
        }
    }

    fn vec3_or(&self, parent: Node, tag: &str, default: DVec3) -> Result<DVec3> {
        child(parent, tag)
            .map(|n| self.vec3_of(n))
            .transpose()
            .map(|v| v.unwrap_or(default))
    }

    fn bool_or(&self, parent: Node, tag: &str, default: bool) -> Result<bool> {
        match child(parent, tag) {
            None => Ok(default),
            Some(n) => match n.text().unwrap_or("").trim() {
                "true" | "1" => Ok(true),
                "false" | "0" => Ok(false),
                _ => Err(self.parse_err(n, "true or false")),
            },
        }
    }

    fn text_of(&self, parent: Node, tag: &str) -> Option<String> {
        child(parent, tag).map(|n| n.text().unwrap_or("").trim().to_owned())
    }

    /// A socket's connectee: `<socket_X>` (4.0 and later) or
    /// `<socket_X_connectee_name>` (the 4.0 beta format, Version 30516).
    fn socket(&self, parent: Node, socket: &str) -> Option<String> {
        self.text_of(parent, socket)
            .or_else(|| self.text_of(parent, &format!("{socket}_connectee_name")))
    }

    /// Last path component of a socket path ("/bodyset/skull" -> "skull").
    fn socket_target(path: &str) -> &str {
        path.trim().rsplit('/').next().unwrap_or("")
    }

    fn import(mut self, model: Node<'d, 'i>) -> Result<Model> {
        for unit_tag in ["length_units", "force_units"] {
            if let Some(u) = self.text_of(model, unit_tag) {
                let ok = match unit_tag {
                    "length_units" => u.is_empty() || u == "meters" || u == "m",
                    _ => u.is_empty() || u == "N" || u == "newtons",
                };
                if !ok {
                    let n = child(model, unit_tag)
                        .ok_or_else(|| ModelError::NotAModel("unit element vanished".into()))?;
                    return Err(self.unsupported(n, format!("units '{u}' (ocular is SI only)")));
                }
            }
        }
        let gravity = self.vec3_or(model, "gravity", DVec3::new(0.0, -9.80665, 0.0))?;

        let mut raw_bodies = Vec::new();
        let mut raw_joints = Vec::new();
        let mut wrap_nodes: Vec<(String, Node)> = Vec::new();
        let mut contact_geometry: Vec<String> = Vec::new();
        let mut force_nodes = Vec::new();
        let mut marker_nodes = Vec::new();
        let mut constraint_nodes = Vec::new();

        for c in children(model) {
            let tag = c.tag_name().name();
            match tag {
                "gravity" | "length_units" | "force_units" => {}
                "Ground" => {
                    raw_bodies.insert(0, self.ground_body(c));
                    for w in set_objects(child(c, "WrapObjectSet")) {
                        wrap_nodes.push((name_of(c), w));
                    }
                }
                "BodySet" => {
                    for b in set_objects(Some(c)) {
                        if b.tag_name().name() != "Body" {
                            return Err(self.unsupported(b, "only <Body> is supported in BodySet"));
                        }
                        let body = self.body(b)?;
                        if !self.v4 {
                            if let Some(j) = child(b, "Joint").and_then(|j| children(j).next()) {
                                raw_joints.push(self.joint_v3(j, &body.name)?);
                            }
                        }
                        for w in set_objects(child(b, "WrapObjectSet")) {
                            wrap_nodes.push((body.name.clone(), w));
                        }
                        raw_bodies.push(body);
                    }
                }
                "JointSet" => {
                    for j in set_objects(Some(c)) {
                        raw_joints.push(self.joint_v4(j)?);
                    }
                }
                "ForceSet" => force_nodes = set_objects(Some(c)),
                "MarkerSet" => marker_nodes = set_objects(Some(c)),
                "ConstraintSet" => constraint_nodes = set_objects(Some(c)),
                "ControllerSet" => {
                    for o in set_objects(Some(c)) {
                        self.warnings.push(format!(
                            "controller <{}> '{}' at {} ignored: ocular's excitations replace the model's controllers",
                            o.tag_name().name(),
                            name_of(o),
                            self.at(o)
                        ));
                    }
                }
                "ContactGeometrySet" => {
                    contact_geometry = set_objects(Some(c)).iter().map(|n| name_of(*n)).collect()
                }
                t if MUST_BE_EMPTY_SETS.contains(&t) => {
                    if let Some(o) = set_objects(Some(c)).first() {
                        return Err(
                            self.unsupported(*o, format!("{t} entries change the dynamics"))
                        );
                    }
                }
                t if IGNORED_MODEL_CHILDREN.contains(&t) => {}
                _ => {
                    if children(c).next().is_some() {
                        return Err(self.unsupported(c, "unknown model component"));
                    }
                }
            }
        }
        if raw_bodies.first().map(|b| b.name.as_str()) != Some("ground") {
            if let Some(pos) = raw_bodies.iter().position(|b| b.name == "ground") {
                let g = raw_bodies.remove(pos);
                raw_bodies.insert(0, g);
            } else {
                raw_bodies.insert(0, self.ground_body(model));
            }
        }

        let (bodies, mut joints, mut coordinates) = self.assemble(raw_bodies, raw_joints)?;
        self.constraints(&constraint_nodes, &mut joints, &mut coordinates)?;
        let body_idx: HashMap<&str, usize> = bodies
            .iter()
            .enumerate()
            .map(|(i, b)| (b.name.as_str(), i))
            .collect();
        let coord_idx: HashMap<&str, usize> = coordinates
            .iter()
            .enumerate()
            .map(|(i, c)| (c.name.as_str(), i))
            .collect();

        let mut wrap_spheres = Vec::new();
        let mut other_wraps: HashMap<String, Node> = HashMap::new();
        for (body_name, w) in wrap_nodes {
            let body =
                *body_idx
                    .get(body_name.as_str())
                    .ok_or_else(|| ModelError::UnknownReference {
                        kind: "body",
                        name: body_name.clone(),
                        at: self.at(w),
                    })?;
            let tag = w.tag_name().name();
            if tag != "WrapSphere" && tag != "WrapEllipsoid" {
                other_wraps.insert(name_of(w), w);
                continue;
            }
            if !self.bool_or(w, "active", true)? {
                continue;
            }
            let quadrant = self.text_of(w, "quadrant").unwrap_or_else(|| "all".into());
            if !quadrant.is_empty() && quadrant != "all" {
                return Err(self.unsupported(w, format!("quadrant '{quadrant}' (only 'all')")));
            }
            let radius = if tag == "WrapEllipsoid" {
                let dims = self.vec3_or(w, "dimensions", DVec3::splat(0.05))?;
                let spread = dims.max_element() - dims.min_element();
                if spread > 1e-12 * dims.max_element().abs() {
                    return Err(self.unsupported(
                        w,
                        format!(
                            "dimensions {} {} {}: ocular wraps over spherical WrapEllipsoids (three equal dimensions) only",
                            dims.x, dims.y, dims.z
                        ),
                    ));
                }
                dims.x
            } else {
                self.f64_or(w, "radius", 0.05)?
            };
            if radius <= 0.0 {
                return Err(ModelError::InvalidParameter {
                    owner: name_of(w),
                    field: "radius",
                    value: radius,
                    why: "must be positive",
                });
            }
            wrap_spheres.push(WrapSphere {
                name: name_of(w),
                body,
                pose: Transform::from_xyz_body_fixed(
                    self.vec3_or(w, "xyz_body_rotation", DVec3::ZERO)?,
                    self.vec3_or(w, "translation", DVec3::ZERO)?,
                ),
                radius,
                ellipsoid: tag == "WrapEllipsoid",
            });
        }

        let mut muscles = Vec::new();
        let mut limit_forces = Vec::new();
        let mut expression_forces = Vec::new();
        for f in force_nodes {
            let tag = f.tag_name().name();
            let disabled =
                self.bool_or(f, "isDisabled", false)? || !self.bool_or(f, "appliesForce", true)?;
            if disabled {
                self.warnings.push(format!(
                    "{tag} '{}' is disabled and has no effect",
                    name_of(f)
                ));
                continue;
            }
            match tag {
                "Millard2012EquilibriumMuscle" => muscles.push(self.muscle(
                    f,
                    &body_idx,
                    &coord_idx,
                    &wrap_spheres,
                    &other_wraps,
                )?),
                "CoordinateLimitForce" => {
                    limit_forces.push(self.limit_force(f, &coord_idx, &coordinates)?)
                }
                "ExpressionBasedCoordinateForce" => {
                    expression_forces.push(self.expression_force(f, &coord_idx, &coordinates)?)
                }
                "HuntCrossleyForce" | "ElasticFoundationForce" | "SmoothSphereHalfSpaceForce" => {
                    let names: Vec<String> = f
                        .descendants()
                        .filter(|n| {
                            n.is_element()
                                && matches!(
                                    n.tag_name().name(),
                                    "geometry" | "socket_sphere" | "socket_half_space"
                                )
                        })
                        .flat_map(|n| {
                            n.text()
                                .unwrap_or("")
                                .split_whitespace()
                                .map(|s| Self::socket_target(s).to_owned())
                                .collect::<Vec<_>>()
                        })
                        .collect();
                    if names.iter().all(|g| !contact_geometry.contains(g)) {
                        self.warnings.push(format!(
                            "{tag} '{}' at {} has no contact geometry in the model and can have no effect; ignored",
                            name_of(f),
                            self.at(f)
                        ));
                    } else {
                        return Err(self.unsupported(f, "contact forces are not supported"));
                    }
                }
                _ => return Err(self.unsupported(f, "force type not supported")),
            }
        }

        let mut markers = Vec::new();
        for m in marker_nodes {
            let body = self.body_ref(m, &body_idx)?;
            markers.push(Marker {
                name: name_of(m),
                body,
                location: self.vec3_or(m, "location", DVec3::ZERO)?,
            });
        }

        let name = model.attribute("name").unwrap_or("model").to_owned();
        Ok(Model {
            name,
            gravity,
            bodies,
            joints,
            coordinates,
            muscles,
            limit_forces,
            expression_forces,
            wrap_spheres,
            markers,
            warnings: self.warnings,
        })
    }

    /// The body a marker or path point is attached to (4.x: `socket_parent_frame`; 3.x: `body`).
    fn body_ref(&self, n: Node, body_idx: &HashMap<&str, usize>) -> Result<usize> {
        let name = if self.v4 {
            self.socket(n, "socket_parent_frame")
                .map(|s| Self::socket_target(&s).to_owned())
        } else {
            self.text_of(n, "body")
        }
        .unwrap_or_default();
        body_idx
            .get(name.as_str())
            .copied()
            .ok_or_else(|| ModelError::UnknownReference {
                kind: "body",
                name,
                at: self.at(n),
            })
    }

    fn ground_body(&self, n: Node<'d, 'i>) -> RawBody<'d, 'i> {
        RawBody {
            node: n,
            name: "ground".into(),
            mass: 0.0,
            com: DVec3::ZERO,
            inertia: DMat3::ZERO,
        }
    }

    fn body(&self, b: Node<'d, 'i>) -> Result<RawBody<'d, 'i>> {
        let mass = self.f64_or(b, "mass", 0.0)?;
        let com = self.vec3_or(b, "mass_center", DVec3::ZERO)?;
        let [xx, yy, zz, xy, xz, yz] = if let Some(n) = child(b, "inertia") {
            match self.numbers(n)?.as_slice() {
                [a, b2, c, d, e, f] => [*a, *b2, *c, *d, *e, *f],
                _ => return Err(self.parse_err(n, "6 numbers (xx yy zz xy xz yz)")),
            }
        } else {
            [
                self.f64_or(b, "inertia_xx", 0.0)?,
                self.f64_or(b, "inertia_yy", 0.0)?,
                self.f64_or(b, "inertia_zz", 0.0)?,
                self.f64_or(b, "inertia_xy", 0.0)?,
                self.f64_or(b, "inertia_xz", 0.0)?,
                self.f64_or(b, "inertia_yz", 0.0)?,
            ]
        };
        let name = name_of(b);
        if mass < 0.0 {
            return Err(ModelError::InvalidParameter {
                owner: name,
                field: "mass",
                value: mass,
                why: "must be non-negative",
            });
        }
        Ok(RawBody {
            node: b,
            name,
            mass,
            com,
            inertia: DMat3::from_cols(
                DVec3::new(xx, xy, xz),
                DVec3::new(xy, yy, yz),
                DVec3::new(xz, yz, zz),
            ),
        })
    }

    fn joint_kind(&self, j: Node) -> Result<JointKind> {
        match j.tag_name().name() {
            "WeldJoint" => Ok(JointKind::Weld),
            "FreeJoint" => Ok(JointKind::Free),
            "BallJoint" => Ok(JointKind::Ball),
            "CustomJoint" => Ok(JointKind::Custom),
            _ => {
                Err(self.unsupported(j, "joint type not supported (Weld, Free, Ball, Custom are)"))
            }
        }
    }

    fn coords(&self, list: Vec<Node>, kind: JointKind, joint: Node) -> Result<Vec<RawCoord>> {
        let expected = match kind {
            JointKind::Weld => 0,
            JointKind::Free => 6,
            JointKind::Ball | JointKind::Custom => 3,
        };
        if list.len() != expected {
            return Err(self.unsupported(
                joint,
                format!("expected {expected} coordinates, found {}", list.len()),
            ));
        }
        list.into_iter()
            .map(|c| {
                if self.bool_or(c, "prescribed", false)? {
                    return Err(self.unsupported(c, "prescribed coordinates are not supported"));
                }
                let range = match child(c, "range") {
                    Some(r) => match self.numbers(r)?.as_slice() {
                        [a, b] => [*a, *b],
                        _ => return Err(self.parse_err(r, "2 numbers")),
                    },
                    None => [-std::f64::consts::PI, std::f64::consts::PI],
                };
                Ok(RawCoord {
                    name: name_of(c),
                    default_value: self.f64_or(c, "default_value", 0.0)?,
                    default_speed: self.f64_or(c, "default_speed_value", 0.0)?,
                    range,
                    clamped: self.bool_or(c, "clamped", false)?,
                    locked: self.bool_or(c, "locked", false)?,
                })
            })
            .collect()
    }

    fn joint_v3(&self, j: Node<'d, 'i>, child_body: &str) -> Result<RawJoint<'d, 'i>> {
        let kind = self.joint_kind(j)?;
        if self.bool_or(j, "reverse", false)? {
            return Err(self.unsupported(j, "reversed joints are not supported"));
        }
        let coords = self.coords(set_objects(child(j, "CoordinateSet")), kind, j)?;
        let spatial = self.spatial_transform(j, kind, &coords)?;
        Ok(RawJoint {
            node: j,
            kind,
            name: name_of(j),
            parent_body: self.text_of(j, "parent_body").unwrap_or_default(),
            child_body: child_body.to_owned(),
            parent_offset: Transform::from_xyz_body_fixed(
                self.vec3_or(j, "orientation_in_parent", DVec3::ZERO)?,
                self.vec3_or(j, "location_in_parent", DVec3::ZERO)?,
            ),
            child_offset: Transform::from_xyz_body_fixed(
                self.vec3_or(j, "orientation", DVec3::ZERO)?,
                self.vec3_or(j, "location", DVec3::ZERO)?,
            ),
            coords,
            spatial,
        })
    }

    fn joint_v4(&self, j: Node<'d, 'i>) -> Result<RawJoint<'d, 'i>> {
        let kind = self.joint_kind(j)?;
        let coords = self.coords(
            child(j, "coordinates")
                .map(|c| children(c).collect())
                .unwrap_or_default(),
            kind,
            j,
        )?;
        let frames: Vec<Node> = child(j, "frames")
            .map(|f| children(f).collect())
            .unwrap_or_default();
        let resolve = |socket: &str| -> Result<(String, Transform)> {
            let target = self
                .socket(j, socket)
                .ok_or_else(|| self.unsupported(j, format!("missing <{socket}>")))?;
            let short = Self::socket_target(&target).to_owned();
            if let Some(f) = frames.iter().find(|f| name_of(**f) == short) {
                if f.tag_name().name() != "PhysicalOffsetFrame" {
                    return Err(self.unsupported(*f, "only PhysicalOffsetFrame joint frames"));
                }
                let parent = self.socket(*f, "socket_parent").unwrap_or_default();
                let parent = Self::socket_target(&parent).to_owned();
                let x = Transform::from_xyz_body_fixed(
                    self.vec3_or(*f, "orientation", DVec3::ZERO)?,
                    self.vec3_or(*f, "translation", DVec3::ZERO)?,
                );
                Ok((parent, x))
            } else {
                Ok((short, Transform::IDENTITY))
            }
        };
        let (parent_body, parent_offset) = resolve("socket_parent_frame")?;
        let (child_body, child_offset) = resolve("socket_child_frame")?;
        let spatial = self.spatial_transform(j, kind, &coords)?;
        Ok(RawJoint {
            node: j,
            kind,
            name: name_of(j),
            parent_body,
            child_body,
            parent_offset,
            child_offset,
            coords,
            spatial,
        })
    }

    /// A CustomJoint's SpatialTransform (OpenSim's `SpatialTransform`:
    /// rotation1–3 then translation1–3; an absent axis is a constant 0).
    fn spatial_transform(
        &self,
        j: Node,
        kind: JointKind,
        coords: &[RawCoord],
    ) -> Result<Option<RawTransform>> {
        if kind != JointKind::Custom {
            return Ok(None);
        }
        let st = child(j, "SpatialTransform")
            .ok_or_else(|| self.unsupported(j, "a CustomJoint needs a <SpatialTransform>"))?;
        let axis_node = |name: &str| {
            children(st).find(|n| n.tag_name().name() == "TransformAxis" && name_of(*n) == name)
        };
        let mut functions = [
            Func1::Constant(0.0),
            Func1::Constant(0.0),
            Func1::Constant(0.0),
        ];
        let mut coordinate = [usize::MAX; 3];
        let mut translation = DVec3::ZERO;
        let mut appearance: Vec<&str> = Vec::new();
        // Rotations, then translations; an absent axis is x, y, z in turn.
        let mut all_axes = [DVec3::X, DVec3::Y, DVec3::Z, DVec3::X, DVec3::Y, DVec3::Z];
        let texts: Vec<String> = TRANSFORM_AXES
            .iter()
            .map(|n| {
                axis_node(n)
                    .and_then(|t| self.text_of(t, "coordinates"))
                    .unwrap_or_default()
            })
            .collect();
        for (i, name) in TRANSFORM_AXES.iter().enumerate() {
            let Some(t) = axis_node(name) else { continue };
            let axis = self.vec3_or(t, "axis", all_axes[i])?;
            if axis.length() < 1e-12 {
                return Err(self.unsupported(t, "a transform axis of zero length"));
            }
            all_axes[i] = axis.normalize();
            let names: Vec<&str> = texts[i].split_whitespace().collect();
            // 3.x wraps the function in <function>; 4.x writes it in place,
            // named "function".
            let function_node = match child(t, "function") {
                Some(holder) => children(holder).next(),
                None => {
                    children(t).find(|n| !matches!(n.tag_name().name(), "coordinates" | "axis"))
                }
            };
            let function = if let Some(f) = function_node {
                self.function_node(f, &name_of(t))?
            } else {
                // OpenSim gives an axis without a function Constant(0), even
                // when it names a coordinate.
                Func1::Constant(0.0)
            };
            for name in &names {
                if !appearance.contains(name) {
                    appearance.push(name);
                }
            }
            let coord = match names.as_slice() {
                [] => None,
                [c] => Some(coords.iter().position(|rc| rc.name == *c).ok_or_else(|| {
                    ModelError::UnknownReference {
                        kind: "coordinate of this joint",
                        name: (*c).to_owned(),
                        at: self.at(t),
                    }
                })?),
                _ => {
                    return Err(self.unsupported(
                        t,
                        "a transform function of several coordinates is not supported",
                    ))
                }
            };
            if i < 3 {
                coordinate[i] = match (coord, &function) {
                    (Some(c), _) => c,
                    (None, Func1::Constant(_)) => 0,
                    (None, _) => {
                        return Err(self.unsupported(t, "a rotation that varies needs a coordinate"))
                    }
                };
                functions[i] = function;
            } else {
                match (coord, &function) {
                    (None, Func1::Constant(v)) => translation += axis.normalize() * *v,
                    (Some(_), Func1::Constant(v)) => translation += axis.normalize() * *v,
                    _ => return Err(self.unsupported(
                        t,
                        "translations driven by coordinates are not supported (constant ones are)",
                    )),
                }
            }
        }
        // OpenSim refuses any two collinear axes of either triple.
        for triple in [&all_axes[..3], &all_axes[3..]] {
            for (i, j) in [(0, 1), (0, 2), (1, 2)] {
                if triple[i].cross(triple[j]).length() < COLLINEAR {
                    return Err(self.unsupported(st, "two transform axes are collinear"));
                }
            }
        }
        let mut mobility = [0usize; 3];
        for (m, name) in appearance.iter().enumerate() {
            let k = coords.iter().position(|c| c.name == *name).unwrap_or(m);
            if m < 3 {
                mobility[m] = k;
            }
        }
        if appearance.len() != 3 {
            return Err(self.unsupported(
                st,
                "the transform axes must name the joint's three coordinates",
            ));
        }
        for (k, c) in coords.iter().enumerate() {
            let drives =
                (0..3).any(|i| coordinate[i] == k && !matches!(functions[i], Func1::Constant(_)));
            if !drives && !c.locked {
                return Err(self.unsupported(
                    st,
                    format!(
                        "coordinate '{}' turns no rotation (ocular's CustomJoints rotate about three axes driven by their three coordinates)",
                        c.name
                    ),
                ));
            }
        }
        Ok(Some(RawTransform {
            axes: [all_axes[0], all_axes[1], all_axes[2]],
            functions,
            coordinate,
            mobility,
            translation,
        }))
    }

    /// OpenSim's `ExpressionBasedCoordinateForce`, compiled once.
    fn expression_force(
        &self,
        f: Node,
        coord_idx: &HashMap<&str, usize>,
        coordinates: &[Coordinate],
    ) -> Result<ExpressionForce> {
        let name = self.text_of(f, "coordinate").unwrap_or_default();
        let coordinate =
            *coord_idx
                .get(name.as_str())
                .ok_or_else(|| ModelError::UnknownReference {
                    kind: "coordinate",
                    name: name.clone(),
                    at: self.at(f),
                })?;
        if coordinates[coordinate].motion_type != MotionType::Rotational {
            return Err(
                self.unsupported(f, "forces on translational coordinates are not supported")
            );
        }
        let text = self
            .text_of(f, "expression")
            .unwrap_or_else(|| "0.0".into());
        let expression = crate::expr::Expr::parse(&text, &["q", "qdot"]).map_err(|source| {
            ModelError::Expression {
                element: f.tag_name().name().to_owned(),
                name: name_of(f),
                at: self.at(f),
                source: Box::new(source),
            }
        })?;
        Ok(ExpressionForce {
            name: name_of(f),
            coordinate,
            expression,
        })
    }

    /// The ConstraintSet: `CoordinateCouplerConstraint`s between the
    /// coordinates of CustomJoints, each joint's three coordinates following
    /// those of one other joint. The dependent joint's state then follows
    /// its leader's exactly (reduced coordinates; see `ocular-sim`).
    fn constraints(
        &mut self,
        nodes: &[Node],
        joints: &mut [RotatingJoint],
        coordinates: &mut [Coordinate],
    ) -> Result<()> {
        let mut node_of = vec![None; coordinates.len()];
        for &n in nodes {
            if n.tag_name().name() != "CoordinateCouplerConstraint" {
                return Err(self.unsupported(
                    n,
                    "constraint type not supported (CoordinateCouplerConstraint is)",
                ));
            }
            let enforced =
                self.bool_or(n, "isEnforced", true)? && !self.bool_or(n, "isDisabled", false)?;
            if !enforced {
                self.warnings.push(format!(
                    "CoordinateCouplerConstraint '{}' is not enforced and has no effect",
                    name_of(n)
                ));
                continue;
            }
            let find = |tag: &str| -> Result<usize> {
                let names = self.text_of(n, tag).unwrap_or_default();
                let names: Vec<&str> = names.split_whitespace().collect();
                match names.as_slice() {
                    [one] => coordinates
                        .iter()
                        .position(|c| c.name == *one)
                        .ok_or_else(|| ModelError::UnknownReference {
                            kind: "coordinate",
                            name: (*one).to_owned(),
                            at: self.at(n),
                        }),
                    _ => Err(self.unsupported(
                        n,
                        format!("<{tag}> must name one coordinate (couplings of several are not supported)"),
                    )),
                }
            };
            let independent = find("independent_coordinate_names")?;
            let dependent = find("dependent_coordinate_name")?;
            let holder = child(n, "coupled_coordinates_function")
                .ok_or_else(|| self.unsupported(n, "no <coupled_coordinates_function>"))?;
            let function = self.function(holder, &name_of(n))?;
            let scale = self.f64_or(n, "scale_factor", 1.0)?;
            let custom = |c: usize| {
                let cd = &coordinates[c];
                cd.dof.is_some() && matches!(joints[cd.joint].rotation, JointRotation::Axes(_))
            };
            if !custom(independent) || !custom(dependent) {
                return Err(self.unsupported(
                    n,
                    "couplings are supported between free coordinates of CustomJoints",
                ));
            }
            if coordinates[dependent].coupling.is_some() {
                return Err(self.unsupported(n, "coordinate already coupled by another constraint"));
            }
            node_of[dependent] = Some(n);
            coordinates[dependent].coupling = Some(CoordinateCoupling {
                name: name_of(n),
                independent,
                function,
                scale,
            });
        }
        for (j, joint) in joints.iter_mut().enumerate() {
            let coords: Vec<usize> = (0..coordinates.len())
                .filter(|&c| coordinates[c].joint == j && coordinates[c].dof.is_some())
                .collect();
            let coupled: Vec<&CoordinateCoupling> = coords
                .iter()
                .filter_map(|&c| coordinates[c].coupling.as_ref())
                .collect();
            if coupled.is_empty() {
                continue;
            }
            let first = coords
                .iter()
                .find_map(|&c| node_of[c])
                .ok_or_else(|| ModelError::NotAModel("coupling without a constraint".into()))?;
            let leaders: Vec<usize> = coupled
                .iter()
                .map(|k| coordinates[k.independent].joint)
                .collect();
            if coupled.len() != coords.len() || leaders.iter().any(|&l| l != leaders[0]) {
                return Err(self.unsupported(
                    first,
                    format!(
                        "joint '{}': ocular couples a joint's three coordinates to those of one other joint, not some of them",
                        joint.name
                    ),
                ));
            }
            let leader = leaders[0];
            if leader == j
                || coordinates
                    .iter()
                    .any(|c| c.joint == leader && c.coupling.is_some())
            {
                return Err(self.unsupported(
                    first,
                    "a joint coupled to itself or to a coupled joint (chains of couplings) is not supported",
                ));
            }
            joint.follows = Some(leader);
        }
        Ok(())
    }

    /// Resolves the joint tree into fixed and rotating bodies.
    fn assemble(
        &self,
        raw_bodies: Vec<RawBody>,
        raw_joints: Vec<RawJoint>,
    ) -> Result<(Vec<Body>, Vec<RotatingJoint>, Vec<Coordinate>)> {
        let n = raw_bodies.len();
        let mut motion: Vec<Option<BodyMotion>> = vec![None; n];
        motion[0] = Some(BodyMotion::Fixed(Transform::IDENTITY));
        let index: HashMap<&str, usize> = raw_bodies
            .iter()
            .enumerate()
            .map(|(i, b)| (b.name.as_str(), i))
            .collect();
        let mut joints: Vec<RotatingJoint> = Vec::new();
        let mut coordinates: Vec<Coordinate> = Vec::new();
        let mut pending: Vec<&RawJoint> = raw_joints.iter().collect();
        while !pending.is_empty() {
            let before = pending.len();
            let mut rest = Vec::new();
            for rj in pending {
                let parent = *index.get(rj.parent_body.as_str()).ok_or_else(|| {
                    ModelError::UnknownReference {
                        kind: "body",
                        name: rj.parent_body.clone(),
                        at: self.at(rj.node),
                    }
                })?;
                let childb = *index.get(rj.child_body.as_str()).ok_or_else(|| {
                    ModelError::UnknownReference {
                        kind: "body",
                        name: rj.child_body.clone(),
                        at: self.at(rj.node),
                    }
                })?;
                let parent_pose = match &motion[parent] {
                    None => {
                        rest.push(rj);
                        continue;
                    }
                    Some(BodyMotion::Fixed(x)) => *x,
                    Some(BodyMotion::Ground) => Transform::IDENTITY,
                    Some(BodyMotion::Rotating(_)) => {
                        return Err(self.unsupported(
                            rj.node,
                            "a joint whose parent body moves (chains of mobile bodies) is not supported",
                        ))
                    }
                };
                if motion[childb].is_some() && childb != 0 {
                    return Err(self.unsupported(rj.node, "body has two joints (closed loop)"));
                }
                let ground_to_f = parent_pose.compose(&rj.parent_offset);
                let joint_index = joints.len();
                let rot_locked: Vec<bool> = rj.coords.iter().take(3).map(|c| c.locked).collect();
                let trans: Vec<&RawCoord> = rj.coords.iter().skip(3).collect();
                let q_default = |k: usize| rj.coords.get(k).map_or(0.0, |c| c.default_value);
                let t_default = match &rj.spatial {
                    Some(st) => st.translation,
                    None => DVec3::new(
                        trans.first().map_or(0.0, |c| c.default_value),
                        trans.get(1).map_or(0.0, |c| c.default_value),
                        trans.get(2).map_or(0.0, |c| c.default_value),
                    ),
                };
                let rotation = match &rj.spatial {
                    Some(st) => JointRotation::Axes(Box::new(RotationAxes {
                        axes: st.axes,
                        functions: st.functions.clone(),
                        coordinate: st.coordinate,
                        mobility: st.mobility,
                    })),
                    None => JointRotation::EulerXyz,
                };
                if trans.iter().any(|c| !c.locked) {
                    return Err(self.unsupported(
                        rj.node,
                        "unlocked translational coordinates are not supported",
                    ));
                }
                let all_locked = rj.kind == JointKind::Weld || rot_locked.iter().all(|&l| l);
                let q = DVec3::new(q_default(0), q_default(1), q_default(2));
                if all_locked {
                    let x_fm = Transform {
                        rotation: match &rotation {
                            JointRotation::EulerXyz => rotation_xyz_body_fixed(q),
                            JointRotation::Axes(a) => a.kinematics(q).rotation,
                        },
                        translation: t_default,
                    };
                    motion[childb] = Some(BodyMotion::Fixed(
                        ground_to_f
                            .compose(&x_fm)
                            .compose(&rj.child_offset.inverse()),
                    ));
                } else if rot_locked.iter().any(|&l| l) {
                    return Err(self.unsupported(
                        rj.node,
                        "partly locked rotations are not supported (lock all three or none)",
                    ));
                } else {
                    let b = &raw_bodies[childb];
                    let pivot_in_body = rj.child_offset.translation;
                    let d = b.com - pivot_in_body;
                    let parallel = b.mass
                        * (DMat3::from_diagonal(DVec3::splat(d.length_squared())) - outer(d, d));
                    joints.push(RotatingJoint {
                        name: rj.name.clone(),
                        body: childb,
                        ground_to_f,
                        locked_translation: t_default,
                        body_to_m: rj.child_offset,
                        rotation_coords: [0; 3],
                        first_dof: 3 * joint_index,
                        pivot_inertia: b.inertia + parallel,
                        pivot_to_com: d,
                        rotation,
                        follows: None,
                    });
                    motion[childb] = Some(BodyMotion::Rotating(joint_index));
                }
                for (axis, c) in rj.coords.iter().enumerate() {
                    let ci = coordinates.len();
                    let dof = if !all_locked && axis < 3 {
                        if let Some(j) = joints.last_mut() {
                            j.rotation_coords[axis] = ci;
                        }
                        Some(3 * joint_index + axis)
                    } else {
                        None
                    };
                    coordinates.push(Coordinate {
                        name: c.name.clone(),
                        motion_type: if axis < 3 {
                            MotionType::Rotational
                        } else {
                            MotionType::Translational
                        },
                        default_value: c.default_value,
                        default_speed: c.default_speed,
                        range: c.range,
                        clamped: c.clamped,
                        locked: c.locked || all_locked,
                        joint: joint_index,
                        axis,
                        dof,
                        coupling: None,
                    });
                }
            }
            if rest.len() == before {
                return Err(self.unsupported(
                    rest[0].node,
                    "joint cannot be connected to ground (missing or circular parent)",
                ));
            }
            pending = rest;
        }
        let mut bodies = Vec::with_capacity(n);
        for (i, b) in raw_bodies.iter().enumerate() {
            let m = if i == 0 {
                BodyMotion::Ground
            } else {
                motion[i].clone().ok_or_else(|| {
                    self.unsupported(b.node, "body has no joint connecting it to ground")
                })?
            };
            bodies.push(Body {
                name: b.name.clone(),
                mass: b.mass,
                mass_center: b.com,
                inertia: b.inertia,
                motion: m,
            });
        }
        Ok((bodies, joints, coordinates))
    }

    fn function(&self, holder: Node, owner: &str) -> Result<Func1> {
        let f = children(holder)
            .next()
            .ok_or_else(|| self.unsupported(holder, "empty function"))?;
        self.function_node(f, owner)
    }

    fn function_node(&self, f: Node, owner: &str) -> Result<Func1> {
        match f.tag_name().name() {
            "Constant" => Ok(Func1::Constant(self.f64_or(f, "value", 0.0)?)),
            "LinearFunction" => {
                let c = child(f, "coefficients")
                    .map(|n| self.numbers(n))
                    .transpose()?
                    .unwrap_or_else(|| vec![1.0, 0.0]);
                match c.as_slice() {
                    [a, b] => Ok(Func1::Linear {
                        slope: *a,
                        intercept: *b,
                    }),
                    _ => Err(self.parse_err(f, "2 coefficients")),
                }
            }
            "SimmSpline" => {
                let x = child(f, "x")
                    .map(|n| self.numbers(n))
                    .transpose()?
                    .unwrap_or_default();
                let y = child(f, "y")
                    .map(|n| self.numbers(n))
                    .transpose()?
                    .unwrap_or_default();
                Ok(Func1::Spline(CubicSpline::new(owner, x, y)?))
            }
            _ => Err(self.unsupported(
                f,
                "function type not supported (SimmSpline, Constant, LinearFunction are)",
            )),
        }
    }

    fn muscle(
        &mut self,
        m: Node,
        body_idx: &HashMap<&str, usize>,
        coord_idx: &HashMap<&str, usize>,
        spheres: &[WrapSphere],
        other_wraps: &HashMap<String, Node>,
    ) -> Result<Muscle> {
        let name = name_of(m);
        let gp = child(m, "GeometryPath")
            .ok_or_else(|| self.unsupported(m, "muscle without a GeometryPath"))?;
        let mut points = Vec::new();
        for p in set_objects(child(gp, "PathPointSet")) {
            let body = self.body_ref(p, body_idx)?;
            let location = match p.tag_name().name() {
                "PathPoint" => PointLocation::Fixed(self.vec3_or(p, "location", DVec3::ZERO)?),
                "MovingPathPoint" => {
                    let mut funcs = Vec::with_capacity(3);
                    let mut coord: Option<usize> = None;
                    for (ax, loc) in [
                        ("x", "x_location"),
                        ("y", "y_location"),
                        ("z", "z_location"),
                    ] {
                        let f = match child(p, loc) {
                            Some(h) => self.function(h, &format!("{name}.{}.{loc}", name_of(p)))?,
                            None => Func1::Constant(0.0),
                        };
                        let cname = if self.v4 {
                            self.socket(p, &format!("socket_{ax}_coordinate"))
                                .map(|s| Self::socket_target(&s).to_owned())
                        } else {
                            self.text_of(p, &format!("{ax}_coordinate"))
                        };
                        if let Some(cn) = cname.filter(|s| !s.is_empty()) {
                            let ci = *coord_idx.get(cn.as_str()).ok_or(
                                ModelError::UnknownReference {
                                    kind: "coordinate",
                                    name: cn.clone(),
                                    at: self.at(p),
                                },
                            )?;
                            if coord.is_some_and(|c| c != ci) {
                                return Err(self.unsupported(
                                    p,
                                    "all components must depend on the same coordinate",
                                ));
                            }
                            coord = Some(ci);
                        } else if !matches!(f, Func1::Constant(_)) {
                            return Err(self.unsupported(p, format!("{loc} has no coordinate")));
                        }
                        funcs.push(f);
                    }
                    let mut it = funcs.into_iter();
                    let (fx, fy, fz) = match (it.next(), it.next(), it.next()) {
                        (Some(a), Some(b), Some(c)) => (a, b, c),
                        _ => return Err(self.unsupported(p, "incomplete moving point")),
                    };
                    let functions = [fx, fy, fz];
                    PointLocation::Moving {
                        packed: Spline3::pack(&functions),
                        functions,
                        coordinate: coord,
                    }
                }
                _ => return Err(self.unsupported(p, "path point type not supported")),
            };
            points.push(PathPoint {
                name: name_of(p),
                body,
                location,
            });
        }
        if points.len() < 2 {
            return Err(self.unsupported(gp, "a path needs at least two points"));
        }
        let mut wraps = Vec::new();
        for w in set_objects(child(gp, "PathWrapSet")) {
            let wo = self.text_of(w, "wrap_object").unwrap_or_default();
            let Some(sphere) = spheres.iter().position(|s| s.name == wo) else {
                if let Some(other) = other_wraps.get(&wo) {
                    return Err(
                        self.unsupported(
                            *other,
                            "wrap object type not supported (WrapSphere and spherical WrapEllipsoid are)",
                        )
                    );
                }
                // An inactive sphere is skipped by OpenSim too; anything else is a bad reference.
                let exists_inactive = self.doc.descendants().any(|n| {
                    matches!(n.tag_name().name(), "WrapSphere" | "WrapEllipsoid")
                        && name_of(n) == wo
                });
                if exists_inactive {
                    continue;
                }
                return Err(ModelError::UnknownReference {
                    kind: "wrap object",
                    name: wo,
                    at: self.at(w),
                });
            };
            let range = match child(w, "range") {
                Some(r) => match self.numbers(r)?.as_slice() {
                    [a, b] => [*a as i64, *b as i64],
                    _ => return Err(self.parse_err(r, "2 integers")),
                },
                None => [-1, -1],
            };
            let last = points.len() - 1;
            let start = if range[0] < 1 {
                0
            } else {
                (range[0] - 1) as usize
            };
            let end = if range[1] < 1 {
                last
            } else {
                (range[1] - 1) as usize
            };
            if start > last || end > last || start >= end {
                return Err(self.unsupported(w, "wrap range outside the path"));
            }
            if !wraps.is_empty() {
                // OpenSim iterates several wrap objects against each other; ocular
                // implements the single-object case only.
                return Err(self.unsupported(w, "more than one wrap object on a path"));
            }
            wraps.push(PathWrap { sphere, start, end });
        }

        let lopt = self.f64_or(m, "optimal_fiber_length", 0.1)?;
        let fmax = self.f64_or(m, "max_isometric_force", 1000.0)?;
        let lts = self.f64_or(m, "tendon_slack_length", 0.2)?;
        let alpha = self.f64_or(m, "pennation_angle_at_optimal", 0.0)?;
        let max_alpha = self.f64_or(m, "maximum_pennation_angle", 0.1f64.acos())?;
        let vmax = self.f64_or(m, "max_contraction_velocity", 10.0)?;
        let min_act = self.f64_or(m, "minimum_activation", 0.01)?;
        let ignore_tc = self.bool_or(m, "ignore_tendon_compliance", false)?;
        let ignore_ad = self.bool_or(m, "ignore_activation_dynamics", false)?;
        let positive = |field: &'static str, v: f64| -> Result<()> {
            if v > 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err(ModelError::InvalidParameter {
                    owner: name.clone(),
                    field,
                    value: v,
                    why: "must be positive",
                })
            }
        };
        positive("optimal_fiber_length", lopt)?;
        positive("max_isometric_force", fmax)?;
        positive("max_contraction_velocity", vmax)?;
        if lts < 0.0 || (!ignore_tc && lts <= 0.0) {
            return Err(ModelError::InvalidParameter {
                owner: name.clone(),
                field: "tendon_slack_length",
                value: lts,
                why: if ignore_tc {
                    "must be non-negative"
                } else {
                    "must be positive for an elastic tendon (its strain is relative to it)"
                },
            });
        }
        if !(0.0..std::f64::consts::FRAC_PI_2).contains(&alpha) {
            return Err(ModelError::InvalidParameter {
                owner: name.clone(),
                field: "pennation_angle_at_optimal",
                value: alpha,
                why: "must be in [0, π/2)",
            });
        }
        if !(0.0..1.0).contains(&min_act) {
            return Err(ModelError::InvalidParameter {
                owner: name.clone(),
                field: "minimum_activation",
                value: min_act,
                why: "must be in [0, 1)",
            });
        }
        let tau_act = self.f64_or(m, "activation_time_constant", 0.010)?;
        let tau_deact = self.f64_or(m, "deactivation_time_constant", 0.040)?;
        positive("activation_time_constant", tau_act)?;
        positive("deactivation_time_constant", tau_deact)?;
        let damping = self.f64_or(m, "fiber_damping", 0.1)?;
        if damping < 0.0 {
            return Err(ModelError::InvalidParameter {
                owner: name.clone(),
                field: "fiber_damping",
                value: damping,
                why: "must be non-negative",
            });
        }
        let default_activation = self.f64_or(m, "default_activation", 0.05)?;
        if !(0.0..=1.0).contains(&default_activation) {
            return Err(ModelError::InvalidParameter {
                owner: name.clone(),
                field: "default_activation",
                value: default_activation,
                why: "must be in [0, 1]",
            });
        }
        let min_control = self.f64_or(m, "min_control", min_act)?;
        let max_control = self.f64_or(m, "max_control", 1.0)?;

        let mut fal = match child(m, "ActiveForceLengthCurve") {
            Some(c) => {
                let d = ActiveForceLengthParams::default();
                ActiveForceLengthParams {
                    min_norm_active_fiber_length: self.f64_or(
                        c,
                        "min_norm_active_fiber_length",
                        d.min_norm_active_fiber_length,
                    )?,
                    transition_norm_fiber_length: self.f64_or(
                        c,
                        "transition_norm_fiber_length",
                        d.transition_norm_fiber_length,
                    )?,
                    max_norm_active_fiber_length: self.f64_or(
                        c,
                        "max_norm_active_fiber_length",
                        d.max_norm_active_fiber_length,
                    )?,
                    shallow_ascending_slope: self.f64_or(
                        c,
                        "shallow_ascending_slope",
                        d.shallow_ascending_slope,
                    )?,
                    minimum_value: self.f64_or(c, "minimum_value", d.minimum_value)?,
                }
            }
            None => ActiveForceLengthParams::default(),
        };
        let mut fv = match child(m, "ForceVelocityCurve") {
            Some(c) => {
                let d = ForceVelocityParams::default();
                ForceVelocityParams {
                    concentric_slope_at_vmax: self.f64_or(
                        c,
                        "concentric_slope_at_vmax",
                        d.concentric_slope_at_vmax,
                    )?,
                    concentric_slope_near_vmax: self.f64_or(
                        c,
                        "concentric_slope_near_vmax",
                        d.concentric_slope_near_vmax,
                    )?,
                    isometric_slope: self.f64_or(c, "isometric_slope", d.isometric_slope)?,
                    eccentric_slope_at_vmax: self.f64_or(
                        c,
                        "eccentric_slope_at_vmax",
                        d.eccentric_slope_at_vmax,
                    )?,
                    eccentric_slope_near_vmax: self.f64_or(
                        c,
                        "eccentric_slope_near_vmax",
                        d.eccentric_slope_near_vmax,
                    )?,
                    max_eccentric_velocity_force_multiplier: self.f64_or(
                        c,
                        "max_eccentric_velocity_force_multiplier",
                        d.max_eccentric_velocity_force_multiplier,
                    )?,
                    concentric_curviness: self.f64_or(
                        c,
                        "concentric_curviness",
                        d.concentric_curviness,
                    )?,
                    eccentric_curviness: self.f64_or(
                        c,
                        "eccentric_curviness",
                        d.eccentric_curviness,
                    )?,
                }
            }
            None => ForceVelocityParams::default(),
        };
        let fpe = match child(m, "FiberForceLengthCurve") {
            Some(c) => {
                let d = FiberForceLengthParams::default();
                FiberForceLengthParams {
                    strain_at_zero_force: self.f64_or(
                        c,
                        "strain_at_zero_force",
                        d.strain_at_zero_force,
                    )?,
                    strain_at_one_norm_force: self.f64_or(
                        c,
                        "strain_at_one_norm_force",
                        d.strain_at_one_norm_force,
                    )?,
                    stiffness_at_low_force: self.opt_f64(c, "stiffness_at_low_force")?,
                    stiffness_at_one_norm_force: self.opt_f64(c, "stiffness_at_one_norm_force")?,
                    curviness: self.opt_f64(c, "curviness")?,
                }
            }
            None => FiberForceLengthParams::default(),
        };
        let fse = match child(m, "TendonForceLengthCurve") {
            Some(c) => {
                let d = TendonForceLengthParams::default();
                TendonForceLengthParams {
                    strain_at_one_norm_force: self.f64_or(
                        c,
                        "strain_at_one_norm_force",
                        d.strain_at_one_norm_force,
                    )?,
                    stiffness_at_one_norm_force: self.opt_f64(c, "stiffness_at_one_norm_force")?,
                    norm_force_at_toe_end: self.opt_f64(c, "norm_force_at_toe_end")?,
                    curviness: self.opt_f64(c, "curviness")?,
                }
            }
            None => TendonForceLengthParams::default(),
        };
        // OpenSim switches to the undamped (classic Hill) model below this
        // damping, and adjusts the curves to the configuration.
        let damping = if damping < MIN_NONZERO_DAMPING {
            0.0
        } else {
            damping
        };
        let classic = !ignore_tc && damping == 0.0;
        if classic {
            if min_act < 0.01 {
                return Err(ModelError::InvalidParameter {
                    owner: name.clone(),
                    field: "minimum_activation",
                    value: min_act,
                    why: "must be at least 0.01 for an elastic tendon without fiber damping \
                          (the classic Hill model is singular at zero activation)",
                });
            }
            fal.minimum_value = fal.minimum_value.max(0.1);
            fv.concentric_slope_at_vmax = fv
                .concentric_slope_at_vmax
                .max(0.5 * fv.concentric_slope_near_vmax);
            fv.eccentric_slope_at_vmax = fv
                .eccentric_slope_at_vmax
                .max(0.5 * fv.eccentric_slope_near_vmax);
        } else {
            fal.minimum_value = fal.minimum_value.min(0.0);
            fv.concentric_slope_at_vmax = fv.concentric_slope_at_vmax.min(0.0);
            fv.eccentric_slope_at_vmax = fv.eccentric_slope_at_vmax.min(0.0);
        }
        let fv_inverse = if ignore_tc {
            None
        } else {
            // Finite end slopes: half the near-v_max slopes, whatever the curve's own.
            let inv = ForceVelocityParams {
                concentric_slope_at_vmax: 0.5 * fv.concentric_slope_near_vmax,
                eccentric_slope_at_vmax: 0.5 * fv.eccentric_slope_near_vmax,
                ..fv
            };
            Some(self.curve(
                format!("{name}.ForceVelocityInverseCurve"),
                format!("fvinv{inv:?}"),
                |n| force_velocity_inverse(n, &inv),
            )?)
        };
        let fal = self.curve(
            format!("{name}.ActiveForceLengthCurve"),
            format!("fal{fal:?}"),
            |n| active_force_length(n, &fal),
        )?;
        let fv = self.curve(
            format!("{name}.ForceVelocityCurve"),
            format!("fv{fv:?}"),
            |n| force_velocity(n, &fv),
        )?;
        let fpe = self.curve(
            format!("{name}.FiberForceLengthCurve"),
            format!("fpe{fpe:?}"),
            |n| fiber_force_length(n, &fpe),
        )?;
        let fse = self.curve(
            format!("{name}.TendonForceLengthCurve"),
            format!("fse{fse:?}"),
            |n| tendon_force_length(n, &fse),
        )?;

        // Minimum fibre length: the larger of the active curve's floor and the
        // fixed-width pennation model's limit (OpenSim's rule).
        let h = lopt * alpha.sin();
        let pen_min = if max_alpha > 1e-14 {
            h / max_alpha.sin()
        } else {
            0.01 * lopt
        };
        let min_fiber = (fal.domain().0 * lopt)
            .max(pen_min)
            .max(f64::EPSILON.powf(0.875));
        Ok(Muscle {
            name: name.clone(),
            path: GeometryPath { points, wraps },
            max_isometric_force: fmax,
            optimal_fiber_length: lopt,
            tendon_slack_length: lts,
            pennation_angle_at_optimal: alpha,
            maximum_pennation_angle: max_alpha,
            max_contraction_velocity: vmax,
            ignore_tendon_compliance: ignore_tc,
            ignore_activation_dynamics: ignore_ad,
            fiber_damping: damping,
            default_activation,
            // OpenSim's default is the default l_opt (0.1 m), not this muscle's.
            default_fiber_length: self.f64_or(m, "default_fiber_length", 0.1)?,
            activation_time_constant: tau_act,
            deactivation_time_constant: tau_deact,
            minimum_activation: min_act,
            min_control,
            max_control,
            active_force_length: fal,
            force_velocity: fv,
            force_velocity_inverse: fv_inverse,
            fiber_force_length: fpe,
            tendon_force_length: fse,
            minimum_fiber_length: min_fiber,
            parallelogram_height: h,
        })
    }

    fn curve(
        &mut self,
        name: String,
        key: String,
        build: impl FnOnce(&str) -> Result<SmoothCurve>,
    ) -> Result<SmoothCurve> {
        if let Some(c) = self.curves.get(&key) {
            return Ok(c.renamed(&name));
        }
        let c = build(&name)?;
        self.curves.insert(key, c.clone());
        Ok(c)
    }

    fn limit_force(
        &self,
        f: Node,
        coord_idx: &HashMap<&str, usize>,
        coordinates: &[Coordinate],
    ) -> Result<CoordinateLimitForce> {
        let cname = self.text_of(f, "coordinate").unwrap_or_default();
        let ci = *coord_idx
            .get(cname.as_str())
            .ok_or_else(|| ModelError::UnknownReference {
                kind: "coordinate",
                name: cname.clone(),
                at: self.at(f),
            })?;
        // `compute_dissipation_energy` only adds a reporting state: no effect on motion.
        // OpenSim's file units: limits and transition in degrees, stiffness
        // per degree and damping per degree/s for rotational coordinates.
        let w = match coordinates[ci].motion_type {
            MotionType::Rotational => std::f64::consts::PI / 180.0,
            MotionType::Translational => 1.0,
        };
        let out = CoordinateLimitForce {
            name: name_of(f),
            coordinate: ci,
            upper_limit: w * self.f64_or(f, "upper_limit", 0.0)?,
            upper_stiffness: self.f64_or(f, "upper_stiffness", 1.0)? / w,
            lower_limit: w * self.f64_or(f, "lower_limit", 0.0)?,
            lower_stiffness: self.f64_or(f, "lower_stiffness", 1.0)? / w,
            damping: self.f64_or(f, "damping", 0.001)? / w,
            transition: w * self.f64_or(f, "transition", 0.1)?,
        };
        for (field, v) in [
            ("upper_stiffness", out.upper_stiffness),
            ("lower_stiffness", out.lower_stiffness),
            ("transition", out.transition),
        ] {
            if v <= 0.0 {
                return Err(ModelError::InvalidParameter {
                    owner: out.name.clone(),
                    field,
                    value: v,
                    why: "must be positive",
                });
            }
        }
        if out.damping < 0.0 {
            return Err(ModelError::InvalidParameter {
                owner: out.name,
                field: "damping",
                value: out.damping,
                why: "must be non-negative",
            });
        }
        Ok(out)
    }
}

fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}
