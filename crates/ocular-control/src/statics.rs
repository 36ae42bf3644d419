//! Static optimisation: the least-effort activations that hold a pose.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use ocular_model::Model;
use ocular_sim::Data;

use crate::ControlError;

/// A static optimisation's result at one pose.
#[derive(Debug, Clone, PartialEq)]
pub struct Statics {
    /// The pose, every DoF ([`ocular_sim::Data::q`]'s layout), rad.
    pub q: Vec<f64>,
    /// Activation of each muscle, in model order, in [a_min, 1].
    pub activations: Vec<f64>,
    /// Each muscle's tendon force at those activations, N.
    pub forces_n: Vec<f64>,
    /// The net moment left on each DoF, N·m (about the axes of the joint's
    /// parent frame, as the plant's generalised speeds).
    pub residual_nm: Vec<f64>,
    /// Σ aᵖ at the solution.
    pub objective: f64,
}

/// Static optimisation on one model (OpenSim's Static Optimization, at
/// rest): at a pose with zero speeds, the activations a ∈ [a_min, 1]
/// minimising Σ aᵖ subject to a zero net moment on every rotating joint.
///
/// The moments are the plant's own ([`ocular_sim::Data::state_derivative`]
/// with every speed zero, times the globe's inertia): rigid-tendon muscle
/// forces at zero fibre velocity (whose active part is linear in
/// activation), passive fibre forces, orbital tissue and gravity. (Turning,
/// in [`Self::solve_moving`], the forces stay affine unless fibre damping
/// pulls a fibre's force to its floor of zero; the paper's model has no
/// fibre damping.) With
/// those linear in a, the problem is a quadratic program for p = 2 (solved
/// by a primal active-set method to machine precision, with Clarabel's
/// interior point, polished on its active set, where that does not settle)
/// and a power-cone program in Clarabel for other p > 1.
#[derive(Debug, Clone)]
pub struct StaticOptimizer<'m> {
    model: &'m Model,
    exponent: f64,
    moment_arms: bool,
}

impl<'m> StaticOptimizer<'m> {
    /// The optimiser for `model`, exponent p = 2.
    pub fn new(model: &'m Model) -> Self {
        Self {
            model,
            exponent: 2.0,
            moment_arms: false,
        }
    }

    /// With `on`, the moment per unit activation comes from each muscle's
    /// moment arms times its change of tendon force between two plant
    /// evaluations (all muscles at their lower, then at their upper bound)
    /// instead of one evaluation per muscle: 2 evaluations (and with exact
    /// paths 12 more paths) instead of 13 evaluations. The same numbers (to round-off) with exact paths and
    /// with a path table alike: the moment arms are those the plant
    /// applies ([`ocular_sim::Data::applied_moment_arms`]). The fixation
    /// controller uses it.
    pub fn with_moment_arms(mut self, on: bool) -> Self {
        self.moment_arms = on;
        self
    }

    /// With activation exponent `p` (OpenSim's `activation_exponent`;
    /// p > 1: convex, and inside the power cone's range).
    pub fn with_exponent(mut self, p: f64) -> Result<Self, ControlError> {
        if !(p > 1.0 && p.is_finite()) {
            return Err(ControlError::Pose(format!(
                "activation exponent {p}: must be a finite number > 1"
            )));
        }
        self.exponent = p;
        Ok(self)
    }

    /// Each muscle's activation bounds: [max(a_min, min_control),
    /// min(1, max_control)], so that holding the excitations at the
    /// activations keeps them there.
    pub(crate) fn bounds(&self) -> Result<Vec<(f64, f64)>, ControlError> {
        self.model
            .muscles
            .iter()
            .map(|m| {
                // A palsied muscle rests at its minimum activation.
                let (lo, hi) = if m.palsied() {
                    (m.minimum_activation, m.minimum_activation)
                } else {
                    (
                        m.minimum_activation.max(m.min_control),
                        m.max_control.min(1.0),
                    )
                };
                if lo <= hi {
                    Ok((lo, hi))
                } else {
                    Err(ControlError::Model(format!(
                        "activation range in muscle {}: max(minimum_activation, min_control) = {lo} exceeds min(1, max_control) = {hi}",
                        m.name
                    )))
                }
            })
            .collect()
    }

