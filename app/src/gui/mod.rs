//! The studio window (eframe/egui, wgpu renderer). Structure after egui's demo app: the
//! persisted [`StudioState`] is apart from runtime resources (job threads, the rollout
//! worker, textures); panels draw from state and return [`Command`]s that run after the frame.

pub mod annotate_panel;
pub mod background;
pub mod dispatch_panel;
pub mod job_runner;
pub mod jobs_panel;
pub mod plans_panel;
pub mod rollout;
pub mod rollout_panel;

use crate::jobs::JobSpec;
use job_runner::JobRunner;
use rollout::{RolloutCommand, RolloutSession};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// The side bar's panels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Panel {
    Rollout,
    Annotate,
    Dispatch,
    Jobs,
    Plans,
}

impl Panel {
    pub const ALL: [Panel; 5] = [Panel::Rollout, Panel::Annotate, Panel::Dispatch, Panel::Jobs, Panel::Plans];
    pub fn label(self) -> &'static str {
        match self {
            Panel::Rollout => "Rollout",
            Panel::Annotate => "Annotate",
            Panel::Dispatch => "Dispatch",
            Panel::Jobs => "Jobs",
            Panel::Plans => "Plans",
        }
    }
}

/// Where a file or folder picked in a dialog goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FileTarget {
    RolloutSpec,
    RolloutCheckpoint,
    JobData,
    JobCheckpoint,
    AnnotateCorpus,
    AnnotateImport,
}

/// Side effects a panel asks for; they run after the frame.
#[derive(Debug, Clone)]
pub enum Command {
    ShowPanel(Panel),
    Rollout(RolloutCommand),
    StartJob(JobSpec),
    CancelJob(usize),
    PickFile(FileTarget),
    PickFolder(FileTarget),
    ToggleHelp,
    ToggleTheme,
    /// Open (or create) the corpus named in the Annotate panel.
    OpenCorpus,
    /// Show this rollout in the Rollout panel and play it (a dispatch preview's replay).
    ReplayInRollout(rollout::RolloutRequest),
    /// Run the heuristic planner over the Plans panel's corpus (the eval-planner job).
    /// Run this planner ("vlm" or "heuristic") over the Plans panel's corpus, as a job.
    StartPlannerBatch(String),
    /// Open this corpus image in the Annotate panel for review.
    ReviewInAnnotate(PathBuf, i64),
}

/// Everything that survives a restart (eframe persistence).
#[derive(Clone, Serialize, Deserialize)]
#[serde(default)]
pub struct StudioState {
    pub panel: Panel,
    pub dark: bool,
    pub rollout: rollout_panel::RolloutPanel,
    pub jobs: jobs_panel::JobsPanel,
    pub annotate: annotate_panel::AnnotateSettings,
    pub dispatch: dispatch_panel::DispatchSettings,
    pub plans: plans_panel::PlansSettings,
    /// The size the MuJoCo viewport renders at.
    pub render_size: (usize, usize),
}

impl Default for StudioState {
    fn default() -> Self {
        Self {
            panel: Panel::Rollout,
            dark: true,
            rollout: Default::default(),
            jobs: Default::default(),
            annotate: Default::default(),
            dispatch: Default::default(),
            plans: Default::default(),
            render_size: (640, 480),
        }
    }
}

/// One keyboard shortcut: what it does, for the help overlay.
pub struct Shortcut {
    pub keys: &'static str,
    pub action: &'static str,
    pub shortcut: egui::KeyboardShortcut,
    /// Only when no text field has the keyboard.
    pub bare: bool,
}

/// A MuJoCo render as an egui image (for a texture).
pub fn color_image(img: &dexdiff_sim::render::RgbImage) -> egui::ColorImage {
    egui::ColorImage::from_rgb([img.width, img.height], &img.data)
}

