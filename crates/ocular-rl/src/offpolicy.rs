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
use crate::replay::{Batch, Replay};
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

/// Normalised inputs are clipped to ±this many standard deviations.
pub const OBS_CLIP: f32 = 10.0;

/// Running mean and variance of the observations (Welford's update in
/// f64), which normalise the networks' inputs: x = clip((o − mean)/std, ±10).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ObsNorm {
    count: f64,
    mean: Vec<f64>,
    m2: Vec<f64>,
}

impl ObsNorm {
    /// No observations yet (mean 0, std 1).
    pub fn new(dim: usize) -> Self {
        Self {
            count: 0.0,
            mean: vec![0.0; dim],
            m2: vec![0.0; dim],
        }
    }

    /// Adds one observation.
    pub fn update(&mut self, obs: &[f32]) {
        self.count += 1.0;
        for ((m, m2), &o) in self.mean.iter_mut().zip(&mut self.m2).zip(obs) {
            let d = f64::from(o) - *m;
            *m += d / self.count;
            *m2 += d * (f64::from(o) - *m);
        }
    }

    /// The current mean and standard deviation, f32 (std 1 before two
    /// observations; at least 10⁻⁴ of nothing-varies).
    pub fn moments(&self) -> (Vec<f32>, Vec<f32>) {
        let std = self
            .m2
            .iter()
            .map(|&m2| {
                if self.count < 2.0 {
                    1.0
                } else {
                    ((m2 / self.count) + 1e-8).sqrt() as f32
                }
            })
            .collect();
        (self.mean.iter().map(|&m| m as f32).collect(), std)
    }

    /// Normalises row-major rows of observations in place.
    pub fn apply(&self, rows: &mut [f32]) {
        let (mean, std) = self.moments();
        normalise(rows, &mean, &std);
    }
}

/// x ← clip((x − mean)/std, ±[`OBS_CLIP`]) for each row of `rows`.
pub fn normalise(rows: &mut [f32], mean: &[f32], std: &[f32]) {
    for row in rows.chunks_exact_mut(mean.len()) {
        for ((x, m), s) in row.iter_mut().zip(mean).zip(std) {
            *x = ((*x - m) / s).clamp(-OBS_CLIP, OBS_CLIP);
        }
    }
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
    nets: NamedTensors,
    opts: NamedTensors,
    meta: HashMap<String, String>,
    buffer: NamedTensors,
}

impl Loaded {
    /// Reads what [`Core::save`] wrote into `dir`.
    pub fn read(dir: &Path) -> Result<Self, RlError> {
        let (nets, _) = store::read(&dir.join("networks.safetensors"))?;
        let (opts, meta) = store::read(&dir.join("optimisers.safetensors"))?;
        let (buffer, _) = store::read(&dir.join("replay.safetensors"))?;
        Ok(Self {
            nets,
            opts,
            meta,
            buffer,
        })
    }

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

    /// The network saved as `name` by [`save_net`] (`sizes` its widths).
    pub fn net(&self, name: &str, sizes: &[usize]) -> Result<Mlp, RlError> {
        Mlp::import(sizes, &part(&self.nets, &format!("{name}.")))
    }

    /// The Adam state saved with network `name` by [`save_net`].
    pub fn adam(&self, name: &str, net: &Mlp, betas: [f32; 2], eps: f32) -> Result<Adam, RlError> {
        Adam::import(
            net.layers(),
            betas,
            eps,
            &part(&self.opts, &format!("{name}.")),
            self.num(&format!("{name}_adam_step"))?,
        )
    }
}

/// A checkpoint being written: networks, optimiser moments, metadata.
#[derive(Default)]
pub(crate) struct Saved {
    pub nets: NamedTensors,
    pub opts: NamedTensors,
    pub meta: HashMap<String, String>,
}

