//! Clinical variants: nerve palsies, muscle weakness and strabismus surgery
//! as edits of an OpenSim model document.
//!
//! A variant edits the `.osim` text and the model is imported again, so that
//! the model ocular simulates and the file [`apply`] returns are the same
//! thing: the written file, loaded by ocular or by OpenSim, is the variant.
//!
//! | spec | edit |
//! |---|---|
//! | `weaken:MUSCLE:FACTOR` | `max_isometric_force` × FACTOR (FACTOR > 0) |
//! | `palsy:MUSCLE` | `min_control`, `max_control` and `default_activation` = `minimum_activation`: the muscle is never excited ([`ocular_model::Muscle::palsied`]), its passive force stays |
//! | `cn3:right\|left` | palsies of MR, SR, IR and IO of that eye |
//! | `cn4:right\|left` | palsy of SO |
//! | `cn6:right\|left` | palsy of LR |
//! | `resect:MUSCLE:MM` | the muscle–tendon unit shortened by MM mm at the same insertion (below) |
//! | `recess:MUSCLE:MM` | the insertion moved MM mm back along the muscle's path over the globe (below) |
//!
//! **Resection.** The tendon is shortened first: `tendon_slack_length` − MM,
//! down to [`RESECT_TENDON_KEPT`] (OpenSim needs a positive slack length;
//! the paper's recti have 3.8–4.4 mm tendons and 4–6 mm resections are
//! common). What remains, Δ, is taken from the fibre: removing Δ of a fibre
//! whose length at the model's default pose is l_f0 removes that share of
//! its sarcomeres, so `optimal_fiber_length` × (1 − Δ / l_f0). A resection
//! that would remove half the fibre or more is an error.
//!
//! **Recession.** A path wrapped over a sphere lies in the plane through the
//! sphere's centre and the two points either side of the contact. The
//! insertion (the path's last point, fixed on the globe) is turned in that
//! plane — the plane of the insertion, the globe's centre and the path's
//! previous point, at the model's default pose — towards the previous point,
//! by the angle MM / r, r its distance from the centre: an arc of MM along
//! the globe's surface at the insertion, as a surgeon measures it. Where
//! the new insertion lies past the muscle's arc of contact, the path
//! reaches it straight, as the wrap dictates. It is an error to take an
//! insertion in front of the equator (the globe frame's y–z plane; its x
//! axis is the line of sight) behind it, or any insertion as far as the
//! point beneath the previous point.

use std::fmt;
use std::str::FromStr;

use glam::{DMat3, DVec3};
use ocular_model::{parse_osim, BodyMotion, Model, ModelError, PointLocation, Transform};
use roxmltree::{Document, Node};
use thiserror::Error;

use crate::Data;

/// Tendon a resection leaves, m (0.1 mm).
pub const RESECT_TENDON_KEPT: f64 = 1e-4;

/// One edit of one muscle.
#[derive(Debug, Clone, PartialEq)]
pub enum Edit {
    /// `max_isometric_force` × factor.
    Weaken(f64),
    /// Never excited.
    Palsy,
    /// Shortened by this many metres at the same insertion.
    Resect(f64),
    /// Insertion moved back this many metres along the globe.
    Recess(f64),
}

/// A variant: an edit of a named muscle, with the spec it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Variant {
    /// The spec as given (a nerve preset gives several variants, each with
    /// the preset's spec).
    pub spec: String,
    /// The muscle's name in the model.
    pub muscle: String,
    /// What is done to it.
    pub edit: Edit,
}

/// Errors of a variant: its spec, or its application to a model.
#[derive(Debug, Error)]
pub enum VariantError {
    /// A malformed spec or a bad value.
    #[error("variant '{spec}': {why}")]
    Spec {
        /// The spec.
        spec: String,
        /// What is wrong.
        why: String,
    },
    /// The model has no such muscle.
    #[error("variant '{spec}': the model has no muscle '{muscle}' (its muscles: {known})")]
    UnknownMuscle {
        /// The spec.
        spec: String,
        /// The muscle named.
        muscle: String,
        /// The model's muscles, comma-separated.
        known: String,
    },
    /// The edit cannot be made on this model (geometry, limits).
    #[error("variant '{spec}' on muscle {muscle}: {why}")]
    Invalid {
        /// The spec.
        spec: String,
        /// The muscle.
        muscle: String,
        /// Why.
        why: String,
    },
    /// The model, or the edited model, does not import.
    #[error("{}{source}", if spec.is_empty() { "model: ".to_owned() } else { format!("variant '{spec}': ") })]
    Model {
        /// The spec ("" for the unedited model).
        spec: String,
        /// The import error.
        #[source]
        source: ModelError,
    },
}

