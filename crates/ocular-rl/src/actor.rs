//! The paper's actor for training: batched forward and backward written out
//! over [`crate::mlp`]'s matrix products, feature-major like the critic.
//!
//! Why by hand: burn-flex spent about 1.8 ms per update on this actor's
//! forward, backward and Adam step, and 0.5 ms per single-observation
//! action, for about 1.5 % of an update's arithmetic; the work is a few dozen
//! small operations whose framework cost dwarfs their arithmetic.
//! [`crate::nets::Actor`] (burn) stays as the reference the tests check
//! this against.
//!
//! Layers and names follow jEyeRL's `networks.Actor` state_dict (see
//! [`crate::nets::Actor`] for the architecture).

use crate::kernels::gemm::{matmul, matmul_strided, relu_mask};
use crate::kernels::view::View;
use crate::mlp::{LayerSpec, Params};
use crate::nets::{NamedTensors, ACTOR_LINEARS, ACT_DIM, OBS_DIM};
use crate::RlError;

const OBS1: usize = 0;
const OBS2: usize = 1;
const HEADS: [usize; 3] = [2, 4, 6]; // first layer of horizontal, coordination, vertical
const MAPS: [usize; 3] = [8, 10, 12]; // k layer of left, right, vertical maps (x0 follows)

/// The actor's layer specs.
pub fn actor_layers() -> Vec<LayerSpec> {
    ACTOR_LINEARS
        .iter()
        .map(|&(name, inputs, outputs)| LayerSpec {
            name: name.to_string(),
            inputs,
            outputs,
        })
        .collect()
}

/// The paper's actor as plain parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct ActorNet {
    layers: Vec<LayerSpec>,
    /// Parameters in [`actor_layers`] order.
    pub params: Params,
}

/// One action map's activations, `[n × batch]` each.
#[derive(Debug, Clone, Default)]
struct MapTape {
    x: Vec<f32>,
    zk: Vec<f32>,
    x0: Vec<f32>,
    out: Vec<f32>,
}

/// Activations of a forward pass (feature-major) and backward scratch.
#[derive(Debug, Clone, Default)]
pub struct ActorTape {
    batch: usize,
    threads: usize,
    obs: Vec<f32>,
    a1: Vec<f32>,
    f: Vec<f32>,
    /// Per head: hidden (256) and output.
    hidden: [Vec<f32>; 3],
    head: [Vec<f32>; 3],
    maps: [MapTape; 3],
    /// Actions `[12 × batch]`.
    action: Vec<f32>,
    // Backward scratch.
    d_f: Vec<f32>,
    d_a1: Vec<f32>,
    d_hidden: Vec<f32>,
    d_head: [Vec<f32>; 3],
    d_map: [Vec<f32>; 3],
    d_x: [Vec<f32>; 3],
    d_zk: Vec<f32>,
    d_x0: Vec<f32>,
}

impl ActorTape {
    /// Threads for the matrix products (see [`crate::mlp::Tape::set_threads`]).
    pub fn set_threads(&mut self, threads: usize) {
        self.threads = threads.max(1);
    }

    fn prepare(&mut self, batch: usize) {
        if self.batch == batch && !self.obs.is_empty() {
            return;
        }
        self.batch = batch;
        let z = |n: usize| vec![0.0; n * batch];
        self.obs = z(OBS_DIM);
        self.a1 = z(64);
        self.f = z(64);
        self.hidden = [z(256), z(256), z(256)];
        self.head = [z(2), z(2), z(4)];
        for (m, n) in self.maps.iter_mut().zip([2, 2, 4]) {
            *m = MapTape {
                x: z(n),
                zk: z(n),
                x0: z(n),
                out: z(n),
            };
        }
        self.action = z(ACT_DIM);
        self.d_f = z(64);
        self.d_a1 = z(64);
        self.d_hidden = z(256);
        self.d_head = [z(2), z(2), z(4)];
        self.d_map = [z(2), z(2), z(4)];
        self.d_x = [z(2), z(2), z(4)];
        self.d_zk = z(4);
        self.d_x0 = z(4);
    }

    /// Actions of the last forward pass, `[12 × batch]` (model muscle order).
    pub fn actions(&self) -> &[f32] {
        &self.action
    }

