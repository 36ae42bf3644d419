//! Fixed-step integration of a control interval, each globe at its own pace.

use std::sync::Arc;

use ocular_model::Model;

use crate::adaptive::hand_over;
use crate::data::Data;
use crate::error::SimError;
use crate::forward::{evaluate_part, WHOLE};
use crate::integrator::{near_singular, Integrator, MAX_TURN};
use crate::muscle::activation_path;

/// One control interval in fixed substeps from state `start`, each
/// independent part (each globe) at its own pace: the fewest substeps its
/// turn rate allows at both ends, or error control where none does. Parts
/// that start out alike run as one plant, which gives each part the same
/// bits as running it alone (they share no force), at the cost of one
/// evaluation instead of several (faster than each part alone: see
/// docs/decisions.md).
pub(crate) fn step_fixed(
    model: &Model,
    data: &mut Data,
    dt: f64,
    start: &[f64],
) -> Result<(), SimError> {
    let (fewest, most, top_turn) = data.integrator.substeps();
    let turn = |steps: u32| if steps < most { MAX_TURN } else { top_turn };
    let nd = data.c.n_dof;
    // The first substep count from `from` that part `p` admits at the start.
    // A stiff fibre ODE is error-controlled throughout: fixed substeps missed
    // OpenSim by degrees on the elastic golden variants.
    let first = |data: &Data, p: usize, from: u32| {
        let part = &data.c.parts[p];
        if part.elastic {
            return None;
        }
        (from..=most).find(|&s| !near_singular(start, nd, &part.joints, dt / s as f64, turn(s)))
    };
    let singles = if data.c.parts.len() > 1 {
        1..data.c.parts.len()
    } else {
        WHOLE..WHOLE + 1
    };
    let mut joint_pass = None;
    if singles.len() > 1 {
        let s0 = first(data, singles.start, fewest);
        if s0.is_some() && singles.clone().all(|p| first(data, p, fewest) == s0) {
            joint_pass = s0;
        }
    }
    if let Some(steps) = joint_pass {
        fixed_interval(model, data, dt, steps, WHOLE);
    }
    for p in singles {
        let mut from = fewest;
        if let Some(steps) = joint_pass {
            // A later part's pass leaves this part's entries as they are.
            if part_ok(data, p, dt / steps as f64, turn(steps)) {
                continue;
            }
            restore(data, p, start);
            from = steps + 1;
        }
        loop {
            let Some(steps) = first(data, p, from) else {
                // Fixed steps cannot follow q̇ ~ 1/cos q₂ near the Euler-angle
                // singularity, nor a tumbling eye: this part's interval runs
                // with error control.
                hand_over(model, data, dt, p)?;
                break;
            };
            fixed_interval(model, data, dt, steps, p);
            if part_ok(data, p, dt / steps as f64, turn(steps)) {
                break;
            }
            restore(data, p, start);
            from = steps + 1;
        }
    }
    // Caches describe the last trial state; rebuild them for the kept one.
    data.outputs_valid = false;
    Ok(())
}

/// Whether part `p` of the state ended a fixed interval finite, away from
/// the singularity and turning at most `turn` rad per substep of `h` s.
fn part_ok(data: &Data, p: usize, h: f64, turn: f64) -> bool {
    let part = &data.c.parts[p];
    part.states.iter().all(|&i| data.state[i].is_finite())
        && !near_singular(&data.state, data.c.n_dof, &part.joints, h, turn)
}

/// Puts part `p` of the state back to `start`.
fn restore(data: &mut Data, p: usize, start: &[f64]) {
    for &i in &data.c.parts[p].states {
        data.state[i] = start[i];
    }
}

/// One control interval of `part` in `steps` fixed substeps, in place (the
/// other parts' entries stay as they are).
fn fixed_interval(model: &Model, data: &mut Data, dt: f64, steps: u32, part: usize) {
    let n = data.state.len();
    let nd = data.c.n_dof;
    let nm = model.muscles.len();
    data.fsal_valid = false;
    let h = dt / steps as f64;
    let c = Arc::clone(&data.c);
    let parts = &c.parts;
    let (p, whole) = (&parts[part], part == WHOLE);
    let muscles = &p.muscles;
    // Activations at every half substep, solved exactly: the stages then
    // integrate the rest of the state with activation as a known input.
    let points = 2 * steps as usize + 1;
    let mut path = std::mem::take(&mut data.activation_path);
    path.resize(points * nm, 0.0);
    for &i in muscles {
        let muscle_path = &mut path[i * points..(i + 1) * points];
        let a0 = data.state[2 * nd + i];
        muscle_path[0] = a0;
        let m = &model.muscles[i];
        activation_path(m, a0, data.excitation[i], 0.5 * h, &mut muscle_path[1..]);
    }
    let at = |y: &mut [f64], j: usize| {
        for &i in muscles {
            y[2 * nd + i] = path[i * points + j];
        }
    };
    let mut y = std::mem::take(&mut data.tmp);
    let mut k = std::mem::take(&mut data.k);
    let mut x = std::mem::take(&mut data.state);
    data.fixed_substep = h;
    for sub in 0..steps as usize {
        let (mid, end) = (2 * sub + 1, 2 * sub + 2);
        match data.integrator {
            Integrator::Rk4 { .. } | Integrator::Rk4Paced { .. } => {
                // Whole-vector updates over zipped slices, which the compiler
                // vectorises (indexing four vectors at once it did not).
                let stage = |y: &mut [f64], x: &[f64], c: f64, k: &[f64]| {
                    for ((yv, xv), kv) in y.iter_mut().zip(x).zip(k) {
                        *yv = xv + c * kv;
                    }
                };
                evaluate_part(model, data, &x, &mut k[0], p, whole);
                stage(&mut y, &x, 0.5 * h, &k[0]);
                at(&mut y, mid);
                evaluate_part(model, data, &y, &mut k[1], p, whole);
                stage(&mut y, &x, 0.5 * h, &k[1]);
                at(&mut y, mid);
                evaluate_part(model, data, &y, &mut k[2], p, whole);
                stage(&mut y, &x, h, &k[2]);
                at(&mut y, end);
                evaluate_part(model, data, &y, &mut k[3], p, whole);
                let [k0, k1, k2, k3, ..] = &k;
                for ((((xv, a), b), c), d) in x.iter_mut().zip(k0).zip(k1).zip(k2).zip(k3) {
                    *xv += h / 6.0 * (a + 2.0 * b + 2.0 * c + d);
                }
            }
            Integrator::Dp5 { .. } | Integrator::Tsit5 { .. } => {
                unreachable!("adaptive integrators do not take fixed steps")
            }
            Integrator::Rk3 { .. } => {
                evaluate_part(model, data, &x, &mut k[0], p, whole);
                for i in 0..n {
                    y[i] = x[i] + 0.5 * h * k[0][i];
                }
                at(&mut y, mid);
                evaluate_part(model, data, &y, &mut k[1], p, whole);
                for i in 0..n {
                    y[i] = x[i] - h * k[0][i] + 2.0 * h * k[1][i];
                }
                at(&mut y, end);
                evaluate_part(model, data, &y, &mut k[2], p, whole);
                for i in 0..n {
                    x[i] += h / 6.0 * (k[0][i] + 4.0 * k[1][i] + k[2][i]);
                }
            }
        }
        at(&mut x, end);
    }
    data.activation_path = path;
    data.k = k;
    data.tmp = y;
    data.fixed_substep = 0.0;
    data.state = x;
}
