//! A ReLU multilayer perceptron written out over the `gemm` crate: forward,
//! backward, PyTorch's Adam and Polyak averaging, fused and allocation-free.
//! The learner's critic runs on it.
//!
//! Why by hand and not as burn modules: at the paper's sizes (batch 64,
//! 39 → 1024 → 512 → 300 → 1) burn-flex spent about 60 % of a DDPG update
//! outside its matrix products — elementwise passes, allocation, the
//! autodiff graph (docs/decisions.md) — and the critic carries 98 % of the
//! update's arithmetic. The matrix products here are the same `gemm` kernels
//! burn calls; what is written by hand is only the glue around them.
//!
//! Activations are feature-major (`[features × batch]`, row-major), weights
//! are PyTorch's `[out × in]`, so a layer is `Z = W·X + b`.

use std::ops::Range;

use rayon::prelude::*;

use crate::kernels::amx::PackedWeight;
use crate::kernels::gemm::{matmul_split_rows, matmul_strided, relu_mask, row_stride};
use crate::kernels::view::View;
use crate::nets::NamedTensors;
use crate::RlError;

/// Elements per task of the parallel elementwise passes.
const CHUNK: usize = 32 * 1024;

/// Number format of the critic's matrix products.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// f32 throughout (PyTorch's default; the paper's numbers).
    #[default]
    F32,
    /// Products with both operands rounded to bfloat16 and f32 sums, on
    /// Intel AMX tiles ([`crate::kernels::amx`]); everything else, parameters and
    /// Adam's state included, stays f32. Needs a CPU with AMX-BF16.
    Bf16,
}

impl Precision {
    /// A typed error where this CPU cannot run `self`.
    pub fn check(self) -> Result<(), RlError> {
        if self == Precision::Bf16 && !crate::kernels::amx::available() {
            return Err(RlError::Config(
                "precision \"bf16\" needs a CPU with AMX-BF16 (Intel Xeon 4th generation or later) and an OS that grants it; this machine has none: use \"f32\"".into(),
            ));
        }
        Ok(())
    }
}

/// `matmul_strided` in `precision`.
fn product(
    dst: &mut [f32],
    dst_rs: usize,
    a: View<'_>,
    b: View<'_>,
    threads: usize,
    precision: Precision,
) {
    match precision {
        Precision::F32 => matmul_strided(dst, dst_rs, a, b, false, threads),
        Precision::Bf16 => crate::kernels::amx::matmul(dst, dst_rs, a, b, false, threads),
    }
}

/// One dense layer: its PyTorch name (`….weight`, `….bias`) and shape.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LayerSpec {
    /// Name prefix in the state_dict.
    pub name: String,
    /// Input width.
    pub inputs: usize,
    /// Output width.
    pub outputs: usize,
}

/// The layers of an `nn.Sequential` of Linear and ReLU with widths `sizes`
/// (Linear layers at even indices: `model.0`, `model.2`, …).
pub fn chain(sizes: &[usize]) -> Vec<LayerSpec> {
    sizes
        .windows(2)
        .enumerate()
        .map(|(l, s)| LayerSpec {
            name: format!("model.{}", 2 * l),
            inputs: s[0],
            outputs: s[1],
        })
        .collect()
}

/// Weights and biases of every layer (also the shape of gradients and of
/// Adam's moments).
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    /// `w[l]`: layer l's weight, `[out × stride(l)]` row-major: row o holds
    /// the weights from the `in` inputs, then zeros up to the stride
    /// (`stride(l) = in` except for wide layers, see [`Params::stride`]).
    pub w: Vec<Vec<f32>>,
    /// `b[l]`: layer l's bias, `[out]`.
    pub b: Vec<Vec<f32>>,
    strides: Vec<usize>,
}

impl Params {
    /// Zeros shaped like `layers`.
    pub fn zeros(layers: &[LayerSpec]) -> Self {
        let strides: Vec<usize> = layers.iter().map(|l| row_stride(l.inputs)).collect();
        Self {
            w: layers
                .iter()
                .zip(&strides)
                .map(|(l, s)| vec![0.0; s * l.outputs])
                .collect(),
            b: layers.iter().map(|l| vec![0.0; l.outputs]).collect(),
            strides,
        }
    }

    /// Elements between the starts of two rows of `w[l]`.
    pub fn stride(&self, l: usize) -> usize {
        self.strides[l]
    }

