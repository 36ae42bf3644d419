//! The paper's actor and critic as burn modules.
//!
//! Parameters are exchanged by their PyTorch `state_dict` names and layouts
//! (`weight` is `[out, in]`), so the paper's trained actor loads into
//! [`Actor`] and ocular's checkpoints load into PyTorch.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::nn::Linear;
use burn::tensor::activation::{relu, sigmoid};
use burn::tensor::{Device, Gradients, Tensor, TensorData};

use crate::RlError;

/// Observation length of the paper's task.
pub const OBS_DIM: usize = 27;
/// Action length (twelve excitations).
pub const ACT_DIM: usize = 12;

pub use crate::store::NamedTensors;

fn export_linear(out: &mut NamedTensors, name: &str, l: &Linear) {
    let w = l.weight.val();
    let [inp, outp] = w.dims();
    // burn stores [in, out]; PyTorch [out, in].
    let wt = w
        .transpose()
        .into_data()
        .try_to_vec::<f32>()
        .unwrap_or_default();
    out.insert(format!("{name}.weight"), (vec![outp, inp], wt));
    if let Some(b) = &l.bias {
        let bv = b.val().into_data().try_to_vec::<f32>().unwrap_or_default();
        out.insert(format!("{name}.bias"), (vec![outp], bv));
    }
}

fn export_linear_grad(out: &mut NamedTensors, name: &str, l: &Linear, grads: &Gradients) {
    let mut put = |n: String, p: &Param<Tensor<2>>| {
        if let Some(g) = p.val().grad(grads) {
            let [i, o] = g.dims();
            let v = g
                .transpose()
                .into_data()
                .try_to_vec::<f32>()
                .unwrap_or_default();
            out.insert(n, (vec![o, i], v));
        }
    };
    put(format!("{name}.weight"), &l.weight);
    if let Some(b) = l.bias.as_ref().and_then(|b| b.val().grad(grads)) {
        let v = b.into_data().try_to_vec::<f32>().unwrap_or_default();
        out.insert(format!("{name}.bias"), (vec![v.len()], v));
    }
}

fn import_linear(
    t: &NamedTensors,
    name: &str,
    inputs: usize,
    outputs: usize,
    init: &mut Init<'_>,
) -> Result<Linear, RlError> {
    let w = crate::store::tensor(t, format!("{name}.weight"), vec![outputs, inputs], true)?;
    let b = crate::store::tensor(t, format!("{name}.bias"), vec![outputs], true)?;
    Ok(init.layer_from(inputs, outputs, w, b))
}

/// Builds layers with PyTorch's default initialisation (weight and bias
/// uniform in ±1/√fan_in), drawn from a seeded stream rather than burn's
/// process-global RNG so that two agents built in parallel stay reproducible,
/// and with parameter ids numbered in build order so optimiser state saved
/// with one instance applies to a rebuilt one.
pub struct Init<'a> {
    rng: &'a mut dyn rand::RngCore,
    next_id: u64,
    device: Device,
}

impl<'a> Init<'a> {
    /// Layers drawn from `rng`, ids from `first_id`, on `device`.
    pub fn new(rng: &'a mut dyn rand::RngCore, first_id: u64, device: &Device) -> Self {
        Self {
            rng,
            next_id: first_id,
            device: device.clone(),
        }
    }

    fn id(&mut self) -> ParamId {
        self.next_id += 1;
        ParamId::from(self.next_id)
    }

    fn linear(&mut self, inputs: usize, outputs: usize) -> Linear {
        use rand::Rng;
        let bound = 1.0 / (inputs as f32).sqrt();
        let mut draw = |n: usize| -> Vec<f32> {
            (0..n)
                .map(|_| self.rng.random_range(-bound..=bound))
                .collect()
        };
        let w = draw(inputs * outputs);
        let b = draw(outputs);
        self.layer_from(inputs, outputs, w, b)
    }

    /// A layer from PyTorch-layout values (`w` is `[outputs, inputs]`).
    pub(crate) fn layer_from(
        &mut self,
        inputs: usize,
        outputs: usize,
        w: Vec<f32>,
        b: Vec<f32>,
    ) -> Linear {
        // Transposed here, not as a tensor view, so the weight is contiguous
        // whether it was just built or reloaded (the matmul kernel, hence the
        // rounding, depends on the layout).
        let mut wt = vec![0.0; w.len()];
        for o in 0..outputs {
            for i in 0..inputs {
                wt[i * outputs + o] = w[o * inputs + i];
            }
        }
        let w = Tensor::<2>::from_data(TensorData::new(wt, [inputs, outputs]), &self.device);
        let b = Tensor::<1>::from_data(TensorData::new(b, [outputs]), &self.device);
        Linear {
            weight: Param::initialized(self.id(), w).set_require_grad(true),
            bias: Some(Param::initialized(self.id(), b).set_require_grad(true)),
        }
    }
}

/// A two-layer head `64 → 256 (ReLU) → n` (`*.model.1`, `*.model.3` in PyTorch).
#[derive(Module, Debug)]
pub struct Head {
    l1: Linear,
    l2: Linear,
}

