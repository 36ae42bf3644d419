//! `ocular bench`: plant, environment and vector-environment speed.
//!
//! All three run the same RL-like load: 100-step episodes from rest, uniform
//! random excitations in [0, 1] held for 5 steps (a fixed xorshift stream).

use std::sync::Arc;
use std::time::Instant;

use anyhow::Result;
use ocular_env::{Env, EyeEnv, FixationConfig, VecEnv};
use ocular_rl::ddpg::{Ddpg, DdpgConfig, UpdateProfile};
use ocular_sim::load::{BenchLoad, XorShift64};
use ocular_sim::{step, Data};

/// Arguments of `ocular bench`.
#[derive(clap::Args)]
pub struct Args {
    /// Control steps to time (per measurement; the vector env runs this many per env).
    #[arg(long, default_value_t = 4000)]
    steps: usize,
    /// Integrator spec (tsit5:TOL, dp5:TOL, rk4:N, rk4:M-N, rk3:N),
    /// "default" (the simulator's, tsit5:1e-4) or "env" (the environment's,
    /// rk4:4: the fastest within the OpenSim limits with tabulated paths).
    #[arg(long, default_value = "env")]
    integrator: String,
    /// Muscle paths: exact, table or table:N (see `simulate --help`), or
    /// "env" (the environment's: table).
    #[arg(long, default_value = "env")]
    paths: String,
    /// Threads for the vector env (0: all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Environments in the vector env (0: twice the threads).
    #[arg(long, default_value_t = 0)]
    envs: usize,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
    /// Also time the DDPG learner at the paper's sizes: updates/s and whole
    /// training steps/s (act + env step + store + update), over this many updates.
    #[arg(long, default_value_t = 0)]
    agent: usize,
    /// Number format of the learner's critic products with --agent: f32 or
    /// bf16 (AMX-BF16 CPUs only).
    #[arg(long, default_value = "f32")]
    precision: String,
    /// Clinical variant of the model, repeatable, applied in order:
    /// weaken:MUSCLE:FACTOR, palsy:MUSCLE, cn3|cn4|cn6:right|left,
    /// resect:MUSCLE:MM, recess:MUSCLE:MM (see `ocular model --help`).
    #[arg(long = "variant", value_name = "SPEC")]
    pub variant: Vec<String>,
}

/// DDPG speed at the paper's network sizes: (updates/s, training steps/s, profile).
fn agent_bench(
    model: &Arc<ocular_model::Model>,
    n: usize,
    precision: ocular_rl::mlp::Precision,
) -> Result<(f64, f64, UpdateProfile)> {
    ocular_rl::flush_denormals();
    let config = DdpgConfig {
        precision,
        ..DdpgConfig::default()
    };
    let mut agent = Ddpg::new(config, 0)?;
    let mut acts = Actions::new(1, 12);
    let mut env = EyeEnv::new(model.clone(), FixationConfig::default())?;
    let (mut obs, _) = env.reset(Some(0), None)?;
    // Fill the buffer with 1000 transitions, as a run has after 10 episodes.
    for _ in 0..1000 {
        let a = acts.next().to_vec();
        let s = env.step(&a)?;
        agent.observe(&obs, &a, s.reward as f32, &s.obs, s.terminated);
        obs = if s.truncated {
            env.reset(None, None)?.0
        } else {
            s.obs
        };
    }
    for _ in 0..20 {
        agent.update();
    }
    let before = agent.profile();
    let t0 = Instant::now();
    for _ in 0..n {
        agent.update();
    }
    let updates = n as f64 / t0.elapsed().as_secs_f64();
    let after = agent.profile();
    let profile = after.since(&before, n as f64);
    let t0 = Instant::now();
    for _ in 0..n {
        let a = agent.act(&obs, true)?;
        let s = env.step(&a)?;
        agent.observe(&obs, &a, s.reward as f32, &s.obs, s.terminated);
        agent.update();
        obs = if s.truncated {
            env.reset(None, None)?.0
        } else {
            s.obs
        };
    }
    let steps = n as f64 / t0.elapsed().as_secs_f64();
    Ok((updates, steps, profile))
}

