//! The observation layout, documented in one place. Every consumer (policy, dataset, studio)
//! indexes observations through these ranges.
//!
//! | range  | what                                                         |
//! |--------|--------------------------------------------------------------|
//! | 0..9   | gripper (TCP) pose in the world: pos xyz, rotation columns x, y |
//! | 9..18  | object pose in the world                                     |
//! | 18..27 | gripper pose in the object frame                             |
//! | 27..36 | goal grasp pose in the object frame                          |
//!
//! Each pose is its position (m) and the first two columns of its rotation matrix, a
//! continuous encoding (`Pose::to_pos_rot6d`): unit quaternions flip sign where w crosses 0,
//! and a fingers-down gripper sits exactly there.

use std::ops::Range;

pub struct ObservationLayout;

impl ObservationLayout {
    pub const POSE: usize = 9;
    pub const DIM: usize = 36;
    pub const GRIPPER_WORLD: Range<usize> = 0..9;
    pub const OBJECT_WORLD: Range<usize> = 9..18;
    pub const GRIPPER_IN_OBJECT: Range<usize> = 18..27;
    pub const GOAL_IN_OBJECT: Range<usize> = 27..36;
    pub const POSE_COMPONENTS: [&'static str; 9] = ["x", "y", "z", "r00", "r10", "r20", "r01", "r11", "r21"];
    pub const NAMES: [&'static str; 4] = ["gripper_world", "object_world", "gripper_in_object", "goal_in_object"];

    /// Names of every component, e.g. `gripper_world.qw`, for dataset feature metadata.
    pub fn component_names() -> Vec<String> {
        Self::NAMES.iter().flat_map(|n| Self::POSE_COMPONENTS.iter().map(move |c| format!("{n}.{c}"))).collect()
    }
}

/// The action layout: 6-D end-effector deltas in [-1, 1], scaled by the scene's controller
/// settings (max translation per axis in metres, max rotation per axis in radians).
pub struct ActionLayout;

impl ActionLayout {
    pub const DIM: usize = 6;
    pub const NAMES: [&'static str; 6] = ["dx", "dy", "dz", "rx", "ry", "rz"];
}
