//! A ReLU multilayer perceptron written out over the `gemm` crate: forward,
//! backward, PyTorch's Adam and Polyak averaging, fused and allocation-free.
//! The learner's critic runs on it.
//!
//! Why by hand and not as burn modules: at the paper's sizes (batch 64,
//! 39 → 1024 → 512 → 300 → 1) burn-flex spent about 60 % of a DDPG update
//! outside its matrix products — elementwise passes, allocation, the
//! autodiff graph (profile in the README) — and the critic carries 98 % of the
//! update's arithmetic. The matrix products here are the same `gemm` kernels
//! burn calls; what is written by hand is only the glue around them.
//!
//! Activations are feature-major (`[features × batch]`, row-major), weights
//! are PyTorch's `[out × in]`, so a layer is `Z = W·X + b`.

use std::ops::Range;

use crate::nets::NamedTensors;
use crate::PolicyError;

/// A matrix operand: `rows × cols`, element (r, c) at `data[r·rs + c·cs]`.
#[derive(Clone, Copy)]
struct View<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
}

impl<'a> View<'a> {
    fn row_major(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self {
            data,
            rows,
            cols,
            rs: cols,
            cs: 1,
        }
    }

    fn transposed(self) -> Self {
        Self {
            rows: self.cols,
            cols: self.rows,
            rs: self.cs,
            cs: self.rs,
            ..self
        }
    }

    fn in_bounds(&self) -> bool {
        self.rows == 0
            || self.cols == 0
            || (self.rows - 1) * self.rs + (self.cols - 1) * self.cs < self.data.len()
    }
}

/// `dst[m × n] (row-major) = a·b`, or `+= a·b` with `accumulate`, on
/// `threads` threads of the current rayon pool. gemm splits the output, not
/// the sums, so the result is the same for any thread count.
#[allow(unsafe_code)]
fn matmul(dst: &mut [f32], a: View<'_>, b: View<'_>, accumulate: bool, threads: usize) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    // Sizes come from the network's own shapes; a mismatch is a bug here.
    assert!(
        b.rows == k && dst.len() == m * n && a.in_bounds() && b.in_bounds(),
        "matmul shapes"
    );
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            dst.fill(0.0);
        }
        return;
    }
    // SAFETY: the assertion above keeps every element gemm reads inside `a`
    // and `b` and every element it writes inside `dst` (row-major m × n);
    // `dst` is borrowed mutably, so it aliases neither operand.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            a.data.as_ptr(),
            a.cs as isize,
            a.rs as isize,
            b.data.as_ptr(),
            b.cs as isize,
            b.rs as isize,
            if accumulate { 1.0 } else { 0.0 },
            1.0,
            false,
            false,
            false,
            if threads > 1 {
                gemm::Parallelism::Rayon(threads)
            } else {
                gemm::Parallelism::None
            },
        );
    }
}

/// Weights and biases of every layer (also the shape of gradients and of
/// Adam's moments).
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    /// `w[l]`: layer l's weight, `[out × in]` row-major.
    pub w: Vec<Vec<f32>>,
    /// `b[l]`: layer l's bias, `[out]`.
    pub b: Vec<Vec<f32>>,
}

