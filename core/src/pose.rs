//! Rigid poses (position + unit quaternion) with the conventions used everywhere:
//! quaternions are stored w, x, y, z (MuJoCo's order) and kept with w >= 0.

use nalgebra::{Isometry3, Matrix3, Quaternion, Rotation3, Translation3, UnitQuaternion, Vector3};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub pos: Vector3<f64>,
    pub rot: UnitQuaternion<f64>,
}

impl Pose {
    pub fn identity() -> Self {
        Self { pos: Vector3::zeros(), rot: UnitQuaternion::identity() }
    }

    pub fn new(pos: Vector3<f64>, rot: UnitQuaternion<f64>) -> Self {
        Self { pos, rot }
    }

    /// From a MuJoCo position and a w, x, y, z quaternion.
    pub fn from_mj(pos: &[f64; 3], quat: &[f64; 4]) -> Self {
        let q = Quaternion::new(quat[0], quat[1], quat[2], quat[3]);
        Self { pos: Vector3::from(*pos), rot: UnitQuaternion::from_quaternion(q) }
    }

    /// From a position and a row-major 3x3 rotation matrix (MuJoCo's `xmat` layout).
    pub fn from_mat(pos: &[f64; 3], mat: &[f64; 9]) -> Self {
        let m = Matrix3::from_row_slice(mat);
        let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m));
        Self { pos: Vector3::from(*pos), rot }
    }

    pub fn from_axes(pos: Vector3<f64>, x: Vector3<f64>, y: Vector3<f64>, z: Vector3<f64>) -> Self {
        let m = Matrix3::from_columns(&[x, y, z]);
        let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m));
        Self { pos, rot }
    }

    pub fn iso(&self) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::from(self.pos), self.rot)
    }

    pub fn inverse(&self) -> Self {
        let inv = self.iso().inverse();
        Self { pos: inv.translation.vector, rot: inv.rotation }
    }

    /// `self * other`: `other` expressed in `self`'s frame, taken to the world.
    pub fn compose(&self, other: &Pose) -> Self {
        let c = self.iso() * other.iso();
        Self { pos: c.translation.vector, rot: c.rotation }
    }

    /// This pose expressed in the frame `frame`.
    pub fn relative_to(&self, frame: &Pose) -> Self {
        frame.inverse().compose(self)
    }

    pub fn transform_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rot * p + self.pos
    }

    pub fn axis(&self, i: usize) -> Vector3<f64> {
        self.rot.to_rotation_matrix().matrix().column(i).into_owned()
    }

    /// w, x, y, z with w >= 0 (q and -q are the same rotation; one sign keeps data smooth).
    pub fn quat_wxyz(&self) -> [f64; 4] {
        let q = self.rot.quaternion();
        let s = if q.w < 0.0 { -1.0 } else { 1.0 };
        [s * q.w, s * q.i, s * q.j, s * q.k]
    }

    /// The 7 numbers pos (3) + quat wxyz (4).
    pub fn to_array(&self) -> [f64; 7] {
        let q = self.quat_wxyz();
        [self.pos.x, self.pos.y, self.pos.z, q[0], q[1], q[2], q[3]]
    }

    /// The 9 numbers pos (3) + the rotation's first two columns (6): a continuous encoding
    /// (quaternions flip sign wherever w crosses 0, which a fingers-down gripper does all the
    /// time), used for observations.
    pub fn to_pos_rot6d(&self) -> [f64; 9] {
        let r = self.rot.to_rotation_matrix();
        let m = r.matrix();
        [self.pos.x, self.pos.y, self.pos.z, m[(0, 0)], m[(1, 0)], m[(2, 0)], m[(0, 1)], m[(1, 1)], m[(2, 1)]]
    }

    /// Inverse of [`Pose::to_pos_rot6d`] (re-orthonormalizes the two columns).
    pub fn from_pos_rot6d(a: &[f64]) -> Self {
        let x = Vector3::new(a[3], a[4], a[5]).normalize();
        let y0 = Vector3::new(a[6], a[7], a[8]);
        let y = (y0 - x * x.dot(&y0)).normalize();
        Self::from_axes(Vector3::new(a[0], a[1], a[2]), x, y, x.cross(&y))
    }

    pub fn from_array(a: &[f64]) -> Self {
        Self::from_mj(&[a[0], a[1], a[2]], &[a[3], a[4], a[5], a[6]])
    }
}

/// Rotation angle in radians between two orientations, in [0, pi].
pub fn rotation_angle(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    a.angle_to(b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_pose_round_trips() {
        let a = Pose::new(Vector3::new(0.3, -0.2, 0.1), UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3));
        let b = Pose::new(Vector3::new(0.5, 0.1, 0.0), UnitQuaternion::from_euler_angles(-0.4, 0.0, 1.0));
        let rel = b.relative_to(&a);
        let back = a.compose(&rel);
        assert!((back.pos - b.pos).norm() < 1e-12);
        assert!(back.rot.angle_to(&b.rot) < 1e-12);
    }

    #[test]
    fn the_rot6d_encoding_round_trips_and_is_continuous_where_quaternions_flip() {
        let p = Pose::new(Vector3::new(0.1, 0.2, 0.3), UnitQuaternion::from_euler_angles(3.1, 0.2, -0.4));
        let back = Pose::from_pos_rot6d(&p.to_pos_rot6d());
        assert!((back.pos - p.pos).norm() < 1e-12 && back.rot.angle_to(&p.rot) < 1e-9);
        // Fingers down: a half turn about x, with a small yaw either way. The quaternion's
        // canonical sign flips between the two; the 6-D encoding barely moves.
        let a = Pose::new(Vector3::zeros(), UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.01));
        let b = Pose::new(Vector3::zeros(), UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, -0.01));
        let d6: f64 = a.to_pos_rot6d().iter().zip(b.to_pos_rot6d()).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
        assert!(d6 < 0.03, "{d6}");
    }

    #[test]
    fn quaternion_sign_is_canonical() {
        let p = Pose::from_mj(&[0.0; 3], &[-0.5, 0.5, 0.5, 0.5]);
        let q = p.quat_wxyz();
        assert!(q[0] >= 0.0);
        assert!((q[0] - 0.5).abs() < 1e-12 && (q[1] + 0.5).abs() < 1e-12);
    }
}