pub fn shortcuts() -> Vec<Shortcut> {
    use egui::{Key, KeyboardShortcut as K, Modifiers as M};
    vec![
        Shortcut { keys: "F1", action: "show or hide this help", shortcut: K::new(M::NONE, Key::F1), bare: false },
        Shortcut { keys: "Ctrl+1", action: "Rollout panel", shortcut: K::new(M::COMMAND, Key::Num1), bare: false },
        Shortcut { keys: "Ctrl+2", action: "Annotate panel", shortcut: K::new(M::COMMAND, Key::Num2), bare: false },
        Shortcut { keys: "Ctrl+3", action: "Dispatch panel", shortcut: K::new(M::COMMAND, Key::Num3), bare: false },
        Shortcut { keys: "Ctrl+4", action: "Jobs panel", shortcut: K::new(M::COMMAND, Key::Num4), bare: false },
        Shortcut { keys: "Ctrl+5", action: "Plans panel", shortcut: K::new(M::COMMAND, Key::Num5), bare: false },
        Shortcut { keys: "Esc", action: "STOP the executing plan (any panel)", shortcut: K::new(M::NONE, Key::Escape), bare: false },
        Shortcut { keys: "Ctrl+T", action: "light / dark theme", shortcut: K::new(M::COMMAND, Key::T), bare: false },
        Shortcut { keys: "Ctrl+L", action: "load the rollout (scene, seed, controller)", shortcut: K::new(M::COMMAND, Key::L), bare: false },
        Shortcut { keys: "Space", action: "play / pause the rollout", shortcut: K::new(M::NONE, Key::Space), bare: true },
        Shortcut { keys: "N", action: "single-step the rollout", shortcut: K::new(M::NONE, Key::N), bare: true },
        Shortcut { keys: "R", action: "reset the rollout", shortcut: K::new(M::NONE, Key::R), bare: true },
        Shortcut { keys: "[ / ]", action: "denoising inspector: previous / next iteration", shortcut: K::new(M::NONE, Key::OpenBracket), bare: true },
    ]
}

/// The application: persisted state plus runtime resources.
pub struct StudioApp {
    pub state: StudioState,
    pub runner: JobRunner,
    pub rollout: RolloutSession,
    pub help_open: bool,
    pub annotate: annotate_panel::AnnotatePanel,
    pub dispatch: dispatch_panel::DispatchPanel,
    pub plans: plans_panel::PlansPanel,
    /// The import job whose end refreshes the Annotate panel.
    import_job: Option<usize>,
    ctx: egui::Context,
    last_frame_s: f32,
}

impl StudioApp {
    pub fn new(ctx: &egui::Context, state: StudioState) -> Self {
        Self::with_recorder(ctx, state, None)
    }

    /// The app with the rollout recorded (e.g. to a rerun `.rrd`).
    pub fn with_recorder(ctx: &egui::Context, state: StudioState, recorder: Option<Box<dyn crate::record::RolloutRecorder>>) -> Self {
        let c = ctx.clone();
        let rollout = RolloutSession::start(state.render_size.0, state.render_size.1, recorder, move || c.request_repaint());
        rollout.send(RolloutCommand::Speed(state.rollout.speed));
        rollout.send(RolloutCommand::View(state.rollout.view.clone()));
        ctx.set_theme(if state.dark { egui::Theme::Dark } else { egui::Theme::Light });
        Self {
            state,
            runner: JobRunner::default(),
            rollout,
            help_open: false,
            annotate: Default::default(),
            dispatch: Default::default(),
            plans: Default::default(),
            import_job: None,
            ctx: ctx.clone(),
            last_frame_s: 0.0,
        }
    }

