//! The paper's task: fixate a target 1 m ahead with both eyes.

use glam::DVec3;
use ocular_model::{BodyMotion, Model};
use ocular_render::FrameState;
use ocular_sim::actions::eye_angles;
use ocular_sim::{Data, Integrator, Paths};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::{EnvConfig, PlantFailure, ENV_INTEGRATOR};
use crate::motion::{Motion, MotionConfig, Schedule};
use crate::task::{Info, ResetOptions, RewardTerms, Task};
use crate::{BoxSpace, EnvError};

/// Order of the paper's observation elements (`"paper"`, `"jeyerl"`): 27 on
/// the paper's model; on another, the same blocks with each eye's muscles
/// (the UPAT model: 21, its six muscles all on the right eye).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObsLayout {
    /// The paper's order: target (3), right PoG (3), left PoG (3), right-eye
    /// coordinates (3), left-eye coordinates (3), right activations (6: LR MR
    /// SR IR SO IO), left activations (6).
    #[default]
    Paper,
    /// What the paper's code (jEyeRL) fed its agent: as `Paper`, but the left
    /// activations come before the right ones.
    JEyeRL,
}

/// Which observation (`"paper"`, `"egocentric"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObservationKind {
    /// The paper's elements in ground coordinates, ordered by [`ObsLayout`].
    #[default]
    Paper,
    /// 16 elements per eye on the paper's model (right, then left), each in the eye's own
    /// frame: the target's direction from the line of sight as horizontal
    /// and vertical angles (rad, positive towards the eye's +z and +y), the
    /// same two angles compressed as sign(e)·ln(1 + |e|/0.1°) (so that
    /// errors below a degree stay visible beside ones of tens of degrees),
    /// the eye's three coordinates (rad) and their speeds (rad/s), and the
    /// activations of its muscles (the paper's six: LR MR SR IR SO IO; none
    /// for an eye that follows the other by constraint). Markov, unlike the paper's (which
    /// lacks the speeds), and independent of where the head is.
    Egocentric,
}

/// Which reward formula (`"paper"`, `"jeyerl"`, `"precision"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RewardKind {
    /// The paper's equation: −w₁‖d_RO‖² − w₂‖d_LO‖² − w₃‖d_LR‖ − w₄·lr_y² −
    /// w₅·crossed, crossed = 1 when the right PoG lies left of (z below) the left PoG.
    #[default]
    Paper,
    /// The paper's code: the PoG–PoG term squared (−w₃‖d_LR‖²) and the
    /// "crossing" term 1 when the left PoG lies left of the right PoG
    /// (LPOG.z < RPOG.z), which penalises divergence rather than crossing.
    JEyeRL,
    /// Angular, for precise fixation ([`PrecisionReward`]): each eye's
    /// deviation δ in degrees through ln(1 + δ/s) + λ·δ, whose slope stays
    /// large below a degree, a hinge on the vergence error and an optional
    /// effort term.
    Precision,
}

setting_names!(ObsLayout, "layout", ObsLayout::Paper => "paper", ObsLayout::JEyeRL => "jeyerl");
setting_names!(
    RewardKind,
    "reward",
    RewardKind::Paper => "paper",
    RewardKind::JEyeRL => "jeyerl",
    RewardKind::Precision => "precision",
);
setting_names!(
    ObservationKind,
    "observation",
    ObservationKind::Paper => "paper",
    ObservationKind::Egocentric => "egocentric",
);

/// The precision reward's parameters:
/// r = −w·½ Σₑ [ln(1 + δₑ/s) + λ·δₑ] − w_v·max(0, |Δv| − m) − w_u·mean(u²),
/// δₑ each eye's deviation (degrees), Δv the vergence error (degrees:
/// the eyes' vergence minus the target's), u the excitations.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PrecisionReward {
    /// w: weight of the deviation terms. Default 1.
    pub deviation: f64,
    /// s: the deviation, degrees, below which the log term's slope levels
    /// off at 1/s per degree. Default 0.1 (human fixation precision).
    pub scale_deg: f64,
    /// λ: slope of the linear deviation term, per degree (it ranks large
    /// errors, where the log term flattens). Default 0.1.
    pub linear: f64,
    /// w_v: weight of the vergence hinge, per degree. Default 0.1.
    pub vergence: f64,
    /// m: vergence error allowed before the hinge acts, degrees. Default 1.
    pub vergence_margin_deg: f64,
    /// w_u: weight of the mean squared excitation. Default 0.
    pub effort: f64,
}

