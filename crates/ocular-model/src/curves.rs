//! Muscle characteristic curves as C²-continuous piecewise quintic Bézier
//! functions (Millard et al. 2013, J Biomech Eng 135:021005, appendix), built
//! from the same parameters and corner construction as OpenSim's
//! `SmoothSegmentedFunctionFactory`, so that ocular's curves equal OpenSim's to
//! round-off. Curves know nothing of muscles.
//!
//! Each section is a quintic Bézier (x(t), y(t)), t ∈ [0, 1]. To evaluate y(x)
//! we invert x(t) by Newton's method from a tabulated first guess; outside the
//! curve's domain it is extended by straight lines with the end slopes.
//! Hand-written because it is the heart of the muscle model and its hot path.

use std::sync::Arc;

use crate::ModelError;

/// Intervals per Bézier section of the Hermite table that serves fast evaluation.
const TABLE_INTERVALS: usize = 1024;
/// Most Bézier sections of any curve (the active force–length curve has five).
const MAX_SECTIONS: usize = 8;
/// Largest Hermite error (at interval quarter points) for a table interval to
/// be served from the table; other intervals are evaluated exactly.
const TABLE_TOL: f64 = 1e-12;

/// Samples per section of the tabulated inverse t(x) used as Newton's start.
const GUESS_SAMPLES: usize = 128;
/// Newton tolerance on x (same order as OpenSim's 100·ε).
const X_TOL: f64 = 2.220446049250313e-14;
const MAX_NEWTON: usize = 20;

/// One quintic Bézier section stored in power basis: x(t) = Σ ax[k] tᵏ.
#[derive(Debug, Clone, PartialEq)]
struct Section {
    ax: [f64; 6],
    ay: [f64; 6],
    x_start: f64,
    x_end: f64,
    /// GUESS_SAMPLES / (x_end − x_start).
    inv_width: f64,
    /// t at uniformly spaced x between `x_start` and `x_end`.
    guess: [f64; GUESS_SAMPLES + 1],
}

fn bezier_to_power(p: &[f64; 6]) -> [f64; 6] {
    // Bernstein -> monomial for degree 5.
    [
        p[0],
        5.0 * (p[1] - p[0]),
        10.0 * (p[2] - 2.0 * p[1] + p[0]),
        10.0 * (p[3] - 3.0 * p[2] + 3.0 * p[1] - p[0]),
        5.0 * (p[4] - 4.0 * p[3] + 6.0 * p[2] - 4.0 * p[1] + p[0]),
        p[5] - 5.0 * p[4] + 10.0 * p[3] - 10.0 * p[2] + 5.0 * p[1] - p[0],
    ]
}

#[inline]
fn poly(a: &[f64; 6], t: f64) -> f64 {
    a[0] + t * (a[1] + t * (a[2] + t * (a[3] + t * (a[4] + t * a[5]))))
}

#[inline]
fn ddpoly(a: &[f64; 6], t: f64) -> f64 {
    2.0 * a[2] + t * (6.0 * a[3] + t * (12.0 * a[4] + t * 20.0 * a[5]))
}

#[inline]
fn dpoly(a: &[f64; 6], t: f64) -> f64 {
    a[1] + t * (2.0 * a[2] + t * (3.0 * a[3] + t * (4.0 * a[4] + t * 5.0 * a[5])))
}

