//! The Hess (Lancaster) chart of a plant and a policy: with one eye fixating
//! each gaze position, where the other eye points.
//!
//! The test dissociates the eyes: only the fixating eye sees the target,
//! and the other eye goes where Hering's law sends it, the innervation of
//! the fixating eye's yoked muscles. ocular models that innervation through
//! a healthy plant, the brain's model of the eyes:
//!
//! 1. the policy fixates the target with both eyes on the variant plant
//!    for [`SETTLE_S`]; the fixating eye's innervation u_F is kept: the
//!    activations that hold it there, and for a palsied muscle the
//!    excitation commanded, which never arrives;
//! 2. u_F, held on the fixating eye of the healthy plant from the
//!    fixation's state, settles it on a direction g: where that
//!    innervation means to look;
//! 3. the other eye is given the healthy plant's least-effort excitations
//!    (static optimisation) for the point on the screen along g;
//! 4. on the variant plant, u_F on the fixating eye and those on the other
//!    settle from the fixation's state; the other eye's direction against
//!    the direction from it to the fixating eye's point on the screen is
//!    the deviation (a fixating eye that cannot reach the target shows as
//!    its fixation error, reported beside).
//!
//! On a healthy plant every deviation is zero up to the policy's fixation
//! error. Directions are Fick angles in the head frame (azimuth positive to
//! the subject's right, elevation up), in degrees; prism dioptres are
//! 100·tan(angle).

use std::path::Path;
use std::sync::Arc;

use anyhow::{anyhow, Context, Result};
use glam::DVec3;
use ocular_control::{gaze_pose, StaticOptimizer};
use ocular_env::{Env, EyeEnv, FixationConfig, ResetOptions};
use ocular_model::Model;
use ocular_rl::Policy;
use ocular_sim::Data;
use plotters::prelude::*;
use rayon::prelude::*;
use serde::Serialize;

/// How long each stage settles, s.
pub const SETTLE_S: f64 = 1.5;

/// Which eye.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    /// The right eye.
    Right,
    /// The left eye.
    Left,
}

impl Side {
    fn index(self) -> usize {
        match self {
            Side::Right => 0,
            Side::Left => 1,
        }
    }
    fn other(self) -> Side {
        match self {
            Side::Right => Side::Left,
            Side::Left => Side::Right,
        }
    }
    fn name(self) -> &'static str {
        match self {
            Side::Right => "right",
            Side::Left => "left",
        }
    }
}

/// One gaze position of one fixating eye.
#[derive(Debug, Clone, Serialize)]
pub struct HessPoint {
    /// The fixating eye.
    pub fixing: Side,
    /// The field it belongs to, deg (15 or 30; 0 for primary position).
    pub field_deg: f64,
    /// The target's direction from the fixating eye, [azimuth, elevation], deg.
    pub target_deg: [f64; 2],
    /// The fixating eye's direction minus the target's, deg.
    pub fixation_error_deg: [f64; 2],
    /// The other eye's direction minus the direction from it to where the
    /// fixating eye's line of sight meets the screen (the target, where
    /// the fixating eye reaches it), deg.
    pub deviation_deg: [f64; 2],
    /// The same in prism dioptres, 100·tan.
    pub deviation_pd: [f64; 2],
    /// The clinical reading of the other eye's deviation (e.g. "esotropia
    /// 12.3 PD, hypertropia 2.0 PD"), or "orthotropic" under 1 PD.
    pub reading: String,
}

/// A whole chart.
#[derive(Debug, Clone, Serialize)]
pub struct HessChart {
    /// The model's variants.
    pub variants: Vec<String>,
    /// The policy.
    pub policy: String,
    /// The screen's distance from the eyes, m.
    pub distance_m: f64,
    /// Every position, both eyes fixating in turn.
    pub points: Vec<HessPoint>,
}