impl Default for PrecisionReward {
    fn default() -> Self {
        Self {
            deviation: 1.0,
            scale_deg: 0.1,
            linear: 0.1,
            vergence: 0.1,
            vergence_margin_deg: 1.0,
            effort: 0.0,
        }
    }
}

impl PrecisionReward {
    fn check(&self) -> Result<(), EnvError> {
        let fields = [
            ("precision.deviation", self.deviation),
            ("precision.linear", self.linear),
            ("precision.vergence", self.vergence),
            ("precision.vergence_margin_deg", self.vergence_margin_deg),
            ("precision.effort", self.effort),
        ];
        for (field, v) in fields {
            if !(v.is_finite() && v >= 0.0) {
                return Err(EnvError::InvalidConfig {
                    field,
                    why: format!("must be finite and non-negative, not {v}"),
                });
            }
        }
        if !(self.scale_deg.is_finite() && self.scale_deg > 0.0) {
            return Err(EnvError::InvalidConfig {
                field: "precision.scale_deg",
                why: format!("must be positive, not {}", self.scale_deg),
            });
        }
        Ok(())
    }
}

/// Reward weights (w₁ … w₅ of the paper: 16, 16, 32, 64, 64).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardWeights {
    /// Right PoG to target, per m².
    pub right_target: f64,
    /// Left PoG to target, per m².
    pub left_target: f64,
    /// PoG to PoG, per m (paper) or m² (jEyeRL).
    pub pog_pog: f64,
    /// Vertical PoG difference, per m².
    pub vertical: f64,
    /// Crossing (or, for jEyeRL, divergence) indicator.
    pub crossed: f64,
}

impl Default for RewardWeights {
    fn default() -> Self {
        Self {
            right_target: 16.0,
            left_target: 16.0,
            pog_pog: 32.0,
            vertical: 64.0,
            crossed: 64.0,
        }
    }
}

/// Every setting of the fixation task, with the paper's values as defaults.
/// Its serde form (missing keys take the defaults, unknown ones are errors)
/// is what Python's keyword arguments and `spec()` use.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FixationConfig {
    /// Control step, s. Default 0.01.
    pub control_step: f64,
    /// Steps per episode (then `truncated`). Default 100.
    pub max_steps: usize,
    /// Target coordinates before the random offset (ball_tx, ball_ty, ball_tz), m. Default (1, 0, 0).
    pub nominal_target: [f64; 3],
    /// Half-width of the vertical offset dy ~ U[−h, h], m. Default 0.16.
    pub dy_range: f64,
    /// Half-width of the horizontal offset dz ~ U[−h, h], m. Default 0.32.
    pub dz_range: f64,
    /// Observation order of the paper's observation. Default [`ObsLayout::Paper`].
    pub layout: ObsLayout,
    /// Which observation. Default [`ObservationKind::Paper`].
    pub observation: ObservationKind,
    /// Reward formula. Default [`RewardKind::Paper`].
    pub reward: RewardKind,
    /// Weights of the paper's and jEyeRL's rewards.
    pub weights: RewardWeights,
    /// Parameters of the precision reward.
    pub precision: PrecisionReward,
    /// Actions in [−1, 1] mapped to excitations (a + 1)/2 when true. Default false.
    pub normalized_actions: bool,
    /// Plant integrator. Default `rk4:4`: with tabulated paths, the fastest
    /// setting that holds the limits against OpenSim on the committed suite
    /// and the generated family (docs/validation.md).
    pub integrator: Integrator,
    /// How the plant computes muscle paths: exact geometry, or a shared
    /// [`ocular_sim::PathTable`], built once per process and model (0.8–3 s
    /// on a 2-vCPU VM). Default the table ([`Paths::TABLE`]).
    pub paths: Paths,
    /// What a step does when the plant fails (the integrator gives up: the
    /// model's own dynamics can run away in a tumbling globe). Default
    /// [`PlantFailure::Truncate`].
    pub plant_failure: PlantFailure,
    /// Signal-dependent motor noise, the SD of the excitation as a fraction
    /// of the excitation ([`EnvConfig::motor_noise`]). Default 0.
    pub motor_noise: f64,
    /// How the target moves during the episode: the paper's fixed target,
    /// or the saccade, pursuit and vergence tasks' schedules
    /// ([`crate::motion`]). Default [`Motion::Fixed`].
    pub motion: Motion,
    /// The ranges the moving targets' schedules are drawn from.
    pub movement: MotionConfig,
}