    /// Layer l's weight as a matrix view.
    pub(crate) fn weight(&self, l: usize, spec: &LayerSpec) -> View<'_> {
        View::strided(&self.w[l], spec.outputs, spec.inputs, self.strides[l])
    }

    /// By name (`{prefix}{layer}.weight` `[out, in]`, `….bias` `[out]`).
    pub fn export(&self, layers: &[LayerSpec], prefix: &str) -> NamedTensors {
        let mut out = NamedTensors::new();
        for (l, spec) in layers.iter().enumerate() {
            let (i, o) = (spec.inputs, spec.outputs);
            let name = &spec.name;
            let s = self.strides[l];
            let w: Vec<f32> = self.w[l]
                .chunks(s)
                .flat_map(|row| &row[..i])
                .copied()
                .collect();
            out.insert(format!("{prefix}{name}.weight"), (vec![o, i], w));
            out.insert(format!("{prefix}{name}.bias"), (vec![o], self.b[l].clone()));
        }
        out
    }

    /// From named tensors in [`Params::export`]'s layout; shapes and
    /// finiteness are checked.
    pub fn import(layers: &[LayerSpec], t: &NamedTensors, prefix: &str) -> Result<Self, RlError> {
        let get = |name, shape| crate::store::tensor(t, name, shape, true);
        let mut p = Params::zeros(layers);
        for (l, spec) in layers.iter().enumerate() {
            let (i, o) = (spec.inputs, spec.outputs);
            let name = &spec.name;
            let w = get(format!("{prefix}{name}.weight"), vec![o, i])?;
            let s = p.strides[l];
            for (dst, src) in p.w[l].chunks_mut(s).zip(w.chunks_exact(i.max(1))) {
                dst[..i].copy_from_slice(&src[..i]);
            }
            p.b[l] = get(format!("{prefix}{name}.bias"), vec![o])?;
        }
        Ok(p)
    }

    /// Polyak averaging: self ← τ·online + (1 − τ)·self, on `threads`
    /// threads of the current rayon pool (elementwise: same numbers).
    pub fn soft_update(&mut self, online: &Params, tau: f32, threads: usize) {
        let blend = |t: &mut [f32], o: &[f32]| {
            for (t, &o) in t.iter_mut().zip(o) {
                *t = *t * (1.0 - tau) + o * tau;
            }
        };
        for (t, o) in self.slices_mut().zip(online.slices()) {
            if threads > 1 && t.len() > CHUNK {
                t.par_chunks_mut(CHUNK)
                    .zip(o.par_chunks(CHUNK))
                    .for_each(|(t, o)| blend(t, o));
            } else {
                blend(t, o);
            }
        }
    }

    fn slices(&self) -> impl Iterator<Item = &Vec<f32>> {
        self.w.iter().zip(&self.b).flat_map(|(w, b)| [w, b])
    }

    fn slices_mut(&mut self) -> impl Iterator<Item = &mut Vec<f32>> {
        self.w.iter_mut().zip(&mut self.b).flat_map(|(w, b)| [w, b])
    }
}

/// A fully connected network with ReLU between layers and a linear output.
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    sizes: Vec<usize>,
    layers: Vec<LayerSpec>,
    layer_norm: bool,
    /// The parameters.
    pub params: Params,
}

/// PyTorch's `LayerNorm` ε.
const LN_EPS: f32 = 1e-5;

/// Normalises each column of the `[o × b]` pre-activations `y` over its o
/// features (LayerNorm without the affine parameters, which the next
/// layer's weights and this layer's bias already provide up to the ReLU's
/// threshold), keeps ẑ and 1/σ per column, and writes ReLU(ẑ) into `y`.
fn layer_norm_relu(
    y: &mut [f32],
    b: usize,
    zhat: &mut Vec<f32>,
    inv: &mut Vec<f32>,
    var: &mut Vec<f32>,
) {
    let o = y.len() / b.max(1);
    inv.clear();
    inv.resize(b, 0.0);
    zhat.clear();
    zhat.resize(y.len(), 0.0);
    for row in y.chunks_exact(b) {
        for (m, &v) in inv.iter_mut().zip(row) {
            *m += v;
        }
    }
    let scale = 1.0 / o as f32;
    for m in inv.iter_mut() {
        *m *= scale;
    }
    for (zr, row) in zhat.chunks_exact_mut(b).zip(y.chunks_exact(b)) {
        for ((z, &v), &m) in zr.iter_mut().zip(row).zip(inv.iter()) {
            *z = v - m;
        }
    }
    // inv now becomes 1/σ: the variance summed from the centred values.
    var.clear();
    var.resize(b, 0.0);
    for zr in zhat.chunks_exact(b) {
        for (s, &z) in var.iter_mut().zip(zr) {
            *s += z * z;
        }
    }
    for (i, s) in inv.iter_mut().zip(var.iter()) {
        *i = 1.0 / (s * scale + LN_EPS).sqrt();
    }
    for (zr, row) in zhat.chunks_exact_mut(b).zip(y.chunks_exact_mut(b)) {
        for ((z, v), &i) in zr.iter_mut().zip(row.iter_mut()).zip(inv.iter()) {
            *z *= i;
            *v = z.max(0.0);
        }
    }
}

