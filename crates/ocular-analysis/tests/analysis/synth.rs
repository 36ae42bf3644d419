//! Synthetic trajectories with known answers.

use std::fmt::Write as _;
use std::path::PathBuf;

use glam::{DMat3, DVec3};
use ocular_analysis::{EyeSamples, Trajectory};

/// Eye centres of the paper model: right at +z, left at −z (m).
pub const RIGHT_CENTRE: [f64; 3] = [0.08, 0.05, 0.03];
pub const LEFT_CENTRE: [f64; 3] = [0.08, 0.05, -0.03];

/// A small deterministic generator (xorshift64*), uniform and Gaussian.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }

    pub fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }

    pub fn normal(&mut self) -> f64 {
        let u = self.uniform().max(1e-300);
        let v = self.uniform();
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

/// Minimum-jerk position profile: 0 → 1 over s ∈ [0, 1].
pub fn min_jerk(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
}

/// Main-sequence duration (s) of an `a_deg` saccade: 2.2 ms/° · A + 21 ms.
pub fn main_sequence_duration_s(a_deg: f64) -> f64 {
    (2.2 * a_deg + 21.0) * 1e-3
}

/// Rotation by `angle` (rad) about the unit `axis` (Rodrigues).
pub fn axis_angle(axis: DVec3, angle: f64) -> DMat3 {
    DMat3::from_axis_angle(axis.normalize(), angle)
}

/// The body-fixed X-Y-Z angles (rad) of `R = Rx(a)·Ry(b)·Rz(c)`, by closed
/// form: R[0][2] = sin b, R[0][1] = −cos b sin c, R[0][0] = cos b cos c,
/// R[1][2] = −sin a cos b, R[2][2] = cos a cos b (row, column).
pub fn xyz_angles(r: DMat3) -> [f64; 3] {
    // glam stores columns: r.col(j)[i] is row i, column j.
    let m = |i: usize, j: usize| r.col(j)[i];
    let b = m(0, 2).clamp(-1.0, 1.0).asin();
    let c = (-m(0, 1)).atan2(m(0, 0));
    let a = (-m(1, 2)).atan2(m(2, 2));
    [a, b, c]
}

/// Gaze direction (unit) from horizontal and vertical angles (deg), the
/// inverse of `atan2(z, x)` and `atan2(y, √(x² + z²))`.
pub fn direction(h_deg: f64, v_deg: f64) -> DVec3 {
    let (h, v) = (h_deg.to_radians(), v_deg.to_radians());
    DVec3::new(v.cos() * h.cos(), v.sin(), v.cos() * h.sin())
}

/// One eye's samples under construction.
#[derive(Clone, Default)]
pub struct EyeTrack {
    pub centre: Vec<[f64; 3]>,
    pub gaze: Vec<DVec3>,
    pub angles: Option<Vec<[f64; 3]>>,
}

impl EyeTrack {
    fn samples(&self) -> EyeSamples {
        EyeSamples {
            centre_m: self.centre.clone(),
            pog_m: self
                .centre
                .iter()
                .zip(&self.gaze)
                .map(|(c, g)| (DVec3::from_array(*c) + *g).to_array())
                .collect(),
            angles_rad: self.angles.clone(),
        }
    }
}

/// A binocular trajectory under construction.
#[derive(Clone, Default)]
pub struct Synth {
    pub time: Vec<f64>,
    pub right: EyeTrack,
    pub left: EyeTrack,
    pub target: Option<Vec<[f64; 3]>>,
}

impl Synth {
    /// `n` samples every `dt` s, both eyes at the model's centres looking
    /// straight ahead.
    pub fn fixation(n: usize, dt: f64) -> Self {
        let eye = |c: [f64; 3]| EyeTrack {
            centre: vec![c; n],
            gaze: vec![DVec3::X; n],
            angles: None,
        };
        Self {
            time: (0..n).map(|i| i as f64 * dt).collect(),
            right: eye(RIGHT_CENTRE),
            left: eye(LEFT_CENTRE),
            target: None,
        }
    }

    pub fn eye_mut(&mut self, right: bool) -> &mut EyeTrack {
        if right {
            &mut self.right
        } else {
            &mut self.left
        }
    }

    /// Sets the eye's gaze to a minimum-jerk saccade from `start` along the
    /// great circle about `axis` (⊥ start), `a_deg` over `d_s` from `t0_s`.
    pub fn saccade(
        &mut self,
        right: bool,
        start: DVec3,
        axis: DVec3,
        a_deg: f64,
        t0_s: f64,
        d_s: f64,
    ) {
        let time = self.time.clone();
        let e = self.eye_mut(right);
        for (g, &t) in e.gaze.iter_mut().zip(&time) {
            let th = a_deg.to_radians() * min_jerk((t - t0_s) / d_s);
            *g = axis_angle(axis, th) * start;
        }
    }

    pub fn trajectory(&self) -> Trajectory {
        Trajectory::new(
            self.time.clone(),
            self.right.samples(),
            self.left.samples(),
            self.target.clone(),
        )
        .expect("a valid synthetic trajectory")
    }

    /// The CSV `ocular simulate` would write, with columns in a shuffled
    /// order and some extra columns.
    pub fn csv(&self) -> String {
        let r = self.right.samples();
        let l = self.left.samples();
        let mut cols: Vec<(String, Vec<f64>)> = vec![("time".into(), self.time.clone())];
        let mut xyz = |name: &str, v: &[[f64; 3]]| {
            for (k, a) in ["x", "y", "z"].iter().enumerate() {
                cols.push((format!("{name}.{a}"), v.iter().map(|p| p[k]).collect()));
            }
        };
        xyz("REye", &r.centre_m);
        xyz("LPOG", &l.pog_m);
        xyz("RPOG", &r.pog_m);
        xyz("LEye", &l.centre_m);
        if let Some(t) = &self.target {
            xyz("target", t);
        }
        for (names, s) in [
            (ocular_analysis::ANGLE_COLUMNS[0], &r),
            (ocular_analysis::ANGLE_COLUMNS[1], &l),
        ] {
            if let Some(a) = &s.angles_rad {
                for (k, n) in names.iter().enumerate() {
                    cols.push((n.to_string(), a.iter().map(|p| p[k]).collect()));
                    cols.push((format!("{n}.speed"), vec![0.0; a.len()]));
                }
            }
        }
        cols.push(("rLR.activation".into(), vec![0.01; self.time.len()]));
        cols.push(("Head.x".into(), vec![0.12; self.time.len()]));
        // A fixed shuffle: time not first.
        cols.swap(0, 5);
        let mut s = cols
            .iter()
            .map(|(n, _)| n.as_str())
            .collect::<Vec<_>>()
            .join(",");
        s.push('\n');
        for i in 0..self.time.len() {
            let row: Vec<String> = cols.iter().map(|(_, v)| format!("{:.15e}", v[i])).collect();
            writeln!(s, "{}", row.join(",")).expect("writing to a String");
        }
        s
    }
}

/// A fresh, empty scratch directory, removed on drop.
pub struct Scratch(pub PathBuf);

impl Scratch {
    pub fn new(name: &str) -> Self {
        let p = std::env::temp_dir().join(format!("ocular-analysis-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).expect("creating a scratch directory");
        Self(p)
    }

    /// The names in the directory, sorted.
    pub fn list(&self) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(&self.0)
            .expect("listing the scratch directory")
            .map(|e| {
                e.expect("a directory entry")
                    .file_name()
                    .to_string_lossy()
                    .into_owned()
            })
            .collect();
        v.sort();
        v
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}