const SPECS: &str = "weaken:MUSCLE:FACTOR, palsy:MUSCLE, cn3|cn4|cn6:right|left, resect:MUSCLE:MM or recess:MUSCLE:MM";

/// Parses one spec; a nerve preset gives one variant per muscle it supplies.
pub fn parse_spec(spec: &str) -> Result<Vec<Variant>, VariantError> {
    let bad = |why: String| VariantError::Spec {
        spec: spec.to_owned(),
        why,
    };
    let parts: Vec<&str> = spec.trim().split(':').collect();
    let number = |s: &str, what: &str| -> Result<f64, VariantError> {
        let v: f64 = s
            .trim()
            .parse()
            .map_err(|_| bad(format!("{what} '{s}' is not a number")))?;
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(bad(format!("{what} must be positive and finite, got {s}")))
        }
    };
    let one = |muscle: &str, edit: Edit| -> Result<Vec<Variant>, VariantError> {
        if muscle.trim().is_empty() {
            return Err(bad("no muscle named".into()));
        }
        Ok(vec![Variant {
            spec: spec.to_owned(),
            muscle: muscle.trim().to_owned(),
            edit,
        }])
    };
    match parts.as_slice() {
        ["weaken", m, f] => one(m, Edit::Weaken(number(f, "factor")?)),
        ["palsy", m] => one(m, Edit::Palsy),
        ["resect", m, mm] => one(m, Edit::Resect(number(mm, "length (mm)")? * 1e-3)),
        ["recess", m, mm] => one(m, Edit::Recess(number(mm, "length (mm)")? * 1e-3)),
        [nerve @ ("cn3" | "cn4" | "cn6"), side] => {
            let prefix = match side.trim() {
                "right" => "r",
                "left" => "l",
                other => return Err(bad(format!("side must be right or left, got '{other}'"))),
            };
            let muscles: &[&str] = match *nerve {
                "cn3" => &["MR", "SR", "IR", "IO"],
                "cn4" => &["SO"],
                _ => &["LR"],
            };
            Ok(muscles
                .iter()
                .map(|m| Variant {
                    spec: spec.to_owned(),
                    muscle: format!("{prefix}{m}"),
                    edit: Edit::Palsy,
                })
                .collect())
        }
        _ => Err(bad(format!("expected {SPECS}"))),
    }
}

/// Parses a list of specs, in order.
pub fn parse_specs<S: AsRef<str>>(specs: &[S]) -> Result<Vec<Variant>, VariantError> {
    let mut out = Vec::new();
    for s in specs {
        out.extend(parse_spec(s.as_ref())?);
    }
    Ok(out)
}

impl fmt::Display for Variant {
    /// The variant as a spec of its own muscle (`palsy:rLR` for one muscle
    /// of `cn6:right`).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.edit {
            Edit::Weaken(k) => write!(f, "weaken:{}:{k}", self.muscle),
            Edit::Palsy => write!(f, "palsy:{}", self.muscle),
            Edit::Resect(m) => write!(f, "resect:{}:{}", self.muscle, mm(m)),
            Edit::Recess(m) => write!(f, "recess:{}:{}", self.muscle, mm(m)),
        }
    }
}

/// Metres as millimetres, rounded to 1e-9 mm (so that 4.5e-3 prints 4.5).
fn mm(m: f64) -> f64 {
    (m * 1e12).round() / 1e9
}

impl FromStr for Variant {
    type Err = VariantError;

    /// One variant of one muscle; a spec of several muscles (`cn3:…`) is
    /// [`parse_spec`]'s.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let mut v = parse_spec(s)?;
        match v.len() {
            1 => Ok(v.remove(0)),
            _ => Err(VariantError::Spec {
                spec: s.to_owned(),
                why: "a preset of several muscles; use parse_spec".into(),
            }),
        }
    }
}

/// An edited model: its document and its import.
#[derive(Debug, Clone)]
pub struct Edited {
    /// The edited `.osim` text.
    pub text: String,
    /// The model it imports to.
    pub model: Model,
}

/// Applies `variants`, in order, to the `.osim` document `text`.
pub fn apply(text: &str, variants: &[Variant]) -> Result<Edited, VariantError> {
    let mut text = text.to_owned();
    let mut model = parse_osim(&text).map_err(|source| VariantError::Model {
        spec: String::new(),
        source,
    })?;
    for v in variants {
        let edits = edits(&text, &model, v)?;
        text = splice(&text, edits);
        model = parse_osim(&text).map_err(|source| VariantError::Model {
            spec: v.spec.clone(),
            source,
        })?;
    }
    Ok(Edited { text, model })
}