impl Params {
    fn zeros(sizes: &[usize]) -> Self {
        Self {
            w: sizes.windows(2).map(|s| vec![0.0; s[0] * s[1]]).collect(),
            b: sizes[1..].iter().map(|&o| vec![0.0; o]).collect(),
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
    /// The parameters.
    pub params: Params,
}

/// Activations of one forward pass and the scratch of the backward pass.
#[derive(Debug, Clone, Default)]
pub struct Tape {
    batch: usize,
    threads: usize,
    /// `x[0]`: the input; `x[l + 1]`: layer l's output (after ReLU when hidden).
    x: Vec<Vec<f32>>,
    /// Loss gradients with respect to each `x`.
    d: Vec<Vec<f32>>,
}

impl Tape {
    /// Threads for the matrix products of passes on this tape (1: the
    /// calling thread only; more: the current rayon pool's).
    pub fn set_threads(&mut self, threads: usize) {
        self.threads = threads.max(1);
    }

    /// Sizes the tape for `net` and `batch` samples (allocates only on change).
    pub fn prepare(&mut self, net: &Mlp, batch: usize) {
        if self.batch != batch || self.x.len() != net.sizes.len() {
            self.batch = batch;
            self.x = net.sizes.iter().map(|&s| vec![0.0; s * batch]).collect();
            self.d = net.sizes.iter().map(|&s| vec![0.0; s * batch]).collect();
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

    /// The network's output after [`Mlp::forward`], `[out × batch]`.
    pub fn output(&self) -> &[f32] {
        self.x.last().map_or(&[], |v| v.as_slice())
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
            params: Params::zeros(sizes),
        }
    }

    /// Layer widths, input first.
    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }

    /// Number of parameters.
    pub fn len(&self) -> usize {
        self.params.slices().map(Vec::len).sum()
    }

    /// True for a network without parameters.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Runs the network on the tape's input (filled with [`Tape::set_input`]).
    pub fn forward(&self, tape: &mut Tape) {
        let b = tape.batch;
        let layers = self.sizes.len() - 1;
        for l in 0..layers {
            let (i, o) = (self.sizes[l], self.sizes[l + 1]);
            let (inp, out) = tape.x.split_at_mut(l + 1);
            let (x, y) = (&inp[l], &mut out[0]);
            matmul(
                y,
                View::row_major(&self.params.w[l], o, i),
                View::row_major(x, i, b),
                false,
                tape.threads,
            );
            let hidden = l + 1 < layers;
            for (row, &bias) in y.chunks_exact_mut(b).zip(&self.params.b[l]) {
                for v in row.iter_mut() {
                    let z = *v + bias;
                    *v = if hidden { z.max(0.0) } else { z };
                }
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
        mut grads: Option<&mut Params>,
        input_rows: Option<Range<usize>>,
    ) {
        let b = tape.batch;
        let threads = tape.threads;
        let layers = self.sizes.len() - 1;
        if let Some(last) = tape.d.last_mut() {
            last.copy_from_slice(dout);
        }
        for l in (0..layers).rev() {
            let (i, o) = (self.sizes[l], self.sizes[l + 1]);
            let (d_in, d_out) = tape.d.split_at_mut(l + 1);
            let delta = &d_out[0];
            if let Some(g) = grads.as_deref_mut() {
                matmul(
                    &mut g.w[l],
                    View::row_major(delta, o, b),
                    View::row_major(&tape.x[l], i, b).transposed(),
                    false,
                    threads,
                );
                for (gb, row) in g.b[l].iter_mut().zip(delta.chunks_exact(b)) {
                    *gb = row.iter().sum();
                }
            }
            let w = View::row_major(&self.params.w[l], o, i).transposed();
            if l > 0 {
                let dx = &mut d_in[l];
                matmul(dx, w, View::row_major(delta, o, b), false, threads);
                // ReLU: x[l] > 0 exactly where the pre-activation was positive.
                for (g, &x) in dx.iter_mut().zip(&tape.x[l]) {
                    if x <= 0.0 {
                        *g = 0.0;
                    }
                }
            } else if let Some(rows) = input_rows.clone() {
                // Only these rows of Wᵀ: its row r starts at element r.
                let sub = View {
                    data: &w.data[rows.start..],
                    rows: rows.len(),
                    ..w
                };
                matmul(
                    &mut d_in[0][rows.start * b..rows.end * b],
                    sub,
                    View::row_major(delta, o, b),
                    false,
                    threads,
                );
            }
        }
    }

    /// Polyak averaging: self ← τ·online + (1 − τ)·self.
    pub fn soft_update(&mut self, online: &Mlp, tau: f32) {
        for (t, o) in self.params.slices_mut().zip(online.params.slices()) {
            for (t, &o) in t.iter_mut().zip(o) {
                *t = *t * (1.0 - tau) + o * tau;
            }
        }
    }

    /// Parameters by PyTorch `nn.Sequential` names (`model.0`, `model.2`, …:
    /// Linear layers at even indices, ReLUs between).
    pub fn export(&self) -> NamedTensors {
        export_params(&self.sizes, &self.params, "")
    }

    /// Gradients (or any [`Params`] of this shape) by the names of [`Mlp::export`].
    pub fn export_grads(&self, grads: &Params) -> NamedTensors {
        export_params(&self.sizes, grads, "")
    }

    /// A network of widths `sizes` from named tensors in [`Mlp::export`]'s
    /// layout; shapes and finiteness are checked.
    pub fn import(sizes: &[usize], t: &NamedTensors) -> Result<Self, PolicyError> {
        Ok(Self {
            sizes: sizes.to_vec(),
            params: import_params(sizes, t, "")?,
        })
    }
}

fn export_params(sizes: &[usize], p: &Params, prefix: &str) -> NamedTensors {
    let mut out = NamedTensors::new();
    for (l, s) in sizes.windows(2).enumerate() {
        let (i, o) = (s[0], s[1]);
        out.insert(
            format!("{prefix}model.{}.weight", 2 * l),
            (vec![o, i], p.w[l].clone()),
        );
        out.insert(
            format!("{prefix}model.{}.bias", 2 * l),
            (vec![o], p.b[l].clone()),
        );
    }
    out
}

fn import_params(sizes: &[usize], t: &NamedTensors, prefix: &str) -> Result<Params, PolicyError> {
    let get = |name: String, shape: Vec<usize>| -> Result<Vec<f32>, PolicyError> {
        let (s, d) = t.get(&name).ok_or_else(|| PolicyError::Tensor {
            name: name.clone(),
            why: "missing".into(),
        })?;
        if *s != shape {
            return Err(PolicyError::Tensor {
                name,
                why: format!("shape {s:?}, expected {shape:?}"),
            });
        }
        if d.iter().any(|v| !v.is_finite()) {
            return Err(PolicyError::Tensor {
                name,
                why: "non-finite values".into(),
            });
        }
        Ok(d.clone())
    };
    let mut p = Params::zeros(sizes);
    for (l, s) in sizes.windows(2).enumerate() {
        let (i, o) = (s[0], s[1]);
        p.w[l] = get(format!("{prefix}model.{}.weight", 2 * l), vec![o, i])?;
        p.b[l] = get(format!("{prefix}model.{}.bias", 2 * l), vec![o])?;
    }
    Ok(p)
}

/// Adam with PyTorch's update (`torch.optim.Adam`, no weight decay, no
/// amsgrad): m ← β₁m + (1 − β₁)g, v ← β₂v + (1 − β₂)g²,
/// θ ← θ − lr/(1 − β₁ᵗ) · m / (√v/√(1 − β₂ᵗ) + ε), one fused pass.
#[derive(Debug, Clone, PartialEq)]
pub struct Adam {
    /// β₁, β₂.
    pub betas: [f32; 2],
    /// ε.
    pub eps: f32,
    /// Steps taken.
    pub step: u64,
    m: Params,
    v: Params,
}

impl Adam {
    /// Fresh moments for a network of widths `sizes`.
    pub fn new(sizes: &[usize], betas: [f32; 2], eps: f32) -> Self {
        Self {
            betas,
            eps,
            step: 0,
            m: Params::zeros(sizes),
            v: Params::zeros(sizes),
        }
    }

    /// One step of `net` along `grads` with learning rate `lr`.
    pub fn apply(&mut self, net: &mut Mlp, grads: &Params, lr: f64) {
        self.step += 1;
        let [b1, b2] = self.betas;
        let t = self.step.min(i32::MAX as u64) as i32;
        let bc1 = 1.0 - f64::from(b1).powi(t);
        let bc2_sqrt = (1.0 - f64::from(b2).powi(t)).sqrt();
        let step_size = (lr / bc1) as f32;
        let inv_bc2_sqrt = (1.0 / bc2_sqrt) as f32;
        let eps = self.eps;
        let params = net.params.slices_mut();
        let moments = self.m.slices_mut().zip(self.v.slices_mut());
        for ((p, g), (m, v)) in params.zip(grads.slices()).zip(moments) {
            for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
                *m = b1 * *m + (1.0 - b1) * g;
                *v = b2 * *v + (1.0 - b2) * g * g;
                *p -= step_size * *m / (v.sqrt() * inv_bc2_sqrt + eps);
            }
        }
    }

    /// The moments by name (`exp_avg.model.0.weight`, `exp_avg_sq.…`) and the step.
    pub fn export(&self, sizes: &[usize]) -> (NamedTensors, u64) {
        let mut t = export_params(sizes, &self.m, "exp_avg.");
        t.extend(export_params(sizes, &self.v, "exp_avg_sq."));
        (t, self.step)
    }

    /// Restores moments saved by [`Adam::export`].
    pub fn import(
        sizes: &[usize],
        betas: [f32; 2],
        eps: f32,
        t: &NamedTensors,
        step: u64,
    ) -> Result<Self, PolicyError> {
        Ok(Self {
            betas,
            eps,
            step,
            m: import_params(sizes, t, "exp_avg.")?,
            v: import_params(sizes, t, "exp_avg_sq.")?,
        })
    }
}

/// Gradient buffers shaped like a network of widths `sizes`.
pub fn grads_for(sizes: &[usize]) -> Params {
    Params::zeros(sizes)
}