impl HessChart {
    /// The primary-position point with `fixing` fixating.
    pub fn primary(&self, fixing: Side) -> Option<&HessPoint> {
        self.points
            .iter()
            .find(|p| p.fixing == fixing && p.target_deg == [0.0, 0.0])
    }
}

/// The eight gaze positions of a field, its corners and edge midpoints in
/// ring order (the primary position is [`chart`]'s own); [azimuth,
/// elevation], deg.
pub fn positions(field_deg: f64) -> Vec<[f64; 2]> {
    let f = field_deg;
    vec![
        [-f, f],
        [0.0, f],
        [f, f],
        [f, 0.0],
        [f, -f],
        [0.0, -f],
        [-f, -f],
        [-f, 0.0],
    ]
}

/// What the chart reads off the plant: each eye's centre and gaze markers,
/// and each muscle's eye.
struct Eyes {
    centre: [usize; 2],
    pog: [usize; 2],
    /// Per muscle: 0 right eye, 1 left eye.
    eye_of: Vec<usize>,
}

impl Eyes {
    fn of(model: &Model) -> Result<Self> {
        let marker = |n: &str| {
            model.marker_index(n).ok_or_else(|| {
                anyhow!("the Hess chart needs marker {n} (the paper model's eye markers)")
            })
        };
        let centre = [marker("REye")?, marker("LEye")?];
        let pog = [marker("RPOG")?, marker("LPOG")?];
        let body = [model.markers[centre[0]].body, model.markers[centre[1]].body];
        let eye_of = model
            .muscles
            .iter()
            .map(|m| {
                let b = m.path.points.last().map(|p| p.body);
                body.iter()
                    .position(|&e| Some(e) == b)
                    .ok_or_else(|| anyhow!("muscle {} does not insert on a globe", m.name))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            centre,
            pog,
            eye_of,
        })
    }

    fn centre(&self, model: &Model, d: &Data, eye: usize) -> DVec3 {
        d.marker_position(model, self.centre[eye])
    }

    fn gaze(&self, model: &Model, d: &Data, eye: usize) -> DVec3 {
        (d.marker_position(model, self.pog[eye]) - self.centre(model, d, eye)).normalize()
    }
}

/// Fick azimuth (to the right, +z) and elevation (up, +y) of a direction, deg.
fn fick(d: DVec3) -> [f64; 2] {
    [
        d.z.atan2(d.x).to_degrees(),
        d.y.atan2(d.x.hypot(d.z)).to_degrees(),
    ]
}

/// The direction of Fick angles [azimuth, elevation], deg.
fn direction([az, el]: [f64; 2]) -> DVec3 {
    let (az, el) = (az.to_radians(), el.to_radians());
    DVec3::new(el.cos() * az.cos(), el.sin(), el.cos() * az.sin())
}

/// Holds `u` on `model` for [`SETTLE_S`] from the plant state `start` (of
/// a model with the same degrees of freedom and muscles), so that it
/// settles on the equilibrium nearest the fixation.
fn settle(model: &Model, start: &[f64], u: &[f64]) -> Result<Data> {
    let mut d = Data::new(model);
    d.set_state(start)?;
    d.set_excitations(model, u)?;
    let steps = (SETTLE_S / ocular_sim::CONTROL_STEP).round() as usize;
    for _ in 0..steps {
        ocular_sim::step(model, &mut d)?;
    }
    d.refresh(model);
    Ok(d)
}

/// The clinical reading of a deviation of eye `eye` (0 right, 1 left).
fn reading(eye: usize, pd: [f64; 2]) -> String {
    let mut parts = Vec::new();
    // Nasal is to the left for the right eye, to the right for the left.
    let nasal = if eye == 0 { -pd[0] } else { pd[0] };
    if nasal.abs() >= 1.0 {
        parts.push(format!(
            "{} {:.1} PD",
            if nasal > 0.0 {
                "esotropia"
            } else {
                "exotropia"
            },
            nasal.abs()
        ));
    }
    if pd[1].abs() >= 1.0 {
        parts.push(format!(
            "{} {:.1} PD",
            if pd[1] > 0.0 {
                "hypertropia"
            } else {
                "hypotropia"
            },
            pd[1].abs()
        ));
    }
    if parts.is_empty() {
        "orthotropic".into()
    } else {
        parts.join(", ")
    }
}