impl Section {
    fn new(px: [f64; 6], py: [f64; 6]) -> Self {
        let ax = bezier_to_power(&px);
        let ay = bezier_to_power(&py);
        let (x_start, x_end) = (px[0], px[5]);
        let mut guess = [0.0; GUESS_SAMPLES + 1];
        for (i, g) in guess.iter_mut().enumerate() {
            let target = x_start + (x_end - x_start) * i as f64 / GUESS_SAMPLES as f64;
            // x(t) is monotone on each section: bisection is exact enough for a guess.
            let (mut lo, mut hi) = (0.0_f64, 1.0_f64);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if poly(&ax, mid) < target {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            *g = 0.5 * (lo + hi);
        }
        Self {
            ax,
            ay,
            x_start,
            x_end,
            inv_width: GUESS_SAMPLES as f64 / (x_end - x_start),
            guess,
        }
    }

    #[inline]
    fn solve_t(&self, x: f64) -> f64 {
        let s = ((x - self.x_start) * self.inv_width).max(0.0);
        // Truncation is floor here (s >= 0) and avoids a libm call.
        let i = (s as usize).min(GUESS_SAMPLES - 1);
        let frac = s - i as f64;
        let mut t = self.guess[i] + frac * (self.guess[i + 1] - self.guess[i]);
        for _ in 0..MAX_NEWTON {
            let f = poly(&self.ax, t) - x;
            if f.abs() <= X_TOL {
                break;
            }
            let df = dpoly(&self.ax, t);
            if df == 0.0 {
                break;
            }
            t = (t - f / df).clamp(0.0, 1.0);
        }
        t
    }
}

/// A smooth piecewise-quintic curve y(x) with linear extensions.
#[derive(Debug, Clone)]
pub struct SmoothCurve {
    name: String,
    /// Everything but the name, shared by the muscles whose curves have the
    /// same definition: an evaluation of all muscles then reads one copy of
    /// the fields it needs, not one per muscle (fewer L1 cache misses).
    shape: Arc<Shape>,
}

#[derive(Debug)]
struct Shape {
    sections: Vec<Section>,
    /// Per section and interval: power-basis coefficients in the local
    /// coordinate s ∈ [0, 1) of the quintic Hermite interpolant of the exact
    /// (y, dy/dx, d²y/dx²) at uniform nodes; nodes fall on section joins,
    /// where higher derivatives jump.
    /// Intervals where the interpolant would miss TABLE_TOL hold NaN.
    table: Vec<[f64; 6]>,
    /// Where each section after the first starts, padded with +∞: the
    /// section holding x is the count of joins at or below it, found without
    /// a branch (the search loop it replaced mispredicted on every crossing).
    joins: [f64; MAX_SECTIONS],
    /// Per section: its start and table intervals per unit x.
    starts: [f64; MAX_SECTIONS],
    inv_h: [f64; MAX_SECTIONS],
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
    dydx0: f64,
    dydx1: f64,
}

/// Curves are equal when their definitions are: the Hermite table is derived
/// from the sections. Comparing its 6 000 values per section made each
/// path-table check of a model cost about a millisecond, and a NaN-marked
/// interval would never compare equal.
impl PartialEq for SmoothCurve {
    fn eq(&self, other: &Self) -> bool {
        self.name == other.name
            && (Arc::ptr_eq(&self.shape, &other.shape) || {
                let (a, b) = (&*self.shape, &*other.shape);
                a.sections == b.sections
                    && [a.x0, a.x1, a.y0, a.y1, a.dydx0, a.dydx1]
                        == [b.x0, b.x1, b.y0, b.y1, b.dydx0, b.dydx1]
            })
    }
}

/// Value and slope of a curve at one abscissa.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurvePoint {
    /// y(x).
    pub value: f64,
    /// dy/dx.
    pub slope: f64,
}

impl SmoothCurve {
    fn from_corners(
        name: &str,
        corners: &[([f64; 6], [f64; 6])],
        ends: (f64, f64, f64, f64, f64, f64),
    ) -> Self {
        let (x0, x1, y0, y1, dydx0, dydx1) = ends;
        let sections: Vec<Section> = corners
            .iter()
            .map(|(px, py)| Section::new(*px, *py))
            .collect();
        let mut table = Vec::with_capacity(sections.len() * (TABLE_INTERVALS + 1));
        for s in &sections {
            let h = (s.x_end - s.x_start) / TABLE_INTERVALS as f64;
            // Exact y, h·y', h²·y'' at the nodes of this section.
            let node = |i: usize| -> [f64; 3] {
                let x = if i == TABLE_INTERVALS {
                    s.x_end
                } else {
                    s.x_start + h * i as f64
                };
                let t = s.solve_t(x);
                let (xt, xtt) = (dpoly(&s.ax, t), ddpoly(&s.ax, t));
                let (yt, ytt) = (dpoly(&s.ay, t), ddpoly(&s.ay, t));
                let d1 = yt / xt;
                let d2 = (ytt * xt - yt * xtt) / (xt * xt * xt);
                [poly(&s.ay, t), d1 * h, d2 * h * h]
            };
            let mut left = node(0);
            for i in 0..TABLE_INTERVALS {
                let right = node(i + 1);
                let [p0, m0, a0] = left;
                let [p1, m1, a1] = right;
                let dp = p1 - p0;
                table.push([
                    p0,
                    m0,
                    0.5 * a0,
                    10.0 * dp - 6.0 * m0 - 4.0 * m1 - 0.5 * (3.0 * a0 - a1),
                    -15.0 * dp + 8.0 * m0 + 7.0 * m1 + 0.5 * (3.0 * a0 - 2.0 * a1),
                    6.0 * dp - 3.0 * m0 - 3.0 * m1 - 0.5 * (a0 - a1),
                ]);
                left = right;
            }
            table.push([0.0; 6]);
        }
        // Intervals whose interpolant misses the exact curve at its eighth
        // points are marked NaN and evaluated exactly.
        for (k, sec) in sections.iter().enumerate() {
            let h = (sec.x_end - sec.x_start) / TABLE_INTERVALS as f64;
            for i in 0..TABLE_INTERVALS {
                let entry = &mut table[k * (TABLE_INTERVALS + 1) + i];
                let worst = [0.125, 0.25, 0.5, 0.75, 0.875]
                    .iter()
                    .map(|f| {
                        let x = sec.x_start + h * (i as f64 + f);
                        (poly(entry, *f) - poly(&sec.ay, sec.solve_t(x))).abs()
                    })
                    .fold(0.0, f64::max);
                if worst > TABLE_TOL {
                    *entry = [f64::NAN; 6];
                }
            }
        }
        // Every construction below has at most five sections.
        debug_assert!(sections.len() <= MAX_SECTIONS);
        let mut joins = [f64::INFINITY; MAX_SECTIONS];
        let mut starts = [0.0; MAX_SECTIONS];
        let mut inv_h = [0.0; MAX_SECTIONS];
        for (k, s) in sections.iter().enumerate().take(MAX_SECTIONS) {
            if k > 0 {
                joins[k - 1] = s.x_start;
            }
            starts[k] = s.x_start;
            inv_h[k] = TABLE_INTERVALS as f64 * s.inv_width / GUESS_SAMPLES as f64;
        }
        Self {
            name: name.to_owned(),
            shape: Arc::new(Shape {
                sections,
                table,
                joins,
                starts,
                inv_h,
                x0,
                x1,
                y0,
                y1,
                dydx0,
                dydx1,
            }),
        }
    }

