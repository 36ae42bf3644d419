//! Millard 2012 equilibrium muscle with a rigid tendon (Millard et al. 2013,
//! J Biomech Eng 135:021005), as OpenSim's `Millard2012EquilibriumMuscle`
//! evaluates it, and OpenSim's first-order activation dynamics
//! (`MuscleFirstOrderActivationDynamicModel`). The muscle knows nothing of paths.
//!
//! Rigid tendon: l_f = √(h² + (l_MT − l_ts)²) clamped below at l_min,
//! v_f = v_MT·cos φ, F_T = F_max (a·f_L(l̃)·f_V(ṽ) + f_PE(l̃) + β·ṽ)·cos φ ≥ 0.
//! Elastic tendon: l_f is a state; its derivative is the fibre velocity that
//! balances fibre and tendon, F_max (a·f_L·f_V(ṽ) + f_PE + β·ṽ)·cos φ =
//! F_max·f_T(l̃_T) — from the inverse f_V curve when β = 0 (classic Hill
//! model), by Newton's method when β > 0 (Millard's damped model).
//! Activation: ȧ = (u − â)/τ, â = clamp(a, a_min, 1),
//! τ = τ_act (0.5 + 1.5 â) when u > â, else τ_deact / (0.5 + 1.5 â).

use ocular_model::curves::SmoothCurve;
use ocular_model::Muscle;

/// Simbody's `SignificantReal` for f64 (ε^(7/8)).
const SIGNIFICANT_REAL: f64 = 1.818_989_403_545_856_5e-14;

/// Muscle state derived from path length, speed and activation.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MuscleState {
    /// Activation used for force (clamped to [a_min, 1]).
    pub activation: f64,
    /// Fibre length, m.
    pub fiber_length: f64,
    /// Fibre velocity, m/s.
    pub fiber_velocity: f64,
    /// Pennation angle cosine.
    pub cos_pennation: f64,
    /// Fibre force, N.
    pub fiber_force: f64,
    /// Tendon force (= path tension), N.
    pub tendon_force: f64,
}

/// Clamps activation to the muscle's valid interval.
#[inline]
pub fn clamp_activation(m: &Muscle, a: f64) -> f64 {
    a.clamp(m.minimum_activation, 1.0)
}

/// Activation used for force: the state, or the excitation when activation
/// dynamics are ignored.
#[inline]
pub fn effective_activation(m: &Muscle, state: f64, excitation: f64) -> f64 {
    if m.ignore_activation_dynamics {
        clamp_activation(m, excitation)
    } else {
        clamp_activation(m, state)
    }
}

/// ȧ for activation state `a` and excitation `u`, 1/s.
#[inline]
pub fn activation_derivative(m: &Muscle, a: f64, u: f64) -> f64 {
    if m.ignore_activation_dynamics {
        return 0.0;
    }
    let a = clamp_activation(m, a);
    let tau = if u > a {
        m.activation_time_constant * (0.5 + 1.5 * a)
    } else {
        m.deactivation_time_constant / (0.5 + 1.5 * a)
    };
    (u - a) / tau
}