/// One position: `fixing` fixates the target at `target_deg` from it, on a
/// screen `distance` m ahead of the eyes.
#[allow(clippy::too_many_arguments)]
fn point(
    healthy: &Arc<Model>,
    variant: &Arc<Model>,
    eyes: &Eyes,
    policy: &Policy,
    fixing: Side,
    field_deg: f64,
    target_deg: [f64; 2],
    distance: f64,
) -> Result<HessPoint> {
    let f = fixing.index();
    let n = fixing.other().index();
    let mut rest = Data::new(variant);
    rest.refresh(variant);
    let c_f = eyes.centre(variant, &rest, f);
    let c_n = eyes.centre(variant, &rest, n);
    let dir = direction(target_deg);
    let target = c_f + dir * (distance / dir.x);

    // 1. The policy fixates with both eyes on the variant plant.
    let config = FixationConfig {
        layout: policy.layout,
        observation: policy.observation,
        max_steps: (SETTLE_S / ocular_sim::CONTROL_STEP).round() as usize,
        ..FixationConfig::default()
    };
    let mut env = EyeEnv::new(variant.clone(), config)?;
    let origin = env.task().target_at_offset([0.0, 0.0]) - DVec3::from(env.config().nominal_target);
    let coords = (target - origin).to_array();
    let (mut obs, _) = env.reset(
        Some(0),
        Some(&ResetOptions {
            target: Some(coords),
            offset: None,
        }),
    )?;
    let mut command = vec![0.0; variant.muscles.len()];
    loop {
        let a = policy.act_env(&env, &obs)?;
        for (c, &v) in command.iter_mut().zip(&a) {
            *c = f64::from(v).clamp(0.0, 1.0);
        }
        let s = env.step(&a)?;
        obs = s.obs;
        if let Some(e) = s.info.plant_error {
            anyhow::bail!("the plant failed fixating {target_deg:?}: {e}");
        }
        if s.terminated || s.truncated {
            break;
        }
    }
    let fixing_gaze = eyes.gaze(variant, env.data(), f);

    // 2. Where that innervation points a healthy fixating eye: the
    // activations holding the fixation, and for a palsied muscle the
    // command that never reaches it.
    let held = env.data().activation_state();
    let u_f: Vec<f64> = (0..command.len())
        .map(|i| {
            if eyes.eye_of[i] != f {
                healthy.muscles[i].default_activation
            } else if variant.muscles[i].palsied() {
                command[i]
            } else {
                // The activation state may sit a rounding below its floor.
                held[i].clamp(0.0, 1.0)
            }
        })
        .collect();
    let fixed = env.data().state().to_vec();
    let meant = eyes.gaze(healthy, &settle(healthy, &fixed, &u_f)?, f);
    let aim = c_f + meant * (distance / meant.x.max(1e-6));

    // 3. The healthy plant's excitations for the other eye on that point
    // (pulled back towards the target as far as the coordinate ranges need).
    let mut pull = 1.0;
    let pose = loop {
        match gaze_pose(healthy, target + pull * (aim - target)) {
            Ok(p) => break p,
            Err(ocular_control::ControlError::Target(_)) if pull > 1e-3 => pull *= 0.9,
            Err(e) => return Err(e.into()),
        }
    };
    let holding = StaticOptimizer::new(healthy).holding_activations(&pose.q)?;
    let both: Vec<f64> = (0..command.len())
        .map(|i| {
            if eyes.eye_of[i] == f {
                u_f[i]
            } else {
                holding[i]
            }
        })
        .collect();

    // 4. Both on the variant plant.
    let d = settle(variant, &fixed, &both)?;
    let other = fick(eyes.gaze(variant, &d, n));
    // Where the fixating eye's line of sight meets the screen.
    let g_f = eyes.gaze(variant, &d, f);
    let regard = c_f + g_f * (distance / g_f.x.max(1e-6));
    let want = fick((regard - c_n).normalize());
    let dev = [other[0] - want[0], other[1] - want[1]];
    let pd = dev.map(|a| 100.0 * a.to_radians().tan());
    let fix = fick(fixing_gaze);
    let goal = fick(dir);
    Ok(HessPoint {
        fixing,
        field_deg,
        target_deg,
        fixation_error_deg: [fix[0] - goal[0], fix[1] - goal[1]],
        deviation_deg: dev,
        deviation_pd: pd,
        reading: reading(n, pd),
    })
}

