//! The Rollout panel: scene, seed and controller; play / pause / step / reset; the MuJoCo
//! viewport with mouse orbit, pan and zoom and overlays; live plots; the final metrics; the
//! denoising inspector. View state only: changes go out as [`Command`]s.

use super::rollout::{ControllerChoice, RolloutCommand, RolloutRequest, RolloutSnapshot, ViewChoice};
use super::{Command, FileTarget};
use dexdiff_core::Pose;
use dexdiff_sim::render::CameraModel;
use egui::{Color32, Pos2, Rect, Sense, Stroke, Vec2};
use egui_plot::{Legend, Line, Plot, PlotPoints, VLine};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// The panel's persisted settings.
#[derive(Clone, Serialize, Deserialize)]
#[serde(default)]
pub struct RolloutPanel {
    pub request: RolloutRequest,
    pub use_target: bool,
    pub target_return: f64,
    pub view: ViewChoice,
    pub speed: f64,
    pub show_goal: bool,
    pub show_object_frame: bool,
    pub show_denoise_path: bool,
    /// Index into the denoising trace (0 = A^K, pure noise; last = A^0, the result).
    #[serde(skip)]
    pub denoise_index: Option<usize>,
    #[serde(skip)]
    texture: Option<(u64, egui::TextureHandle)>,
}

impl Default for RolloutPanel {
    fn default() -> Self {
        Self {
            request: RolloutRequest {
                scenario: "basic".into(),
                seed: 1,
                controller: ControllerChoice::Expert,
                checkpoint: None,
                target_return: None,
                plan: None,
            },
            use_target: false,
            target_return: 0.0,
            view: ViewChoice::Camera("front".into()),
            speed: 4.0,
            show_goal: true,
            show_object_frame: true,
            show_denoise_path: true,
            denoise_index: None,
            texture: None,
        }
    }
}

impl RolloutPanel {
    /// The request the form describes.
    pub fn current_request(&self) -> RolloutRequest {
        let mut r = self.request.clone();
        r.target_return = (self.use_target && r.controller == ControllerChoice::Policy).then_some(self.target_return);
        r
    }

    pub fn ui(&mut self, ui: &mut egui::Ui, snap: &RolloutSnapshot, cmds: &mut Vec<Command>) {
        self.controls(ui, snap, cmds);
        ui.separator();
        if let Some(e) = &snap.error {
            ui.colored_label(Color32::from_rgb(220, 80, 60), format!("Error: {e}"));
        }
        if let Some(b) = &snap.busy {
            ui.horizontal(|ui| {
                ui.spinner();
                ui.label(b);
            });
        }
        if snap.loaded.is_none() {
            ui.label("Pick a scene, a seed and a controller, then press Load (Ctrl+L).");
            return;
        }
        let avail = ui.available_size();
        let plots_w = (avail.x * 0.36).clamp(260.0, 520.0);
        ui.horizontal_top(|ui| {
            ui.vertical(|ui| {
                ui.set_width((avail.x - plots_w - 16.0).max(200.0));
                self.viewport(ui, snap, cmds);
                ui.weak("Left-drag orbits, right-drag pans, the wheel zooms (free camera).");
                self.metrics(ui, snap);
            });
            ui.vertical(|ui| {
                ui.set_width(plots_w);
                self.plots(ui, snap);
            });
        });
        if snap.denoise.is_some() {
            ui.separator();
            self.denoise_inspector(ui, snap);
        }
    }