/// Back-propagates ∂loss/∂ẑ (`g`, `[o × b]`, in place) through
/// [`layer_norm_relu`]'s normalisation to ∂loss/∂z:
/// (g − mean(g) − ẑ·mean(g·ẑ))/σ per column.
fn layer_norm_backward(g: &mut [f32], b: usize, zhat: &[f32], inv: &[f32], tmp: &mut Vec<f32>) {
    let o = g.len() / b.max(1);
    tmp.clear();
    tmp.resize(2 * b, 0.0);
    let (m1, m2) = tmp.split_at_mut(b);
    for (gr, zr) in g.chunks_exact(b).zip(zhat.chunks_exact(b)) {
        for s in 0..b {
            m1[s] += gr[s];
            m2[s] += gr[s] * zr[s];
        }
    }
    let scale = 1.0 / o as f32;
    for (gr, zr) in g.chunks_exact_mut(b).zip(zhat.chunks_exact(b)) {
        for s in 0..b {
            gr[s] = inv[s] * (gr[s] - m1[s] * scale - zr[s] * m2[s] * scale);
        }
    }
}

/// Activations of one forward pass and the scratch of the backward pass.
#[derive(Debug, Clone, Default)]
pub struct Tape {
    batch: usize,
    threads: usize,
    precision: Precision,
    /// `x[0]`: the input; `x[l + 1]`: layer l's output (after ReLU when hidden).
    x: Vec<Vec<f32>>,
    /// Loss gradients with respect to each `x`.
    d: Vec<Vec<f32>>,
    /// Per hidden layer with LayerNorm: the normalised pre-activations ẑ.
    zhat: Vec<Vec<f32>>,
    /// Per hidden layer with LayerNorm: 1/σ of each sample.
    inv: Vec<Vec<f32>>,
    /// LayerNorm scratch (per-sample sums).
    ln_tmp: Vec<f32>,
}

impl Tape {
    /// Threads for the matrix products of passes on this tape (1: the
    /// calling thread only; more: the current rayon pool's).
    pub fn set_threads(&mut self, threads: usize) {
        self.threads = threads.max(1);
    }

    /// Number format of the matrix products of passes on this tape
    /// (checked by [`Precision::check`] where it is chosen).
    pub fn set_precision(&mut self, precision: Precision) {
        self.precision = precision;
    }

    /// Sizes the tape for `net` and `batch` samples (allocates only on change).
    pub fn prepare(&mut self, net: &Mlp, batch: usize) {
        if self.batch != batch || self.x.len() != net.sizes.len() {
            self.batch = batch;
            self.x = net.sizes.iter().map(|&s| vec![0.0; s * batch]).collect();
            self.d = net.sizes.iter().map(|&s| vec![0.0; s * batch]).collect();
        }
        let hidden = net.sizes.len().saturating_sub(2);
        if net.layer_norm && self.zhat.len() != hidden {
            self.zhat = vec![Vec::new(); hidden];
            self.inv = vec![Vec::new(); hidden];
        }
    }

    /// Writes a row-major `batch × cols` block into input features
    /// `first .. first + cols`.
    pub fn set_input(&mut self, first: usize, cols: usize, rows: &[f32]) {
        let b = self.batch;
        let x = &mut self.x[0];
        for (s, row) in rows.chunks_exact(cols).enumerate().take(b) {
            for (j, &v) in row.iter().enumerate() {
                x[(first + j) * b + s] = v;
            }
        }
    }

    /// Writes feature-major rows (`cols × batch`) into input features
    /// `first .. first + cols`.
    pub fn set_input_features(&mut self, first: usize, rows: &[f32]) {
        let b = self.batch;
        self.x[0][first * b..first * b + rows.len()].copy_from_slice(rows);
    }

