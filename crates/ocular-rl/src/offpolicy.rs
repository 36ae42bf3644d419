//! What SAC and TD3 share: twin Q critics with target networks, network
//! sizes and initialisation, a scalar Adam, checkpoints.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::ddpg::{rng_from_state, rng_state};
use crate::mlp::{Adam, Mlp, Params, Tape};
use crate::nets::{NamedTensors, ACT_DIM};
use crate::replay::Replay;
use crate::{store, RlError};

/// Bounds of the Gaussian actors' log standard deviation (SB3's, and the
/// original SAC code's).
pub const LOG_STD_MIN: f32 = -20.0;
/// See [`LOG_STD_MIN`].
pub const LOG_STD_MAX: f32 = 2.0;

/// Losses and temperature of one update.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OffPolicyStats {
    /// Mean of the critics' mean-squared TD errors.
    pub critic_loss: f32,
    /// Actor loss (`None` on a TD3 update that skipped the actor).
    pub actor_loss: Option<f32>,
    /// SAC's temperature α used in the update.
    pub alpha: Option<f32>,
    /// SAC's policy entropy estimate on the batch, nats (tanh space).
    pub entropy: Option<f32>,
}

/// Layer widths input → hidden… → output.
pub fn sizes(inputs: usize, hidden: &[usize], outputs: usize) -> Vec<usize> {
    let mut s = vec![inputs];
    s.extend_from_slice(hidden);
    s.push(outputs);
    s
}

/// PyTorch's default `nn.Linear` initialisation: weights and biases uniform
/// in ±1/√fan_in, drawn layer by layer from `rng`.
pub fn init_uniform(net: &mut Mlp, rng: &mut ChaCha8Rng) {
    let layers = net.layers().to_vec();
    for (l, spec) in layers.iter().enumerate() {
        let bound = 1.0 / (spec.inputs as f32).sqrt();
        let stride = net.params.stride(l);
        for row in net.params.w[l].chunks_mut(stride) {
            for w in &mut row[..spec.inputs] {
                *w = rng.random_range(-bound..=bound);
            }
        }
        for b in &mut net.params.b[l] {
            *b = rng.random_range(-bound..=bound);
        }
    }
}

/// One standard normal draw.
pub fn normal(rng: &mut ChaCha8Rng) -> f32 {
    StandardNormal.sample(rng)
}

/// `n` standard normal draws into `out`.
pub fn sample_normals(rng: &mut ChaCha8Rng, n: usize, out: &mut Vec<f32>) {
    out.clear();
    out.extend((0..n).map(|_| normal(rng)));
}

/// Adam on one scalar (SAC's log α), PyTorch's update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScalarAdam {
    betas: [f32; 2],
    eps: f32,
    m: f32,
    v: f32,
    step: u64,
}

impl ScalarAdam {
    /// Fresh moments.
    pub fn new(betas: [f32; 2], eps: f32) -> Self {
        Self {
            betas,
            eps,
            m: 0.0,
            v: 0.0,
            step: 0,
        }
    }

    /// One step of `x` along gradient `g`.
    pub fn step(&mut self, x: &mut f32, g: f32, lr: f64) {
        self.step += 1;
        let [b1, b2] = self.betas;
        let t = self.step.min(i32::MAX as u64) as i32;
        self.m = b1 * self.m + (1.0 - b1) * g;
        self.v = b2 * self.v + (1.0 - b2) * g * g;
        let bc1 = 1.0 - f64::from(b1).powi(t);
        let bc2 = (1.0 - f64::from(b2).powi(t)).sqrt();
        let denom = f64::from(self.v).sqrt() / bc2 + f64::from(self.eps);
        *x -= (lr / bc1 * f64::from(self.m) / denom) as f32;
    }

    /// The moments and step as text, for a checkpoint's metadata.
    pub fn export(&self) -> String {
        format!("{}:{}:{}", self.m, self.v, self.step)
    }

    /// Restores [`ScalarAdam::export`]'s text.
    pub fn import(betas: [f32; 2], eps: f32, s: &str) -> Result<Self, RlError> {
        let bad = || RlError::Format(format!("scalar Adam state {s:?}"));
        let mut it = s.split(':');
        let mut next = || it.next().ok_or_else(bad);
        let m = next()?.parse().map_err(|_| bad())?;
        let v = next()?.parse().map_err(|_| bad())?;
        let step = next()?.parse().map_err(|_| bad())?;
        Ok(Self {
            betas,
            eps,
            m,
            v,
            step,
        })
    }
}

