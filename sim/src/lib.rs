//! MuJoCo worlds built from scenario specs: the Panda under operational-space control,
//! the DexDiff tasks and their metrics, cameras and rendering.

pub mod collect;
pub mod directions;
pub mod env;
pub mod error;
pub mod expert;
pub mod ik;
pub mod layouts;
pub mod osc;
pub mod raw;
pub mod render;
pub mod scenarios;
pub mod world;

pub use env::{Env, EnvConfig, EpisodeInfo, StepResult};
pub use error::SimError;
pub use world::{ObjectParams, RobotSource, World};