    /// The network's output after [`Mlp::forward`], `[out × batch]`.
    pub fn output(&self) -> &[f32] {
        self.x.last().map_or(&[], |v| v.as_slice())
    }

    /// Like [`Tape::input_grad`], feature-major (`rows.len() × batch`).
    pub fn input_grad_features(&self, rows: Range<usize>) -> &[f32] {
        &self.d[0][rows.start * self.batch..rows.end * self.batch]
    }

    /// Loss gradient with respect to input features `rows` after
    /// [`Mlp::backward`] asked for them, as row-major `batch × rows.len()`.
    pub fn input_grad(&self, rows: Range<usize>, out: &mut Vec<f32>) {
        let b = self.batch;
        let n = rows.len();
        out.clear();
        out.resize(b * n, 0.0);
        let d = &self.d[0];
        for (j, r) in rows.enumerate() {
            for s in 0..b {
                out[s * n + j] = d[r * b + s];
            }
        }
    }
}

impl Mlp {
    /// A network with layer widths `sizes` (input first, output last) and
    /// zero parameters.
    pub fn zeros(sizes: &[usize]) -> Self {
        Self {
            sizes: sizes.to_vec(),
            layers: chain(sizes),
            layer_norm: false,
            params: Params::zeros(&chain(sizes)),
        }
    }

    /// The same network with (or without) a LayerNorm, without affine
    /// parameters, between each hidden layer's linear map and its ReLU
    /// (Ball et al. 2023, "Efficient Online RL with Offline Data"); it adds
    /// no parameters, so files and optimiser states are unchanged.
    pub fn with_layer_norm(mut self, on: bool) -> Self {
        self.layer_norm = on;
        self
    }

    /// True when the hidden layers are layer-normalised.
    pub fn layer_norm(&self) -> bool {
        self.layer_norm
    }