    /// The net moment on every DoF, N·m (about the axes of each joint's
    /// parent frame), at pose `q` (rad), at rest, with activations `a`
    /// (model order), as the plant computes it.
    pub fn net_moments(&self, q: &[f64], a: &[f64]) -> Result<Vec<f64>, ControlError> {
        let (nd, nm) = (self.model.dof_count(), self.model.muscles.len());
        if q.len() != nd || a.len() != nm {
            return Err(ControlError::Pose(format!(
                "{} angles and {} activations for {nd} degrees of freedom and {nm} muscles",
                q.len(),
                a.len()
            )));
        }
        let mut data = Data::new(self.model);
        self.moments(&mut data, q, a)
    }

    fn moments(&self, data: &mut Data, q: &[f64], a: &[f64]) -> Result<Vec<f64>, ControlError> {
        let zero = vec![0.0; q.len()];
        self.moments_moving(data, q, &zero, a)
    }

    /// [`Self::moments`] at speeds `u` (rad/s, the plant's generalised
    /// speeds): the moment left over once the globe's own I·u̇ + u × I·u
    /// is accounted, i.e. what would accelerate it.
    fn moments_moving(
        &self,
        data: &mut Data,
        q: &[f64],
        u: &[f64],
        a: &[f64],
    ) -> Result<Vec<f64>, ControlError> {
        let model = self.model;
        let nd = model.dof_count();
        let mut s = data.state().to_vec();
        s[..nd].copy_from_slice(q);
        s[nd..2 * nd].copy_from_slice(u);
        s[2 * nd..2 * nd + a.len()].copy_from_slice(a);
        data.set_state(&s)?;
        data.set_excitations(model, a)?;
        Ok(data.net_generalized_forces(model))
    }

    /// The least-effort activations holding pose `q` (rad, every DoF) at rest.
    pub fn solve(&self, q: &[f64]) -> Result<Statics, ControlError> {
        let mut data = Data::new(self.model);
        self.solve_moving(&mut data, q, &vec![0.0; q.len()])
    }

    /// The least-effort activations that balance the moments at pose `q`
    /// while the globes turn at speeds `u` (rad/s, the plant's generalised
    /// speeds: fibre velocities, tissue damping and force–velocity at those
    /// speeds), evaluated on `data` (its paths setting, e.g. a path table,
    /// is used; its state is overwritten).
    pub fn solve_moving(
        &self,
        data: &mut Data,
        q: &[f64],
        u: &[f64],
    ) -> Result<Statics, ControlError> {
        let a = self.activations_moving(data, q, u)?;
        let model = self.model;
        let nm = model.muscles.len();
        let residual_nm = self.moments_moving(data, q, u, &a)?;
        data.refresh(model);
        let forces_n = (0..nm).map(|i| data.muscle(i).tendon_force).collect();
        let objective = a.iter().map(|v| v.powf(self.exponent)).sum();
        Ok(Statics {
            q: q.to_vec(),
            activations: a,
            forces_n,
            residual_nm,
            objective,
        })
    }

    /// [`Self::solve_moving`]'s activations alone (no residual or forces).
    pub(crate) fn activations_moving(
        &self,
        data: &mut Data,
        q: &[f64],
        u: &[f64],
    ) -> Result<Vec<f64>, ControlError> {
        let model = self.model;
        let nd = model.dof_count();
        if data.q().len() != nd || data.activation_state().len() != model.muscles.len() {
            return Err(ControlError::Pose(
                "the plant's data belongs to another model".into(),
            ));
        }
        if q.len() != nd || u.len() != nd {
            return Err(ControlError::Pose(format!(
                "{} angles and {} speeds for {nd} degrees of freedom",
                q.len(),
                u.len()
            )));
        }
        if q.iter().chain(u).any(|v| !v.is_finite()) {
            return Err(ControlError::Pose("an angle or speed is not finite".into()));
        }
        self.rigid_tendons()?;
        let (g, rhs, bounds) = self.problem(data, q, u)?;
        self.balance(&g, &rhs, &bounds)
    }

    /// An elastic tendon's force is not affine in activation at a pose
    /// (its fibre length moves with it): refused by name.
    fn rigid_tendons(&self) -> Result<(), ControlError> {
        match self.model.muscles.iter().find(|m| !m.ignore_tendon_compliance) {
            Some(m) => Err(ControlError::Model(format!(
                "elastic tendon in muscle {} (static optimisation assumes rigid tendons, as the paper's model has)",
                m.name
            ))),
            None => Ok(()),
        }
    }