    /// The same curve under another name (shares the tables).
    pub fn renamed(&self, name: &str) -> SmoothCurve {
        SmoothCurve {
            name: name.to_owned(),
            ..self.clone()
        }
    }

    /// Whether the table serves `x` (false: it is evaluated exactly).
    pub fn is_tabulated_at(&self, x: f64) -> bool {
        self.locate(x).is_some()
    }

    /// The table interval serving `x`: its coefficients, the local
    /// coordinate in it and dx→ds scale; `None` where `x` is evaluated exactly.
    #[inline(always)]
    fn locate(&self, x: f64) -> Option<(&[f64; 6], f64, f64)> {
        let c = &*self.shape;
        if !(x >= c.x0 && x <= c.x1) {
            return None;
        }
        let k = c.joins.iter().filter(|&&j| x >= j).count();
        let inv_h = c.inv_h[k];
        let s = ((x - c.starts[k]) * inv_h).max(0.0);
        // Truncation is floor here (s >= 0); through u32 it is a single
        // conversion where usize needs a range fix-up.
        let i = (s as u32 as usize).min(TABLE_INTERVALS - 1);
        let c = &c.table[k * (TABLE_INTERVALS + 1) + i];
        if c[0].is_nan() {
            return None;
        }
        Some((c, s - i as f64, inv_h))
    }

    /// The curve's name (for messages).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Domain covered by Bézier sections; outside it the curve is linear.
    pub fn domain(&self) -> (f64, f64) {
        (self.shape.x0, self.shape.x1)
    }

    /// Value and slope at `x`, from a quintic Hermite table of the exact curve
    /// (1024 intervals per section; agrees with [`SmoothCurve::eval_exact`] to 1e-10 in value,
    /// see the tests; intervals where it would not are evaluated exactly). Four times faster than inverting the Bézier.
    #[inline]
    pub fn eval(&self, x: f64) -> CurvePoint {
        match self.locate(x) {
            Some((c, t, inv_h)) => CurvePoint {
                value: poly(c, t),
                slope: dpoly(c, t) * inv_h,
            },
            None => self.eval_exact(x),
        }
    }

    /// Value and slope at `x` by Newton inversion of the quintic Bézier
    /// sections (OpenSim's evaluation, to ~1e-14).
    pub fn eval_exact(&self, x: f64) -> CurvePoint {
        let c = &*self.shape;
        if x < c.x0 {
            return CurvePoint {
                value: c.y0 + c.dydx0 * (x - c.x0),
                slope: c.dydx0,
            };
        }
        if x > c.x1 {
            return CurvePoint {
                value: c.y1 + c.dydx1 * (x - c.x1),
                slope: c.dydx1,
            };
        }
        let n = c.sections.len();
        let mut idx = n - 1;
        for (i, s) in c.sections.iter().enumerate() {
            if x >= s.x_start && x < s.x_end {
                idx = i;
                break;
            }
        }
        let s = &c.sections[idx];
        let t = s.solve_t(x);
        let dxdt = dpoly(&s.ax, t);
        CurvePoint {
            value: poly(&s.ay, t),
            slope: dpoly(&s.ay, t) / dxdt,
        }
    }