    /// Layer widths, input first.
    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }

    /// Number of parameters.
    pub fn len(&self) -> usize {
        self.layers.iter().map(|l| (l.inputs + 1) * l.outputs).sum()
    }

    /// True for a network without parameters.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Runs the network on the tape's input (filled with [`Tape::set_input`]).
    pub fn forward(&self, tape: &mut Tape) {
        self.forward_packed(tape, None);
    }

    /// [`Mlp::forward`]; at bf16, with this network's weights already
    /// packed in `packed` (one per layer, from [`Mlp::pack`]).
    pub(crate) fn forward_packed(&self, tape: &mut Tape, packed: Option<&[PackedWeight]>) {
        let b = tape.batch;
        let layers = self.sizes.len() - 1;
        for l in 0..layers {
            let i = self.sizes[l];
            let (inp, out) = tape.x.split_at_mut(l + 1);
            let (x, y) = (&inp[l], &mut out[0]);
            let x = View::row_major(x, i, b);
            match packed {
                Some(p) if tape.precision == Precision::Bf16 => {
                    crate::kernels::amx::matmul_weight(y, b, &p[l], x, tape.threads)
                }
                _ => product(
                    y,
                    b,
                    self.params.weight(l, &self.layers[l]),
                    x,
                    tape.threads,
                    tape.precision,
                ),
            }
            let hidden = l + 1 < layers;
            let relu = hidden && !self.layer_norm;
            for (row, &bias) in y.chunks_exact_mut(b).zip(&self.params.b[l]) {
                for v in row.iter_mut() {
                    let z = *v + bias;
                    *v = if relu { z.max(0.0) } else { z };
                }
            }
            if hidden && self.layer_norm {
                layer_norm_relu(y, b, &mut tape.zhat[l], &mut tape.inv[l], &mut tape.ln_tmp);
            }
        }
    }

    /// Back-propagates `dout` (∂loss/∂output, `[out × batch]`) through the
    /// last [`Mlp::forward`]. With `grads`, writes the parameter gradients
    /// there; with `input_rows`, keeps ∂loss/∂input for those input features
    /// (read them with [`Tape::input_grad`]).
    pub fn backward(
        &self,
        tape: &mut Tape,
        dout: &[f32],
        grads: Option<&mut Params>,
        input_rows: Option<Range<usize>>,
    ) {
        self.backward_packed(tape, dout, grads, input_rows, None);
    }

    /// This network's weights packed for bf16 products, all of them for
    /// W·X and with `transposed` for Wᵀ·δ too; valid until the parameters
    /// change.
    pub(crate) fn pack(&self, packed: &mut Vec<PackedWeight>, transposed: bool) {
        packed.resize_with(self.layers.len(), PackedWeight::default);
        for (l, p) in packed.iter_mut().enumerate() {
            p.pack(self.params.weight(l, &self.layers[l]), transposed);
        }
    }

    /// [`Mlp::backward`]; at bf16, with this network's weights already
    /// packed (with `transposed`) in `packed`.
    pub(crate) fn backward_packed(
        &self,
        tape: &mut Tape,
        dout: &[f32],
        mut grads: Option<&mut Params>,
        input_rows: Option<Range<usize>>,
        packed: Option<&[PackedWeight]>,
    ) {
        let packed = packed.filter(|_| tape.precision == Precision::Bf16);
        let b = tape.batch;
        let threads = tape.threads;
        let precision = tape.precision;
        let layers = self.sizes.len() - 1;
        if let Some(last) = tape.d.last_mut() {
            last.copy_from_slice(dout);
        }
        for l in (0..layers).rev() {
            let (i, o) = (self.sizes[l], self.sizes[l + 1]);
            let (d_in, d_out) = tape.d.split_at_mut(l + 1);
            let delta = &d_out[0];
            let x = &tape.x[l];
            // The parameter and the input gradients of a layer are
            // independent products of the same size: on two threads each
            // runs whole on one core, with no split and no join inside.
            let paired = threads > 1 && grads.is_some() && (l > 0 || input_rows.is_some());
            let inner = if paired { 1 } else { threads };
            let param_grads = |g: &mut Params| {
                let rs = g.stride(l);
                let (d, xt) = (
                    View::row_major(delta, o, b),
                    View::row_major(x, i, b).transposed(),
                );
                match precision {
                    Precision::F32 => matmul_split_rows(&mut g.w[l], rs, d, xt, inner),
                    Precision::Bf16 => product(&mut g.w[l], rs, d, xt, inner, precision),
                }
                for (gb, row) in g.b[l].iter_mut().zip(delta.chunks_exact(b)) {
                    *gb = row.iter().sum();
                }
            };
            let w = self.params.weight(l, &self.layers[l]).transposed();
            let (layer_norm, zhat, inv) = (self.layer_norm, &tape.zhat, &tape.inv);
            let ln_tmp = &mut tape.ln_tmp;
            let mut input_grads = || {
                if l > 0 {
                    let dx = &mut d_in[l];
                    let d = View::row_major(delta, o, b);
                    match packed {
                        Some(p) => crate::kernels::amx::matmul_weight_t(dx, b, &p[l], d, inner),
                        None => product(dx, b, w, d, inner, precision),
                    }
                    relu_mask(dx, x);
                    if layer_norm {
                        layer_norm_backward(dx, b, &zhat[l - 1], &inv[l - 1], ln_tmp);
                    }
                } else if let Some(rows) = input_rows.clone() {
                    // Only these rows of Wᵀ: its row r starts at element r.
                    let sub = View {
                        data: &w.data[rows.start..],
                        rows: rows.len(),
                        ..w
                    };
                    product(
                        &mut d_in[0][rows.start * b..rows.end * b],
                        b,
                        sub,
                        View::row_major(delta, o, b),
                        inner,
                        precision,
                    );
                }
            };
            match grads.as_deref_mut() {
                Some(g) if paired => {
                    rayon::join(|| param_grads(g), input_grads);
                }
                Some(g) => {
                    param_grads(g);
                    input_grads();
                }
                None => input_grads(),
            }
        }
    }

    /// Polyak averaging: self ← τ·online + (1 − τ)·self (see [`Params::soft_update`]).
    pub fn soft_update(&mut self, online: &Mlp, tau: f32, threads: usize) {
        self.params.soft_update(&online.params, tau, threads);
    }

    /// The layers, by name and shape.
    pub fn layers(&self) -> &[LayerSpec] {
        &self.layers
    }

    /// Parameters by PyTorch `nn.Sequential` names (`model.0`, `model.2`, …:
    /// Linear layers at even indices, ReLUs between).
    pub fn export(&self) -> NamedTensors {
        self.params.export(&self.layers, "")
    }

    /// Gradients (or any [`Params`] of this shape) by the names of [`Mlp::export`].
    pub fn export_grads(&self, grads: &Params) -> NamedTensors {
        grads.export(&self.layers, "")
    }

    /// A network of widths `sizes` from named tensors in [`Mlp::export`]'s
    /// layout; shapes and finiteness are checked.
    pub fn import(sizes: &[usize], t: &NamedTensors) -> Result<Self, RlError> {
        let layers = chain(sizes);
        Ok(Self {
            sizes: sizes.to_vec(),
            params: Params::import(&layers, t, "")?,
            layers,
            layer_norm: false,
        })
    }
}

