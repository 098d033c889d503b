//! The Plans panel: what the planners say about a scene image, beside its label; the goal
//! grasp pose drawn over the image when the scene is known; the return-to-go the plan means
//! for the policy (a preview rollout beside the dataset's successful and failed episodes of
//! the same strategy); and a batch view of disagreements over a corpus (run as the
//! `eval-planner` job), each openable and sendable to the Annotate panel.

use super::Command;
use crate::jobs::planner::{EvalPlannerReport, PlannerRecord};
use dexdiff_core::PlanTuple;
use egui::{Color32, Pos2, Stroke, Vec2};
use egui_plot::{Legend, Line, Plot, PlotPoints};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default)]
pub struct PlansSettings {
    pub corpus: String,
    pub prompt: String,
    /// The dataset whose episodes give the return-to-go curves of a strategy.
    pub dataset: String,
    /// An image file and the scene it shows (for files outside a corpus).
    pub file: String,
    pub file_scene: String,
    /// A policy run for the return-to-go preview (empty: the scripted expert).
    pub checkpoint: String,
    /// The vision-language planner's checkpoint (empty: the one that ships).
    pub vlm_checkpoint: String,
}

impl Default for PlansSettings {
    fn default() -> Self {
        Self {
            corpus: "corpus/sim".into(),
            prompt: "How to grasp the book?".into(),
            dataset: "data/basic".into(),
            file: String::new(),
            file_scene: "basic".into(),
            checkpoint: String::new(),
            vlm_checkpoint: String::new(),
        }
    }
}

/// One planner's answer.
#[derive(Debug, Clone)]
pub struct PlannerAnswer {
    pub planner: String,
    pub sentence: String,
    /// The parsed tuple, or the parser's (or the planner's) reason.
    pub tuple: Result<Option<PlanTuple>, String>,
    pub ms: f64,
}

/// The image being looked at and what is known about it.
#[derive(Clone)]
pub struct PlanImage {
    pub path: PathBuf,
    pub scene: Option<String>,
    /// The scene's full spec (camera, table) when known: a built-in scene's, or a randomized
    /// layout's own from its corpus record.
    pub spec: Option<Arc<dexdiff_core::ScenarioSpec>>,
    pub seed: Option<u64>,
    pub label: Option<String>,
    /// The label's prompt (it names the object the image shows).
    pub prompt: Option<String>,
    pub corpus_id: Option<i64>,
    pub rgb: Arc<(usize, usize, Vec<u8>)>,
}

#[derive(Default)]
pub struct PlansPanel {
    pub image: Option<PlanImage>,
    pub answers: Arc<Mutex<Vec<PlannerAnswer>>>,
    pub running: Arc<Mutex<bool>>,
    pub message: Option<String>,
    /// The goal grasp pose and object centre in pixels, for the chosen plan.
    overlay: Option<(Option<(f64, f64)>, Option<(f64, f64)>)>,
    /// (success, return-to-go curve) of the dataset's episodes of the chosen strategy.
    pub dataset_curves: Vec<(bool, Vec<f64>)>,
    pub preview_rtg: Option<Vec<f64>>,
    pub target_return: Option<f64>,
    /// The target return the previewed policy checkpoint was given.
    pub policy_target: Option<f64>,
    /// The latest batch report of each planner, and which one the table shows.
    pub batches: std::collections::BTreeMap<String, EvalPlannerReport>,
    pub batch_planner: String,
    /// Compare the shown planner with the other planner's batch instead of with the labels.
    pub versus_other: bool,
    pub batch_job: Option<(usize, String)>,
    pub sort_by: usize,
    texture: Option<(PathBuf, egui::TextureHandle)>,
    /// The chosen plan's explanation, for the image at the path.
    explained: super::background::Background<(PathBuf, Explanation)>,
}

fn load_rgb(path: &std::path::Path) -> Result<Arc<(usize, usize, Vec<u8>)>, String> {
    let img = image::open(path).map_err(|e| format!("{}: {e}", path.display()))?.to_rgb8();
    Ok(Arc::new((img.width() as usize, img.height() as usize, img.into_raw())))
}