/// Applies `variants` to the model file at `path`, or to the embedded paper
/// model (its OpenSim 4 form) when `path` is `None`.
pub fn apply_to_file(
    path: Option<&std::path::Path>,
    variants: &[Variant],
) -> Result<Edited, VariantError> {
    match path {
        None => apply(ocular_model::DEFAULT_MODEL_V4_XML, variants),
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| VariantError::Model {
                spec: String::new(),
                source: ModelError::Io {
                    path: p.display().to_string(),
                    source: e,
                },
            })?;
            apply(&text, variants)
        }
    }
}

/// A replacement of a byte range of the document.
type Splice = (std::ops::Range<usize>, String);

fn splice(text: &str, mut edits: Vec<Splice>) -> String {
    edits.sort_by_key(|e| std::cmp::Reverse(e.0.start));
    let mut out = text.to_owned();
    for (r, s) in edits {
        out.replace_range(r, &s);
    }
    out
}

/// Shortest text that reads back as the same `f64`.
fn num(v: f64) -> String {
    format!("{v}")
}

fn vec3(v: DVec3) -> String {
    format!("{} {} {}", num(v.x), num(v.y), num(v.z))
}

fn elements<'a, 'i>(n: Node<'a, 'i>) -> impl Iterator<Item = Node<'a, 'i>> {
    n.children().filter(|c| c.is_element())
}

fn child<'a, 'i>(n: Node<'a, 'i>, tag: &str) -> Option<Node<'a, 'i>> {
    elements(n).find(|c| c.tag_name().name() == tag)
}

/// Sets property `tag` of element `e` to `value`: replaces the property
/// element, or adds one before `e`'s closing tag.
fn set_property(text: &str, e: Node, tag: &str, value: &str) -> Splice {
    let new = format!("<{tag}>{value}</{tag}>");
    match child(e, tag) {
        Some(p) => (p.range(), new),
        None => {
            let end = e.range().end;
            let close = text[..end].rfind("</").unwrap_or(end);
            (close..close, new)
        }
    }
}

