//! The trajectory table of a simulation, as `ocular simulate` writes it and
//! the Python `Plant.simulate` returns it.

use ocular_model::Model;

use crate::Data;

/// Column names: `time`, each unlocked coordinate and its `.speed`, each
/// muscle's `.activation`, `.length`, `.fiber_length`, `.tendon_force`, each
/// marker's `.x`, `.y`, `.z` (SI units).
pub fn columns(model: &Model) -> Vec<String> {
    let mut h = vec!["time".to_owned()];
    let free: Vec<&str> = model
        .coordinates
        .iter()
        .filter(|c| c.dof.is_some())
        .map(|c| c.name.as_str())
        .collect();
    h.extend(free.iter().map(|n| n.to_string()));
    h.extend(free.iter().map(|n| format!("{n}.speed")));
    for m in &model.muscles {
        for s in ["activation", "length", "fiber_length", "tendon_force"] {
            h.push(format!("{}.{s}", m.name));
        }
    }
    for mk in &model.markers {
        for s in ["x", "y", "z"] {
            h.push(format!("{}.{s}", mk.name));
        }
    }
    h
}

/// The row of [`columns`] for the current state.
pub fn row(model: &Model, d: &mut Data) -> Vec<f64> {
    d.refresh(model);
    let mut r = vec![d.time];
    let free: Vec<usize> = (0..model.coordinates.len())
        .filter(|&i| model.coordinates[i].dof.is_some())
        .collect();
    r.extend(free.iter().map(|&i| d.coordinate_value(model, i)));
    r.extend(free.iter().map(|&i| d.coordinate_speed(model, i)));
    for i in 0..model.muscles.len() {
        let ms = d.muscle(i);
        r.extend([
            ms.activation,
            d.path(i).length,
            ms.fiber_length,
            ms.tendon_force,
        ]);
    }
    for i in 0..model.markers.len() {
        let p = d.marker_position(model, i);
        r.extend([p.x, p.y, p.z]);
    }
    r
}