/// The chart: each eye fixating in turn the primary position and each
/// field's eight positions.
pub fn chart(
    healthy: &Arc<Model>,
    variant: &Arc<Model>,
    policy: &Policy,
    fields_deg: &[f64],
    distance_m: f64,
) -> Result<Vec<HessPoint>> {
    if !(distance_m.is_finite() && distance_m >= 0.3) {
        anyhow::bail!("the screen distance must be at least 0.3 m, got {distance_m}");
    }
    for &f in fields_deg {
        if !(f > 0.0 && f <= 35.0) {
            anyhow::bail!("a Hess field must be in (0, 35]°, got {f}");
        }
    }
    let eyes = Eyes::of(variant)?;
    let mut cases = Vec::new();
    for fixing in [Side::Right, Side::Left] {
        cases.push((fixing, 0.0, [0.0, 0.0]));
        for &field in fields_deg {
            for p in positions(field) {
                cases.push((fixing, field, p));
            }
        }
    }
    cases
        .into_par_iter()
        .map(|(fixing, field, p)| {
            point(
                healthy, variant, &eyes, policy, fixing, field, p, distance_m,
            )
            .with_context(|| {
                format!(
                    "{} eye fixating ({:+.0}°, {:+.0}°)",
                    fixing.name(),
                    p[0],
                    p[1]
                )
            })
        })
        .collect()
}

const GRID: RGBColor = RGBColor(200, 200, 200);
const TARGETS: RGBColor = RGBColor(90, 90, 90);
const EYE: [RGBColor; 2] = [RGBColor(31, 119, 180), RGBColor(214, 39, 40)];