    /// Actions of the last forward pass as row-major `batch × 12`.
    pub fn actions_rows(&self, out: &mut Vec<f32>) {
        let b = self.batch;
        out.clear();
        out.resize(b * ACT_DIM, 0.0);
        for j in 0..ACT_DIM {
            for s in 0..b {
                out[s * ACT_DIM + j] = self.action[j * b + s];
            }
        }
    }
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// y = W·x + b (ReLU when `relu`), feature-major.
#[allow(clippy::too_many_arguments)]
fn dense(
    p: &Params,
    spec: &LayerSpec,
    l: usize,
    x: &[f32],
    y: &mut [f32],
    batch: usize,
    relu: bool,
    threads: usize,
) {
    matmul(
        y,
        p.weight(l, spec),
        View::row_major(x, spec.inputs, batch),
        false,
        threads,
    );
    for (row, &bias) in y.chunks_exact_mut(batch).zip(&p.b[l]) {
        for v in row.iter_mut() {
            let z = *v + bias;
            *v = if relu { z.max(0.0) } else { z };
        }
    }
}

/// Gradients of y = W·x + b given ∂L/∂y: writes ∂L/∂W, ∂L/∂b into `g`, and
/// sets (or with `accumulate` adds) ∂L/∂x into `dx`.
#[allow(clippy::too_many_arguments)]
fn dense_back(
    p: &Params,
    spec: &LayerSpec,
    l: usize,
    x: &[f32],
    dy: &[f32],
    g: &mut Params,
    dx: Option<(&mut [f32], bool)>,
    batch: usize,
    threads: usize,
) {
    let (i, o) = (spec.inputs, spec.outputs);
    let rs = g.stride(l);
    matmul_strided(
        &mut g.w[l],
        rs,
        View::row_major(dy, o, batch),
        View::row_major(x, i, batch).transposed(),
        false,
        threads,
    );
    for (gb, row) in g.b[l].iter_mut().zip(dy.chunks_exact(batch)) {
        *gb = row.iter().sum();
    }
    if let Some((dx, accumulate)) = dx {
        matmul(
            dx,
            p.weight(l, spec).transposed(),
            View::row_major(dy, o, batch),
            accumulate,
            threads,
        );
    }
}

impl ActorNet {
    /// From jEyeRL-named tensors (the layout of [`ActorNet::export`] and of
    /// [`crate::nets::Actor::export`]).
    pub fn import(t: &NamedTensors) -> Result<Self, RlError> {
        let layers = actor_layers();
        Ok(Self {
            params: Params::import(&layers, t, "")?,
            layers,
        })
    }

    /// Parameters by jEyeRL state_dict name.
    pub fn export(&self) -> NamedTensors {
        self.params.export(&self.layers, "")
    }

    /// Gradients by the names of [`ActorNet::export`].
    pub fn export_grads(&self, grads: &Params) -> NamedTensors {
        grads.export(&self.layers, "")
    }

    /// Zero gradient buffers.
    pub fn grads(&self) -> Params {
        Params::zeros(&self.layers)
    }

    /// The layers, by name and shape.
    pub fn layers(&self) -> &[LayerSpec] {
        &self.layers
    }

    /// Polyak averaging: self ← τ·online + (1 − τ)·self.
    pub fn soft_update(&mut self, online: &ActorNet, tau: f32) {
        self.params.soft_update(&online.params, tau, 1);
    }

    /// Actions for row-major observations `batch × 27`; read them with
    /// [`ActorTape::actions`].
    pub fn forward(&self, obs: &[f32], tape: &mut ActorTape) {
        let b = obs.len() / OBS_DIM;
        tape.prepare(b);
        let th = tape.threads;
        for (s, row) in obs.chunks_exact(OBS_DIM).enumerate() {
            for (j, &v) in row.iter().enumerate() {
                tape.obs[j * b + s] = v;
            }
        }
        let (p, ly) = (&self.params, &self.layers);
        dense(p, &ly[OBS1], OBS1, &tape.obs, &mut tape.a1, b, true, th);
        dense(p, &ly[OBS2], OBS2, &tape.a1, &mut tape.f, b, true, th);
        for (h, &l) in HEADS.iter().enumerate() {
            dense(p, &ly[l], l, &tape.f, &mut tape.hidden[h], b, true, th);
            dense(
                p,
                &ly[l + 1],
                l + 1,
                &tape.hidden[h],
                &mut tape.head[h],
                b,
                false,
                th,
            );
        }
        // Map inputs: left = h; right = (C₂·h_MR, C₁·h_LR); vertical = v.
        let [hz, c, v] = &tape.head;
        tape.maps[0].x.copy_from_slice(hz);
        for s in 0..b {
            tape.maps[1].x[s] = c[b + s] * hz[b + s];
            tape.maps[1].x[b + s] = c[s] * hz[s];
        }
        tape.maps[2].x.copy_from_slice(v);
        for (m, &l) in tape.maps.iter_mut().zip(&MAPS) {
            dense(p, &ly[l], l, &m.x, &mut m.zk, b, false, th);
            dense(p, &ly[l + 1], l + 1, &m.x, &mut m.x0, b, false, th);
            for (((o, &x), &zk), &x0) in m.out.iter_mut().zip(&m.x).zip(&m.zk).zip(&m.x0) {
                *o = sigmoid((sigmoid(zk) + 0.25) * (x - x0));
            }
        }
        // Model order: rLR rMR (right map), rSR..rIO (vertical), lLR lMR (left map), lSR..lIO.
        let rows = [
            (0, &tape.maps[1].out[..2 * b]),
            (2, &tape.maps[2].out[..4 * b]),
            (6, &tape.maps[0].out[..2 * b]),
            (8, &tape.maps[2].out[..4 * b]),
        ];
        for (first, src) in rows {
            tape.action[first * b..first * b + src.len()].copy_from_slice(src);
        }
    }