/// Range checks every off-policy learner shares.
pub(crate) fn check_common(
    prefix: &str,
    hidden: &[usize],
    gamma: f32,
    tau: f32,
    batch_size: usize,
    replay_capacity: usize,
    threads: usize,
) -> Result<(), RlError> {
    let bad = |f: &str, why: &str| Err(RlError::Config(format!("{prefix}.{f}: {why}")));
    if hidden.is_empty() || hidden.iter().any(|&w| !(1..=8192).contains(&w)) {
        return bad("hidden", "must list one or more widths in 1..=8192");
    }
    if !(0.0..=1.0).contains(&gamma) {
        return bad("gamma", "must be in [0, 1]");
    }
    if !(tau > 0.0 && tau <= 1.0) {
        return bad("tau", "must be in (0, 1]");
    }
    if batch_size == 0 {
        return bad("batch_size", "must be positive");
    }
    if replay_capacity < batch_size {
        return bad("replay_capacity", "must hold at least one batch");
    }
    if !(1..=256).contains(&threads) {
        return bad("threads", "must be in 1..=256");
    }
    Ok(())
}

/// The learner's thread pool (none for one thread), flush-to-zero set in
/// each worker.
pub(crate) fn pool(threads: usize, name: &str) -> Result<Option<Arc<rayon::ThreadPool>>, RlError> {
    if threads <= 1 {
        return Ok(None);
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .thread_name(|i| format!("ocular-learner-{i}"))
        .start_handler(|_| crate::flush_denormals())
        .build()
        .map(|p| Some(Arc::new(p)))
        .map_err(|e| RlError::Config(format!("{name}.threads: {e}")))
}

/// Metadata of an actor file of a tanh-squashed MLP actor.
pub(crate) fn actor_meta(algo: &str, sizes: &[usize]) -> HashMap<String, String> {
    let sizes: Vec<String> = sizes.iter().map(usize::to_string).collect();
    HashMap::from([
        ("arch".to_string(), "mlp-tanh".to_string()),
        ("algo".to_string(), algo.to_string()),
        ("sizes".to_string(), sizes.join(",")),
    ])
}

/// Adds `t`'s tensors to `out` under `prefix`.
pub(crate) fn put(out: &mut NamedTensors, prefix: &str, t: NamedTensors) {
    out.extend(t.into_iter().map(|(k, v)| (format!("{prefix}{k}"), v)));
}

/// The tensors of `t` under `prefix`, without it.
pub(crate) fn part(t: &NamedTensors, prefix: &str) -> NamedTensors {
    t.iter()
        .filter_map(|(k, v)| k.strip_prefix(prefix).map(|k| (k.to_string(), v.clone())))
        .collect()
}

/// A checkpoint as read back.
pub(crate) struct Loaded {
    pub nets: NamedTensors,
    pub opts: NamedTensors,
    pub meta: HashMap<String, String>,
    pub replay: Replay,
    pub rng: ChaCha8Rng,
}

impl Loaded {
    pub fn get(&self, k: &str) -> Result<&String, RlError> {
        self.meta
            .get(k)
            .ok_or_else(|| RlError::Format(format!("checkpoint metadata lacks {k}")))
    }

    pub fn num(&self, k: &str) -> Result<u64, RlError> {
        self.get(k)?
            .parse()
            .map_err(|_| RlError::Format(format!("checkpoint metadata {k}")))
    }
}

/// Writes networks, optimiser moments (with `meta`), the replay buffer,
/// the random stream and the update count into `dir`.
pub(crate) fn save_state(
    dir: &Path,
    nets: &NamedTensors,
    opts: &NamedTensors,
    mut meta: HashMap<String, String>,
    replay: &Replay,
    rng: &ChaCha8Rng,
    updates: u64,
) -> Result<(), RlError> {
    std::fs::create_dir_all(dir).map_err(|source| RlError::Io {
        path: dir.display().to_string(),
        source,
    })?;
    store::write(&dir.join("networks.safetensors"), nets, None)?;
    let (buffer, pos) = replay.export();
    meta.insert("pos".to_string(), pos.to_string());
    meta.insert("seed_state".to_string(), rng_state(rng));
    meta.insert("updates".to_string(), updates.to_string());
    store::write(&dir.join("optimisers.safetensors"), opts, Some(meta))?;
    store::write(&dir.join("replay.safetensors"), &buffer, None)
}

/// Reads what [`save_state`] wrote.
pub(crate) fn load_state(dir: &Path, capacity: usize, obs_dim: usize) -> Result<Loaded, RlError> {
    let (nets, _) = store::read(&dir.join("networks.safetensors"))?;
    let (opts, meta) = store::read(&dir.join("optimisers.safetensors"))?;
    let (buffer, _) = store::read(&dir.join("replay.safetensors"))?;
    let mut l = Loaded {
        nets,
        opts,
        meta,
        replay: Replay::new(1),
        rng: rand::SeedableRng::seed_from_u64(0),
    };
    l.replay = Replay::import_dims(&buffer, l.num("pos")? as usize, capacity, obs_dim, ACT_DIM)?;
    l.rng = rng_from_state(l.get("seed_state")?)?;
    Ok(l)
}

/// Twin Q critics Q₁, Q₂ on (observation, a) with a ∈ [−1, 1]ᴬ the
/// tanh-space action (excitation e = (a + 1)/2), their Polyak-averaged
/// targets and Adam optimisers.
#[derive(Debug, Clone)]
pub struct Critics {
    obs_dim: usize,
    threads: usize,
    q: [Mlp; 2],
    target: [Mlp; 2],
    opt: [Adam; 2],
    tape: [Tape; 2],
    target_tape: [Tape; 2],
    grads: [Params; 2],
    actions: Vec<f32>,
    out: Vec<f32>,
    dq: Vec<f32>,
    g: Vec<f32>,
}

impl Critics {
    /// Two critics of `hidden` widths initialised from `rng` (Q₁ first),
    /// targets equal to them.
    pub fn new(
        obs_dim: usize,
        hidden: &[usize],
        betas: [f32; 2],
        eps: f32,
        threads: usize,
        rng: &mut ChaCha8Rng,
    ) -> Self {
        let sizes = sizes(obs_dim + ACT_DIM, hidden, 1);
        let q = [0, 1].map(|_| {
            let mut m = Mlp::zeros(&sizes);
            init_uniform(&mut m, rng);
            m
        });
        Self::from_parts(obs_dim, threads, q.clone(), q, betas, eps)
    }

    fn from_parts(
        obs_dim: usize,
        threads: usize,
        q: [Mlp; 2],
        target: [Mlp; 2],
        betas: [f32; 2],
        eps: f32,
    ) -> Self {
        let opt = [0, 1].map(|k| {
            let mut a = Adam::new(q[k].layers(), betas, eps);
            a.set_threads(threads);
            a
        });
        Self {
            grads: [0, 1].map(|k| Params::zeros(q[k].layers())),
            obs_dim,
            threads,
            q,
            target,
            opt,
            tape: Default::default(),
            target_tape: Default::default(),
            actions: Vec::new(),
            out: Vec::new(),
            dq: Vec::new(),
            g: Vec::new(),
        }
    }

    /// The online critics.
    pub fn online(&self) -> &[Mlp; 2] {
        &self.q
    }

    /// Per sample, min(Q₁′, Q₂′) of the targets at (`obs`, `a`): `obs`
    /// row-major `[n × obs_dim]`, `a` feature-major `[A × n]`.
    pub fn target_min(&mut self, obs: &[f32], a: &[f32], n: usize) -> &[f32] {
        for k in 0..2 {
            let tape = &mut self.target_tape[k];
            tape.prepare(&self.target[k], n);
            tape.set_threads(self.threads);
            tape.set_input(0, self.obs_dim, obs);
            tape.set_input_features(self.obs_dim, a);
            self.target[k].forward(tape);
        }
        let [t1, t2] = &self.target_tape;
        self.out.clear();
        self.out
            .extend(t1.output().iter().zip(t2.output()).map(|(a, b)| a.min(*b)));
        &self.out
    }

    /// One Adam step of each critic on the mean-squared error to `y` at
    /// (`obs`, `excitations`, row-major), then the targets' soft update;
    /// returns the mean of the two losses. The online tapes keep `obs` for
    /// [`Critics::min_and_action_grad`].
    pub fn fit(&mut self, obs: &[f32], excitations: &[f32], y: &[f32], lr: f64, tau: f32) -> f32 {
        let n = y.len();
        self.actions.clear();
        self.actions
            .extend(excitations.iter().map(|&e| 2.0 * e - 1.0));
        let mut loss = 0.0;
        for k in 0..2 {
            let tape = &mut self.tape[k];
            tape.prepare(&self.q[k], n);
            tape.set_threads(self.threads);
            tape.set_input(0, self.obs_dim, obs);
            tape.set_input(self.obs_dim, ACT_DIM, &self.actions);
            self.q[k].forward(tape);
            self.dq.clear();
            let mut sq = 0.0f32;
            for (&q, &y) in tape.output().iter().zip(y) {
                let e = q - y;
                sq += e * e;
                self.dq.push(2.0 * e / n as f32);
            }
            loss += 0.5 * sq / n as f32;
            self.q[k].backward(tape, &self.dq, Some(&mut self.grads[k]), None);
            self.opt[k].apply_and_blend(
                &mut self.q[k].params,
                &self.grads[k],
                lr,
                &mut self.target[k].params,
                tau,
            );
        }
        loss
    }

    /// At the observations of the last [`Critics::fit`] and actions `a`
    /// (feature-major `[A × n]`): returns Q per sample (the minimum of the
    /// two, or with `only` that critic's) and writes ∂(Σᵢ Q)/∂a into `g_a`
    /// (`[A × n]`; each sample's gradient is that of the critic it took).
    pub fn action_grad(
        &mut self,
        a: &[f32],
        n: usize,
        only: Option<usize>,
        g_a: &mut Vec<f32>,
    ) -> &[f32] {
        let rows = self.obs_dim..self.obs_dim + ACT_DIM;
        let ks: &[usize] = match only {
            Some(0) => &[0],
            Some(_) => &[1],
            None => &[0, 1],
        };
        for &k in ks {
            self.tape[k].set_input_features(self.obs_dim, a);
            self.q[k].forward(&mut self.tape[k]);
        }
        self.out.clear();
        let pick: Vec<usize> = match only {
            Some(k) => {
                let k = k.min(1);
                self.out.extend_from_slice(self.tape[k].output());
                vec![k; n]
            }
            None => {
                let (q1, q2) = (self.tape[0].output(), self.tape[1].output());
                (0..n)
                    .map(|i| {
                        let k = usize::from(q2[i] < q1[i]);
                        self.out.push(q1[i].min(q2[i]));
                        k
                    })
                    .collect()
            }
        };
        g_a.clear();
        g_a.resize(ACT_DIM * n, 0.0);
        for &k in ks {
            self.dq.clear();
            self.dq
                .extend(pick.iter().map(|&p| if p == k { 1.0 } else { 0.0 }));
            self.q[k].backward(&mut self.tape[k], &self.dq, None, Some(rows.clone()));
            self.g.clear();
            self.g
                .extend_from_slice(self.tape[k].input_grad_features(rows.clone()));
            for (g, d) in g_a.iter_mut().zip(&self.g) {
                *g += d;
            }
        }
        &self.out
    }

    /// [`Critics::action_grad`] through the minimum of the two critics.
    pub fn min_and_action_grad(&mut self, a: &[f32], n: usize, g_a: &mut Vec<f32>) -> &[f32] {
        self.action_grad(a, n, None, g_a)
    }

    /// Adds the critics, targets and moments to a checkpoint.
    pub(crate) fn save_into(
        &self,
        nets: &mut NamedTensors,
        opts: &mut NamedTensors,
        meta: &mut HashMap<String, String>,
    ) {
        for k in 0..2 {
            put(nets, &format!("q{}.", k + 1), self.q[k].export());
            put(
                nets,
                &format!("q{}_target.", k + 1),
                self.target[k].export(),
            );
            let (m, step) = self.opt[k].export();
            put(opts, &format!("q{}.", k + 1), m);
            meta.insert(format!("q{}_adam_step", k + 1), step.to_string());
        }
    }

    /// Restores critics saved by [`Critics::save_into`].
    pub(crate) fn load(
        obs_dim: usize,
        hidden: &[usize],
        betas: [f32; 2],
        eps: f32,
        threads: usize,
        s: &Loaded,
    ) -> Result<Self, RlError> {
        let sizes = sizes(obs_dim + ACT_DIM, hidden, 1);
        let net = |p: String| Mlp::import(&sizes, &part(&s.nets, &p));
        let q = [net("q1.".into())?, net("q2.".into())?];
        let target = [net("q1_target.".into())?, net("q2_target.".into())?];
        let mut c = Self::from_parts(obs_dim, threads, q, target, betas, eps);
        for k in 0..2 {
            let mut a = Adam::import(
                c.q[k].layers(),
                betas,
                eps,
                &part(&s.opts, &format!("q{}.", k + 1)),
                s.num(&format!("q{}_adam_step", k + 1))?,
            )?;
            a.set_threads(threads);
            c.opt[k] = a;
        }
        Ok(c)
    }
}