fn edits(text: &str, model: &Model, v: &Variant) -> Result<Vec<Splice>, VariantError> {
    let Some(mi) = model.muscle_index(&v.muscle) else {
        return Err(VariantError::UnknownMuscle {
            spec: v.spec.clone(),
            muscle: v.muscle.clone(),
            known: model
                .muscles
                .iter()
                .map(|m| m.name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        });
    };
    let invalid = |why: String| VariantError::Invalid {
        spec: v.spec.clone(),
        muscle: v.muscle.clone(),
        why,
    };
    let doc = Document::parse(text).map_err(|e| VariantError::Model {
        spec: v.spec.clone(),
        source: ModelError::Xml(e.to_string()),
    })?;
    // The muscle as the importer reads it: an element with a path in the
    // objects of the Model's own ForceSet.
    let element = doc
        .root_element()
        .children()
        .find(|n| n.tag_name().name() == "Model")
        .and_then(|m| child(m, "ForceSet"))
        .and_then(|f| child(f, "objects"))
        .and_then(|o| {
            elements(o).find(|n| {
                n.attribute("name") == Some(v.muscle.as_str())
                    && child(*n, "GeometryPath").is_some()
            })
        })
        .ok_or_else(|| invalid("not found in the document's ForceSet".into()))?;
    let m = &model.muscles[mi];
    Ok(match v.edit {
        Edit::Weaken(k) => vec![set_property(
            text,
            element,
            "max_isometric_force",
            &num(m.max_isometric_force * k),
        )],
        Edit::Palsy => {
            // OpenSim wants min_control ≥ minimum_activation.
            let floor = num(m.minimum_activation);
            vec![
                set_property(text, element, "min_control", &floor),
                set_property(text, element, "max_control", &floor),
                set_property(text, element, "default_activation", &floor),
            ]
        }
        Edit::Resect(d) => {
            let from_tendon = d.min((m.tendon_slack_length - RESECT_TENDON_KEPT).max(0.0));
            let mut out = vec![];
            if from_tendon > 0.0 {
                out.push(set_property(
                    text,
                    element,
                    "tendon_slack_length",
                    &num(m.tendon_slack_length - from_tendon),
                ));
            }
            let from_fibre = d - from_tendon;
            if from_fibre > 0.0 {
                let mut data = Data::new(model);
                // An elastic tendon's fibre at the default pose is at equilibrium.
                data.equilibrate_muscles(model)
                    .map_err(|e| invalid(e.to_string()))?;
                data.refresh(model);
                let l_f0 = data.muscle(mi).fiber_length;
                if !(l_f0.is_finite() && from_fibre < 0.5 * l_f0) {
                    return Err(invalid(format!(
                        "a {:.1} mm resection takes {:.1} mm of fibre, half or more of its {:.1} mm at the default pose",
                        d * 1e3,
                        from_fibre * 1e3,
                        l_f0 * 1e3
                    )));
                }
                out.push(set_property(
                    text,
                    element,
                    "optimal_fiber_length",
                    &num(m.optimal_fiber_length * (1.0 - from_fibre / l_f0)),
                ));
            }
            out
        }
        Edit::Recess(d) => {
            let location = recessed_insertion(model, mi, d).map_err(invalid)?;
            let insertion = child(element, "GeometryPath")
                .and_then(|g| child(g, "PathPointSet"))
                .and_then(|s| child(s, "objects"))
                .and_then(|o| elements(o).last())
                .ok_or_else(|| invalid("no path points in the document".into()))?;
            vec![set_property(text, insertion, "location", &vec3(location))]
        }
    })
}

/// Pose of a body in ground at the model's default coordinates.
fn default_pose(model: &Model, body: usize) -> Transform {
    match &model.bodies[body].motion {
        BodyMotion::Ground => Transform::IDENTITY,
        BodyMotion::Fixed(t) => *t,
        BodyMotion::Rotating(j) => {
            let joint = &model.joints[*j];
            let q = joint
                .rotation_coords
                .map(|c| model.coordinates[c].default_value);
            joint.body_pose(DVec3::from_array(q))
        }
    }
}

/// Where a path point is on its body at the model's default coordinates.
fn default_location(model: &Model, loc: &PointLocation) -> DVec3 {
    match loc {
        PointLocation::Fixed(p) => *p,
        PointLocation::Moving {
            functions,
            coordinate,
            ..
        } => {
            let q = coordinate.map_or(0.0, |c| {
                let c = &model.coordinates[c];
                c.default_value.clamp(c.range[0], c.range[1])
            });
            DVec3::new(
                functions[0].value(q),
                functions[1].value(q),
                functions[2].value(q),
            )
        }
    }
}

/// The insertion of muscle `mi` recessed by `d` m (see the module's notes),
/// in its body's frame.
fn recessed_insertion(model: &Model, mi: usize, d: f64) -> Result<DVec3, String> {
    let path = &model.muscles[mi].path;
    let n = path.points.len();
    if n < 2 {
        return Err("the path has fewer than two points".into());
    }
    let ins = &path.points[n - 1];
    let PointLocation::Fixed(i_body) = ins.location else {
        return Err(format!(
            "the insertion '{}' is a moving point; only a fixed one can be recessed",
            ins.name
        ));
    };
    if !matches!(model.bodies[ins.body].motion, BodyMotion::Rotating(_)) {
        return Err(format!(
            "the insertion '{}' is not on a rotating globe",
            ins.name
        ));
    }
    let sphere = path
        .wraps
        .iter()
        .map(|w| &model.wrap_spheres[w.sphere])
        .find(|s| s.body == ins.body)
        .ok_or_else(|| {
            format!(
                "the path wraps over no sphere on the insertion's body {}",
                model.bodies[ins.body].name
            )
        })?;
    let prev = &path.points[n - 2];
    // The previous point in the globe's frame at the default pose.
    let globe = default_pose(model, ins.body);
    let prev_ground = default_pose(model, prev.body).apply(default_location(model, &prev.location));
    let p_body = globe.inverse().apply(prev_ground);
    let c = sphere.pose.translation;
    let (i, p) = (i_body - c, p_body - c);
    let axis = i.cross(p);
    if axis.length() <= 1e-12 * i.length() * p.length() {
        return Err("the insertion, the globe's centre and the previous point are in line".into());
    }
    let r_i = i.length();
    let theta = d / r_i;
    // Past the point beneath the previous point the insertion would
    // overtake the muscle's own line of pull.
    let max_arc = i.angle_between(p) * r_i;
    if d >= max_arc {
        return Err(format!(
            "{:.2} mm reaches the point of the globe beneath the path's previous point '{}' ({:.2} mm from the insertion)",
            d * 1e3,
            prev.name,
            max_arc * 1e3
        ));
    }
    let a = axis.normalize();
    let moved = DMat3::from_axis_angle(a, theta) * i;
    // The equator is the globe frame's y–z plane (the sphere may sit off
    // the body origin).
    let (x0, x1) = (i_body.x, c.x + moved.x);
    if x0 >= 0.0 && x1 < 0.0 {
        // x(θ) = c.x + i.x cos θ + (a × i).x sin θ vanishes at this angle.
        let (u, w) = (i.x, a.cross(i).x);
        let r = u.hypot(w);
        let phi = w.atan2(u);
        let to_equator = ((-c.x / r).clamp(-1.0, 1.0)).acos() + phi;
        return Err(format!(
            "{:.2} mm takes the insertion behind the globe's equator ({:.2} mm back along this path)",
            d * 1e3,
            to_equator * r_i * 1e3
        ));
    }
    Ok(c + moved)
}
