//! `ocular validate`: ocular against OpenSim 4.6 reference trajectories.
//!
//! For every `NAME.excitations.csv` beside a `NAME.opensim.csv` or
//! `NAME.opensim.csv.gz` (written by `tools/opensim_golden.py`), runs the
//! excitations from the default state and compares gaze direction (each
//! eye's line of sight, `Model::lines_of_sight`: the paper's PoG marker −
//! eye-centre marker, or a globe marker − the pivot), tendon forces and
//! globe orientations. A reference may hold only the columns compared (the
//! generated family does); each must be one of `ocular simulate`'s.
//! The model is the directory's `model.osim` when it has one (the
//! elastic-tendon variants, the UPAT model), else the embedded default model.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use ocular_model::Model;
use ocular_sim::Data;

use crate::PlantSetup;

use crate::simulate::{header, read_excitations, simulate};

/// Arguments of `ocular validate`.
#[derive(clap::Args)]
pub struct Args {
    /// Directory of golden pairs (NAME.excitations.csv beside
    /// NAME.opensim.csv or NAME.opensim.csv.gz); its subdirectories, the
    /// generated family and the elastic-tendon variants, are validated too.
    /// A directory of more than 25 pairs prints its 10 worst rows; every
    /// directory ends with its worst figures over whole sequences and before
    /// a pass within 10° of the Euler pole ("pole": that row).
    #[arg(long, default_value = "crates/ocular-sim/tests/golden")]
    golden: PathBuf,
    /// Integrator spec (see `simulate --help`).
    #[arg(long, default_value = "default")]
    integrator: String,
    /// Muscle paths: exact, table or table:N (see `simulate --help`).
    #[arg(long, default_value = "exact")]
    paths: String,
    /// Model file for GOLDEN alone [default: each directory's model.osim if
    /// present, else the embedded model; subdirectories are validated too].
    #[arg(long)]
    model: Option<PathBuf>,
    /// Clinical variant of the model, repeatable, applied in order
    /// (see `ocular model --help`) [default: each directory's variants.txt,
    /// one spec per line, if present].
    #[arg(long = "variant", value_name = "SPEC")]
    pub variant: Vec<String>,
}

/// The clinical variants a golden directory was made with: its
/// `variants.txt`, one spec per line, if any.
pub fn golden_variants(dir: &Path) -> Result<Vec<String>> {
    let p = dir.join("variants.txt");
    if !p.exists() {
        return Ok(Vec::new());
    }
    let text = std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
    Ok(text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(str::to_owned)
        .collect())
}

/// The model a golden directory was made with: its `model.osim`, if any.
pub fn golden_model_path(dir: &Path) -> Option<PathBuf> {
    let p = dir.join("model.osim");
    p.exists().then_some(p)
}

/// Agreement of one sequence.
#[derive(Debug, Clone)]
pub struct Agreement {
    /// Sequence name.
    pub name: String,
    /// Control steps.
    pub steps: usize,
    /// RMS gaze-direction error over both eyes and all rows, degrees.
    pub gaze_rms_deg: f64,
    /// Largest gaze-direction error, degrees.
    pub gaze_max_deg: f64,
    /// Largest tendon-force error as a fraction of F_max.
    pub tendon_max_frac: f64,
    /// Largest rotation between ocular's and OpenSim's orientation of a globe
    /// (torsion included, which gaze does not see), degrees.
    pub orientation_max_deg: f64,
    /// Wall time of ocular's run, s.
    pub seconds: f64,
    /// The first row at which the reference brings a globe within
    /// [`POLE_DEG`] of its Euler pole, if any.
    pub pole_row: Option<usize>,
    /// The same measures over the rows before `pole_row` (all rows if none).
    pub before_pole: Measures,
}

impl Agreement {
    /// The measures over the whole sequence.
    pub fn whole(&self) -> Measures {
        Measures {
            gaze_rms_deg: self.gaze_rms_deg,
            gaze_max_deg: self.gaze_max_deg,
            tendon_max_frac: self.tendon_max_frac,
            orientation_max_deg: self.orientation_max_deg,
        }
    }
}

/// Within this many degrees of the Euler pole (second angle ±90°) the
/// pulleys follow angles that are undefined at the pole, and a passage
/// amplifies small differences: OpenSim at accuracy 1e-8 and 1e-10 part by
/// up to 0.058° after one (0.006–0.010° without), and ocular's tight integrators by up to 0.065°.
pub const POLE_DEG: f64 = 10.0;