impl Default for FixationConfig {
    fn default() -> Self {
        Self {
            control_step: 0.01,
            max_steps: 100,
            nominal_target: [1.0, 0.0, 0.0],
            dy_range: 0.16,
            dz_range: 0.32,
            layout: ObsLayout::Paper,
            observation: ObservationKind::Paper,
            reward: RewardKind::Paper,
            weights: RewardWeights::default(),
            precision: PrecisionReward::default(),
            normalized_actions: false,
            integrator: ENV_INTEGRATOR,
            paths: Paths::TABLE,
            plant_failure: PlantFailure::default(),
            motor_noise: 0.0,
            motion: Motion::Fixed,
            movement: MotionConfig::default(),
        }
    }
}

impl FixationConfig {
    /// The defaults of the task with `motion`: the paper's for a fixed
    /// target; for a moving one, 2 s episodes (3 s for pursuit, so that a
    /// slow sinusoid shows its shape), the egocentric observation (it holds
    /// the eyes' speeds) and the precision reward.
    pub fn moving(motion: Motion) -> Self {
        let base = Self::default();
        match motion {
            Motion::Fixed => base,
            _ => Self {
                motion,
                max_steps: if motion == Motion::Pursuit { 300 } else { 200 },
                observation: ObservationKind::Egocentric,
                reward: RewardKind::Precision,
                ..base
            },
        }
    }

    /// The settings of the environment itself.
    pub fn env(&self) -> EnvConfig {
        EnvConfig {
            control_step: self.control_step,
            max_steps: self.max_steps,
            normalized_actions: self.normalized_actions,
            integrator: self.integrator,
            paths: self.paths,
            plant_failure: self.plant_failure,
            motor_noise: self.motor_noise,
        }
    }
}

/// The fixation task's view of a model: where everything it reads is.
#[derive(Debug, Clone)]
pub struct Fixation {
    pog: [usize; 2],
    centre: [Centre; 2],
    coords: [[usize; 3]; 2],
    /// Per eye, the muscles that act on it, in model order (the paper's: LR
    /// MR SR IR SO IO; none for an eye that follows the other by
    /// constraint).
    muscles: [Vec<usize>; 2],
    /// Ground position of the target for coordinates (0, 0, 0), and the
    /// coordinate ranges (from the model's `ball` body, or the head frame).
    target_origin: DVec3,
    target_range: [[f64; 2]; 3],
    /// Per eye: its globe body and, in that body's frame, the line of sight
    /// (forward), up and right unit vectors at rest (egocentric observation).
    eye_frame: [(usize, [DVec3; 3]); 2],
    /// The point midway between the eye centres at rest, in target
    /// coordinates, m: where the moving targets' angles are taken.
    cyclopean: [f64; 3],
    config: FixationConfig,
    /// The episode's target coordinates (ball_tx, ball_ty, ball_tz), m,
    /// over time.
    schedule: Schedule,
}

const COORD_BOUND: f32 = 2.0 * std::f32::consts::PI;
/// Bound of the egocentric coordinate speeds, rad/s (about 5 700°/s, ten
/// times a large saccade's peak).
const SPEED_BOUND: f32 = 100.0;
/// Scale of the egocentric observation's compressed gaze error, rad (0.1°).
const LOG_ERROR_SCALE: f64 = 0.1 * std::f64::consts::PI / 180.0;

/// sign(e)·ln(1 + |e|/s).
fn signed_log(e: f64, s: f64) -> f64 {
    e.signum() * (e.abs() / s).ln_1p()
}
const EYE_SIDE: [&str; 2] = ["r", "l"];
const MUSCLES: [&str; 6] = ["LR", "MR", "SR", "IR", "SO", "IO"];