    fn controls(&mut self, ui: &mut egui::Ui, snap: &RolloutSnapshot, cmds: &mut Vec<Command>) {
        ui.horizontal_wrapped(|ui| {
            let label = ui.label("Scene").id;
            egui::ComboBox::from_id_salt("rollout-scene")
                .selected_text(&self.request.scenario)
                .show_ui(ui, |ui| {
                    for n in dexdiff_sim::scenarios::names() {
                        ui.selectable_value(&mut self.request.scenario, n.to_string(), n);
                    }
                })
                .response
                .labelled_by(label);
            if ui.button("Spec file…").on_hover_text("Open a scenario spec (TOML)").clicked() {
                cmds.push(Command::PickFile(FileTarget::RolloutSpec));
            }
            let label = ui.label("Seed").id;
            ui.add(egui::DragValue::new(&mut self.request.seed).range(0..=u64::MAX / 2)).labelled_by(label);
            let label = ui.label("Controller").id;
            egui::ComboBox::from_id_salt("rollout-controller")
                .selected_text(self.request.controller.label())
                .show_ui(ui, |ui| {
                    for c in ControllerChoice::ALL {
                        ui.selectable_value(&mut self.request.controller, c, c.label());
                    }
                })
                .response
                .labelled_by(label);
            if self.request.controller == ControllerChoice::Policy {
                let mut path = self.request.checkpoint.as_ref().map(|p| p.display().to_string()).unwrap_or_default();
                let label = ui.label("Checkpoint").id;
                if ui.add(egui::TextEdit::singleline(&mut path).hint_text("runs/basic-gcad").desired_width(180.0)).labelled_by(label).changed() {
                    self.request.checkpoint = (!path.is_empty()).then(|| path.into());
                }
                if ui.button("Checkpoint…").clicked() {
                    cmds.push(Command::PickFolder(FileTarget::RolloutCheckpoint));
                }
                let label = ui.checkbox(&mut self.use_target, "target return").id;
                ui.add_enabled(self.use_target, egui::DragValue::new(&mut self.target_return).speed(0.05)).labelled_by(label);
            }
            let mut plan = self.request.plan.clone().unwrap_or_default();
            let label = ui.label("Plan").id;
            if ui.add(egui::TextEdit::singleline(&mut plan).hint_text("scene's optimal").desired_width(150.0)).labelled_by(label).changed() {
                self.request.plan = (!plan.trim().is_empty()).then(|| plan.trim().to_string());
            }
            if ui.button("Load").on_hover_text("Ctrl+L").clicked() {
                cmds.push(Command::Rollout(RolloutCommand::Load(self.current_request())));
            }
        });
        ui.horizontal_wrapped(|ui| {
            let loaded = snap.loaded.is_some();
            let finished = snap.episode.is_some();
            if snap.playing {
                if ui.button("Pause").on_hover_text("Space").clicked() {
                    cmds.push(Command::Rollout(RolloutCommand::Pause));
                }
            } else if ui.add_enabled(loaded && !finished, egui::Button::new("Play")).on_hover_text("Space").clicked() {
                cmds.push(Command::Rollout(RolloutCommand::Play));
            }
            if ui.add_enabled(loaded && !finished, egui::Button::new("Step")).on_hover_text("N").clicked() {
                cmds.push(Command::Rollout(RolloutCommand::Step));
            }
            if ui.add_enabled(loaded, egui::Button::new("Reset")).on_hover_text("R").clicked() {
                cmds.push(Command::Rollout(RolloutCommand::Reset));
            }
            if ui.add(egui::Slider::new(&mut self.speed, 0.5..=60.0).logarithmic(true).text("actions/s")).changed() {
                cmds.push(Command::Rollout(RolloutCommand::Speed(self.speed)));
            }
            ui.separator();
            let label = ui.label("View").id;
            let current = match &self.view {
                ViewChoice::Camera(n) => n.clone(),
                ViewChoice::Free { .. } => "free (drag to orbit)".into(),
            };
            egui::ComboBox::from_id_salt("rollout-view")
                .selected_text(current)
                .show_ui(ui, |ui| {
                    let mut names = snap.cameras.clone();
                    if names.is_empty() {
                        names.push("front".into());
                    }
                    for n in names {
                        if ui.selectable_label(self.view == ViewChoice::Camera(n.clone()), &n).clicked() {
                            self.view = ViewChoice::Camera(n);
                            cmds.push(Command::Rollout(RolloutCommand::View(self.view.clone())));
                        }
                    }
                    if ui.selectable_label(matches!(self.view, ViewChoice::Free { .. }), "free").clicked() {
                        self.view = ViewChoice::default_free();
                        cmds.push(Command::Rollout(RolloutCommand::View(self.view.clone())));
                    }
                })
                .response
                .labelled_by(label);
            ui.checkbox(&mut self.show_goal, "goal pose");
            ui.checkbox(&mut self.show_object_frame, "object frame");
        });
    }

