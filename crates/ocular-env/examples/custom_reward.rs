//! A custom task: the paper's fixation with an effort cost. The task wraps
//! [`Fixation`] and changes only its reward (−0.5·Σ activation² added), so
//! the environment, its spaces and its bookkeeping stay the paper's. Runs
//! one episode with a constant action and prints both rewards.
//!
//!     cargo run --release -p ocular-env --example custom_reward

use std::sync::Arc;

use ocular_env::{
    BoxSpace, Env, EnvError, EyeEnv, Fixation, FixationConfig, Info, ResetOptions, RewardTerms,
    Task,
};
use ocular_model::Model;
use ocular_render::FrameState;
use ocular_sim::Data;
use rand_chacha::ChaCha8Rng;

/// Fixation, paying for muscle effort.
#[derive(Debug, Clone)]
struct EffortfulFixation {
    inner: Fixation,
    /// Cost per unit of squared activation.
    effort: f64,
}

impl Task for EffortfulFixation {
    fn observation_space(&self, model: &Model) -> BoxSpace {
        self.inner.observation_space(model)
    }
    fn reset(&mut self, rng: &mut ChaCha8Rng, options: &ResetOptions) -> Result<(), EnvError> {
        self.inner.reset(rng, options)
    }
    fn observe(&self, model: &Model, data: &Data, obs: &mut Vec<f32>, info: &mut Info) -> usize {
        self.inner.observe(model, data, obs, info)
    }
    fn reward(&self, model: &Model, data: &Data) -> RewardTerms {
        let mut terms = self.inner.reward(model, data);
        let effort: f64 = (0..model.muscles.len())
            .map(|i| data.muscle(i).activation.powi(2))
            .sum();
        terms.total -= self.effort * effort;
        terms
    }
    fn frame_state(&self, model: &Model, data: &Data) -> FrameState {
        self.inner.frame_state(model, data)
    }
    fn export(&self) -> Vec<f64> {
        self.inner.export()
    }
    fn import(&mut self, state: &[f64]) -> Result<(), EnvError> {
        self.inner.import(state)
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let model = Arc::new(ocular_model::default_model()?);
    let config = FixationConfig::default();
    let task = EffortfulFixation {
        inner: Fixation::new(&model, &config)?,
        effort: 0.5,
    };
    let mut custom = EyeEnv::with_task(model.clone(), config.env(), task)?;
    let mut paper = EyeEnv::new(model, config)?;
    custom.reset(Some(7), None)?;
    paper.reset(Some(7), None)?;
    let action = vec![0.2f32; 12];
    let (mut with_effort, mut without) = (0.0, 0.0);
    for _ in 0..100 {
        with_effort += custom.step(&action)?.reward;
        without += paper.step(&action)?.reward;
    }
    println!("episode return: paper reward {without:.2}, with effort cost {with_effort:.2}");
    Ok(())
}