impl PlansPanel {
    /// Opens image `id` of the corpus (its scene and label come with it).
    pub fn open_corpus_image(&mut self, settings: &PlansSettings, id: i64) -> Result<(), String> {
        let c = dexdiff_annotate::Corpus::open(std::path::Path::new(&settings.corpus)).map_err(|e| e.to_string())?;
        let row = c.image(id).map_err(|e| e.to_string())?.ok_or_else(|| format!("no image {id} in {}", settings.corpus))?;
        let scene: serde_json::Value = serde_json::from_str(row.scene.as_deref().unwrap_or("{}")).unwrap_or_default();
        let current = c.current_label(id).map_err(|e| e.to_string())?;
        let label = current.as_ref().and_then(|a| a.label.tuple()).map(|t| t.to_string());
        let prompt = current.map(|a| a.label.prompt).filter(|p| !p.trim().is_empty());
        let path = c.image_path(&row);
        let spec = crate::jobs::planner::spec_of_record(&scene, &mut Default::default()).ok().map(Arc::new);
        self.image = Some(PlanImage {
            rgb: load_rgb(&path)?,
            path,
            spec,
            scene: scene["scene"].as_str().map(String::from),
            seed: scene["seed"].as_u64(),
            label,
            prompt,
            corpus_id: Some(id),
        });
        self.answers.lock().unwrap().clear();
        self.overlay = None;
        Ok(())
    }

    /// The Rollout panel's current image, when it shows a scene's front camera.
    pub fn open_rollout(&mut self, snap: &super::rollout::RolloutSnapshot) -> Result<(), String> {
        let req = snap.loaded.as_ref().ok_or("no rollout is loaded")?;
        let frame = snap.frame.as_ref().ok_or("the rollout has no image yet")?;
        // The heuristic reads the table through the scene's front camera: the view must be it.
        let spec = dexdiff_sim::scenarios::load(&req.scenario).map_err(|e| e.to_string())?;
        let (front, _) = crate::jobs::planner::scene_camera(&spec, "front").map_err(|e| e.to_string())?;
        let cam = snap.camera.ok_or("the rollout has no camera")?;
        if (cam.pos - front.pos).norm() > 1e-6 || (cam.mat - front.mat).norm() > 1e-4 {
            return Err("switch the Rollout viewport to the front camera first".into());
        }
        self.image = Some(PlanImage {
            spec: Some(Arc::new(spec)),
            path: PathBuf::from(format!("rollout:{}:{}:step{}", snap.scenario, req.seed, snap.step)),
            scene: Some(snap.scenario.clone()),
            seed: (snap.step == 0).then_some(req.seed),
            label: Some(snap.plan.clone()),
            prompt: None,
            corpus_id: None,
            rgb: Arc::new((frame.width, frame.height, frame.data.clone())),
        });
        self.answers.lock().unwrap().clear();
        self.overlay = None;
        Ok(())
    }

    pub fn open_file(&mut self, settings: &PlansSettings) -> Result<(), String> {
        let path = PathBuf::from(&settings.file);
        let spec = dexdiff_sim::scenarios::load(&settings.file_scene).ok().map(Arc::new);
        self.image = Some(PlanImage {
            rgb: load_rgb(&path)?,
            path,
            spec,
            scene: Some(settings.file_scene.clone()),
            seed: None,
            label: None,
            prompt: None,
            corpus_id: None,
        });
        self.answers.lock().unwrap().clear();
        self.overlay = None;
        Ok(())
    }

