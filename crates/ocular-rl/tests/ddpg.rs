//! The learner: networks against the paper's actor and finite differences,
//! soft updates, replay, learning on a tiny task, checkpoints.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use burn::tensor::{Tensor, TensorData};
use ocular_rl::ddpg::{act_with, device, Bootstrap, Ddpg, DdpgConfig, Noise};
use ocular_rl::mlp::Precision;
use ocular_rl::nets::{soft_update, Actor, Critic, Init, NamedTensors};
use ocular_rl::replay::{Batch, Replay};
use ocular_rl::{store, JEYERL_ACTOR_SAFETENSORS};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

mod support;

use support::bandit_reward;

fn paper_actor() -> Actor {
    let (t, _) = store::from_bytes(JEYERL_ACTOR_SAFETENSORS).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    Actor::import(&t, &mut Init::new(&mut rng, 0, &device())).unwrap()
}

#[test]
fn burn_actor_with_the_paper_weights_gives_the_golden_actions() {
    let actor = paper_actor();
    let dev = device();
    let worst = support::worst_golden_difference(|o| act_with(&actor, o, &dev).unwrap().to_vec());
    assert!(worst < 1e-5, "largest action difference {worst}");
    // And the export is the paper's state_dict, unchanged.
    let (t, _) = store::from_bytes(JEYERL_ACTOR_SAFETENSORS).unwrap();
    assert_eq!(actor.export(), t);
}

fn batch(rng: &mut ChaCha8Rng, rows: usize, cols: usize) -> Vec<f32> {
    (0..rows * cols)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect()
}

fn tensor(v: &[f32], rows: usize, cols: usize) -> Tensor<2> {
    Tensor::from_data(TensorData::new(v.to_vec(), [rows, cols]), &device())
}

fn scalar(t: Tensor<1>) -> f64 {
    f64::from(t.inner().into_data().try_to_vec::<f32>().unwrap()[0])
}

/// Checks autodiff gradients against central differences on a handful of
/// parameters of each tensor.
fn check_grads(
    params: &NamedTensors,
    grads: &NamedTensors,
    loss_of: &dyn Fn(&NamedTensors) -> f64,
    per_tensor: usize,
) {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut checked = 0;
    for (name, (_, values)) in params {
        let (_, g) = &grads[name];
        for _ in 0..per_tensor {
            let i = rng.random_range(0..values.len());
            let h = 1e-2 * values[i].abs().max(0.05);
            let mut p = params.clone();
            p.get_mut(name).unwrap().1[i] = values[i] + h;
            let up = loss_of(&p);
            p.get_mut(name).unwrap().1[i] = values[i] - h;
            let down = loss_of(&p);
            let fd = (up - down) / (2.0 * f64::from(h));
            let ad = f64::from(g[i]);
            assert!(
                (fd - ad).abs() <= 2e-2 * fd.abs().max(ad.abs()) + 2e-3,
                "{name}[{i}]: autodiff {ad}, finite difference {fd}"
            );
            checked += 1;
        }
    }
    assert!(checked >= params.len() * per_tensor);
}

#[test]
fn actor_gradients_match_finite_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let actor = Actor::new(&mut Init::new(&mut rng, 0, &device()));
    let obs = batch(&mut rng, 8, 27);
    let w = batch(&mut rng, 8, 12);
    let loss = |a: &Actor| (a.forward(tensor(&obs, 8, 27)) * tensor(&w, 8, 12)).sum();
    let l = loss(&actor);
    let grads = actor.export_grads(&l.backward());
    let params = actor.export();
    assert_eq!(grads.len(), params.len(), "every parameter has a gradient");
    let f = |p: &NamedTensors| {
        let mut r = ChaCha8Rng::seed_from_u64(0);
        scalar(loss(
            &Actor::import(p, &mut Init::new(&mut r, 0, &device())).unwrap(),
        ))
    };
    check_grads(&params, &grads, &f, 3);
}

#[test]
fn critic_gradients_match_finite_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let critic = Critic::new(&mut Init::new(&mut rng, 0, &device()));
    let obs = batch(&mut rng, 4, 27);
    let act = batch(&mut rng, 4, 12);
    let loss = |c: &Critic| {
        c.forward(tensor(&obs, 4, 27), tensor(&act, 4, 12))
            .square()
            .sum()
    };
    let grads = critic.export_grads(&loss(&critic).backward());
    let params = critic.export();
    assert_eq!(grads.len(), params.len());
    let f = |p: &NamedTensors| {
        let mut r = ChaCha8Rng::seed_from_u64(0);
        scalar(loss(
            &Critic::import(p, &mut Init::new(&mut r, 0, &device())).unwrap(),
        ))
    };
    check_grads(&params, &grads, &f, 3);
}

#[test]
fn soft_update_is_polyak_averaging() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let dev = device();
    let online = Actor::new(&mut Init::new(&mut rng, 0, &dev));
    let target = Actor::new(&mut Init::new(&mut rng, 0, &dev.clone().inner()));
    let (o, t0) = (online.export(), target.export());
    let t1 = soft_update(target, &online, 0.25).export();
    for (name, (_, v)) in &t1 {
        for ((x, a), b) in v.iter().zip(&o[name].1).zip(&t0[name].1) {
            assert!((x - (0.25 * a + 0.75 * b)).abs() < 1e-6, "{name}");
        }
    }
}