    /// The least Σ aᵖ with G·a = rhs in the bounds.
    fn balance(
        &self,
        g: &[Vec<f64>],
        rhs: &[f64],
        bounds: &[(f64, f64)],
    ) -> Result<Vec<f64>, ControlError> {
        self.check_reachable(g, rhs, bounds)?;
        if self.exponent == 2.0 {
            if let Some(a) = active_set(g, rhs, bounds) {
                return Ok(a);
            }
            let a0 = self.interior_point(g, rhs, bounds)?;
            return Ok(polish(g, rhs, bounds, &a0).unwrap_or(a0));
        }
        self.interior_point(g, rhs, bounds)
    }

    /// The activations holding pose `q` at rest, each globe on its own: the
    /// least-effort ones ([`Self::solve`]'s) for a globe its muscles can
    /// hold there, the nearest in least squares for one they cannot.
    pub fn holding_activations(&self, q: &[f64]) -> Result<Vec<f64>, ControlError> {
        let mut data = Data::new(self.model);
        if q.len() != self.model.dof_count() || q.iter().any(|v| !v.is_finite()) {
            return Err(ControlError::Pose(format!(
                "{} finite angles needed, got {:?}",
                self.model.dof_count(),
                q
            )));
        }
        self.activations_per_globe(&mut data, q, &vec![0.0; q.len()])
    }

    /// The controller's activations: each globe's muscles balance its own
    /// moments at pose `q` while it turns at `scale_j`·`command` (its part
    /// of the generalised speeds, rad/s), the scale halved from 1 for that
    /// globe alone until its problem is feasible. Where not even holding
    /// still is (a pose beyond the muscles' reach, a palsied muscle), that
    /// globe gets the activations in the bounds whose moments come nearest,
    /// in least squares, to those the full command asks for. The problem
    /// separates by globe (a muscle pulls on one), so where every globe is
    /// feasible at scale 1 this is [`Self::solve_moving`]'s solution.
    pub(crate) fn activations_per_globe(
        &self,
        data: &mut Data,
        q: &[f64],
        command: &[f64],
    ) -> Result<Vec<f64>, ControlError> {
        let model = self.model;
        let nm = model.muscles.len();
        self.rigid_tendons()?;
        let joint_of = |m: usize| -> Option<usize> {
            let b = model.muscles[m].path.points.last()?.body;
            match model.bodies[b].motion {
                ocular_model::BodyMotion::Rotating(j) => Some(j),
                _ => None,
            }
        };
        let owner: Vec<Option<usize>> = (0..nm).map(joint_of).collect();
        let nj = model.joints.len();
        let mut scale = vec![1.0; nj];
        let mut done: Vec<Option<Vec<f64>>> = vec![None; nj];
        let mut a = vec![0.0; nm];
        loop {
            let mut u = command.to_vec();
            for (jt, &sc) in model.joints.iter().zip(&scale) {
                for v in &mut u[jt.first_dof..jt.first_dof + 3] {
                    *v *= sc;
                }
            }
            let (g, rhs, bounds) = self.problem(data, q, &u)?;
            let mut again = false;
            for j in 0..nj {
                // A follower's moments are its leader's (its rows are 0).
                if model.joints[j].follows.is_some() {
                    done[j] = Some(Vec::new());
                }
                if done[j].is_some() {
                    continue;
                }
                let b = model.joints[j].first_dof;
                let ms: Vec<usize> = (0..nm).filter(|&m| owner[m] == Some(j)).collect();
                let gb: Vec<Vec<f64>> = ms.iter().map(|&m| g[m][b..b + 3].to_vec()).collect();
                let rb = &rhs[b..b + 3];
                let bb: Vec<(f64, f64)> = ms.iter().map(|&m| bounds[m]).collect();
                let solved = self.balance(&gb, rb, &bb);
                // Halving a zero command changes nothing.
                let moving = command[b..b + 3].iter().any(|&c| c != 0.0);
                match solved {
                    Ok(x) => done[j] = Some(x),
                    Err(ControlError::Infeasible { .. } | ControlError::Solver(_))
                        if moving && scale[j] > 1e-3 =>
                    {
                        scale[j] *= 0.5;
                        again = true;
                    }
                    Err(ControlError::Infeasible { .. } | ControlError::Solver(_)) => {
                        // Least squares against the full command's moments.
                        let full: Vec<f64> = command.to_vec();
                        let (gf, rf, _) = self.problem(data, q, &full)?;
                        let gfb: Vec<Vec<f64>> =
                            ms.iter().map(|&m| gf[m][b..b + 3].to_vec()).collect();
                        done[j] = Some(box_least_squares(&gfb, &rf[b..b + 3], &bb));
                    }
                    Err(e) => return Err(e),
                }
                if let Some(x) = &done[j] {
                    for (&m, &v) in ms.iter().zip(x) {
                        a[m] = v;
                    }
                }
            }
            if !again {
                break;
            }
        }
        // Muscles on no globe (none in the paper's model) rest at their floor.
        for m in 0..nm {
            if owner[m].is_none() {
                a[m] = self.bounds()?[m].0;
            }
        }
        Ok(a)
    }