    /// Runs every planner on the image, on a worker thread.
    pub fn run_planners(&mut self, settings: &PlansSettings, ctx: &egui::Context) {
        let Some(img) = self.image.clone() else { return };
        let (answers, running, prompt, ctx) = (self.answers.clone(), self.running.clone(), settings.prompt.clone(), ctx.clone());
        let vlm_checkpoint = (!settings.vlm_checkpoint.trim().is_empty()).then(|| PathBuf::from(settings.vlm_checkpoint.trim()));
        *running.lock().unwrap() = true;
        answers.lock().unwrap().clear();
        std::thread::spawn(move || {
            use crate::jobs::planner::ImagePlanner;
            let object = dexdiff_planner::heuristic::object_of_prompt(&prompt);
            let answer = |name: &str| -> PlannerAnswer {
                let t0 = std::time::Instant::now();
                let failed = |e: String| PlannerAnswer { planner: name.into(), sentence: String::new(), tuple: Err(e), ms: t0.elapsed().as_secs_f64() * 1e3 };
                let Some(object) = &object else { return failed(format!("the prompt '{prompt}' names no object (ask 'How to grasp the book?')")) };
                let planner = match ImagePlanner::load(name, vlm_checkpoint.as_deref()) {
                    Ok(p) => p,
                    Err(e) => return failed(format!("{e:#}")),
                };
                match planner.plan(img.spec.as_deref(), "front", img.rgb.0, img.rgb.1, &img.rgb.2, object) {
                    Ok(o) => PlannerAnswer {
                        planner: name.into(),
                        tuple: match o.rejected {
                            Some(r) => Err(format!("rejected by the parser: {r}")),
                            None => Ok(o.plan),
                        },
                        sentence: o.sentence,
                        ms: o.ms,
                    },
                    Err(e) => failed(format!("{e:#}")),
                }
            };
            let (vlm, heuristic) = (answer("vlm"), answer("heuristic"));
            *answers.lock().unwrap() = vec![vlm, heuristic];
            *running.lock().unwrap() = false;
            ctx.request_repaint();
        });
    }

    /// Starts working out the goal pose, the return-to-go curves and the preview rollout of
    /// `plan` on a worker thread (a rollout takes seconds; the window keeps drawing).
    fn explain(&mut self, settings: &PlansSettings, plan: &PlanTuple, ctx: &egui::Context) {
        let Some(img) = self.image.clone() else { return };
        self.overlay = None;
        self.preview_rtg = None;
        self.dataset_curves.clear();
        self.target_return = None;
        self.policy_target = None;
        let (settings, plan) = (settings.clone(), plan.clone());
        self.explained.start(ctx, move || {
            let e = explanation(&img, &settings, &plan);
            (img.path.clone(), e)
        });
    }

    /// True while a plan's preview is being worked out.
    pub fn explaining(&self) -> bool {
        self.explained.running()
    }

    /// Takes a finished explanation, if it is of the image still shown.
    fn take_explanation(&mut self) {
        let Some((path, e)) = self.explained.take() else { return };
        if self.image.as_ref().map(|i| &i.path) != Some(&path) {
            return;
        }
        self.overlay = e.overlay;
        self.preview_rtg = e.preview_rtg;
        self.policy_target = e.policy_target;
        self.dataset_curves = e.dataset_curves;
        self.target_return = e.target_return;
        if !e.messages.is_empty() {
            self.message = Some(e.messages.join("; "));
        }
    }