/// The activation state (raw, unclamped) after `t` seconds at constant
/// excitation `u` from state `a0`: the exact solution of
/// ȧ = `activation_derivative`. Fixed-step integrators take activations
/// from here instead of from their stages, since ȧ depends on nothing else:
/// activation was the largest part of their error (RK4 with 3 substeps,
/// single_rIR: 0.153° with staged activations, 0.032° exact).
///
/// Inside [a_min, 1] activation (u > a) solves
/// τ_act [(0.5 + 1.5u) ln(w₀/w) − 1.5 (w₀ − w)] = t for w = u − a
/// (`rise_factor`); deactivation is a Riccati equation with roots u and −1/3:
/// (a − u)/(a + 1/3) decays as exp(−1.5 (u + 1/3) t / τ_deact). Outside the
/// interval the clamped â makes ȧ constant, so a moves linearly; an
/// excitation beyond the interval carries a across its end at a finite time,
/// where the next regime takes over.
pub fn activation_at(m: &Muscle, a0: f64, u: f64, t: f64) -> f64 {
    if m.ignore_activation_dynamics || t.is_nan() || t <= 0.0 {
        return a0;
    }
    let (lo, hi) = (m.minimum_activation, 1.0);
    let (mut a, mut left) = (a0, t);
    // At most three regimes: below lo, inside, beyond hi (or the reverse).
    for _ in 0..3 {
        if a < lo || a > hi {
            let edge = if a < lo { lo } else { hi };
            let rate = activation_derivative(m, a, u);
            let toward = (edge - a) * rate > 0.0;
            let reach = if toward {
                (edge - a) / rate
            } else {
                f64::INFINITY
            };
            if reach >= left {
                return a + rate * left;
            }
            a = edge;
            left -= reach;
            continue;
        }
        if u > a {
            let (end, reach) = if u > hi {
                (hi, activation_time(m, a, u, u - hi))
            } else {
                (u, f64::INFINITY)
            };
            if reach >= left {
                return activation_rise(m, a, u, left);
            }
            // Step just past the edge so the linear regime continues.
            a = end;
            left -= reach;
            if left > 0.0 {
                return a + activation_derivative(m, a, u) * left;
            }
            return a;
        }
        if u < a {
            let kappa = 1.5 * (u + 1.0 / 3.0) / m.deactivation_time_constant;
            if kappa.is_nan() || kappa <= 0.0 {
                return activation_by_rk4(m, a, u, left, 256);
            }
            let r0 = (a - u) / (a + 1.0 / 3.0);
            let reach = if u < lo {
                let r_lo = (lo - u) / (lo + 1.0 / 3.0);
                (r0 / r_lo).ln() / kappa
            } else {
                f64::INFINITY
            };
            if reach >= left {
                let r = r0 * (-kappa * left).exp();
                return (u + r / 3.0) / (1.0 - r);
            }
            a = lo;
            left -= reach;
            return a + activation_derivative(m, a, u) * left;
        }
        return a;
    }
    a
}

/// [`activation_at`] at `dt`, 2·`dt`, … into `out`, from `a0` at excitation
/// `u`. When `a0` and `u` both lie in [a_min, 1] no end is crossed, and the
/// points follow one another cheaply: deactivation multiplies its decaying
/// ratio by one exponential per call, and activation shrinks u − a by
/// `rise_factor` per point. The fixed-step integrators need
/// 4–6 points per muscle and control step; one [`activation_at`] each cost
/// 10 % of a step.
pub fn activation_path(m: &Muscle, a0: f64, u: f64, dt: f64, out: &mut [f64]) {
    let (lo, hi) = (m.minimum_activation, 1.0);
    let inside = (lo..=hi).contains(&a0) && (lo..=hi).contains(&u);
    if m.ignore_activation_dynamics || dt.is_nan() || dt <= 0.0 || (inside && u == a0) {
        out.fill(a0);
    } else if inside && u < a0 {
        // (a − u)/(a + 1/3) decays by the same factor each dt.
        let decay = (-1.5 * (u + 1.0 / 3.0) / m.deactivation_time_constant * dt).exp();
        let mut r = (a0 - u) / (a0 + 1.0 / 3.0);
        for o in out.iter_mut() {
            r *= decay;
            *o = (u + r / 3.0) / (1.0 - r);
        }
    } else if inside {
        // w = u − a shrinks by the same rule over each dt.
        let b = 0.5 + 1.5 * u;
        let rhs = dt / m.activation_time_constant;
        let mut w = u - a0;
        for o in out.iter_mut() {
            w *= rise_factor(b, w, rhs);
            *o = u - w;
        }
    } else {
        let mut a = a0;
        for o in out.iter_mut() {
            a = activation_at(m, a, u, dt);
            *o = a;
        }
    }
}

