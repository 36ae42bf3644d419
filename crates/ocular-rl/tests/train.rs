//! Training runs: milestones, logs, config files, resume.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use std::path::{Path, PathBuf};
use std::sync::Arc;

use ocular_rl::train::{EpisodeLog, Milestone, TrainConfig, Trainer};
use ocular_rl::{store, Policy};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ocular-train-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    d
}

fn small() -> TrainConfig {
    let mut c = TrainConfig::from_toml(
        r#"
        episodes = 5
        seed = 7
        checkpoint_every = 2
        [task]
        max_steps = 12
        [ddpg]
        batch_size = 16
        noise = { kind = "gaussian", sigma = 0.1 }
        "#,
    )
    .unwrap();
    c.ddpg.replay_capacity = 1000;
    c
}

fn model() -> Arc<ocular_model::Model> {
    Arc::new(ocular_model::default_model().unwrap())
}

fn logs(dir: &Path) -> Vec<EpisodeLog> {
    std::fs::read_to_string(dir.join("log.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let mut e: EpisodeLog = serde_json::from_str(l).unwrap();
            e.steps_per_s = 0.0; // wall clock
            e
        })
        .collect()
}

fn same_json(a: &[EpisodeLog], b: &[EpisodeLog]) -> bool {
    serde_json::to_string(a).unwrap() == serde_json::to_string(b).unwrap()
}

#[test]
fn resume_equals_an_uninterrupted_run() {
    let m = model();
    let a = tmp("a");
    let mut t = Trainer::start(small(), m.clone(), &a).unwrap();
    while !t.finished() {
        t.run_round().unwrap();
    }
    drop(t);

    // Stopped after episode 3: the last checkpoint is at 2, so episode 3 is redone.
    let b = tmp("b");
    let mut t = Trainer::start(small(), m.clone(), &b).unwrap();
    for _ in 0..3 {
        t.run_round().unwrap();
    }
    drop(t);
    assert_eq!(logs(&b).len(), 3);
    let mut t = Trainer::resume(m, &b, None).unwrap();
    assert_eq!(t.episodes_done(), 2);
    while !t.finished() {
        t.run_round().unwrap();
    }
    let (la, lb) = (logs(&a), logs(&b));
    assert_eq!(la.len(), 5);
    assert!(same_json(&la, &lb), "logs differ:\n{la:?}\n{lb:?}");
    assert!(la
        .iter()
        .any(|e| e.updates > 0 && e.critic_loss.is_some_and(f64::is_finite)));
    let (wa, _) = store::read(&a.join("actor.safetensors")).unwrap();
    let (wb, _) = store::read(&b.join("actor.safetensors")).unwrap();
    assert_eq!(wa, wb, "final actors differ");
    let ma = std::fs::read_to_string(a.join("milestones.json")).unwrap();
    let mb = std::fs::read_to_string(b.join("milestones.json")).unwrap();
    assert_eq!(ma, mb);
    std::fs::remove_dir_all(&a).ok();
    std::fs::remove_dir_all(&b).ok();
}