/// Draws the chart: one panel per deviating eye (the left panel the left
/// eye's, with the right eye fixating), as the subject sees the screen.
pub fn draw(path: &Path, chart: &HessChart, fields_deg: &[f64]) -> Result<()> {
    crate::figures::register_fonts();
    let reach = fields_deg.iter().copied().fold(15.0, f64::max) + 12.0;
    let root = BitMapBackend::new(path, (1100, 600)).into_drawing_area();
    let draw_err = |e: &dyn std::fmt::Display| anyhow!("drawing {}: {e}", path.display());
    root.fill(&WHITE).map_err(|e| draw_err(&e))?;
    let title = if chart.variants.is_empty() {
        format!("Hess chart, healthy model, {}", chart.policy)
    } else {
        format!("Hess chart, {}, {}", chart.variants.join(" "), chart.policy)
    };
    let (top, body) = root.split_vertically(50);
    top.titled(&title, ("sans-serif", 24))
        .map_err(|e| draw_err(&e))?;
    let panels = body.split_evenly((1, 2));
    // Left panel: the left eye (right fixating); right panel: the right eye.
    for (area, deviating) in panels.iter().zip([Side::Left, Side::Right]) {
        let fixing = deviating.other();
        let mut c = ChartBuilder::on(area)
            .caption(
                format!(
                    "{} eye ({} eye fixating)",
                    capital(deviating.name()),
                    fixing.name()
                ),
                ("sans-serif", 20),
            )
            .margin(20)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(-reach..reach, -reach..reach)
            .map_err(|e| draw_err(&e))?;
        c.configure_mesh()
            .x_desc("azimuth (deg, subject's right +)")
            .y_desc("elevation (deg)")
            .light_line_style(TRANSPARENT)
            .bold_line_style(GRID.mix(0.6))
            .draw()
            .map_err(|e| draw_err(&e))?;
        let ours: Vec<&HessPoint> = chart.points.iter().filter(|p| p.fixing == fixing).collect();
        let at = |p: &HessPoint| {
            (
                p.target_deg[0] + p.fixation_error_deg[0] + p.deviation_deg[0],
                p.target_deg[1] + p.fixation_error_deg[1] + p.deviation_deg[1],
            )
        };
        for &field in fields_deg {
            let targets = positions(field);
            let mut ring: Vec<(f64, f64)> = targets.iter().map(|t| (t[0], t[1])).collect();
            ring.push(ring[0]);
            c.draw_series(LineSeries::new(ring, TARGETS.mix(0.5)))
                .map_err(|e| draw_err(&e))?;
            c.draw_series(targets.iter().map(|t| {
                Rectangle::new(
                    [(t[0] - 0.8, t[1] - 0.8), (t[0] + 0.8, t[1] + 0.8)],
                    TARGETS.stroke_width(1),
                )
            }))
            .map_err(|e| draw_err(&e))?;
            let mut got: Vec<(f64, f64)> = targets
                .iter()
                .filter_map(|t| {
                    ours.iter()
                        .find(|p| p.field_deg == field && p.target_deg == *t)
                })
                .map(|p| at(p))
                .collect();
            if let Some(&first) = got.first() {
                got.push(first);
            }
            let color = EYE[deviating.index()];
            c.draw_series(LineSeries::new(got.clone(), color.stroke_width(2)))
                .map_err(|e| draw_err(&e))?;
            c.draw_series(got.iter().map(|&p| Circle::new(p, 4, color.filled())))
                .map_err(|e| draw_err(&e))?;
        }
        if let Some(p) = ours.iter().find(|p| p.target_deg == [0.0, 0.0]) {
            let color = EYE[deviating.index()];
            c.draw_series(std::iter::once(Circle::new(at(p), 5, color.filled())))
                .map_err(|e| draw_err(&e))?;
            c.draw_series(std::iter::once(Text::new(
                format!("primary: {}", p.reading),
                (-reach + 1.0, -reach + 4.0),
                ("sans-serif", 16),
            )))
            .map_err(|e| draw_err(&e))?;
        }
    }
    root.present().map_err(|e| draw_err(&e))?;
    Ok(())
}

fn capital(s: &str) -> String {
    let mut c = s.chars();
    c.next()
        .map(|f| f.to_uppercase().collect::<String>() + c.as_str())
        .unwrap_or_default()
}

/// Runs the protocol and writes hess.json and hess.png into `out`.
#[allow(clippy::too_many_arguments)]
pub fn run(
    healthy: &Arc<Model>,
    variant: &Arc<Model>,
    policy: &Policy,
    policy_name: &str,
    variants: &[String],
    fields_deg: &[f64],
    distance_m: f64,
    out: &Path,
) -> Result<HessChart> {
    let points = chart(healthy, variant, policy, fields_deg, distance_m)?;
    let chart = HessChart {
        variants: variants.to_vec(),
        policy: policy_name.to_owned(),
        distance_m,
        points,
    };
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let json = serde_json::to_string_pretty(&chart)?;
    let tmp = out.join("hess.json.part");
    std::fs::write(&tmp, json).with_context(|| format!("writing {}", tmp.display()))?;
    draw(&out.join("hess.png"), &chart, fields_deg)?;
    std::fs::rename(&tmp, out.join("hess.json"))?;
    Ok(chart)
}
