//! The observation layout, documented in one place. Every consumer (policy, dataset, studio)
//! indexes observations through these ranges.
//!
//! | range  | what                                              |
//! |--------|---------------------------------------------------|
//! | 0..7   | gripper (TCP) pose in the world: pos xyz, quat wxyz |
//! | 7..14  | object pose in the world: pos xyz, quat wxyz       |
//! | 14..21 | gripper pose in the object frame                   |
//! | 21..28 | goal grasp pose in the object frame                |
//!
//! Quaternions are canonical (w >= 0). Positions in metres.

use std::ops::Range;

pub struct ObservationLayout;

impl ObservationLayout {
    pub const DIM: usize = 28;
    pub const GRIPPER_WORLD: Range<usize> = 0..7;
    pub const OBJECT_WORLD: Range<usize> = 7..14;
    pub const GRIPPER_IN_OBJECT: Range<usize> = 14..21;
    pub const GOAL_IN_OBJECT: Range<usize> = 21..28;
    pub const NAMES: [&'static str; 4] = ["gripper_world", "object_world", "gripper_in_object", "goal_in_object"];

    /// Names of every component, e.g. `gripper_world.qw`, for dataset feature metadata.
    pub fn component_names() -> Vec<String> {
        let comps = ["x", "y", "z", "qw", "qx", "qy", "qz"];
        Self::NAMES.iter().flat_map(|n| comps.iter().map(move |c| format!("{n}.{c}"))).collect()
    }
}

/// The action layout: 6-D end-effector deltas in [-1, 1], scaled by the scene's controller
/// settings (max translation per axis in metres, max rotation per axis in radians).
pub struct ActionLayout;

impl ActionLayout {
    pub const DIM: usize = 6;
    pub const NAMES: [&'static str; 6] = ["dx", "dy", "dz", "rx", "ry", "rz"];
}
