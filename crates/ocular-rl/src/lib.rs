//! Agents for the ocular environments.
//!
//! * [`mlp`], [`actor`] — the critic and the paper's actor with hand-written
//!   batched passes over `gemm`, PyTorch's Adam and Polyak averaging: what
//!   training runs on;
//! * [`nets`] — the same networks as burn modules (Flex CPU backend), with
//!   PyTorch `state_dict` names: initial weights and the tests' reference;
//! * [`ddpg`] — DDPG as the paper ran it, every hyperparameter in
//!   [`ddpg::DdpgConfig`];
//! * [`sac`], [`td3`] — SAC and TD3 on networks of any width, sharing
//!   [`offpolicy`]'s twin critics;
//! * [`train`] — training runs with milestones and resumable checkpoints;
//! * [`JEyeRLActor`] / [`Policy`] — a plain-Rust forward of the same actor,
//!   for the paper's trained weights and for evaluating ocular's.
//!
//! The paper's trained actor fixating the nominal target:
//!
//! ```
//! use ocular_env::{Env, EyeEnv, FixationConfig};
//! use ocular_rl::Policy;
//!
//! let policy = Policy::load("jeyerl:paper")?;
//! let config = FixationConfig { layout: policy.layout, ..FixationConfig::default() };
//! let mut env = EyeEnv::new(std::sync::Arc::new(ocular_model::default_model()?), config)?;
//! let (mut obs, _) = env.reset(Some(0), None)?;
//! let mut deviation = 0.0;
//! for _ in 0..100 {
//!     let s = env.step(&policy.act(&obs)?)?;
//!     deviation = s.info.deviation_deg[0];
//!     obs = s.obs;
//! }
//! assert!(deviation < 10.0, "right eye {deviation}° off the target");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod actor;
pub mod ddpg;
mod error;
pub mod eval;
mod jeyerl;
pub mod kernels;
pub mod mlp;
pub mod nets;
pub mod offpolicy;
mod policy;
pub mod replay;
pub mod sac;
pub mod store;
pub mod td3;
pub mod train;

pub use error::RlError;
pub use jeyerl::{JEyeRLActor, JEYERL_ACTOR_SAFETENSORS};
pub use kernels::amx;
pub use policy::Policy;

/// Sets flush-to-zero and denormals-are-zero for the calling thread.
///
/// Adam's second moments decay towards zero and, as denormals, make every
/// update several times slower on x86; training threads call this first.
/// Other architectures are left as they are.
#[allow(unsafe_code)]
pub fn flush_denormals() {
    #[cfg(all(target_arch = "x86_64", target_feature = "sse"))]
    {
        #[allow(deprecated)]
        use std::arch::x86_64::{_mm_getcsr, _mm_setcsr};
        // SAFETY: only the FTZ (bit 15) and DAZ (bit 6) flags of this thread's
        // MXCSR change; both are supported by every x86-64 CPU with SSE, and
        // they affect nothing but how tiny floats round.
        #[allow(deprecated)]
        unsafe {
            _mm_setcsr(_mm_getcsr() | 0x8040);
        }
    }
}

/// ocular's learners and policies act on the paper's 12 muscles
/// ([`nets::ACT_DIM`]); a model with another count (the UPAT model's 6) is
/// refused up front. Its environment, controllers and Python environments
/// follow the model; SB3 or RLlib train on them.
pub fn check_muscles(model: &ocular_model::Model) -> Result<(), RlError> {
    let n = model.muscles.len();
    if n == nets::ACT_DIM {
        return Ok(());
    }
    Err(RlError::Config(format!(
        "ocular's learners act on {} muscles; model '{}' has {n} (its environment, controllers and Python environments follow it: train it with SB3 or RLlib)",
        nets::ACT_DIM,
        model.name
    )))
}