/// Where an eye's centre is read: its centre marker (the paper's model), or
/// its joint's pivot, fixed in ground.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Centre {
    Marker(usize),
    Pivot(DVec3),
}

/// What the task reads of each eye (right, then left).
struct Eyes {
    pog: [usize; 2],
    centre: [Centre; 2],
    coords: [[usize; 3]; 2],
    muscles: [Vec<usize>; 2],
}

impl Eyes {
    /// The eyes' lines of sight ([`Model::lines_of_sight`]); the paper's
    /// coordinate and muscle names when the model has them (r…/l…, rLR …
    /// lIO); else each eye's joint coordinates and the muscles whose path
    /// touches its globe, in model order.
    fn find(model: &Model) -> Result<Self, EnvError> {
        let los = model
            .lines_of_sight()
            .map_err(|e| EnvError::Model(e.to_string()))?;
        let centre = los.map(|l| match l.centre_marker {
            Some(m) => Centre::Marker(m),
            None => Centre::Pivot(model.joints[l.joint].center()),
        });
        let pog = los.map(|l| l.pog);
        let paper = EYE_SIDE.iter().all(|side| {
            model
                .coordinate_index(&format!("{side}ab_ad_duction"))
                .is_some()
        });
        if paper {
            let coord = |n: String| {
                model
                    .coordinate_index(&n)
                    .ok_or_else(|| EnvError::Model(format!("coordinate {n}")))
            };
            let mut coords = [[0; 3]; 2];
            let mut muscles = [Vec::new(), Vec::new()];
            for (e, side) in EYE_SIDE.iter().enumerate() {
                for (k, c) in ["in_ex_cyclotorsion", "ab_ad_duction", "infra_supra_duction"]
                    .iter()
                    .enumerate()
                {
                    coords[e][k] = coord(format!("{side}{c}"))?;
                }
                for m in MUSCLES {
                    let name = format!("{side}{m}");
                    muscles[e].push(
                        model
                            .muscle_index(&name)
                            .ok_or_else(|| EnvError::Model(format!("muscle {name}")))?,
                    );
                }
            }
            return Ok(Self {
                pog,
                centre,
                coords,
                muscles,
            });
        }
        let of_eye = |l: &ocular_model::LineOfSight| {
            let joint = &model.joints[l.joint];
            let muscles: Vec<usize> = (0..model.muscles.len())
                .filter(|&m| {
                    model.muscles[m]
                        .path
                        .points
                        .iter()
                        .any(|p| p.body == joint.body)
                })
                .collect();
            (joint.rotation_coords, muscles)
        };
        let (r, l) = (of_eye(&los[0]), of_eye(&los[1]));
        Ok(Self {
            pog,
            centre,
            coords: [r.0, l.0],
            muscles: [r.1, l.1],
        })
    }
}

