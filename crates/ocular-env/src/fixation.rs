//! The paper's task: fixate a target 1 m ahead with both eyes.

use std::sync::Arc;

use glam::DVec3;
use ocular_model::{BodyMotion, Model};
use ocular_sim::actions::eye_angles;
use ocular_sim::{step_for, Data, Integrator, Paths};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::{BoxSpace, Env, EnvError};

/// Order of the 27 observation elements.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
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

/// Which reward formula.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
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

/// Reward weights (w₁ … w₅ of the paper: 16, 16, 32, 64, 64).
#[derive(Debug, Clone, Copy, PartialEq)]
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
#[derive(Debug, Clone, PartialEq)]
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
    /// and the generated family (README, Accuracy / speed trade-off).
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

/// What [`EyeEnv`]'s step does when the plant fails.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PlantFailure {
    /// End the episode: `truncated`, the observation and reward of the
    /// unchanged state, the error in [`Info::plant_error`]. A training run
    /// goes on with the next episode.
    #[default]
    Truncate,
    /// Return [`EnvError::Sim`] (the state unchanged).
    Error,
}

/// The environment's default integrator (see [`FixationConfig::integrator`]).
pub const ENV_INTEGRATOR: Integrator = Integrator::Rk4 { substeps: 4 };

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

/// Options of `reset`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ResetOptions {
    /// Target coordinates exactly (ball_tx, ball_ty, ball_tz), m; no random offset.
    pub target: Option<[f64; 3]>,
    /// Offset (dy, dz) from the nominal target, m, instead of a random one.
    pub offset: Option<[f64; 2]>,
}

/// The reward's terms before weighting, and the total.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RewardTerms {
    /// ‖RPOG − target‖², m².
    pub right_target: f64,
    /// ‖LPOG − target‖², m².
    pub left_target: f64,
    /// ‖RPOG − LPOG‖ (paper, m) or its square (jEyeRL, m²).
    pub pog_pog: f64,
    /// (RPOG.y − LPOG.y)², m².
    pub vertical: f64,
    /// The crossing (paper) or divergence (jEyeRL) indicator, 0 or 1.
    pub crossed: f64,
    /// The weighted sum with its sign: the reward.
    pub total: f64,
}

/// What `reset` and `step` report besides the observation.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Info {
    /// Steps taken in this episode.
    pub step: usize,
    /// Simulated time in this episode, s.
    pub time: f64,
    /// Target position in ground, m.
    pub target: [f64; 3],
    /// PoG–target distance, right and left eye, m.
    pub distance_m: [f64; 2],
    /// Angle between eye-centre→PoG and eye-centre→target, right and left, degrees.
    pub deviation_deg: [f64; 2],
    /// Horizontal vergence, degrees (positive when the lines of sight converge).
    pub vergence_deg: f64,
    /// Intorsion of the right and left eye, degrees.
    pub torsion_deg: [f64; 2],
    /// Tendon force of each muscle (model order), N.
    pub muscle_force_n: Vec<f64>,
    /// Reward terms of this step (zero after reset).
    pub reward_terms: RewardTerms,
    /// Action elements clipped into range this step.
    pub clipped: usize,
    /// Action elements clipped so far this episode.
    pub clipped_total: usize,
    /// Observation elements clipped to the space's bounds this step (a globe
    /// turned beyond ±2π on a coordinate).
    pub obs_clipped: usize,
    /// Why the plant failed, on the step it failed ([`PlantFailure::Truncate`]).
    pub plant_error: Option<String>,
}

/// The outcome of one step.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// Observation after the step.
    pub obs: Vec<f32>,
    /// Reward of the step.
    pub reward: f64,
    /// Ended by the task (never, for fixation).
    pub terminated: bool,
    /// Ended by the time limit, or by a plant failure ([`Info::plant_error`]).
    pub truncated: bool,
    /// Diagnostics.
    pub info: Info,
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
}

const COORD_BOUND: f32 = 2.0 * std::f32::consts::PI;
const EYE_SIDE: [&str; 2] = ["r", "l"];
const MUSCLES: [&str; 6] = ["LR", "MR", "SR", "IR", "SO", "IO"];