/// Adam with PyTorch's update (`torch.optim.Adam`, no weight decay, no
/// amsgrad): m ← β₁m + (1 − β₁)g, v ← β₂v + (1 − β₂)g²,
/// θ ← θ − lr/(1 − β₁ᵗ) · m / (√v/√(1 − β₂ᵗ) + ε), one fused pass.
#[derive(Debug, Clone, PartialEq)]
pub struct Adam {
    layers: Vec<LayerSpec>,
    threads: usize,
    /// β₁, β₂.
    pub betas: [f32; 2],
    /// ε.
    pub eps: f32,
    /// Steps taken.
    pub step: u64,
    m: Params,
    v: Params,
}

/// Adam on a chunk, then target ← τ·θ + (1 − τ)·target. IEEE arithmetic
/// without contraction, so every instruction set gives the same bits; wider
/// vectors for the square roots and divisions.
#[multiversion::multiversion(targets("x86_64+avx512f", "x86_64+avx2"))]
fn adam_blend(
    c: AdamStep,
    p: &mut [f32],
    g: &[f32],
    m: &mut [f32],
    v: &mut [f32],
    t: &mut [f32],
    tau: f32,
) {
    let pgmv = p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut());
    for ((((p, &g), m), v), t) in pgmv.zip(t.iter_mut()) {
        c.adam(p, g, m, v);
        *t = *t * (1.0 - tau) + *p * tau;
    }
}

/// One Adam step's coefficients (bias corrections folded in).
#[derive(Clone, Copy)]
struct AdamStep {
    b1: f32,
    b2: f32,
    step_size: f32,
    inv_bc2_sqrt: f32,
    eps: f32,
}

impl AdamStep {
    #[inline(always)]
    fn adam(&self, p: &mut f32, g: f32, m: &mut f32, v: &mut f32) {
        *m = self.b1 * *m + (1.0 - self.b1) * g;
        *v = self.b2 * *v + (1.0 - self.b2) * g * g;
        *p -= self.step_size * *m / (v.sqrt() * self.inv_bc2_sqrt + self.eps);
    }
}

impl Adam {
    /// Fresh moments for parameters shaped like `layers`.
    pub fn new(layers: &[LayerSpec], betas: [f32; 2], eps: f32) -> Self {
        Self {
            layers: layers.to_vec(),
            threads: 1,
            betas,
            eps,
            step: 0,
            m: Params::zeros(layers),
            v: Params::zeros(layers),
        }
    }

    /// One step of `params` along `grads` with learning rate `lr`.
    pub fn apply(&mut self, params: &mut Params, grads: &Params, lr: f64) {
        self.step_and_blend(params, grads, lr, None);
    }

    /// [`Adam::apply`], then Polyak averaging of `target` towards the new
    /// parameters (target ← τ·θ + (1 − τ)·target, as
    /// [`Params::soft_update`]) in the same pass: the same numbers as the two
    /// calls, one read of θ fewer over memory (the pass is memory-bound).
    pub fn apply_and_blend(
        &mut self,
        params: &mut Params,
        grads: &Params,
        lr: f64,
        target: &mut Params,
        tau: f32,
    ) {
        self.step_and_blend(params, grads, lr, Some((target, tau)));
    }

    /// Counts a step and returns its coefficients.
    fn coefficients(&mut self, lr: f64) -> AdamStep {
        self.step += 1;
        let [b1, b2] = self.betas;
        let t = self.step.min(i32::MAX as u64) as i32;
        let bc1 = 1.0 - f64::from(b1).powi(t);
        let bc2_sqrt = (1.0 - f64::from(b2).powi(t)).sqrt();
        AdamStep {
            b1,
            b2,
            step_size: (lr / bc1) as f32,
            inv_bc2_sqrt: (1.0 / bc2_sqrt) as f32,
            eps: self.eps,
        }
    }

