//! A binocular trajectory: time, eye centres, points of gaze, optionally the
//! eyes' joint angles and a target, read from the CSV `ocular simulate` writes.

use std::collections::HashMap;
use std::io::Read;
use std::path::Path;

use glam::DVec3;

use crate::error::{AnalysisError, Location};
use crate::Eye;

/// The joint-angle columns (rad) of the right and the left eye, in the
/// order of the body-fixed X-Y-Z rotation (torsion about the line of sight
/// first).
pub const ANGLE_COLUMNS: [[&str; 3]; 2] = [
    [
        "rin_ex_cyclotorsion",
        "rab_ad_duction",
        "rinfra_supra_duction",
    ],
    [
        "lin_ex_cyclotorsion",
        "lab_ad_duction",
        "linfra_supra_duction",
    ],
];

/// One eye's samples, for [`Trajectory::new`].
#[derive(Debug, Clone, Default)]
pub struct EyeSamples {
    /// The eye's centre per sample, ground frame (m).
    pub centre_m: Vec<[f64; 3]>,
    /// A point on the eye's line of sight per sample, ground frame (m); the
    /// gaze direction is from the centre towards it.
    pub pog_m: Vec<[f64; 3]>,
    /// The globe joint's body-fixed X-Y-Z rotation angles per sample (rad):
    /// torsion about the line of sight (x at primary position), then about
    /// y (up), then about z. Only Listing's plane needs them.
    pub angles_rad: Option<Vec<[f64; 3]>>,
}

#[derive(Debug, Clone)]
struct EyeData {
    centre: Vec<DVec3>,
    gaze: Vec<DVec3>,
    speed: Vec<f64>,
    angles: Option<Vec<[f64; 3]>>,
}

/// A validated binocular trajectory: at least 3 samples, strictly
/// increasing time, finite values and a defined gaze direction everywhere.
#[derive(Debug, Clone)]
pub struct Trajectory {
    time: Vec<f64>,
    eyes: [EyeData; 2],
    target: Option<Vec<DVec3>>,
}

fn v3(a: [f64; 3]) -> DVec3 {
    DVec3::from_array(a)
}

/// The angle between two directions (rad), accurate near 0 and π.
pub(crate) fn angle_between(a: DVec3, b: DVec3) -> f64 {
    a.cross(b).length().atan2(a.dot(b))
}

/// The samples a central difference at `i` of `n` (≥ 2) samples spans:
/// its neighbours, one-sided at both ends.
pub(crate) fn neighbours(i: usize, n: usize) -> (usize, usize) {
    if i == 0 {
        (0, 1)
    } else if i + 1 == n {
        (n - 2, n - 1)
    } else {
        (i - 1, i + 1)
    }
}

/// Gaze speed (deg/s) by central differences of the direction (one-sided
/// at both ends): the angle between the neighbours' directions over their
/// time difference.
fn angular_speed(time: &[f64], gaze: &[DVec3]) -> Vec<f64> {
    let n = time.len();
    (0..n)
        .map(|i| {
            let (a, b) = neighbours(i, n);
            angle_between(gaze[a], gaze[b]).to_degrees() / (time[b] - time[a])
        })
        .collect()
}

fn check_len(what: String, expected: usize, found: usize) -> Result<(), AnalysisError> {
    if found == expected {
        Ok(())
    } else {
        Err(AnalysisError::LengthMismatch {
            what,
            expected,
            found,
        })
    }
}

fn finite(
    loc: &impl Fn(usize) -> Location,
    column: &str,
    i: usize,
    v: f64,
) -> Result<(), AnalysisError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(AnalysisError::NonFinite {
            location: loc(i),
            column: column.to_owned(),
            value: v,
        })
    }
}

fn eye_data(
    eye: Eye,
    s: EyeSamples,
    time: &[f64],
    loc: &impl Fn(usize) -> Location,
) -> Result<EyeData, AnalysisError> {
    let n = time.len();
    let p = eye.marker_prefix();
    check_len(format!("{p}Eye"), n, s.centre_m.len())?;
    check_len(format!("{p}POG"), n, s.pog_m.len())?;
    if let Some(a) = &s.angles_rad {
        check_len(format!("{eye} eye angles"), n, a.len())?;
    }
    let mut gaze = Vec::with_capacity(n);
    for i in 0..n {
        for (k, axis) in ["x", "y", "z"].iter().enumerate() {
            finite(loc, &format!("{p}Eye.{axis}"), i, s.centre_m[i][k])?;
            finite(loc, &format!("{p}POG.{axis}"), i, s.pog_m[i][k])?;
            if let Some(a) = &s.angles_rad {
                finite(loc, ANGLE_COLUMNS[eye.index()][k], i, a[i][k])?;
            }
        }
        let d = v3(s.pog_m[i]) - v3(s.centre_m[i]);
        let len = d.length();
        if !(len > 0.0 && len.is_finite()) {
            return Err(AnalysisError::DegenerateGaze {
                eye,
                location: loc(i),
            });
        }
        gaze.push(d / len);
    }
    let speed = angular_speed(time, &gaze);
    Ok(EyeData {
        centre: s.centre_m.into_iter().map(v3).collect(),
        gaze,
        speed,
        angles: s.angles_rad,
    })
}

