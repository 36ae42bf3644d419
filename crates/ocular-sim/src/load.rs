//! Deterministic excitation loads for benchmarks, examples and tests.
//!
//! A tiny xorshift generator rather than `rand`: the bench load must give the
//! same excitations whatever version of a random crate is in the lock file,
//! so that speed figures taken at different commits time the same work.

/// Marsaglia's xorshift64 (shifts 13, 7, 17). Not for learning or sampling
/// targets (those use `rand`); only for fixed, reproducible loads.
#[derive(Debug, Clone)]
pub struct XorShift64 {
    x: u64,
}

impl XorShift64 {
    /// A generator from its state (which must not be 0).
    pub const fn new(state: u64) -> Self {
        Self { x: state }
    }

    /// The state of the bench load's episode `episode`.
    pub const fn episode(episode: u64) -> Self {
        Self::new(0x9E37_79B9_7F4A_7C15 ^ episode.wrapping_mul(0x2545_F491_4F6C_DD1D))
    }

    /// The next 64 bits.
    pub fn next_u64(&mut self) -> u64 {
        self.x ^= self.x << 13;
        self.x ^= self.x >> 7;
        self.x ^= self.x << 17;
        self.x
    }

    /// The next uniform value in [0, 1) (53 bits).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The bench load's excitations: uniform in [0, 1), redrawn for every
/// muscle every [`BenchLoad::HOLD`] control steps.
#[derive(Debug, Clone)]
pub struct BenchLoad {
    rng: XorShift64,
    current: Vec<f64>,
    k: usize,
}

impl BenchLoad {
    /// Control steps each draw is held.
    pub const HOLD: usize = 5;

    /// A load for `muscles` muscles drawing from `rng`, at `initial`
    /// until the first draw.
    pub fn new(rng: XorShift64, muscles: usize, initial: f64) -> Self {
        Self {
            rng,
            current: vec![initial; muscles],
            k: 0,
        }
    }

    /// The excitations of the next control step.
    pub fn next_step(&mut self) -> &[f64] {
        if self.k.is_multiple_of(Self::HOLD) {
            for v in self.current.iter_mut() {
                *v = self.rng.unit();
            }
        }
        self.k += 1;
        &self.current
    }
}
