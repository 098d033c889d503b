//! The operational-space controller puts the gripper exactly where it is told, in free space.

use dexdiff_sim::world::GRIPPER_OPEN;
use dexdiff_sim::{scenarios, Env, EnvConfig, RobotSource};
use nalgebra::{Rotation3, Vector3};

fn env() -> Env {
    let spec = scenarios::load("basic").unwrap();
    Env::new(EnvConfig { spec, robot: RobotSource::Builtin }).unwrap()
}

/// Drives to a goal for 2 s of simulated time; returns (position error, orientation error,
/// peak |torque| / limit over the run).
fn settle(env: &mut Env, pos: Vector3<f64>, rot: nalgebra::Matrix3<f64>) -> (f64, f64, f64) {
    let spec = env.spec().clone();
    let actions = (2.0 * spec.control_hz).round() as usize;
    let mut peak: f64 = 0.0;
    for _ in 0..actions {
        let s = env.drive_to(pos, rot, GRIPPER_OPEN);
        assert!(!s.saturated, "torques saturated while tracking");
        let tau = env.arm_torques();
        for (i, t) in tau.iter().enumerate() {
            peak = peak.max(t.abs() / env.world.idx.torque_limits[i][1]);
        }
    }
    let tcp = env.tcp_pose();
    let goal_q = nalgebra::UnitQuaternion::from_matrix(&rot);
    ((tcp.pos - pos).norm(), tcp.rot.angle_to(&goal_q), peak)
}

#[test]
fn five_centimetre_steps_are_tracked_within_a_millimetre() {
    let mut env = env();
    for axis in 0..3 {
        for sign in [1.0, -1.0] {
            env.reset(0).unwrap();
            let start = env.tcp_pose();
            let rot = *start.rot.to_rotation_matrix().matrix();
            let mut d = Vector3::zeros();
            d[axis] = 0.05 * sign;
            let (pe, oe, peak) = settle(&mut env, start.pos + d, rot);
            assert!(pe < 1e-3, "axis {axis} sign {sign}: position error {pe:.5} m");
            assert!(oe < 0.01, "axis {axis} sign {sign}: orientation error {oe:.5} rad");
            assert!(peak < 1.0, "torque at its limit");
            assert_eq!(env.robot_contacts(), 0, "the move touched something");
        }
    }
}

#[test]
fn rotations_of_point_two_radians_are_tracked_within_a_hundredth() {
    let mut env = env();
    for axis in 0..3 {
        for sign in [1.0, -1.0] {
            env.reset(0).unwrap();
            let start = env.tcp_pose();
            let mut w = Vector3::zeros();
            w[axis] = 0.2 * sign;
            let rot = Rotation3::from_scaled_axis(w).matrix() * start.rot.to_rotation_matrix().matrix();
            let (pe, oe, _) = settle(&mut env, start.pos, rot);
            assert!(pe < 1e-3, "axis {axis}: position error {pe:.5} m");
            assert!(oe < 0.01, "axis {axis}: orientation error {oe:.5} rad");
        }
    }
}

#[test]
fn a_full_action_moves_three_centimetres() {
    // One action of +1 along x asks for 3 cm; the OSC gets there within the action's 0.5 s.
    let mut env = env();
    env.reset(0).unwrap();
    let p0 = env.tcp_pose().pos;
    env.step(&[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap();
    let moved = env.tcp_pose().pos - p0;
    assert!((moved.x - 0.03).abs() < 2e-3, "moved {moved:?}");
    assert!(moved.y.abs() < 2e-3 && moved.z.abs() < 2e-3, "moved {moved:?}");
}
