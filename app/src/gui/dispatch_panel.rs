//! The Dispatch panel: the queue of proposed plans (from the planner on the scene's start
//! image, or typed), each with its image, sentence, tuple, return-to-go curve and preview;
//! approve (two steps), reject with a reason, edit; dispatch to the robot with live state;
//! a STOP always visible; the audit log. The flow itself is `crate::dispatch`.

use crate::dispatch::{AuditEntry, AuditLog, DispatchFlow, PlanRequest, SimRobot, Stage};
use crate::jobs::sim::SimPolicy;
use egui::Color32;
use egui_plot::{Legend, Line, Plot, PlotPoints};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default)]
pub struct DispatchSettings {
    pub audit: String,
    pub operator: String,
    pub scenario: String,
    pub seed: u64,
    pub planner: String,
    pub checkpoint: String,
}

impl Default for DispatchSettings {
    fn default() -> Self {
        Self {
            audit: "out/audit.sqlite".into(),
            operator: std::env::var("USER").unwrap_or_else(|_| "operator".into()),
            scenario: "basic".into(),
            seed: 1,
            planner: "vlm".into(),
            checkpoint: String::new(),
        }
    }
}

/// One queued plan: the flow (locked while a worker previews or dispatches it) and what the
/// UI shows about it.
pub struct QueueItem {
    pub flow: Arc<Mutex<DispatchFlow>>,
    pub busy: Arc<Mutex<Option<String>>>,
    pub progress: Arc<AtomicUsize>,
    pub error: Arc<Mutex<Option<String>>>,
    pub confirming: bool,
    pub reject_reason: String,
    pub edit_sentence: String,
    image: Option<egui::TextureHandle>,
    start_image: Option<egui::ColorImage>,
}

#[derive(Default)]
pub struct DispatchPanel {
    pub queue: Vec<QueueItem>,
    pub selected: usize,
    pub typed: String,
    pub message: Option<(bool, String)>,
    /// The stop of whatever is executing now.
    pub stop: Arc<AtomicBool>,
    pub audit_view: Vec<AuditEntry>,
    last_audit: Option<std::time::Instant>,
    /// The planner's proposal, with the settings it was made for.
    proposal: super::background::Background<(DispatchSettings, Proposed)>,
}

/// A plan plus its sentence and the start image, or why there is none.
type Proposed = Result<(dexdiff_core::PlanTuple, String, Option<egui::ColorImage>), String>;

impl DispatchPanel {
    fn log(settings: &DispatchSettings) -> anyhow::Result<AuditLog> {
        AuditLog::open(std::path::Path::new(&settings.audit))
    }

    fn request(settings: &DispatchSettings, plan: dexdiff_core::PlanTuple, sentence: String) -> PlanRequest {
        let checkpoint = (!settings.checkpoint.trim().is_empty()).then(|| PathBuf::from(settings.checkpoint.trim()));
        PlanRequest {
            scenario: settings.scenario.clone(),
            seed: settings.seed,
            plan,
            sentence,
            controller: if checkpoint.is_some() { SimPolicy::Policy } else { SimPolicy::Expert },
            checkpoint,
            target_return: None,
        }
    }

    fn push(
        &mut self,
        settings: &DispatchSettings,
        plan: dexdiff_core::PlanTuple,
        sentence: String,
        source: &str,
        start_image: Option<egui::ColorImage>,
    ) -> anyhow::Result<()> {
        let log = Self::log(settings)?;
        let flow = DispatchFlow::propose(&log, Self::request(settings, plan, sentence.clone()), &settings.operator, source)?;
        self.queue.push(QueueItem {
            flow: Arc::new(Mutex::new(flow)),
            busy: Default::default(),
            progress: Default::default(),
            error: Default::default(),
            confirming: false,
            reject_reason: String::new(),
            edit_sentence: sentence,
            image: None,
            start_image,
        });
        self.selected = self.queue.len() - 1;
        self.refresh_audit(settings);
        Ok(())
    }