    pub fn ui(
        &mut self,
        ui: &mut egui::Ui,
        settings: &mut PlansSettings,
        runner: &super::job_runner::JobRunner,
        snap: &super::rollout::RolloutSnapshot,
        cmds: &mut Vec<Command>,
    ) {
        self.take_explanation();
        // The batch job's report, once it is done.
        if let Some((id, planner)) = self.batch_job.clone() {
            if let Some(out) = runner.get(id).and_then(|j| j.output()) {
                if let Ok(r) = serde_json::from_value(out.report) {
                    self.batches.insert(planner.clone(), r);
                    self.batch_planner = planner;
                }
                self.batch_job = None;
            }
        }
        ui.horizontal_wrapped(|ui| {
            let l = ui.label("Corpus").id;
            ui.add(egui::TextEdit::singleline(&mut settings.corpus).desired_width(160.0)).labelled_by(l);
            let l = ui.label("Image id").id;
            let mut id = self.image.as_ref().and_then(|i| i.corpus_id).unwrap_or(1);
            let changed = ui.add(egui::DragValue::new(&mut id).range(1..=i64::MAX)).labelled_by(l).changed();
            if ui.button("Open").clicked() || changed {
                match self.open_corpus_image(settings, id) {
                    // Ask about the object the image shows.
                    Ok(()) => {
                        if let Some(p) = self.image.as_ref().and_then(|i| i.prompt.clone()) {
                            settings.prompt = p;
                        }
                    }
                    Err(e) => self.message = Some(e),
                }
            }
            ui.separator();
            let l = ui.label("or a file").id;
            ui.add(egui::TextEdit::singleline(&mut settings.file).desired_width(160.0)).labelled_by(l);
            let l = ui.label("of scene").id;
            ui.add(egui::TextEdit::singleline(&mut settings.file_scene).desired_width(70.0)).labelled_by(l);
            if ui.button("Open file").clicked() {
                if let Err(e) = self.open_file(settings) {
                    self.message = Some(e);
                }
            }
            if ui.button("From the rollout").on_hover_text("The Rollout panel's current front-camera image").clicked() {
                if let Err(e) = self.open_rollout(snap) {
                    self.message = Some(e);
                }
            }
        });
        ui.horizontal(|ui| {
            let l = ui.label("Prompt").id;
            ui.add(egui::TextEdit::singleline(&mut settings.prompt).desired_width(240.0)).labelled_by(l);
            if ui.add_enabled(self.image.is_some(), egui::Button::new("Run planners")).clicked() {
                self.run_planners(settings, ui.ctx());
            }
            if *self.running.lock().unwrap() {
                ui.spinner();
            }
            if self.explaining() {
                ui.spinner();
                ui.label("previewing the plan");
            }
            let l = ui.label("Dataset (RTG)").id;
            ui.add(egui::TextEdit::singleline(&mut settings.dataset).desired_width(120.0)).labelled_by(l);
            let l = ui.label("Policy run").id;
            ui.add(egui::TextEdit::singleline(&mut settings.checkpoint).hint_text("empty: scripted expert").desired_width(140.0)).labelled_by(l);
            let l = ui.label("VLM").id;
            ui.add(egui::TextEdit::singleline(&mut settings.vlm_checkpoint).hint_text("empty: the shipped planner").desired_width(120.0)).labelled_by(l);
        });
        if let Some(m) = &self.message {
            ui.colored_label(Color32::from_rgb(220, 140, 60), m);
        }
        ui.separator();
        ui.horizontal_top(|ui| {
            ui.vertical(|ui| {
                ui.set_width(360.0);
                self.image_view(ui);
            });
            ui.vertical(|ui| self.answers_view(ui, settings));
        });
        ui.separator();
        self.batch_view(ui, settings, cmds);
    }

    fn image_view(&mut self, ui: &mut egui::Ui) {
        let Some(img) = &self.image else {
            ui.label("Open a corpus image (by id) or a file.");
            return;
        };
        if self.texture.as_ref().map(|t| &t.0) != Some(&img.path) {
            let ci = egui::ColorImage::from_rgb([img.rgb.0, img.rgb.1], &img.rgb.2);
            self.texture = Some((img.path.clone(), ui.ctx().load_texture("plans-image", ci, egui::TextureOptions::LINEAR)));
        }
        let (_, tex) = self.texture.as_ref().unwrap();
        let scale = 340.0 / img.rgb.0 as f32;
        let resp = ui.image((tex.id(), Vec2::new(img.rgb.0 as f32, img.rgb.1 as f32) * scale));
        if let Some((goal, obj)) = self.overlay {
            let p = |(u, v): (f64, f64)| Pos2::new(resp.rect.left() + u as f32 * scale, resp.rect.top() + v as f32 * scale);
            if let Some(o) = obj {
                ui.painter().circle_stroke(p(o), 5.0, Stroke::new(2.0, Color32::WHITE));
            }
            if let Some(g) = goal {
                ui.painter().circle_stroke(p(g), 7.0, Stroke::new(2.5, Color32::YELLOW));
                ui.painter().text(p(g) + Vec2::new(9.0, -9.0), egui::Align2::LEFT_BOTTOM, "goal grasp", egui::FontId::proportional(12.0), Color32::YELLOW);
            }
        }
        ui.label(format!(
            "{} · scene {} · seed {}",
            img.path.file_name().map(|f| f.to_string_lossy().to_string()).unwrap_or_default(),
            img.scene.as_deref().unwrap_or("?"),
            img.seed.map(|s| s.to_string()).unwrap_or_else(|| "?".into())
        ));
        ui.label(format!("label: {}", img.label.as_deref().unwrap_or("none")));
    }