impl Saved {
    /// Adds network `name` and, with `opt`, its Adam state.
    pub fn net(&mut self, name: &str, net: &Mlp, opt: Option<&Adam>) {
        put(&mut self.nets, &format!("{name}."), net.export());
        if let Some(opt) = opt {
            let (m, step) = opt.export();
            put(&mut self.opts, &format!("{name}."), m);
            self.meta
                .insert(format!("{name}_adam_step"), step.to_string());
        }
    }
}

/// One environment step as a learner stores it.
#[derive(Debug, Clone, Copy)]
pub struct Transition<'a> {
    /// Which of the environments feeding the learner took it (n-step
    /// returns are summed per environment).
    pub env: usize,
    /// The observation acted on.
    pub obs: &'a [f32],
    /// The excitations taken, in [0, 1].
    pub action: &'a [f32],
    /// The reward received.
    pub reward: f32,
    /// The next observation.
    pub next_obs: &'a [f32],
    /// The episode ended in a terminal state (no bootstrapping from it).
    pub terminated: bool,
    /// The episode was cut by a time limit (bootstrapped from `next_obs`).
    pub truncated: bool,
}

/// A step waiting for the rest of its n-step return.
#[derive(Debug, Clone)]
struct Pending {
    obs: Vec<f32>,
    action: Vec<f32>,
    reward: f32,
    next: Vec<f32>,
}

/// What every off-policy learner keeps besides its networks: the
/// observation width and normaliser, replay and its random stream, the
/// batch, the thread pool and the update count.
pub(crate) struct Core {
    pub obs_dim: usize,
    pub norm: Option<ObsNorm>,
    pub replay: Replay,
    pub rng: ChaCha8Rng,
    pub batch: Batch,
    pub pool: Option<Arc<rayon::ThreadPool>>,
    pub updates: u64,
    batch_size: usize,
    random_steps: usize,
    gamma: f32,
    n_step: usize,
    pending: Vec<std::collections::VecDeque<Pending>>,
    obs: Vec<f32>,
}

/// The settings [`Core`] reads from a learner's configuration.
pub(crate) struct CoreSpec<'a> {
    pub name: &'a str,
    pub obs_dim: usize,
    pub replay_capacity: usize,
    pub batch_size: usize,
    pub random_steps: usize,
    pub obs_norm: bool,
    pub threads: usize,
    pub gamma: f32,
    pub n_step: usize,
}

impl Core {
    /// A fresh core drawing from `rng`.
    pub fn new(spec: &CoreSpec<'_>, rng: ChaCha8Rng) -> Result<Self, RlError> {
        Ok(Self {
            obs_dim: spec.obs_dim,
            norm: spec.obs_norm.then(|| ObsNorm::new(spec.obs_dim)),
            replay: Replay::with_dims(spec.replay_capacity, spec.obs_dim, ACT_DIM),
            rng,
            batch: Batch::default(),
            pool: pool(spec.threads, spec.name)?,
            updates: 0,
            batch_size: spec.batch_size,
            random_steps: spec.random_steps,
            gamma: spec.gamma,
            n_step: spec.n_step.max(1),
            pending: Vec::new(),
            obs: Vec::new(),
        })
    }

    /// The core saved in a checkpoint.
    pub fn restore(spec: &CoreSpec<'_>, s: &Loaded) -> Result<Self, RlError> {
        let rng = rng_from_state(s.get("seed_state")?)?;
        let mut c = Self::new(spec, rng)?;
        c.replay = Replay::import_dims(
            &s.buffer,
            s.num("pos")? as usize,
            spec.replay_capacity,
            spec.obs_dim,
            ACT_DIM,
        )?;
        c.updates = s.num("updates")?;
        if spec.obs_norm {
            let n: ObsNorm = serde_json::from_str(s.get("obs_norm")?)
                .map_err(|_| RlError::Format("checkpoint obs_norm".into()))?;
            if n.mean.len() != spec.obs_dim || n.m2.len() != spec.obs_dim {
                return Err(RlError::Format("checkpoint obs_norm width".into()));
            }
            c.norm = Some(n);
        }
        Ok(c)
    }

