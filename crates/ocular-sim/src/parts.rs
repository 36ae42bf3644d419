//! Independent parts of a plant: sets of joints that no force couples to the
//! rest (the paper's two globes: each muscle, tissue force and pulley acts on
//! one eye). Their equations of motion are separate ODEs, so fixed steps may
//! take each part at its own pace: a slow eye need not take the substeps of a
//! fast one, nor run under error control while the other one tumbles.

use ocular_model::{BodyMotion, Model, PointLocation};

/// What one part owns. The plant as a whole is a part too (every joint,
/// muscle and tissue force, in model order).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Part {
    /// Per joint of the model: whether it belongs here.
    pub joint: Vec<bool>,
    /// The same per muscle and per tissue force.
    pub muscle: Vec<bool>,
    pub limit_force: Vec<bool>,
    /// Its joints and muscles, ascending.
    pub joints: Vec<usize>,
    pub muscles: Vec<usize>,
    /// Its entries of the state vector, ascending.
    pub states: Vec<usize>,
    /// Its share of an evaluation of the whole plant (its share of the
    /// muscles, or of the joints in a model without muscles), for cost
    /// accounting.
    pub weight: f64,
    /// Whether one of its muscles has an elastic tendon (a fibre-length
    /// state), which fixed steps cannot follow.
    pub elastic: bool,
}

/// The whole plant first, then its independent parts when there are more
/// than one. `fiber_state` is each muscle's fibre-length state index.
pub(crate) fn independent_parts(model: &Model, fiber_state: &[Option<usize>]) -> Vec<Part> {
    let nj = model.joints.len();
    let nm = model.muscles.len();
    // Label joints by the smallest joint they are coupled to.
    let mut label: Vec<usize> = (0..nj).collect();
    let root = |label: &[usize], mut j: usize| {
        while label[j] != j {
            j = label[j];
        }
        j
    };
    let muscle_joints: Vec<Vec<usize>> = (0..nm).map(|m| joints_of(model, m)).collect();
    for js in &muscle_joints {
        for w in js.windows(2) {
            let (a, b) = (root(&label, w[0]), root(&label, w[1]));
            let (lo, hi) = (a.min(b), a.max(b));
            label[hi] = lo;
        }
    }
    // A coupling constraint ties a follower to its leader.
    for (l, joint) in model.joints.iter().enumerate() {
        if let Some(j) = joint.follows {
            let (a, b) = (root(&label, l), root(&label, j));
            let (lo, hi) = (a.min(b), a.max(b));
            label[hi] = lo;
        }
    }
    let roots: Vec<usize> = (0..nj).map(|j| root(&label, j)).collect();
    let mut distinct: Vec<usize> = roots.clone();
    distinct.sort_unstable();
    distinct.dedup();
    let nd = model.dof_count();
    let make = |joint: Vec<bool>, muscles: Vec<usize>| {
        let joints: Vec<usize> = (0..nj).filter(|&j| joint[j]).collect();
        let limit_force: Vec<bool> = model
            .limit_forces
            .iter()
            .map(|f| {
                model.coordinates[f.coordinate]
                    .dof
                    .is_some_and(|d| joint[d / 3])
            })
            .collect();
        let mut states = Vec::new();
        for &j in &joints {
            states.extend(3 * j..3 * j + 3);
        }
        for &j in &joints {
            states.extend(nd + 3 * j..nd + 3 * j + 3);
        }
        states.extend(muscles.iter().map(|&m| 2 * nd + m));
        states.extend(muscles.iter().filter_map(|&m| fiber_state[m]));
        let weight = if nm > 0 {
            muscles.len() as f64 / nm as f64
        } else {
            joints.len() as f64 / nj.max(1) as f64
        };
        Part {
            elastic: muscles.iter().any(|&m| fiber_state[m].is_some()),
            muscle: (0..nm).map(|m| muscles.contains(&m)).collect(),
            limit_force,
            joint,
            joints,
            muscles,
            states,
            weight,
        }
    };
    let mut out = vec![make(vec![true; nj], (0..nm).collect())];
    if distinct.len() > 1 {
        for (k, &r) in distinct.iter().enumerate() {
            let joint: Vec<bool> = roots.iter().map(|&x| x == r).collect();
            // A muscle that moves no joint still has an activation to
            // integrate: the first part takes it.
            let muscles: Vec<usize> = (0..nm)
                .filter(|&m| match muscle_joints[m].first() {
                    Some(&j) => roots[j] == r,
                    None => k == 0,
                })
                .collect();
            out.push(make(joint, muscles));
        }
    }
    out
}

/// The rotating joints muscle `m`'s path depends on, ascending: those that
/// move its points and wrap spheres, and those whose coordinates drive its
/// moving points.
fn joints_of(model: &Model, m: usize) -> Vec<usize> {
    let path = &model.muscles[m].path;
    let mut js = Vec::new();
    let on = |body: usize, js: &mut Vec<usize>| {
        if let BodyMotion::Rotating(j) = model.bodies[body].motion {
            js.push(j);
        }
    };
    for p in &path.points {
        on(p.body, &mut js);
        if let PointLocation::Moving {
            coordinate: Some(ci),
            ..
        } = &p.location
        {
            let c = &model.coordinates[*ci];
            if c.dof.is_some() {
                js.push(c.joint);
            }
        }
    }
    for w in &path.wraps {
        on(model.wrap_spheres[w.sphere].body, &mut js);
    }
    js.sort_unstable();
    js.dedup();
    js
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_papers_globes_are_independent_parts() {
        let model = ocular_model::default_model().expect("embedded model");
        let fibres = vec![None; model.muscles.len()];
        let p = independent_parts(&model, &fibres);
        assert_eq!(p.len(), 3);
        assert_eq!(p[0].muscles, (0..12).collect::<Vec<_>>());
        assert_eq!(p[0].states, (0..24).collect::<Vec<_>>());
        for (k, part) in p[1..].iter().enumerate() {
            assert_eq!(part.joints, vec![k]);
            assert_eq!(part.muscles.len(), 6);
            assert_eq!(part.weight, 0.5);
            // Each globe's muscles are on it (bodies reye and leye).
            let body = &model.bodies[model.joints[k].body].name;
            let side = body.chars().next().expect("a body name");
            assert!(part
                .muscles
                .iter()
                .all(|&m| model.muscles[m].name.starts_with(side)));
            let tissue = part.limit_force.iter().filter(|&&f| f).count();
            assert_eq!(tissue, model.limit_forces.len() / 2);
            assert_eq!(part.states.len(), 12);
        }
        let mut all: Vec<usize> = p[1..].iter().flat_map(|x| x.states.clone()).collect();
        all.sort_unstable();
        assert_eq!(all, p[0].states);
    }

    #[test]
    fn a_muscle_across_both_globes_couples_them() {
        let mut model = ocular_model::default_model().expect("embedded model");
        // Hang one muscle's origin on the other globe.
        let on = model.muscles[0].path.points.last().expect("points").body;
        let other = model.joints.iter().map(|j| j.body).find(|&b| b != on);
        model.muscles[0].path.points[0].body = other.expect("two globes");
        let fibres = vec![None; model.muscles.len()];
        assert_eq!(independent_parts(&model, &fibres).len(), 1);
    }
}
