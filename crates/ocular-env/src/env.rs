//! [`EyeEnv`]: one eye-plant environment with Gymnasium's bookkeeping,
//! running a [`Task`].

use std::sync::Arc;

use ocular_model::Model;
use ocular_sim::{output, step_for, Data, DataState};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::config::{EnvConfig, PlantFailure};
use crate::fixation::{Fixation, FixationConfig};
use crate::task::{Info, ResetOptions, RewardTerms, Step, Task};
use crate::{BoxSpace, Env, EnvError};

/// A serialisable environment state (for pickling and checkpoints).
#[derive(Debug, Clone, PartialEq)]
pub struct EnvState {
    /// The plant.
    pub data: DataState,
    /// Steps taken this episode.
    pub steps: usize,
    /// Whether an episode is running.
    pub running: bool,
    /// The task's episode state ([`Task::export`]; for fixation the target
    /// coordinates ball_tx, ball_ty, ball_tz, m).
    pub task: Vec<f64>,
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
pub struct EnvSnapshot<T = Fixation> {
    data: Data,
    rng: ChaCha8Rng,
    steps: usize,
    running: bool,
    task: T,
    clipped_total: usize,
}

/// One eye-plant environment running a task (by default the paper's
/// fixation task).
#[derive(Debug, Clone)]
pub struct EyeEnv<T = Fixation> {
    model: Arc<Model>,
    config: EnvConfig,
    task: T,
    data: Data,
    /// The plant before the step being taken (restored if the plant fails).
    before: DataState,
    rng: ChaCha8Rng,
    steps: usize,
    running: bool,
    clipped_total: usize,
    excitation: Vec<f64>,
    obs_space: BoxSpace,
    act_space: BoxSpace,
    /// The sub-step trajectory, when recording ([`EyeEnv::record`]).
    recording: Option<Recording>,
}

/// A trajectory recorded every `pieces`-th of a control step.
#[derive(Debug, Clone)]
struct Recording {
    pieces: usize,
    rows: Vec<Vec<f64>>,
}

impl EyeEnv<Fixation> {
    /// The fixation task on `model` with `config`.
    pub fn new(model: Arc<Model>, config: FixationConfig) -> Result<Self, EnvError> {
        let env = config.env();
        check(&env)?;
        let task = Fixation::new(&model, &config)?;
        Self::with_task(model, env, task)
    }

    /// The paper's task on the embedded paper model.
    pub fn paper() -> Result<Self, EnvError> {
        let model = ocular_model::default_model().map_err(|e| EnvError::Model(e.to_string()))?;
        Self::new(Arc::new(model), FixationConfig::default())
    }

    /// The task's configuration (the environment runs [`EyeEnv::env_config`],
    /// which [`EyeEnv::new`] takes from it).
    pub fn config(&self) -> &FixationConfig {
        self.task.config()
    }
}

fn check(config: &EnvConfig) -> Result<(), EnvError> {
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
    if !(config.motor_noise.is_finite() && config.motor_noise >= 0.0) {
        return Err(bad("motor_noise", "must be finite and non-negative"));
    }
    Ok(())
}

impl<T: Task> EyeEnv<T> {
    /// An environment over `model` with `config`, running `task`.
    pub fn with_task(model: Arc<Model>, config: EnvConfig, task: T) -> Result<Self, EnvError> {
        check(&config)?;
        let obs_space = task.observation_space(&model);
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
            .map_err(|e| EnvError::InvalidConfig {
                field: "paths",
                why: e.to_string(),
            })?;
        let seed = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0);
        Ok(Self {
            excitation: vec![0.0; model.muscles.len()],
            task,
            before: data.save(),
            data,
            rng: ChaCha8Rng::seed_from_u64(seed),
            steps: 0,
            running: false,
            clipped_total: 0,
            obs_space,
            act_space,
            recording: None,
            model,
            config,
        })
    }

