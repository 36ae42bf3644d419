//! A feed-forward Gaussian policy evaluated in Rust, so that an RL sampler
//! can run whole rollouts of the vector environment without returning to
//! Python each step (`FixationVecEnv.rollout`).
//!
//! It reproduces RLlib's default MLP modules (linear layers with an
//! activation, torch's `[out, in]` weight layout) and their action
//! distributions. The layers are a few matrix products (`matrixmultiply`);
//! the distributions are written here because they must match RLlib's
//! formulas exactly, which no crate provides.

use matrixmultiply::sgemm;
use numpy::{IntoPyArray, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution as _, StandardNormal};
use wide::f32x8;

/// ln √(2π).
const LN_SQRT_2PI: f32 = 0.918_938_5;
/// RLlib's bounds on a squashed Gaussian's log standard deviation
/// (`MIN_LOG_NN_OUTPUT`, `MAX_LOG_NN_OUTPUT`).
const SQUASHED_LOG_STD: (f32, f32) = (-5.0, 2.0);

#[derive(Debug, Clone, Copy, PartialEq)]
enum Activation {
    Linear,
    Tanh,
    Relu,
    Silu,
    Elu,
}

impl Activation {
    fn parse(s: &str) -> PyResult<Self> {
        Ok(match s {
            "linear" => Self::Linear,
            "tanh" => Self::Tanh,
            "relu" => Self::Relu,
            "silu" | "swish" => Self::Silu,
            "elu" => Self::Elu,
            other => {
                return Err(PyValueError::new_err(format!(
                    "activation must be linear, tanh, relu, silu or elu, got {other:?}"
                )))
            }
        })
    }

    /// In place, eight lanes at a time: libm's scalar `tanh` would cost
    /// more than the matrix products.
    fn apply(self, x: &mut [f32]) {
        let lanes = |x: &mut [f32], f: fn(f32x8) -> f32x8| {
            let mut chunks = x.chunks_exact_mut(8);
            for c in &mut chunks {
                let v = f(f32x8::from_array([
                    c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7],
                ]));
                c.copy_from_slice(&v.to_array());
            }
            let rest = chunks.into_remainder();
            if !rest.is_empty() {
                let mut buf = [0.0f32; 8];
                buf[..rest.len()].copy_from_slice(rest);
                let v = f(f32x8::from_array(buf)).to_array();
                rest.copy_from_slice(&v[..rest.len()]);
            }
        };
        match self {
            Self::Linear => {}
            Self::Tanh => lanes(x, f32x8::tanh),
            Self::Relu => x.iter_mut().for_each(|v| *v = v.max(0.0)),
            Self::Silu => lanes(x, |v| v / (f32x8::ONE + (-v).exp())),
            Self::Elu => lanes(x, |v| v.simd_lt(f32x8::ZERO).select(v.exp_m1(), v)),
        }
    }
}

#[derive(Debug, Clone)]
struct Layer {
    /// Weights, row-major [out, in] (torch's `Linear.weight`).
    w: Vec<f32>,
    b: Vec<f32>,
    inp: usize,
    out: usize,
    act: Activation,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Dist {
    /// RLlib's `TorchDiagGaussian`: inputs [mean, log_std].
    Diag,
    /// RLlib's `TorchSquashedGaussian` on [−1, 1]: tanh of a Gaussian whose
    /// log_std is clamped to [`SQUASHED_LOG_STD`].
    Squashed,
}

/// How a sampled action becomes the environment's (RLlib's
/// `normalize_actions` / `clip_actions`).
#[derive(Debug, Clone, Copy, PartialEq)]
enum ActionMap {
    /// From [−1, 1] to [low, high], then clipped to it.
    Normalize,
    /// Clipped to [low, high].
    Clip,
    /// As sampled.
    Raw,
}

/// A Gaussian MLP policy: `forward` gives the distribution inputs
/// [mean, log_std], `sample` draws actions and their log-probabilities.
/// The random stream is ChaCha8 from `seed`, so a seed gives the same
/// actions run after run.
#[pyclass(module = "ocular._native")]
pub struct NativePolicy {
    layers: Vec<Layer>,
    dist: Dist,
    map: ActionMap,
    low: Vec<f32>,
    high: Vec<f32>,
    /// The head's bound c on log_std, clamped to [−c, c] (RLlib's
    /// `log_std_clip_param`), if it has one.
    log_std_clip: Option<f32>,
    rng: ChaCha8Rng,
    buf: [Vec<f32>; 2],
}

type LayerArgs<'py> = (
    PyReadonlyArray2<'py, f32>,
    PyReadonlyArray1<'py, f32>,
    String,
);

