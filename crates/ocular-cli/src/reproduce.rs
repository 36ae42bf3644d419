//! `ocular reproduce`: the paper's pipeline for any learner — train, phase
//! 1 on every milestone, phase 2 on the final policy, and `report.md`
//! beside the paper's Table 2 (and the paper's own trained actor run in
//! ocular's plant), with the learning curve where the run recorded one.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use ocular_rl::eval::{self, Jitter, Table, Trace, PAPER_DEVIATION_DEG, PAPER_TABLE2};
use ocular_rl::train::{AgentKind, CurvePoint, TrainConfig};
use ocular_rl::Policy;

use crate::eval::{grid_phase, write_episode_activations, write_step_rewards};
use crate::figures::{self, Panel, Series};

/// Arguments of `ocular reproduce`.
#[derive(clap::Args)]
pub struct Args {
    /// A few minutes' version: 5 episodes per grid cell, and 550 training
    /// episodes for SAC and TD3 (about 4.5 minutes of training on 2 cores),
    /// 60 for the paper's DDPG.
    #[arg(long)]
    pub quick: bool,
    /// Learner: sac (default: ocular's best, on the precision task), td3, or
    /// ddpg-paper (the paper's DDPG on the paper's task, as the paper ran
    /// it). Its preset is the training configuration unless --config is given.
    #[arg(long)]
    pub agent: Option<String>,
    /// Training episodes (default: the preset's: 3000 for SAC and TD3,
    /// 10000 for the paper's DDPG; see --quick).
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Episodes per grid cell in phase 2 (default: 50; 5 with --quick).
    #[arg(long)]
    pub episodes_per_cell: Option<usize>,
    /// Seed of training and evaluation.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Training configuration (TOML), as for `ocular train`.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output directory: train/, phase1/, phase2/, paper_actor/, report.md.
    #[arg(long)]
    pub out: PathBuf,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

fn paper_row(dy: f64, dz: f64) -> Option<[f64; 10]> {
    PAPER_TABLE2
        .iter()
        .find(|r| {
            if dy.is_nan() {
                r[0].is_nan()
            } else {
                (r[0] - dy).abs() < 1e-9 && (r[1] - dz).abs() < 1e-9
            }
        })
        .copied()
}

fn side_by_side(ours: &Table, theirs: &Table) -> String {
    let mut s = String::from(
        "| dy, dz (m) | R mean (cm): ocular / paper actor / paper | L mean (cm): ocular / paper actor / paper | R std | L std | deviation (°): ocular / paper actor |\n|---|---|---|---|---|---|\n",
    );
    for (c, t) in ours
        .cells
        .iter()
        .chain(std::iter::once(&ours.overall))
        .zip(theirs.cells.iter().chain(std::iter::once(&theirs.overall)))
    {
        let p = paper_row(c.dy, c.dz).unwrap_or([f64::NAN; 10]);
        let label = if c.dy.is_nan() {
            "**overall**".to_string()
        } else {
            format!("{:+.1}, {:+.1}", c.dy, c.dz)
        };
        let _ = writeln!(
            s,
            "| {label} | {:.1} / {:.1} / {:.1} | {:.1} / {:.1} / {:.1} | {:.1} / {:.1} / {:.1} | {:.1} / {:.1} / {:.1} | {:.2} ± {:.2} / {:.2} ± {:.2} |",
            c.r_mean_cm,
            t.r_mean_cm,
            p[2],
            c.l_mean_cm,
            t.l_mean_cm,
            p[3],
            c.r_std_cm,
            t.r_std_cm,
            p[8],
            c.l_std_cm,
            t.l_std_cm,
            p[9],
            c.dev_deg,
            c.dev_std_deg,
            t.dev_deg,
            t.dev_std_deg
        );
    }
    s
}

/// Draws `train/curve.jsonl` (grid deviation against wall-clock time and
/// against environment steps) into `learning_curve.png` beside `train/`;
/// returns the last point, or `None` when the run recorded no curve.
fn learning_curve(train_dir: &std::path::Path) -> Result<Option<CurvePoint>> {
    let Ok(text) = std::fs::read_to_string(train_dir.join("curve.jsonl")) else {
        return Ok(None);
    };
    let points: Vec<CurvePoint> = text
        .lines()
        .map(serde_json::from_str)
        .collect::<Result<_, _>>()?;
    let Some(last) = points.last().cloned() else {
        return Ok(None);
    };
    let panel = |x_label: &str, x: Vec<f64>| Panel {
        title: format!("grid deviation against {x_label}"),
        x_label: x_label.into(),
        y_label: "mean deviation (°)".into(),
        series: vec![
            Series::line(
                "mean",
                x.clone(),
                points.iter().map(|p| p.grid_deg).collect(),
            ),
            Series::line(
                "worst cell",
                x,
                points.iter().map(|p| p.worst_cell_deg).collect(),
            ),
        ],
        y_range: None,
    };
    let out = train_dir
        .parent()
        .unwrap_or(train_dir)
        .join("learning_curve.png");
    figures::grid(
        &out,
        "Learning curve",
        &[
            panel(
                "training time (s)",
                points.iter().map(|p| p.wall_s).collect(),
            ),
            panel(
                "environment steps",
                points.iter().map(|p| p.env_steps as f64).collect(),
            ),
        ],
        1,
        2,
    )?;
    Ok(Some(last))
}

/// Runs the subcommand.
pub fn run(a: &Args) -> Result<()> {
    let t_all = Instant::now();
    let model = Arc::new(crate::load_model(None, &[])?);
    let agent = a
        .agent
        .as_deref()
        .map(str::parse::<AgentKind>)
        .transpose()?
        // Without a file, the best learner's preset.
        .or(a.config.is_none().then_some(AgentKind::Sac));
    let mut config = TrainConfig::choose(a.config.as_deref(), agent)?;
    let quick_episodes = match config.agent {
        AgentKind::DdpgPaper => 60,
        AgentKind::Sac | AgentKind::Td3 => 550,
    };
    let episodes = a.episodes.unwrap_or(if a.quick {
        quick_episodes
    } else {
        config.episodes
    });
    let per_cell = a.episodes_per_cell.unwrap_or(if a.quick { 5 } else { 50 });
    if per_cell == 0 || episodes == 0 {
        anyhow::bail!("--episodes and --episodes-per-cell must be at least 1");
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let train_dir = a.out.join("train");
    let config_path = a.out.join("train-config.toml");
    config.episodes = episodes;
    config.seed = a.seed;
    std::fs::write(&config_path, config.to_toml())?;

    // Training (resumed if a previous reproduce was interrupted).
    let t0 = Instant::now();
    let train_args = crate::train::Args {
        num_envs: None,
        paths: None,
        integrator: None,
        motor_noise: None,
        variant: Vec::new(),
        precision: None,
        agent: None,
        task: None,
        observation: None,
        reward: None,
        eval_every: None,
        minutes: None,
        config: (!train_dir.join("checkpoint").exists()).then(|| config_path.clone()),
        episodes: Some(episodes),
        seed: None,
        out: train_dir.clone(),
        resume: train_dir.join("checkpoint").exists(),
        model: None,
        quiet: a.quiet,
    };
    let trainer = crate::train::run(&train_args)?;
    let train_s = t0.elapsed().as_secs_f64();
    let milestones = trainer.milestones().to_vec();
    drop(trainer);

    // Phase 1: every milestone over 10 random episodes.
    let p1 = a.out.join("phase1");
    std::fs::create_dir_all(&p1)?;
    let mut p1_rows = Vec::new();
    let mut p1_traces: Vec<(String, Vec<Trace>)> = Vec::new();
    for m in &milestones {
        let policy = Policy::load(train_dir.join(&m.file).to_str().unwrap_or_default())?;
        let traces = eval::random_returns(&model, &policy, 10, 100, a.seed.wrapping_add(1))?;
        let r: Vec<f64> = traces.iter().map(Trace::total_reward).collect();
        let s = eval::summary(&r);
        p1_rows.push((m.index, m.episode, m.reward, s.mean, s.std));
        p1_traces.push((format!("milestone {}", m.index), traces));
    }
    let json = serde_json::json!(p1_rows
        .iter()
        .map(|(i, e, tr, m, s)| serde_json::json!({"milestone": i, "episode": e, "training_reward": tr, "mean": m, "std": s}))
        .collect::<Vec<_>>());
    std::fs::write(
        p1.join("milestones.json"),
        serde_json::to_string_pretty(&json)?,
    )?;
    let x: Vec<f64> = p1_rows.iter().map(|r| r.0 as f64).collect();
    figures::single(
        &p1.join("milestone_reward.png"),
        &Panel {
            title: "Cumulative reward per milestone (10 random episodes, mean ± std)".into(),
            x_label: "milestone".into(),
            y_label: "cumulative reward".into(),
            series: vec![Series::band(
                "",
                x,
                p1_rows.iter().map(|r| r.3).collect(),
                p1_rows.iter().map(|r| r.4).collect(),
            )],
            y_range: None,
        },
        (900, 500),
    )?;
    let last: Vec<(String, &[Trace])> = p1_traces
        .iter()
        .rev()
        .take(2)
        .rev()
        .map(|(n, t)| (n.clone(), t.as_slice()))
        .collect();
    write_step_rewards(&p1.join("last_milestones_step_reward.png"), &last)?;
    if let Some((name, t)) = p1_traces.last() {
        let k = t.len().min(2) - 1;
        write_episode_activations(
            &p1.join("activations_last_milestone.png"),
            &t[k],
            &format!("{name}, episode {}", k + 1),
        )?;
    }

    // Phase 2: the final policy, and the paper's trained actor, on the grid.
    let ours = Policy::load(train_dir.to_str().unwrap_or_default())?;
    let table = grid_phase(
        &model,
        &ours,
        per_cell,
        Jitter::PAPER,
        20,
        a.seed,
        &a.out.join("phase2"),
    )?;
    let paper_actor = Policy::load("jeyerl:paper")?;
    let paper_table = grid_phase(
        &model,
        &paper_actor,
        per_cell,
        Jitter::PAPER,
        20,
        a.seed,
        &a.out.join("paper_actor"),
    )?;

    // The report.
    let mut r = String::new();
    let _ = writeln!(
        r,
        "# ocular reproduce{}\n",
        if a.quick { " --quick" } else { "" }
    );
    let what = match config.agent {
        AgentKind::DdpgPaper => "the paper's DDPG on the paper's task".to_string(),
        k => format!(
            "{} on the {} reward with the {} observation",
            k.to_string().to_uppercase(),
            config.task.reward,
            config.task.observation
        ),
    };
    let _ = writeln!(
        r,
        "Iskander & Hossny, *An ocular biomechanics environment for reinforcement learning*: the binocular fixation task, {what}, trained and evaluated in ocular's native plant.\n"
    );
    let _ = writeln!(
        r,
        "- training: {episodes} episodes (paper: 10 000), seed {}, {:.0} s ({:.1} env steps/s with one update per step); {} milestones (paper: 26); configuration in `train/config.toml`",
        a.seed,
        train_s,
        (episodes * config.task.max_steps) as f64 / train_s.max(1e-9),
        milestones.len()
    );
    let _ = writeln!(
        r,
        "- phase 2: {per_cell} episodes per grid cell (paper: 50), paper code's target jitter, first 20 steps discarded; population std"
    );
    let _ = writeln!(
        r,
        "- total wall time {:.0} s\n",
        t_all.elapsed().as_secs_f64()
    );
    let _ = writeln!(r, "## Phase 2: Table 2\n");
    let _ = writeln!(
        r,
        "Overall deviation: **ocular-trained {:.2}° ± {:.2}°**; the paper's trained actor in ocular's plant {:.2}° ± {:.2}°; the paper reports {:.1}° ± {:.2}° (6.1 ± 2.2 cm).\n",
        table.overall.dev_deg,
        table.overall.dev_std_deg,
        paper_table.overall.dev_deg,
        paper_table.overall.dev_std_deg,
        PAPER_DEVIATION_DEG.0,
        PAPER_DEVIATION_DEG.1
    );
    let _ = writeln!(r, "Distances in cm: this run's policy / the paper's trained actor (`jeyerl:paper`) in ocular's plant / the paper's Table 2.\n");
    r.push_str(&side_by_side(&table, &paper_table));
    let _ = writeln!(
        r,
        "\nThis run's policy in full (`phase2/table.json`, `.csv`, `.md`):\n"
    );
    r.push_str(&table.markdown());
    let _ = writeln!(r, "\n![distance](phase2/grid_distance.png)\n\n![right activations](phase2/grid_activations_right.png)\n\n![left activations](phase2/grid_activations_left.png)\n");
    if let Some(c) = learning_curve(&train_dir)? {
        let _ = writeln!(
            r,
            "## Learning curve\n\nThe deterministic policy on the grid (one episode per cell, no jitter, after step 20) during training: {:.2}° after {:.0} s ({} steps).\n\n![learning curve](learning_curve.png)\n",
            c.grid_deg, c.wall_s, c.env_steps
        );
    }
    let _ = writeln!(r, "## Phase 1: milestones\n\n| milestone | episode | training reward | phase-1 reward (mean ± std, 10 episodes) |\n|---|---|---|---|");
    for (i, e, tr, m, s) in &p1_rows {
        let _ = writeln!(r, "| {i} | {e} | {tr:.1} | {m:.1} ± {s:.1} |");
    }
    let _ = writeln!(r, "\n![milestone reward](phase1/milestone_reward.png)\n\n![last two milestones](phase1/last_milestones_step_reward.png)\n\n![activations](phase1/activations_last_milestone.png)\n");
    let _ = writeln!(r, "## The paper's trained actor in ocular's plant\n\n![distance](paper_actor/grid_distance.png)\n");
    std::fs::write(a.out.join("report.md"), &r)?;
    if !a.quiet {
        eprintln!(
            "ocular-trained {:.2}° ± {:.2}°, paper actor {:.2}° ± {:.2}°, paper {:.1}° ± {:.2}° -> {}",
            table.overall.dev_deg,
            table.overall.dev_std_deg,
            paper_table.overall.dev_deg,
            paper_table.overall.dev_std_deg,
            PAPER_DEVIATION_DEG.0,
            PAPER_DEVIATION_DEG.1,
            a.out.join("report.md").display()
        );
    }
    Ok(())
}
