//! The control step: fixed or adaptive stepping of one interval.

use ocular_model::Model;

use crate::adaptive::step_adaptive;
use crate::data::Data;
use crate::error::SimError;
use crate::fixed::step_fixed;
use crate::forward::WHOLE;

/// The paper's control interval, s.
pub const CONTROL_STEP: f64 = 0.01;

/// Advances `data` by one control interval ([`CONTROL_STEP`]) with its
/// current excitations held constant.
pub fn step(model: &Model, data: &mut Data) -> Result<(), SimError> {
    step_for(model, data, CONTROL_STEP)
}

/// Advances `data` by `dt` seconds with its current excitations held constant.
/// On error the state is unchanged.
pub fn step_for(model: &Model, data: &mut Data, dt: f64) -> Result<(), SimError> {
    if !(dt.is_finite() && dt > 0.0) {
        return Err(SimError::InvalidStep(dt));
    }
    if let Some((tableau, tolerance)) = data.integrator.pair() {
        step_adaptive(model, data, dt, tableau, tolerance, WHOLE)?;
        data.time += dt;
        crate::forward::project_followers(model, data.c.n_dof, &mut data.state);
        return Ok(());
    }
    let mut start = std::mem::take(&mut data.step_start);
    start.copy_from_slice(&data.state);
    let result = step_fixed(model, data, dt, &start);
    if result.is_err() {
        data.state.copy_from_slice(&start);
        data.outputs_valid = false;
        data.fsal_valid = false;
    } else {
        data.time += dt;
        crate::forward::project_followers(model, data.c.n_dof, &mut data.state);
    }
    data.step_start = start;
    result
}
