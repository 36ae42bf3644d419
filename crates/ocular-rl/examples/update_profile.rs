//! Times DDPG updates at the paper's sizes on synthetic transitions and
//! prints milliseconds per update, per phase:
//! `update_profile [UPDATES] [f32|bf16]`.
//! Without the environment, so that learner changes can be compared in
//! short alternating runs on a noisy machine.

use ocular_rl::ddpg::{Ddpg, DdpgConfig};
use ocular_rl::mlp::Precision;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let n: usize = match std::env::args().nth(1) {
        Some(v) => v.parse()?,
        None => 500,
    };
    let precision = match std::env::args().nth(2).as_deref() {
        None | Some("f32") => Precision::F32,
        Some("bf16") => Precision::Bf16,
        Some(other) => return Err(format!("precision must be f32 or bf16, got {other}").into()),
    };
    let config = DdpgConfig {
        precision,
        ..DdpgConfig::default()
    };
    let mut agent = Ddpg::new(config, 0)?;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut draw = |k: usize| -> Vec<f32> { (0..k).map(|_| rng.random_range(-1.0..1.0)).collect() };
    for _ in 0..5000 {
        let (o, a, o2) = (draw(27), draw(12), draw(27));
        agent.observe(&o, &a, -o[0].abs(), &o2, false);
    }
    for _ in 0..50 {
        agent.update();
    }
    let before = agent.profile();
    let t = Instant::now();
    for _ in 0..n {
        agent.update();
    }
    let wall = t.elapsed().as_secs_f64() / n as f64;
    let p = agent.profile().since(&before, n as f64);
    let phases: Vec<String> = p
        .phases()
        .iter()
        .map(|(k, v)| format!("{k} {:.3}", v * 1e3))
        .collect();
    println!("update {:.3} ms | {}", wall * 1e3, phases.join(" | "));
    Ok(())
}