impl Trajectory {
    /// Builds a trajectory from per-sample vectors: `time_s` (s), each eye's
    /// samples and optionally a target position per sample (m, ground).
    /// Errors name the offending sample (0-based).
    pub fn new(
        time_s: Vec<f64>,
        right: EyeSamples,
        left: EyeSamples,
        target_m: Option<Vec<[f64; 3]>>,
    ) -> Result<Self, AnalysisError> {
        Self::build(time_s, [right, left], target_m, Location::Sample)
    }

    fn build(
        time: Vec<f64>,
        eyes: [EyeSamples; 2],
        target: Option<Vec<[f64; 3]>>,
        loc: impl Fn(usize) -> Location,
    ) -> Result<Self, AnalysisError> {
        let n = time.len();
        if n < 3 {
            return Err(AnalysisError::TooFewRows { rows: n });
        }
        for (i, &t) in time.iter().enumerate() {
            finite(&loc, "time", i, t)?;
            if i > 0 && t <= time[i - 1] {
                return Err(AnalysisError::TimeNotIncreasing {
                    location: loc(i),
                    previous_s: time[i - 1],
                    time_s: t,
                });
            }
        }
        let [right, left] = eyes;
        let right = eye_data(Eye::Right, right, &time, &loc)?;
        let left = eye_data(Eye::Left, left, &time, &loc)?;
        let target = match target {
            None => None,
            Some(tg) => {
                check_len("target".to_owned(), n, tg.len())?;
                for (i, p) in tg.iter().enumerate() {
                    for (k, axis) in ["x", "y", "z"].iter().enumerate() {
                        finite(&loc, &format!("target.{axis}"), i, p[k])?;
                    }
                }
                Some(tg.into_iter().map(v3).collect())
            }
        };
        Ok(Self {
            time,
            eyes: [right, left],
            target,
        })
    }

    /// Reads a trajectory CSV (see the crate docs for the columns). Errors
    /// name the missing column (also for a partial optional group, e.g.
    /// `target.x` without `target.z`), or the 1-based file line and the
    /// column of a bad value.
    pub fn from_csv_reader<R: Read>(reader: R) -> Result<Self, AnalysisError> {
        let mut rd = csv::ReaderBuilder::new()
            .has_headers(true)
            .trim(csv::Trim::All)
            .from_reader(reader);
        let csv_err = |e: csv::Error| AnalysisError::Csv {
            line: e.position().map(|p| p.line()),
            message: e.to_string(),
        };
        let header = rd.headers().map_err(csv_err)?.clone();
        let mut index: HashMap<&str, usize> = HashMap::new();
        for (i, h) in header.iter().enumerate() {
            index.entry(h).or_insert(i);
        }
        let col = |name: &str| {
            index
                .get(name)
                .copied()
                .ok_or_else(|| AnalysisError::MissingColumn {
                    column: name.to_owned(),
                })
        };
        // An optional group of columns is all-or-nothing.
        let group = |names: [&str; 3]| -> Result<Option<[usize; 3]>, AnalysisError> {
            if names.iter().any(|n| index.contains_key(n)) {
                Ok(Some([col(names[0])?, col(names[1])?, col(names[2])?]))
            } else {
                Ok(None)
            }
        };
        let xyz = |prefix: &str| -> Result<[usize; 3], AnalysisError> {
            Ok([
                col(&format!("{prefix}.x"))?,
                col(&format!("{prefix}.y"))?,
                col(&format!("{prefix}.z"))?,
            ])
        };
        let t_col = col("time")?;
        let mut eye_cols = Vec::new();
        for eye in [Eye::Right, Eye::Left] {
            let p = eye.marker_prefix();
            eye_cols.push((
                xyz(&format!("{p}Eye"))?,
                xyz(&format!("{p}POG"))?,
                group(ANGLE_COLUMNS[eye.index()])?,
            ));
        }
        let target_cols = group(["target.x", "target.y", "target.z"])?;

        let mut time = Vec::new();
        let mut lines = Vec::new();
        let mut eyes = [EyeSamples::default(), EyeSamples::default()];
        for (e, (_, _, a)) in eyes.iter_mut().zip(&eye_cols) {
            if a.is_some() {
                e.angles_rad = Some(Vec::new());
            }
        }
        let mut target = target_cols.map(|_| Vec::new());
        let mut rec = csv::StringRecord::new();
        loop {
            match rd.read_record(&mut rec) {
                Ok(true) => {}
                Ok(false) => break,
                Err(e) => return Err(csv_err(e)),
            }
            let line = rec.position().map_or(0, |p| p.line());
            let get = |c: usize| -> Result<f64, AnalysisError> {
                let s = rec.get(c).unwrap_or("");
                let v: f64 = s.parse().map_err(|_| AnalysisError::Unparsable {
                    location: Location::Line(line),
                    column: header.get(c).unwrap_or("").to_owned(),
                    value: s.to_owned(),
                })?;
                if v.is_finite() {
                    Ok(v)
                } else {
                    Err(AnalysisError::NonFinite {
                        location: Location::Line(line),
                        column: header.get(c).unwrap_or("").to_owned(),
                        value: v,
                    })
                }
            };
            let get3 = |c: [usize; 3]| -> Result<[f64; 3], AnalysisError> {
                Ok([get(c[0])?, get(c[1])?, get(c[2])?])
            };
            let t = get(t_col)?;
            if let Some(&prev) = time.last() {
                if t <= prev {
                    return Err(AnalysisError::TimeNotIncreasing {
                        location: Location::Line(line),
                        previous_s: prev,
                        time_s: t,
                    });
                }
            }
            time.push(t);
            lines.push(line);
            for (e, (c, p, a)) in eyes.iter_mut().zip(&eye_cols) {
                e.centre_m.push(get3(*c)?);
                e.pog_m.push(get3(*p)?);
                if let (Some(v), Some(a)) = (e.angles_rad.as_mut(), a) {
                    v.push(get3(*a)?);
                }
            }
            if let (Some(v), Some(c)) = (target.as_mut(), target_cols) {
                v.push(get3(c)?);
            }
        }
        Self::build(time, eyes, target, |i| {
            Location::Line(lines.get(i).copied().unwrap_or(0))
        })
    }