    /// Records the episode's trajectory every `sample_ms` ms (`None`: stop
    /// recording), in [`EyeEnv::trajectory_columns`]: a row at reset and
    /// one per sample. `sample_ms` must divide the control step. Each
    /// sample's piece of the step is integrated as its own interval with
    /// the environment's integrator (excitations held over the whole
    /// control step, as always), so a fixed-step integrator takes its
    /// substeps per piece: finer, and so at least as accurate as the
    /// unrecorded step, but not bit for bit the same.
    pub fn record(&mut self, sample_ms: Option<u32>) -> Result<(), EnvError> {
        self.recording = match sample_ms {
            None => None,
            Some(k) => {
                let pieces = self.config.control_step / (f64::from(k) * 1e-3);
                let whole = pieces.round();
                if k == 0 || whole < 1.0 || (pieces - whole).abs() > 1e-9 * whole {
                    return Err(EnvError::InvalidConfig {
                        field: "sample_ms",
                        why: format!(
                            "{k} ms does not divide the control step of {} ms",
                            self.config.control_step * 1e3
                        ),
                    });
                }
                Some(Recording {
                    pieces: whole as usize,
                    rows: Vec::new(),
                })
            }
        };
        Ok(())
    }

    /// The recorded trajectory's columns: `ocular simulate`'s
    /// ([`ocular_sim::output::columns`]) and the target's `target.x`,
    /// `target.y`, `target.z` (m, ground).
    pub fn trajectory_columns(&self) -> Vec<String> {
        let mut c = output::columns(&self.model);
        c.extend(["target.x", "target.y", "target.z"].map(String::from));
        c
    }

    /// The rows recorded since the last reset (empty when not recording).
    pub fn trajectory(&self) -> &[Vec<f64>] {
        self.recording.as_ref().map_or(&[], |r| &r.rows)
    }

    fn record_row(&mut self) {
        if self.recording.is_none() {
            return;
        }
        let mut row = output::row(&self.model, &mut self.data);
        let target = self
            .task
            .target_at_time(self.data.time)
            .unwrap_or([f64::NAN; 3]);
        row.extend(target);
        if let Some(r) = self.recording.as_mut() {
            r.rows.push(row);
        }
    }

    /// One control step of the plant, in recorded pieces when recording.
    fn advance(&mut self) -> Result<(), ocular_sim::SimError> {
        let pieces = self.recording.as_ref().map_or(1, |r| r.pieces);
        let piece = self.config.control_step / pieces as f64;
        for _ in 0..pieces {
            step_for(&self.model, &mut self.data, piece)?;
            self.record_row();
        }
        Ok(())
    }

    /// The model.
    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    /// The environment's own settings.
    pub fn env_config(&self) -> &EnvConfig {
        &self.config
    }

    /// The task.
    pub fn task(&self) -> &T {
        &self.task
    }

    /// The plant state.
    pub fn data(&self) -> &Data {
        &self.data
    }

    /// Saves the full state (plant, task, random stream).
    pub fn snapshot(&self) -> EnvSnapshot<T> {
        EnvSnapshot {
            data: self.data.clone(),
            rng: self.rng.clone(),
            steps: self.steps,
            running: self.running,
            task: self.task.clone(),
            clipped_total: self.clipped_total,
        }
    }

