//! Adaptive integration of a control interval with error control.

use std::sync::Arc;

use ocular_model::Model;

use crate::data::Data;
use crate::error::SimError;
use crate::forward::{evaluate_part, WHOLE};
use crate::integrator::{near_singular, Integrator, Tableau, DEFAULT_TOLERANCE, TSIT5};
use crate::muscle::{activation_at, activation_derivative};

const MAX_ADAPTIVE_STEPS: usize = 100_000;

/// The adaptive tolerance's factor while a globe is within 20° of the Euler
/// pole (|cos q₂| < `integrator::SINGULAR_COS`).
const POLE_TOLERANCE_FACTOR: f64 = 0.01;

/// An interval that fixed steps hand over runs under the default integrator.
pub(crate) fn hand_over(
    model: &Model,
    data: &mut Data,
    dt: f64,
    part: usize,
) -> Result<(), SimError> {
    let (tableau, tolerance) = Integrator::default()
        .pair()
        .unwrap_or((&TSIT5, DEFAULT_TOLERANCE));
    step_adaptive(model, data, dt, tableau, tolerance, part)
}

/// One control interval of `part` with error control (its own entries'
/// RMS error), leaving the other parts' state as it is. The caller advances
/// the time.
pub(crate) fn step_adaptive(
    model: &Model,
    data: &mut Data,
    dt: f64,
    tableau: &Tableau,
    tol0: f64,
    part: usize,
) -> Result<(), SimError> {
    let c = Arc::clone(&data.c);
    let parts = &c.parts;
    let p = &parts[part];
    let whole = part == WHOLE;

    let mut k = std::mem::take(&mut data.k);
    let mut y = std::mem::take(&mut data.tmp);
    let mut x = std::mem::take(&mut data.state);
    let mut start = std::mem::take(&mut data.start);
    start.copy_from_slice(&x);
    let mut t = 0.0;
    let mut h = if data.h_last > 0.0 {
        data.h_last.min(dt)
    } else {
        dt / 4.0
    };
    let h_min = dt * 1e-9;
    let nd = data.c.n_dof;
    // k[0] holds f(x) at the current point (first-same-as-last afterwards).
    // A new control step changes only the excitations, which only the
    // activation derivatives read — unless a muscle's force takes them directly.
    // (A part's k[0] would hold the other parts' derivatives: not reused.)
    if whole && data.fsal_valid && model.muscles.iter().all(|m| !m.ignore_activation_dynamics) {
        let nd = data.c.n_dof;
        for (i, m) in model.muscles.iter().enumerate() {
            k[0][2 * nd + i] = activation_derivative(m, x[2 * nd + i], data.excitation[i]);
        }
    } else {
        evaluate_part(model, data, &x, &mut k[0], p, whole);
    }
    let mut result = Ok(());
    let mut count = 0;
    while t < dt {
        count += 1;
        if count > MAX_ADAPTIVE_STEPS || h < h_min {
            result = Err(SimError::StepTooSmall { time: data.time, h });
            break;
        }
        // Equal steps to the end of the interval, none longer than proposed:
        // no short last step wasting a stage set.
        let rest = dt - t;
        h = rest / (rest / h * (1.0 - 1e-9)).ceil().max(1.0);
        let last = t + h >= dt * (1.0 - 1e-12);
        if last {
            h = rest;
        }
        // Near the Euler pole the pulleys follow angles that are undefined at
        // it, and a passage amplifies every error made before and during it:
        // a globe there is held to a tighter tolerance.
        let tol = if near_singular(&x, nd, &p.joints, h, f64::INFINITY) {
            tol0 * POLE_TOLERANCE_FACTOR
        } else {
            tol0
        };
        // Stage by stage over whole vectors (the compiler vectorises these;
        // the sums keep the order of the scalar Σ_j a_j k_j, same bits).
        data.adaptive_step = h;
        data.ramp_sampled = false;
        for (s, a) in tableau.a.iter().enumerate() {
            y.iter_mut().for_each(|v| *v = 0.0);
            for (aj, kj) in a.iter().zip(k.iter()).take(s + 1) {
                for (v, kv) in y.iter_mut().zip(kj) {
                    *v += aj * kv;
                }
            }
            for (v, xv) in y.iter_mut().zip(&x) {
                *v = xv + h * *v;
            }
            // Activations from their closed form at the stage's time (the
            // last row's weights sum to one: the step's end).
            let c: f64 = a.iter().sum();
            for &i in &p.muscles {
                let m = &model.muscles[i];
                y[2 * nd + i] = activation_at(m, start[2 * nd + i], data.excitation[i], t + c * h);
            }
            evaluate_part(model, data, &y, &mut k[s + 1], p, whole);
        }
        data.adaptive_step = 0.0;
        let ramp_sampled = std::mem::take(&mut data.ramp_sampled);
        // y is now the 5th-order solution; estimate the error.
        let est = &mut data.err;
        est.iter_mut().for_each(|v| *v = 0.0);
        for (ej, kj) in tableau.e.iter().zip(k.iter()) {
            for (v, kv) in est.iter_mut().zip(kj) {
                *v += ej * kv;
            }
        }
        // Activations are exact: the error is that of the mechanical
        // state (and fibre lengths), entries whose scale is not zero.
        let mut err = 0.0;
        let mut finite = true;
        if whole {
            for ((e, w), yv) in est.iter().zip(&data.c.error_weight).zip(&y) {
                let r = h * e * w / tol;
                if !r.is_finite() || !yv.is_finite() {
                    finite = false;
                }
                err += r * r;
            }
        } else {
            for &i in &p.states {
                let r = h * est[i] * data.c.error_weight[i] / tol;
                if !r.is_finite() || !y[i].is_finite() {
                    finite = false;
                }
                err += r * r;
            }
        }
        // A part's error is measured as the whole plant's would be with the
        // other parts exact: the RMS over every controlled entry of the plant
        // (over the part's own, random_walk's tumbling eye took another step
        // sequence and ended 0.13° off under `rk4:3`, against 0.035°).
        let err = (err / data.c.controlled as f64).sqrt();
        if finite && err <= 1.0 && !ramp_sampled {
            data.steps_accepted += 1;
            t = if last { dt } else { t + h };
            x.copy_from_slice(&y);
            k.swap(0, 6);
            let grow = if err == 0.0 {
                5.0
            } else {
                (0.9 * err.powf(-0.2)).clamp(0.2, 5.0)
            };
            if !last {
                h *= grow;
            }
            data.h_last = if last { (h * grow).min(dt) } else { h };
        } else {
            data.steps_rejected += 1;
            let shrink = if !finite {
                0.25
            } else if ramp_sampled && err <= 1.0 {
                // Moves the stages off the ramp, or shrinks the step until
                // it resolves the ramp.
                0.5
            } else {
                (0.9 * err.powf(-0.2)).clamp(0.1, 0.9)
            };
            h *= shrink;
        }
    }
    data.k = k;
    data.tmp = y;
    data.outputs_valid = false;
    match result {
        Ok(()) => {
            data.state = x;
            data.start = start;
            data.fsal_valid = whole;
            Ok(())
        }
        Err(e) => {
            data.state = start;
            data.start = x;
            data.fsal_valid = false;
            Err(e)
        }
    }
}
