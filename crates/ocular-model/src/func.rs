//! Scalar functions of one coordinate, used by moving path points.
//!
//! `SimmSpline` is the classic Forsythe–Malcolm–Moler cubic spline (end third
//! derivatives matched to divided differences), which is what OpenSim's
//! `SimmSpline` evaluates; beyond its knots it extrapolates linearly with the
//! end slopes. Written here because moving-pulley geometry must match OpenSim
//! to round-off, including its end conditions and extrapolation.

use glam::DVec3;

use crate::ModelError;

/// Knot spacing below which OpenSim treats two abscissae as coincident.
const TINY_SPACING: f64 = 1e-7;
/// Tolerance with which an abscissa counts as sitting on an end knot.
const ROUNDOFF: f64 = 2e-13;

/// A function y(x) of one coordinate value x (rad or m).
#[derive(Debug, Clone, PartialEq)]
pub enum Func1 {
    /// y = value.
    Constant(f64),
    /// y = slope·x + intercept.
    Linear {
        /// dy/dx.
        slope: f64,
        /// y at x = 0.
        intercept: f64,
    },
    /// Cubic spline through knots.
    Spline(CubicSpline),
}

impl Func1 {
    /// Value at `x`.
    #[inline]
    pub fn value(&self, x: f64) -> f64 {
        match self {
            Func1::Constant(c) => *c,
            Func1::Linear { slope, intercept } => slope * x + intercept,
            Func1::Spline(s) => s.value(x),
        }
    }

    /// First derivative dy/dx at `x`.
    #[inline]
    pub fn derivative(&self, x: f64) -> f64 {
        match self {
            Func1::Constant(_) => 0.0,
            Func1::Linear { slope, .. } => *slope,
            Func1::Spline(s) => s.derivative(x),
        }
    }

    /// Second derivative d²y/dx² at `x` (0 outside a spline's knots, where
    /// it extrapolates linearly).
    #[inline]
    pub fn second_derivative(&self, x: f64) -> f64 {
        match self {
            Func1::Constant(_) | Func1::Linear { .. } => 0.0,
            Func1::Spline(s) => s.second_derivative(x),
        }
    }

    /// Value at `xv` and derivative at `xd` (OpenSim's moving points take the
    /// value at the range-clamped coordinate and the slope at the raw one).
    #[inline]
    pub fn value_and_derivative(&self, xv: f64, xd: f64) -> (f64, f64) {
        match self {
            Func1::Constant(c) => (*c, 0.0),
            Func1::Linear { slope, intercept } => (slope * xv + intercept, *slope),
            Func1::Spline(s) => s.value_and_derivative(xv, xd),
        }
    }
}

/// Piecewise cubic y = y_k + b_k·dx + c_k·dx² + d_k·dx³ on [x_k, x_{k+1}].
#[derive(Debug, Clone, PartialEq)]
pub struct CubicSpline {
    x: Vec<f64>,
    y: Vec<f64>,
    b: Vec<f64>,
    c: Vec<f64>,
    d: Vec<f64>,
}

