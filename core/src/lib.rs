//! The shared vocabulary of DexDiff Studio: poses, plan tuples, scenario specs and the
//! observation layout. Everything here is plain data; no physics, no networks.

pub mod camera;
pub mod dataset;
pub mod obs;
pub mod plan;
pub mod pose;
pub mod scenario;

pub use obs::ObservationLayout;
pub use plan::{Direction, PlanTuple, Skill, Structure};
pub use pose::Pose;
pub use scenario::{ScenarioSpec, SpecError};
