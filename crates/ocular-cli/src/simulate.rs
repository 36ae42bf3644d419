//! `ocular simulate`: excitations CSV in, trajectory CSV out.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use ocular_model::Model;
use ocular_sim::{step_for, Data, CONTROL_STEP};

/// Arguments of `ocular simulate`.
#[derive(clap::Args)]
pub struct Args {
    /// Excitations CSV: a header of muscle names (rLR … lIO), one row per
    /// 10 ms control step, values in [0, 1] held over the step.
    #[arg(long)]
    excitations: PathBuf,
    /// Model file (.osim, OpenSim 3.x or 4.x); default: the paper's model,
    /// embedded. Its controllers (ControllerSet) are ignored with a warning:
    /// the excitations replace them.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Clinical variant of the model, repeatable, applied in order:
    /// weaken:MUSCLE:FACTOR, palsy:MUSCLE, cn3|cn4|cn6:right|left,
    /// resect:MUSCLE:MM, recess:MUSCLE:MM (see `ocular model --help`).
    #[arg(long = "variant", value_name = "SPEC")]
    pub variant: Vec<String>,
    /// Output CSV (written only if the whole run succeeds).
    #[arg(long)]
    out: PathBuf,
    /// Integrator: "default" (tsit5:1e-4), tsit5:TOL, dp5:TOL, rk4:N or rk3:N (N substeps per 10 ms, at most 1000), rk4:M-N (M to N by the eyes' speed); fixed steps hand an eye with elastic tendons to error control. Within the accuracy limits against OpenSim on the committed suite and the generated family (README, Which settings to choose; docs/validation.md): the default, exact or tabulated, and rk4:4 to rk4:6; rk4:3, rk4:2-3 and looser tolerances are faster but miss the limits after a pass near the Euler pole.
    #[arg(long, default_value = "default")]
    integrator: String,
    /// Muscle paths: "exact" (the geometry every evaluation, as OpenSim), or
    /// "table" / "table:N" (interpolated from a grid of N nodes per
    /// coordinate range sampled from the exact geometry, default N = 25;
    /// on the straight and the wrapped branch where wrapping starts or stops;
    /// exact where a cell straddles another change or the grid ends).
    #[arg(long, default_value = "exact")]
    paths: String,
    /// Start with elastic-tendon fibres in equilibrium (OpenSim's
    /// equilibrateMuscles, as osim-rl does at reset) instead of at
    /// default_fiber_length (initializeState); no effect on rigid tendons.
    #[arg(long)]
    equilibrate: bool,
    /// Write a row every K ms (K dividing 10: 1, 2, 5 or 10), with the same
    /// columns; the excitations are still held over each 10 ms step. Each
    /// K ms piece is integrated as its own interval (fixed-step
    /// integrators take their N substeps per piece), so the result stays
    /// within the integrator's accuracy of the 10 ms run, not bit for bit.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..=10))]
    sample_ms: u32,
}