impl Fixation {
    /// The task on `model` with `config`: locates its markers, coordinates
    /// and muscles, and checks that the targets stay in the ball
    /// coordinates' range.
    pub fn new(model: &Model, config: &FixationConfig) -> Result<Self, EnvError> {
        if !(config.dy_range >= 0.0 && config.dz_range >= 0.0) {
            return Err(EnvError::InvalidConfig {
                field: "dy_range/dz_range",
                why: "must be non-negative".to_owned(),
            });
        }
        config.precision.check()?;
        config.movement.check()?;
        let coord = |n: String| {
            model
                .coordinate_index(&n)
                .ok_or_else(|| EnvError::Model(format!("coordinate {n}")))
        };
        let Eyes {
            pog,
            centre,
            coords,
            muscles,
        } = Eyes::find(model)?;
        let centre_at = |d: &Data, c: Centre| match c {
            Centre::Marker(m) => d.marker_position(model, m),
            Centre::Pivot(p) => p,
        };
        // The target: the `ball` body moved by its (locked) translation
        // coordinates along ground axes, as in the paper's code; without a
        // ball, a point in the head frame centred between the eyes.
        let (target_origin, target_range) = match model.body_index("ball") {
            Some(b) => {
                let BodyMotion::Fixed(x) = &model.bodies[b].motion else {
                    return Err(EnvError::Model("a fixed `ball` body".into()));
                };
                let mut range = [[0.0; 2]; 3];
                let mut at_default = DVec3::ZERO;
                for (k, n) in ["ball_tx", "ball_ty", "ball_tz"].iter().enumerate() {
                    let c = &model.coordinates[coord(n.to_string())?];
                    range[k] = c.range;
                    at_default[k] = c.default_value;
                }
                (x.translation - at_default, range)
            }
            None => {
                let mut d = Data::new(model);
                d.refresh(model);
                let mid = 0.5 * (centre_at(&d, centre[0]) + centre_at(&d, centre[1]));
                (mid, [[0.25, 10.0], [-2.0, 2.0], [-2.0, 2.0]])
            }
        };
        let eye_frame = {
            let mut d = Data::new(model);
            d.refresh(model);
            let frame = |e: usize| -> Result<(usize, [DVec3; 3]), EnvError> {
                let body = model.markers[pog[e]].body;
                let rt = d.body_pose(body).0.transpose();
                let forward = (rt * (d.marker_position(model, pog[e]) - centre_at(&d, centre[e])))
                    .normalize_or_zero();
                let up_ref = rt * DVec3::Y;
                let up = (up_ref - up_ref.dot(forward) * forward).normalize_or_zero();
                if forward == DVec3::ZERO || up == DVec3::ZERO {
                    return Err(EnvError::Model(format!(
                        "a line of sight (marker {} away from the eye's centre, not vertical)",
                        model.markers[pog[e]].name
                    )));
                }
                Ok((body, [forward, up, forward.cross(up)]))
            };
            [frame(0)?, frame(1)?]
        };
        for k in 0..3 {
            let half = [0.0, config.dy_range, config.dz_range][k];
            let (lo, hi) = (
                config.nominal_target[k] - half,
                config.nominal_target[k] + half,
            );
            if !(lo >= target_range[k][0] && hi <= target_range[k][1]) {
                return Err(EnvError::InvalidConfig {
                    field: "nominal_target",
                    why: "target range leaves the ball coordinates' range".to_owned(),
                });
            }
        }
        let cyclopean = {
            let mut d = Data::new(model);
            d.refresh(model);
            let mid = 0.5 * (centre_at(&d, centre[0]) + centre_at(&d, centre[1]));
            (mid - target_origin).to_array()
        };
        Ok(Self {
            pog,
            centre,
            coords,
            muscles,
            target_origin,
            target_range,
            eye_frame,
            cyclopean,
            config: config.clone(),
            schedule: Schedule::Fixed(config.nominal_target),
        })
    }

    /// The task's settings.
    pub fn config(&self) -> &FixationConfig {
        &self.config
    }

    /// The target's ground position, m, when offset by (dy, dz) m from the
    /// nominal target, as `reset` with that offset places it.
    pub fn target_at_offset(&self, [dy, dz]: [f64; 2]) -> DVec3 {
        let c = self.config.nominal_target;
        self.target_origin + DVec3::new(c[0], c[1] + dy, c[2] + dz)
    }

    /// The episode's target at episode time `time` (s; the plant's
    /// `Data::time`), ground position, m.
    pub fn target_at(&self, time: f64) -> DVec3 {
        self.target_origin + DVec3::from(self.schedule.at(time))
    }

    /// The target's velocity at episode time `time` (s), ground, m/s: zero
    /// for a fixed target and between jumps.
    pub fn target_velocity_at(&self, time: f64) -> DVec3 {
        DVec3::from(self.schedule.velocity(time))
    }

    /// Ground positions of the PoG markers and eye-centre markers, (right,
    /// left) each.
    fn eye_markers(&self, model: &Model, data: &Data) -> ([DVec3; 2], [DVec3; 2]) {
        let at = |m: usize| data.marker_position(model, m);
        (
            [at(self.pog[0]), at(self.pog[1])],
            [
                self.centre_at(model, data, 0),
                self.centre_at(model, data, 1),
            ],
        )
    }

    /// Ground position of eye `e`'s centre, m.
    fn centre_at(&self, model: &Model, data: &Data, e: usize) -> DVec3 {
        match self.centre[e] {
            Centre::Marker(m) => data.marker_position(model, m),
            Centre::Pivot(p) => p,
        }
    }