    fn viewport(&mut self, ui: &mut egui::Ui, snap: &RolloutSnapshot, cmds: &mut Vec<Command>) {
        let Some(frame) = &snap.frame else { return };
        if self.texture.as_ref().map(|t| t.0) != Some(snap.frame_id) {
            let img = super::color_image(frame);
            match &mut self.texture {
                Some((id, tex)) => {
                    tex.set(img, egui::TextureOptions::LINEAR);
                    *id = snap.frame_id;
                }
                None => self.texture = Some((snap.frame_id, ui.ctx().load_texture("mujoco-viewport", img, egui::TextureOptions::LINEAR))),
            }
        }
        let aspect = frame.height as f32 / frame.width as f32;
        let w = ui.available_width();
        let size = Vec2::new(w, (w * aspect).min(ui.available_height() * 0.8).max(120.0));
        let size = Vec2::new(size.y / aspect, size.y);
        let (rect, resp) = ui.allocate_exact_size(size, Sense::click_and_drag());
        if let Some((_, tex)) = &self.texture {
            ui.painter().image(tex.id(), rect, Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0)), Color32::WHITE);
        }
        // Mouse: left-drag orbits, right/middle-drag pans, wheel zooms (switching to the free camera).
        let drag = resp.drag_delta();
        let scroll = if resp.hovered() { ui.input(|i| i.smooth_scroll_delta.y) } else { 0.0 };
        if drag != Vec2::ZERO || scroll != 0.0 {
            let mut view = match &self.view {
                ViewChoice::Free { .. } => self.view.clone(),
                // Start the free camera where the fixed one is, roughly.
                ViewChoice::Camera(_) => snap.camera.map(free_from_camera).unwrap_or_else(ViewChoice::default_free),
            };
            if let ViewChoice::Free { lookat, azimuth, elevation, distance } = &mut view {
                if resp.dragged_by(egui::PointerButton::Primary) {
                    *azimuth -= drag.x as f64 * 0.4;
                    *elevation = (*elevation - drag.y as f64 * 0.4).clamp(-89.0, 89.0);
                } else if resp.dragged_by(egui::PointerButton::Secondary) || resp.dragged_by(egui::PointerButton::Middle) {
                    if let Some(cam) = snap.camera {
                        let k = *distance * 0.0015;
                        let right = cam.mat.column(0).into_owned();
                        let up = cam.mat.column(1).into_owned();
                        let d = -right * drag.x as f64 * k + up * drag.y as f64 * k;
                        for i in 0..3 {
                            lookat[i] += d[i];
                        }
                    }
                }
                if scroll != 0.0 {
                    *distance = (*distance * (1.0 - scroll as f64 * 0.002)).clamp(0.2, 10.0);
                }
            }
            self.view = view.clone();
            cmds.push(Command::Rollout(RolloutCommand::View(view)));
        }
        // Overlays, projected with the same camera model the renderer used.
        if let Some(cam) = &snap.camera {
            let painter = ui.painter_at(rect);
            let to_screen = |p: &Vector3<f64>| -> Option<Pos2> {
                let (u, v) = cam.project(frame.width, frame.height, p)?;
                Some(Pos2::new(rect.left() + (u as f32) * rect.width() / frame.width as f32, rect.top() + (v as f32) * rect.height() / frame.height as f32))
            };
            if self.show_object_frame {
                if let Some(o) = &snap.object {
                    draw_frame(&painter, &to_screen, o, 0.08, 2.0);
                }
            }
            if self.show_goal {
                if let Some(g) = &snap.goal {
                    draw_frame(&painter, &to_screen, g, 0.06, 3.0);
                    if let Some(c) = to_screen(&g.pos) {
                        painter.circle_stroke(c, 6.0, Stroke::new(2.0, Color32::YELLOW));
                        painter.text(c + Vec2::new(8.0, -8.0), egui::Align2::LEFT_BOTTOM, "goal", egui::FontId::proportional(12.0), Color32::YELLOW);
                    }
                }
            }
            if self.show_denoise_path {
                if let Some(d) = &snap.denoise {
                    let k = self.denoise_index.unwrap_or(d.iterations.len().saturating_sub(1)).min(d.iterations.len().saturating_sub(1));
                    let pts: Vec<Pos2> = d.path(k).iter().filter_map(|p| to_screen(&Vector3::from(*p))).collect();
                    let t = k as f32 / (d.iterations.len().max(2) - 1) as f32;
                    let col = Color32::from_rgb((255.0 * (1.0 - t)) as u8, (120.0 + 135.0 * t) as u8, 255);
                    painter.add(egui::Shape::line(pts.clone(), Stroke::new(2.5, col)));
                    for p in pts {
                        painter.circle_filled(p, 2.5, col);
                    }
                }
            }
        }
    }

    fn metrics(&self, ui: &mut egui::Ui, snap: &RolloutSnapshot) {
        ui.horizontal_wrapped(|ui| {
            ui.label(format!("{} · seed {} · plan {}", snap.scenario, snap.loaded.as_ref().map(|r| r.seed).unwrap_or(0), snap.plan));
            ui.separator();
            ui.label(format!("step {}/{}", snap.step, snap.horizon));
            if let Some(d) = snap.distance.last() {
                ui.label(format!("D {d:.3}"));
            }
            ui.label(format!("return {:.3}", snap.rewards.iter().sum::<f64>()));
        });
        if let Some(e) = &snap.episode {
            let (txt, col) = if e.success { ("SUCCESS", Color32::from_rgb(60, 180, 90)) } else { ("FAILURE", Color32::from_rgb(220, 80, 60)) };
            ui.horizontal_wrapped(|ui| {
                ui.colored_label(col, egui::RichText::new(txt).strong());
                ui.label(format!(
                    "success={} · D {:.3} (ΔT {:.3} m, ΔR {:.3} rad) · lift {:.3} m · both fingers {} · tilt {:.1}° · return {:.3}",
                    e.success,
                    e.distance_error,
                    e.pos_error,
                    e.rot_error,
                    e.lift_height,
                    e.both_fingers,
                    e.object_tilt.to_degrees(),
                    e.episode_return
                ));
            });
        }
    }

    fn plots(&self, ui: &mut egui::Ui, snap: &RolloutSnapshot) {
        let h = ((ui.available_height() - 60.0) / 3.0).clamp(90.0, 220.0);
        let series = |v: &[f64]| PlotPoints::from_iter(v.iter().enumerate().map(|(i, &y)| [i as f64, y]));
        ui.label("Reward per action");
        Plot::new("plot-reward").height(h).allow_scroll(false).show(ui, |p| {
            p.line(Line::new("reward", series(&snap.rewards)));
        });
        ui.label("Return-to-go");
        Plot::new("plot-rtg").height(h).allow_scroll(false).legend(Legend::default()).show(ui, |p| {
            if !snap.rtg.is_empty() {
                p.line(Line::new("conditioning", series(&snap.rtg)));
            }
            if let Some(r) = snap.realized_rtg() {
                p.line(Line::new("realized", series(&r)));
            }
            if let Some(t) = snap.target_return {
                p.hline(egui_plot::HLine::new("target", t));
            }
        });
        ui.label("Distance error D");
        Plot::new("plot-distance").height(h).allow_scroll(false).show(ui, |p| {
            p.line(Line::new("D", series(&snap.distance)));
            p.vline(VLine::new("now", snap.step as f64));
        });
    }

    fn denoise_inspector(&mut self, ui: &mut egui::Ui, snap: &RolloutSnapshot) {
        let Some(d) = &snap.denoise else { return };
        let n = d.iterations.len();
        let mut i = self.denoise_index.unwrap_or(n - 1).min(n - 1);
        ui.horizontal(|ui| {
            ui.strong("Denoising inspector");
            ui.label(format!("chunk sampled at step {}", d.step));
            let label = format!("k = {}", d.iterations[i].0);
            ui.add(egui::Slider::new(&mut i, 0..=n - 1).show_value(false).text(label));
            if ui.button("result (k = 0)").clicked() {
                i = n - 1;
            }
            ui.checkbox(&mut self.show_denoise_path, "gripper path in viewport");
        });
        self.denoise_index = Some(i);
        let chunk = &d.iterations[i].1;
        let names = ["dx", "dy", "dz", "rx", "ry", "rz"];
        Plot::new("plot-denoise").height(160.0).legend(Legend::default()).include_y(-1.0).include_y(1.0).allow_scroll(false).show(ui, |p| {
            for (j, name) in names.iter().enumerate() {
                let pts = PlotPoints::from_iter(chunk.iter().enumerate().filter_map(|(t, a)| a.get(j).map(|v| [t as f64, *v])));
                p.line(Line::new(*name, pts));
            }
            p.vline(VLine::new("executed from", d.first_executed as f64));
            p.vline(VLine::new("executed to", (d.first_executed + d.executed) as f64 - 1.0));
        });
    }
}