    /// Value at `x` (as [`SmoothCurve::eval`], without the slope).
    #[inline(always)]
    pub fn value(&self, x: f64) -> f64 {
        match self.locate(x) {
            Some((c, t, _)) => poly(c, t),
            None => self.eval_exact(x).value,
        }
    }
}

/// Control points of a C-shaped corner between the lines through
/// (x0, y0) with slope dydx0 and (x1, y1) with slope dydx1.
fn corner(
    name: &str,
    (x0, y0, dydx0): (f64, f64, f64),
    (x1, y1, dydx1): (f64, f64, f64),
    curviness: f64,
) -> Result<([f64; 6], [f64; 6]), ModelError> {
    let root_eps = f64::EPSILON.sqrt();
    let xc = if (dydx0 - dydx1).abs() > root_eps {
        (y1 - y0 - x1 * dydx1 + x0 * dydx0) / (dydx0 - dydx1)
    } else {
        0.5 * (x1 + x0)
    };
    let yc = (xc - x1) * dydx1 + y1;
    let a = (xc - x0).powi(2) + (yc - y0).powi(2);
    let b = (xc - x1).powi(2) + (yc - y1).powi(2);
    let c = (x1 - x0).powi(2) + (y1 - y0).powi(2);
    if !(c > a && c > b) {
        return Err(ModelError::InvalidCurve {
            curve: name.to_owned(),
            why: "parameters do not form a C-shaped corner".to_owned(),
        });
    }
    let x0m = x0 + curviness * (xc - x0);
    let y0m = y0 + curviness * (yc - y0);
    let x1m = x1 + curviness * (xc - x1);
    let y1m = y1 + curviness * (yc - y1);
    Ok(([x0, x0m, x0m, x1m, x1m, x1], [y0, y0m, y0m, y1m, y1m, y1]))
}

fn scale_curviness(c: f64) -> f64 {
    0.1 + 0.8 * c
}

fn check(name: &str, ok: bool, why: &str) -> Result<(), ModelError> {
    if ok {
        Ok(())
    } else {
        Err(ModelError::InvalidCurve {
            curve: name.to_owned(),
            why: why.to_owned(),
        })
    }
}

/// Active force–length curve parameters (normalised fibre lengths).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActiveForceLengthParams {
    /// Shortest normalised fibre length with active force. Default 0.4441.
    pub min_norm_active_fiber_length: f64,
    /// End of the steep ascending limb. Default 0.73.
    pub transition_norm_fiber_length: f64,
    /// Longest normalised fibre length with active force. Default 1.8123.
    pub max_norm_active_fiber_length: f64,
    /// Slope of the shallow ascending limb. Default 0.8616.
    pub shallow_ascending_slope: f64,
    /// Curve floor. Default 0.1.
    pub minimum_value: f64,
}

impl Default for ActiveForceLengthParams {
    fn default() -> Self {
        Self {
            min_norm_active_fiber_length: 0.47 - 0.0259,
            transition_norm_fiber_length: 0.73,
            max_norm_active_fiber_length: 1.8123,
            shallow_ascending_slope: 0.8616,
            minimum_value: 0.1,
        }
    }
}

/// Builds the active force–length curve f_L(l̃ᴹ).
pub fn active_force_length(
    name: &str,
    p: &ActiveForceLengthParams,
) -> Result<SmoothCurve, ModelError> {
    let (x0, x1, x2, x3) = (
        p.min_norm_active_fiber_length,
        p.transition_norm_fiber_length,
        1.0,
        p.max_norm_active_fiber_length,
    );
    let (ylow, dydx) = (p.minimum_value, p.shallow_ascending_slope);
    let re = f64::EPSILON.sqrt();
    check(
        name,
        x0 > 0.0 && x1 > x0 + re && x2 > x1 + re && x3 > x2 + re,
        "need 0 < min < transition < 1 < max",
    )?;
    check(
        name,
        (0.0..1.0).contains(&ylow),
        "minimum_value must be in [0, 1)",
    )?;
    check(
        name,
        dydx >= 0.0 && dydx < (1.0 - ylow) / (x2 - x1),
        "shallow_ascending_slope out of range",
    )?;
    let c = scale_curviness(1.0);
    let x_delta = 0.05 * x2;
    let xs = x2 - x_delta;
    let y0 = 0.0;
    let y1 = 1.0 - dydx * (xs - x1);
    let dydx01 = 1.25 * (y1 - y0) / (x1 - x0);
    let x01 = x0 + 0.5 * (x1 - x0);
    let y01 = y0 + 0.5 * (y1 - y0);
    let x1s = x1 + 0.5 * (xs - x1);
    let y1s = y1 + 0.5 * (1.0 - y1);
    let y2 = 1.0;
    let x23 = (x2 + x_delta) + 0.5 * (x3 - (x2 + x_delta));
    let y23 = y2 + 0.5 * (0.0 - y2);
    let dydx23 = (0.0 - y2) / ((x3 - x_delta) - (x2 + x_delta));
    let corners = [
        corner(name, (x0, ylow, 0.0), (x01, y01, dydx01), c)?,
        corner(name, (x01, y01, dydx01), (x1s, y1s, dydx), c)?,
        corner(name, (x1s, y1s, dydx), (x2, y2, 0.0), c)?,
        corner(name, (x2, y2, 0.0), (x23, y23, dydx23), c)?,
        corner(name, (x23, y23, dydx23), (x3, ylow, 0.0), c)?,
    ];
    Ok(SmoothCurve::from_corners(
        name,
        &corners,
        (x0, x3, ylow, ylow, 0.0, 0.0),
    ))
}