    /// The target's direction from eye `e`'s line of sight, in the eye's
    /// frame: (horizontal, vertical) angles, rad.
    fn gaze_error(&self, model: &Model, data: &Data, e: usize) -> (f64, f64) {
        let (body, [forward, up, right]) = self.eye_frame[e];
        let centre = self.centre_at(model, data, e);
        let t = data.body_pose(body).0.transpose() * (self.target_at(data.time) - centre);
        let (f, u, r) = (t.dot(forward), t.dot(up), t.dot(right));
        (r.atan2(f), u.atan2(f.hypot(r)))
    }

    /// The target's vergence, degrees: the angle between the directions
    /// from the eyes' centres to it, positive when in front.
    fn target_vergence_deg(&self, target: DVec3, centre: [DVec3; 2]) -> f64 {
        let azimuth = |g: DVec3| g.z.atan2(g.x);
        (azimuth(target - centre[1]) - azimuth(target - centre[0])).to_degrees()
    }

    fn egocentric_space(&self, model: &Model) -> BoxSpace {
        let pi = std::f32::consts::PI;
        let log_bound = signed_log(std::f64::consts::PI, LOG_ERROR_SCALE) as f32;
        let (mut low, mut high, mut names) = (Vec::new(), Vec::new(), Vec::new());
        let mut push = |name: String, bound: [f32; 2]| {
            names.push(name);
            low.push(bound[0]);
            high.push(bound[1]);
        };
        for (e, side) in EYE_SIDE.iter().enumerate() {
            for (what, bound) in [("gaze_error", pi), ("gaze_error_log", log_bound)] {
                for axis in ["horizontal", "vertical"] {
                    push(format!("{side}.{what}.{axis}"), [-bound, bound]);
                }
            }
            for &ci in &self.coords[e] {
                push(
                    model.coordinates[ci].name.clone(),
                    [-COORD_BOUND, COORD_BOUND],
                );
            }
            for &ci in &self.coords[e] {
                let name = format!("{}.speed", model.coordinates[ci].name);
                push(name, [-SPEED_BOUND, SPEED_BOUND]);
            }
            for &mi in &self.muscles[e] {
                push(format!("{}.activation", model.muscles[mi].name), [0.0, 1.0]);
            }
        }
        BoxSpace { low, high, names }
    }

    /// Appends the egocentric observation; returns the clipped count.
    fn observe_egocentric(&self, model: &Model, data: &Data, obs: &mut Vec<f32>) -> usize {
        let mut clipped = 0;
        let mut push = |v: f64, bound: f32| {
            let v = v as f32;
            let c = v.clamp(-bound, bound);
            clipped += (c != v) as usize;
            obs.push(c);
        };
        for e in 0..2 {
            let (h, v) = self.gaze_error(model, data, e);
            push(h, f32::MAX);
            push(v, f32::MAX);
            push(signed_log(h, LOG_ERROR_SCALE), f32::MAX);
            push(signed_log(v, LOG_ERROR_SCALE), f32::MAX);
            for &ci in &self.coords[e] {
                push(data.coordinate_value(model, ci), COORD_BOUND);
            }
            for &ci in &self.coords[e] {
                push(data.coordinate_speed(model, ci), SPEED_BOUND);
            }
            for &mi in &self.muscles[e] {
                push(data.muscle(mi).activation, f32::MAX);
            }
        }
        clipped
    }

    /// Appends the paper's observation; returns the clipped count.
    fn observe_paper(&self, model: &Model, data: &Data, obs: &mut Vec<f32>) -> usize {
        let (pog, _) = self.eye_markers(model, data);
        obs.extend(self.target_at(data.time).to_array().map(|v| v as f32));
        for p in pog {
            obs.extend(p.to_array().map(|v| v as f32));
        }
        let mut obs_clipped = 0;
        for e in 0..2 {
            for &ci in &self.coords[e] {
                let v = data.coordinate_value(model, ci) as f32;
                let c = v.clamp(-COORD_BOUND, COORD_BOUND);
                obs_clipped += (c != v) as usize;
                obs.push(c);
            }
        }
        let order = match self.config.layout {
            ObsLayout::Paper => [0, 1],
            ObsLayout::JEyeRL => [1, 0],
        };
        for e in order {
            for &mi in &self.muscles[e] {
                obs.push(data.muscle(mi).activation as f32);
            }
        }
        obs_clipped
    }