impl CubicSpline {
    /// Builds the spline through `(x[i], y[i])`; `x` must be strictly increasing.
    pub fn new(name: &str, x: Vec<f64>, y: Vec<f64>) -> Result<Self, ModelError> {
        let bad = |why: &str| ModelError::InvalidCurve {
            curve: name.to_owned(),
            why: why.to_owned(),
        };
        if x.len() != y.len() {
            return Err(bad("x and y have different lengths"));
        }
        if x.len() < 2 {
            return Err(bad("a spline needs at least two knots"));
        }
        if x.iter().chain(y.iter()).any(|v| !v.is_finite()) {
            return Err(bad("knots must be finite"));
        }
        if x.windows(2).any(|w| w[1] <= w[0]) {
            return Err(bad("x must be strictly increasing"));
        }
        let n = x.len();
        let mut b = vec![0.0; n];
        let mut c = vec![0.0; n];
        let mut d = vec![0.0; n];
        if n == 2 {
            let t = (x[1] - x[0]).max(TINY_SPACING);
            b[0] = (y[1] - y[0]) / t;
            b[1] = b[0];
            return Ok(Self { x, y, b, c, d });
        }
        let nm1 = n - 1;
        let nm2 = n - 2;
        // Tridiagonal system: b diagonal, d off-diagonal, c right-hand side.
        d[0] = (x[1] - x[0]).max(TINY_SPACING);
        c[1] = (y[1] - y[0]) / d[0];
        for i in 1..nm1 {
            d[i] = (x[i + 1] - x[i]).max(TINY_SPACING);
            b[i] = 2.0 * (d[i - 1] + d[i]);
            c[i + 1] = (y[i + 1] - y[i]) / d[i];
            c[i] = c[i + 1] - c[i];
        }
        b[0] = -d[0];
        b[nm1] = -d[nm2];
        c[0] = 0.0;
        c[nm1] = 0.0;
        if n > 3 {
            let d31 = (x[3] - x[1]).max(TINY_SPACING);
            let d20 = (x[2] - x[0]).max(TINY_SPACING);
            let d1 = (x[nm1] - x[n - 3]).max(TINY_SPACING);
            let d2 = (x[nm2] - x[n - 4]).max(TINY_SPACING);
            let d30 = (x[3] - x[0]).max(TINY_SPACING);
            let d3 = (x[nm1] - x[n - 4]).max(TINY_SPACING);
            c[0] = c[2] / d31 - c[1] / d20;
            c[nm1] = c[nm2] / d1 - c[n - 3] / d2;
            c[0] = c[0] * d[0] * d[0] / d30;
            c[nm1] = -c[nm1] * d[nm2] * d[nm2] / d3;
        }
        for i in 1..n {
            let t = d[i - 1] / b[i - 1];
            b[i] -= t * d[i - 1];
            c[i] -= t * c[i - 1];
        }
        c[nm1] /= b[nm1];
        for j in 0..nm1 {
            let i = nm2 - j;
            c[i] = (c[i] - d[i] * c[i + 1]) / b[i];
        }
        b[nm1] = (y[nm1] - y[nm2]) / d[nm2] + d[nm2] * (c[nm2] + 2.0 * c[nm1]);
        for i in 0..nm1 {
            b[i] = (y[i + 1] - y[i]) / d[i] - d[i] * (c[i + 1] + 2.0 * c[i]);
            d[i] = (c[i + 1] - c[i]) / d[i];
            c[i] *= 3.0;
        }
        c[nm1] *= 3.0;
        d[nm1] = d[nm2];
        Ok(Self { x, y, b, c, d })
    }

    /// Knot abscissae.
    pub fn knots(&self) -> &[f64] {
        &self.x
    }

    #[inline]
    fn interval(&self, x: f64) -> usize {
        let n = self.x.len();
        if n < 3 {
            return 0;
        }
        // Last interval whose left knot is <= x.
        let k = self.x.partition_point(|&xk| xk <= x);
        k.saturating_sub(1).min(n - 2)
    }

    /// Value at `x`; linear extrapolation outside the knots.
    #[inline]
    pub fn value(&self, x: f64) -> f64 {
        let n = self.x.len();
        if x < self.x[0] {
            return self.y[0] + (x - self.x[0]) * self.b[0];
        }
        if x > self.x[n - 1] {
            return self.y[n - 1] + (x - self.x[n - 1]) * self.b[n - 1];
        }
        if (x - self.x[0]).abs() <= ROUNDOFF {
            return self.y[0];
        }
        if (x - self.x[n - 1]).abs() <= ROUNDOFF {
            return self.y[n - 1];
        }
        let k = self.interval(x);
        let dx = x - self.x[k];
        self.y[k] + dx * (self.b[k] + dx * (self.c[k] + dx * self.d[k]))
    }

