//! All metrics of a trajectory, written to a directory as JSON and PNG.
//!
//! Files: `saccades.json` (list of [`Saccade`]), `listing.json`
//! ([`Listing`], with joint angles), `hering.json` (list of
//! [`HeringPair`]), `pursuit.json` (list of [`Pursuit`], with a target),
//! `vergence.json` ([`Vergence`]), `summary.json` ([`Summary`]), and the
//! figures `main_sequence.png`, `listing.png` (with joint angles) and
//! `pursuit.png` (with a target).
//!
//! Nothing is written half: everything is computed first, written into a
//! temporary sibling directory and then moved into place, so on error the
//! output directory is left as it was (missing parent directories are
//! created first). If it already exists, the files
//! above are replaced in it (and those this trajectory does not produce
//! are removed); other files stay.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use serde::{Deserialize, Serialize};

use crate::hering::{hering, HeringPair};
use crate::human;
use crate::listing::{rotation_vectors_deg, Listing};
use crate::plot;
use crate::pursuit::{pursuit, Pursuit, PursuitParams};
use crate::saccade::{saccades, Saccade, SaccadeParams};
use crate::trajectory::Trajectory;
use crate::vergence::{vergence, Vergence};
use crate::{AnalysisError, Eye};

/// Every file [`analyze_to_dir`] may write.
pub const FILES: [&str; 9] = [
    "saccades.json",
    "listing.json",
    "hering.json",
    "pursuit.json",
    "vergence.json",
    "summary.json",
    "main_sequence.png",
    "listing.png",
    "pursuit.png",
];

/// Parameters of [`analyze_to_dir`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AnalysisOptions {
    /// Saccade detection.
    pub saccade: SaccadeParams,
    /// Pursuit metrics.
    pub pursuit: PursuitParams,
    /// Vergence statistics leave out the samples before this time from the
    /// start (s); default 0.2.
    pub vergence_settle_s: f64,
}

impl Default for AnalysisOptions {
    fn default() -> Self {
        Self {
            saccade: SaccadeParams::default(),
            pursuit: PursuitParams::default(),
            vergence_settle_s: 0.2,
        }
    }
}

impl AnalysisOptions {
    /// Checks every parameter.
    pub fn validate(&self) -> Result<(), AnalysisError> {
        self.saccade.validate()?;
        self.pursuit.validate()?;
        if !(self.vergence_settle_s.is_finite() && self.vergence_settle_s >= 0.0) {
            return Err(AnalysisError::InvalidParameter {
                name: "vergence_settle_s",
                why: "must be finite and ≥ 0".to_owned(),
            });
        }
        Ok(())
    }
}

/// Per-eye counts and means, as in `summary.json`; means are `null`
/// without saccades.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EyeSummary {
    /// Number of saccades.
    pub saccades: usize,
    /// Saccades inside both human bands ([`human::in_main_sequence`]).
    pub in_main_sequence: usize,
    /// Mean saccade amplitude (deg).
    pub mean_amplitude_deg: Option<f64>,
    /// Mean saccade duration (ms).
    pub mean_duration_ms: Option<f64>,
    /// Mean saccade peak velocity (deg/s).
    pub mean_peak_velocity_deg_s: Option<f64>,
    /// Thickness of Listing's plane (deg), with joint angles.
    pub listing_thickness_deg: Option<f64>,
    /// Pursuit gain (unitless), with a moving target.
    pub pursuit_gain: Option<f64>,
    /// Pursuit lag (ms), with a moving target (mean over the resolved lags).
    pub pursuit_lag_ms: Option<f64>,
}

/// The trajectory's counts and means, as in `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Number of samples.
    pub samples: usize,
    /// Last time − first time (s).
    pub duration_s: f64,
    /// Median interval between samples (ms); saccade boundaries are only
    /// as fine as this.
    pub sample_interval_ms: f64,
    /// The right eye.
    pub right: EyeSummary,
    /// The left eye.
    pub left: EyeSummary,
    /// Number of right–left saccade pairs.
    pub hering_pairs: usize,
    /// Mean left/right amplitude ratio over the pairs (unitless).
    pub mean_amplitude_ratio: Option<f64>,
    /// Mean left/right peak-velocity ratio over the pairs (unitless).
    pub mean_peak_velocity_ratio: Option<f64>,
    /// Median left/right amplitude ratio over the pairs (unitless).
    pub median_amplitude_ratio: Option<f64>,
    /// Median left/right peak-velocity ratio over the pairs (unitless).
    pub median_peak_velocity_ratio: Option<f64>,
    /// The last sample's vergence angle (deg).
    pub vergence_final_deg: f64,
    /// Mean |vergence error| after the settling time (deg), with a target.
    pub vergence_mean_abs_error_deg: Option<f64>,
    /// The files written, by name.
    pub files: Vec<String>,
}