/// Passive fibre force–length curve parameters (strains relative to l_opt).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FiberForceLengthParams {
    /// Strain at which passive force starts. Default 0.
    pub strain_at_zero_force: f64,
    /// Strain at which passive force equals F_max. Default 0.7.
    pub strain_at_one_norm_force: f64,
    /// Slope in the low-force region; `None` with the next two gives OpenSim's fit.
    pub stiffness_at_low_force: Option<f64>,
    /// Slope at one normalised force.
    pub stiffness_at_one_norm_force: Option<f64>,
    /// Bend of the curve in [0, 1].
    pub curviness: Option<f64>,
}

impl Default for FiberForceLengthParams {
    fn default() -> Self {
        Self {
            strain_at_zero_force: 0.0,
            strain_at_one_norm_force: 0.7,
            stiffness_at_low_force: None,
            stiffness_at_one_norm_force: None,
            curviness: None,
        }
    }
}

/// Builds the passive fibre force–length curve f_PE(l̃ᴹ).
pub fn fiber_force_length(
    name: &str,
    p: &FiberForceLengthParams,
) -> Result<SmoothCurve, ModelError> {
    let (e0, e1) = (p.strain_at_zero_force, p.strain_at_one_norm_force);
    let (k_low, k_iso, curv) = match (
        p.stiffness_at_low_force,
        p.stiffness_at_one_norm_force,
        p.curviness,
    ) {
        (Some(a), Some(b), Some(c)) => (a, b, c),
        (None, None, None) => (0.2, 2.0 / (e1 - e0), 0.75),
        _ => {
            return Err(ModelError::InvalidCurve {
                curve: name.to_owned(),
                why: "stiffness_at_low_force, stiffness_at_one_norm_force and curviness \
                      must all be given or all be absent"
                    .to_owned(),
            })
        }
    };
    check(
        name,
        e1 > e0,
        "strain_at_one_norm_force must exceed strain_at_zero_force",
    )?;
    check(
        name,
        k_iso > 1.0 / (e1 - e0),
        "stiffness_at_one_norm_force too small",
    )?;
    check(
        name,
        k_low > 0.0 && k_low < 1.0 / (e1 - e0),
        "stiffness_at_low_force out of range",
    )?;
    check(
        name,
        (0.0..=1.0).contains(&curv),
        "curviness must be in [0, 1]",
    )?;
    let c = scale_curviness(curv);
    let x_zero = 1.0 + e0;
    let x_iso = 1.0 + e1;
    let delta_x = (0.1 * (1.0 / k_iso)).min(0.1 * (x_iso - x_zero));
    let x_low = x_zero + delta_x;
    let x_foot = x_zero + 0.5 * (x_low - x_zero);
    let y_low = k_low * (x_low - x_foot);
    let corners = [
        corner(name, (x_zero, 0.0, 0.0), (x_low, y_low, k_low), c)?,
        corner(name, (x_low, y_low, k_low), (x_iso, 1.0, k_iso), c)?,
    ];
    Ok(SmoothCurve::from_corners(
        name,
        &corners,
        (x_zero, x_iso, 0.0, 1.0, 0.0, k_iso),
    ))
}

/// Force–velocity curve parameters (velocity normalised by v_max·l_opt).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceVelocityParams {
    /// Slope at full concentric speed. Default 0.
    pub concentric_slope_at_vmax: f64,
    /// Slope near full concentric speed. Default 0.25.
    pub concentric_slope_near_vmax: f64,
    /// Slope at zero velocity. Default 5.
    pub isometric_slope: f64,
    /// Slope at full eccentric speed. Default 0.
    pub eccentric_slope_at_vmax: f64,
    /// Slope near full eccentric speed. Default 0.15.
    pub eccentric_slope_near_vmax: f64,
    /// Force multiplier at full eccentric speed. Default 1.4.
    pub max_eccentric_velocity_force_multiplier: f64,
    /// Concentric bend in [0, 1]. Default 0.6.
    pub concentric_curviness: f64,
    /// Eccentric bend in [0, 1]. Default 0.9.
    pub eccentric_curviness: f64,
}