    fn answers_view(&mut self, ui: &mut egui::Ui, settings: &PlansSettings) {
        let answers = self.answers.lock().unwrap().clone();
        let label = self.image.as_ref().and_then(|i| i.label.clone());
        let mut explain = None;
        egui::Grid::new("plans-answers").striped(true).num_columns(5).show(ui, |ui| {
            for h in ["planner", "sentence", "tuple", "vs label", "ms"] {
                ui.strong(h);
            }
            ui.end_row();
            for a in &answers {
                ui.label(&a.planner);
                ui.label(if a.sentence.is_empty() { "-" } else { &a.sentence });
                match &a.tuple {
                    Ok(Some(t)) => {
                        if ui.link(t.to_string()).on_hover_text("show its goal pose and return-to-go").clicked() {
                            explain = Some(t.clone());
                        }
                    }
                    Ok(None) => {
                        ui.label("no plan");
                    }
                    Err(e) => {
                        ui.colored_label(Color32::from_rgb(220, 140, 60), e);
                    }
                }
                let agree = match (&a.tuple, &label) {
                    (Ok(Some(t)), Some(l)) => Some(t.to_string() == *l),
                    _ => None,
                };
                match agree {
                    Some(true) => ui.colored_label(Color32::from_rgb(60, 180, 90), "agrees"),
                    Some(false) => ui.colored_label(Color32::from_rgb(220, 80, 60), "differs"),
                    None => ui.label("-"),
                };
                ui.label(format!("{:.2}", a.ms));
                ui.end_row();
            }
        });
        if let Some(t) = explain {
            self.explain(settings, &t, ui.ctx());
        }
        if !self.dataset_curves.is_empty() || self.preview_rtg.is_some() {
            match (self.policy_target, self.target_return) {
                (Some(t), _) => ui.label(format!("target return the policy is given: {t:.3} (its checkpoint's); preview = the policy")),
                (None, Some(t)) => ui.label(format!("best return among the dataset's episodes of this strategy: {t:.3}; preview = the scripted expert")),
                _ => ui.label(""),
            };
            let pts = |v: &[f64]| PlotPoints::from_iter(v.iter().enumerate().map(|(i, &y)| [i as f64, y]));
            Plot::new("plans-rtg").height(200.0).legend(Legend::default()).allow_scroll(false).show(ui, |pl| {
                for (ok, c) in &self.dataset_curves {
                    let line = Line::new(if *ok { "dataset: success" } else { "dataset: failure" }, pts(c)).color(if *ok {
                        Color32::from_rgba_unmultiplied(60, 180, 90, 90)
                    } else {
                        Color32::from_rgba_unmultiplied(220, 80, 60, 90)
                    });
                    pl.line(line);
                }
                if let Some(p) = &self.preview_rtg {
                    pl.line(
                        Line::new(if self.policy_target.is_some() { "preview: policy" } else { "preview: expert" }, pts(p)).color(Color32::YELLOW).width(2.5),
                    );
                }
            });
        }
    }