    /// Value at `xv` and first derivative at `xd` in one pass; same results
    /// as [`CubicSpline::value`] and [`CubicSpline::derivative`].
    #[inline]
    pub fn value_and_derivative(&self, xv: f64, xd: f64) -> (f64, f64) {
        let n = self.x.len();
        let (x0, xn) = (self.x[0], self.x[n - 1]);
        let interior =
            |x: f64| x > x0 && x < xn && (x - x0).abs() > ROUNDOFF && (x - xn).abs() > ROUNDOFF;
        if !(interior(xv) && interior(xd)) {
            return (self.value(xv), self.derivative(xd));
        }
        // Interval search by a short linear scan: moving-point splines have few knots.
        let find = |x: f64| {
            let mut k = 0;
            while k + 2 < n && x >= self.x[k + 1] {
                k += 1;
            }
            k
        };
        let kv = find(xv);
        let kd = if xd == xv { kv } else { find(xd) };
        let dv = xv - self.x[kv];
        let value = self.y[kv] + dv * (self.b[kv] + dv * (self.c[kv] + dv * self.d[kv]));
        let dd = xd - self.x[kd];
        let slope = self.b[kd] + dd * (2.0 * self.c[kd] + 3.0 * dd * self.d[kd]);
        (value, slope)
    }

    /// Second derivative at `x`; 0 outside the knots (linear extrapolation).
    #[inline]
    pub fn second_derivative(&self, x: f64) -> f64 {
        let n = self.x.len();
        if x < self.x[0] || x > self.x[n - 1] {
            return 0.0;
        }
        let k = self.interval(x);
        let dx = x - self.x[k];
        2.0 * self.c[k] + 6.0 * dx * self.d[k]
    }

    /// First derivative at `x`; the end slopes outside the knots.
    #[inline]
    pub fn derivative(&self, x: f64) -> f64 {
        let n = self.x.len();
        if x < self.x[0] || (x - self.x[0]).abs() <= ROUNDOFF {
            return self.b[0];
        }
        if x > self.x[n - 1] || (x - self.x[n - 1]).abs() <= ROUNDOFF {
            return self.b[n - 1];
        }
        let k = self.interval(x);
        let dx = x - self.x[k];
        self.b[k] + dx * (2.0 * self.c[k] + 3.0 * dx * self.d[k])
    }
}

/// Three splines evaluated together on common knots: the x, y, z of a
/// moving path point. Same results as evaluating each [`CubicSpline`] (to
/// round-off where knots were inserted).
#[derive(Debug, Clone, PartialEq)]
pub struct Spline3 {
    x: Vec<f64>,
    y: Vec<DVec3>,
    b: Vec<DVec3>,
    c: Vec<DVec3>,
    d: Vec<DVec3>,
}

impl Spline3 {
    /// Packs three splines that share their end knots, re-expressing each on
    /// the union of their knots (a cubic piece re-centred at an inserted knot
    /// is the same polynomial, so values agree to round-off); `None` for
    /// other functions.
    pub fn pack(f: &[Func1; 3]) -> Option<Self> {
        let [Func1::Spline(a), Func1::Spline(b), Func1::Spline(c)] = f else {
            return None;
        };
        let ends = |s: &CubicSpline| (s.x[0], s.x[s.x.len() - 1]);
        if ends(a) != ends(b) || ends(a) != ends(c) {
            return None;
        }
        let mut x: Vec<f64> = [a, b, c].iter().flat_map(|s| s.x.iter().copied()).collect();
        x.sort_by(f64::total_cmp);
        x.dedup();
        let n = x.len();
        // Coefficients of spline `s` at union knot `i`: its own where the knot
        // is its own (always at the ends), else its piece Taylor-shifted.
        let at = |s: &CubicSpline, i: usize| -> [f64; 4] {
            let xi = x[i];
            if let Some(k) = s.x.iter().position(|&v| v == xi) {
                return [s.y[k], s.b[k], s.c[k], s.d[k]];
            }
            let k = s.interval(xi);
            let h = xi - s.x[k];
            let (y, b, c, d) = (s.y[k], s.b[k], s.c[k], s.d[k]);
            [
                y + h * (b + h * (c + h * d)),
                b + h * (2.0 * c + 3.0 * h * d),
                c + 3.0 * h * d,
                d,
            ]
        };
        let mut out = Self {
            x: x.clone(),
            y: Vec::with_capacity(n),
            b: Vec::with_capacity(n),
            c: Vec::with_capacity(n),
            d: Vec::with_capacity(n),
        };
        for i in 0..n {
            let (ca, cb, cc) = (at(a, i), at(b, i), at(c, i));
            let v = |j: usize| DVec3::new(ca[j], cb[j], cc[j]);
            out.y.push(v(0));
            out.b.push(v(1));
            out.c.push(v(2));
            out.d.push(v(3));
        }
        Some(out)
    }

