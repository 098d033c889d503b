//! MuJoCo's own renderer, offscreen and headless (EGL; Mesa's software device on a machine
//! without a GPU), from any named camera or a free orbit camera, to RGB buffers and PNGs.

use crate::error::SimError;
use mujoco_rs::prelude::*;
use mujoco_rs::renderer::MjRenderer;
use nalgebra::{Matrix3, Vector3};
use std::path::Path;

/// An RGB image, rows top to bottom, 3 bytes per pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbImage {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

impl RgbImage {
    pub fn pixel(&self, x: usize, y: usize) -> [u8; 3] {
        let i = 3 * (y * self.width + x);
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }

    pub fn save_png(&self, path: &Path) -> Result<(), SimError> {
        write_png(path, self.width, self.height, &self.data, png::ColorType::Rgb)
    }

    pub fn to_png_bytes(&self) -> Vec<u8> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.width as u32, self.height as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header().expect("in-memory PNG header");
            w.write_image_data(&self.data).expect("in-memory PNG data");
        }
        out
    }
}

pub fn write_png(path: &Path, w: usize, h: usize, data: &[u8], color: png::ColorType) -> Result<(), SimError> {
    if let Some(dir) = path.parent() {
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir).map_err(|e| SimError::Render(format!("{}: {e}", dir.display())))?;
        }
    }
    let file = std::fs::File::create(path).map_err(|e| SimError::Render(format!("{}: {e}", path.display())))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w as u32, h as u32);
    enc.set_color(color);
    enc.set_depth(png::BitDepth::Eight);
    let mut wr = enc.write_header().map_err(|e| SimError::Render(e.to_string()))?;
    wr.write_image_data(data).map_err(|e| SimError::Render(e.to_string()))?;
    Ok(())
}

/// Which view to render.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum View {
    /// A camera of the model, by id.
    Fixed(usize),
    /// A free camera orbiting `lookat` (azimuth and elevation in degrees, distance in metres).
    Orbit { lookat: [f64; 3], azimuth: f64, elevation: f64, distance: f64 },
}

pub struct Renderer {
    inner: MjRenderer,
    pub width: usize,
    pub height: usize,
}

impl Renderer {
    pub fn new(model: &MjModel, width: usize, height: usize) -> Result<Self, SimError> {
        let inner = MjRenderer::builder()
            .width(width as u32)
            .height(height as u32)
            .num_visual_user_geom(64)
            .build(model)
            .map_err(|e| SimError::Render(format!("cannot start MuJoCo's offscreen renderer: {e:?}")))?;
        Ok(Self { inner, width, height })
    }

    pub fn set_view(&mut self, model: &MjModel, view: View) {
        let cam = match view {
            View::Fixed(id) => MjvCamera::new_fixed(id),
            View::Orbit { lookat, azimuth, elevation, distance } => {
                let mut c = MjvCamera::new_free(model);
                c.lookat = lookat;
                c.azimuth = azimuth;
                c.elevation = elevation;
                c.distance = distance;
                c
            }
        };
        self.inner.set_camera(cam);
    }

    /// Renders the current state of `data` (call after the physics is up to date).
    pub fn render<M: mujoco_rs::wrappers::mj_model::traits::ModelType>(&mut self, data: &mut MjData<M>) -> Result<RgbImage, SimError> {
        self.inner.sync_data(data).map_err(|e| SimError::Render(format!("{e:?}")))?;
        self.inner.render().map_err(|e| SimError::Render(format!("{e:?}")))?;
        let rgb = self.inner.rgb_flat().ok_or_else(|| SimError::Render("RGB rendering is off".into()))?;
        Ok(RgbImage { width: self.width, height: self.height, data: rgb.to_vec() })
    }

    pub fn inner_mut(&mut self) -> &mut MjRenderer {
        &mut self.inner
    }
}

/// Where a view's camera is and how it sees: enough to draw overlays (goal pose, object
/// frame, a planned gripper path) over a rendered image.
pub type CameraModel = dexdiff_core::camera::Pinhole;

/// The camera of `view` in the current state of `data` (after kinematics).
pub fn camera_of_view<M: mujoco_rs::wrappers::mj_model::traits::ModelType>(model: &MjModel, data: &MjData<M>, view: View) -> CameraModel {
    match view {
        View::Fixed(id) => {
            let ncam = model.ffi().ncam as usize;
            // SAFETY: cam_fovy has ncam entries for the lifetime of the model.
            let fovy = unsafe { crate::raw::view(model.ffi().cam_fovy, ncam, 1) }[id];
            CameraModel { pos: Vector3::from(data.cam_xpos()[id]), mat: Matrix3::from_row_slice(&data.cam_xmat()[id]), fovy_deg: fovy }
        }
        View::Orbit { lookat, azimuth, elevation, distance } => {
            // MuJoCo's free camera (mjv_updateCamera): forward from azimuth/elevation,
            // placed `distance` behind the look-at point, with world z as its up hint.
            let (az, el) = (azimuth.to_radians(), elevation.to_radians());
            let fwd = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
            let up = Vector3::new(-el.sin() * az.cos(), -el.sin() * az.sin(), el.cos());
            let right = fwd.cross(&up);
            let pos = Vector3::from(lookat) - distance * fwd;
            CameraModel { pos, mat: Matrix3::from_columns(&[right, up, -fwd]), fovy_deg: model.ffi().vis.global.fovy as f64 }
        }
    }
}

/// Pinhole model of a MuJoCo camera: where a world point lands in the image (pixels,
/// origin top-left), or None behind the camera.
pub fn project(cam_pos: &Vector3<f64>, cam_mat: &Matrix3<f64>, fovy_deg: f64, width: usize, height: usize, p: &Vector3<f64>) -> Option<(f64, f64)> {
    CameraModel { pos: *cam_pos, mat: *cam_mat, fovy_deg }.project(width, height, p)
}
