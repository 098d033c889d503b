//! The Jobs panel: a form that builds any headless job's config (the same [`JobSpec`] the CLI
//! runs), and the list of running and finished jobs with progress, cancel, log and outputs.

use super::job_runner::{JobRunner, JobState};
use super::Command;
use crate::jobs::{collect, eval, expert, sim, train, JobSpec};
use dexdiff_policy::Method;
use egui::Color32;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum JobKind {
    Sim,
    Expert,
    Collect,
    Train,
    Eval,
    CorpusRender,
    CorpusExport,
    EvalPlanner,
    TrainPlanner,
    FinetunePlanner,
}

impl JobKind {
    pub const ALL: [JobKind; 10] = [
        JobKind::Sim,
        JobKind::Expert,
        JobKind::Collect,
        JobKind::Train,
        JobKind::Eval,
        JobKind::CorpusRender,
        JobKind::CorpusExport,
        JobKind::EvalPlanner,
        JobKind::TrainPlanner,
        JobKind::FinetunePlanner,
    ];
    pub fn label(self) -> &'static str {
        match self {
            JobKind::Sim => "sim",
            JobKind::Expert => "expert",
            JobKind::Collect => "collect",
            JobKind::Train => "train",
            JobKind::Eval => "eval",
            JobKind::CorpusRender => "corpus render",
            JobKind::CorpusExport => "corpus export",
            JobKind::EvalPlanner => "eval-planner",
            JobKind::TrainPlanner => "train-planner",
            JobKind::FinetunePlanner => "finetune-planner",
        }
    }
}

/// The new-job form (persisted, so the last values come back).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default)]
pub struct JobForm {
    pub kind: JobKind,
    pub scenario: String,
    pub seed: u64,
    pub episodes: usize,
    pub threads: usize,
    pub sim_policy: sim::SimPolicy,
    pub render: String,
    pub out: String,
    pub data: String,
    pub method: Method,
    pub preset: String,
    pub steps: String,
    pub strategy: String,
    pub resume: bool,
    pub checkpoint: String,
    pub plan: String,
    pub eval_out: String,
    pub rrd: String,
    pub corpus: String,
    pub export_format: dexdiff_annotate::export::ExportFormat,
    /// Who plans: eval's oracle/heuristic/vlm, eval-planner's heuristic/vlm.
    pub planner: String,
    /// A vision-language planner checkpoint (eval, eval-planner; finetune-planner's base). Empty: the shipped one.
    pub planner_checkpoint: String,
    /// corpus render: randomized layouts instead of the built-in scenes.
    pub layouts: bool,
}

impl Default for JobForm {
    fn default() -> Self {
        Self {
            kind: JobKind::Sim,
            scenario: "basic".into(),
            seed: 1,
            episodes: 35,
            threads: crate::jobs::default_threads(),
            sim_policy: sim::SimPolicy::Expert,
            render: String::new(),
            out: "data/basic".into(),
            data: "data/basic".into(),
            method: Method::Gcad,
            preset: "cpu".into(),
            steps: String::new(),
            strategy: String::new(),
            resume: false,
            checkpoint: "runs/basic-gcad".into(),
            plan: String::new(),
            eval_out: String::new(),
            rrd: String::new(),
            corpus: "corpus/sim".into(),
            export_format: dexdiff_annotate::export::ExportFormat::Jsonl,
            planner: "oracle".into(),
            planner_checkpoint: String::new(),
            layouts: true,
        }
    }
}

/// A row choosing the planner (and, for the VLM, its checkpoint field is the form's).
fn planner_choice(ui: &mut egui::Ui, planner: &mut String, choices: &[&str]) {
    ui.label("Planner");
    ui.horizontal(|ui| {
        for c in choices {
            ui.selectable_value(planner, c.to_string(), *c);
        }
    });
    ui.end_row();
}

fn opt(s: &str) -> Option<String> {
    let s = s.trim();
    (!s.is_empty()).then(|| s.to_string())
}