fn median(v: impl Iterator<Item = f64>) -> Option<f64> {
    let mut v: Vec<f64> = v.collect();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    (n > 0).then(|| 0.5 * (v[(n - 1) / 2] + v[n / 2]))
}

fn mean(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    (n > 0).then(|| s / n as f64)
}

/// Everything computed, before anything is written.
struct Results {
    saccades: Vec<Saccade>,
    listing: Option<Listing>,
    /// Each eye's rotation vectors (deg), for the figure.
    rotation_vectors: [Option<Vec<[f64; 3]>>; 2],
    hering: Vec<HeringPair>,
    pursuit: Option<Vec<Pursuit>>,
    vergence: Vergence,
    samples: usize,
    duration_s: f64,
    sample_interval_ms: f64,
}

fn compute(traj: &Trajectory, opts: &AnalysisOptions) -> Results {
    compute_episodes(std::slice::from_ref(traj), opts)
}

/// The metrics of several episodes, laid end to end: each episode's times
/// shifted to start one median sample interval after the previous one ends
/// (saccades and Hering pairs keep those shifted onsets); Listing's plane
/// through all episodes' rotation vectors; pursuit per episode (each eye's
/// entries in episode order); vergence statistics over every episode's
/// samples after its settling time. Saccades are found within episodes, so
/// the jump from one episode's last gaze to the next one's first is none.
fn compute_episodes(trajs: &[Trajectory], opts: &AnalysisOptions) -> Results {
    let mut dt: Vec<f64> = trajs
        .iter()
        .flat_map(|t| {
            t.time_s()
                .windows(2)
                .map(|w| w[1] - w[0])
                .collect::<Vec<_>>()
        })
        .collect();
    dt.sort_by(f64::total_cmp);
    let step = dt.get(dt.len() / 2).copied().unwrap_or(0.0);
    let start = trajs.first().map_or(0.0, |t| t.time_s()[0]);
    let (mut all, mut pursuits, mut offset, mut samples) = (Vec::new(), Vec::new(), start, 0);
    let mut rv: [Option<Vec<[f64; 3]>>; 2] = [Some(Vec::new()), Some(Vec::new())];
    let mut verg = Vec::new();
    for traj in trajs {
        let t = traj.time_s();
        let shift = offset - t[0];
        let s = saccades(traj, &opts.saccade);
        if traj.target_m().is_some() {
            pursuits.extend(pursuit(traj, &s, &opts.pursuit));
        }
        all.extend(s.into_iter().map(|mut x| {
            x.onset_s += shift;
            x
        }));
        for (k, eye) in [Eye::Right, Eye::Left].into_iter().enumerate() {
            match (rotation_vectors_deg(traj, eye), rv[k].as_mut()) {
                (Some(v), Some(acc)) => acc.extend(v),
                _ => rv[k] = None,
            }
        }
        verg.push(vergence(traj, opts.vergence_settle_s));
        samples += traj.len();
        offset += t[t.len() - 1] - t[0] + step;
    }
    let plane = |k: usize| rv[k].as_deref().and_then(crate::listing::fit_plane);
    let listing = Listing {
        right: plane(0),
        left: plane(1),
    };
    let listing = (listing.right.is_some() || listing.left.is_some()).then_some(listing);
    let with_target = trajs.iter().all(|t| t.target_m().is_some());
    Results {
        hering: hering(&all),
        saccades: all,
        listing,
        rotation_vectors: rv,
        pursuit: with_target.then_some(pursuits),
        vergence: pool_vergence(&verg),
        samples,
        duration_s: (offset - step - start).max(0.0),
        sample_interval_ms: step * 1e3,
    }
}