    /// [`Adam::apply_and_blend`] (the same numbers) that also writes the
    /// new weights, packed for bf16 products, into `packed` (with the
    /// transposed layout) and the new target weights into `packed_target`:
    /// the pass reads and writes every weight anyway, so packing here costs
    /// only the bf16 writes.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn apply_blend_and_pack(
        &mut self,
        params: &mut Params,
        grads: &Params,
        lr: f64,
        target: &mut Params,
        tau: f32,
        packed: &mut Vec<PackedWeight>,
        packed_target: &mut Vec<PackedWeight>,
    ) {
        let c = self.coefficients(lr);
        let layers = &self.layers;
        packed.resize_with(layers.len(), PackedWeight::default);
        packed_target.resize_with(layers.len(), PackedWeight::default);
        let threads = self.threads;
        for (l, spec) in layers.iter().enumerate() {
            let (i, o, s) = (spec.inputs, spec.outputs, params.strides[l]);
            let pk = &mut packed[l];
            let pt = &mut packed_target[l];
            pk.prepare(o, i, true);
            pt.prepare(o, i, false);
            let (kp, pl) = (pk.row_len(), pk.pair_row_len());
            // Tasks of an even number of rows: rows 2q and 2q + 1 share a
            // row of the transposed layout.
            let rows = ((CHUNK / s.max(1)).max(2)) & !1;
            // Adam and the blend as `step_and_blend` does them (same
            // numbers), then the packing, while the chunk is in cache.
            #[allow(clippy::too_many_arguments)]
            let task = |p: &mut [f32],
                        g: &[f32],
                        m: &mut [f32],
                        v: &mut [f32],
                        t: &mut [f32],
                        pr: &mut [u16],
                        pp: &mut [u16],
                        tr: &mut [u16]| {
                adam_blend(c, p, g, m, v, t, tau);
                crate::kernels::amx::pack_rows(p, s, i, kp, pr);
                crate::kernels::amx::pack_rows(t, s, i, kp, tr);
                crate::kernels::amx::pack_row_pairs(p, s, i, pl, pp);
            };
            let (pr, pp) = pk.parts_mut();
            let tr = pt.rows_mut();
            let (m, v) = (&mut self.m.w[l][..o * s], &mut self.v.w[l][..o * s]);
            let p = &mut params.w[l][..o * s];
            let (g, t) = (&grads.w[l][..o * s], &mut target.w[l][..o * s]);
            if threads > 1 && o * s > CHUNK {
                let n = rows * s;
                p.par_chunks_mut(n)
                    .zip(g.par_chunks(n))
                    .zip(m.par_chunks_mut(n))
                    .zip(v.par_chunks_mut(n))
                    .zip(t.par_chunks_mut(n))
                    .zip(pr.par_chunks_mut(rows * kp))
                    .zip(pp.par_chunks_mut(rows / 2 * pl))
                    .zip(tr.par_chunks_mut(rows * kp))
                    .for_each(|(((((((p, g), m), v), t), pr), pp), tr)| {
                        task(p, g, m, v, t, pr, pp, tr)
                    });
            } else {
                task(p, g, m, v, t, pr, pp, tr);
            }
            // Biases: the plain pass.
            let (p, g, t) = (&mut params.b[l], &grads.b[l], &mut target.b[l]);
            let (m, v) = (&mut self.m.b[l], &mut self.v.b[l]);
            for ((((p, &g), m), v), t) in p
                .iter_mut()
                .zip(g)
                .zip(m.iter_mut())
                .zip(v.iter_mut())
                .zip(t.iter_mut())
            {
                c.adam(p, g, m, v);
                *t = *t * (1.0 - tau) + *p * tau;
            }
        }
    }

    fn step_and_blend(
        &mut self,
        params: &mut Params,
        grads: &Params,
        lr: f64,
        target: Option<(&mut Params, f32)>,
    ) {
        let c = self.coefficients(lr);
        let adam = move |p: &mut f32, g: f32, m: &mut f32, v: &mut f32| c.adam(p, g, m, v);
        let update = |p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]| {
            for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
                adam(p, g, m, v);
            }
        };
        let update_blend =
            |p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], t: &mut [f32], tau: f32| {
                adam_blend(c, p, g, m, v, t, tau)
            };
        let par = |len: usize| self.threads > 1 && len > CHUNK;
        let params = params.slices_mut();
        let moments = self.m.slices_mut().zip(self.v.slices_mut());
        match target {
            None => {
                for ((p, g), (m, v)) in params.zip(grads.slices()).zip(moments) {
                    if par(p.len()) {
                        p.par_chunks_mut(CHUNK)
                            .zip(g.par_chunks(CHUNK))
                            .zip(m.par_chunks_mut(CHUNK))
                            .zip(v.par_chunks_mut(CHUNK))
                            .for_each(|(((p, g), m), v)| update(p, g, m, v));
                    } else {
                        update(p, g, m, v);
                    }
                }
            }
            Some((target, tau)) => {
                let pg = params.zip(grads.slices());
                for (((p, g), (m, v)), t) in pg.zip(moments).zip(target.slices_mut()) {
                    if par(p.len()) {
                        p.par_chunks_mut(CHUNK)
                            .zip(g.par_chunks(CHUNK))
                            .zip(m.par_chunks_mut(CHUNK))
                            .zip(v.par_chunks_mut(CHUNK))
                            .zip(t.par_chunks_mut(CHUNK))
                            .for_each(|((((p, g), m), v), t)| update_blend(p, g, m, v, t, tau));
                    } else {
                        update_blend(p, g, m, v, t, tau);
                    }
                }
            }
        }
    }

    /// Threads for the update (1: the calling thread; more: the current
    /// rayon pool's). Elementwise, so the numbers do not depend on it.
    pub fn set_threads(&mut self, threads: usize) {
        self.threads = threads.max(1);
    }

    /// The moments by name (`exp_avg.model.0.weight`, `exp_avg_sq.…`) and the step.
    pub fn export(&self) -> (NamedTensors, u64) {
        let mut t = self.m.export(&self.layers, "exp_avg.");
        t.extend(self.v.export(&self.layers, "exp_avg_sq."));
        (t, self.step)
    }

    /// Restores moments saved by [`Adam::export`].
    pub fn import(
        layers: &[LayerSpec],
        betas: [f32; 2],
        eps: f32,
        t: &NamedTensors,
        step: u64,
    ) -> Result<Self, RlError> {
        Ok(Self {
            layers: layers.to_vec(),
            threads: 1,
            betas,
            eps,
            step,
            m: Params::import(layers, t, "exp_avg.")?,
            v: Params::import(layers, t, "exp_avg_sq.")?,
        })
    }
}