    /// Checks `obs`; while exploring before `random_steps` transitions are
    /// stored, a uniformly random action instead of the actor's.
    pub fn start_act(
        &mut self,
        obs: &[f32],
        explore: bool,
    ) -> Result<Option<[f32; ACT_DIM]>, RlError> {
        if obs.len() != self.obs_dim || obs.iter().any(|v| !v.is_finite()) {
            return Err(RlError::Observation);
        }
        if explore && self.replay.len() < self.random_steps {
            return Ok(Some(std::array::from_fn(|_| self.rng.random::<f32>())));
        }
        Ok(None)
    }

    /// `obs` as the networks see it (normalised, when the learner does).
    pub fn input(&mut self, obs: &[f32]) -> &[f32] {
        self.obs.clear();
        self.obs.extend_from_slice(obs);
        if let Some(n) = &self.norm {
            n.apply(&mut self.obs);
        }
        &self.obs
    }

    /// Updates the normaliser and stores a transition; with n-step
    /// returns, the transition of n steps ago of the same environment,
    /// with rewards r₀ + γr₁ + … + γⁿ⁻¹rₙ₋₁ and the observation after
    /// them, and at the end of an episode every step still waiting, each
    /// with the m ≤ n rewards left. The replay's `done` then holds
    /// 1 − γᵐ⁻¹ (1 where the episode terminated), so that the learners'
    /// r + γ(1 − done)·Q′ bootstraps with γᵐ. Steps are waiting only
    /// within an episode: checkpoints, taken between episodes, hold none.
    pub fn record(&mut self, t: &Transition<'_>) {
        if let Some(n) = &mut self.norm {
            n.update(t.obs);
        }
        if self.n_step == 1 {
            self.replay
                .push(t.obs, t.action, t.reward, t.next_obs, t.terminated);
            return;
        }
        if self.pending.len() <= t.env {
            self.pending
                .resize_with(t.env + 1, std::collections::VecDeque::new);
        }
        let q = &mut self.pending[t.env];
        q.push_back(Pending {
            obs: t.obs.to_vec(),
            action: t.action.to_vec(),
            reward: t.reward,
            next: t.next_obs.to_vec(),
        });
        let end = t.terminated || t.truncated;
        while q.len() == self.n_step || (end && !q.is_empty()) {
            // ret = Σₖ γᵏ rₖ; w ends at γᵐ⁻¹, the last reward's weight.
            let (mut ret, mut w) = (0.0f32, 1.0f32);
            for (k, p) in q.iter().enumerate() {
                if k > 0 {
                    w *= self.gamma;
                }
                ret += w * p.reward;
            }
            let done = if t.terminated { 1.0 } else { 1.0 - w };
            let next = &q[q.len() - 1].next;
            let head = &q[0];
            self.replay
                .push_value(&head.obs, &head.action, ret, next, done);
            q.pop_front();
        }
    }

    /// True once the buffer holds a batch and the random steps are done.
    pub fn ready(&self) -> bool {
        self.replay.len() >= self.batch_size.max(self.random_steps)
    }

    /// Draws a batch into `self.batch` (normalised); returns its size.
    pub fn sample(&mut self) -> usize {
        let n = self.batch_size.min(self.replay.len());
        self.replay.sample(n, &mut self.rng, &mut self.batch);
        if let Some(norm) = &self.norm {
            norm.apply(&mut self.batch.obs);
            norm.apply(&mut self.batch.next_obs);
        }
        n
    }

    /// An actor's tensors with the normaliser's moments, for an actor file.
    pub fn actor_tensors(&self, net: &Mlp) -> NamedTensors {
        let mut t = net.export();
        if let Some(n) = &self.norm {
            let (mean, std) = n.moments();
            let d = mean.len();
            t.insert("obs_norm.mean".into(), (vec![d], mean));
            t.insert("obs_norm.std".into(), (vec![d], std));
        }
        t
    }