impl JobForm {
    /// The job the form describes, or what is missing.
    pub fn spec(&self) -> Result<JobSpec, String> {
        let need = |v: &str, what: &str| opt(v).map(PathBuf::from).ok_or_else(|| format!("{what} is required"));
        Ok(match self.kind {
            JobKind::Sim => JobSpec::Sim(sim::SimConfig {
                scenario: self.scenario.clone(),
                seed: self.seed,
                policy: self.sim_policy,
                steps: None,
                render: opt(&self.render).map(PathBuf::from),
                camera: "front".into(),
                width: 640,
                height: 480,
                robot: None,
                checkpoint: (self.sim_policy == sim::SimPolicy::Policy).then(|| need(&self.checkpoint, "the checkpoint")).transpose()?,
                rrd: opt(&self.rrd).map(PathBuf::from),
            }),
            JobKind::Expert => JobSpec::Expert(expert::ExpertJob {
                scenario: self.scenario.clone(),
                plan: opt(&self.plan),
                seeds: self.episodes,
                first_seed: self.seed,
                threads: self.threads,
            }),
            JobKind::Collect => JobSpec::Collect(collect::CollectConfig {
                scenario: self.scenario.clone(),
                episodes: self.episodes,
                out: need(&self.out, "the output folder")?,
                seed: self.seed,
                threads: self.threads,
                images: None,
            }),
            JobKind::Train => JobSpec::Train(train::TrainJob {
                method: self.method,
                data: need(&self.data, "the dataset folder")?,
                out: need(&self.out, "the run folder")?,
                preset: self.preset.clone(),
                steps: match opt(&self.steps) {
                    Some(s) => Some(s.parse().map_err(|_| format!("steps: '{s}' is not a number"))?),
                    None => None,
                },
                batch_size: None,
                lr: None,
                checkpoint_every: None,
                seed: self.seed,
                strategy: opt(&self.strategy),
                resume: self.resume,
                threads: self.threads,
            }),
            JobKind::Eval => JobSpec::Eval(eval::EvalJob {
                scenario: self.scenario.clone(),
                checkpoint: eval::checkpoint_dir(need(&self.checkpoint, "the checkpoint")?),
                episodes: self.episodes,
                seed: self.seed,
                threads: self.threads,
                plan: opt(&self.plan),
                shard: (0, 1),
                sampler: None,
                out: opt(&self.eval_out).map(PathBuf::from),
                planner: self.planner.clone(),
                planner_checkpoint: opt(&self.planner_checkpoint).map(PathBuf::from),
            }),
            JobKind::CorpusRender => JobSpec::CorpusRender(crate::jobs::corpus::RenderJob {
                out: need(&self.corpus, "the corpus folder")?,
                n: self.episodes,
                scenarios: if self.layouts { vec!["basic".into()] } else { dexdiff_sim::scenarios::names().into_iter().map(String::from).collect() },
                size: 224,
                camera: "front".into(),
                seed: self.seed,
                threads: self.threads,
                layouts: self.layouts.then_some(dexdiff_sim::layouts::LayoutStyle::Lab),
            }),
            JobKind::CorpusExport => JobSpec::CorpusExport(crate::jobs::corpus::ExportJob {
                corpus: need(&self.corpus, "the corpus folder")?,
                format: self.export_format,
                out: need(&self.out, "the export folder")?,
                seed: self.seed,
                include_submitted: self.resume,
            }),
            JobKind::EvalPlanner => JobSpec::EvalPlanner(crate::jobs::planner::EvalPlannerJob {
                corpus: need(&self.corpus, "the corpus folder")?,
                planner: if self.planner == "vlm" { "vlm".into() } else { "heuristic".into() },
                checkpoint: opt(&self.planner_checkpoint).map(PathBuf::from),
                split: None,
                limit: 0,
                out: opt(&self.eval_out).map(PathBuf::from),
            }),
            JobKind::TrainPlanner => JobSpec::TrainPlanner(crate::jobs::planner::TrainPlannerJob {
                corpora: vec![need(&self.corpus, "the corpus folder")?],
                out: need(&self.out, "the run folder")?,
                preset: if ["tiny", "cpu", "gpu"].contains(&self.preset.as_str()) { self.preset.clone() } else { "cpu".into() },
                steps: opt(&self.steps).map(|s| s.parse().map_err(|_| format!("steps '{s}' is not a number"))).transpose()?,
                seed: self.seed,
            }),
            JobKind::FinetunePlanner => JobSpec::FinetunePlanner(crate::jobs::planner::FinetunePlannerJob {
                corpora: vec![need(&self.corpus, "the corpus folder")?],
                base: opt(&self.planner_checkpoint).map(PathBuf::from),
                out: need(&self.out, "the run folder")?,
                options: dexdiff_planner::vlm::FinetuneOptions {
                    steps: opt(&self.steps).map(|s| s.parse().map_err(|_| format!("steps '{s}' is not a number"))).transpose()?.unwrap_or(600),
                    seed: self.seed,
                    ..Default::default()
                },
            }),
        })
    }

