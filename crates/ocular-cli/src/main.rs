//! `ocular`: the command line of the ocular eye-plant simulator.

use anyhow::Result;
use clap::{Parser, Subcommand};
use ocular_cli::{
    analyze, bench, eval, model, render, reproduce, simulate, statics, train, validate,
};

#[derive(Parser)]
#[command(
    name = "ocular",
    version,
    about = "Binocular eye-plant simulator: the paper's OpenSim eye model (Millard muscles), natively"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Forward simulation of an excitation file, like OpenSim's Forward tool.
    Simulate(simulate::Args),
    /// Compare against OpenSim 4.6 reference trajectories (tests/golden).
    Validate(validate::Args),
    /// Measure plant, environment and vector-environment speed (and DDPG with --agent).
    Bench(bench::Args),
    /// Train an agent (SAC, TD3 or the paper's DDPG) on the fixation task.
    Train(train::Args),
    /// Evaluate a policy: the paper's grid (Table 2), random targets, or the saccade, pursuit and vergence tasks.
    Eval(eval::Args),
    /// Train, evaluate both phases and write report.md beside the paper's Table 2.
    Reproduce(reproduce::Args),
    /// Draw an episode as an animated GIF (or one frame as PNG).
    Render(render::Args),
    /// Static optimisation: the least-effort activations holding the gaze on a target.
    Statics(statics::Args),
    /// Eye-movement metrics of a trajectory: saccades and the main sequence, Listing's plane, Hering's law, pursuit, vergence.
    Analyze(analyze::Args),
    /// A model with clinical variants (palsies, weakness, resections, recessions): its muscles, or the edited .osim file.
    Model(model::Args),
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Simulate(a) => simulate::run(&a),
        Command::Validate(a) => validate::run(&a),
        Command::Bench(a) => bench::run(&a),
        Command::Render(a) => render::run(&a),
        Command::Train(a) => train::run(&a).map(|_| ()),
        Command::Eval(a) => eval::run(&a),
        Command::Reproduce(a) => reproduce::run(&a),
        Command::Statics(a) => statics::run(&a),
        Command::Analyze(a) => analyze::run(&a),
        Command::Model(a) => model::run(&a),
    }
}