/// Reads an excitation file into rows ordered as the model's muscles.
pub fn read_excitations(model: &Model, path: &Path) -> Result<Vec<Vec<f64>>> {
    let mut rd = csv::ReaderBuilder::new()
        .has_headers(true)
        .trim(csv::Trim::All)
        .flexible(true)
        .from_path(path)
        .with_context(|| format!("reading {}", path.display()))?;
    let header = rd.headers().context("reading the header")?.clone();
    let mut col_of = vec![usize::MAX; model.muscles.len()];
    for (c, name) in header.iter().enumerate() {
        let Some(i) = model.muscle_index(name) else {
            bail!(
                "{}:1: unknown muscle '{name}' (the model has {})",
                path.display(),
                model
                    .muscles
                    .iter()
                    .map(|m| m.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        };
        if col_of[i] != usize::MAX {
            bail!("{}:1: muscle '{name}' appears twice", path.display());
        }
        col_of[i] = c;
    }
    if let Some(i) = col_of.iter().position(|&c| c == usize::MAX) {
        bail!(
            "{}:1: no column for muscle '{}'",
            path.display(),
            model.muscles[i].name
        );
    }
    let mut rows = Vec::new();
    for (k, rec) in rd.records().enumerate() {
        let line = k + 2;
        let rec = rec.with_context(|| format!("{}:{line}: unreadable row", path.display()))?;
        if rec.len() != header.len() {
            bail!(
                "{}:{line}: {} values, expected {}",
                path.display(),
                rec.len(),
                header.len()
            );
        }
        let mut row = vec![0.0; model.muscles.len()];
        for (i, &c) in col_of.iter().enumerate() {
            let text = &rec[c];
            let v: f64 = text.parse().map_err(|_| {
                anyhow::anyhow!(
                    "{}:{line}: '{text}' for {} is not a number",
                    path.display(),
                    model.muscles[i].name
                )
            })?;
            if !v.is_finite() {
                bail!(
                    "{}:{line}: {} is {v}, not finite",
                    path.display(),
                    model.muscles[i].name
                );
            }
            if !(0.0..=1.0).contains(&v) {
                bail!(
                    "{}:{line}: {} = {v} is outside [0, 1]",
                    path.display(),
                    model.muscles[i].name
                );
            }
            row[i] = v;
        }
        rows.push(row);
    }
    if rows.is_empty() {
        bail!("{}: no excitation rows", path.display());
    }
    Ok(rows)
}

/// Column names of a trajectory CSV for `model`.
pub fn header(model: &Model) -> Vec<String> {
    ocular_sim::output::columns(model)
}

/// One trajectory row at the current state.
pub fn row(model: &Model, d: &mut Data) -> Vec<f64> {
    ocular_sim::output::row(model, d)
}

/// Runs the excitations from the default state and returns all rows.
pub fn simulate(model: &Model, d: &mut Data, rows: &[Vec<f64>]) -> Result<Vec<Vec<f64>>> {
    simulate_sampled(model, d, rows, 1)
}

/// [`simulate`] with a row every 10/`pieces` ms: each control step
/// integrated in `pieces` intervals.
pub fn simulate_sampled(
    model: &Model,
    d: &mut Data,
    rows: &[Vec<f64>],
    pieces: usize,
) -> Result<Vec<Vec<f64>>> {
    let pieces = pieces.max(1);
    let piece = CONTROL_STEP / pieces as f64;
    let mut out = Vec::with_capacity(1 + rows.len() * pieces);
    out.push(row(model, d));
    for (k, r) in rows.iter().enumerate() {
        d.set_excitations(model, r)
            .with_context(|| format!("excitation row {}", k + 2))?;
        for _ in 0..pieces {
            step_for(model, d, piece)
                .with_context(|| format!("step {} (t = {:.3} s)", k + 1, d.time))?;
            out.push(row(model, d));
        }
    }
    Ok(out)
}

/// Runs the subcommand.
pub fn run(a: &Args) -> Result<()> {
    let model = crate::load_model(a.model.as_deref(), &a.variant)?;
    let rows = read_excitations(&model, &a.excitations)?;
    let mut d = Data::new(&model);
    crate::PlantSetup::parse(&a.integrator, &a.paths)?.apply(&model, &mut d)?;
    if a.equilibrate {
        d.equilibrate_muscles(&model)?;
    }
    if 10 % a.sample_ms != 0 {
        bail!(
            "--sample-ms {}: must divide the 10 ms control step (1, 2, 5 or 10)",
            a.sample_ms
        );
    }
    let out = simulate_sampled(&model, &mut d, &rows, (10 / a.sample_ms) as usize)?;
    let tmp = a.out.with_extension("csv.partial");
    {
        let f =
            std::fs::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
        let mut w = std::io::BufWriter::new(f);
        writeln!(w, "{}", header(&model).join(","))?;
        for r in &out {
            let line: Vec<String> = r.iter().map(|v| format!("{v:.12e}")).collect();
            writeln!(w, "{}", line.join(","))?;
        }
        w.flush()?;
    }
    std::fs::rename(&tmp, &a.out).with_context(|| format!("writing {}", a.out.display()))?;
    eprintln!("{} steps -> {}", rows.len(), a.out.display());
    summary(&model, &out);
    Ok(())
}

/// One line per eye: final anatomical angles and peak gaze speed.
fn summary(model: &Model, rows: &[Vec<f64>]) {
    let h = header(model);
    for (eye, side) in [("right", "R"), ("left", "L")] {
        let col = |n: &str| h.iter().position(|x| x == n);
        let (Some(c), Some(p)) = (col(&format!("{side}Eye.x")), col(&format!("{side}POG.x")))
        else {
            continue;
        };
        let gaze = |r: &Vec<f64>| {
            glam::DVec3::new(r[p] - r[c], r[p + 1] - r[c + 1], r[p + 2] - r[c + 2]).normalize()
        };
        let mut peak: f64 = 0.0;
        for w in rows.windows(2) {
            let dt = w[1][0] - w[0][0];
            if dt > 0.0 {
                peak = peak.max(gaze(&w[0]).angle_between(gaze(&w[1])).to_degrees() / dt);
            }
        }
        let Some(last) = rows.last() else { continue };
        let g = gaze(last);
        // Azimuth to the subject's right (+z), elevation up (+y), degrees.
        let az = g.z.atan2(g.x).to_degrees();
        let el = g.y.asin().to_degrees();
        eprintln!(
            "{eye} eye: final gaze {az:+.1}° right, {el:+.1}° up; peak gaze speed {peak:.0}°/s"
        );
    }
}