    /// The balance as a linear system in the activations: G (per muscle,
    /// the moment per unit activation on every DoF), the right-hand side of
    /// G·a = rhs, and the bounds.
    #[allow(clippy::type_complexity)]
    fn problem(
        &self,
        data: &mut Data,
        q: &[f64],
        u: &[f64],
    ) -> Result<(Vec<Vec<f64>>, Vec<f64>, Vec<(f64, f64)>), ControlError> {
        let model = self.model;
        let nd = model.dof_count();
        let nm = model.muscles.len();
        let bounds = self.bounds()?;
        let lo: Vec<f64> = bounds.iter().map(|b| b.0).collect();
        // τ(a) = τ(lo) + G·(a − lo), exactly: the forces are affine in a.
        let tau0 = self.moments_moving(data, q, u, &lo)?;
        let mut g = vec![vec![0.0; nd]; nm];
        if self.moment_arms {
            let f_lo: Vec<f64> = (0..nm).map(|i| data.muscle(i).tendon_force).collect();
            let arms = data.applied_moment_arms(model);
            let hi: Vec<f64> = bounds.iter().map(|b| b.1).collect();
            self.moments_moving(data, q, u, &hi)?;
            for m in 0..nm {
                let span = bounds[m].1 - bounds[m].0;
                let df = data.muscle(m).tendon_force - f_lo[m];
                for k in 0..nd {
                    g[m][k] = if span > 0.0 {
                        arms[m][k] * df / span
                    } else {
                        0.0
                    };
                }
            }
        } else {
            for m in 0..nm {
                let mut a = lo.clone();
                a[m] = bounds[m].1;
                let t = self.moments_moving(data, q, u, &a)?;
                let span = bounds[m].1 - bounds[m].0;
                for k in 0..nd {
                    g[m][k] = if span > 0.0 {
                        (t[k] - tau0[k]) / span
                    } else {
                        0.0
                    };
                }
            }
        }
        // Balance: Σₘ G[m]·a_m = G·lo − τ(lo) =: rhs.
        let rhs: Vec<f64> = (0..nd)
            .map(|k| (0..nm).map(|m| g[m][k] * lo[m]).sum::<f64>() - tau0[k])
            .collect();
        Ok((g, rhs, bounds))
    }

    /// A typed error for a coordinate whose moment no activations in the
    /// bounds can cancel on their own.
    fn check_reachable(
        &self,
        g: &[Vec<f64>],
        rhs: &[f64],
        bounds: &[(f64, f64)],
    ) -> Result<(), ControlError> {
        for (k, &r) in rhs.iter().enumerate() {
            let (mut min, mut max) = (0.0, 0.0);
            for (gm, &(lo, hi)) in g.iter().zip(bounds) {
                let (x, y) = (gm[k] * lo, gm[k] * hi);
                min += x.min(y);
                max += x.max(y);
            }
            // Reached moment: Σ G a − rhs ∈ [min − r, max − r] must hold 0.
            let tol = 1e-12 * (min.abs() + max.abs() + r.abs());
            if r < min - tol || r > max + tol {
                return Err(ControlError::Infeasible {
                    coordinates: self.coordinate_name(k),
                    range_nm: vec![min - r, max - r],
                });
            }
        }
        Ok(())
    }

    fn coordinate_name(&self, dof: usize) -> String {
        self.model
            .coordinates
            .iter()
            .find(|c| c.dof == Some(dof))
            .map_or_else(|| format!("DoF {dof}"), |c| c.name.clone())
    }