    /// Reads a trajectory CSV file; see [`Trajectory::from_csv_reader`].
    pub fn from_csv_path(path: impl AsRef<Path>) -> Result<Self, AnalysisError> {
        let path = path.as_ref();
        let f = std::fs::File::open(path).map_err(|e| AnalysisError::io(path, e))?;
        Self::from_csv_reader(std::io::BufReader::new(f))
    }

    /// Number of samples (at least 3).
    pub fn len(&self) -> usize {
        self.time.len()
    }

    /// Always false: a trajectory has at least 3 samples.
    pub fn is_empty(&self) -> bool {
        self.time.is_empty()
    }

    /// Sample times (s), strictly increasing.
    pub fn time_s(&self) -> &[f64] {
        &self.time
    }

    /// The eye's centre per sample, ground frame (m).
    pub fn centre_m(&self, eye: Eye) -> &[DVec3] {
        &self.eyes[eye.index()].centre
    }

    /// The eye's unit gaze direction per sample (ground frame, unitless):
    /// the point of gaze minus the eye centre, normalised.
    pub fn gaze(&self, eye: Eye) -> &[DVec3] {
        &self.eyes[eye.index()].gaze
    }

    /// The eye's gaze speed per sample (deg/s): the angle between the
    /// neighbouring samples' gaze directions over their time difference
    /// (central differences, one-sided at the ends).
    pub fn angular_speed_deg_s(&self, eye: Eye) -> &[f64] {
        &self.eyes[eye.index()].speed
    }

    /// The eye's body-fixed X-Y-Z joint angles per sample (rad), if the
    /// trajectory has them.
    pub fn angles_rad(&self, eye: Eye) -> Option<&[[f64; 3]]> {
        self.eyes[eye.index()].angles.as_deref()
    }

    /// The target's position per sample, ground frame (m), if recorded.
    pub fn target_m(&self) -> Option<&[DVec3]> {
        self.target.as_deref()
    }

    /// The gaze direction at time `t_s` (s), linearly interpolated between
    /// samples and normalised (unitless); clamped to the first/last sample.
    pub(crate) fn gaze_at(&self, eye: Eye, t_s: f64) -> DVec3 {
        let g = self.gaze(eye);
        let t = &self.time;
        let n = t.len();
        if t_s <= t[0] {
            return g[0];
        }
        if t_s >= t[n - 1] {
            return g[n - 1];
        }
        let j = t.partition_point(|&x| x <= t_s).clamp(1, n - 1);
        let f = (t_s - t[j - 1]) / (t[j] - t[j - 1]);
        let d = g[j - 1].lerp(g[j], f);
        let len = d.length();
        if len > 0.0 {
            d / len
        } else {
            g[j - 1]
        }
    }
}