    /// Draws one frame into `ui` and then runs the commands the panels returned.
    pub fn show(&mut self, ui: &mut egui::Ui) {
        let t0 = std::time::Instant::now();
        self.runner.poll();
        if let Some(id) = self.import_job {
            if self.runner.get(id).is_some_and(|j| j.state() != job_runner::JobState::Running) {
                self.import_job = None;
                if let (Some(s), Some(j)) = (&mut self.annotate.session, self.runner.get(id)) {
                    let _ = s.refresh(&self.state.annotate.filter);
                    s.message = Some((j.output().is_some(), j.output().map(|o| o.summary).unwrap_or_else(|| format!("{:?}", j.state()))));
                }
            }
        }
        let mut cmds = Vec::new();
        self.shortcuts(ui.ctx(), &mut cmds);
        if self.state.panel == Panel::Annotate {
            self.annotate.keys(ui.ctx(), &self.state.annotate);
        }
        let snap = self.rollout.snapshot();
        egui::Panel::bottom("status-bar").show(ui, |ui| {
            ui.horizontal(|ui| {
                ui.label(format!(
                    "{} · seed {} · step {}/{}",
                    if snap.scenario.is_empty() { "no scene" } else { &snap.scenario },
                    snap.loaded.as_ref().map(|r| r.seed).unwrap_or(0),
                    snap.step,
                    snap.horizon
                ));
                ui.separator();
                let running = self.runner.running();
                ui.label(format!("{running} job{} running", if running == 1 { "" } else { "s" }));
                if let Some(j) = self.runner.jobs.iter().rev().find(|j| j.state() == job_runner::JobState::Running) {
                    let p = j.shared.progress.lock().unwrap().fraction();
                    ui.add(egui::ProgressBar::new(p).desired_width(120.0).text(j.spec.name()));
                }
                ui.with_layout(egui::Layout::right_to_left(egui::Align::Center), |ui| {
                    ui.label(format!("frame {:.1} ms", self.last_frame_s * 1000.0));
                    if ui.small_button("F1 help").clicked() {
                        cmds.push(Command::ToggleHelp);
                    }
                });
            });
        });
        egui::Panel::left("side-bar").resizable(false).default_size(130.0).show(ui, |ui| {
            ui.heading("DexDiff");
            ui.separator();
            for p in Panel::ALL {
                if ui.selectable_label(self.state.panel == p, p.label()).clicked() {
                    cmds.push(Command::ShowPanel(p));
                }
            }
            ui.separator();
            let theme = if self.state.dark { "Light theme" } else { "Dark theme" };
            if ui.button(theme).clicked() {
                cmds.push(Command::ToggleTheme);
            }
        });
        egui::CentralPanel::default().show(ui, |ui| match self.state.panel {
            Panel::Rollout => self.state.rollout.ui(ui, &snap, &mut cmds),
            Panel::Annotate => self.annotate.ui(ui, &mut self.state.annotate, &mut cmds),
            Panel::Dispatch => self.dispatch.ui(ui, &mut self.state.dispatch, &mut cmds),
            Panel::Jobs => self.state.jobs.ui(ui, &self.runner, &mut cmds),
            Panel::Plans => self.plans.ui(ui, &mut self.state.plans, &self.runner, &snap, &mut cmds),
        });
        if self.help_open {
            let mut open = true;
            egui::Window::new("Keyboard shortcuts").open(&mut open).collapsible(false).show(ui.ctx(), |ui| {
                egui::Grid::new("help-grid").striped(true).show(ui, |ui| {
                    for s in shortcuts() {
                        ui.monospace(s.keys);
                        ui.label(s.action);
                        ui.end_row();
                    }
                    ui.strong("In the Annotate panel");
                    ui.end_row();
                    let mut seen = std::collections::HashSet::new();
                    for k in annotate_panel::keymap() {
                        if seen.insert(k.action) {
                            ui.monospace(k.keys);
                            ui.label(k.action);
                            ui.end_row();
                        }
                    }
                    ui.monospace("Ctrl+Z / Ctrl+Shift+Z");
                    ui.label("undo / redo the last label edit");
                    ui.end_row();
                });
                ui.label("Viewport: left-drag orbits, right-drag pans, the wheel zooms.");
            });
            self.help_open = open;
        }
        for c in cmds {
            self.apply(c);
        }
        self.last_frame_s = t0.elapsed().as_secs_f32();
        if self.runner.running() > 0 {
            // Progress bars move without events from the user.
            ui.ctx().request_repaint_after(std::time::Duration::from_millis(200));
        }
    }