    /// Writes `saved` with the replay, random stream, normaliser and
    /// update count into `dir`.
    pub fn save(&self, dir: &Path, mut saved: Saved) -> Result<(), RlError> {
        std::fs::create_dir_all(dir).map_err(|source| RlError::Io {
            path: dir.display().to_string(),
            source,
        })?;
        store::write(&dir.join("networks.safetensors"), &saved.nets, None)?;
        let (buffer, pos) = self.replay.export();
        let meta = &mut saved.meta;
        meta.insert("pos".to_string(), pos.to_string());
        meta.insert("seed_state".to_string(), rng_state(&self.rng));
        meta.insert("updates".to_string(), self.updates.to_string());
        if let Some(n) = &self.norm {
            meta.insert(
                "obs_norm".into(),
                serde_json::to_string(n).unwrap_or_default(),
            );
        }
        store::write(
            &dir.join("optimisers.safetensors"),
            &saved.opts,
            Some(saved.meta),
        )?;
        store::write(&dir.join("replay.safetensors"), &buffer, None)
    }

    /// Summary for a learner's `Debug`.
    pub fn debug(
        &self,
        f: &mut std::fmt::Formatter<'_>,
        name: &str,
        config: &dyn std::fmt::Debug,
    ) -> std::fmt::Result {
        f.debug_struct(name)
            .field("config", config)
            .field("replay", &self.replay.len())
            .field("updates", &self.updates)
            .finish_non_exhaustive()
    }
}

/// A network on `obs` (row-major, `net`'s input width per row).
pub(crate) fn pass(net: &Mlp, tape: &mut Tape, obs: &[f32], threads: usize) {
    let width = net.sizes()[0];
    tape.prepare(net, obs.len() / width);
    tape.set_threads(threads);
    tape.set_input(0, width, obs);
    net.forward(tape);
}

/// One critic: its network, target, optimiser and scratch.
#[derive(Debug, Clone)]
struct Critic {
    q: Mlp,
    target: Mlp,
    opt: Adam,
    tape: Tape,
    target_tape: Tape,
    grads: Params,
    dq: Vec<f32>,
}

impl Critic {
    fn new(q: Mlp, target: Mlp, opt: Adam) -> Self {
        Self {
            grads: Params::zeros(q.layers()),
            q,
            target,
            opt,
            tape: Tape::default(),
            target_tape: Tape::default(),
            dq: Vec::new(),
        }
    }

    fn target_forward(&mut self, obs: &[f32], a: &[f32], n: usize, threads: usize) {
        let obs_dim = obs.len() / n.max(1);
        let tape = &mut self.target_tape;
        tape.prepare(&self.target, n);
        tape.set_threads(threads);
        tape.set_input(0, obs_dim, obs);
        tape.set_input_features(obs_dim, a);
        self.target.forward(tape);
    }

    /// One Adam step on the mean-squared error to `y`; returns it halved.
    #[allow(clippy::too_many_arguments)]
    fn fit(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        y: &[f32],
        lr: f64,
        tau: f32,
        threads: usize,
    ) -> f32 {
        let n = y.len();
        let obs_dim = obs.len() / n.max(1);
        let tape = &mut self.tape;
        tape.prepare(&self.q, n);
        tape.set_threads(threads);
        tape.set_input(0, obs_dim, obs);
        tape.set_input(obs_dim, ACT_DIM, actions);
        self.q.forward(tape);
        self.dq.clear();
        let mut sq = 0.0f32;
        for (&q, &y) in tape.output().iter().zip(y) {
            let e = q - y;
            sq += e * e;
            self.dq.push(2.0 * e / n as f32);
        }
        self.q.backward(tape, &self.dq, Some(&mut self.grads), None);
        self.opt.set_threads(threads);
        self.opt.apply_and_blend(
            &mut self.q.params,
            &self.grads,
            lr,
            &mut self.target.params,
            tau,
        );
        0.5 * sq / n as f32
    }

    /// Q at the fitted observations and actions `a` (feature-major).
    fn forward_actions(&mut self, obs_dim: usize, a: &[f32], threads: usize) {
        self.tape.set_threads(threads);
        self.tape.set_input_features(obs_dim, a);
        self.q.forward(&mut self.tape);
    }