    /// The planner proposes a plan for the scene's start state, on a worker thread (it loads
    /// the planner, builds the scene and renders it: too slow for a frame).
    pub fn propose(&mut self, settings: &DispatchSettings, ctx: &egui::Context) {
        if self.proposing() {
            return;
        }
        let settings = settings.clone();
        self.proposal.start(ctx, move || {
            // The operator sees the image the planner planned from.
            let r = crate::jobs::dispatch::propose_plan(&settings.scenario, settings.seed, &settings.planner, None)
                .map(|p| (p.plan, p.sentence, Some(super::color_image(&p.start_image))))
                .map_err(|e| format!("{e:#}"));
            (settings, r)
        });
    }

    /// True while the planner is working on a proposal.
    pub fn proposing(&self) -> bool {
        self.proposal.running()
    }

    /// Queues a finished proposal (with the settings it was made for).
    fn take_proposal(&mut self) {
        let Some((settings, r)) = self.proposal.take() else { return };
        let r = r.map_err(anyhow::Error::msg).and_then(|(plan, sentence, img)| {
            let source = format!("planner:{}", settings.planner);
            self.push(&settings, plan, sentence, &source, img)
        });
        self.message = Some(match r {
            Ok(()) => (true, "proposed".into()),
            Err(e) => (false, format!("{e:#}")),
        });
    }

    /// A typed sentence, parsed (rejected with the parser's reason).
    pub fn propose_typed(&mut self, settings: &DispatchSettings) {
        let r = match dexdiff_planner::parse(&self.typed) {
            Ok(p) => match p.tuple() {
                Some(t) => {
                    let img = crate::jobs::dispatch::start_image(&settings.scenario, settings.seed).ok().map(|i| super::color_image(&i));
                    self.push(settings, t.clone(), self.typed.clone(), "typed", img)
                }
                None => Err(anyhow::anyhow!("the sentence says there is no plan")),
            },
            Err(e) => Err(anyhow::anyhow!("not understood: {e}")),
        };
        self.message = Some(match r {
            Ok(()) => (true, "proposed".into()),
            Err(e) => (false, format!("{e:#}")),
        });
    }

    fn spawn(&self, i: usize, settings: &DispatchSettings, what: &'static str, ctx: &egui::Context) {
        let item = &self.queue[i];
        let (flow, busy, progress, error, stop, settings, ctx) =
            (item.flow.clone(), item.busy.clone(), item.progress.clone(), item.error.clone(), self.stop.clone(), settings.clone(), ctx.clone());
        *busy.lock().unwrap() = Some(what.to_string());
        *error.lock().unwrap() = None;
        progress.store(0, Ordering::SeqCst);
        if what == "dispatching" {
            stop.store(false, Ordering::SeqCst);
        }
        std::thread::spawn(move || {
            let r: anyhow::Result<()> = (|| {
                let log = Self::log(&settings)?;
                let mut f = flow.lock().unwrap();
                if what == "previewing" {
                    f.preview(&log, &settings.operator)?;
                } else {
                    let mut robot = SimRobot::new(&f.request.scenario, f.request.seed)?;
                    let c = ctx.clone();
                    f.dispatch(&log, &settings.operator, &mut robot, &stop, &mut |step, _| {
                        progress.store(step, Ordering::SeqCst);
                        c.request_repaint();
                    })?;
                }
                Ok(())
            })();
            if let Err(e) = r {
                *error.lock().unwrap() = Some(format!("{e:#}"));
            }
            *busy.lock().unwrap() = None;
            ctx.request_repaint();
        });
    }

    pub fn refresh_audit(&mut self, settings: &DispatchSettings) {
        self.last_audit = Some(std::time::Instant::now());
        if let Ok(log) = Self::log(settings) {
            self.audit_view = log.entries(None).unwrap_or_default();
        }
    }