    fn shortcuts(&mut self, ctx: &egui::Context, cmds: &mut Vec<Command>) {
        let typing = ctx.egui_wants_keyboard_input();
        for s in shortcuts() {
            // Bare keys belong to the Rollout panel; elsewhere they are the panel's own keys.
            if s.bare && (typing || self.state.panel != Panel::Rollout) {
                continue;
            }
            if ctx.input_mut(|i| i.consume_shortcut(&s.shortcut)) {
                match s.keys {
                    "F1" => cmds.push(Command::ToggleHelp),
                    "Ctrl+1" => cmds.push(Command::ShowPanel(Panel::Rollout)),
                    "Ctrl+2" => cmds.push(Command::ShowPanel(Panel::Annotate)),
                    "Ctrl+3" => cmds.push(Command::ShowPanel(Panel::Dispatch)),
                    "Ctrl+4" => cmds.push(Command::ShowPanel(Panel::Jobs)),
                    "Ctrl+5" => cmds.push(Command::ShowPanel(Panel::Plans)),
                    "Esc" => self.dispatch.stop.store(true, std::sync::atomic::Ordering::SeqCst),
                    "Ctrl+T" => cmds.push(Command::ToggleTheme),
                    "Ctrl+L" => cmds.push(Command::Rollout(RolloutCommand::Load(self.state.rollout.current_request()))),
                    "Space" => {
                        let playing = self.rollout.snapshot().playing;
                        cmds.push(Command::Rollout(if playing { RolloutCommand::Pause } else { RolloutCommand::Play }));
                    }
                    "N" => cmds.push(Command::Rollout(RolloutCommand::Step)),
                    "R" => cmds.push(Command::Rollout(RolloutCommand::Reset)),
                    "[ / ]" => self.state.rollout.denoise_index = self.state.rollout.denoise_index.map(|i| i.saturating_sub(1)),
                    _ => {}
                }
            }
        }
        if !typing && self.state.panel == Panel::Rollout && ctx.input_mut(|i| i.consume_key(egui::Modifiers::NONE, egui::Key::CloseBracket)) {
            let n = self.rollout.snapshot().denoise.map(|d| d.iterations.len()).unwrap_or(0);
            self.state.rollout.denoise_index = self.state.rollout.denoise_index.map(|i| (i + 1).min(n.saturating_sub(1)));
        }
    }

    pub fn apply(&mut self, cmd: Command) {
        match cmd {
            Command::ShowPanel(p) => self.state.panel = p,
            Command::Rollout(c) => self.rollout.send(c),
            Command::StartJob(spec) => {
                let c = self.ctx.clone();
                self.runner.start(spec, move || c.request_repaint());
            }
            Command::CancelJob(id) => {
                if let Some(j) = self.runner.get(id) {
                    j.cancel();
                }
            }
            Command::ToggleHelp => self.help_open = !self.help_open,
            Command::OpenCorpus => self.annotate.open(&self.state.annotate, &self.ctx),
            Command::StartPlannerBatch(planner) => {
                let ck = self.state.plans.vlm_checkpoint.trim();
                let checkpoint = (!ck.is_empty()).then(|| PathBuf::from(ck));
                let spec = JobSpec::EvalPlanner(crate::jobs::planner::EvalPlannerJob {
                    corpus: self.state.plans.corpus.clone().into(),
                    planner: planner.clone(),
                    checkpoint,
                    split: None,
                    limit: 0,
                    out: None,
                });
                let c = self.ctx.clone();
                self.plans.batch_job = Some((self.runner.start(spec, move || c.request_repaint()), planner));
            }
            Command::ReviewInAnnotate(corpus, id) => {
                self.state.annotate.corpus = corpus.display().to_string();
                self.state.annotate.filter = Default::default();
                self.annotate.open(&self.state.annotate, &self.ctx);
                if let Some(s) = &mut self.annotate.session {
                    if let Some(i) = s.rows.iter().position(|r| r.id == id) {
                        s.select(i);
                    }
                }
                self.state.panel = Panel::Annotate;
            }
            Command::ReplayInRollout(req) => {
                self.state.rollout.request = req.clone();
                self.state.rollout.use_target = req.target_return.is_some();
                self.rollout.send(RolloutCommand::Load(req));
                self.rollout.send(RolloutCommand::Play);
                self.state.panel = Panel::Rollout;
            }
            Command::ToggleTheme => {
                self.state.dark = !self.state.dark;
                self.ctx.set_theme(if self.state.dark { egui::Theme::Dark } else { egui::Theme::Light });
            }
            Command::PickFile(target) => {
                let d = rfd::FileDialog::new().add_filter("scenario spec", &["toml"]).set_directory(std::env::current_dir().unwrap_or_default());
                if let Some(p) = d.pick_file() {
                    self.set_path(target, p);
                }
            }
            Command::PickFolder(target) => {
                if let Some(p) = rfd::FileDialog::new().set_directory(std::env::current_dir().unwrap_or_default()).pick_folder() {
                    self.set_path(target, p);
                }
            }
        }
    }

    /// Imports files or folders into the open corpus as a job (progress, cancel, log).
    pub fn start_import(&mut self, paths: Vec<PathBuf>) {
        let spec = JobSpec::CorpusImport(crate::jobs::corpus::ImportJob {
            corpus: self.state.annotate.corpus.clone().into(),
            paths,
            actor: self.state.annotate.annotator.clone(),
        });
        let c = self.ctx.clone();
        self.import_job = Some(self.runner.start(spec, move || c.request_repaint()));
    }