/// Time for activation from `a` (inside [a_min, 1], below `u`) to bring
/// u − a down to `w`, s.
fn activation_time(m: &Muscle, a: f64, u: f64, w: f64) -> f64 {
    let w0 = u - a;
    m.activation_time_constant * ((0.5 + 1.5 * u) * (w0 / w).ln() - 1.5 * (w0 - w))
}

/// Activation from `a` toward `u` > a after `t` s, with no edge crossed.
fn activation_rise(m: &Muscle, a: f64, u: f64, t: f64) -> f64 {
    let w = u - a;
    u - w * rise_factor(0.5 + 1.5 * u, w, t / m.activation_time_constant)
}

/// The factor e^(−δ) by which w = u − a shrinks while activation advances
/// τ_act·`rhs` seconds from w, with `b` = 0.5 + 1.5u: the root of
/// F(δ) = b δ − 1.5 w (1 − e^(−δ)) − rhs, increasing and convex, by Halley's
/// method.
fn rise_factor(b: f64, w: f64, rhs: f64) -> f64 {
    // F to second order in δ gives the start, kept within the root's bounds
    // rhs/b ≤ δ ≤ rhs/(b − 1.5 w).
    let beta = b - 1.5 * w;
    let d0 = rhs / beta;
    let mut d = (d0 - 0.75 * w * d0 * d0 / beta).max(rhs / b);
    let mut e = (-d).exp();
    for _ in 0..50 {
        let f = b * d - 1.5 * w * (1.0 - e) - rhs;
        let f1 = b - 1.5 * w * e;
        let f2 = 1.5 * w * e;
        let step = 2.0 * f * f1 / (2.0 * f1 * f1 - f * f2);
        d -= step;
        if step.abs() <= 1e-5 {
            // Halley's error after a step s is O(s³), below 1e-15 here, and
            // e^s to third order is exact at this size.
            e *= 1.0 + step * (1.0 + step * (0.5 + step / 6.0));
            break;
        }
        e = (-d).exp();
    }
    e
}

/// Activation after `t` s by RK4 in `n` steps: for excitations below −1/3
/// (possible with a negative `min_control`), where the deactivation closed
/// form does not apply, and as the tests' reference.
fn activation_by_rk4(m: &Muscle, mut a: f64, u: f64, t: f64, n: usize) -> f64 {
    let h = t / n as f64;
    for _ in 0..n {
        let k1 = activation_derivative(m, a, u);
        let k2 = activation_derivative(m, a + 0.5 * h * k1, u);
        let k3 = activation_derivative(m, a + 0.5 * h * k2, u);
        let k4 = activation_derivative(m, a + h * k3, u);
        a += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
    }
    a
}

/// Evaluates the rigid-tendon muscle for path length `lmt` (m) and lengthening
/// speed `vmt` (m/s) at activation `a` (already clamped).
#[inline(always)]
pub fn rigid_tendon(m: &Muscle, lmt: f64, vmt: f64, a: f64) -> MuscleState {
    let lopt = m.optimal_fiber_length;
    let h = m.parallelogram_height;
    let along = lmt - m.tendon_slack_length;
    let raw = if h == 0.0 {
        along.max(0.0)
    } else if along >= 0.0 {
        (h * h + along * along).sqrt()
    } else {
        0.0
    };
    let lf = raw.max(m.minimum_fiber_length);
    let (cos_phi, _) = pennation(m, lf);
    let tendon_length = lmt - lf * cos_phi;
    let (dlce, fv) = if tendon_length < m.tendon_slack_length - SIGNIFICANT_REAL {
        (0.0, 1.0)
    } else {
        let dlce = vmt * cos_phi;
        let n = dlce / (lopt * m.max_contraction_velocity);
        (dlce, m.force_velocity.value(n))
    };
    let clamped = (lf <= m.minimum_fiber_length && dlce <= 0.0) || lf < m.minimum_fiber_length;
    if clamped {
        return MuscleState {
            activation: a,
            fiber_length: lf,
            fiber_velocity: 0.0,
            cos_pennation: cos_phi,
            fiber_force: 0.0,
            tendon_force: 0.0,
        };
    }
    let nl = lf / lopt;
    let nv = dlce / (lopt * m.max_contraction_velocity);
    let fmax = m.max_isometric_force;
    let active = fmax * a * m.active_force_length.value(nl) * fv;
    let passive = fmax * m.fiber_force_length.value(nl);
    let damping = fmax * m.fiber_damping * nv;
    // A rigid tendon cannot push: saturate the damping so the fibre stays tensile.
    let fm = (active + passive + damping).max(0.0);
    MuscleState {
        activation: a,
        fiber_length: lf,
        fiber_velocity: dlce,
        cos_pennation: cos_phi,
        fiber_force: fm,
        tendon_force: fm * cos_phi,
    }
}