impl Default for ForceVelocityParams {
    fn default() -> Self {
        Self {
            concentric_slope_at_vmax: 0.0,
            concentric_slope_near_vmax: 0.25,
            isometric_slope: 5.0,
            eccentric_slope_at_vmax: 0.0,
            eccentric_slope_near_vmax: 0.15,
            max_eccentric_velocity_force_multiplier: 1.4,
            concentric_curviness: 0.6,
            eccentric_curviness: 0.9,
        }
    }
}

/// Builds the force–velocity curve f_V(ṽᴹ).
pub fn force_velocity(name: &str, p: &ForceVelocityParams) -> Result<SmoothCurve, ModelError> {
    let (corners, ends) = force_velocity_corners(name, p)?;
    Ok(SmoothCurve::from_corners(name, &corners, ends))
}

/// Builds the inverse force–velocity curve ṽᴹ(f_V) that OpenSim's
/// `ForceVelocityInverseCurve` gives an elastic-tendon Millard muscle: the
/// Bézier sections of [`force_velocity`] with x and y exchanged. Its end
/// slopes are 1/(slope at v_max), so both slopes at v_max must be positive.
pub fn force_velocity_inverse(
    name: &str,
    p: &ForceVelocityParams,
) -> Result<SmoothCurve, ModelError> {
    check(
        name,
        p.concentric_slope_at_vmax > SIGNIFICANT_REAL
            && p.eccentric_slope_at_vmax > SIGNIFICANT_REAL,
        "the inverse curve needs positive slopes at v_max",
    )?;
    let (corners, (x0, x1, y0, y1, d0, d1)) = force_velocity_corners(name, p)?;
    let swapped: Vec<_> = corners.iter().map(|(px, py)| (*py, *px)).collect();
    Ok(SmoothCurve::from_corners(
        name,
        &swapped,
        (y0, y1, x0, x1, 1.0 / d0, 1.0 / d1),
    ))
}

/// Simbody's `SignificantReal` for f64 (ε^(7/8)).
const SIGNIFICANT_REAL: f64 = 1.818_989_403_545_856_5e-14;

type Corners = Vec<([f64; 6], [f64; 6])>;
/// (x0, x1, y0, y1, slope at x0, slope at x1) of a curve's Bézier domain.
type Ends = (f64, f64, f64, f64, f64, f64);

/// Bézier corners and (x0, x1, y0, y1, slope0, slope1) of the force–velocity curve.
fn force_velocity_corners(
    name: &str,
    p: &ForceVelocityParams,
) -> Result<(Corners, Ends), ModelError> {
    let fmax_e = p.max_eccentric_velocity_force_multiplier;
    check(
        name,
        fmax_e > 1.0,
        "max_eccentric_velocity_force_multiplier must exceed 1",
    )?;
    check(
        name,
        p.concentric_slope_at_vmax >= 0.0 && p.concentric_slope_at_vmax < 1.0,
        "concentric_slope_at_vmax must be in [0, 1)",
    )?;
    check(
        name,
        p.concentric_slope_near_vmax > p.concentric_slope_at_vmax
            && p.concentric_slope_near_vmax < 1.0,
        "concentric_slope_near_vmax out of range",
    )?;
    check(
        name,
        p.isometric_slope > 1.0,
        "isometric_slope must exceed 1",
    )?;
    check(
        name,
        p.eccentric_slope_at_vmax >= 0.0 && p.eccentric_slope_at_vmax < fmax_e - 1.0,
        "eccentric_slope_at_vmax out of range",
    )?;
    check(
        name,
        p.eccentric_slope_near_vmax > p.eccentric_slope_at_vmax
            && p.eccentric_slope_near_vmax < fmax_e - 1.0,
        "eccentric_slope_near_vmax out of range",
    )?;
    check(
        name,
        (0.0..=1.0).contains(&p.concentric_curviness)
            && (0.0..=1.0).contains(&p.eccentric_curviness),
        "curviness must be in [0, 1]",
    )?;
    let cc = scale_curviness(p.concentric_curviness);
    let ce = scale_curviness(p.eccentric_curviness);
    let (xc, yc) = (-1.0, 0.0);
    let x_near_c = -0.9;
    let y_near_c = yc
        + 0.5 * p.concentric_slope_near_vmax * (x_near_c - xc)
        + 0.5 * p.concentric_slope_at_vmax * (x_near_c - xc);
    let (xe, ye) = (1.0, fmax_e);
    let x_near_e = 0.9;
    let y_near_e = ye
        + 0.5 * p.eccentric_slope_near_vmax * (x_near_e - xe)
        + 0.5 * p.eccentric_slope_at_vmax * (x_near_e - xe);
    let corners = vec![
        corner(
            name,
            (xc, yc, p.concentric_slope_at_vmax),
            (x_near_c, y_near_c, p.concentric_slope_near_vmax),
            cc,
        )?,
        corner(
            name,
            (x_near_c, y_near_c, p.concentric_slope_near_vmax),
            (0.0, 1.0, p.isometric_slope),
            cc,
        )?,
        corner(
            name,
            (0.0, 1.0, p.isometric_slope),
            (x_near_e, y_near_e, p.eccentric_slope_near_vmax),
            ce,
        )?,
        corner(
            name,
            (x_near_e, y_near_e, p.eccentric_slope_near_vmax),
            (xe, ye, p.eccentric_slope_at_vmax),
            ce,
        )?,
    ];
    Ok((
        corners,
        (
            xc,
            xe,
            yc,
            ye,
            p.concentric_slope_at_vmax,
            p.eccentric_slope_at_vmax,
        ),
    ))
}