/// Draws a pose's axes (x red, y green, z blue).
fn draw_frame(painter: &egui::Painter, to_screen: &dyn Fn(&Vector3<f64>) -> Option<Pos2>, pose: &Pose, len: f64, width: f32) {
    let Some(o) = to_screen(&pose.pos) else {
        return;
    };
    let r = pose.rot.to_rotation_matrix();
    for (k, col) in [Color32::from_rgb(230, 60, 60), Color32::from_rgb(60, 200, 60), Color32::from_rgb(70, 110, 255)].into_iter().enumerate() {
        let tip = pose.pos + r.matrix().column(k) * len;
        if let Some(t) = to_screen(&tip) {
            painter.line_segment([o, t], Stroke::new(width, col));
        }
    }
}

/// A free camera close to a fixed one: the same position and viewing direction.
fn free_from_camera(cam: CameraModel) -> ViewChoice {
    let fwd = -cam.mat.column(2).into_owned();
    let distance = 1.2;
    let lookat = cam.pos + fwd * distance;
    let azimuth = fwd.y.atan2(fwd.x).to_degrees();
    let elevation = fwd.z.clamp(-1.0, 1.0).asin().to_degrees();
    ViewChoice::Free { lookat: [lookat.x, lookat.y, lookat.z], azimuth, elevation, distance }
}