impl Head {
    fn new(inputs: usize, hidden: usize, n: usize, init: &mut Init<'_>) -> Self {
        Self {
            l1: init.linear(inputs, hidden),
            l2: init.linear(hidden, n),
        }
    }

    fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.l2.forward(relu(self.l1.forward(x)))
    }
}

/// The action-mapping layer: k = σ(W_k x + b_k) + 0.25, x₀ = W₀ x + b₀,
/// out = σ(k ⊙ (x − x₀)).
#[derive(Module, Debug)]
pub struct ActionMap {
    k: Linear,
    x0: Linear,
}

impl ActionMap {
    fn new(n: usize, init: &mut Init<'_>) -> Self {
        Self {
            k: init.linear(n, n),
            x0: init.linear(n, n),
        }
    }

    fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let k = sigmoid(self.k.forward(x.clone())).add_scalar(0.25);
        let x0 = self.x0.forward(x.clone());
        sigmoid(k * (x - x0))
    }
}

/// The paper's actor (jEyeRL `networks.Actor`): an observer 27 → 64 → 64, a
/// horizontal head (left LR, left MR), a coordination head (C₁, C₂) that yokes
/// right MR = C₁·left LR and right LR = C₂·left MR, and a vertical head (SR,
/// IR, SO, IO) shared by both eyes, each through an [`ActionMap`].
#[derive(Module, Debug)]
pub struct Actor {
    obs1: Linear,
    obs2: Linear,
    horizontal: Head,
    coordination: Head,
    vertical: Head,
    left_map: ActionMap,
    right_map: ActionMap,
    vertical_map: ActionMap,
}

/// The actor's layers: state_dict name, inputs, outputs.
pub(crate) const ACTOR_LINEARS: [(&str, usize, usize); 14] = [
    ("aobs.obs.model.1", OBS_DIM, 64),
    ("aobs.obs.model.3", 64, 64),
    ("anet.horizontalNN.model.1", 64, 256),
    ("anet.horizontalNN.model.3", 256, 2),
    ("anet.hcoordinationNN.model.1", 64, 256),
    ("anet.hcoordinationNN.model.3", 256, 2),
    ("anet.verticalNN.model.1", 64, 256),
    ("anet.verticalNN.model.3", 256, 4),
    ("anet.LHorzActMap.k", 2, 2),
    ("anet.LHorzActMap.x0", 2, 2),
    ("anet.RHorzActMap.k", 2, 2),
    ("anet.RHorzActMap.x0", 2, 2),
    ("anet.VertActmap.k", 4, 4),
    ("anet.VertActmap.x0", 4, 4),
];

impl Actor {
    /// A freshly initialised actor.
    pub fn new(init: &mut Init<'_>) -> Self {
        Self {
            obs1: init.linear(OBS_DIM, 64),
            obs2: init.linear(64, 64),
            horizontal: Head::new(64, 256, 2, init),
            coordination: Head::new(64, 256, 2, init),
            vertical: Head::new(64, 256, 4, init),
            left_map: ActionMap::new(2, init),
            right_map: ActionMap::new(2, init),
            vertical_map: ActionMap::new(4, init),
        }
    }

    fn linears(&self) -> [&Linear; 14] {
        [
            &self.obs1,
            &self.obs2,
            &self.horizontal.l1,
            &self.horizontal.l2,
            &self.coordination.l1,
            &self.coordination.l2,
            &self.vertical.l1,
            &self.vertical.l2,
            &self.left_map.k,
            &self.left_map.x0,
            &self.right_map.k,
            &self.right_map.x0,
            &self.vertical_map.k,
            &self.vertical_map.x0,
        ]
    }

    /// Parameters by PyTorch `state_dict` name.
    pub fn export(&self) -> NamedTensors {
        let mut out = NamedTensors::new();
        for ((name, _, _), l) in ACTOR_LINEARS.iter().zip(self.linears()) {
            export_linear(&mut out, name, l);
        }
        out
    }

    /// Gradients of the parameters after a backward pass, by the names and
    /// layouts of [`Actor::export`].
    pub fn export_grads(&self, grads: &Gradients) -> NamedTensors {
        let mut out = NamedTensors::new();
        for ((name, _, _), l) in ACTOR_LINEARS.iter().zip(self.linears()) {
            export_linear_grad(&mut out, name, l, grads);
        }
        out
    }

    /// Builds an actor from PyTorch-named tensors (the paper's `state_dict`).
    pub fn import(t: &NamedTensors, init: &mut Init<'_>) -> Result<Self, RlError> {
        let mut l = Vec::with_capacity(14);
        for (name, i, o) in ACTOR_LINEARS {
            l.push(import_linear(t, name, i, o, init)?);
        }
        let mut it = l.into_iter();
        let mut next = || it.next().ok_or(RlError::Format("actor layers".into()));
        Ok(Self {
            obs1: next()?,
            obs2: next()?,
            horizontal: Head {
                l1: next()?,
                l2: next()?,
            },
            coordination: Head {
                l1: next()?,
                l2: next()?,
            },
            vertical: Head {
                l1: next()?,
                l2: next()?,
            },
            left_map: ActionMap {
                k: next()?,
                x0: next()?,
            },
            right_map: ActionMap {
                k: next()?,
                x0: next()?,
            },
            vertical_map: ActionMap {
                k: next()?,
                x0: next()?,
            },
        })
    }

