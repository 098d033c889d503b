//! The policy side of DexDiff: diffusion schedules and samplers, the networks (GCAD, DP-T,
//! DP-C, BC, Decision Transformer), normalizers, training, checkpoints and inference with a
//! denoising trace. Independent of the simulator: it trains on machines without MuJoCo.

pub mod checkpoint;
pub mod config;
pub mod data;
pub mod models;
pub use dexdiff_nn as nn;
pub mod policy;
pub mod schedule;
pub mod train;

pub use config::{Method, PolicyConfig};
pub use policy::{Controller, Policy};
