//! The one place that turns a plan direction into a world axis. Directions are as seen in
//! the front camera's image: left/right of the image, front = towards the camera,
//! back = away from it; the axis is the horizontal projection of the camera's own axes.

use dexdiff_core::scenario::CameraSpec;
use dexdiff_core::Direction;
use nalgebra::Vector3;

pub fn world_axis(camera: &CameraSpec, dir: Direction) -> Vector3<f64> {
    let f = Vector3::from(camera.target) - Vector3::from(camera.pos);
    let forward_h = Vector3::new(f.x, f.y, 0.0).normalize();
    let right = forward_h.cross(&Vector3::z());
    match dir {
        Direction::Right => right,
        Direction::Left => -right,
        Direction::Front => -forward_h,
        Direction::Back => forward_h,
    }
}

/// The direction whose world axis is closest to a horizontal world vector.
pub fn nearest_direction(camera: &CameraSpec, v: &Vector3<f64>) -> Direction {
    let h = Vector3::new(v.x, v.y, 0.0);
    *Direction::ALL.iter().max_by(|a, b| world_axis(camera, **a).dot(&h).total_cmp(&world_axis(camera, **b).dot(&h))).unwrap()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam() -> CameraSpec {
        // Across the table, looking back at the robot (along -x).
        CameraSpec { name: "front".into(), pos: [1.5, 0.0, 0.9], target: [0.5, 0.0, 0.0], fovy: 45.0 }
    }

    #[test]
    fn directions_follow_the_image_of_a_camera_facing_the_robot() {
        let c = cam();
        assert!((world_axis(&c, Direction::Right) - Vector3::y()).norm() < 1e-12);
        assert!((world_axis(&c, Direction::Left) + Vector3::y()).norm() < 1e-12);
        assert!((world_axis(&c, Direction::Front) - Vector3::x()).norm() < 1e-12);
        assert!((world_axis(&c, Direction::Back) + Vector3::x()).norm() < 1e-12);
        for d in Direction::ALL {
            assert_eq!(nearest_direction(&c, &world_axis(&c, d)), d);
        }
    }
}