    fn set_path(&mut self, target: FileTarget, p: PathBuf) {
        let s = p.display().to_string();
        match target {
            FileTarget::AnnotateCorpus => {
                self.state.annotate.corpus = s;
                self.annotate.open(&self.state.annotate, &self.ctx);
            }
            FileTarget::AnnotateImport => self.start_import(vec![p]),
            FileTarget::RolloutSpec => self.state.rollout.request.scenario = s,
            FileTarget::RolloutCheckpoint => self.state.rollout.request.checkpoint = Some(p),
            FileTarget::JobData => self.state.jobs.form.data = s,
            FileTarget::JobCheckpoint => self.state.jobs.form.checkpoint = s,
        }
    }
}

impl eframe::App for StudioApp {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.show(ui);
    }

    fn save(&mut self, storage: &mut dyn eframe::Storage) {
        eframe::set_value(storage, eframe::APP_KEY, &self.state);
    }

    fn on_exit(&mut self, _gl: Option<&eframe::glow::Context>) {
        self.runner.cancel_all_and_wait();
    }
}

/// Options for the window.
pub struct GuiOptions {
    /// Load this rollout when the window opens.
    pub rollout: Option<rollout::RolloutRequest>,
    /// Save a screenshot of the window here after `screenshot_after` frames, then quit.
    pub screenshot: Option<PathBuf>,
    /// Play the loaded rollout to its end.
    pub play: bool,
    /// Start with this panel.
    pub panel: Option<Panel>,
    /// Record the rollouts to this rerun `.rrd`.
    pub rrd: Option<PathBuf>,
    /// Measure this many frames (while the rollout plays, or while the Annotate grid
    /// scrolls when the panel is annotate), print the frame times, then quit.
    pub bench_frames: Option<usize>,
    /// Open this annotation corpus in the Annotate panel.
    pub corpus: Option<PathBuf>,
    /// Use egui's OpenGL renderer instead of wgpu (much faster on a software rasterizer).
    pub glow: bool,
    /// The window's inner size.
    pub window: [f32; 2],
}

