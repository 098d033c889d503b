//! The shared vocabulary of DexDiff Studio: poses, plan tuples, scenario specs and the
//! observation layout. Everything here is plain data; no physics, no networks.

pub mod camera;
pub mod dataset;
pub mod obs;
pub mod plan;
pub mod pose;
pub mod scenario;

/// JSON has no NaN: serde_json writes it as `null`. Fields that may be NaN (a distance of an
/// episode that never ran) read `null` back as NaN with `#[serde(deserialize_with = "...")]`.
pub fn f64_or_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    use serde::Deserialize;
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

pub use obs::ObservationLayout;
pub use plan::{Direction, PlanTuple, Skill, Structure};
pub use pose::Pose;
pub use scenario::{ScenarioSpec, SpecError};
