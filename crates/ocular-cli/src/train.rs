//! `ocular train`: a learner (the paper's DDPG, or SAC) on the fixation task.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use ocular_rl::train::{AgentKind, TrainConfig, Trainer};

/// Arguments of `ocular train`.
#[derive(clap::Args)]
pub struct Args {
    /// TOML configuration (top-level `agent`, `episodes`, `seed`,
    /// `checkpoint_every`, `num_envs`, `eval_every`; tables `[task]`,
    /// `[ddpg]`, `[sac]`, `[td3]`); omitted keys take their defaults (the
    /// paper's for the task and DDPG). Presets: `crates/ocular-rl/presets/`.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Learner: ddpg-paper (the paper's DDPG), sac or td3. Without --config
    /// the run starts from the learner's preset (crates/ocular-rl/presets/:
    /// SAC and TD3 on the precision task, DDPG on the paper's); with it,
    /// this overrides the file's `agent`.
    #[arg(long)]
    pub agent: Option<String>,
    /// Task: fixation (the paper's fixed target), saccade, pursuit or
    /// vergence (overrides `task.motion`, and sets `task.max_steps` to the
    /// task's episode: 100, 200, 300 and 200 steps).
    #[arg(long)]
    pub task: Option<String>,
    /// Observation: paper or egocentric (overrides `task.observation`).
    #[arg(long)]
    pub observation: Option<String>,
    /// Reward: paper, jeyerl or precision (overrides `task.reward`).
    #[arg(long)]
    pub reward: Option<String>,
    /// Evaluate on the 3×3 grid every this many episodes into curve.jsonl
    /// (overrides `eval_every`; 0: never).
    #[arg(long)]
    pub eval_every: Option<usize>,
    /// Stop after this many minutes of training (wall clock, checked after
    /// each round; a checkpoint is written). Speed-dependent, so a run cut
    /// by time is not reproducible to the step; the episode count is.
    #[arg(long)]
    pub minutes: Option<f64>,
    /// Episodes to train (overrides the config; paper: 10000).
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Seed (overrides the config).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Environments feeding the learner in lockstep (overrides the config's
    /// `num_envs`; paper: 1).
    #[arg(long)]
    pub num_envs: Option<usize>,
    /// Muscle paths: exact, table or table:N (overrides `task.paths`).
    #[arg(long)]
    pub paths: Option<String>,
    /// Plant integrator spec, e.g. rk4:2-3 (overrides `task.integrator`;
    /// see `simulate --help`).
    #[arg(long)]
    pub integrator: Option<String>,
    /// Signal-dependent motor noise: each step every excitation e becomes
    /// e·(1 + K·ξ), ξ ~ N(0, 1), clipped to [0, 1] (overrides
    /// `task.motor_noise`; default 0).
    #[arg(long, value_name = "K")]
    pub motor_noise: Option<f64>,
    /// Number format of the critic's matrix products: f32 or bf16 (AMX-BF16
    /// CPUs only; overrides `ddpg.precision`).
    #[arg(long)]
    pub precision: Option<String>,
    /// Output directory (log.jsonl, milestones/, checkpoint/, actor.safetensors).
    #[arg(long)]
    pub out: PathBuf,
    /// Continue the run in --out from its last checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Model file (.osim); default: the embedded paper model. Its controllers
    /// (ControllerSet) are ignored with a warning: ocular drives the muscles.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Clinical variant of the model, repeatable, applied in order after
    /// the config's `task.variants` (see `ocular model --help`); recorded
    /// in the run's config.toml.
    #[arg(long = "variant", value_name = "SPEC")]
    pub variant: Vec<String>,
    /// No progress bar (for logs).
    #[arg(long)]
    pub quiet: bool,
}

/// Runs the subcommand; returns the trainer at the end.
pub fn run(a: &Args) -> Result<Trainer> {
    ocular_rl::flush_denormals();
    let mut trainer = if a.resume {
        if a.config.is_some()
            || a.seed.is_some()
            || a.num_envs.is_some()
            || a.paths.is_some()
            || a.integrator.is_some()
            || a.precision.is_some()
            || a.agent.is_some()
            || a.observation.is_some()
            || a.reward.is_some()
            || a.eval_every.is_some()
            || a.task.is_some()
            || a.motor_noise.is_some()
            || !a.variant.is_empty()
        {
            anyhow::bail!(
                "--resume takes the run's own config.toml; drop --config, --seed, --num-envs, --paths, --integrator, --precision, --agent, --task, --observation, --reward, --motor-noise, --variant and --eval-every"
            );
        }
        let config = TrainConfig::load(&a.out.join("config.toml"))
            .with_context(|| format!("reading {}", a.out.join("config.toml").display()))?;
        let model = Arc::new(crate::load_model(
            a.model.as_deref(),
            &config.task.variants,
        )?);
        Trainer::resume(model, &a.out, a.episodes)
            .with_context(|| format!("resuming {}", a.out.display()))?
    } else {
        let agent = a
            .agent
            .as_deref()
            .map(str::parse::<AgentKind>)
            .transpose()?;
        let mut config = TrainConfig::choose(a.config.as_deref(), agent)?;
        if let Some(n) = a.episodes {
            config.episodes = n;
        }
        if let Some(s) = a.seed {
            config.seed = s;
        }
        if let Some(n) = a.num_envs {
            config.num_envs = n;
            if a.config.is_none() {
                // Keep the default cadence whole.
                config.checkpoint_every = config.checkpoint_every.div_ceil(n) * n;
            }
        }
        if let Some(p) = &a.paths {
            config.task.paths = p.clone();
        }
        if let Some(i) = &a.integrator {
            config.task.integrator = i.clone();
        }
        if let Some(k) = a.motor_noise {
            config.task.motor_noise = k;
        }
        if let Some(p) = &a.precision {
            config.ddpg.precision = crate::parse_precision(p)?;
        }
        if let Some(t) = &a.task {
            let motion = crate::parse_task(t)?;
            config.task.motion = motion;
            config.task.max_steps = ocular_env::FixationConfig::moving(motion).max_steps;
        }
        if let Some(o) = &a.observation {
            config.task.observation = o.parse()?;
        }
        if let Some(r) = &a.reward {
            config.task.reward = r.parse()?;
        }
        if let Some(n) = a.eval_every {
            config.eval_every = n;
        }
        config.task.variants.extend(a.variant.iter().cloned());
        let model = Arc::new(crate::load_model(
            a.model.as_deref(),
            &config.task.variants,
        )?);
        Trainer::start(config, model, &a.out)?
    };
    if !a.quiet {
        eprintln!(
            "# ocular train: configuration\n{}",
            trainer.config().to_toml()
        );
    }
    let total = trainer.config().episodes as u64;
    let bar = if a.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(total)
    };
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] ep {pos}/{len} {msg} ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_position(trainer.episodes_done() as u64);
    let budget_s = a.minutes.map(|m| m * 60.0);
    if budget_s.is_some_and(|b| b.is_nan() || b <= 0.0) {
        anyhow::bail!("--minutes must be positive");
    }
    let t0 = std::time::Instant::now();
    while !trainer.finished() {
        if budget_s.is_some_and(|b| t0.elapsed().as_secs_f64() >= b) {
            trainer.checkpoint()?;
            break;
        }
        let logs = trainer.run_round()?;
        let Some(log) = logs.last() else { continue };
        bar.set_position(trainer.episodes_done() as u64);
        bar.set_message(format!(
            "reward {:8.2} dev {:5.2}° {:6.0} steps/s milestones {}",
            log.reward,
            log.final_deviation_deg,
            log.steps_per_s,
            trainer.milestones().len()
        ));
    }
    bar.finish();
    if !a.quiet {
        eprintln!(
            "{} episodes, {} milestones -> {}",
            trainer.episodes_done(),
            trainer.milestones().len(),
            a.out.display()
        );
    }
    Ok(trainer)
}