/// Pennation (cos φ, sin φ) of a fibre of length `lf` (already clamped),
/// fixed-width parallelogram capped at the maximum angle.
#[inline]
fn pennation(m: &Muscle, lf: f64) -> (f64, f64) {
    let h = m.parallelogram_height;
    if h == 0.0 {
        return (1.0, 0.0);
    }
    let sin_phi = (h / lf).min(m.maximum_pennation_angle.sin());
    ((1.0 - sin_phi * sin_phi).sqrt(), sin_phi)
}

/// Evaluates an elastic-tendon muscle with fibre-length state `lf_state` (m)
/// for path length `lmt` (m) and activation `a` (already clamped), with its
/// inverse force–velocity curve `fv_inv`. The returned `fiber_velocity` is the
/// state's derivative; it is NaN when the damped model's velocity solve does
/// not converge (OpenSim stops there), which makes the step fail cleanly.
// Inlined although rigid tendons never take it: called out of line, it
// slowed the rigid-tendon evaluation at the same instruction count.
#[inline(always)]
pub fn elastic_tendon(
    m: &Muscle,
    fv_inv: &SmoothCurve,
    lmt: f64,
    a: f64,
    lf_state: f64,
) -> MuscleState {
    let lopt = m.optimal_fiber_length;
    let fmax = m.max_isometric_force;
    let lf = lf_state.max(m.minimum_fiber_length);
    let (cos_phi, _) = pennation(m, lf);
    let nl = lf / lopt;
    let tendon_length = lmt - lf * cos_phi;
    let fse = m
        .tendon_force_length
        .value(tendon_length / m.tendon_slack_length);
    let fal = m.active_force_length.value(nl);
    let fpe = m.fiber_force_length.value(nl);
    let beta = m.fiber_damping;
    let (nv, fv) = if beta == 0.0 {
        let fv = (fse / cos_phi - fpe) / (a * fal);
        (fv_inv.value(fv), fv)
    } else {
        damped_velocity(m, fv_inv, a, fal, fpe, fse, cos_phi)
    };
    let dlce = nv * m.max_contraction_velocity * lopt;
    let clamped = (lf <= m.minimum_fiber_length && dlce <= 0.0) || lf < m.minimum_fiber_length;
    // A clamped fibre neither moves nor pulls; the tendon still does.
    let (dlce, fiber_force) = if clamped {
        (0.0, 0.0)
    } else {
        (dlce, fmax * (a * fal * fv + fpe + beta * nv))
    };
    MuscleState {
        activation: a,
        fiber_length: lf,
        fiber_velocity: dlce,
        cos_pennation: cos_phi,
        fiber_force,
        tendon_force: fse * fmax,
    }
}