    fn ui(&mut self, ui: &mut egui::Ui, cmds: &mut Vec<Command>) {
        egui::Grid::new("job-form").num_columns(2).spacing([8.0, 4.0]).show(ui, |ui| {
            ui.label("Job");
            ui.horizontal(|ui| {
                for k in JobKind::ALL {
                    ui.selectable_value(&mut self.kind, k, k.label());
                }
            });
            ui.end_row();
            if matches!(self.kind, JobKind::CorpusRender | JobKind::CorpusExport | JobKind::EvalPlanner | JobKind::TrainPlanner | JobKind::FinetunePlanner) {
                let label = ui.label("Corpus").id;
                ui.text_edit_singleline(&mut self.corpus).labelled_by(label);
                ui.end_row();
                match self.kind {
                    JobKind::CorpusRender => {
                        let label = ui.label("Images").id;
                        ui.add(egui::DragValue::new(&mut self.episodes).range(1..=100_000)).labelled_by(label);
                        ui.end_row();
                        ui.label("Layouts");
                        ui.checkbox(&mut self.layouts, "randomized layouts (else episodes of the four scenes)");
                        ui.end_row();
                    }
                    JobKind::TrainPlanner | JobKind::FinetunePlanner => {
                        let label = ui.label("Run folder").id;
                        ui.text_edit_singleline(&mut self.out).labelled_by(label);
                        ui.end_row();
                        if self.kind == JobKind::TrainPlanner {
                            let label = ui.label("Preset").id;
                            egui::ComboBox::from_id_salt("job-planner-preset")
                                .selected_text(&self.preset)
                                .show_ui(ui, |ui| {
                                    for p in ["cpu", "tiny", "gpu"] {
                                        ui.selectable_value(&mut self.preset, p.to_string(), p);
                                    }
                                })
                                .response
                                .labelled_by(label);
                        } else {
                            let label = ui.label("Base planner").id;
                            ui.add(egui::TextEdit::singleline(&mut self.planner_checkpoint).hint_text("the shipped planner")).labelled_by(label);
                        }
                        ui.end_row();
                        let label = ui.label("Steps").id;
                        ui.add(egui::TextEdit::singleline(&mut self.steps).hint_text("preset's")).labelled_by(label);
                        ui.end_row();
                    }
                    JobKind::CorpusExport => {
                        let label = ui.label("Format").id;
                        egui::ComboBox::from_id_salt("job-export-format")
                            .selected_text(format!("{:?}", self.export_format))
                            .show_ui(ui, |ui| {
                                use dexdiff_annotate::export::ExportFormat as F;
                                for f in [F::Jsonl, F::Llava, F::Imagefolder] {
                                    ui.selectable_value(&mut self.export_format, f, format!("{f:?}"));
                                }
                            })
                            .response
                            .labelled_by(label);
                        ui.end_row();
                        let label = ui.label("Export folder").id;
                        ui.text_edit_singleline(&mut self.out).labelled_by(label);
                        ui.end_row();
                        ui.label("Submitted too");
                        ui.checkbox(&mut self.resume, "export submitted labels not yet reviewed");
                        ui.end_row();
                    }
                    _ => {
                        planner_choice(ui, &mut self.planner, &["heuristic", "vlm"]);
                        let label = ui.label("Report JSON").id;
                        ui.add(egui::TextEdit::singleline(&mut self.eval_out).hint_text("optional")).labelled_by(label);
                        ui.end_row();
                    }
                }
            } else if self.kind != JobKind::Train {
                let label = ui.label("Scene").id;
                egui::ComboBox::from_id_salt("job-scene")
                    .selected_text(&self.scenario)
                    .show_ui(ui, |ui| {
                        for n in dexdiff_sim::scenarios::names() {
                            ui.selectable_value(&mut self.scenario, n.to_string(), n);
                        }
                    })
                    .response
                    .labelled_by(label);
                ui.end_row();
            }
            let label = ui.label(if self.kind == JobKind::Expert { "First seed" } else { "Seed" }).id;
            ui.add(egui::DragValue::new(&mut self.seed)).labelled_by(label);
            ui.end_row();
            match self.kind {
                JobKind::Sim => {
                    let label = ui.label("Controller").id;
                    egui::ComboBox::from_id_salt("job-sim-policy")
                        .selected_text(format!("{:?}", self.sim_policy))
                        .show_ui(ui, |ui| {
                            for p in [sim::SimPolicy::Zero, sim::SimPolicy::Random, sim::SimPolicy::Expert, sim::SimPolicy::Policy] {
                                ui.selectable_value(&mut self.sim_policy, p, format!("{p:?}"));
                            }
                        })
                        .response
                        .labelled_by(label);
                    ui.end_row();
                    let label = ui.label("Render PNG").id;
                    ui.add(egui::TextEdit::singleline(&mut self.render).hint_text("optional, e.g. out/basic.png")).labelled_by(label);
                    ui.end_row();
                    if self.sim_policy == sim::SimPolicy::Policy {
                        let label = ui.label("Checkpoint").id;
                        ui.text_edit_singleline(&mut self.checkpoint).labelled_by(label);
                        ui.end_row();
                    }
                    let label = ui.label("Record .rrd").id;
                    ui.add(egui::TextEdit::singleline(&mut self.rrd).hint_text("optional, needs the rerun feature")).labelled_by(label);
                    ui.end_row();
                }
                JobKind::Expert | JobKind::Collect | JobKind::Eval => {
                    let label = ui.label(if self.kind == JobKind::Expert { "Seeds" } else { "Episodes" }).id;
                    ui.add(egui::DragValue::new(&mut self.episodes).range(1..=100_000)).labelled_by(label);
                    ui.end_row();
                    let label = ui.label("Threads").id;
                    ui.add(egui::DragValue::new(&mut self.threads).range(1..=64)).labelled_by(label);
                    ui.end_row();
                }
                JobKind::CorpusExport | JobKind::EvalPlanner | JobKind::TrainPlanner | JobKind::FinetunePlanner => {}
                JobKind::Train | JobKind::CorpusRender => {
                    let label = ui.label("Threads").id;
                    ui.add(egui::DragValue::new(&mut self.threads).range(1..=64)).labelled_by(label);
                    ui.end_row();
                }
            }
            match self.kind {
                JobKind::Collect => {
                    let label = ui.label("Output folder").id;
                    ui.text_edit_singleline(&mut self.out).labelled_by(label);
                    ui.end_row();
                }
                JobKind::Train => {
                    let label = ui.label("Method").id;
                    egui::ComboBox::from_id_salt("job-method")
                        .selected_text(self.method.as_str())
                        .show_ui(ui, |ui| {
                            for m in Method::ALL {
                                ui.selectable_value(&mut self.method, m, m.as_str());
                            }
                        })
                        .response
                        .labelled_by(label);
                    ui.end_row();
                    let label = ui.label("Dataset").id;
                    ui.horizontal(|ui| {
                        ui.text_edit_singleline(&mut self.data).labelled_by(label);
                        if ui.button("…").clicked() {
                            cmds.push(Command::PickFolder(super::FileTarget::JobData));
                        }
                    });
                    ui.end_row();
                    let label = ui.label("Run folder").id;
                    ui.text_edit_singleline(&mut self.out).labelled_by(label);
                    ui.end_row();
                    let label = ui.label("Preset").id;
                    egui::ComboBox::from_id_salt("job-preset")
                        .selected_text(&self.preset)
                        .show_ui(ui, |ui| {
                            for p in ["cpu", "paper", "tiny"] {
                                ui.selectable_value(&mut self.preset, p.to_string(), p);
                            }
                        })
                        .response
                        .labelled_by(label);
                    ui.end_row();
                    let label = ui.label("Steps").id;
                    ui.add(egui::TextEdit::singleline(&mut self.steps).hint_text("preset's")).labelled_by(label);
                    ui.end_row();
                    let label = ui.label("Strategy").id;
                    ui.add(egui::TextEdit::singleline(&mut self.strategy).hint_text("all, or e.g. right<book, edge>")).labelled_by(label);
                    ui.end_row();
                    ui.label("Resume");
                    ui.checkbox(&mut self.resume, "continue from the run's checkpoint");
                    ui.end_row();
                }
                JobKind::Eval => {
                    let label = ui.label("Checkpoint").id;
                    ui.horizontal(|ui| {
                        ui.text_edit_singleline(&mut self.checkpoint).labelled_by(label);
                        if ui.button("…").clicked() {
                            cmds.push(Command::PickFolder(super::FileTarget::JobCheckpoint));
                        }
                    });
                    ui.end_row();
                    let label = ui.label("Report JSON").id;
                    ui.add(egui::TextEdit::singleline(&mut self.eval_out).hint_text("optional, e.g. results/eval.json")).labelled_by(label);
                    ui.end_row();
                    planner_choice(ui, &mut self.planner, &["oracle", "heuristic", "vlm"]);
                }
                _ => {}
            }
            if matches!(self.kind, JobKind::Expert | JobKind::Eval) {
                let label = ui.label("Plan").id;
                ui.add(egui::TextEdit::singleline(&mut self.plan).hint_text("scene's optimal")).labelled_by(label);
                ui.end_row();
            }
        });
        match self.spec() {
            Ok(spec) => {
                if ui.button(format!("Start {}", self.kind.label())).clicked() {
                    cmds.push(Command::StartJob(spec));
                }
            }
            Err(e) => {
                ui.add_enabled(false, egui::Button::new(format!("Start {}", self.kind.label())));
                ui.colored_label(Color32::from_rgb(220, 80, 60), e);
            }
        }
    }
}