#[test]
fn milestones_mark_each_new_best_return_and_load_as_policies() {
    let dir = tmp("milestones");
    let mut c = small();
    c.episodes = 4;
    let mut t = Trainer::start(c, model(), &dir).unwrap();
    while !t.finished() {
        t.run_round().unwrap();
    }
    let log = logs(&dir);
    let mut best = f64::NEG_INFINITY;
    for e in &log {
        assert_eq!(e.milestone, e.reward > best, "episode {}", e.episode);
        best = best.max(e.reward);
    }
    let ms: Vec<Milestone> =
        serde_json::from_str(&std::fs::read_to_string(dir.join("milestones.json")).unwrap())
            .unwrap();
    assert_eq!(ms.len(), log.iter().filter(|e| e.milestone).count());
    for m in &ms {
        let p = Policy::load(dir.join(&m.file).to_str().unwrap()).unwrap();
        assert_eq!(p.layout, ocular_env::ObsLayout::Paper);
        let a = p.act(&[0.0; 27]).unwrap();
        assert!(a.iter().all(|x| (0.0..=1.0).contains(x)));
    }
    // A run directory loads as its latest actor.
    Policy::load(dir.to_str().unwrap()).unwrap();
    // A second start in the same directory is refused.
    assert!(Trainer::start(small(), model(), &dir).is_err());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn config_files_round_trip_and_reject_mistakes() {
    let c = small();
    assert_eq!(TrainConfig::from_toml(&c.to_toml()).unwrap(), c);
    let d = TrainConfig::default();
    assert_eq!(d.episodes, 10_000);
    assert_eq!(d.ddpg.batch_size, 64);
    assert_eq!(d.ddpg.replay_capacity, 1_000_000);
    for (text, needle) in [
        ("episodes = 3\nbatch = 4", "batch"),
        ("[ddpg]\ngama = 0.9", "gama"),
        ("[ddpg]\ntau = 2.0", "tau"),
        ("checkpoint_every = 0", "checkpoint_every"),
        ("[ddpg]\nnoise = { kind = \"pink\" }", "pink"),
        ("[task]\nlayout = \"sideways\"", "sideways"),
    ] {
        let e = TrainConfig::from_toml(text).unwrap_err().to_string();
        assert!(e.contains(needle), "{text:?} gave {e}");
    }
    assert!(Policy::load("/nonexistent/actor.safetensors").is_err());
    assert!(Policy::load("jeyerl:/nonexistent.safetensors").is_err());
    assert_eq!(
        Policy::load("jeyerl:paper").unwrap().layout,
        ocular_env::ObsLayout::JEyeRL
    );
}

fn vector() -> TrainConfig {
    let mut c = small();
    c.num_envs = 2;
    c.episodes = 6;
    c.checkpoint_every = 4;
    c.task.paths = "table:9".into();
    c
}

#[test]
fn a_vector_env_run_logs_every_episode_and_keeps_the_replay_ratio() {
    let dir = tmp("vector");
    let c = vector();
    let mut t = Trainer::start(c.clone(), model(), &dir).unwrap();
    let first = t.run_round().unwrap();
    assert_eq!(first.len(), 2);
    assert_eq!(t.episodes_done(), 2);
    while !t.finished() {
        t.run_round().unwrap();
    }
    let log = logs(&dir);
    assert_eq!(
        log.iter().map(|e| e.episode).collect::<Vec<_>>(),
        (0..6).collect::<Vec<_>>()
    );
    let steps = (c.episodes * c.task.max_steps) as u64;
    assert_eq!(log.last().unwrap().env_steps, steps);
    // One update per stored transition once the buffer holds a batch: the
    // first batch_size - 1 transitions (two per step) go without.
    let updates = t.updates();
    let unready = (c.ddpg.batch_size as u64).div_ceil(2) * 2 - 2;
    assert_eq!(
        updates,
        steps - unready,
        "{updates} updates for {steps} steps"
    );
    // Episodes of a round have their own targets.
    assert_ne!(log[0].reward, log[1].reward);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_vector_env_run_resumes_as_if_never_stopped() {
    let m = model();
    let a = tmp("vec-a");
    let mut c = vector();
    c.episodes = 8;
    let mut t = Trainer::start(c.clone(), m.clone(), &a).unwrap();
    while !t.finished() {
        t.run_round().unwrap();
    }
    drop(t);
    // Stopped after three rounds: the checkpoint is at episode 4.
    let b = tmp("vec-b");
    let mut t = Trainer::start(c, m.clone(), &b).unwrap();
    for _ in 0..3 {
        t.run_round().unwrap();
    }
    drop(t);
    let mut t = Trainer::resume(m, &b, None).unwrap();
    assert_eq!(t.episodes_done(), 4);
    while !t.finished() {
        t.run_round().unwrap();
    }
    assert!(same_json(&logs(&a), &logs(&b)));
    let (wa, _) = store::read(&a.join("actor.safetensors")).unwrap();
    let (wb, _) = store::read(&b.join("actor.safetensors")).unwrap();
    assert_eq!(wa, wb, "final actors differ");
    std::fs::remove_dir_all(&a).ok();
    std::fs::remove_dir_all(&b).ok();
}

/// SAC with 3-step returns and LayerNorm critics on two environments:
/// stopped and resumed, it ends as the uninterrupted run (no step is left
/// waiting for its return in a checkpoint).
#[test]
fn an_n_step_sac_run_resumes_as_if_never_stopped() {
    let m = model();
    let mut c = TrainConfig::from_toml(
        r#"
        agent = "sac"
        episodes = 6
        seed = 3
        num_envs = 2
        checkpoint_every = 2
        [task]
        max_steps = 12
        observation = "egocentric"
        reward = "precision"
        [sac]
        hidden = [32, 32]
        batch_size = 16
        random_steps = 20
        n_step = 3
        critic_layer_norm = true
        "#,
    )
    .unwrap();
    c.sac.replay_capacity = 1000;
    let a = tmp("nstep-a");
    let mut t = Trainer::start(c.clone(), m.clone(), &a).unwrap();
    while !t.finished() {
        t.run_round().unwrap();
    }
    drop(t);
    let b = tmp("nstep-b");
    let mut t = Trainer::start(c, m.clone(), &b).unwrap();
    t.run_round().unwrap();
    drop(t);
    let mut t = Trainer::resume(m, &b, None).unwrap();
    assert_eq!(t.episodes_done(), 2);
    while !t.finished() {
        t.run_round().unwrap();
    }
    let (la, lb) = (logs(&a), logs(&b));
    assert_eq!(la.len(), 6);
    assert!(la
        .iter()
        .all(|l| l.critic_loss.is_some_and(f64::is_finite) || l.episode == 0));
    assert!(same_json(&la, &lb));
    let (wa, _) = store::read(&a.join("actor.safetensors")).unwrap();
    let (wb, _) = store::read(&b.join("actor.safetensors")).unwrap();
    assert_eq!(wa, wb, "final actors differ");
    std::fs::remove_dir_all(&a).ok();
    std::fs::remove_dir_all(&b).ok();
}

#[test]
fn vector_env_settings_are_checked() {
    let mut c = vector();
    c.checkpoint_every = 3;
    assert!(
        c.validate().is_err(),
        "checkpoint cadence must be whole rounds"
    );
    c.checkpoint_every = 4;
    c.num_envs = 0;
    assert!(c.validate().is_err());
    c.num_envs = 2;
    c.task.paths = "tables".into();
    assert!(c.validate().is_err());
    c.task.paths = "exact".into();
    assert!(c.validate().is_ok());
}

#[test]
fn plant_failure_setting_reaches_the_environment() {
    let default = TrainConfig::from_toml("").unwrap();
    assert_eq!(
        default.task.fixation().unwrap().plant_failure,
        ocular_env::PlantFailure::Truncate
    );
    let strict = TrainConfig::from_toml("[task]\nplant_failure = \"error\"\n").unwrap();
    assert_eq!(
        strict.task.fixation().unwrap().plant_failure,
        ocular_env::PlantFailure::Error
    );
    let bad = TrainConfig::from_toml("[task]\nplant_failure = \"ignore\"\n");
    assert!(bad.is_err());
}

#[test]
fn motor_noise_setting_reaches_the_environment() {
    let c = TrainConfig::from_toml("").unwrap();
    assert_eq!(c.task.fixation().unwrap().motor_noise, 0.0);
    let c = TrainConfig::from_toml("[task]\nmotor_noise = 0.25\n").unwrap();
    assert_eq!(c.task.fixation().unwrap().motor_noise, 0.25);
}

#[test]
fn variants_are_a_task_setting_that_round_trips_through_toml() {
    let c =
        TrainConfig::from_toml("[task]\nvariants = [\"cn6:right\", \"recess:rMR:5\"]\n").unwrap();
    assert_eq!(c.task.variants, ["cn6:right", "recess:rMR:5"]);
    let back = TrainConfig::from_toml(&c.to_toml()).unwrap();
    assert_eq!(back.task.variants, c.task.variants);
    assert!(TrainConfig::from_toml("").unwrap().task.variants.is_empty());
}

#[test]
fn integrator_setting_reaches_the_environment() {
    let default = TrainConfig::from_toml("").unwrap();
    // The environment's default: the fastest setting within the OpenSim limits.
    assert_eq!(
        default.task.fixation().unwrap().integrator,
        ocular_env::ENV_INTEGRATOR
    );
    assert_eq!(
        default.task.fixation().unwrap().paths,
        ocular_env::Paths::TABLE
    );
    let fast = TrainConfig::from_toml("[task]\nintegrator = \"rk4:2-3\"\n").unwrap();
    assert_eq!(
        fast.task.fixation().unwrap().integrator,
        ocular_env::Integrator::Rk4Paced { fewest: 2, most: 3 }
    );
    let mut bad = fast.clone();
    bad.task.integrator = "rk4:3-2".into();
    let err = bad.validate().unwrap_err().to_string();
    assert!(err.contains("task.integrator"), "{err}");
    // The saved configuration reads back with the same integrator.
    assert_eq!(TrainConfig::from_toml(&fast.to_toml()).unwrap(), fast);
}

#[test]
fn presets_parse_and_name_their_agent() {
    use ocular_rl::train::AgentKind;
    for kind in [AgentKind::Sac, AgentKind::Td3, AgentKind::DdpgPaper] {
        let c = TrainConfig::preset(kind);
        assert_eq!(c.agent, kind);
        c.validate().unwrap();
    }
    let sac = TrainConfig::preset(AgentKind::Sac);
    assert_eq!(sac.task.reward, ocular_env::RewardKind::Precision);
    assert_eq!(
        TrainConfig::preset(AgentKind::DdpgPaper),
        TrainConfig {
            episodes: 10_000,
            ..TrainConfig::default()
        }
    );
    assert!("ppo"
        .parse::<AgentKind>()
        .unwrap_err()
        .to_string()
        .contains("agent"));
}

#[test]
fn a_model_with_other_than_twelve_muscles_is_refused_before_the_run_starts() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../models/upat/UPAT_Eye_Model_Passive_Pulleys_v4.osim");
    let model = Arc::new(ocular_model::load_osim(&p).unwrap());
    let dir = tmp("upat-refused");
    let Err(err) = Trainer::start(small(), model, &dir) else {
        panic!("a 6-muscle model was accepted")
    };
    assert!(err.to_string().contains("has 6"), "{err}");
    assert!(!dir.join("log.jsonl").exists(), "nothing written");
}