    /// The full state in serialisable form.
    pub fn export_state(&self) -> EnvState {
        EnvState {
            data: self.data.save(),
            steps: self.steps,
            running: self.running,
            task: self.task.export(),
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
        let mut task = self.task.clone();
        task.import(&s.task)?;
        let mut rng = ChaCha8Rng::from_seed(s.rng_seed);
        rng.set_stream(s.rng_stream);
        rng.set_word_pos(s.rng_word_pos);
        self.data = data;
        self.task = task;
        self.rng = rng;
        self.steps = s.steps;
        self.running = s.running;
        self.clipped_total = s.clipped_total;
        Ok(())
    }

    /// Restores a state saved by [`EyeEnv::snapshot`] of an environment with the same model.
    pub fn restore(&mut self, s: &EnvSnapshot<T>) {
        self.data = s.data.clone();
        self.rng = s.rng.clone();
        self.steps = s.steps;
        self.running = s.running;
        self.task = s.task.clone();
        self.clipped_total = s.clipped_total;
    }

    fn observe(&mut self, info: &mut Info) -> Vec<f32> {
        self.data.refresh(&self.model);
        let model = &*self.model;
        let mut obs = Vec::with_capacity(self.obs_space.low.len());
        info.obs_clipped = self.task.observe(model, &self.data, &mut obs, info);
        info.muscle_force_n = (0..model.muscles.len())
            .map(|i| self.data.muscle(i).tendon_force)
            .collect();
        info.step = self.steps;
        info.time = self.data.time;
        info.clipped_total = self.clipped_total;
        obs
    }

    /// What a rendered frame of the current state shows.
    pub fn frame_state(&mut self) -> ocular_render::FrameState {
        self.data.refresh(&self.model);
        self.task.frame_state(&self.model, &self.data)
    }

    /// The current state drawn as an RGB image (Gymnasium's `rgb_array`).
    pub fn render(&mut self) -> ocular_render::Image {
        ocular_render::render(&self.frame_state())
    }

    /// The reward terms the current state would earn.
    pub fn reward_terms(&self) -> RewardTerms {
        self.task.reward(&self.model, &self.data)
    }
}

impl<T: Task> Env for EyeEnv<T> {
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
        let mut task = self.task.clone();
        task.reset(&mut rng, &opts)?;
        // The same plant setting, table and model constants, from rest.
        let mut data = self.data.clone();
        data.reset(&self.model)?;
        data.integrator = self.config.integrator;
        // As osim-rl's reset does (a no-op for rigid tendons).
        data.equilibrate_muscles(&self.model)?;
        self.rng = rng;
        self.task = task;
        self.data = data;
        self.steps = 0;
        self.clipped_total = 0;
        self.running = true;
        if let Some(r) = self.recording.as_mut() {
            r.rows.clear();
        }
        self.record_row();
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
        if self.config.motor_noise > 0.0 {
            let k = self.config.motor_noise;
            for e in &mut self.excitation {
                let xi: f64 = self.rng.sample(StandardNormal);
                *e = (*e * (1.0 + k * xi)).clamp(0.0, 1.0);
            }
        }
        self.data.save_into(&mut self.before);
        let counters = (
            self.data.evaluations,
            self.data.tabulated_paths,
            self.data.steps_accepted,
            self.data.steps_rejected,
        );
        self.data.set_excitations(&self.model, &self.excitation)?;
        let mut plant_error = None;
        let recorded = self.trajectory().len();
        if let Err(e) = self.advance() {
            // The plant as it was, caches and counters included.
            if let Some(r) = self.recording.as_mut() {
                r.rows.truncate(recorded);
            }
            self.data.rewind(&self.before)?;
            self.data.refresh(&self.model);
            (
                self.data.evaluations,
                self.data.tabulated_paths,
                self.data.steps_accepted,
                self.data.steps_rejected,
            ) = counters;
            match self.config.plant_failure {
                PlantFailure::Error => return Err(e.into()),
                PlantFailure::Truncate => plant_error = Some(e.to_string()),
            }
        }
        self.steps += 1;
        self.clipped_total += clipped;
        let mut info = Info::default();
        let obs = self.observe(&mut info);
        let terms = self.task.reward(&self.model, &self.data);
        let terminated = self.task.terminated(&self.model, &self.data);
        info.reward_terms = terms;
        info.clipped = clipped;
        let truncated = self.steps >= self.config.max_steps || plant_error.is_some();
        info.plant_error = plant_error;
        if truncated || terminated {
            self.running = false;
        }
        Ok(Step {
            obs,
            reward: terms.total,
            terminated,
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
