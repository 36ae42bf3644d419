//! `ocular eval`: the paper's test phases for one policy, with its table and figures.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, Result};
use ocular_model::Model;
use ocular_rl::eval::{self, Jitter, Table, Trace};
use ocular_rl::Policy;

use crate::figures::{self, Panel, Series};

/// Which test phase.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Protocol {
    /// Phase 2: the 3×3 grid of target offsets (the paper's Table 2).
    Grid,
    /// Phase 1: targets from the training distribution.
    Random,
    /// The Hess (Lancaster) chart: with each eye fixating the primary
    /// position and each field's eight positions in turn, the other eye's
    /// deviation (hess.json in degrees and prism dioptres, hess.png).
    Hess,
}

/// Arguments of `ocular eval`.
#[derive(clap::Args)]
pub struct Args {
    /// Policy: an ocular actor file or training run directory,
    /// `jeyerl:FILE.safetensors` or `jeyerl:paper` (the paper's trained actor).
    #[arg(long)]
    pub policy: String,
    /// Task: fixation (the paper's test phases, --protocol), or saccade,
    /// pursuit or vergence: --episodes episodes of the moving target,
    /// recorded every millisecond, with the eye-movement metrics of `ocular
    /// analyze` (saccades.json, listing.json, hering.json, pursuit.json,
    /// vergence.json, summary.json, main_sequence.png, listing.png,
    /// pursuit.png), the task's accuracy (task.json) and the first
    /// episode's trajectory.csv.
    #[arg(long, default_value = "fixation")]
    pub task: String,
    /// Signal-dependent motor noise of the moving-target tasks (as `train
    /// --motor-noise`); default 0.
    #[arg(long, value_name = "K", default_value_t = 0.0)]
    pub motor_noise: f64,
    /// Test phase of the fixation task.
    #[arg(long, value_enum, default_value = "grid")]
    pub protocol: Protocol,
    /// Fields of the Hess chart, deg (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "15,30")]
    pub hess_fields: Vec<f64>,
    /// The Hess screen's distance from the eyes, m.
    #[arg(long, default_value_t = 1.0)]
    pub hess_distance_m: f64,
    /// Episodes per grid cell (grid protocol).
    #[arg(long, default_value_t = 50)]
    pub episodes_per_cell: usize,
    /// Episodes (random protocol, and the moving-target tasks).
    #[arg(long, default_value_t = 10)]
    pub episodes: usize,
    /// Target exactly at the cell (no jitter); default: the paper code's
    /// jitter, x ∈ [0.99, 1.01] m and ±0.01 m in y and z.
    #[arg(long)]
    pub no_jitter: bool,
    /// Steps discarded at the start of each episode for the statistics.
    #[arg(long, default_value_t = 20)]
    pub discard: usize,
    /// Seed of the targets.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Model file (.osim); default: the embedded paper model. Its controllers
    /// (ControllerSet) are ignored with a warning: ocular drives the muscles.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Clinical variant of the model, repeatable, applied in order:
    /// weaken:MUSCLE:FACTOR, palsy:MUSCLE, cn3|cn4|cn6:right|left,
    /// resect:MUSCLE:MM, recess:MUSCLE:MM (see `ocular model --help`).
    #[arg(long = "variant", value_name = "SPEC")]
    pub variant: Vec<String>,
}

const MUSCLES: [&str; 6] = ["LR", "MR", "SR", "IR", "SO", "IO"];
const STEP_S: f64 = 0.01;

/// Mean and population std across traces of a per-step quantity.
fn across(traces: &[Trace], f: impl Fn(&Trace, usize) -> f64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let n = traces.iter().map(|t| t.reward.len()).min().unwrap_or(0);
    let mut mean = Vec::with_capacity(n);
    let mut std = Vec::with_capacity(n);
    for k in 0..n {
        let v: Vec<f64> = traces.iter().map(|t| f(t, k)).collect();
        let s = eval::summary(&v);
        mean.push(s.mean);
        std.push(s.std);
    }
    let t = (1..=n).map(|k| k as f64 * STEP_S).collect();
    (t, mean, std)
}

fn cell_title(dy: f64, dz: f64) -> String {
    format!("dy {dy:+.1} m, dz {dz:+.1} m")
}

/// Grid cells in figure order: rows from up (dy +0.1) to down, columns from
/// left (dz −0.1) to right.
fn figure_order(cells: &[([f64; 2], Vec<Trace>)]) -> Vec<&([f64; 2], Vec<Trace>)> {
    let mut v: Vec<_> = cells.iter().collect();
    v.sort_by(|a, b| b.0[0].total_cmp(&a.0[0]).then(a.0[1].total_cmp(&b.0[1])));
    v
}

/// Activations of one eye (0 right, 1 left) during one episode.
pub fn activation_panel(t: &Trace, eye: usize, title: &str) -> Panel {
    let x: Vec<f64> = (1..=t.activation.len())
        .map(|k| k as f64 * STEP_S)
        .collect();
    Panel {
        title: title.into(),
        x_label: "time (s)".into(),
        y_label: "activation".into(),
        series: MUSCLES
            .iter()
            .enumerate()
            .map(|(m, name)| {
                Series::line(
                    name,
                    x.clone(),
                    t.activation.iter().map(|a| a[6 * eye + m]).collect(),
                )
            })
            .collect(),
        y_range: Some((0.0, 1.0)),
    }
}