/// Opens the studio window. Without a display it returns a clear error instead of panicking.
pub fn run(opts: GuiOptions) -> anyhow::Result<()> {
    if std::env::var_os("DISPLAY").is_none() && std::env::var_os("WAYLAND_DISPLAY").is_none() {
        anyhow::bail!(
            "no display: DISPLAY and WAYLAND_DISPLAY are unset, so the studio window cannot open. \
             Run jobs with `studio --headless <job>` (see `studio --help`), or start the window under a virtual display: \
             xvfb-run -a -s \"-screen 0 1600x1000x24\" studio"
        );
    }
    let recorder = opts.rrd.as_deref().map(crate::record::open_rrd).transpose()?;
    let options = eframe::NativeOptions {
        renderer: if opts.glow { eframe::Renderer::Glow } else { eframe::Renderer::Wgpu },
        viewport: egui::ViewportBuilder::default().with_title("DexDiff Studio").with_inner_size(opts.window).with_min_inner_size([800.0, 560.0]),
        ..Default::default()
    };
    let mut options = options;
    if opts.bench_frames.is_some() {
        // A benchmark measures the studio, not the display's refresh.
        options.wgpu_options.surface.present_mode = eframe::wgpu::PresentMode::AutoNoVsync;
    }
    eframe::run_native(
        "dexdiff-studio",
        options,
        Box::new(move |cc| {
            // Benchmarks and screenshots start from the defaults, so they do not depend on the last session.
            let fresh = opts.bench_frames.is_some() || opts.screenshot.is_some();
            let mut state: StudioState =
                if fresh { StudioState::default() } else { cc.storage.and_then(|s| eframe::get_value(s, eframe::APP_KEY)).unwrap_or_default() };
            if let Some(p) = opts.panel {
                state.panel = p;
            }
            if let Some(c) = &opts.corpus {
                state.annotate.corpus = c.display().to_string();
            }
            let mut app = StudioApp::with_recorder(&cc.egui_ctx, state, recorder);
            let annotate_bench = opts.bench_frames.is_some() && app.state.panel == Panel::Annotate;
            let plans_bench = opts.bench_frames.is_some() && app.state.panel == Panel::Plans;
            if let (Some(c), Panel::Plans) = (&opts.corpus, app.state.panel) {
                // The Plans panel on the corpus's first image, both planners run; a benchmark
                // also plans the whole corpus in the background (with the VLM when one ships).
                app.state.plans.corpus = c.display().to_string();
                if app.plans.open_corpus_image(&app.state.plans, 1).is_ok() {
                    if let Some(p) = app.plans.image.as_ref().and_then(|i| i.prompt.clone()) {
                        app.state.plans.prompt = p;
                    }
                    app.plans.run_planners(&app.state.plans, &cc.egui_ctx);
                }
                if opts.bench_frames.is_some() {
                    app.apply(Command::StartPlannerBatch(if crate::jobs::planner::default_vlm_checkpoint().is_some() {
                        "vlm".into()
                    } else {
                        "heuristic".into()
                    }));
                }
            }
            if opts.corpus.is_some() && app.state.panel != Panel::Plans {
                app.annotate.open(&app.state.annotate, &cc.egui_ctx);
                if let (true, Some(s)) = (annotate_bench, &mut app.annotate.session) {
                    s.auto_scroll = Some(37.0);
                }
            }
            let expect_rollout = opts.rollout.is_some();
            if let Some(req) = opts.rollout {
                app.state.rollout.request = req.clone();
                app.rollout.send(RolloutCommand::Load(req));
                if opts.play || (opts.bench_frames.is_some() && !annotate_bench) {
                    app.rollout.send(RolloutCommand::Speed(60.0));
                    app.rollout.send(RolloutCommand::Play);
                }
            }
            Ok(Box::new(ScreenshotWrapper {
                app,
                shot: opts.screenshot,
                play: opts.play,
                expect_rollout,
                written: Default::default(),
                frames: 0,
                asked: false,
                bench: opts.bench_frames.map(|n| FrameBench { want: n, annotate: annotate_bench || plans_bench, ..Default::default() }),
            }))
        }),
    )
    .map_err(|e| anyhow::anyhow!("the studio window could not start: {e}"))
}

/// The app plus an optional "screenshot once settled, then quit" for GUI checks under Xvfb.
struct ScreenshotWrapper {
    app: StudioApp,
    shot: Option<PathBuf>,
    play: bool,
    expect_rollout: bool,
    written: Arc<AtomicBool>,
    frames: usize,
    asked: bool,
    bench: Option<FrameBench>,
}

/// Frame intervals measured while a rollout plays.
#[derive(Default)]
struct FrameBench {
    want: usize,
    /// Measuring the Annotate grid scrolling (else a playing rollout).
    annotate: bool,
    last: Option<std::time::Instant>,
    intervals: Vec<f64>,
    /// Time spent building the UI each frame (the rest is egui's tessellation and the GPU).
    ui_times: Vec<f64>,
    reported: bool,
    viewport_frames: (u64, u64),
    started: Option<std::time::Instant>,
}

impl FrameBench {
    fn report(&self, size: (usize, usize), images: usize, textures: usize) -> String {
        let mut v = self.intervals.clone();
        v.sort_by(|a, b| a.total_cmp(b));
        let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize] * 1e3;
        let mean = v.iter().sum::<f64>() / v.len() as f64 * 1e3;
        let secs = self.started.map(|t| t.elapsed().as_secs_f64()).unwrap_or(1.0);
        let ui_ms = self.ui_times.iter().sum::<f64>() / self.ui_times.len().max(1) as f64 * 1e3;
        if self.annotate {
            return format!(
                "studio frame time over {} frames scrolling the Annotate grid of {images} images ({textures} thumbnails cached): mean {:.1} ms ({:.0} fps), p50 {:.1} ms, p95 {:.1} ms, max {:.1} ms; building the UI {ui_ms:.2} ms of it",
                v.len(),
                mean,
                1e3 / mean,
                q(0.5),
                q(0.95),
                q(1.0)
            );
        }
        format!(
            "studio frame time over {} frames with the viewport at {}×{} and a rollout playing: mean {:.1} ms ({:.0} fps), p50 {:.1} ms, p95 {:.1} ms, max {:.1} ms; building the UI {ui_ms:.2} ms of it; {:.1} new viewport images/s",
            v.len(),
            size.0,
            size.1,
            mean,
            1e3 / mean,
            q(0.5),
            q(0.95),
            q(1.0),
            (self.viewport_frames.1 - self.viewport_frames.0) as f64 / secs
        )
    }
}