    /// Excitations `[batch, 12]` (model muscle order rLR … lIO) for
    /// observations `[batch, 27]`.
    pub fn forward(&self, obs: Tensor<2>) -> Tensor<2> {
        let f = relu(self.obs2.forward(relu(self.obs1.forward(obs))));
        let h = self.horizontal.forward(f.clone());
        let c = self.coordination.forward(f.clone());
        let v = self.vertical.forward(f);
        let left = self.left_map.forward(h.clone());
        let h_lr = h.clone().narrow(1, 0, 1);
        let h_mr = h.narrow(1, 1, 1);
        let c1 = c.clone().narrow(1, 0, 1);
        let c2 = c.narrow(1, 1, 1);
        // Right LR is yoked to left MR through C₂, right MR to left LR through C₁.
        let right = self
            .right_map
            .forward(Tensor::cat(vec![c2 * h_mr, c1 * h_lr], 1));
        let vert = self.vertical_map.forward(v);
        Tensor::cat(vec![right.narrow(1, 0, 2), vert.clone(), left, vert], 1)
    }
}

/// The critic: (27 + 12) → 1024 → 512 → 300 → 1, ReLU, linear output.
#[derive(Module, Debug)]
pub struct Critic {
    l1: Linear,
    l2: Linear,
    l3: Linear,
    l4: Linear,
}

/// Hidden widths of the critic.
pub const CRITIC_HIDDEN: [usize; 3] = [1024, 512, 300];

impl Critic {
    /// A freshly initialised critic.
    pub fn new(init: &mut Init<'_>) -> Self {
        let [a, b, c] = CRITIC_HIDDEN;
        Self {
            l1: init.linear(OBS_DIM + ACT_DIM, a),
            l2: init.linear(a, b),
            l3: init.linear(b, c),
            l4: init.linear(c, 1),
        }
    }

    /// Q(s, a), `[batch, 1]`.
    pub fn forward(&self, obs: Tensor<2>, action: Tensor<2>) -> Tensor<2> {
        let x = Tensor::cat(vec![obs, action], 1);
        let x = relu(self.l1.forward(x));
        let x = relu(self.l2.forward(x));
        let x = relu(self.l3.forward(x));
        self.l4.forward(x)
    }

    /// Parameters by name (`model.0` … `model.6`, like an `nn.Sequential`).
    pub fn export(&self) -> NamedTensors {
        let mut out = NamedTensors::new();
        for (i, l) in [&self.l1, &self.l2, &self.l3, &self.l4]
            .into_iter()
            .enumerate()
        {
            export_linear(&mut out, &format!("model.{}", 2 * i), l);
        }
        out
    }

    /// Gradients of the parameters after a backward pass, by the names of
    /// [`Critic::export`].
    pub fn export_grads(&self, grads: &Gradients) -> NamedTensors {
        let mut out = NamedTensors::new();
        for (i, l) in [&self.l1, &self.l2, &self.l3, &self.l4]
            .into_iter()
            .enumerate()
        {
            export_linear_grad(&mut out, &format!("model.{}", 2 * i), l, grads);
        }
        out
    }

    /// Builds a critic from named tensors.
    pub fn import(t: &NamedTensors, init: &mut Init<'_>) -> Result<Self, RlError> {
        let [a, b, c] = CRITIC_HIDDEN;
        Ok(Self {
            l1: import_linear(t, "model.0", OBS_DIM + ACT_DIM, a, init)?,
            l2: import_linear(t, "model.2", a, b, init)?,
            l3: import_linear(t, "model.4", b, c, init)?,
            l4: import_linear(t, "model.6", c, 1, init)?,
        })
    }
}

struct Collect(Vec<Tensor<1>>);

impl ModuleVisitor for Collect {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let t = param.val().inner();
        let n = t.shape().num_elements();
        self.0.push(t.reshape([n]));
    }
}

struct Polyak {
    tau: f32,
    online: std::vec::IntoIter<Tensor<1>>,
}

impl ModuleMapper for Polyak {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let tau = self.tau;
        match self.online.next() {
            Some(o) => param.map(|t| {
                let shape = t.shape();
                t.mul_scalar(1.0 - tau) + o.reshape(shape).mul_scalar(tau)
            }),
            None => param,
        }
    }
}

/// Soft (Polyak) update: target ← τ·online + (1 − τ)·target, parameter by
/// parameter in declaration order (both modules have the same structure).
pub fn soft_update<M: Module>(target: M, online: &M, tau: f32) -> M {
    let mut c = Collect(Vec::new());
    online.visit(&mut c);
    let mut p = Polyak {
        tau,
        online: c.0.into_iter(),
    };
    target.map(&mut p)
}
