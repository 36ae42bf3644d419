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
use crate::task::{Info, ResetOptions, RewardTerms, Task};
use crate::{BoxSpace, EnvError};

/// Order of the 27 observation elements (`"paper"`, `"jeyerl"`).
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

/// Which reward formula (`"paper"`, `"jeyerl"`).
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
}

setting_names!(ObsLayout, "layout", ObsLayout::Paper => "paper", ObsLayout::JEyeRL => "jeyerl");
setting_names!(RewardKind, "reward", RewardKind::Paper => "paper", RewardKind::JEyeRL => "jeyerl");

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
    /// Observation order. Default [`ObsLayout::Paper`].
    pub layout: ObsLayout,
    /// Reward formula. Default [`RewardKind::Paper`].
    pub reward: RewardKind,
    /// Reward weights.
    pub weights: RewardWeights,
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
            reward: RewardKind::Paper,
            weights: RewardWeights::default(),
            normalized_actions: false,
            integrator: ENV_INTEGRATOR,
            paths: Paths::TABLE,
            plant_failure: PlantFailure::default(),
        }
    }
}

impl FixationConfig {
    /// The settings of the environment itself.
    pub fn env(&self) -> EnvConfig {
        EnvConfig {
            control_step: self.control_step,
            max_steps: self.max_steps,
            normalized_actions: self.normalized_actions,
            integrator: self.integrator,
            paths: self.paths,
            plant_failure: self.plant_failure,
        }
    }
}

/// The fixation task's view of a model: where everything it reads is.
#[derive(Debug, Clone)]
pub struct Fixation {
    pog: [usize; 2],
    centre: [usize; 2],
    coords: [[usize; 3]; 2],
    /// Muscle indices of r/l LR MR SR IR SO IO.
    muscles: [[usize; 6]; 2],
    /// Ground position of the target for coordinates (0, 0, 0), and the
    /// coordinate ranges (from the model's `ball` body, or the head frame).
    target_origin: DVec3,
    target_range: [[f64; 2]; 3],
    config: FixationConfig,
    /// The episode's target coordinates (ball_tx, ball_ty, ball_tz), m.
    target: [f64; 3],
}

const COORD_BOUND: f32 = 2.0 * std::f32::consts::PI;
const EYE_SIDE: [&str; 2] = ["r", "l"];
const MUSCLES: [&str; 6] = ["LR", "MR", "SR", "IR", "SO", "IO"];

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
        let marker = |n: &str| {
            model
                .marker_index(n)
                .ok_or_else(|| EnvError::Model(format!("marker {n}")))
        };
        let coord = |n: String| {
            model
                .coordinate_index(&n)
                .ok_or_else(|| EnvError::Model(format!("coordinate {n}")))
        };
        let mut coords = [[0; 3]; 2];
        let mut muscles = [[0; 6]; 2];
        for (e, side) in EYE_SIDE.iter().enumerate() {
            for (k, c) in ["in_ex_cyclotorsion", "ab_ad_duction", "infra_supra_duction"]
                .iter()
                .enumerate()
            {
                coords[e][k] = coord(format!("{side}{c}"))?;
            }
            for (k, m) in MUSCLES.iter().enumerate() {
                let name = format!("{side}{m}");
                muscles[e][k] = model
                    .muscle_index(&name)
                    .ok_or_else(|| EnvError::Model(format!("muscle {name}")))?;
            }
        }
        let pog = [marker("RPOG")?, marker("LPOG")?];
        let centre = [marker("REye")?, marker("LEye")?];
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
                let mid = 0.5
                    * (d.marker_position(model, centre[0]) + d.marker_position(model, centre[1]));
                (mid, [[0.25, 10.0], [-2.0, 2.0], [-2.0, 2.0]])
            }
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
        Ok(Self {
            pog,
            centre,
            coords,
            muscles,
            target_origin,
            target_range,
            config: config.clone(),
            target: config.nominal_target,
        })
    }

    /// The task's settings.
    pub fn config(&self) -> &FixationConfig {
        &self.config
    }

    /// The target in ground, m.
    fn target_ground(&self) -> DVec3 {
        self.target_origin + DVec3::from(self.target)
    }

    /// Ground positions of the PoG markers and eye-centre markers, (right,
    /// left) each.
    fn eye_markers(&self, model: &Model, data: &Data) -> ([DVec3; 2], [DVec3; 2]) {
        let at = |m: usize| data.marker_position(model, m);
        (
            [at(self.pog[0]), at(self.pog[1])],
            [at(self.centre[0]), at(self.centre[1])],
        )
    }

    fn space(&self, model: &Model) -> BoxSpace {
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
            let c = d.marker_position(model, self.centre[e]);
            let m = &model.markers[self.pog[e]];
            let reach = m.location.length() + 1e-6;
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
        for (k, v) in target.iter().enumerate() {
            let [lo, hi] = self.target_range[k];
            if !(v.is_finite() && *v >= lo && *v <= hi) {
                return Err(EnvError::InvalidConfig {
                    field: "reset target",
                    why: format!("coordinate {k} = {v} outside [{lo}, {hi}]"),
                });
            }
        }
        self.target = target;
        Ok(())
    }

    fn observe(&self, model: &Model, data: &Data, obs: &mut Vec<f32>, info: &mut Info) -> usize {
        let target = self.target_ground();
        let (pog, centre) = self.eye_markers(model, data);
        obs.extend(target.to_array().map(|v| v as f32));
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
        let target = self.target_ground();
        let r = data.marker_position(model, self.pog[0]);
        let l = data.marker_position(model, self.pog[1]);
        let w = &self.config.weights;
        let mut terms = RewardTerms {
            right_target: (r - target).length_squared(),
            left_target: (l - target).length_squared(),
            vertical: (r.y - l.y).powi(2),
            ..Default::default()
        };
        match self.config.reward {
            RewardKind::Paper => {
                terms.pog_pog = (r - l).length();
                terms.crossed = (r.z < l.z) as u8 as f64;
            }
            RewardKind::JEyeRL => {
                terms.pog_pog = (r - l).length_squared();
                terms.crossed = (l.z < r.z) as u8 as f64;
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
        let target = self.target_ground();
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
        self.target.to_vec()
    }

    fn import(&mut self, state: &[f64]) -> Result<(), EnvError> {
        self.target = state.try_into().map_err(|_| EnvError::InvalidConfig {
            field: "task state",
            why: format!(
                "the fixation task's state is its 3 target coordinates, got {} values",
                state.len()
            ),
        })?;
        Ok(())
    }
}