    /// Values at `xv` and derivatives at `xd`.
    #[inline(always)] // hot: keep it in the evaluation loop when the path table also calls it
    pub fn eval(&self, xv: f64, xd: f64) -> (DVec3, DVec3) {
        let n = self.x.len();
        let (x0, xn) = (self.x[0], self.x[n - 1]);
        let value = if xv < x0 {
            self.y[0] + self.b[0] * (xv - x0)
        } else if xv > xn {
            self.y[n - 1] + self.b[n - 1] * (xv - xn)
        } else if (xv - x0).abs() <= ROUNDOFF {
            self.y[0]
        } else if (xv - xn).abs() <= ROUNDOFF {
            self.y[n - 1]
        } else {
            let k = self.find(xv);
            let dx = xv - self.x[k];
            self.y[k] + (self.b[k] + (self.c[k] + self.d[k] * dx) * dx) * dx
        };
        let slope = if xd < x0 || (xd - x0).abs() <= ROUNDOFF {
            self.b[0]
        } else if xd > xn || (xd - xn).abs() <= ROUNDOFF {
            self.b[n - 1]
        } else {
            let k = self.find(xd);
            let dx = xd - self.x[k];
            self.b[k] + (2.0 * self.c[k] + 3.0 * dx * self.d[k]) * dx
        };
        (value, slope)
    }

