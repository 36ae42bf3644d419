//! The paper's actor network (Iskander & Hossny 2022; jEyeRL `networks.Actor`).
//!
//! Forward pass, as the paper's code computes it (established against the
//! golden observation/action pairs shipped with the weights):
//!
//! * observer: f = ReLU(W₂·ReLU(W₁·o + b₁) + b₂), 27 → 64 → 64;
//! * three heads 64 → 256 (ReLU) → n: horizontal h = (left LR, left MR) raw,
//!   coordination c = (C₁, C₂), vertical v = (SR, IR, SO, IO) raw;
//! * action mapping per group, k = σ(W_k·x + b_k) + 0.25, x₀ = W₀·x + b₀,
//!   out = σ(k ⊙ (x − x₀)): left = map_L(h); right = map_R(C₂·h_MR, C₁·h_LR)
//!   = (right LR, right MR); vertical = map_V(v), shared by both eyes;
//! * actions in the model's muscle order rLR rMR rSR rIR rSO rIO lLR lMR lSR lIR lSO lIO.
//!
//! The observation is in the jEyeRL layout (`ObsLayout::JEyeRL`). The
//! networks are a few small dense layers, so a hand-written f32 forward is
//! simpler than pulling in a tensor library for inference.

use crate::RlError;

/// The paper's trained actor weights (jEyeRL, MIT licence, © 2022 Julie Iskander), embedded.
pub const JEYERL_ACTOR_SAFETENSORS: &[u8] =
    include_bytes!("../../../models/jeyerl/jEyeRL_trained_actor.safetensors");

#[derive(Debug, Clone)]
struct Dense {
    w: Vec<f32>,
    b: Vec<f32>,
    inputs: usize,
}

impl Dense {
    fn apply(&self, x: &[f32], out: &mut Vec<f32>) {
        out.clear();
        for (row, b) in self.w.chunks_exact(self.inputs).zip(&self.b) {
            out.push(row.iter().zip(x).map(|(w, v)| w * v).sum::<f32>() + b);
        }
    }
}

#[derive(Debug, Clone)]
struct ActionMap {
    k: Dense,
    x0: Dense,
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

impl ActionMap {
    fn apply(&self, x: &[f32]) -> Vec<f32> {
        let (mut k, mut x0) = (Vec::new(), Vec::new());
        self.k.apply(x, &mut k);
        self.x0.apply(x, &mut x0);
        x.iter()
            .zip(k.iter().zip(&x0))
            .map(|(&v, (&k, &x0))| sigmoid((sigmoid(k) + 0.25) * (v - x0)))
            .collect()
    }
}

/// The paper's trained actor: jEyeRL observation (27) → excitations (12).
#[derive(Debug, Clone)]
pub struct JEyeRLActor {
    obs1: Dense,
    obs2: Dense,
    horizontal: [Dense; 2],
    coordination: [Dense; 2],
    vertical: [Dense; 2],
    left_map: ActionMap,
    right_map: ActionMap,
    vertical_map: ActionMap,
}

impl JEyeRLActor {
    /// The embedded trained actor of the paper.
    pub fn paper() -> Result<Self, RlError> {
        Self::from_safetensors(JEYERL_ACTOR_SAFETENSORS)
    }

    /// Loads an actor from a safetensors file with jEyeRL's state_dict names.
    pub fn load(path: &std::path::Path) -> Result<Self, RlError> {
        let bytes = std::fs::read(path).map_err(|source| RlError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_safetensors(&bytes)
    }

    /// Builds an actor from safetensors bytes.
    pub fn from_safetensors(bytes: &[u8]) -> Result<Self, RlError> {
        let (tensors, _) = crate::store::from_bytes(bytes)?;
        Self::from_tensors(&tensors)
    }

    /// Builds an actor from tensors with jEyeRL's state_dict names.
    pub fn from_tensors(tensors: &crate::nets::NamedTensors) -> Result<Self, RlError> {
        let dense = |name: &str, inputs: usize, outputs: usize| -> Result<Dense, RlError> {
            let get = |n, shape| crate::store::tensor(tensors, n, shape, false);
            Ok(Dense {
                w: get(format!("{name}.weight"), vec![outputs, inputs])?,
                b: get(format!("{name}.bias"), vec![outputs])?,
                inputs,
            })
        };
        let head = |p: &str, n: usize| -> Result<[Dense; 2], RlError> {
            Ok([
                dense(&format!("{p}.model.1"), 64, 256)?,
                dense(&format!("{p}.model.3"), 256, n)?,
            ])
        };
        let map = |p: &str, n: usize| -> Result<ActionMap, RlError> {
            Ok(ActionMap {
                k: dense(&format!("{p}.k"), n, n)?,
                x0: dense(&format!("{p}.x0"), n, n)?,
            })
        };
        Ok(Self {
            obs1: dense("aobs.obs.model.1", 27, 64)?,
            obs2: dense("aobs.obs.model.3", 64, 64)?,
            horizontal: head("anet.horizontalNN", 2)?,
            coordination: head("anet.hcoordinationNN", 2)?,
            vertical: head("anet.verticalNN", 4)?,
            left_map: map("anet.LHorzActMap", 2)?,
            right_map: map("anet.RHorzActMap", 2)?,
            vertical_map: map("anet.VertActmap", 4)?,
        })
    }

    /// Excitations (model muscle order) for a jEyeRL-layout observation.
    pub fn act(&self, obs: &[f32]) -> Result<[f32; 12], RlError> {
        if obs.len() != 27 || obs.iter().any(|v| !v.is_finite()) {
            return Err(RlError::Observation);
        }
        let relu = |v: &mut Vec<f32>| v.iter_mut().for_each(|x| *x = x.max(0.0));
        let (mut a, mut f) = (Vec::new(), Vec::new());
        self.obs1.apply(obs, &mut a);
        relu(&mut a);
        self.obs2.apply(&a, &mut f);
        relu(&mut f);
        let head = |h: &[Dense; 2]| {
            let (mut t, mut out) = (Vec::new(), Vec::new());
            h[0].apply(&f, &mut t);
            t.iter_mut().for_each(|x| *x = x.max(0.0));
            h[1].apply(&t, &mut out);
            out
        };
        let h = head(&self.horizontal);
        let c = head(&self.coordination);
        let v = head(&self.vertical);
        let left = self.left_map.apply(&h);
        // Right LR is yoked to left MR through C₂, right MR to left LR through C₁.
        let right = self.right_map.apply(&[c[1] * h[1], c[0] * h[0]]);
        let vert = self.vertical_map.apply(&v);
        Ok([
            right[0], right[1], vert[0], vert[1], vert[2], vert[3], left[0], left[1], vert[0],
            vert[1], vert[2], vert[3],
        ])
    }
}