    /// ∂(Σᵢ wᵢ·Qᵢ)/∂a after [`Critic::forward_actions`].
    fn action_grad(&mut self, obs_dim: usize, w: impl Iterator<Item = f32>, threads: usize) {
        self.dq.clear();
        self.dq.extend(w);
        self.tape.set_threads(threads);
        let rows = obs_dim..obs_dim + ACT_DIM;
        self.q.backward(&mut self.tape, &self.dq, None, Some(rows));
    }
}

/// Runs `a` and `b`, side by side on two threads of the current pool
/// when `threads` > 1 (each then whole on one core: at 256-wide layers
/// that beats splitting each product), else one after the other.
fn both<A: FnOnce() -> RA + Send, B: FnOnce() -> RB + Send, RA: Send, RB: Send>(
    threads: usize,
    a: A,
    b: B,
) -> (RA, RB) {
    if threads > 1 {
        rayon::join(a, b)
    } else {
        (a(), b())
    }
}

/// The shape and optimiser settings of [`Critics`].
#[derive(Debug, Clone, Copy)]
pub struct CriticSpec<'a> {
    /// Observation width.
    pub obs_dim: usize,
    /// Hidden widths.
    pub hidden: &'a [usize],
    /// Adam β₁, β₂.
    pub betas: [f32; 2],
    /// Adam ε.
    pub eps: f32,
    /// Threads (the numbers do not depend on it).
    pub threads: usize,
    /// LayerNorm in the hidden layers ([`Mlp::with_layer_norm`]).
    pub layer_norm: bool,
}

/// Twin Q critics Q₁, Q₂ on (observation, a) with a ∈ [−1, 1]ᴬ the
/// tanh-space action (excitation e = (a + 1)/2), their Polyak-averaged
/// targets and Adam optimisers. The two run side by side on two threads;
/// the numbers do not depend on it.
#[derive(Debug, Clone)]
pub struct Critics {
    obs_dim: usize,
    threads: usize,
    c: [Critic; 2],
    actions: Vec<f32>,
    out: Vec<f32>,
}

impl Critics {
    /// Two critics of `hidden` widths initialised from `rng` (Q₁ first),
    /// targets equal to them.
    pub fn new(spec: &CriticSpec<'_>, rng: &mut ChaCha8Rng) -> Self {
        let CriticSpec {
            obs_dim,
            hidden,
            betas,
            eps,
            threads,
            layer_norm,
        } = *spec;
        let sizes = sizes(obs_dim + ACT_DIM, hidden, 1);
        let c = [0, 1].map(|_| {
            let mut m = Mlp::zeros(&sizes).with_layer_norm(layer_norm);
            init_uniform(&mut m, rng);
            let opt = Adam::new(m.layers(), betas, eps);
            Critic::new(m.clone(), m, opt)
        });
        Self {
            obs_dim,
            threads,
            c,
            actions: Vec::new(),
            out: Vec::new(),
        }
    }

    /// Threads inside each critic's passes: one each when the two run side
    /// by side.
    fn inner(&self) -> usize {
        if self.threads > 1 {
            1.max(self.threads / 2)
        } else {
            1
        }
    }

    /// The online critics.
    pub fn online(&self) -> [&Mlp; 2] {
        [&self.c[0].q, &self.c[1].q]
    }

    /// Per sample, min(Q₁′, Q₂′) of the targets at (`obs`, `a`): `obs`
    /// row-major `[n × obs_dim]`, `a` feature-major `[A × n]`.
    pub fn target_min(&mut self, obs: &[f32], a: &[f32], n: usize) -> &[f32] {
        let inner = self.inner();
        let [c1, c2] = &mut self.c;
        both(
            self.threads,
            || c1.target_forward(obs, a, n, inner),
            || c2.target_forward(obs, a, n, inner),
        );
        let (t1, t2) = (c1.target_tape.output(), c2.target_tape.output());
        self.out.clear();
        self.out.extend(t1.iter().zip(t2).map(|(a, b)| a.min(*b)));
        &self.out
    }