/// Writes the activation figure of one episode (right and left eye).
pub fn write_episode_activations(path: &Path, t: &Trace, what: &str) -> Result<()> {
    let side = |e: usize| {
        activation_panel(
            t,
            e,
            &format!(
                "{} eye, {what}: target at ({:.2}, {:.3}, {:+.3}) m in ground",
                ["right", "left"][e],
                t.target[0],
                t.target[1],
                t.target[2]
            ),
        )
    };
    figures::grid(
        path,
        "Muscle activations during one episode",
        &[side(0), side(1)],
        1,
        2,
    )
}

/// Writes table.json/.csv/.md and the grid figures into `dir`.
pub fn write_grid(dir: &Path, cells: &[([f64; 2], Vec<Trace>)], table: &Table) -> Result<()> {
    std::fs::write(dir.join("table.json"), table.json())?;
    std::fs::write(dir.join("table.csv"), table.csv())?;
    std::fs::write(dir.join("table.md"), table.markdown())?;
    let ordered = figure_order(cells);
    let dist: Vec<Panel> = ordered
        .iter()
        .map(|([dy, dz], t)| {
            let (x, r, rs) = across(t, |t, k| 100.0 * t.distance_m[k][0]);
            let (_, l, ls) = across(t, |t, k| 100.0 * t.distance_m[k][1]);
            Panel {
                title: cell_title(*dy, *dz),
                x_label: "time (s)".into(),
                y_label: "PoG-target distance (cm)".into(),
                series: vec![
                    Series::band("right", x.clone(), r, rs),
                    Series::band("left", x, l, ls),
                ],
                y_range: None,
            }
        })
        .collect();
    figures::grid(
        &dir.join("grid_distance.png"),
        "PoG-target distance per target offset (mean ± std over episodes)",
        &dist,
        3,
        3,
    )?;
    for (eye, name) in ["right", "left"].iter().enumerate() {
        let panels: Vec<Panel> = ordered
            .iter()
            .map(|([dy, dz], t)| Panel {
                title: cell_title(*dy, *dz),
                x_label: "time (s)".into(),
                y_label: "activation".into(),
                series: MUSCLES
                    .iter()
                    .enumerate()
                    .map(|(m, mname)| {
                        let (x, mu, sd) = across(t, |t, k| t.activation[k][6 * eye + m]);
                        Series::band(mname, x, mu, sd)
                    })
                    .collect(),
                y_range: Some((0.0, 1.0)),
            })
            .collect();
        figures::grid(
            &dir.join(format!("grid_activations_{name}.png")),
            &format!("{name} eye muscle activations per target offset (mean ± std)"),
            &panels,
            3,
            3,
        )?;
    }
    if let Some(t) = cells
        .iter()
        .find(|(c, _)| c[0] == 0.0 && c[1] == 0.0)
        .and_then(|(_, t)| t.first())
    {
        write_episode_activations(&dir.join("activations_episode.png"), t, "centre cell")?;
    }
    Ok(())
}

/// Per-step reward (mean ± std over episodes) of named trace sets.
pub fn write_step_rewards(path: &Path, sets: &[(String, &[Trace])]) -> Result<()> {
    let series = sets
        .iter()
        .map(|(name, t)| {
            let (x, m, s) = across(t, |t, k| t.reward[k]);
            Series::band(name, x, m, s)
        })
        .collect();
    figures::single(
        path,
        &Panel {
            title: "Reward per step (mean ± std over episodes)".into(),
            x_label: "time (s)".into(),
            y_label: "reward".into(),
            series,
            y_range: None,
        },
        (900, 500),
    )
}

/// Runs phase 2 for a policy and writes its outputs; returns the table.
pub fn grid_phase(
    model: &Arc<Model>,
    policy: &Policy,
    per_cell: usize,
    jitter: Jitter,
    discard: usize,
    seed: u64,
    dir: &Path,
) -> Result<Table> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let cells = eval::grid(model, policy, per_cell, jitter, 100, seed)?;
    let table = eval::grid_table(&cells, discard);
    write_grid(dir, &cells, &table)?;
    Ok(table)
}