#[test]
fn replay_sampling_is_reproducible_and_without_replacement() {
    let mut r = Replay::new(50);
    for i in 0..80 {
        let v = i as f32;
        r.push(&[v; 27], &[v; 12], v, &[v + 1.0; 27], i % 7 == 0);
    }
    assert_eq!(r.len(), 50, "capacity bounds the buffer");
    let (mut a, mut b) = (Batch::default(), Batch::default());
    r.sample(32, &mut ChaCha8Rng::seed_from_u64(1), &mut a);
    r.sample(32, &mut ChaCha8Rng::seed_from_u64(1), &mut b);
    assert_eq!(a.reward, b.reward);
    r.sample(32, &mut ChaCha8Rng::seed_from_u64(2), &mut b);
    assert_ne!(a.reward, b.reward);
    let mut seen = a.reward.clone();
    seen.sort_by(f32::total_cmp);
    seen.dedup();
    assert_eq!(seen.len(), 32, "no transition twice in a batch");
    assert!(a.reward.iter().all(|&v| v >= 30.0), "oldest overwritten");
    for (k, &v) in a.reward.iter().enumerate() {
        assert_eq!(a.obs[k * 27], v);
        assert_eq!(a.next_obs[k * 27], v + 1.0);
        assert_eq!(a.done[k], f32::from(u8::from((v as i32) % 7 == 0)));
    }
}

/// `n` exploring steps on the bandit task, updating once the replay is
/// ready: every action and every update's losses, in order.
fn drive(agent: &mut Ddpg, rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    let mut out = Vec::new();
    for _ in 0..n {
        let o = batch(rng, 1, 27);
        let act = agent.act(&o, true).unwrap();
        agent.observe(&o, &act, bandit_reward(&o, &act), &o, false);
        if agent.ready() {
            let s = agent.update();
            out.extend([s.critic_loss, s.actor_loss]);
        }
        out.extend_from_slice(&act);
    }
    out
}

/// The mean greedy return on 64 fixed bandit observations before and after
/// 700 steps of learning.
fn bandit_training(config: DdpgConfig) -> (f32, f32) {
    let mut agent = Ddpg::new(config, 11).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let tests: Vec<Vec<f32>> = (0..64).map(|_| batch(&mut rng, 1, 27)).collect();
    let greedy = |agent: &mut Ddpg| {
        tests
            .iter()
            .map(|o| bandit_reward(o, &agent.act(o, false).unwrap()))
            .sum::<f32>()
            / tests.len() as f32
    };
    let before = greedy(&mut agent);
    for _ in 0..700 {
        let o = batch(&mut rng, 1, 27);
        let a = agent.act(&o, true).unwrap();
        agent.observe(&o, &a, bandit_reward(&o, &a), &o, true);
        if agent.ready() {
            agent.update();
        }
    }
    let after = greedy(&mut agent);
    (before, after)
}

#[test]
fn training_improves_the_return_on_a_tiny_task() {
    let config = DdpgConfig {
        noise: Noise::Gaussian { sigma: 0.2 },
        ..DdpgConfig::default()
    };
    let (before, after) = bandit_training(config);
    assert!(
        after > 0.6 * before,
        "mean return before {before}, after {after}"
    );
}

#[test]
fn a_saved_learner_continues_exactly() {
    let dir = std::env::temp_dir().join(format!("ocular-ddpg-save-{}", std::process::id()));
    let config = DdpgConfig {
        noise: Noise::OrnsteinUhlenbeck {
            theta: 0.15,
            sigma: 0.2,
            mu: 0.0,
            dt: 0.01,
        },
        bootstrap: Bootstrap::Unmasked,
        ..DdpgConfig::default()
    };
    let mut a = Ddpg::new(config.clone(), 21).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(22);
    drive(&mut a, &mut rng, 70);
    a.save(&dir).unwrap();
    let mut b = Ddpg::load(config, &dir).unwrap();
    let mut rng_b = rng.clone();
    let xa = drive(&mut a, &mut rng, 5);
    let xb = drive(&mut b, &mut rng_b, 5);
    assert_eq!(xa, xb, "actions and losses after reload");
    assert_eq!(a.actor().export(), b.actor().export());
    std::fs::remove_dir_all(&dir).ok();
}

/// The update's passes run side by side on two threads and one after the
/// other on one: the numbers must not change.
#[test]
fn one_and_two_learner_threads_give_the_same_numbers() {
    let run = |threads: usize| {
        let config = DdpgConfig {
            threads,
            noise: Noise::Gaussian { sigma: 0.1 },
            ..DdpgConfig::default()
        };
        let mut agent = Ddpg::new(config, 5).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        (drive(&mut agent, &mut rng, 80), agent.actor().export())
    };
    let (one, actor_one) = run(1);
    let (two, actor_two) = run(2);
    assert_eq!(one, two, "actions and losses");
    assert_eq!(actor_one, actor_two, "final actor");
}