/// The benchmark's action stream: the bench load ([`BenchLoad`]) as actions.
struct Actions {
    load: BenchLoad,
    current: Vec<f32>,
}

impl Actions {
    fn new(seed: u64, n: usize) -> Self {
        Self {
            load: BenchLoad::new(XorShift64::episode(seed), n, 0.05),
            current: vec![0.05; n],
        }
    }

    fn next(&mut self) -> &[f32] {
        for (a, &e) in self.current.iter_mut().zip(self.load.next_step()) {
            *a = e as f32;
        }
        &self.current
    }
}

/// Runs the subcommand.
pub fn run(a: &Args) -> Result<()> {
    let model = Arc::new(crate::load_model(None, &a.variant)?);
    let env = ocular_env::FixationConfig::default();
    let setup = crate::PlantSetup {
        integrator: if a.integrator == "env" {
            env.integrator
        } else {
            crate::parse_integrator(&a.integrator)?
        },
        paths: if a.paths == "env" {
            env.paths
        } else {
            a.paths.parse()?
        },
    };
    let integrator = setup.integrator;
    let n = model.muscles.len();
    let mut tabulated = 0u64;
    // Built (and cached) before the clock starts.
    setup.paths.table(&model)?;
    let cpu_before = cpu_times();

    // Bare plant.
    let mut d = Data::new(&model);
    let mut acts = Actions::new(0, n);
    let mut evals = 0.0;
    let mut u = vec![0.0; n];
    let t0 = Instant::now();
    for k in 0..a.steps {
        if k % 100 == 0 {
            evals += d.evaluations;
            tabulated += d.tabulated_paths;
            d = Data::new(&model);
            setup.apply(&model, &mut d)?;
        }
        for (x, y) in u.iter_mut().zip(acts.next()) {
            *x = *y as f64;
        }
        d.set_excitations(&model, &u)?;
        step(&model, &mut d)?;
    }
    let plant = a.steps as f64 / t0.elapsed().as_secs_f64();
    evals += d.evaluations;
    tabulated += d.tabulated_paths;
    let per_step = evals / a.steps as f64;
    let tabulated_share = tabulated as f64 / (evals * n as f64);

    // One environment.
    let cfg = FixationConfig {
        integrator,
        paths: setup.paths,
        ..Default::default()
    };
    let mut env = EyeEnv::new(model.clone(), cfg.clone())?;
    let mut acts = Actions::new(0, n);
    env.reset(Some(0), None)?;
    let t0 = Instant::now();
    for _ in 0..a.steps {
        let s = env.step(acts.next())?;
        if s.truncated || s.terminated {
            env.reset(None, None)?;
        }
    }
    let env_rate = a.steps as f64 / t0.elapsed().as_secs_f64();

    // Vector environment on all threads, and the same on one thread, timed
    // in alternating blocks so that drift in the machine's speed cancels
    // from their ratio (the scaling).
    let probe = VecEnv::new(model.clone(), cfg.clone(), 1, a.threads)?;
    let threads = probe.threads();
    let envs = if a.envs == 0 { 2 * threads } else { a.envs };
    let mut runs = Vec::new();
    for t in [threads, 1] {
        let mut venv = VecEnv::new(model.clone(), cfg.clone(), envs, t)?;
        venv.reset(Some(0))?;
        let streams: Vec<Actions> = (0..envs).map(|i| Actions::new(i as u64, n)).collect();
        runs.push((venv, streams, 0.0f64));
    }
    let mut batch = vec![0.0f32; envs * n];
    let blocks = 8;
    for _ in 0..blocks {
        for (venv, streams, secs) in runs.iter_mut() {
            let t0 = Instant::now();
            for _ in 0..a.steps.div_ceil(blocks) {
                for (row, s) in batch.chunks_mut(n).zip(streams.iter_mut()) {
                    row.copy_from_slice(s.next());
                }
                venv.step(&batch)?;
            }
            *secs += t0.elapsed().as_secs_f64();
        }
    }
    let done = (a.steps.div_ceil(blocks) * blocks * envs) as f64;
    let vec_rate = done / runs[0].2;
    let scaling = runs[1].2 / runs[0].2;

    let agent = if a.agent > 0 {
        Some(agent_bench(
            &model,
            a.agent,
            crate::parse_precision(&a.precision)?,
        )?)
    } else {
        None
    };

    let stolen = match (cpu_before, cpu_times()) {
        (Some(b), Some(e)) => stolen_share(&b, &e),
        _ => None,
    };

    if a.json {
        let agent_json = agent.map_or(String::new(), |(u, s, p)| {
            format!(
                ", \"ddpg_updates_per_s\": {u:.2}, \"train_steps_per_s\": {s:.2}, \"paper_run_hours\": {:.2}, \"precision\": \"{}\", \"update_ms\": {{{}}}",
                1e6 / s / 3600.0,
                a.precision,
                p.phases()
                    .iter()
                    .map(|(k, v)| format!("\"{k}\": {:.3}", v * 1e3))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        });
        println!(
            "{{\"plant_steps_per_s\": {plant:.1}, \"env_steps_per_s\": {env_rate:.1}, \"vec_env_steps_per_s\": {vec_rate:.1}, \"threads\": {threads}, \"vec_envs\": {envs}, \"vec_env_scaling\": {scaling:.3}, \"evaluations_per_step\": {per_step:.2}, \"integrator\": \"{}\", \"paths\": \"{}\", \"tabulated_share\": {tabulated_share:.4}, \"stolen_share\": {}{agent_json}}}",
            setup.integrator,
            setup.paths,
            stolen.map_or("null".to_string(), |v| format!("{v:.4}"))
        );
    } else {
        println!(
            "integrator {} ({per_step:.1} plant evaluations per 10 ms step), paths {} ({:.1} % of path evaluations from the table)",
            setup.integrator,
            setup.paths,
            100.0 * tabulated_share
        );
        if let Some(v) = stolen {
            println!(
                "cpu time stolen by the hypervisor during the bench: {:.1} % (/proc/stat)",
                100.0 * v
            );
        }
        println!("plant:      {plant:>9.0} control steps/s (one thread)");
        println!(
            "env:        {env_rate:>9.0} env steps/s (one thread; {:.1} % of the plant)",
            100.0 * env_rate / plant
        );
        println!(
            "vector env: {vec_rate:>9.0} env steps/s ({envs} envs on {threads} threads; {scaling:.2}× the same on one thread, {:.2}× one env)",
            vec_rate / env_rate
        );
        if let Some((u, s, p)) = agent {
            println!(
                "ddpg:       {u:>9.1} updates/s (paper sizes, batch 64, {} learner threads, {} products); ms per update: {}",
                DdpgConfig::default().threads,
                a.precision,
                p.phases()
                    .iter()
                    .map(|(k, v)| format!("{k} {:.2}", v * 1e3))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
            println!(
                "training:   {s:>9.1} steps/s (act + env step + update): the paper's 10^6 steps take {:.1} h",
                1e6 / s / 3600.0
            );
        }
    }
    Ok(())
}

/// The machine's cumulative CPU times (user, nice, system, idle, iowait, irq,
/// softirq, steal) from Linux's `/proc/stat`; `None` elsewhere.
fn cpu_times() -> Option<[u64; 8]> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let line = stat.lines().next()?.strip_prefix("cpu ")?;
    let mut out = [0u64; 8];
    let mut fields = line.split_whitespace();
    for v in out.iter_mut() {
        *v = fields.next()?.parse().ok()?;
    }
    Some(out)
}

/// Share of CPU time the hypervisor gave to other guests between two
/// [`cpu_times`] readings: on a shared VM, the figures of a bench with a
/// large share are not the machine's.
fn stolen_share(before: &[u64; 8], after: &[u64; 8]) -> Option<f64> {
    let total: u64 = after
        .iter()
        .zip(before)
        .map(|(a, b)| a.saturating_sub(*b))
        .sum();
    (total > 0).then(|| after[7].saturating_sub(before[7]) as f64 / total as f64)
}