/// Agreement measures over a range of rows.
#[derive(Debug, Clone, Copy, Default)]
pub struct Measures {
    /// RMS gaze-direction error, degrees.
    pub gaze_rms_deg: f64,
    /// Largest gaze-direction error, degrees.
    pub gaze_max_deg: f64,
    /// Largest tendon-force error as a fraction of F_max.
    pub tendon_max_frac: f64,
    /// Largest orientation error, degrees.
    pub orientation_max_deg: f64,
}

fn read_table(path: &Path) -> Result<(Vec<String>, Vec<Vec<f64>>)> {
    let file = std::fs::File::open(path).with_context(|| format!("reading {}", path.display()))?;
    let input: Box<dyn std::io::Read> = if path.extension().is_some_and(|e| e == "gz") {
        Box::new(flate2::read::GzDecoder::new(file))
    } else {
        Box::new(file)
    };
    let mut rd = csv::Reader::from_reader(input);
    let h: Vec<String> = rd.headers()?.iter().map(str::to_owned).collect();
    let mut rows = Vec::new();
    for r in rd.records() {
        let r = r?;
        rows.push(
            r.iter()
                .map(|v| v.parse::<f64>())
                .collect::<Result<Vec<_>, _>>()?,
        );
    }
    Ok((h, rows))
}

/// How a globe's gaze is read from a row: the paper's PoG marker minus its
/// eye-centre marker, or else a marker on the globe away from its pivot
/// minus the pivot (fixed in ground).
enum GazeMarker {
    Pair { centre: String, tip: String },
    Tip { tip: String, pivot: glam::DVec3 },
}

fn gaze_markers(model: &Model) -> Result<Vec<GazeMarker>> {
    Ok(model
        .lines_of_sight()?
        .iter()
        .map(|l| {
            let tip = model.markers[l.pog].name.clone();
            match l.centre_marker {
                Some(c) => GazeMarker::Pair {
                    centre: model.markers[c].name.clone(),
                    tip,
                },
                None => GazeMarker::Tip {
                    tip,
                    pivot: model.joints[l.joint].center(),
                },
            }
        })
        .collect())
}

fn gaze(h: &[String], row: &[f64], g: &GazeMarker) -> Result<glam::DVec3> {
    let get = |n: String| -> Result<f64> {
        h.iter()
            .position(|x| *x == n)
            .map(|i| row[i])
            .with_context(|| format!("no column {n}"))
    };
    let point = |m: &str| -> Result<glam::DVec3> {
        Ok(glam::DVec3::new(
            get(format!("{m}.x"))?,
            get(format!("{m}.y"))?,
            get(format!("{m}.z"))?,
        ))
    };
    Ok(match g {
        GazeMarker::Pair { centre, tip } => (point(tip)? - point(centre)?).normalize(),
        GazeMarker::Tip { tip, pivot } => (point(tip)? - *pivot).normalize(),
    })
}