/// Vergence statistics of several episodes as one: sample-weighted means,
/// the extremes, the last episode's final values.
fn pool_vergence(v: &[Vergence]) -> Vergence {
    let n: usize = v.iter().map(|x| x.samples).sum();
    let weighted = |f: &dyn Fn(&Vergence) -> Option<f64>| -> Option<f64> {
        let mut s = 0.0;
        for x in v {
            s += f(x)? * x.samples as f64;
        }
        Some(s / n.max(1) as f64)
    };
    let last = v[v.len() - 1];
    Vergence {
        samples: n,
        mean_deg: weighted(&|x| Some(x.mean_deg)).unwrap_or(last.mean_deg),
        min_deg: v.iter().map(|x| x.min_deg).fold(f64::INFINITY, f64::min),
        max_deg: v
            .iter()
            .map(|x| x.max_deg)
            .fold(f64::NEG_INFINITY, f64::max),
        mean_abs_error_deg: weighted(&|x| x.mean_abs_error_deg),
        ..last
    }
}

fn summary(r: &Results, files: Vec<String>) -> Summary {
    let eye = |e: Eye| {
        let s: Vec<&Saccade> = r.saccades.iter().filter(|s| s.eye == e).collect();
        let plane = r.listing.and_then(|l| match e {
            Eye::Right => l.right,
            Eye::Left => l.left,
        });
        let p: Vec<&Pursuit> = r.pursuit.iter().flatten().filter(|p| p.eye == e).collect();
        EyeSummary {
            saccades: s.len(),
            in_main_sequence: s.iter().filter(|s| human::in_main_sequence(s)).count(),
            mean_amplitude_deg: mean(s.iter().map(|s| s.amplitude_deg)),
            mean_duration_ms: mean(s.iter().map(|s| s.duration_ms)),
            mean_peak_velocity_deg_s: mean(s.iter().map(|s| s.peak_velocity_deg_s)),
            listing_thickness_deg: plane.map(|p| p.thickness_deg),
            pursuit_gain: mean(p.iter().map(|p| p.gain)),
            pursuit_lag_ms: mean(p.iter().filter(|p| p.lag_resolved).map(|p| p.lag_ms)),
        }
    };
    Summary {
        samples: r.samples,
        duration_s: r.duration_s,
        sample_interval_ms: r.sample_interval_ms,
        right: eye(Eye::Right),
        left: eye(Eye::Left),
        hering_pairs: r.hering.len(),
        mean_amplitude_ratio: mean(r.hering.iter().map(|p| p.amplitude_ratio)),
        mean_peak_velocity_ratio: mean(r.hering.iter().map(|p| p.peak_velocity_ratio)),
        median_amplitude_ratio: median(r.hering.iter().map(|p| p.amplitude_ratio)),
        median_peak_velocity_ratio: median(r.hering.iter().map(|p| p.peak_velocity_ratio)),
        vergence_final_deg: r.vergence.final_deg,
        vergence_mean_abs_error_deg: r.vergence.mean_abs_error_deg,
        files,
    }
}

fn json<T: Serialize + ?Sized>(file: &str, v: &T) -> Result<String, AnalysisError> {
    serde_json::to_string_pretty(v)
        .map(|s| s + "\n")
        .map_err(|source| AnalysisError::Json {
            file: file.to_owned(),
            source,
        })
}

/// A fresh temporary directory next to `out`.
fn temp_sibling(out: &Path) -> Result<PathBuf, AnalysisError> {
    static COUNTER: AtomicUsize = AtomicUsize::new(0);
    let parent = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent).map_err(|e| AnalysisError::io(&parent, e))?;
    let name = out
        .file_name()
        .map_or_else(|| "analysis".into(), |n| n.to_string_lossy().into_owned());
    loop {
        let k = COUNTER.fetch_add(1, Ordering::Relaxed);
        let tmp = parent.join(format!(".{name}.partial-{}-{k}", std::process::id()));
        match std::fs::create_dir(&tmp) {
            Ok(()) => return Ok(tmp),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(AnalysisError::io(&tmp, e)),
        }
    }
}