fn layers_from(args: Vec<LayerArgs<'_>>) -> PyResult<Vec<Layer>> {
    let mut layers = Vec::with_capacity(args.len());
    for (k, (w, b, act)) in args.into_iter().enumerate() {
        let w = w.as_array();
        let (out, inp) = (w.shape()[0], w.shape()[1]);
        let b: Vec<f32> = b.as_array().iter().copied().collect();
        if b.len() != out {
            return Err(PyValueError::new_err(format!(
                "layer {k}: bias has {} entries, weights {out} rows",
                b.len()
            )));
        }
        if let Some(prev) = layers.last().map(|l: &Layer| l.out) {
            if prev != inp {
                return Err(PyValueError::new_err(format!(
                    "layer {k} takes {inp} inputs, the layer before gives {prev}"
                )));
            }
        }
        let w: Vec<f32> = w.iter().copied().collect();
        if w.iter().chain(&b).any(|v| !v.is_finite()) {
            return Err(PyValueError::new_err(format!(
                "layer {k} has a NaN or infinite parameter"
            )));
        }
        layers.push(Layer {
            w,
            b,
            inp,
            out,
            act: Activation::parse(&act)?,
        });
    }
    if layers.is_empty() {
        return Err(PyValueError::new_err("the policy needs at least one layer"));
    }
    Ok(layers)
}

impl NativePolicy {
    /// Observation size.
    pub fn obs_dim(&self) -> usize {
        self.layers[0].inp
    }

    /// Action size (half the last layer's outputs).
    pub fn act_dim(&self) -> usize {
        self.low.len()
    }

    /// The distribution inputs of a batch of observations, row-major
    /// [batch, 2·act_dim]; `obs` is row-major [batch, obs_dim].
    pub fn forward_batch(&mut self, obs: &[f32], batch: usize) -> &[f32] {
        let [a, b] = &mut self.buf;
        a.clear();
        a.extend_from_slice(obs);
        let (mut src, mut dst) = (a, b);
        for l in &self.layers {
            dst.clear();
            for _ in 0..batch {
                dst.extend_from_slice(&l.b);
            }
            // dst[batch, out] += src[batch, in] · wᵀ; w is [out, in].
            // SAFETY: the slices hold batch·in, in·out and batch·out values,
            // and the strides below stay within them.
            unsafe {
                sgemm(
                    batch,
                    l.inp,
                    l.out,
                    1.0,
                    src.as_ptr(),
                    l.inp as isize,
                    1,
                    l.w.as_ptr(),
                    1,
                    l.inp as isize,
                    1.0,
                    dst.as_mut_ptr(),
                    l.out as isize,
                    1,
                );
            }
            l.act.apply(dst);
            std::mem::swap(&mut src, &mut dst);
        }
        if let Some(c) = self.log_std_clip {
            let n = self.low.len();
            for row in src.chunks_exact_mut(2 * n) {
                row[n..].iter_mut().for_each(|v| *v = v.clamp(-c, c));
            }
        }
        src
    }