    /// One Adam step of each critic on the mean-squared error to `y` at
    /// (`obs`, `excitations`, row-major), then the targets' soft update
    /// (none with `tau` = 0); returns the mean of the two losses. The
    /// online tapes keep `obs` for [`Critics::action_grad`].
    pub fn fit(&mut self, obs: &[f32], excitations: &[f32], y: &[f32], lr: f64, tau: f32) -> f32 {
        self.actions.clear();
        self.actions
            .extend(excitations.iter().map(|&e| 2.0 * e - 1.0));
        let inner = self.inner();
        let actions = &self.actions;
        let [c1, c2] = &mut self.c;
        let (l1, l2) = both(
            self.threads,
            || c1.fit(obs, actions, y, lr, tau, inner),
            || c2.fit(obs, actions, y, lr, tau, inner),
        );
        0.5 * (l1 + l2)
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
        let d = self.obs_dim;
        let rows = d..d + ACT_DIM;
        g_a.clear();
        self.out.clear();
        if let Some(k) = only {
            let c = &mut self.c[k.min(1)];
            c.forward_actions(d, a, self.threads);
            self.out.extend_from_slice(c.tape.output());
            c.action_grad(d, std::iter::repeat_n(1.0, n), self.threads);
            g_a.extend_from_slice(c.tape.input_grad_features(rows));
            return &self.out;
        }
        let inner = self.inner();
        let [c1, c2] = &mut self.c;
        both(
            self.threads,
            || c1.forward_actions(d, a, inner),
            || c2.forward_actions(d, a, inner),
        );
        let (q1, q2) = (c1.tape.output(), c2.tape.output());
        let second: Vec<bool> = q1.iter().zip(q2).map(|(a, b)| b < a).collect();
        self.out.extend(q1.iter().zip(q2).map(|(a, b)| a.min(*b)));
        let pick = |k: bool| second.iter().map(move |&s| if s == k { 1.0 } else { 0.0 });
        both(
            self.threads,
            || c1.action_grad(d, pick(false), inner),
            || c2.action_grad(d, pick(true), inner),
        );
        let (g1, g2) = (
            c1.tape.input_grad_features(rows.clone()),
            c2.tape.input_grad_features(rows),
        );
        g_a.extend(g1.iter().zip(g2).map(|(a, b)| a + b));
        &self.out
    }

    /// [`Critics::action_grad`] through the minimum of the two critics.
    pub fn min_and_action_grad(&mut self, a: &[f32], n: usize, g_a: &mut Vec<f32>) -> &[f32] {
        self.action_grad(a, n, None, g_a)
    }

    /// Adds the critics, targets and moments to a checkpoint.
    pub(crate) fn save_into(&self, saved: &mut Saved) {
        for (k, c) in self.c.iter().enumerate() {
            saved.net(&format!("q{}", k + 1), &c.q, Some(&c.opt));
            saved.net(&format!("q{}_target", k + 1), &c.target, None);
        }
    }

    /// Restores critics saved by [`Critics::save_into`].
    pub(crate) fn load(spec: &CriticSpec<'_>, s: &Loaded) -> Result<Self, RlError> {
        let CriticSpec {
            obs_dim,
            hidden,
            betas,
            eps,
            threads,
            layer_norm,
        } = *spec;
        let sizes = sizes(obs_dim + ACT_DIM, hidden, 1);
        let critic = |k: usize| -> Result<Critic, RlError> {
            let q = s.net(&format!("q{k}"), &sizes)?.with_layer_norm(layer_norm);
            let target = s
                .net(&format!("q{k}_target"), &sizes)?
                .with_layer_norm(layer_norm);
            let opt = s.adam(&format!("q{k}"), &q, betas, eps)?;
            Ok(Critic::new(q, target, opt))
        };
        Ok(Self {
            obs_dim,
            threads,
            c: [critic(1)?, critic(2)?],
            actions: Vec::new(),
            out: Vec::new(),
        })
    }
}