/// Tendon force–length curve parameters (strain relative to l_ts).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TendonForceLengthParams {
    /// Tendon strain at F_max. Default 0.049.
    pub strain_at_one_norm_force: f64,
    /// Slope at F_max; `None` with the next two gives OpenSim's defaults.
    pub stiffness_at_one_norm_force: Option<f64>,
    /// Normalised force where the toe region ends.
    pub norm_force_at_toe_end: Option<f64>,
    /// Bend in [0, 1].
    pub curviness: Option<f64>,
}

impl Default for TendonForceLengthParams {
    fn default() -> Self {
        Self {
            strain_at_one_norm_force: 0.049,
            stiffness_at_one_norm_force: None,
            norm_force_at_toe_end: None,
            curviness: None,
        }
    }
}

/// Builds the tendon force–length curve f_T(l̃ᵀ).
pub fn tendon_force_length(
    name: &str,
    p: &TendonForceLengthParams,
) -> Result<SmoothCurve, ModelError> {
    let e_iso = p.strain_at_one_norm_force;
    let (k_iso, f_toe, curv) = match (
        p.stiffness_at_one_norm_force,
        p.norm_force_at_toe_end,
        p.curviness,
    ) {
        (Some(a), Some(b), Some(c)) => (a, b, c),
        (None, None, None) => (1.375 / e_iso, 2.0 / 3.0, 0.5),
        _ => {
            return Err(ModelError::InvalidCurve {
                curve: name.to_owned(),
                why: "stiffness_at_one_norm_force, norm_force_at_toe_end and curviness \
                      must all be given or all be absent"
                    .to_owned(),
            })
        }
    };
    check(
        name,
        e_iso > 0.0,
        "strain_at_one_norm_force must be positive",
    )?;
    check(
        name,
        f_toe > 0.0 && f_toe < 1.0,
        "norm_force_at_toe_end must be in (0, 1)",
    )?;
    check(
        name,
        k_iso > 1.0 / e_iso,
        "stiffness_at_one_norm_force too small",
    )?;
    check(
        name,
        (0.0..=1.0).contains(&curv),
        "curviness must be in [0, 1]",
    )?;
    let c = scale_curviness(curv);
    let x_iso = 1.0 + e_iso;
    let x_toe = (f_toe - 1.0) / k_iso + x_iso;
    let x_foot = 1.0 + (x_toe - 1.0) / 10.0;
    let y_toe_mid = f_toe * 0.5;
    let x_toe_mid = (y_toe_mid - 1.0) / k_iso + x_iso;
    let dydx_toe_mid = y_toe_mid / (x_toe_mid - x_foot);
    let x_toe_ctrl = x_foot + 0.5 * (x_toe_mid - x_foot);
    let y_toe_ctrl = dydx_toe_mid * (x_toe_ctrl - x_foot);
    let corners = [
        corner(
            name,
            (1.0, 0.0, 0.0),
            (x_toe_ctrl, y_toe_ctrl, dydx_toe_mid),
            c,
        )?,
        corner(
            name,
            (x_toe_ctrl, y_toe_ctrl, dydx_toe_mid),
            (x_toe, f_toe, k_iso),
            c,
        )?,
    ];
    Ok(SmoothCurve::from_corners(
        name,
        &corners,
        (1.0, x_toe, 0.0, f_toe, 0.0, k_iso),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn paper_fal() -> SmoothCurve {
        active_force_length(
            "fal",
            &ActiveForceLengthParams {
                min_norm_active_fiber_length: 0.53,
                transition_norm_fiber_length: 0.93,
                max_norm_active_fiber_length: 2.0,
                shallow_ascending_slope: 2.35,
                minimum_value: 0.0,
            },
        )
        .unwrap()
    }

    #[test]
    fn curves_are_equal_when_their_definitions_are() {
        let a = paper_fal();
        // Built twice: equal definitions in separate allocations.
        assert_eq!(a, paper_fal());
        assert_eq!(a, a.clone());
        assert_ne!(a, a.renamed("other"));
        let narrower = active_force_length(
            "fal",
            &ActiveForceLengthParams {
                min_norm_active_fiber_length: 0.53,
                transition_norm_fiber_length: 0.93,
                max_norm_active_fiber_length: 1.9,
                shallow_ascending_slope: 2.35,
                minimum_value: 0.0,
            },
        )
        .unwrap();
        assert_ne!(a, narrower);
        let fv = force_velocity("fv", &ForceVelocityParams::default()).unwrap();
        assert_eq!(
            fv,
            force_velocity("fv", &ForceVelocityParams::default()).unwrap()
        );
        assert_ne!(fv, a);
    }

    #[test]
    fn active_force_length_peaks_at_one_at_optimal_length() {
        let c = paper_fal();
        let p = c.eval(1.0);
        assert!((p.value - 1.0).abs() < 1e-12);
        assert!(p.slope.abs() < 1e-9);
    }

    #[test]
    fn force_velocity_is_one_at_zero_speed_with_isometric_slope() {
        let c = force_velocity("fv", &ForceVelocityParams::default()).unwrap();
        let p = c.eval(0.0);
        assert!((p.value - 1.0).abs() < 1e-12);
        assert!((p.slope - 5.0).abs() < 1e-9);
        assert!((c.value(-1.0)).abs() < 1e-12);
        assert!((c.value(1.0) - 1.4).abs() < 1e-12);
    }

    #[test]
    fn passive_curve_reaches_one_at_its_strain() {
        let c = fiber_force_length(
            "fpe",
            &FiberForceLengthParams {
                strain_at_zero_force: -0.199,
                strain_at_one_norm_force: 0.57,
                stiffness_at_low_force: Some(0.280884),
                stiffness_at_one_norm_force: Some(1.56047),
                curviness: Some(1.0),
            },
        )
        .unwrap();
        assert!(c.value(1.0 - 0.199).abs() < 1e-14);
        assert!((c.value(1.57) - 1.0).abs() < 1e-12);
        assert!((c.eval(2.0).slope - 1.56047).abs() < 1e-12);
    }

    #[test]
    fn tendon_curve_defaults_build() {
        let c = tendon_force_length("fse", &TendonForceLengthParams::default()).unwrap();
        assert!(c.value(1.0).abs() < 1e-14);
        assert!((c.value(1.049) - 1.0).abs() < 1e-9);
    }

    #[test]
    fn malformed_curve_is_an_error() {
        let p = ActiveForceLengthParams {
            transition_norm_fiber_length: 0.3,
            ..Default::default()
        };
        assert!(active_force_length("bad", &p).is_err());
    }

    #[test]
    fn tabulated_curves_match_the_exact_bezier() {
        let curves = [
            paper_fal(),
            force_velocity("fv", &ForceVelocityParams::default()).unwrap(),
            fiber_force_length(
                "fpe",
                &FiberForceLengthParams {
                    strain_at_zero_force: -0.199,
                    strain_at_one_norm_force: 0.57,
                    stiffness_at_low_force: Some(0.280884),
                    stiffness_at_one_norm_force: Some(1.56047),
                    curviness: Some(1.0),
                },
            )
            .unwrap(),
        ];
        for c in &curves {
            let (a, b) = c.domain();
            let (mut ev, mut es) = (0.0f64, 0.0f64);
            for i in 0..=100_000 {
                let x = a + (b - a) * i as f64 / 100_000.0;
                let (f, e) = (c.eval(x), c.eval_exact(x));
                ev = ev.max((f.value - e.value).abs());
                es = es.max((f.slope - e.slope).abs());
            }
            assert!(ev < 1e-10, "{}: value error {ev:e}", c.name());
            assert!(es < 1e-6, "{}: slope error {es:e}", c.name());
        }
    }

    proptest! {
        #[test]
        fn curve_slope_matches_finite_difference(x in 0.3f64..2.2) {
            let c = paper_fal();
            let h = 1e-6;
            let fd = (c.value(x + h) - c.value(x - h)) / (2.0 * h);
            prop_assert!((c.eval(x).slope - fd).abs() < 1e-5);
        }

        #[test]
        fn curves_are_continuous(x in -1.5f64..1.5) {
            let c = force_velocity("fv", &ForceVelocityParams::default()).unwrap();
            let h = 1e-9;
            prop_assert!((c.value(x + h) - c.value(x)).abs() < 1e-7);
        }
    }
}