    /// Whether anything is executing (the STOP is live).
    pub fn executing(&self) -> bool {
        self.queue.iter().any(|q| q.busy.lock().unwrap().as_deref() == Some("dispatching"))
    }

    pub fn ui(&mut self, ui: &mut egui::Ui, settings: &mut DispatchSettings, cmds: &mut Vec<super::Command>) {
        self.take_proposal();
        // STOP first, always visible.
        ui.horizontal(|ui| {
            let stop = egui::Button::new(egui::RichText::new("STOP").color(Color32::WHITE).strong().size(18.0)).fill(Color32::from_rgb(200, 30, 30));
            if ui.add(stop).on_hover_text("Stops the executing plan (Escape)").clicked() {
                self.stop.store(true, Ordering::SeqCst);
                self.message = Some((true, "stop requested".into()));
            }
            ui.colored_label(Color32::from_rgb(230, 160, 60), "The studio's STOP does not replace the robot's hardware emergency stop.");
        });
        ui.horizontal_wrapped(|ui| {
            let l = ui.label("Operator").id;
            ui.add(egui::TextEdit::singleline(&mut settings.operator).desired_width(90.0)).labelled_by(l);
            let l = ui.label("Scene").id;
            egui::ComboBox::from_id_salt("dispatch-scene")
                .selected_text(&settings.scenario)
                .show_ui(ui, |ui| {
                    for n in dexdiff_sim::scenarios::names() {
                        ui.selectable_value(&mut settings.scenario, n.to_string(), n);
                    }
                })
                .response
                .labelled_by(l);
            let l = ui.label("Seed").id;
            ui.add(egui::DragValue::new(&mut settings.seed)).labelled_by(l);
            let l = ui.label("Planner").id;
            egui::ComboBox::from_id_salt("dispatch-planner")
                .selected_text(&settings.planner)
                .show_ui(ui, |ui| {
                    for p in ["vlm", "heuristic", "oracle"] {
                        ui.selectable_value(&mut settings.planner, p.to_string(), p);
                    }
                })
                .response
                .labelled_by(l);
            let l = ui.label("Policy run").id;
            ui.add(egui::TextEdit::singleline(&mut settings.checkpoint).hint_text("empty: scripted expert").desired_width(150.0)).labelled_by(l);
            let l = ui.label("Audit log").id;
            ui.add(egui::TextEdit::singleline(&mut settings.audit).desired_width(150.0)).labelled_by(l);
            if ui.add_enabled(!self.proposing(), egui::Button::new("Propose")).clicked() {
                self.propose(settings, ui.ctx());
            }
            if self.proposing() {
                ui.spinner();
                ui.label(format!("the {} planner is looking at the scene", settings.planner));
            }
        });
        ui.horizontal(|ui| {
            let l = ui.label("Or type a plan").id;
            ui.add(
                egui::TextEdit::singleline(&mut self.typed)
                    .hint_text("Push the book to the right to the edge of the table, and grasp it from the right.")
                    .desired_width(480.0),
            )
            .labelled_by(l);
            if ui.button("Propose typed").clicked() {
                self.propose_typed(settings);
            }
        });
        if let Some((ok, m)) = &self.message {
            ui.colored_label(if *ok { Color32::from_rgb(60, 180, 90) } else { Color32::from_rgb(220, 80, 60) }, m);
        }
        ui.separator();
        ui.horizontal_top(|ui| {
            ui.vertical(|ui| {
                ui.set_width(260.0);
                ui.strong(format!("Queue ({})", self.queue.len()));
                for (i, q) in self.queue.iter().enumerate() {
                    let text = match q.flow.try_lock() {
                        Ok(f) => format!("{} · {} · {:?}", &f.id[..6], f.request.plan, f.stage),
                        Err(_) => format!("… {}", q.busy.lock().unwrap().clone().unwrap_or_default()),
                    };
                    if ui.selectable_label(i == self.selected, text).clicked() {
                        self.selected = i;
                    }
                }
            });
            ui.separator();
            ui.vertical(|ui| self.detail(ui, settings, cmds));
        });
        ui.separator();
        ui.collapsing(format!("Audit log ({} entries)", self.audit_view.len()), |ui| {
            ui.horizontal(|ui| {
                if ui.button("Refresh").clicked() {
                    self.refresh_audit(settings);
                }
                if ui.button("Export JSON").clicked() {
                    let path = PathBuf::from(&settings.audit).with_extension("json");
                    self.message = Some(match std::fs::write(&path, serde_json::to_string_pretty(&self.audit_view).unwrap_or_default()) {
                        Ok(()) => (true, format!("wrote {}", path.display())),
                        Err(e) => (false, format!("{}: {e}", path.display())),
                    });
                }
            });
            egui::ScrollArea::vertical().max_height(200.0).show(ui, |ui| {
                egui::Grid::new("audit-grid").striped(true).show(ui, |ui| {
                    for h in ["#", "flow", "who", "event", "plan"] {
                        ui.strong(h);
                    }
                    ui.end_row();
                    for e in self.audit_view.iter().rev().take(200) {
                        ui.label(e.id.to_string());
                        ui.monospace(&e.flow[..e.flow.len().min(6)]);
                        ui.label(&e.actor);
                        ui.label(&e.event);
                        ui.monospace(&e.plan_hash[..e.plan_hash.len().min(10)]);
                        ui.end_row();
                    }
                });
            });
        });
    }