    /// Clarabel on: min Σ aᵖ s.t. G·a = rhs, lo ≤ a ≤ hi. The equality rows
    /// are scaled to unit size for the solver.
    fn interior_point(
        &self,
        g: &[Vec<f64>],
        rhs: &[f64],
        bounds: &[(f64, f64)],
    ) -> Result<Vec<f64>, ControlError> {
        let nm = g.len();
        let nd = rhs.len();
        let scale: Vec<f64> = (0..nd)
            .map(|k| {
                let s = g.iter().map(|gm| gm[k].abs()).fold(0.0, f64::max);
                if s > 0.0 {
                    1.0 / s
                } else {
                    1.0
                }
            })
            .collect();
        // Rows kept: DoFs some muscle moves (the others are checked above).
        let rows: Vec<usize> = (0..nd)
            .filter(|&k| g.iter().any(|gm| gm[k] != 0.0))
            .collect();
        let quadratic = self.exponent == 2.0;
        // Variables: a (nm), then with p ≠ 2 one epigraph t per muscle.
        let nv = if quadratic { nm } else { 2 * nm };
        let mut dense: Vec<Vec<f64>> = Vec::new();
        let mut b = Vec::new();
        for &k in &rows {
            let mut row = vec![0.0; nv];
            for m in 0..nm {
                row[m] = g[m][k] * scale[k];
            }
            dense.push(row);
            b.push(rhs[k] * scale[k]);
        }
        let mut cones = vec![SupportedConeT::ZeroConeT(rows.len())];
        for (m, &(lo, hi)) in bounds.iter().enumerate() {
            let mut up = vec![0.0; nv];
            up[m] = 1.0;
            dense.push(up);
            b.push(hi);
            let mut down = vec![0.0; nv];
            down[m] = -1.0;
            dense.push(down);
            b.push(-lo);
        }
        cones.push(SupportedConeT::NonnegativeConeT(2 * nm));
        let (p, q) = if quadratic {
            let mut p = vec![vec![0.0; nv]; nv];
            for (m, row) in p.iter_mut().enumerate() {
                row[m] = 2.0;
            }
            (p, vec![0.0; nv])
        } else {
            // t_m ≥ a_m^p as (t_m, 1, a_m) in the power cone of α = 1/p:
            // t^α·1^(1−α) ≥ |a|. The cone's rows: s = b − A·x = (t, 1, a).
            for m in 0..nm {
                for (col, sign, bias) in
                    [(nm + m, -1.0, 0.0), (usize::MAX, 0.0, 1.0), (m, -1.0, 0.0)]
                {
                    let mut row = vec![0.0; nv];
                    if col != usize::MAX {
                        row[col] = sign;
                    }
                    dense.push(row);
                    b.push(bias);
                }
                cones.push(SupportedConeT::PowerConeT(1.0 / self.exponent));
            }
            let mut q = vec![0.0; nv];
            q[nm..].iter_mut().for_each(|v| *v = 1.0);
            (vec![vec![0.0; nv]; nv], q)
        };
        let a_mat = csc(&dense, nv);
        let p_mat = csc(&p, nv);
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .tol_gap_abs(1e-12)
            .tol_gap_rel(1e-12)
            .tol_feas(1e-12)
            .max_iter(200)
            .build()
            .map_err(|e| ControlError::Solver(format!("settings: {e:?}")))?;
        let mut solver = DefaultSolver::new(&p_mat, &q, &a_mat, &b, &cones, settings)
            .map_err(|e| ControlError::Solver(format!("{e:?}")))?;
        solver.solve();
        match solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => Ok(solver.solution.x[..nm]
                .iter()
                .zip(bounds)
                .map(|(&a, &(lo, hi))| a.clamp(lo, hi))
                .collect()),
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                Err(ControlError::Infeasible {
                    coordinates: rows
                        .iter()
                        .map(|&k| self.coordinate_name(k))
                        .collect::<Vec<_>>()
                        .join(", "),
                    range_nm: Vec::new(),
                })
            }
            s => Err(ControlError::Solver(format!("{s:?}"))),
        }
    }
}

