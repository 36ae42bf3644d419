//! SAC: the squashed Gaussian's density and gradient, the TD target, the
//! temperature and its Adam, learning on a bandit, save/load and threads.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

mod support;

use support::{bandit_training, drive, uniform};

use ocular_rl::offpolicy::{ScalarAdam, Transition};
use ocular_rl::sac::{squash, squash_backward, td_target, temperature_grad, Sac, SacConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

#[test]
fn the_squashed_gaussian_density_equals_the_hand_computed_one() {
    // One action, one sample: log π = log N(ε) − log σ − ln(1 − tanh²u).
    for (mu, ls, e) in [
        (0.3f64, -0.5f64, 0.7f64),
        (-1.2, 0.4, -1.5),
        (4.0, 1.0, 2.0),
    ] {
        let (mut a, mut logp) = (Vec::new(), Vec::new());
        squash(&[mu as f32, ls as f32], &[e as f32], 1, &mut a, &mut logp);
        let u = mu + ls.exp() * e;
        let want = -0.5 * e * e
            - 0.5 * (2.0 * std::f64::consts::PI).ln()
            - ls
            - (1.0 - u.tanh().powi(2)).ln();
        assert!((f64::from(a[0]) - u.tanh()).abs() < 1e-6);
        assert!(
            (f64::from(logp[0]) - want).abs() < 2e-4 * want.abs().max(1.0),
            "{} vs {want}",
            logp[0]
        );
    }
    // The log standard deviation is clamped to [−20, 2].
    let (mut a, mut logp) = (Vec::new(), Vec::new());
    squash(&[0.0, 5.0], &[0.1], 1, &mut a, &mut logp);
    assert!((f64::from(a[0]) - (2f64.exp() * 0.1).tanh()).abs() < 1e-6);
}

#[test]
fn the_squash_gradient_matches_central_differences() {
    let (act, n) = (3, 4);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut z = uniform(&mut rng, 2 * act * n, -1.5, 1.0);
    z[2 * act * n - 1] = 2.5; // one clamped log standard deviation
    let eps = uniform(&mut rng, act * n, -2.0, 2.0);
    let g = uniform(&mut rng, act * n, -1.0, 1.0);
    let c = 0.37f32;
    let loss = |z: &[f32]| -> f64 {
        let (mut a, mut logp) = (Vec::new(), Vec::new());
        squash(z, &eps, act, &mut a, &mut logp);
        let l: f64 = logp.iter().map(|&v| f64::from(c * v)).sum();
        l + a.iter().zip(&g).map(|(a, g)| f64::from(a * g)).sum::<f64>()
    };
    let (mut a, mut logp, mut dz) = (Vec::new(), Vec::new(), Vec::new());
    squash(&z, &eps, act, &mut a, &mut logp);
    squash_backward(&z, &eps, &a, c, &g, act, &mut dz);
    let h = 1e-2f32;
    for k in 0..z.len() {
        let (mut zp, mut zm) = (z.clone(), z.clone());
        zp[k] += h;
        zm[k] -= h;
        let fd = (loss(&zp) - loss(&zm)) / (2.0 * f64::from(h));
        let an = f64::from(dz[k]);
        assert!(
            (fd - an).abs() <= 2e-3 + 2e-2 * fd.abs(),
            "z[{k}]: analytic {an}, central difference {fd}"
        );
    }
    assert_eq!(dz[2 * act * n - 1], 0.0, "clamped entry");
}

#[test]
fn the_td_target_and_temperature_equal_hand_computed_values() {
    // r + γ(1 − d)(min q′ − α log π′)
    assert!((td_target(1.0, 0.0, 0.9, 2.0, 0.5, -3.0) - (1.0 + 0.9 * (2.0 + 1.5))).abs() < 1e-6);
    assert_eq!(td_target(1.0, 1.0, 0.9, 2.0, 0.5, -3.0), 1.0);
    // ∂/∂ log α of −log α (mean log π + H̄): entropy −mean log π = 10 above
    // the target −12 → the gradient is positive, α falls.
    assert_eq!(temperature_grad(-10.0, -12.0), 22.0);
    assert_eq!(temperature_grad(14.0, -12.0), -2.0);
    // Adam's first step moves by lr·g/(|g| + ε) exactly.
    let mut x = 1.0f32;
    let mut opt = ScalarAdam::new([0.9, 0.999], 1e-8);
    opt.step(&mut x, 22.0, 0.01);
    assert!((x - 0.99).abs() < 1e-6, "{x}");
    // Its exported state continues exactly.
    let mut y = x;
    let mut again = ScalarAdam::import([0.9, 0.999], 1e-8, &opt.export()).unwrap();
    opt.step(&mut x, -3.0, 0.01);
    again.step(&mut y, -3.0, 0.01);
    assert_eq!(x, y);
}

fn small() -> SacConfig {
    SacConfig {
        hidden: vec![64, 64],
        batch_size: 64,
        random_steps: 100,
        actor_lr: 1e-3,
        critic_lr: 1e-3,
        alpha_lr: 1e-3,
        init_alpha: 0.1,
        ..SacConfig::default()
    }
}

#[test]
fn sac_learns_a_bandit() {
    let mut agent = Sac::new(small(), 6, 1).unwrap();
    let (before, after) = bandit_training(&mut agent, 800);
    // Before: about −12·(0.8 − 0.5)²; an exact policy scores 0.
    assert!(
        after > 0.2 * before,
        "mean return before {before}, after {after}"
    );
    assert!(
        agent.alpha() < 0.1,
        "the temperature falls: {}",
        agent.alpha()
    );
}

/// [`small`] with every option that changes the update: LayerNorm
/// critics, 3-step returns, two updates per step.
fn options() -> SacConfig {
    SacConfig {
        critic_layer_norm: true,
        n_step: 3,
        updates_per_step: 2,
        ..small()
    }
}

#[test]
fn sac_with_layer_norm_critics_learns_a_bandit() {
    let mut agent = Sac::new(options(), 6, 1).unwrap();
    let (before, after) = bandit_training(&mut agent, 800);
    assert!(
        after > 0.2 * before,
        "mean return before {before}, after {after}"
    );
}

#[test]
fn a_saved_sac_continues_exactly() {
    for (k, config) in [small(), options()].into_iter().enumerate() {
        let dir = std::env::temp_dir().join(format!("ocular-sac-save-{}-{k}", std::process::id()));
        let mut a = Sac::new(config.clone(), 6, 21).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(22);
        drive(&mut a, &mut rng, 150);
        a.save(&dir).unwrap();
        let mut b = Sac::load(config.clone(), 6, &dir).unwrap();
        let mut rng_b = rng.clone();
        let xa = drive(&mut a, &mut rng, 5);
        let xb = drive(&mut b, &mut rng_b, 5);
        assert_eq!(xa, xb, "actions and losses after reload");
        assert_eq!(a.export_actor().0, b.export_actor().0);
        assert!(
            Sac::load(config, 7, &dir).is_err(),
            "another observation width"
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}

#[test]
fn sac_numbers_do_not_depend_on_the_thread_count() {
    for config in [small(), options()] {
        let run = |threads: usize| {
            let config = SacConfig {
                threads,
                ..config.clone()
            };
            let mut agent = Sac::new(config, 6, 3).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(4);
            drive(&mut agent, &mut rng, 140)
        };
        assert_eq!(run(1), run(2));
    }
}

/// Two environments' steps interleaved: each stored return sums its own
/// environment's next rewards (r₀ + γr₁ + γ²r₂), the episode's end flushes
/// the shorter tails, and `done` carries the bootstrap's γᵐ.
#[test]
fn n_step_returns_are_summed_per_environment_and_flushed_at_episode_ends() {
    let gamma = 0.9f32;
    let config = SacConfig {
        n_step: 3,
        gamma,
        random_steps: 1000,
        ..small()
    };
    let mut agent = Sac::new(config, 6, 0).unwrap();
    let obs = |env: usize, t: usize| vec![(100 * env + t) as f32; 6];
    let a = [0.5f32; 12];
    // (env, t, reward, terminated, truncated)
    let steps = [
        (0, 0, 1.0, false, false),
        (1, 0, 10.0, false, false),
        (0, 1, 2.0, false, false),
        (1, 1, 20.0, true, false),
        (0, 2, 3.0, false, false),
        (0, 3, 4.0, false, true),
    ];
    for &(env, t, reward, terminated, truncated) in &steps {
        let (o, next) = (obs(env, t), obs(env, t + 1));
        agent.record(&Transition {
            env,
            obs: &o,
            action: &a,
            reward,
            next_obs: &next,
            terminated,
            truncated,
        });
    }
    // (env, t of the observation, return, t of the next observation, done)
    let g = gamma;
    let want = [
        (1, 0, 10.0 + g * 20.0, 2, 1.0),
        (1, 1, 20.0, 2, 1.0),
        (0, 0, 1.0 + g * 2.0 + g * g * 3.0, 3, 1.0 - g * g),
        (0, 1, 2.0 + g * 3.0 + g * g * 4.0, 4, 1.0 - g * g),
        (0, 2, 3.0 + g * 4.0, 4, 1.0 - g),
        (0, 3, 4.0, 4, 0.0),
    ];
    let (t, _) = agent.replay().export();
    let col = |name: &str| t[name].1.clone();
    let (o, r, next, done) = (col("obs"), col("reward"), col("next_obs"), col("done"));
    assert_eq!(r.len(), want.len(), "every step stored once");
    for (i, &(env, t0, ret, t1, d)) in want.iter().enumerate() {
        assert_eq!(o[6 * i], (100 * env + t0) as f32, "row {i}: observation");
        assert_eq!(
            next[6 * i],
            (100 * env + t1) as f32,
            "row {i}: next observation"
        );
        assert!(
            (r[i] - ret).abs() < 1e-5,
            "row {i}: return {} vs {ret}",
            r[i]
        );
        assert!(
            (done[i] - d).abs() < 1e-6,
            "row {i}: done {} vs {d}",
            done[i]
        );
        // The learner's bootstrap weight γ(1 − done) is γᵐ.
        if d < 1.0 {
            assert!((g * (1.0 - done[i]) - g.powi(t1 - t0)).abs() < 1e-6);
        }
    }
}

#[test]
fn bad_sac_settings_name_the_key() {
    for (config, key) in [
        (
            SacConfig {
                hidden: vec![],
                ..small()
            },
            "sac.hidden",
        ),
        (
            SacConfig {
                tau: 0.0,
                ..small()
            },
            "sac.tau",
        ),
        (
            SacConfig {
                init_alpha: -1.0,
                ..small()
            },
            "sac.init_alpha",
        ),
        (
            SacConfig {
                updates_per_step: 0,
                ..small()
            },
            "sac.updates_per_step",
        ),
        (
            SacConfig {
                n_step: 0,
                ..small()
            },
            "sac.n_step",
        ),
    ] {
        let err = Sac::new(config, 6, 0).unwrap_err().to_string();
        assert!(err.contains(key), "{err}");
    }
}

#[test]
fn the_exported_actor_acts_as_the_learners_mode() {
    let mut agent = Sac::new(small(), 6, 8).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    drive(&mut agent, &mut rng, 130);
    let (tensors, mut meta) = agent.export_actor();
    assert!(tensors.contains_key("obs_norm.mean"), "normaliser exported");
    meta.insert("layout".into(), "paper".into());
    let policy = ocular_rl::Policy::from_tensors(&tensors, &meta, "test").unwrap();
    assert_eq!(policy.obs_dim(), 6);
    for _ in 0..5 {
        let o = uniform(&mut rng, 6, -3.0, 3.0);
        assert_eq!(policy.act(&o).unwrap(), agent.act(&o, false).unwrap());
    }
    assert!(policy.act(&[0.0; 5]).is_err(), "wrong width");
}

/// With γ = 0 the n-step return is the first reward, and nothing is NaN.
#[test]
fn n_step_returns_with_no_discount_are_the_first_reward() {
    let config = SacConfig {
        n_step: 3,
        gamma: 0.0,
        random_steps: 1000,
        ..small()
    };
    let mut agent = Sac::new(config, 6, 0).unwrap();
    let a = [0.5f32; 12];
    for t in 0..4 {
        let (o, next) = (vec![t as f32; 6], vec![(t + 1) as f32; 6]);
        agent.record(&Transition {
            env: 0,
            obs: &o,
            action: &a,
            reward: 1.0 + t as f32,
            next_obs: &next,
            terminated: false,
            truncated: t == 3,
        });
    }
    let (t, _) = agent.replay().export();
    assert_eq!(t["reward"].1, vec![1.0, 2.0, 3.0, 4.0]);
    // Bootstrap weight γ(1 − done) = 0 for every stored return; the last
    // (a one-step return) has done = 0, as without n-step returns.
    assert_eq!(t["done"].1, vec![1.0, 1.0, 1.0, 0.0]);
}
