//! The pinhole model of a MuJoCo camera: where a world point lands in an image, and which
//! world point on a horizontal plane a pixel shows. The studio draws overlays with it and the
//! heuristic planner measures distances on the table with it.

use nalgebra::{Matrix3, Vector3};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pinhole {
    pub pos: Vector3<f64>,
    /// Columns: image right, image up, backwards (MuJoCo cameras look along their −z).
    pub mat: Matrix3<f64>,
    /// Vertical field of view, degrees.
    pub fovy_deg: f64,
}

/// Image-right and image-up axes of a camera at `pos` looking at `target`, world z up (what
/// the scene MJCF writes as the camera's `xyaxes`).
pub fn look_at_axes(pos: [f64; 3], target: [f64; 3]) -> (Vector3<f64>, Vector3<f64>) {
    let f = (Vector3::from(target) - Vector3::from(pos)).normalize();
    let right = f.cross(&Vector3::z()).normalize();
    let up = right.cross(&f);
    (right, up)
}

impl Pinhole {
    /// A camera at `pos` looking at `target` (world z up).
    pub fn look_at(pos: [f64; 3], target: [f64; 3], fovy_deg: f64) -> Self {
        let (right, up) = look_at_axes(pos, target);
        Self { pos: Vector3::from(pos), mat: Matrix3::from_columns(&[right, up, right.cross(&up)]), fovy_deg }
    }

    fn focal(&self, height: usize) -> f64 {
        (height as f64 / 2.0) / (self.fovy_deg.to_radians() / 2.0).tan()
    }

    /// Pixel coordinates (origin top-left) of world point `p` in a `width`×`height` image,
    /// None behind the camera.
    pub fn project(&self, width: usize, height: usize, p: &Vector3<f64>) -> Option<(f64, f64)> {
        let local = self.mat.transpose() * (p - self.pos);
        if local.z >= -1e-9 {
            return None;
        }
        let f = self.focal(height);
        Some((width as f64 / 2.0 + f * local.x / -local.z, height as f64 / 2.0 - f * local.y / -local.z))
    }

    /// The world point at height `z` that pixel (u, v) shows, None when the ray misses that
    /// plane in front of the camera.
    pub fn unproject_to_height(&self, width: usize, height: usize, u: f64, v: f64, z: f64) -> Option<Vector3<f64>> {
        let f = self.focal(height);
        let local = Vector3::new((u - width as f64 / 2.0) / f, -(v - height as f64 / 2.0) / f, -1.0);
        let dir = self.mat * local;
        if dir.z.abs() < 1e-12 {
            return None;
        }
        let t = (z - self.pos.z) / dir.z;
        (t > 0.0).then(|| self.pos + dir * t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_and_unprojection_invert_each_other() {
        let cam = Pinhole::look_at([1.5, 0.0, 0.9], [0.5, 0.0, 0.0], 45.0);
        // The look-at target is the image centre.
        let (u, v) = cam.project(224, 224, &Vector3::new(0.5, 0.0, 0.0)).unwrap();
        assert!((u - 112.0).abs() < 1e-9 && (v - 112.0).abs() < 1e-9);
        for p in [Vector3::new(0.6, 0.2, 0.02), Vector3::new(0.3, -0.3, 0.0), Vector3::new(0.9, 0.1, 0.0)] {
            let (u, v) = cam.project(320, 240, &p).unwrap();
            let q = cam.unproject_to_height(320, 240, u, v, p.z).unwrap();
            assert!((q - p).norm() < 1e-9, "{p} → ({u}, {v}) → {q}");
        }
        // World +y is image right for this camera (it looks back at the robot along −x).
        let (ul, _) = cam.project(224, 224, &Vector3::new(0.5, -0.2, 0.0)).unwrap();
        let (ur, _) = cam.project(224, 224, &Vector3::new(0.5, 0.2, 0.0)).unwrap();
        assert!(ur > ul);
        // Behind the camera: no pixel.
        assert!(cam.project(224, 224, &Vector3::new(3.0, 0.0, 1.5)).is_none());
    }
}