    /// Draws one action per row of `dist_inputs` (row-major [batch, 2·A]):
    /// writes the module's action (`actions`, [batch, A]), the environment's
    /// (`env_actions`) and the log-probability (`logp`, [batch]).
    fn sample_into(
        &mut self,
        dist_inputs: &[f32],
        actions: &mut [f32],
        env_actions: &mut [f32],
        logp: &mut [f32],
    ) {
        let n = self.low.len();
        for (r, d) in dist_inputs.chunks_exact(2 * n).enumerate() {
            let (mean, log_std) = d.split_at(n);
            let mut lp = 0.0f32;
            for j in 0..n {
                let ls = match self.dist {
                    Dist::Diag => log_std[j],
                    Dist::Squashed => log_std[j].clamp(SQUASHED_LOG_STD.0, SQUASHED_LOG_STD.1),
                };
                let eps: f32 = StandardNormal.sample(&mut self.rng);
                let std = ls.exp();
                let u = mean[j] + std * eps;
                // torch's Normal.log_prob of the rounded draw, as the learner
                // will evaluate the stored action.
                let z = u - mean[j];
                lp += -(z * z) / (2.0 * std * std) - std.ln() - LN_SQRT_2PI;
                let a = match self.dist {
                    Dist::Diag => u,
                    Dist::Squashed => {
                        // log(1 − tanh²u) = 2(ln 2 − u − softplus(−2u)).
                        let softplus = (-2.0 * u).max(0.0) + (-(2.0 * u).abs()).exp().ln_1p();
                        lp -= 2.0 * (std::f32::consts::LN_2 - u - softplus);
                        u.tanh().clamp(-1.0, 1.0)
                    }
                };
                actions[r * n + j] = a;
                let (lo, hi) = (self.low[j], self.high[j]);
                env_actions[r * n + j] = match self.map {
                    ActionMap::Normalize => (lo + (a + 1.0) * (hi - lo) / 2.0).clamp(lo, hi),
                    ActionMap::Clip => a.clamp(lo, hi),
                    ActionMap::Raw => a,
                };
            }
            logp[r] = lp;
        }
    }

    /// Samples a batch: (actions, env actions, logp, dist inputs), row-major.
    pub fn sample_batch(
        &mut self,
        obs: &[f32],
        batch: usize,
    ) -> (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>) {
        let n = self.act_dim();
        let (mut a, mut e) = (vec![0.0; batch * n], vec![0.0; batch * n]);
        let (mut lp, mut d) = (vec![0.0; batch], vec![0.0; batch * 2 * n]);
        self.step_rows(obs, batch, &mut a, &mut e, &mut lp, &mut d);
        (a, e, lp, d)
    }
}

#[pymethods]
impl NativePolicy {
    /// `layers`: a list of (weight [out, in], bias [out], activation) with
    /// activation one of linear, tanh, relu, silu, elu; the last layer gives
    /// [mean, log_std]. `distribution`: "diag_gaussian" or
    /// "squashed_gaussian" (on [−1, 1]). `action_map`: "normalize" (from
    /// [−1, 1] to [low, high], then clipped), "clip" or "raw".
    /// `log_std_clip` c clamps the log_std outputs to [−c, c], as RLlib's
    /// policy heads do.
    #[new]
    #[pyo3(signature = (layers, distribution, action_low, action_high, action_map="normalize", seed=0, log_std_clip=None))]
    fn new(
        layers: Vec<LayerArgs<'_>>,
        distribution: &str,
        action_low: Vec<f32>,
        action_high: Vec<f32>,
        action_map: &str,
        seed: u64,
        log_std_clip: Option<f32>,
    ) -> PyResult<Self> {
        if log_std_clip.is_some_and(|c| !(c >= 0.0 && c.is_finite())) {
            return Err(PyValueError::new_err("log_std_clip must be finite and ≥ 0"));
        }
        let layers = layers_from(layers)?;
        let dist = match distribution {
            "diag_gaussian" => Dist::Diag,
            "squashed_gaussian" => Dist::Squashed,
            other => {
                return Err(PyValueError::new_err(format!(
                    "distribution must be 'diag_gaussian' or 'squashed_gaussian', got {other:?}"
                )))
            }
        };
        let map = match action_map {
            "normalize" => ActionMap::Normalize,
            "clip" => ActionMap::Clip,
            "raw" => ActionMap::Raw,
            other => {
                return Err(PyValueError::new_err(format!(
                    "action_map must be 'normalize', 'clip' or 'raw', got {other:?}"
                )))
            }
        };
        let n = action_low.len();
        let last = layers.last().map_or(0, |l| l.out);
        if action_high.len() != n || last != 2 * n {
            return Err(PyValueError::new_err(format!(
                "the last layer gives {last} outputs; {} low and {} high bounds need twice as many",
                n,
                action_high.len()
            )));
        }
        if action_low
            .iter()
            .zip(&action_high)
            .any(|(l, h)| !(l.is_finite() && h.is_finite() && l <= h))
        {
            return Err(PyValueError::new_err(
                "action bounds must be finite with low ≤ high",
            ));
        }
        Ok(Self {
            layers,
            dist,
            map,
            low: action_low,
            high: action_high,
            log_std_clip,
            rng: ChaCha8Rng::seed_from_u64(seed),
            buf: [Vec::new(), Vec::new()],
        })
    }