    fn batch_view(&mut self, ui: &mut egui::Ui, settings: &PlansSettings, cmds: &mut Vec<Command>) {
        ui.horizontal(|ui| {
            ui.strong("Batch");
            for planner in ["vlm", "heuristic"] {
                let label = format!("Run the {planner} planner over the corpus");
                if ui.add_enabled(self.batch_job.is_none(), egui::Button::new(label)).clicked() {
                    cmds.push(Command::StartPlannerBatch(planner.into()));
                }
            }
            if self.batch_job.is_some() {
                ui.spinner();
                ui.label("running as a job (see Jobs)");
            }
        });
        if self.batches.is_empty() {
            return;
        }
        ui.horizontal(|ui| {
            ui.label("show");
            for name in self.batches.keys().cloned().collect::<Vec<_>>() {
                ui.selectable_value(&mut self.batch_planner, name.clone(), name);
            }
            ui.separator();
            ui.add_enabled(self.batches.len() == 2, egui::Checkbox::new(&mut self.versus_other, "against the other planner (not the labels)"));
        });
        let Some(r) = self.batches.get(&self.batch_planner).or_else(|| self.batches.values().next()) else { return };
        let other = self.batches.iter().find(|(k, _)| **k != r.planner).map(|(_, v)| v);
        ui.label(format!(
            "{}: {} images: tuple {:.1}%, structure {:.1}%, direction {:.1}% agree with the labels · {:.2} ms per image",
            r.planner,
            r.images,
            100.0 * r.tuple_accuracy,
            100.0 * r.structure_accuracy,
            100.0 * r.direction_accuracy,
            r.mean_ms
        ));
        ui.horizontal_top(|ui| {
            for (name, conf) in [("structure", &r.structure_confusion), ("push direction", &r.direction_confusion)] {
                ui.vertical(|ui| {
                    ui.label(format!("{name}: label (rows) × planner (columns)"));
                    confusion(ui, conf);
                });
            }
        });
        // What each image is compared with: its label, or the other planner's answer.
        let other_answer: std::collections::HashMap<i64, Option<String>> = match (self.versus_other, other) {
            (true, Some(o)) => o.records.iter().map(|x| (x.image_id, x.predicted.clone())).collect(),
            _ => Default::default(),
        };
        let versus =
            |x: &PlannerRecord| if self.versus_other && other.is_some() { other_answer.get(&x.image_id).cloned().flatten() } else { x.reference.clone() };
        let mut rows: Vec<(&PlannerRecord, Option<String>)> = r.records.iter().map(|x| (x, versus(x))).filter(|(x, v)| *v != x.predicted).collect();
        match self.sort_by {
            1 => rows.sort_by(|a, b| a.1.cmp(&b.1)),
            2 => rows.sort_by(|a, b| a.0.predicted.cmp(&b.0.predicted)),
            _ => rows.sort_by_key(|x| x.0.image_id),
        }
        ui.label(format!("{} disagreements", rows.len()));
        let mut open = None;
        let mut send = None;
        ui.horizontal(|ui| {
            for (i, h) in ["image", if self.versus_other { "other planner" } else { "label" }, "planner"].iter().enumerate() {
                if ui.selectable_label(self.sort_by == i, format!("sort by {h}")).clicked() {
                    self.sort_by = i;
                }
            }
        });
        // Virtualized: only the rows on screen are laid out, however many disagreements.
        egui::ScrollArea::vertical().id_salt("plans-batch").max_height(220.0).show_rows(ui, 22.0, rows.len(), |ui, range| {
            for (x, v) in &rows[range] {
                ui.horizontal(|ui| {
                    ui.add_sized([260.0, 20.0], egui::Label::new(format!("{} {}", x.image_id, x.path)).truncate());
                    ui.add_sized([150.0, 20.0], egui::Label::new(v.as_deref().unwrap_or("none")));
                    ui.add_sized([150.0, 20.0], egui::Label::new(x.predicted.as_deref().unwrap_or("none")));
                    if ui.button("open").clicked() {
                        open = Some(x.image_id);
                    }
                    if ui.button("to Annotate").clicked() {
                        send = Some(x.image_id);
                    }
                });
            }
        });
        if let Some(id) = open {
            if let Err(e) = self.open_corpus_image(settings, id) {
                self.message = Some(e);
            }
        }
        if let Some(id) = send {
            cmds.push(Command::ReviewInAnnotate(settings.corpus.clone().into(), id));
        }
    }
}

/// A confusion matrix as a grid of cells shaded by count.
fn confusion(ui: &mut egui::Ui, c: &std::collections::BTreeMap<String, std::collections::BTreeMap<String, usize>>) {
    let mut cols: Vec<&String> = c.values().flat_map(|r| r.keys()).collect();
    cols.sort();
    cols.dedup();
    let max = c.values().flat_map(|r| r.values()).copied().max().unwrap_or(1).max(1);
    egui::Grid::new(ui.next_auto_id()).show(ui, |ui| {
        ui.label("");
        for k in &cols {
            ui.strong(k.as_str());
        }
        ui.end_row();
        for (row, counts) in c {
            ui.strong(row);
            for k in &cols {
                let n = counts.get(*k).copied().unwrap_or(0);
                let t = n as f32 / max as f32;
                let (rect, _) = ui.allocate_exact_size(Vec2::new(48.0, 20.0), egui::Sense::hover());
                let col = if row == *k { Color32::from_rgb(40, (80.0 + 150.0 * t) as u8, 60) } else { Color32::from_rgb((80.0 + 150.0 * t) as u8, 40, 40) };
                ui.painter().rect_filled(rect, 2.0, if n == 0 { ui.visuals().faint_bg_color } else { col });
                ui.painter().text(rect.center(), egui::Align2::CENTER_CENTER, n.to_string(), egui::FontId::proportional(12.0), Color32::WHITE);
            }
            ui.end_row();
        }
    });
}