/// Normalised fibre velocity and f_V of the damped model by Newton's method
/// on the equilibrium, from the undamped solution (OpenSim's iteration: 20
/// steps, tolerance 1e-10·F_max); NaN velocity if it does not converge.
fn damped_velocity(
    m: &Muscle,
    fv_inv: &SmoothCurve,
    a: f64,
    fal: f64,
    fpe: f64,
    fse: f64,
    cos_phi: f64,
) -> (f64, f64) {
    let fmax = m.max_isometric_force;
    let beta = m.fiber_damping;
    let tol = (1e-10 * fmax).max(100.0 * SIGNIFICANT_REAL);
    let guess = (fse / cos_phi.max(0.01) - fpe) / (a.max(0.01) * fal.max(0.01));
    let mut nv = fv_inv.value(guess).clamp(-1.0, 1.0);
    let mut fv = 0.0;
    let mut err = f64::INFINITY;
    for _ in 0..20 {
        if err.abs() <= tol {
            break;
        }
        let c = m.force_velocity.eval(nv);
        fv = c.value;
        err = fmax * (a * fal * fv + fpe + beta * nv) * cos_phi - fse * fmax;
        let derr = fmax * (a * fal * c.slope + beta) * cos_phi;
        if err.abs() > tol && derr.abs() > SIGNIFICANT_REAL {
            nv -= err / derr;
        } else if derr.abs() <= SIGNIFICANT_REAL {
            break;
        }
    }
    if err.abs() <= tol {
        (nv, fv)
    } else {
        (f64::NAN, fv)
    }
}

/// Why a fibre-tendon equilibrium could not be found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoEquilibrium {
    /// Remaining force error, N.
    pub error: f64,
    /// Fibre length reached, m.
    pub fiber_length: f64,
}