#[test]
fn bad_configs_are_named_errors() {
    for (c, field) in [
        (
            DdpgConfig {
                gamma: 1.5,
                ..DdpgConfig::default()
            },
            "gamma",
        ),
        (
            DdpgConfig {
                tau: 0.0,
                ..DdpgConfig::default()
            },
            "tau",
        ),
        (
            DdpgConfig {
                batch_size: 0,
                ..DdpgConfig::default()
            },
            "batch_size",
        ),
        (
            DdpgConfig {
                noise: Noise::Gaussian { sigma: f32::NAN },
                ..DdpgConfig::default()
            },
            "noise",
        ),
    ] {
        let e = Ddpg::new(c, 0).unwrap_err().to_string();
        assert!(e.contains(field), "{e}");
    }
    let mut agent = Ddpg::new(DdpgConfig::default(), 0).unwrap();
    assert!(agent.act(&[0.0; 26], false).is_err());
    assert!(agent.act(&[f32::NAN; 27], false).is_err());
}

/// `steps` steps of the bandit task: the (critic, actor) losses of each
/// update, every action, and the final actor.
fn bandit_run(config: DdpgConfig, steps: usize) -> (Vec<(f32, f32)>, Vec<f32>, NamedTensors) {
    let mut agent = Ddpg::new(config, 5).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let (mut losses, mut actions) = (Vec::new(), Vec::new());
    for _ in 0..steps {
        let o = batch(&mut rng, 1, 27);
        let act = agent.act(&o, true).unwrap();
        agent.observe(&o, &act, bandit_reward(&o, &act), &o, false);
        if agent.ready() {
            let s = agent.update();
            losses.push((s.critic_loss, s.actor_loss));
        }
        actions.extend_from_slice(&act);
    }
    (losses, actions, agent.actor().export())
}

/// bf16 products: same bits on one and two threads, and the same
/// learning as f32 to within bf16's rounding (the first update's losses within 1 %).
#[test]
fn bf16_learner_is_thread_invariant_and_tracks_f32() {
    let config = |precision, threads| DdpgConfig {
        precision,
        threads,
        noise: Noise::Gaussian { sigma: 0.1 },
        ..DdpgConfig::default()
    };
    if Precision::Bf16.check().is_err() {
        let err = Ddpg::new(config(Precision::Bf16, 2), 5).err().unwrap();
        assert!(err.to_string().contains("precision"), "{err}");
        eprintln!("skipped: this CPU or OS has no AMX-BF16");
        return;
    }
    let one = bandit_run(config(Precision::Bf16, 1), 80);
    let two = bandit_run(config(Precision::Bf16, 2), 80);
    assert_eq!(
        one, two,
        "bf16 losses, actions and final actor on 1 and 2 threads"
    );
    let f32_run = bandit_run(config(Precision::F32, 2), 80);
    assert_eq!(one.0.len(), 17);
    assert_ne!(one.0, f32_run.0, "bf16 must change the numbers");
    // The first update's losses come from the same networks and batch; the
    // critic's products are bf16 in one and f32 in the other.
    let ((cb, ab), (cf, af)) = (one.0[0], f32_run.0[0]);
    for (b, f, what) in [(cb, cf, "critic"), (ab, af, "actor")] {
        assert!(
            (b - f).abs() <= 0.01 * f.abs().max(1e-3),
            "first {what} loss: bf16 {b}, f32 {f}"
        );
    }
}

#[test]
fn bf16_training_improves_the_return_on_a_tiny_task() {
    if Precision::Bf16.check().is_err() {
        eprintln!("skipped: this CPU or OS has no AMX-BF16");
        return;
    }
    let config = DdpgConfig {
        precision: Precision::Bf16,
        noise: Noise::Gaussian { sigma: 0.2 },
        ..DdpgConfig::default()
    };
    let (before, after) = bandit_training(config);
    assert!(
        after > 0.6 * before,
        "mean return before {before}, after {after}"
    );
}

/// A bf16 learner packs its weights once and keeps the packs current in its
/// Adam pass; a reloaded one packs afresh. Both must continue alike.
#[test]
fn a_saved_bf16_learner_continues_exactly() {
    if Precision::Bf16.check().is_err() {
        eprintln!("skipped: this CPU or OS has no AMX-BF16");
        return;
    }
    let dir = std::env::temp_dir().join(format!("ocular-ddpg-bf16-{}", std::process::id()));
    let config = DdpgConfig {
        precision: Precision::Bf16,
        noise: Noise::Gaussian { sigma: 0.1 },
        ..DdpgConfig::default()
    };
    let mut a = Ddpg::new(config.clone(), 31).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(32);
    drive(&mut a, &mut rng, 70);
    a.save(&dir).unwrap();
    let mut b = Ddpg::load(config, &dir).unwrap();
    let mut rng_b = rng.clone();
    let xa = drive(&mut a, &mut rng, 5);
    let xb = drive(&mut b, &mut rng_b, 5);
    assert_eq!(xa, xb, "actions and losses after reload");
    assert_eq!(a.actor().export(), b.actor().export());
    std::fs::remove_dir_all(&dir).ok();
}