/// What a chosen plan means, worked out off the UI thread.
#[derive(Default)]
struct Explanation {
    overlay: Option<(Option<(f64, f64)>, Option<(f64, f64)>)>,
    preview_rtg: Option<Vec<f64>>,
    policy_target: Option<f64>,
    dataset_curves: Vec<(bool, Vec<f64>)>,
    target_return: Option<f64>,
    messages: Vec<String>,
}

/// The goal pose (re-simulated from the image's scene and seed, projected with its camera),
/// the preview rollout's return-to-go, and the dataset's episodes of the same strategy.
fn explanation(img: &PlanImage, settings: &PlansSettings, plan: &PlanTuple) -> Explanation {
    let mut out = Explanation::default();
    if let (Some(scene), Some(seed)) = (&img.scene, img.seed) {
        let r = (|| -> anyhow::Result<_> {
            // The image's own spec (a randomized layout's), else the named scene.
            let spec = match &img.spec {
                Some(s) => (**s).clone(),
                None => dexdiff_sim::scenarios::load(scene)?,
            };
            let mut env = dexdiff_sim::Env::new(dexdiff_sim::EnvConfig { spec: spec.clone(), robot: dexdiff_sim::RobotSource::Builtin })?;
            env.reset_with_plan(seed, plan.clone())?;
            let (cam, _) = crate::jobs::planner::scene_camera(&spec, "front")?;
            let (w, h) = (img.rgb.0, img.rgb.1);
            let goal = cam.project(w, h, &env.goal_pose_world().pos);
            let obj = cam.project(w, h, &env.object_pose().pos);
            // The preview: the policy (conditioned on this plan and its target return) or
            // the scripted expert executing the plan from this very start.
            let checkpoint = (!settings.checkpoint.trim().is_empty()).then(|| PathBuf::from(settings.checkpoint.trim()));
            let controller = if checkpoint.is_some() { crate::jobs::sim::SimPolicy::Policy } else { crate::jobs::sim::SimPolicy::Expert };
            let req = crate::dispatch::PlanRequest {
                scenario: scene.clone(),
                seed,
                plan: plan.clone(),
                sentence: String::new(),
                controller,
                checkpoint,
                target_return: None,
            };
            let policy = crate::dispatch::robot::load_policy(&req)?;
            let target = policy.as_ref().map(|p| p.meta.target_return);
            let mut rewards = vec![];
            crate::dispatch::robot::run_closed_loop(&mut env, &req, policy, &std::sync::atomic::AtomicBool::new(false), &mut |_, _, r| rewards.push(r))?;
            let r32: Vec<f32> = rewards.iter().map(|&x| x as f32).collect();
            Ok((goal, obj, target, dexdiff_core::dataset::returns_to_go(&r32).into_iter().map(|v| v as f64).collect::<Vec<_>>()))
        })();
        match r {
            Ok((goal, obj, target, rtg)) => {
                out.overlay = Some((goal, obj));
                out.preview_rtg = Some(rtg);
                out.policy_target = target;
            }
            Err(e) => out.messages.push(format!("{e:#}")),
        }
    }
    match dexdiff_core::dataset::Dataset::open(std::path::Path::new(&settings.dataset)) {
        Ok(ds) => {
            let strategy = plan.to_string();
            let eps = ds.episodes_with(Some(&strategy));
            let mut best: Vec<f64> = vec![];
            for e in eps.iter().take(60) {
                let curve: Vec<f64> = ds.rtg[e.from_index..e.from_index + e.length].iter().map(|&v| v as f64).collect();
                if e.success {
                    best.push(curve[0]);
                }
                out.dataset_curves.push((e.success, curve));
            }
            // The target return a GCAD checkpoint trained on this data is given: the best returns.
            best.sort_by(|a, b| b.total_cmp(a));
            out.target_return = best.first().copied();
            if eps.is_empty() {
                out.messages.push(format!("{} has no episodes of {strategy}", settings.dataset));
            }
        }
        Err(e) => out.messages.push(format!("{e}")),
    }
    out
}
