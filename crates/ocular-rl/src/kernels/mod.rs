//! The numerical kernels the networks run on: strided operands (`view`),
//! f32 products over the `gemm` crate (`gemm`) and bfloat16 products on Intel AMX
//! tiles ([`amx`]). Networks ([`crate::mlp`], [`crate::actor`]) sit above
//! them; nothing here knows of a network.

pub mod amx;
pub(crate) mod gemm;
pub(crate) mod view;