    /// Replaces the weights; the shapes and activations must be the same.
    fn set_weights(&mut self, layers: Vec<LayerArgs<'_>>) -> PyResult<()> {
        let new = layers_from(layers)?;
        if new.len() != self.layers.len()
            || new
                .iter()
                .zip(&self.layers)
                .any(|(a, b)| (a.inp, a.out, a.act) != (b.inp, b.out, b.act))
        {
            return Err(PyValueError::new_err(
                "set_weights needs the policy's layer shapes and activations",
            ));
        }
        self.layers = new;
        Ok(())
    }

    #[getter(obs_dim)]
    fn py_obs_dim(&self) -> usize {
        self.obs_dim()
    }

    #[getter(act_dim)]
    fn py_act_dim(&self) -> usize {
        self.act_dim()
    }

    /// The distribution inputs [batch, 2·act_dim] of observations [batch, obs_dim].
    fn forward<'py>(
        &mut self,
        py: Python<'py>,
        obs: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (x, batch) = self.check_obs(&obs)?;
        let out = self.forward_batch(&x, batch).to_vec();
        let w = 2 * self.act_dim();
        Ok(out.into_pyarray(py).reshape([batch, w])?.into_any())
    }

    /// Draws actions for observations [batch, obs_dim]: (actions, env_actions,
    /// logp, dist_inputs), as the rollout records them.
    #[allow(clippy::type_complexity)]
    fn sample<'py>(
        &mut self,
        py: Python<'py>,
        obs: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<(
        Bound<'py, PyAny>,
        Bound<'py, PyAny>,
        Bound<'py, PyAny>,
        Bound<'py, PyAny>,
    )> {
        let (x, batch) = self.check_obs(&obs)?;
        let n = self.act_dim();
        let (a, e, lp, d) = self.sample_batch(&x, batch);
        Ok((
            a.into_pyarray(py).reshape([batch, n])?.into_any(),
            e.into_pyarray(py).reshape([batch, n])?.into_any(),
            lp.into_pyarray(py).into_any(),
            d.into_pyarray(py).reshape([batch, 2 * n])?.into_any(),
        ))
    }
}

impl NativePolicy {
    fn check_obs(&self, obs: &PyReadonlyArray2<'_, f32>) -> PyResult<(Vec<f32>, usize)> {
        let o = obs.as_array();
        if o.shape()[1] != self.obs_dim() {
            return Err(PyValueError::new_err(format!(
                "observations must have {} columns, got {}",
                self.obs_dim(),
                o.shape()[1]
            )));
        }
        Ok((o.iter().copied().collect(), o.shape()[0]))
    }

    /// One rollout step's sampling into the given rows (see `sample_into`).
    pub fn step_rows(
        &mut self,
        obs: &[f32],
        batch: usize,
        actions: &mut [f32],
        env_actions: &mut [f32],
        logp: &mut [f32],
        dist_inputs: &mut [f32],
    ) {
        let d = self.forward_batch(obs, batch);
        dist_inputs.copy_from_slice(d);
        self.sample_into(dist_inputs, actions, env_actions, logp);
    }
}