fn write_all(
    dir: &Path,
    traj: &Trajectory,
    r: &Results,
    texts: &[(&str, String)],
) -> Result<(), AnalysisError> {
    for (name, text) in texts {
        let p = dir.join(name);
        std::fs::write(&p, text).map_err(|e| AnalysisError::io(&p, e))?;
    }
    plot::main_sequence(&dir.join("main_sequence.png"), &r.saccades)?;
    if let Some(l) = &r.listing {
        let eyes: Vec<_> = [(Eye::Right, l.right), (Eye::Left, l.left)]
            .into_iter()
            .zip(&r.rotation_vectors)
            .filter_map(|((e, p), v)| Some((e, v.clone()?, p?)))
            .collect();
        plot::listing(&dir.join("listing.png"), &eyes)?;
    }
    if r.pursuit.is_some() {
        plot::pursuit(&dir.join("pursuit.png"), traj)?;
    }
    Ok(())
}

/// Moves the files of `tmp` into `out`: a rename of the directory where
/// `out` does not exist, file by file into an existing one.
fn move_into_place(tmp: &Path, out: &Path, files: &[String]) -> Result<(), AnalysisError> {
    if !out.exists() {
        return std::fs::rename(tmp, out).map_err(|e| AnalysisError::io(out, e));
    }
    for f in files {
        let to = out.join(f);
        std::fs::rename(tmp.join(f), &to).map_err(|e| AnalysisError::io(&to, e))?;
    }
    for f in FILES.iter().filter(|f| !files.iter().any(|g| g == *f)) {
        let stale = out.join(f);
        if stale.exists() {
            std::fs::remove_file(&stale).map_err(|e| AnalysisError::io(&stale, e))?;
        }
    }
    std::fs::remove_dir(tmp).map_err(|e| AnalysisError::io(tmp, e))
}

/// Computes every metric of `traj` and writes them to the directory `out`
/// (see the [module docs](self) for the files); returns the summary.
pub fn analyze_to_dir(
    traj: &Trajectory,
    out: &Path,
    opts: &AnalysisOptions,
) -> Result<Summary, AnalysisError> {
    opts.validate()?;
    write_results(&compute(traj, opts), traj, out)
}

/// [`analyze_to_dir`] for several episodes of one task (see
/// `compute_episodes` in the sources: laid end to end, saccades found
/// within each); `pursuit.png` shows the first episode.
pub fn analyze_episodes_to_dir(
    episodes: &[Trajectory],
    out: &Path,
    opts: &AnalysisOptions,
) -> Result<Summary, AnalysisError> {
    opts.validate()?;
    let first = episodes
        .first()
        .ok_or(AnalysisError::TooFewRows { rows: 0 })?;
    write_results(&compute_episodes(episodes, opts), first, out)
}

fn write_results(r: &Results, traj: &Trajectory, out: &Path) -> Result<Summary, AnalysisError> {
    if out.exists() && !out.is_dir() {
        return Err(AnalysisError::NotADirectory {
            path: out.to_path_buf(),
        });
    }
    let mut texts: Vec<(&str, String)> = vec![
        ("saccades.json", json("saccades.json", &r.saccades)?),
        ("hering.json", json("hering.json", &r.hering)?),
        ("vergence.json", json("vergence.json", &r.vergence)?),
    ];
    if let Some(l) = &r.listing {
        texts.push(("listing.json", json("listing.json", l)?));
    }
    if let Some(p) = &r.pursuit {
        texts.push(("pursuit.json", json("pursuit.json", p)?));
    }
    let mut files: Vec<String> = texts.iter().map(|(n, _)| n.to_string()).collect();
    files.push("summary.json".into());
    files.push("main_sequence.png".into());
    if r.listing.is_some() {
        files.push("listing.png".into());
    }
    if r.pursuit.is_some() {
        files.push("pursuit.png".into());
    }
    let s = summary(r, files.clone());
    texts.push(("summary.json", json("summary.json", &s)?));

    let tmp = temp_sibling(out)?;
    let done = write_all(&tmp, traj, r, &texts).and_then(|()| move_into_place(&tmp, out, &files));
    if done.is_err() && tmp.exists() {
        // Best effort: the error that matters is the one returned.
        let _ = std::fs::remove_dir_all(&tmp);
    }
    done.map(|()| s)
}

/// Reads the trajectory CSV at `csv` and runs [`analyze_to_dir`]; nothing is
/// written if the CSV is invalid.
pub fn analyze_csv_to_dir(
    csv: &Path,
    out: &Path,
    opts: &AnalysisOptions,
) -> Result<Summary, AnalysisError> {
    let traj = Trajectory::from_csv_path(csv)?;
    analyze_to_dir(&traj, out, opts)
}