impl ScreenshotWrapper {
    /// The window is worth a picture: the rollout (if any) has loaded, played out when asked.
    fn settled(&self) -> bool {
        let s = self.app.rollout.snapshot();
        if s.error.is_some() {
            return true;
        }
        let loaded = !self.expect_rollout || (s.loaded.is_some() && s.frame.is_some());
        let thumbnails = self.app.annotate.session.as_ref().is_none_or(|a| a.pending_thumbnails() == 0) && !*self.app.plans.running.lock().unwrap();
        s.busy.is_none() && loaded && thumbnails && (!self.play || s.episode.is_some())
    }
}

impl eframe::App for ScreenshotWrapper {
    fn ui(&mut self, ui: &mut egui::Ui, frame: &mut eframe::Frame) {
        self.app.ui(ui, frame);
        if let Some(b) = &mut self.bench {
            let ctx = ui.ctx().clone();
            let snap = self.app.rollout.snapshot();
            if !b.annotate && snap.episode.is_some() {
                // Keep a rollout playing for as long as the measurement runs.
                self.app.rollout.send(RolloutCommand::Reset);
                self.app.rollout.send(RolloutCommand::Play);
            }
            if snap.playing || b.annotate {
                let now = std::time::Instant::now();
                if let Some(t) = b.last {
                    b.intervals.push((now - t).as_secs_f64());
                } else {
                    b.started = Some(now);
                    b.viewport_frames.0 = snap.frame_id;
                }
                b.last = Some(now);
                b.ui_times.push(self.app.last_frame_s as f64);
                b.viewport_frames.1 = snap.frame_id;
            }
            if b.intervals.len() >= b.want && !b.reported {
                b.reported = true;
                let (images, textures) = self.app.annotate.session.as_ref().map(|s| (s.rows.len(), s.cached_textures())).unwrap_or((0, 0));
                if self.app.state.panel == Panel::Plans {
                    let p = self.app.runner.jobs.last().map(|j| j.shared.progress.lock().unwrap().clone()).unwrap_or_default();
                    let mut r = b.report(self.app.state.render_size, images, textures);
                    r = r.replace(
                        "scrolling the Annotate grid of 0 images (0 thumbnails cached)",
                        &format!("on the Plans panel while eval-planner runs in the background ({}/{} images planned by then)", p.pos, p.total),
                    );
                    println!("{r}");
                } else {
                    println!("{}", b.report(self.app.state.render_size, images, textures));
                }
                ctx.send_viewport_cmd(egui::ViewportCommand::Close);
            }
            ctx.request_repaint();
        }
        let Some(path) = self.shot.clone() else {
            return;
        };
        self.frames += 1;
        let ctx = ui.ctx().clone();
        if self.written.load(std::sync::atomic::Ordering::SeqCst) {
            ctx.send_viewport_cmd(egui::ViewportCommand::Close);
        } else if !self.asked && self.frames >= 10 && self.settled() {
            self.asked = true;
            let (written, c) = (self.written.clone(), ctx.clone());
            let cb = egui::ScreenshotCallback::new(move |img| {
                let [w, h] = img.size;
                let rgba: Vec<u8> = img.pixels.iter().flat_map(|c| c.to_array()).collect();
                match dexdiff_sim::render::write_png(&path, w, h, &rgba, png::ColorType::Rgba) {
                    Ok(()) => eprintln!("studio: wrote a {w}×{h} screenshot to {}", path.display()),
                    Err(e) => eprintln!("studio: cannot write the screenshot {}: {e}", path.display()),
                }
                written.store(true, std::sync::atomic::Ordering::SeqCst);
                c.request_repaint();
            });
            ctx.send_viewport_cmd(egui::ViewportCommand::Screenshot(cb));
        }
        ctx.request_repaint_after(std::time::Duration::from_millis(50));
    }

    fn save(&mut self, storage: &mut dyn eframe::Storage) {
        self.app.save(storage);
    }

    fn on_exit(&mut self, gl: Option<&eframe::glow::Context>) {
        self.app.on_exit(gl);
    }
}