/// The fibre length (m) at which an elastic-tendon muscle of path length
/// `lmt` (m) and activation `a` (clamped) is in static equilibrium — fibre
/// and tendon at rest, fibre force along the tendon equal to tendon force —
/// by OpenSim's damped Newton iteration (`estimateMuscleFiberState` with a
/// static solution: 200 iterations, tolerance 1e-8·F_max, step halving).
/// A fibre driven to its minimum length returns that length, as OpenSim does.
pub fn static_equilibrium(m: &Muscle, lmt: f64, a: f64) -> Result<f64, NoEquilibrium> {
    const SQRT_EPS: f64 = 1.490_116_119_384_765_6e-8;
    let fmax = m.max_isometric_force;
    let lopt = m.optimal_fiber_length;
    let tsl = m.tendon_slack_length;
    let h = m.parallelogram_height;
    let lmin = m.minimum_fiber_length;
    let tol = (1e-8 * fmax).max(10.0 * SIGNIFICANT_REAL);

    // Position-level quantities at fibre length `lce`.
    struct At {
        cos: f64,
        sin: f64,
        ferr: f64,
        fm: f64,
    }
    let at = |lce: f64| -> At {
        let (cos, sin) = pennation(m, lce);
        let nl = lce / lopt;
        let fal = m.active_force_length.value(nl);
        let fpe = m.fiber_force_length.value(nl);
        let fse = m.tendon_force_length.value((lmt - lce * cos) / tsl);
        let fm = fmax * (a * fal + fpe);
        At {
            cos,
            sin,
            ferr: fm * cos - fse * fmax,
            fm,
        }
    };
    // d(force error)/d(fibre length).
    let slope = |lce: f64, p: &At| -> f64 {
        let nl = lce / lopt;
        let dfal = m.active_force_length.eval(nl).slope;
        let dfpe = m.fiber_force_length.eval(nl).slope;
        let dfse = m.tendon_force_length.eval((lmt - lce * p.cos) / tsl).slope;
        let dphi = if h == 0.0 || lce <= h {
            0.0
        } else {
            let r = h / lce;
            (-r / lce) / (1.0 - r * r).sqrt()
        };
        let dfm = fmax * (a * dfal + dfpe) / lopt;
        let dfm_at = dfm * p.cos - p.fm * p.sin * dphi;
        let dft = dfse * fmax / tsl * (lce * p.sin * dphi - p.cos);
        dfm_at - dft
    };

    // Start from a tendon stretched by 1 %.
    let along = lmt - 1.01 * tsl;
    let mut lce = if along >= 0.0 {
        (h * h + along * along).sqrt()
    } else {
        0.0
    }
    .max(lmin);
    let mut p = at(lce);
    let mut d = slope(lce, &p);
    let (mut ferr_prev, mut lce_prev) = (p.ferr, lce);
    let mut iter = 0;
    while p.ferr.abs() > tol && iter < 200 {
        let mut step = 1.0;
        while p.ferr.abs() >= ferr_prev.abs() {
            let delta = -step * ferr_prev / d;
            if delta.abs() > SIGNIFICANT_REAL {
                lce = lce_prev + delta;
            } else {
                // Stalled: nudge from the other side, then re-linearise.
                let sign = if delta > 0.0 {
                    1.0
                } else if delta < 0.0 {
                    -1.0
                } else {
                    0.0
                };
                lce = lce_prev - sign * SQRT_EPS;
                step = 0.0;
            }
            lce = lce.max(lmin);
            p = at(lce);
            if step <= SQRT_EPS {
                break;
            }
            step *= 0.5;
        }
        ferr_prev = p.ferr;
        lce_prev = lce;
        d = slope(lce, &p);
        iter += 1;
    }
    if p.ferr.abs() < tol {
        Ok(lce.max(lmin))
    } else if lce <= lmin {
        Ok(lmin)
    } else {
        Err(NoEquilibrium {
            error: p.ferr,
            fiber_length: lce,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn muscle() -> Muscle {
        ocular_model::default_model()
            .expect("embedded model")
            .muscles
            .remove(0)
    }

    #[test]
    fn activation_in_closed_form_solves_the_activation_ode() {
        let m = muscle();
        let lo = m.minimum_activation;
        // Every regime: below a_min, inside, at and beyond both ends, rising
        // and falling, crossing an end within the interval or not.
        let starts = [-0.05, 0.5 * lo, lo, 0.05, 0.5, 0.999, 1.0, 1.2];
        let excitations = [0.0, 0.5 * lo, lo, 0.05, 0.5, 1.0];
        let times = [1e-4, 1.6e-3, 5e-3, 0.01, 0.1];
        for &a0 in &starts {
            for &u in &excitations {
                for &t in &times {
                    let exact = activation_at(&m, a0, u, t);
                    // The ODE is only C⁰ at the interval's ends: many steps.
                    let reference = activation_by_rk4(&m, a0, u, t, 20_000);
                    assert!(
                        (exact - reference).abs() < 1e-9,
                        "a0 {a0} u {u} t {t}: {exact} against {reference}"
                    );
                }
            }
        }
        assert_eq!(activation_at(&m, 0.3, 1.0, 0.0), 0.3);
    }

    #[test]
    fn activation_in_closed_form_composes_over_time() {
        let m = muscle();
        for &(a0, u) in &[
            (0.05, 1.0),
            (0.9, 0.0),
            (0.3, 0.3),
            (0.5 * m.minimum_activation, 0.7),
        ] {
            let whole = activation_at(&m, a0, u, 0.01);
            let mut a = a0;
            for _ in 0..6 {
                a = activation_at(&m, a, u, 0.01 / 6.0);
            }
            assert!(
                (whole - a).abs() < 1e-13,
                "a0 {a0} u {u}: {whole} against {a}"
            );
        }
    }

    #[test]
    fn activation_paths_follow_the_closed_form_point_by_point() {
        let m = muscle();
        let lo = m.minimum_activation;
        for &a0 in &[0.5 * lo, lo, 0.05, 0.3, 0.5, 0.999, 1.0, 1.2] {
            for &u in &[0.0, 0.5 * lo, lo, 0.05, 0.3, 0.7, 1.0] {
                for &dt in &[1e-4, 0.01 / 6.0, 0.0025, 0.01] {
                    let mut path = [0.0; 6];
                    activation_path(&m, a0, u, dt, &mut path);
                    for (j, p) in path.iter().enumerate() {
                        let exact = activation_at(&m, a0, u, dt * (j + 1) as f64);
                        assert!(
                            (p - exact).abs() < 1e-13,
                            "a0 {a0} u {u} dt {dt} point {j}: {p} against {exact}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn ignored_activation_dynamics_hold_the_state() {
        let mut m = muscle();
        m.ignore_activation_dynamics = true;
        assert_eq!(activation_at(&m, 0.2, 1.0, 0.01), 0.2);
    }
}