/// Gradient buffers shaped like a chain network of widths `sizes`.
pub fn grads_for(sizes: &[usize]) -> Params {
    Params::zeros(&chain(sizes))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::amx::tests::data;

    /// Adam's fused packing writes what packing the updated networks
    /// afresh gives, and the same parameters as the plain Adam pass.
    #[test]
    fn adam_pass_packs_what_packing_gives() {
        let sizes = [39, 512, 33, 1];
        let net = |seed: usize| {
            let mut m = Mlp::zeros(&sizes);
            let strides: Vec<usize> = (0..3).map(|l| m.params.stride(l)).collect();
            for (l, w) in m.params.w.iter_mut().enumerate() {
                let s = strides[l];
                let i = sizes[l];
                for (k, x) in w.iter_mut().enumerate() {
                    if k % s < i {
                        *x = data(1, seed * 1000 + k)[0];
                    }
                }
            }
            m
        };
        let (mut a, mut ta, g) = (net(1), net(2), net(3));
        let (mut b, mut tb) = (a.clone(), ta.clone());
        for threads in [1, 2] {
            let mut opt_a = Adam::new(a.layers(), [0.9, 0.999], 1e-8);
            let mut opt_b = opt_a.clone();
            opt_a.set_threads(threads);
            opt_b.set_threads(threads);
            let (mut pa, mut pt) = (Vec::new(), Vec::new());
            for _ in 0..3 {
                opt_a.apply_blend_and_pack(
                    &mut a.params,
                    &g.params,
                    1e-2,
                    &mut ta.params,
                    0.1,
                    &mut pa,
                    &mut pt,
                );
                opt_b.apply_and_blend(&mut b.params, &g.params, 1e-2, &mut tb.params, 0.1);
            }
            assert_eq!(a.params, b.params, "parameters");
            assert_eq!(ta.params, tb.params, "targets");
            let (mut want, mut want_t) = (Vec::new(), Vec::new());
            b.pack(&mut want, true);
            tb.pack(&mut want_t, false);
            for l in 0..3 {
                assert_eq!(pa[l].rows, want[l].rows, "layer {l} rows");
                assert_eq!(pa[l].pairs, want[l].pairs, "layer {l} pairs");
                assert_eq!(pt[l].rows, want_t[l].rows, "layer {l} target rows");
            }
        }
    }
}
