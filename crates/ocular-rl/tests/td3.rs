//! TD3: the target and its smoothing by hand, learning on a bandit,
//! save/load, thread-count independence, the exported actor.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

mod support;

use support::{bandit_training, drive, uniform};

use ocular_rl::td3::{smoothed_action, td_target, Td3, Td3Config};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

#[test]
fn the_target_and_its_smoothing_equal_hand_computed_values() {
    assert!((td_target(1.0, 0.0, 0.9, 2.0) - 2.8).abs() < 1e-6);
    assert_eq!(td_target(1.0, 1.0, 0.9, 2.0), 1.0);
    // tanh(0.5) + 0.2·1.0, inside the clip.
    assert!((smoothed_action(0.5, 1.0, 0.2, 0.5) - (0.5f32.tanh() + 0.2)).abs() < 1e-6);
    // The noise is clipped at ±0.5, the action at ±1.
    assert!((smoothed_action(0.0, -10.0, 0.2, 0.5) + 0.5).abs() < 1e-6);
    assert_eq!(smoothed_action(3.0, 2.0, 0.2, 0.5), 1.0);
}

fn small() -> Td3Config {
    Td3Config {
        hidden: vec![64, 64],
        batch_size: 64,
        random_steps: 100,
        actor_lr: 1e-3,
        critic_lr: 1e-3,
        ..Td3Config::default()
    }
}

#[test]
fn td3_learns_a_bandit_and_updates_its_actor_every_second_step() {
    let mut agent = Td3::new(small(), 6, 1).unwrap();
    let (before, after) = bandit_training(&mut agent, 1500);
    assert!(
        after > 0.2 * before,
        "mean return before {before}, after {after}"
    );
    // The actor (and the targets) update on every second critic update.
    let first = agent.update().actor_loss.is_some();
    for k in 1..6 {
        assert_eq!(agent.update().actor_loss.is_some(), (k % 2 == 0) == first);
    }
}

#[test]
fn a_saved_td3_continues_exactly() {
    let options = Td3Config {
        critic_layer_norm: true,
        n_step: 3,
        ..small()
    };
    for (k, config) in [small(), options].into_iter().enumerate() {
        let dir = std::env::temp_dir().join(format!("ocular-td3-save-{}-{k}", std::process::id()));
        let mut a = Td3::new(config.clone(), 6, 21).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(22);
        drive(&mut a, &mut rng, 151);
        a.save(&dir).unwrap();
        let mut b = Td3::load(config, 6, &dir).unwrap();
        let mut rng_b = rng.clone();
        let xa = drive(&mut a, &mut rng, 5);
        let xb = drive(&mut b, &mut rng_b, 5);
        assert_eq!(xa, xb, "actions and losses after reload");
        assert_eq!(a.export_actor().0, b.export_actor().0);
        std::fs::remove_dir_all(&dir).ok();
    }
}

#[test]
fn td3_numbers_do_not_depend_on_the_thread_count() {
    let run = |threads: usize| {
        let mut agent = Td3::new(Td3Config { threads, ..small() }, 6, 3).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        drive(&mut agent, &mut rng, 140)
    };
    assert_eq!(run(1), run(2));
}

#[test]
fn the_exported_td3_actor_acts_as_the_learner() {
    let mut agent = Td3::new(small(), 6, 8).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    drive(&mut agent, &mut rng, 130);
    let (tensors, meta) = agent.export_actor();
    let policy = ocular_rl::Policy::from_tensors(&tensors, &meta, "test").unwrap();
    for _ in 0..5 {
        let o = uniform(&mut rng, 6, -3.0, 3.0);
        assert_eq!(policy.act(&o).unwrap(), agent.act(&o, false).unwrap());
    }
    let err = Td3::new(
        Td3Config {
            policy_delay: 0,
            ..small()
        },
        6,
        0,
    )
    .unwrap_err();
    assert!(err.to_string().contains("td3.policy_delay"), "{err}");
}
