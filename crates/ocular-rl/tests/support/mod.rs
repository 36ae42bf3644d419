//! What several test files share.

#![allow(clippy::unwrap_used, dead_code)]

/// The paper code's observation/action pairs shipped with its trained actor.
pub fn golden_pairs() -> Vec<(Vec<f32>, Vec<f32>)> {
    let text = include_str!("../../../../models/jeyerl/jEyeRL_actor_golden.json");
    let g: serde_json::Value = serde_json::from_str(text).unwrap();
    let floats = |v: &serde_json::Value| -> Vec<f32> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap() as f32)
            .collect()
    };
    g["observations"]
        .as_array()
        .unwrap()
        .iter()
        .zip(g["actions"].as_array().unwrap())
        .map(|(o, a)| (floats(o), floats(a)))
        .collect()
}

/// The largest difference between `act`'s actions and the golden ones.
pub fn worst_golden_difference(act: impl Fn(&[f32]) -> Vec<f32>) -> f32 {
    let mut worst = 0.0f32;
    for (o, a) in golden_pairs() {
        for (x, y) in act(&o).iter().zip(&a) {
            worst = worst.max((x - y).abs());
        }
    }
    worst
}

use ocular_rl::offpolicy::OffPolicyStats;
use ocular_rl::sac::Sac;
use ocular_rl::td3::Td3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Uniform draws in [lo, hi).
pub fn uniform(rng: &mut ChaCha8Rng, n: usize, lo: f32, hi: f32) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(lo..hi)).collect()
}

/// A one-step task: the best excitations are 0.8 + 0.1·obs[0] everywhere.
pub fn bandit_reward(obs: &[f32], a: &[f32]) -> f32 {
    let t = 0.8 + 0.1 * obs[0];
    -a.iter().map(|x| (x - t) * (x - t)).sum::<f32>()
}

/// SAC and TD3 as the bandit driver uses them.
pub trait OffPolicy {
    fn act(&mut self, obs: &[f32], explore: bool) -> [f32; 12];
    fn observe(&mut self, obs: &[f32], a: &[f32], r: f32);
    fn ready(&self) -> bool;
    fn update(&mut self) -> OffPolicyStats;
}

macro_rules! off_policy {
    ($t:ty) => {
        impl OffPolicy for $t {
            fn act(&mut self, obs: &[f32], explore: bool) -> [f32; 12] {
                <$t>::act(self, obs, explore).unwrap()
            }
            fn observe(&mut self, obs: &[f32], a: &[f32], r: f32) {
                <$t>::observe(self, obs, a, r, obs, true)
            }
            fn ready(&self) -> bool {
                <$t>::ready(self)
            }
            fn update(&mut self) -> OffPolicyStats {
                <$t>::update(self)
            }
        }
    };
}
off_policy!(Sac);
off_policy!(Td3);

/// `n` exploring bandit steps (observations of 6 values) with an update
/// once ready: the bits of every action and every update's losses and
/// temperature (NaN where there is none), in order.
pub fn drive(agent: &mut impl OffPolicy, rng: &mut ChaCha8Rng, n: usize) -> Vec<u32> {
    let mut out = Vec::new();
    for _ in 0..n {
        let o = uniform(rng, 6, -1.0, 1.0);
        let a = agent.act(&o, true);
        agent.observe(&o, &a, bandit_reward(&o, &a));
        if agent.ready() {
            let s = agent.update();
            let none = f32::NAN;
            out.extend([
                s.critic_loss,
                s.actor_loss.unwrap_or(none),
                s.alpha.unwrap_or(none),
            ]);
        }
        out.extend_from_slice(&a);
    }
    out.iter().map(|v| v.to_bits()).collect()
}

/// The greedy mean bandit return on 64 fixed observations before and
/// after `steps` steps of [`drive`].
pub fn bandit_training(agent: &mut impl OffPolicy, steps: usize) -> (f32, f32) {
    let mut rng = <ChaCha8Rng as rand::SeedableRng>::seed_from_u64(2);
    let tests: Vec<Vec<f32>> = (0..64).map(|_| uniform(&mut rng, 6, -1.0, 1.0)).collect();
    let greedy = |agent: &mut dyn FnMut(&[f32]) -> [f32; 12]| {
        tests
            .iter()
            .map(|o| bandit_reward(o, &agent(o)))
            .sum::<f32>()
            / 64.0
    };
    let before = greedy(&mut |o| agent.act(o, false));
    drive(agent, &mut rng, steps);
    let after = greedy(&mut |o| agent.act(o, false));
    (before, after)
}