impl Fixation {
    /// Locates the task's markers, coordinates and muscles in `model`.
    pub fn new(model: &Model) -> Result<Self, EnvError> {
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
        Ok(Self {
            pog,
            centre,
            coords,
            muscles,
            target_origin,
            target_range,
        })
    }

    fn target_ground(&self, c: [f64; 3]) -> DVec3 {
        self.target_origin + DVec3::from(c)
    }

    fn observation_space(&self, model: &Model, layout: ObsLayout) -> BoxSpace {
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

/// A serialisable environment state (for pickling and checkpoints).
#[derive(Debug, Clone, PartialEq)]
pub struct EnvState {
    /// The plant.
    pub data: ocular_sim::DataState,
    /// Steps taken this episode.
    pub steps: usize,
    /// Whether an episode is running.
    pub running: bool,
    /// Target coordinates (ball_tx, ball_ty, ball_tz), m.
    pub target: [f64; 3],
    /// Clipped action elements this episode.
    pub clipped_total: usize,
    /// Random stream: ChaCha8 seed, stream and word position.
    pub rng_seed: [u8; 32],
    /// ChaCha8 stream id.
    pub rng_stream: u64,
    /// ChaCha8 word position.
    pub rng_word_pos: u128,
}

/// A saved environment state: plant, task and random stream.
#[derive(Debug, Clone)]
pub struct EnvSnapshot {
    data: Data,
    rng: ChaCha8Rng,
    steps: usize,
    running: bool,
    target: [f64; 3],
    clipped_total: usize,
}

/// One eye-plant environment running the fixation task.
#[derive(Debug, Clone)]
pub struct EyeEnv {
    model: Arc<Model>,
    config: FixationConfig,
    task: Fixation,
    data: Data,
    rng: ChaCha8Rng,
    steps: usize,
    running: bool,
    target: [f64; 3],
    clipped_total: usize,
    excitation: Vec<f64>,
    obs_space: BoxSpace,
    act_space: BoxSpace,
}

impl EyeEnv {
    /// An environment over `model` with `config`.
    pub fn new(model: Arc<Model>, config: FixationConfig) -> Result<Self, EnvError> {
        let bad = |field, why: &str| EnvError::InvalidConfig {
            field,
            why: why.to_owned(),
        };
        if !(config.control_step.is_finite() && config.control_step > 0.0) {
            return Err(bad("control_step", "must be positive"));
        }
        if config.max_steps == 0 {
            return Err(bad("max_steps", "must be at least 1"));
        }
        if !(config.dy_range >= 0.0 && config.dz_range >= 0.0) {
            return Err(bad("dy_range/dz_range", "must be non-negative"));
        }
        let task = Fixation::new(&model)?;
        for k in 0..3 {
            let lo = config.nominal_target[k]
                - if k == 1 {
                    config.dy_range
                } else if k == 2 {
                    config.dz_range
                } else {
                    0.0
                };
            let hi = config.nominal_target[k]
                + if k == 1 {
                    config.dy_range
                } else if k == 2 {
                    config.dz_range
                } else {
                    0.0
                };
            if !(lo >= task.target_range[k][0] && hi <= task.target_range[k][1]) {
                return Err(bad(
                    "nominal_target",
                    "target range leaves the ball coordinates' range",
                ));
            }
        }
        let obs_space = task.observation_space(&model, config.layout);
        let (lo, hi) = if config.normalized_actions {
            (-1.0, 1.0)
        } else {
            (0.0, 1.0)
        };
        let act_space = BoxSpace {
            low: vec![lo; model.muscles.len()],
            high: vec![hi; model.muscles.len()],
            names: model
                .muscles
                .iter()
                .map(|m| format!("{}.excitation", m.name))
                .collect(),
        };
        let mut data = Data::new(&model);
        data.integrator = config.integrator;
        data.set_paths(&model, config.paths)
            .map_err(|e| bad("paths", &e.to_string()))?;
        let seed = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0);
        Ok(Self {
            excitation: vec![0.0; model.muscles.len()],
            task,
            data,
            rng: ChaCha8Rng::seed_from_u64(seed),
            steps: 0,
            running: false,
            target: config.nominal_target,
            clipped_total: 0,
            obs_space,
            act_space,
            model,
            config,
        })
    }

    /// The paper's task on the embedded paper model.
    pub fn paper() -> Result<Self, EnvError> {
        let model = ocular_model::default_model().map_err(|e| EnvError::Model(e.to_string()))?;
        Self::new(Arc::new(model), FixationConfig::default())
    }

    /// The model.
    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    /// The configuration.
    pub fn config(&self) -> &FixationConfig {
        &self.config
    }

    /// The plant state.
    pub fn data(&self) -> &Data {
        &self.data
    }

    /// Saves the full state (plant, task, random stream).
    pub fn snapshot(&self) -> EnvSnapshot {
        EnvSnapshot {
            data: self.data.clone(),
            rng: self.rng.clone(),
            steps: self.steps,
            running: self.running,
            target: self.target,
            clipped_total: self.clipped_total,
        }
    }

    /// The full state in serialisable form.
    pub fn export_state(&self) -> EnvState {
        EnvState {
            data: self.data.save(),
            steps: self.steps,
            running: self.running,
            target: self.target,
            clipped_total: self.clipped_total,
            rng_seed: self.rng.get_seed(),
            rng_stream: self.rng.get_stream(),
            rng_word_pos: self.rng.get_word_pos(),
        }
    }

    /// Restores a state from [`EyeEnv::export_state`]; on error nothing changes.
    pub fn import_state(&mut self, s: &EnvState) -> Result<(), EnvError> {
        let mut data = self.data.clone();
        data.load(&self.model, &s.data)?;
        let mut rng = ChaCha8Rng::from_seed(s.rng_seed);
        rng.set_stream(s.rng_stream);
        rng.set_word_pos(s.rng_word_pos);
        self.data = data;
        self.rng = rng;
        self.steps = s.steps;
        self.running = s.running;
        self.target = s.target;
        self.clipped_total = s.clipped_total;
        Ok(())
    }

    /// Restores a state saved by [`EyeEnv::snapshot`] of an environment with the same model.
    pub fn restore(&mut self, s: &EnvSnapshot) {
        self.data = s.data.clone();
        self.rng = s.rng.clone();
        self.steps = s.steps;
        self.running = s.running;
        self.target = s.target;
        self.clipped_total = s.clipped_total;
    }

    fn observe(&mut self, info: &mut Info) -> Vec<f32> {
        self.data.refresh(&self.model);
        let model = &*self.model;
        let t = &self.task;
        let target = t.target_ground(self.target);
        let (pog, centre) = self.eye_markers();
        let mut obs = Vec::with_capacity(27);
        obs.extend(target.to_array().map(|v| v as f32));
        for p in pog {
            obs.extend(p.to_array().map(|v| v as f32));
        }
        let mut obs_clipped = 0;
        for e in 0..2 {
            for &ci in &t.coords[e] {
                let v = self.data.coordinate_value(model, ci) as f32;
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
            for &mi in &t.muscles[e] {
                obs.push(self.data.muscle(mi).activation as f32);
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
        if let Some((r, l)) = eye_angles(model, &self.data) {
            info.torsion_deg = [r.intorsion_deg, l.intorsion_deg];
        }
        info.muscle_force_n = (0..model.muscles.len())
            .map(|i| self.data.muscle(i).tendon_force)
            .collect();
        info.target = target.to_array();
        info.step = self.steps;
        info.time = self.data.time;
        info.obs_clipped = obs_clipped;
        info.clipped_total = self.clipped_total;
        obs
    }

    /// Ground positions of the PoG markers and eye-centre markers, (right, left)
    /// each; the caches must be fresh (`data.refresh`).
    fn eye_markers(&self) -> ([DVec3; 2], [DVec3; 2]) {
        let (model, t) = (&*self.model, &self.task);
        let at = |m: usize| self.data.marker_position(model, m);
        (
            [at(t.pog[0]), at(t.pog[1])],
            [at(t.centre[0]), at(t.centre[1])],
        )
    }

    /// What a rendered frame of the current state shows.
    pub fn frame_state(&mut self) -> ocular_render::FrameState {
        self.data.refresh(&self.model);
        let model = &*self.model;
        let t = &self.task;
        let body = |e: usize| model.markers[t.pog[e]].body;
        let target = t.target_ground(self.target);
        let (pog, centre) = self.eye_markers();
        let deviation = |e: usize| {
            (pog[e] - centre[e])
                .angle_between(target - centre[e])
                .to_degrees()
        };
        ocular_render::FrameState {
            time: self.data.time,
            eye_rotation: [
                self.data.body_pose(body(0)).0,
                self.data.body_pose(body(1)).0,
            ],
            eye_centre: centre,
            pog,
            target,
            activations: model
                .muscles
                .iter()
                .enumerate()
                .map(|(i, m)| (m.name.clone(), self.data.muscle(i).activation))
                .collect(),
            deviation_deg: [deviation(0), deviation(1)],
        }
    }

    /// The current state drawn as an RGB image (Gymnasium's `rgb_array`).
    pub fn render(&mut self) -> ocular_render::Image {
        ocular_render::render(&self.frame_state())
    }

    /// The reward terms the current state would earn.
    pub fn reward_terms(&self) -> RewardTerms {
        let model = &*self.model;
        let t = &self.task;
        let target = t.target_ground(self.target);
        let r = self.data.marker_position(model, t.pog[0]);
        let l = self.data.marker_position(model, t.pog[1]);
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
}

impl Env for EyeEnv {
    fn reset(
        &mut self,
        seed: Option<u64>,
        options: Option<&ResetOptions>,
    ) -> Result<(Vec<f32>, Info), EnvError> {
        let opts = options.copied().unwrap_or_default();
        let mut rng = match seed {
            Some(s) => ChaCha8Rng::seed_from_u64(s),
            None => self.rng.clone(),
        };
        let c = &self.config;
        let target = match (opts.target, opts.offset) {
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
            let [lo, hi] = self.task.target_range[k];
            if !(v.is_finite() && *v >= lo && *v <= hi) {
                return Err(EnvError::InvalidConfig {
                    field: "reset target",
                    why: format!("coordinate {k} = {v} outside [{lo}, {hi}]"),
                });
            }
        }
        let mut data = Data::new(&self.model);
        data.integrator = self.config.integrator;
        data.set_path_table(&self.model, self.data.path_table().cloned())?;
        // As osim-rl's reset does (a no-op for rigid tendons).
        data.equilibrate_muscles(&self.model)?;
        self.rng = rng;
        self.target = target;
        self.data = data;
        self.steps = 0;
        self.clipped_total = 0;
        self.running = true;
        let mut info = Info::default();
        let obs = self.observe(&mut info);
        Ok((obs, info))
    }

    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        if !self.running {
            return Err(EnvError::NeedsReset);
        }
        let n = self.model.muscles.len();
        if action.len() != n {
            return Err(EnvError::ActionLength {
                expected: n,
                got: action.len(),
            });
        }
        let mut clipped = 0;
        for (i, &a) in action.iter().enumerate() {
            if !a.is_finite() {
                return Err(EnvError::NonFiniteAction {
                    index: i,
                    name: self.act_space.names[i].clone(),
                    value: a,
                });
            }
            let lo = self.act_space.low[i];
            let hi = self.act_space.high[i];
            let c = a.clamp(lo, hi);
            clipped += (c != a) as usize;
            let e = if self.config.normalized_actions {
                (c as f64 + 1.0) * 0.5
            } else {
                c as f64
            };
            self.excitation[i] = e.clamp(0.0, 1.0);
        }
        let before = self.data.clone();
        self.data.set_excitations(&self.model, &self.excitation)?;
        let mut plant_error = None;
        if let Err(e) = step_for(&self.model, &mut self.data, self.config.control_step) {
            self.data = before;
            match self.config.plant_failure {
                PlantFailure::Error => return Err(e.into()),
                PlantFailure::Truncate => plant_error = Some(e.to_string()),
            }
        }
        self.steps += 1;
        self.clipped_total += clipped;
        let mut info = Info::default();
        let obs = self.observe(&mut info);
        let terms = self.reward_terms();
        info.reward_terms = terms;
        info.clipped = clipped;
        let truncated = self.steps >= self.config.max_steps || plant_error.is_some();
        info.plant_error = plant_error;
        if truncated {
            self.running = false;
        }
        Ok(Step {
            obs,
            reward: terms.total,
            terminated: false,
            truncated,
            info,
        })
    }

    fn observation_space(&self) -> &BoxSpace {
        &self.obs_space
    }

    fn action_space(&self) -> &BoxSpace {
        &self.act_space
    }
}