/// Runs the subcommand.
pub fn run(a: &Args) -> Result<()> {
    let model = Arc::new(crate::load_model(a.model.as_deref(), &a.variant)?);
    let policy = Policy::load(&a.policy).with_context(|| format!("loading policy {}", a.policy))?;
    let motion = crate::parse_task(&a.task)?;
    if motion == ocular_env::Motion::Fixed && a.motor_noise != 0.0 {
        anyhow::bail!("--motor-noise applies to the saccade, pursuit and vergence tasks");
    }
    if motion != ocular_env::Motion::Fixed && a.protocol != Protocol::Grid {
        anyhow::bail!("--protocol applies to the fixation task, not --task {motion}");
    }
    if a.variant.is_empty() {
        let config = std::path::Path::new(&a.policy).join("config.toml");
        if let Ok(c) = ocular_rl::train::TrainConfig::load(&config) {
            if !c.task.variants.is_empty() {
                eprintln!(
                    "warning: {} was trained with variants {}; this runs the model without them (repeat them with --variant)",
                    a.policy,
                    c.task.variants.join(" ")
                );
            }
        }
    }
    if motion != ocular_env::Motion::Fixed {
        if a.episodes == 0 {
            anyhow::bail!("--episodes must be at least 1");
        }
        let episodes =
            crate::movement::run(&model, &policy, motion, a.motor_noise, a.episodes, a.seed)?;
        let acc = crate::movement::write(&a.out, motion, &policy, &episodes)?;
        println!(
            "{motion}: deviation {:.3}° ± {:.3}° after {:.1} s from each target change, vergence error {:.3}°{}; main sequence (5–20°, ±25 %): {} of {} -> {}",
            acc.deviation_deg.mean,
            acc.deviation_deg.std,
            crate::movement::SETTLE_S,
            acc.vergence_error_deg.mean,
            acc.landing_error_deg.map_or(String::new(), |l| format!(
                ", landing error {:.3}° (max {:.3}°)",
                l.mean, l.max
            )),
            acc.main_sequence_5_20.0,
            acc.main_sequence_5_20.1,
            a.out.display()
        );
        return Ok(());
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    match a.protocol {
        Protocol::Grid => {
            if a.episodes_per_cell == 0 {
                anyhow::bail!("--episodes-per-cell must be at least 1");
            }
            let jitter = if a.no_jitter {
                Jitter::NONE
            } else {
                Jitter::PAPER
            };
            let t = grid_phase(
                &model,
                &policy,
                a.episodes_per_cell,
                jitter,
                a.discard,
                a.seed,
                &a.out,
            )?;
            println!("{}", t.markdown());
            println!(
                "overall deviation {:.2}° ± {:.2}° (paper: {:.1}° ± {:.2}°) -> {}",
                t.overall.dev_deg,
                t.overall.dev_std_deg,
                eval::PAPER_DEVIATION_DEG.0,
                eval::PAPER_DEVIATION_DEG.1,
                a.out.display()
            );
        }
        Protocol::Hess => {
            let healthy = Arc::new(crate::load_model(a.model.as_deref(), &[])?);
            let t0 = std::time::Instant::now();
            let chart = crate::hess::run(
                &healthy,
                &model,
                &policy,
                &a.policy,
                &a.variant,
                &a.hess_fields,
                a.hess_distance_m,
                &a.out,
            )?;
            for fixing in [crate::hess::Side::Right, crate::hess::Side::Left] {
                if let Some(p) = chart.primary(fixing) {
                    println!(
                        "primary position, {} eye fixating: other eye {:+.2}° {:+.2}° ({:+.1} PD, {:+.1} PD): {}",
                        if fixing == crate::hess::Side::Right { "right" } else { "left" },
                        p.deviation_deg[0],
                        p.deviation_deg[1],
                        p.deviation_pd[0],
                        p.deviation_pd[1],
                        p.reading
                    );
                }
            }
            println!(
                "Hess chart in {:.1} s -> {}",
                t0.elapsed().as_secs_f64(),
                a.out.display()
            );
        }
        Protocol::Random => {
            if a.episodes == 0 {
                anyhow::bail!("--episodes must be at least 1");
            }
            let traces = eval::random_returns(&model, &policy, a.episodes, 100, a.seed)?;
            let returns: Vec<f64> = traces.iter().map(Trace::total_reward).collect();
            let s = eval::summary(&returns);
            // Each episode's mean deviation of both eyes after step 20, as the grid's.
            let deviation: Vec<f64> = traces
                .iter()
                .map(|t| {
                    let after: Vec<f64> = t
                        .deviation_deg
                        .iter()
                        .skip(20)
                        .flat_map(|d| [d[0], d[1]])
                        .collect();
                    after.iter().sum::<f64>() / after.len().max(1) as f64
                })
                .collect();
            let d = eval::summary(&deviation);
            let json = serde_json::json!({
                "policy": policy.source,
                "episodes": returns.len(),
                "returns": returns,
                "mean": s.mean,
                "std": s.std,
                "deviation_deg": deviation,
                "deviation_mean_deg": d.mean,
                "deviation_std_deg": d.std,
                "targets": traces.iter().map(|t| t.target).collect::<Vec<_>>(),
            });
            std::fs::write(
                a.out.join("returns.json"),
                serde_json::to_string_pretty(&json)?,
            )?;
            write_step_rewards(
                &a.out.join("step_reward.png"),
                &[(policy.source.clone(), &traces)],
            )?;
            let k = traces.len().min(2) - 1;
            write_episode_activations(
                &a.out.join("activations_episode.png"),
                &traces[k],
                &format!("episode {}", k + 1),
            )?;
            println!(
                "return {:.2} ± {:.2}, deviation after step 20 {:.3}° ± {:.3}° over {} episodes -> {}",
                s.mean,
                s.std,
                d.mean,
                d.std,
                returns.len(),
                a.out.display()
            );
        }
    }
    Ok(())
}