    fn space(&self, model: &Model) -> BoxSpace {
        if self.config.observation == ObservationKind::Egocentric {
            return self.egocentric_space(model);
        }
        let layout = self.config.layout;
        let mut low = Vec::with_capacity(27);
        let mut high = Vec::with_capacity(27);
        let mut names = Vec::with_capacity(27);
        for (k, axis) in ["x", "y", "z"].iter().enumerate() {
            low.push((self.target_origin[k] + self.target_range[k][0]) as f32);
            high.push((self.target_origin[k] + self.target_range[k][1]) as f32);
            names.push(format!("target.{axis}"));
        }
        let d = {
            let mut d = Data::new(model);
            d.refresh(model);
            d
        };
        for e in 0..2 {
            let c = self.centre_at(model, &d, e);
            let m = &model.markers[self.pog[e]];
            let reach = match self.centre[e] {
                Centre::Marker(_) => m.location.length(),
                Centre::Pivot(_) => {
                    let joint = model.joints.iter().find(|j| j.body == m.body);
                    (m.location - joint.map_or(DVec3::ZERO, |j| j.body_to_m.translation)).length()
                }
            } + 1e-6;
            for (k, axis) in ["x", "y", "z"].iter().enumerate() {
                low.push((c[k] - reach) as f32);
                high.push((c[k] + reach) as f32);
                names.push(format!("{}.{axis}", m.name));
            }
        }
        for e in 0..2 {
            for &ci in &self.coords[e] {
                low.push(-COORD_BOUND);
                high.push(COORD_BOUND);
                names.push(model.coordinates[ci].name.clone());
            }
        }
        let order = match layout {
            ObsLayout::Paper => [0, 1],
            ObsLayout::JEyeRL => [1, 0],
        };
        for e in order {
            for &mi in &self.muscles[e] {
                low.push(0.0);
                high.push(1.0);
                names.push(format!("{}.activation", model.muscles[mi].name));
            }
        }
        BoxSpace { low, high, names }
    }
}

impl Task for Fixation {
    fn observation_space(&self, model: &Model) -> BoxSpace {
        self.space(model)
    }

    fn reset(&mut self, rng: &mut ChaCha8Rng, options: &ResetOptions) -> Result<(), EnvError> {
        let c = &self.config;
        let target = match (options.target, options.offset) {
            (Some(t), _) => t,
            (None, Some([dy, dz])) => [
                c.nominal_target[0],
                c.nominal_target[1] + dy,
                c.nominal_target[2] + dz,
            ],
            (None, None) => {
                let dy = if c.dy_range > 0.0 {
                    rng.random_range(-c.dy_range..=c.dy_range)
                } else {
                    0.0
                };
                let dz = if c.dz_range > 0.0 {
                    rng.random_range(-c.dz_range..=c.dz_range)
                } else {
                    0.0
                };
                [
                    c.nominal_target[0],
                    c.nominal_target[1] + dy,
                    c.nominal_target[2] + dz,
                ]
            }
        };
        let start = match (c.motion, options.target, options.offset) {
            // A pursuit's line is centred straight ahead unless asked.
            (Motion::Pursuit, None, None) => c.nominal_target,
            _ => target,
        };
        let schedule = Schedule::draw(
            c.motion,
            &c.movement,
            rng,
            start,
            self.cyclopean,
            self.target_range[0][0],
            c.max_steps as f64 * c.control_step,
            c.control_step,
        );
        for coords in schedule.extremes(c.max_steps as f64 * c.control_step) {
            for (k, v) in coords.iter().enumerate() {
                let [lo, hi] = self.target_range[k];
                if !(v.is_finite() && *v >= lo && *v <= hi) {
                    return Err(EnvError::InvalidConfig {
                        field: "reset target",
                        why: format!("coordinate {k} = {v} outside [{lo}, {hi}]"),
                    });
                }
            }
        }
        self.schedule = schedule;
        Ok(())
    }