/// A dense row-major matrix of `cols` columns in compressed columns.
fn csc(rows: &[Vec<f64>], cols: usize) -> CscMatrix<f64> {
    let (mut colptr, mut rowval, mut nzval) = (vec![0], Vec::new(), Vec::new());
    for c in 0..cols {
        for (r, row) in rows.iter().enumerate() {
            if row[c] != 0.0 {
                rowval.push(r);
                nzval.push(row[c]);
            }
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(rows.len(), cols, colptr, rowval, nzval)
}

/// p = 2 by a primal active-set method: the least-norm solution on the
/// muscles not held at a bound, the worst bound violation held, the
/// bound whose multiplier has the wrong sign released, until the
/// Karush–Kuhn–Tucker conditions hold. A few 6 × 6 solves instead of an
/// interior-point run (the controller's every step); `None` where it does
/// not settle within its iterations or the system is singular, and the
/// interior point decides.
fn active_set(g: &[Vec<f64>], rhs: &[f64], bounds: &[(f64, f64)]) -> Option<Vec<f64>> {
    let nm = bounds.len();
    let nd = rhs.len();
    // Held muscles: Some(bound value).
    let mut held: Vec<Option<f64>> = vec![None; nm];
    for _ in 0..4 * nm {
        let free: Vec<usize> = (0..nm).filter(|&m| held[m].is_none()).collect();
        let rows: Vec<usize> = (0..nd)
            .filter(|&k| free.iter().any(|&m| g[m][k] != 0.0))
            .collect();
        // A moment no free muscle moves must already balance.
        let mut r: Vec<f64> = rhs.to_vec();
        for (m, h) in held.iter().enumerate() {
            if let Some(v) = h {
                for (rk, gk) in r.iter_mut().zip(&g[m]) {
                    *rk -= gk * v;
                }
            }
        }
        let scale = rhs
            .iter()
            .chain(g.iter().flatten())
            .fold(0.0f64, |w, v| w.max(v.abs()));
        if (0..nd).any(|k| !rows.contains(&k) && r[k].abs() > 1e-12 * scale) {
            return None;
        }
        let n = rows.len();
        let mut gram = vec![vec![0.0; n]; n];
        for (i, &ki) in rows.iter().enumerate() {
            for (j, &kj) in rows.iter().enumerate() {
                gram[i][j] = free.iter().map(|&m| g[m][ki] * g[m][kj]).sum();
            }
        }
        let y = solve_dense(gram, rows.iter().map(|&k| r[k]).collect())?;
        let dual = |m: usize| -> f64 { rows.iter().zip(&y).map(|(&k, yk)| g[m][k] * yk).sum() };
        let a: Vec<f64> = (0..nm)
            .map(|m| held[m].unwrap_or_else(|| dual(m)))
            .collect();
        // Primal: hold the free muscle furthest outside its bounds.
        let worst = free
            .iter()
            .map(|&m| {
                let (lo, hi) = bounds[m];
                (m, (lo - a[m]).max(a[m] - hi))
            })
            .filter(|&(_, v)| v > 0.0)
            .max_by(|x, y| x.1.total_cmp(&y.1));
        if let Some((m, _)) = worst {
            let (lo, hi) = bounds[m];
            held[m] = Some(if a[m] < lo { lo } else { hi });
            continue;
        }
        // Dual: the objective's slope 2a − Gᵀy must push a held muscle into
        // its bound (≥ 0 at the lower, ≤ 0 at the upper); release the worst.
        let wrong = (0..nm)
            .filter_map(|m| {
                let v = held[m]?;
                let slope = 2.0 * v - 2.0 * dual(m);
                let at_lo = v == bounds[m].0;
                let bad = if at_lo { -slope } else { slope };
                (bad > 1e-12 * (1.0 + v.abs())).then_some((m, bad))
            })
            .max_by(|x, y| x.1.total_cmp(&y.1));
        match wrong {
            Some((m, _)) => held[m] = None,
            None => {
                // A nearly singular free set can return an inaccurate y:
                // accept only a balance the interior point could not beat.
                let ok = (0..nd).all(|k| {
                    let got: f64 = (0..nm).map(|m| g[m][k] * a[m]).sum();
                    (got - rhs[k]).abs() <= 1e-12 * scale
                });
                return ok.then_some(a);
            }
        }
    }
    None
}

/// p = 2: the exact minimiser on the interior point's active set. With
/// the muscles at a bound held there, the free ones solve min Σ a² s.t.
/// G_F a_F = r, i.e. a_F = G_Fᵀ (G_F G_Fᵀ)⁻¹ r; `None` if that leaves the
/// bounds or the system is singular (the interior point's answer stands).
fn polish(g: &[Vec<f64>], rhs: &[f64], bounds: &[(f64, f64)], a0: &[f64]) -> Option<Vec<f64>> {
    let nd = rhs.len();
    let free: Vec<usize> = (0..a0.len())
        .filter(|&m| a0[m] > bounds[m].0 + 1e-7 && a0[m] < bounds[m].1 - 1e-7)
        .collect();
    let rows: Vec<usize> = (0..nd)
        .filter(|&k| free.iter().any(|&m| g[m][k] != 0.0))
        .collect();
    // The others exactly at the bound they sit on.
    let fixed: Vec<f64> = a0
        .iter()
        .zip(bounds)
        .map(|(&a, &(lo, hi))| if a - lo < hi - a { lo } else { hi })
        .collect();
    let mut r: Vec<f64> = rows.iter().map(|&k| rhs[k]).collect();
    for (m, &a) in fixed.iter().enumerate() {
        if !free.contains(&m) {
            for (ri, &k) in r.iter_mut().zip(&rows) {
                *ri -= g[m][k] * a;
            }
        }
    }
    let n = rows.len();
    let mut gram = vec![vec![0.0; n]; n];
    for (i, &ki) in rows.iter().enumerate() {
        for (j, &kj) in rows.iter().enumerate() {
            gram[i][j] = free.iter().map(|&m| g[m][ki] * g[m][kj]).sum();
        }
    }
    let y = solve_dense(gram, r)?;
    let mut a = fixed;
    for &m in &free {
        a[m] = rows.iter().zip(&y).map(|(&k, yk)| g[m][k] * yk).sum();
        if !(a[m] >= bounds[m].0 && a[m] <= bounds[m].1) {
            return None;
        }
    }
    Some(a)
}

/// Gaussian elimination with partial pivoting on a small dense system
/// (at most one row per DoF; a linear-algebra crate would outweigh it).
fn solve_dense(mut m: Vec<Vec<f64>>, mut b: Vec<f64>) -> Option<Vec<f64>> {
    let n = b.len();
    let norm = m.iter().flatten().fold(0.0f64, |s, v| s.max(v.abs()));
    for c in 0..n {
        let p = (c..n).max_by(|&i, &j| m[i][c].abs().total_cmp(&m[j][c].abs()))?;
        if m[p][c].abs() <= 1e-14 * norm {
            return None;
        }
        m.swap(c, p);
        b.swap(c, p);
        for r in c + 1..n {
            let (top, bottom) = m.split_at_mut(r);
            let (pivot, row) = (&top[c], &mut bottom[0]);
            let f = row[c] / pivot[c];
            for (x, p) in row[c..].iter_mut().zip(&pivot[c..]) {
                *x -= f * p;
            }
            b[r] -= f * b[c];
        }
    }
    let mut x = vec![0.0; n];
    for c in (0..n).rev() {
        let s: f64 = (c + 1..n).map(|k| m[c][k] * x[k]).sum();
        x[c] = (b[c] - s) / m[c][c];
    }
    Some(x)
}

/// min ½‖Σₘ a_m g_m − rhs‖² + ½ε‖a‖² over the box, by cyclic coordinate
/// descent: a dozen variables and a convex quadratic, where each
/// coordinate's minimiser is a clamp, so a few hundred sweeps converge
/// without a solver's set-up.
fn box_least_squares(g: &[Vec<f64>], rhs: &[f64], bounds: &[(f64, f64)]) -> Vec<f64> {
    let n = g.len();
    let dot = |x: &[f64], y: &[f64]| x.iter().zip(y).map(|(a, b)| a * b).sum::<f64>();
    let mut h: Vec<Vec<f64>> = (0..n)
        .map(|i| (0..n).map(|j| dot(&g[i], &g[j])).collect())
        .collect();
    let scale = (0..n).map(|i| h[i][i]).fold(0.0, f64::max);
    let eps = 1e-9 * scale.max(f64::MIN_POSITIVE);
    for (i, row) in h.iter_mut().enumerate() {
        row[i] += eps;
    }
    let f: Vec<f64> = g.iter().map(|gi| dot(gi, rhs)).collect();
    let mut a: Vec<f64> = bounds.iter().map(|b| b.0).collect();
    for _ in 0..2_000 {
        let mut moved = 0.0f64;
        for i in 0..n {
            let rest = dot(&h[i], &a) - h[i][i] * a[i];
            let v = ((f[i] - rest) / h[i][i]).clamp(bounds[i].0, bounds[i].1);
            moved = moved.max((v - a[i]).abs());
            a[i] = v;
        }
        if moved < 1e-13 {
            break;
        }
    }
    a
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]

    use super::*;
    use glam::DVec3;

    /// On the plant's own problems (25 targets over the training range, at
    /// rest and turning) the active-set method settles and agrees with the
    /// interior point (polished).
    #[test]
    fn the_active_set_method_solves_the_plants_problems() {
        let model = ocular_model::default_model().unwrap();
        let opt = StaticOptimizer::new(&model);
        let task = targets_ahead(&model);
        let mut solved = 0;
        for dy in [-0.16, -0.08, 0.0, 0.08, 0.16] {
            for dz in [-0.32, -0.16, 0.0, 0.16, 0.32] {
                let pose = crate::gaze_pose(&model, task(dy, dz)).unwrap();
                for speed in [0.0, 3.0] {
                    let u: Vec<f64> = (0..model.dof_count())
                        .map(|k| speed * ((k % 3) as f64 - 1.0))
                        .collect();
                    let mut data = Data::new(&model);
                    let (g, rhs, bounds) = opt.problem(&mut data, &pose.q, &u).unwrap();
                    if opt.check_reachable(&g, &rhs, &bounds).is_err() {
                        continue;
                    }
                    let fast = active_set(&g, &rhs, &bounds)
                        .unwrap_or_else(|| panic!("({dy}, {dz}), speed {speed}: no settle"));
                    let a0 = opt.interior_point(&g, &rhs, &bounds).unwrap();
                    let slow = polish(&g, &rhs, &bounds, &a0).unwrap_or(a0);
                    for (x, y) in fast.iter().zip(&slow) {
                        assert!((x - y).abs() < 1e-7, "{fast:?} vs {slow:?}");
                    }
                    solved += 1;
                }
            }
        }
        assert!(solved >= 45, "{solved} of 50 problems reachable");
    }

    /// The fixation task's target for offset (dy, dz): 1 m ahead of the
    /// point between the eye centres (as the `ball` body places it in the
    /// paper's model, whose origin is there up to the ball's offset).
    fn targets_ahead(model: &Model) -> impl Fn(f64, f64) -> DVec3 + '_ {
        let mut d = Data::new(model);
        d.refresh(model);
        let at = |n: &str| d.marker_position(model, model.marker_index(n).unwrap());
        let mid = 0.5 * (at("REye") + at("LEye"));
        move |dy, dz| mid + DVec3::new(1.0, dy, dz)
    }

    /// The active-set method and the interior point (polished) agree
    /// wherever the active set settles, on random feasible problems of the
    /// plant's shape (two eyes, six muscles and three moments each; where
    /// holding muscles leaves an eye fewer than three free ones the 6 × 6
    /// system is singular and the interior point decides).
    #[test]
    fn the_active_set_method_agrees_with_the_interior_point() {
        let model = ocular_model::default_model().unwrap();
        let opt = StaticOptimizer::new(&model);
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut uniform = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut agreed = 0;
        for _ in 0..200 {
            let mut g = vec![vec![0.0; 6]; 12];
            for (m, col) in g.iter_mut().enumerate() {
                let eye = m / 6;
                for k in 0..3 {
                    col[3 * eye + k] = 0.02 * (2.0 * uniform() - 1.0);
                }
            }
            let bounds = vec![(0.001, 1.0); 12];
            // A feasible point, some muscles at their lower bound.
            let a: Vec<f64> = (0..12)
                .map(|_| {
                    if uniform() < 0.3 {
                        0.001
                    } else {
                        0.001 + 0.5 * uniform()
                    }
                })
                .collect();
            let rhs: Vec<f64> = (0..6)
                .map(|k| (0..12).map(|m| g[m][k] * a[m]).sum())
                .collect();
            let fast = active_set(&g, &rhs, &bounds);
            let a0 = opt.interior_point(&g, &rhs, &bounds).unwrap();
            let slow = polish(&g, &rhs, &bounds, &a0).unwrap_or(a0);
            if let Some(fast) = fast {
                agreed += 1;
                for (x, y) in fast.iter().zip(&slow) {
                    assert!((x - y).abs() < 1e-7, "{fast:?} vs {slow:?}");
                }
            }
        }
        assert!(agreed > 0);
    }
}
