//! Agents for the ocular environments.
//!
//! For now: [`JEyeRLActor`], the paper's trained actor (jEyeRL's
//! `networks.Actor`) loaded from its safetensors file and evaluated in plain
//! Rust, so the paper's own agent can drive ocular's plant. The training
//! stack (DDPG on a tensor library) builds on it and is checked against it.

mod jeyerl;

pub use jeyerl::{JEyeRLActor, PolicyError, JEYERL_ACTOR_SAFETENSORS};