    fn observe(&self, model: &Model, data: &Data, obs: &mut Vec<f32>, info: &mut Info) -> usize {
        let target = self.target_at(data.time);
        let (pog, centre) = self.eye_markers(model, data);
        let obs_clipped = match self.config.observation {
            ObservationKind::Paper => self.observe_paper(model, data, obs),
            ObservationKind::Egocentric => self.observe_egocentric(model, data, obs),
        };
        for e in 0..2 {
            info.distance_m[e] = (pog[e] - target).length();
            info.deviation_deg[e] = (pog[e] - centre[e])
                .angle_between(target - centre[e])
                .to_degrees();
        }
        let azimuth = |g: DVec3| g.z.atan2(g.x);
        info.vergence_deg =
            (azimuth(pog[1] - centre[1]) - azimuth(pog[0] - centre[0])).to_degrees();
        if let Some((r, l)) = eye_angles(model, data) {
            info.torsion_deg = [r.intorsion_deg, l.intorsion_deg];
        }
        info.target = target.to_array();
        obs_clipped
    }

    fn reward(&self, model: &Model, data: &Data) -> RewardTerms {
        let target = self.target_at(data.time);
        let (pog, centre) = self.eye_markers(model, data);
        let [r, l] = pog;
        let w = &self.config.weights;
        let mut terms = RewardTerms {
            right_target: (r - target).length_squared(),
            left_target: (l - target).length_squared(),
            vertical: (r.y - l.y).powi(2),
            ..Default::default()
        };
        for e in 0..2 {
            terms.deviation_deg[e] = (pog[e] - centre[e])
                .angle_between(target - centre[e])
                .to_degrees();
        }
        let u = data.excitations();
        terms.effort = u.iter().map(|x| x * x).sum::<f64>() / u.len().max(1) as f64;
        match self.config.reward {
            RewardKind::Paper => {
                terms.pog_pog = (r - l).length();
                terms.crossed = (r.z < l.z) as u8 as f64;
            }
            RewardKind::JEyeRL => {
                terms.pog_pog = (r - l).length_squared();
                terms.crossed = (l.z < r.z) as u8 as f64;
            }
            RewardKind::Precision => {
                terms.pog_pog = (r - l).length();
                terms.crossed = (r.z < l.z) as u8 as f64;
                let azimuth = |g: DVec3| g.z.atan2(g.x);
                let vergence = (azimuth(l - centre[1]) - azimuth(r - centre[0])).to_degrees();
                terms.vergence_error_deg = vergence - self.target_vergence_deg(target, centre);
                let p = &self.config.precision;
                let eye = |d: f64| (d / p.scale_deg).ln_1p() + p.linear * d;
                terms.total = -(p.deviation
                    * 0.5
                    * (eye(terms.deviation_deg[0]) + eye(terms.deviation_deg[1]))
                    + p.vergence
                        * (terms.vergence_error_deg.abs() - p.vergence_margin_deg).max(0.0)
                    + p.effort * terms.effort);
                return terms;
            }
        }
        terms.total = -(w.right_target * terms.right_target
            + w.left_target * terms.left_target
            + w.pog_pog * terms.pog_pog
            + w.vertical * terms.vertical
            + w.crossed * terms.crossed);
        terms
    }

    fn frame_state(&self, model: &Model, data: &Data) -> FrameState {
        let body = |e: usize| model.markers[self.pog[e]].body;
        let target = self.target_at(data.time);
        let (pog, centre) = self.eye_markers(model, data);
        let deviation = |e: usize| {
            (pog[e] - centre[e])
                .angle_between(target - centre[e])
                .to_degrees()
        };
        FrameState {
            time: data.time,
            eye_rotation: [data.body_pose(body(0)).0, data.body_pose(body(1)).0],
            eye_centre: centre,
            pog,
            target,
            activations: model
                .muscles
                .iter()
                .enumerate()
                .map(|(i, m)| (m.name.clone(), data.muscle(i).activation))
                .collect(),
            deviation_deg: [deviation(0), deviation(1)],
        }
    }

    fn export(&self) -> Vec<f64> {
        self.schedule.export()
    }

    fn import(&mut self, state: &[f64]) -> Result<(), EnvError> {
        self.schedule = Schedule::import(state)?;
        Ok(())
    }

    fn target_at_time(&self, time: f64) -> Option<[f64; 3]> {
        Some(self.target_at(time).to_array())
    }
}