/// Runs one golden pair.
pub fn compare(
    model: &Model,
    setup: &PlantSetup,
    exc: &Path,
    reference: &Path,
) -> Result<Agreement> {
    let rows = read_excitations(model, exc)?;
    let (rh, rr) = read_table(reference)?;
    let h = header(model);
    // The reference's columns, picked out of ocular's rows.
    let pick = rh
        .iter()
        .map(|c| {
            h.iter().position(|x| x == c).with_context(|| {
                format!("{}: column {c} is not one of ocular's", reference.display())
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let mut d = Data::new(model);
    setup.apply(model, &mut d)?;
    let t0 = Instant::now();
    let ours: Vec<Vec<f64>> = simulate(model, &mut d, &rows)?
        .into_iter()
        .map(|r| pick.iter().map(|&i| r[i]).collect())
        .collect();
    let seconds = t0.elapsed().as_secs_f64();
    let h = rh;
    if ours.len() != rr.len() {
        bail!(
            "{}: {} rows, ocular gave {}",
            reference.display(),
            rr.len(),
            ours.len()
        );
    }
    let force_cols = model
        .muscles
        .iter()
        .map(|m| {
            let name = format!("{}.tendon_force", m.name);
            h.iter()
                .position(|x| *x == name)
                .with_context(|| format!("no column {name}"))
        })
        .collect::<Result<Vec<_>>>()?;
    // Per rotating joint, the columns of its x, y, z angles.
    let angle_cols = model
        .joints
        .iter()
        .map(|j| {
            let mut cols = [0; 3];
            for (col, &ci) in cols.iter_mut().zip(&j.rotation_coords) {
                let name = &model.coordinates[ci].name;
                *col = h
                    .iter()
                    .position(|x| x == name)
                    .with_context(|| format!("no column {name}"))?;
            }
            Ok(cols)
        })
        .collect::<Result<Vec<_>>>()?;
    let orientation = |row: &[f64], j: usize, cols: &[usize; 3]| {
        model.joints[j].rotation_fm(glam::DVec3::from_array(cols.map(|i| row[i])))
    };
    let gazes = gaze_markers(model)?;
    let pole_cos = POLE_DEG.to_radians().sin();
    let pole_row = rr
        .iter()
        .position(|b| angle_cols.iter().any(|c| b[c[1]].cos().abs() < pole_cos));
    let (mut sq, mut n, mut max) = (0.0, 0usize, 0.0f64);
    let (mut tmax, mut cmax) = (0.0f64, 0.0f64);
    let mut before_pole = Measures::default();
    for (row, (a, b)) in ours.iter().zip(&rr).enumerate() {
        if Some(row) == pole_row {
            before_pole = Measures {
                gaze_rms_deg: (sq / n.max(1) as f64).sqrt(),
                gaze_max_deg: max,
                tendon_max_frac: tmax,
                orientation_max_deg: cmax,
            };
        }
        for g in &gazes {
            let ga = gaze(&h, a, g)?;
            let gb = gaze(&h, b, g)?;
            let e = ga.dot(gb).clamp(-1.0, 1.0).acos().to_degrees();
            sq += e * e;
            n += 1;
            max = max.max(e);
        }
        for (m, &col) in model.muscles.iter().zip(&force_cols) {
            tmax = tmax.max((a[col] - b[col]).abs() / m.max_isometric_force);
        }
        for (j, cols) in angle_cols.iter().enumerate() {
            let r = orientation(a, j, cols).transpose() * orientation(b, j, cols);
            let cos = (0.5 * (r.x_axis.x + r.y_axis.y + r.z_axis.z - 1.0)).clamp(-1.0, 1.0);
            cmax = cmax.max(cos.acos().to_degrees());
        }
    }
    let whole = Measures {
        gaze_rms_deg: (sq / n as f64).sqrt(),
        gaze_max_deg: max,
        tendon_max_frac: tmax,
        orientation_max_deg: cmax,
    };
    if pole_row.is_none() {
        before_pole = whole;
    }
    Ok(Agreement {
        pole_row,
        before_pole,
        name: exc
            .file_name()
            .and_then(|f| f.to_str())
            .unwrap_or("")
            .trim_end_matches(".excitations.csv")
            .to_owned(),
        steps: rows.len(),
        gaze_rms_deg: (sq / n as f64).sqrt(),
        gaze_max_deg: max,
        tendon_max_frac: tmax,
        orientation_max_deg: cmax,
        seconds,
    })
}

/// Every golden pair in `dir`, sorted by name.
pub fn golden_pairs(dir: &Path) -> Result<Vec<(PathBuf, PathBuf)>> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).with_context(|| format!("listing {}", dir.display()))? {
        let p = e?.path();
        let Some(name) = p.file_name().and_then(|f| f.to_str()) else {
            continue;
        };
        if let Some(stem) = name.strip_suffix(".excitations.csv") {
            let plain = dir.join(format!("{stem}.opensim.csv"));
            let gz = dir.join(format!("{stem}.opensim.csv.gz"));
            if let Some(r) = [plain, gz].into_iter().find(|r| r.exists()) {
                out.push((p.clone(), r));
            }
        }
    }
    out.sort();
    Ok(out)
}

/// Runs the subcommand: the golden directory, then every subdirectory
/// holding golden pairs (each with its own `model.osim`), unless `--model`
/// pins one model to the top directory.
pub fn run(a: &Args) -> Result<()> {
    let setup = PlantSetup::parse(&a.integrator, &a.paths)?;
    let mut dirs = vec![a.golden.clone()];
    if a.model.is_none() {
        let mut k = 0;
        while k < dirs.len() {
            let mut subs: Vec<PathBuf> = std::fs::read_dir(&dirs[k])
                .with_context(|| format!("listing {}", dirs[k].display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_dir())
                .collect();
            subs.sort();
            dirs.extend(subs);
            k += 1;
        }
    }
    for dir in dirs {
        let pairs = golden_pairs(&dir)?;
        if pairs.is_empty() {
            continue;
        }
        let path = a.model.clone().or_else(|| golden_model_path(&dir));
        let variants = if a.variant.is_empty() {
            golden_variants(&dir)?
        } else {
            a.variant.clone()
        };
        let model = crate::load_model(path.as_deref(), &variants)?;
        println!(
            "{} (model: {}{})",
            dir.display(),
            path.as_deref()
                .map_or("embedded default".to_owned(), |p| p.display().to_string()),
            if variants.is_empty() {
                String::new()
            } else {
                format!(", variants {}", variants.join(" "))
            }
        );
        report(&model, &setup, &pairs)?;
    }
    Ok(())
}

/// Directories with more pairs than this print only their worst rows.
const ALL_ROWS: usize = 25;
/// Rows printed for a larger directory.
const WORST_ROWS: usize = 10;

fn report(model: &Model, setup: &PlantSetup, pairs: &[(PathBuf, PathBuf)]) -> Result<()> {
    let rows = pairs
        .iter()
        .map(|(e, r)| compare(model, setup, e, r))
        .collect::<Result<Vec<_>>>()?;
    println!(
        "{:<28} {:>5} {:>10} {:>10} {:>12} {:>11} {:>5} {:>13}",
        "sequence",
        "steps",
        "gaze RMS°",
        "gaze max°",
        "F_T max %Fmax",
        "orient max°",
        "pole",
        "max° to pole"
    );
    let mut shown: Vec<&Agreement> = rows.iter().collect();
    if rows.len() > ALL_ROWS {
        shown.sort_by(|a, b| b.gaze_max_deg.total_cmp(&a.gaze_max_deg));
        shown.truncate(WORST_ROWS);
    }
    for g in &shown {
        println!(
            "{:<28} {:>5} {:>10.5} {:>10.5} {:>12.4} {:>11.5} {:>5} {:>13.5}",
            g.name,
            g.steps,
            g.gaze_rms_deg,
            g.gaze_max_deg,
            100.0 * g.tendon_max_frac,
            g.orientation_max_deg,
            g.pole_row.map_or("-".to_owned(), |r| r.to_string()),
            g.before_pole
                .gaze_max_deg
                .max(g.before_pole.orientation_max_deg),
        );
    }
    if shown.len() < rows.len() {
        println!(
            "({} of {} sequences shown: the worst by gaze max)",
            shown.len(),
            rows.len()
        );
    }
    let worst = |f: &dyn Fn(&Agreement) -> f64| rows.iter().map(f).fold(0.0f64, f64::max);
    let secs: f64 = rows.iter().map(|g| g.seconds).sum();
    let steps: usize = rows.iter().map(|g| g.steps).sum();
    println!(
        "worst: gaze RMS {:.5}°, gaze max {:.5}°, tendon {:.4} % Fmax, orientation max {:.5}°; {:.0} steps/s incl. outputs ({})",
        worst(&|g| g.gaze_rms_deg),
        worst(&|g| g.gaze_max_deg),
        100.0 * worst(&|g| g.tendon_max_frac),
        worst(&|g| g.orientation_max_deg),
        steps as f64 / secs,
        setup.describe()
    );
    println!(
        "worst before a pole passage (within {POLE_DEG}° of ±90°, {} of {} sequences): gaze RMS {:.5}°, gaze max {:.5}°, tendon {:.4} % Fmax, orientation max {:.5}°",
        rows.iter().filter(|g| g.pole_row.is_some()).count(),
        rows.len(),
        worst(&|g| g.before_pole.gaze_rms_deg),
        worst(&|g| g.before_pole.gaze_max_deg),
        100.0 * worst(&|g| g.before_pole.tendon_max_frac),
        worst(&|g| g.before_pole.orientation_max_deg),
    );
    Ok(())
}