    /// Back-propagates ∂L/∂actions (`[12 × batch]`, feature-major) through
    /// the last [`ActorNet::forward`] into `grads`.
    pub fn backward(&self, tape: &mut ActorTape, d_action: &[f32], grads: &mut Params) {
        let b = tape.batch;
        let th = tape.threads;
        let (p, ly) = (&self.params, &self.layers);
        // ∂L/∂(map outputs); the vertical map feeds both eyes.
        tape.d_map[0].copy_from_slice(&d_action[6 * b..8 * b]);
        tape.d_map[1].copy_from_slice(&d_action[..2 * b]);
        for (k, d) in tape.d_map[2].iter_mut().enumerate() {
            *d = d_action[2 * b + k] + d_action[8 * b + k];
        }
        // Action maps: out = σ(u), u = k⊙(x − x0), k = σ(zk) + 0.25.
        let d_x = &mut tape.d_x;
        for g in 0..3 {
            let m = &tape.maps[g];
            let n = m.x.len();
            let (d_zk, d_x0) = (&mut tape.d_zk[..n], &mut tape.d_x0[..n]);
            for e in 0..n {
                let s = m.out[e];
                let du = tape.d_map[g][e] * s * (1.0 - s);
                let sk = sigmoid(m.zk[e]);
                d_zk[e] = du * (m.x[e] - m.x0[e]) * sk * (1.0 - sk);
                d_x0[e] = -du * (sk + 0.25);
                d_x[g][e] = du * (sk + 0.25);
            }
            let l = MAPS[g];
            dense_back(
                p,
                &ly[l],
                l,
                &m.x,
                d_zk,
                grads,
                Some((&mut d_x[g], true)),
                b,
                th,
            );
            dense_back(
                p,
                &ly[l + 1],
                l + 1,
                &m.x,
                d_x0,
                grads,
                Some((&mut d_x[g], true)),
                b,
                th,
            );
        }
        // Head outputs: left map reads h; right map reads (C₂·h_MR, C₁·h_LR).
        let [hz, c, _] = &tape.head;
        let [dh, dc, dv] = &mut tape.d_head;
        dh.copy_from_slice(&d_x[0]);
        for s in 0..b {
            let (r0, r1) = (d_x[1][s], d_x[1][b + s]);
            dc[b + s] = r0 * hz[b + s];
            dh[b + s] += r0 * c[b + s];
            dc[s] = r1 * hz[s];
            dh[s] += r1 * c[s];
        }
        dv.copy_from_slice(&d_x[2]);
        // Heads, accumulating ∂L/∂f.
        for (h, &l) in HEADS.iter().enumerate() {
            dense_back(
                p,
                &ly[l + 1],
                l + 1,
                &tape.hidden[h],
                &tape.d_head[h],
                grads,
                Some((&mut tape.d_hidden, false)),
                b,
                th,
            );
            relu_mask(&mut tape.d_hidden, &tape.hidden[h]);
            dense_back(
                p,
                &ly[l],
                l,
                &tape.f,
                &tape.d_hidden,
                grads,
                Some((&mut tape.d_f, h > 0)),
                b,
                th,
            );
        }
        relu_mask(&mut tape.d_f, &tape.f);
        dense_back(
            p,
            &ly[OBS2],
            OBS2,
            &tape.a1,
            &tape.d_f,
            grads,
            Some((&mut tape.d_a1, false)),
            b,
            th,
        );
        relu_mask(&mut tape.d_a1, &tape.a1);
        dense_back(
            p, &ly[OBS1], OBS1, &tape.obs, &tape.d_a1, grads, None, b, th,
        );
    }
}