    #[inline]
    fn find(&self, x: f64) -> usize {
        let n = self.x.len();
        let mut k = 0;
        while k + 2 < n && x >= self.x[k + 1] {
            k += 1;
        }
        k
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spline_interpolates_its_knots() {
        let s =
            CubicSpline::new("t", vec![-1.0, 0.0, 0.5, 2.0], vec![1.0, -1.0, 0.3, 4.0]).unwrap();
        for (x, y) in [(-1.0, 1.0), (0.0, -1.0), (0.5, 0.3), (2.0, 4.0)] {
            assert!((s.value(x) - y).abs() < 1e-12, "{x}");
        }
    }

    #[test]
    fn spline_reproduces_a_cubic_exactly() {
        // The divided-difference end conditions make cubics exact with >= 4 knots.
        let f = |x: f64| 0.5 * x * x * x - x * x + 2.0 * x - 1.0;
        let xs = vec![-2.0, -0.5, 0.0, 1.0, 1.7, 3.0];
        let ys = xs.iter().map(|&x| f(x)).collect();
        let s = CubicSpline::new("t", xs, ys).unwrap();
        for i in 0..50 {
            let x = -2.0 + 5.0 * i as f64 / 49.0;
            assert!((s.value(x) - f(x)).abs() < 1e-10, "{x}");
        }
    }

    #[test]
    fn spline_derivative_matches_finite_difference() {
        let s = CubicSpline::new("t", vec![-0.7, 0.0, 0.7], vec![0.0668, 0.0698, 0.0718]).unwrap();
        for i in 1..40 {
            let x = -0.69 + 1.38 * i as f64 / 40.0;
            let h = 1e-6;
            let fd = (s.value(x + h) - s.value(x - h)) / (2.0 * h);
            assert!((s.derivative(x) - fd).abs() < 1e-8, "{x}");
        }
    }

    #[test]
    fn combined_evaluation_equals_separate_calls() {
        let s =
            CubicSpline::new("t", vec![-1.0, -0.2, 0.5, 2.0], vec![1.0, -1.0, 0.3, 4.0]).unwrap();
        for i in 0..=400 {
            let x = -1.5 + 4.0 * i as f64 / 400.0;
            let (v, d) = s.value_and_derivative(x, x * 0.9);
            assert_eq!(v, s.value(x), "{x}");
            assert_eq!(d, s.derivative(x * 0.9), "{x}");
        }
    }

    #[test]
    fn packed_splines_equal_separate_ones() {
        let xs = vec![-0.698132, 0.0, 0.698132];
        let f = [
            Func1::Spline(CubicSpline::new("x", xs.clone(), vec![0.0668, 0.0698, 0.0718]).unwrap()),
            Func1::Spline(CubicSpline::new("y", xs.clone(), vec![0.0521, 0.0503, 0.0493]).unwrap()),
            Func1::Spline(CubicSpline::new("z", xs, vec![0.0416, 0.042, 0.0428]).unwrap()),
        ];
        assert_packs_exactly(&f, 300);
    }

    /// Packed values (at the range-clamped q) and slopes (at the raw q) equal
    /// the separate splines' over q ∈ [−1, 1].
    fn assert_packs_exactly(f: &[Func1; 3], samples: usize) {
        let p = Spline3::pack(f).unwrap();
        for i in 0..=samples {
            let q = -1.0 + 2.0 * i as f64 / samples as f64;
            let qc = q.clamp(-0.698132, 0.698132);
            let (v, d) = p.eval(qc, q);
            for (k, fk) in f.iter().enumerate() {
                assert!((v[k] - fk.value(qc)).abs() < 1e-16, "{q}");
                assert!((d[k] - fk.derivative(q)).abs() < 1e-15, "{q}");
            }
        }
    }

    #[test]
    fn splines_with_different_interior_knots_pack_onto_their_union() {
        // As the paper's pulleys: a 3-knot x(q) with 2-knot y(q), z(q).
        let f = [
            Func1::Spline(
                CubicSpline::new(
                    "x",
                    vec![-0.698132, 0.0, 0.698132],
                    vec![0.0668, 0.0698, 0.0718],
                )
                .unwrap(),
            ),
            Func1::Spline(
                CubicSpline::new("y", vec![-0.698132, 0.698132], vec![0.0521, 0.0493]).unwrap(),
            ),
            Func1::Spline(
                CubicSpline::new(
                    "z",
                    vec![-0.698132, 0.2, 0.698132],
                    vec![0.0416, 0.0422, 0.0428],
                )
                .unwrap(),
            ),
        ];
        assert_packs_exactly(&f, 400);
        // Different end knots do not pack.
        let g = [
            f[0].clone(),
            f[1].clone(),
            Func1::Spline(CubicSpline::new("z", vec![-0.5, 0.698132], vec![0.0, 1.0]).unwrap()),
        ];
        assert!(Spline3::pack(&g).is_none());
    }

    #[test]
    fn two_knot_spline_is_linear_and_extrapolates() {
        let s = CubicSpline::new("t", vec![0.0, 2.0], vec![1.0, 5.0]).unwrap();
        assert!((s.value(1.0) - 3.0).abs() < 1e-15);
        assert!((s.value(3.0) - 7.0).abs() < 1e-15);
        assert!((s.derivative(-4.0) - 2.0).abs() < 1e-15);
    }

    #[test]
    fn decreasing_knots_are_rejected() {
        assert!(CubicSpline::new("t", vec![0.0, 0.0], vec![1.0, 2.0]).is_err());
    }
}