    fn detail(&mut self, ui: &mut egui::Ui, settings: &DispatchSettings, cmds: &mut Vec<super::Command>) {
        let Some(item) = self.queue.get_mut(self.selected) else {
            ui.label("Propose a plan: the planner reads the scene's start image, or type one.");
            return;
        };
        if item.image.is_none() {
            if let Some(img) = item.start_image.take() {
                item.image = Some(ui.ctx().load_texture("dispatch-start", img, egui::TextureOptions::LINEAR));
            }
        }
        if let Some(t) = &item.image {
            ui.image((t.id(), t.size_vec2()));
        }
        let busy = item.busy.lock().unwrap().clone();
        if let Some(b) = &busy {
            ui.horizontal(|ui| {
                ui.spinner();
                ui.label(format!("{b} (action {})", item.progress.load(Ordering::SeqCst)));
            });
        }
        if let Some(e) = item.error.lock().unwrap().clone() {
            ui.colored_label(Color32::from_rgb(220, 80, 60), e);
        }
        let Ok(mut f) = item.flow.try_lock() else { return };
        ui.label(format!("flow {} · stage {:?}", f.id, f.stage));
        ui.label(format!("sentence: {}", f.request.sentence));
        ui.monospace(format!("tuple: {} · grasp from the {} · plan {}", f.request.plan, f.request.plan.grasp_side(), &f.request.hash()[..12]));
        if let Some(p) = &f.preview {
            ui.label(format!(
                "preview {}: success={:?} · D {:.3} · return {:.3} · {} actions",
                &p.hash()[..12],
                p.report.success,
                p.report.distance_error,
                p.report.episode_return,
                p.report.steps
            ));
            let pts = |v: &[f64]| PlotPoints::from_iter(v.iter().enumerate().map(|(i, &y)| [i as f64, y]));
            Plot::new("dispatch-rtg").height(120.0).legend(Legend::default()).allow_scroll(false).show(ui, |pl| {
                pl.line(Line::new("return-to-go", pts(&p.returns_to_go())));
                pl.line(Line::new("distance D", pts(&p.distance)));
            });
            // The preview is deterministic (scene, seed, plan, controller and its sampling
            // seed), so replaying it in the Rollout viewport re-runs the very same episode.
            if ui.button("Replay preview in the viewport").clicked() {
                let r = &f.request;
                cmds.push(super::Command::ReplayInRollout(super::rollout::RolloutRequest {
                    scenario: r.scenario.clone(),
                    seed: r.seed,
                    controller: if r.controller == SimPolicy::Policy {
                        super::rollout::ControllerChoice::Policy
                    } else {
                        super::rollout::ControllerChoice::Expert
                    },
                    checkpoint: r.checkpoint.clone(),
                    target_return: r.target_return,
                    plan: Some(r.plan.to_string()),
                }));
            }
        }
        if let Some(r) = &f.result {
            ui.label(format!("robot: {:?} · {} actions · D {:.3} · {}", f.stage, r.steps, r.distance_error, r.responses.join("; ")));
        }
        let idle = busy.is_none();
        let mut spawn = None;
        ui.horizontal(|ui| {
            if ui.add_enabled(idle && matches!(f.stage, Stage::Proposed | Stage::Previewed), egui::Button::new("Preview in sim")).clicked() {
                spawn = Some("previewing");
            }
            if f.stage == Stage::Previewed && !item.confirming && ui.add_enabled(idle, egui::Button::new("Approve…")).clicked() {
                item.confirming = true;
            }
            if ui.add_enabled(idle && f.stage == Stage::Approved, egui::Button::new("Dispatch to SimRobot")).clicked() {
                spawn = Some("dispatching");
            }
        });
        if item.confirming && f.stage == Stage::Previewed {
            let (plan, preview) = (f.request.hash(), f.preview.as_ref().map(|p| p.hash()).unwrap_or_default());
            ui.horizontal(|ui| {
                ui.label(format!("Approve plan {} with preview {} as {}?", &plan[..12], &preview[..preview.len().min(12)], settings.operator));
                if ui.button("Confirm approval").clicked() {
                    let r = Self::log(settings)
                        .map_err(|e| e.to_string())
                        .and_then(|log| f.approve(&log, &settings.operator, &plan, &preview).map_err(|e| e.to_string()));
                    *item.error.lock().unwrap() = r.err();
                    item.confirming = false;
                }
                if ui.button("Cancel").clicked() {
                    item.confirming = false;
                }
            });
        }
        if matches!(f.stage, Stage::Proposed | Stage::Previewed | Stage::Approved) && idle {
            ui.horizontal(|ui| {
                let l = ui.label("Edit plan").id;
                ui.add(egui::TextEdit::singleline(&mut item.edit_sentence).desired_width(420.0)).labelled_by(l);
                if ui.button("Apply edit").clicked() {
                    let r = match dexdiff_planner::parse(&item.edit_sentence) {
                        Ok(p) => match p.tuple() {
                            Some(t) => Self::log(settings)
                                .map_err(|e| e.to_string())
                                .and_then(|log| f.edit(&log, &settings.operator, t.clone(), item.edit_sentence.clone()).map_err(|e| e.to_string())),
                            None => Err("the sentence says there is no plan".into()),
                        },
                        Err(e) => Err(format!("not understood: {e}")),
                    };
                    *item.error.lock().unwrap() = r.err();
                }
            });
            ui.horizontal(|ui| {
                let l = ui.label("Reject, because").id;
                ui.add(egui::TextEdit::singleline(&mut item.reject_reason).desired_width(300.0)).labelled_by(l);
                if ui.button("Reject").clicked() {
                    let r = Self::log(settings)
                        .map_err(|e| e.to_string())
                        .and_then(|log| f.reject(&log, &settings.operator, &item.reject_reason).map_err(|e| e.to_string()));
                    *item.error.lock().unwrap() = r.err();
                }
            });
        }
        drop(f);
        if let Some(what) = spawn {
            let i = self.selected;
            self.spawn(i, settings, what, ui.ctx());
        }
        // The log view follows the workers (at most once a second: it is a file).
        if self.last_audit.is_none_or(|t| t.elapsed().as_secs_f64() > 1.0) {
            self.refresh_audit(settings);
        }
        if !idle {
            ui.ctx().request_repaint_after(std::time::Duration::from_millis(100));
        }
    }
}