#[derive(Debug, Default, Clone, Serialize, Deserialize)]
#[serde(default)]
pub struct JobsPanel {
    pub form: JobForm,
    #[serde(skip)]
    pub open_log: Option<usize>,
}

impl JobsPanel {
    pub fn ui(&mut self, ui: &mut egui::Ui, runner: &JobRunner, cmds: &mut Vec<Command>) {
        ui.heading("New job");
        ui.label("Runs the same job as `studio --headless <job>`, on a worker thread.");
        self.form.ui(ui, cmds);
        ui.separator();
        ui.heading(format!("Jobs ({} running, {} in all)", runner.running(), runner.jobs.len()));
        egui::ScrollArea::vertical().auto_shrink([false, false]).show(ui, |ui| {
            for j in runner.jobs.iter().rev() {
                let state = j.state();
                egui::Frame::group(ui.style()).show(ui, |ui| {
                    ui.set_width(ui.available_width());
                    ui.horizontal(|ui| {
                        let (txt, col) = match &state {
                            JobState::Running => ("running", Color32::from_rgb(80, 140, 230)),
                            JobState::Done => ("done", Color32::from_rgb(60, 180, 90)),
                            JobState::Failed(_) => ("failed", Color32::from_rgb(220, 80, 60)),
                            JobState::Cancelled => ("cancelled", Color32::GRAY),
                        };
                        ui.colored_label(col, egui::RichText::new(txt).strong());
                        ui.label(format!("#{} {}", j.id, j.spec.title()));
                        ui.label(format!("{:.1} s", j.elapsed().as_secs_f64()));
                        if state == JobState::Running && ui.button("Cancel").clicked() {
                            cmds.push(Command::CancelJob(j.id));
                        }
                        let open = self.open_log == Some(j.id);
                        if ui.selectable_label(open, "Log").clicked() {
                            self.open_log = if open { None } else { Some(j.id) };
                        }
                    });
                    if state == JobState::Running {
                        let p = j.shared.progress.lock().unwrap().clone();
                        ui.add(egui::ProgressBar::new(p.fraction()).show_percentage().text(format!("{} {}/{} {}", p.what, p.pos, p.total, p.message)));
                    }
                    if let Some(out) = j.output() {
                        ui.label(&out.summary);
                        for o in &out.outputs {
                            ui.horizontal(|ui| {
                                ui.label("→");
                                ui.monospace(o.display().to_string());
                            });
                        }
                    }
                    if let JobState::Failed(e) = &state {
                        ui.colored_label(Color32::from_rgb(220, 80, 60), e);
                    }
                    if self.open_log == Some(j.id) {
                        let log = j.shared.log.lock().unwrap().clone();
                        egui::ScrollArea::vertical().id_salt(("log", j.id)).max_height(160.0).show(ui, |ui| {
                            for l in log {
                                ui.monospace(l);
                            }
                        });
                    }
                });
            }
        });
    }
}
