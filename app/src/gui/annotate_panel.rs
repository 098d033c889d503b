//! The Annotate panel: a virtualized thumbnail grid (decoded on a worker thread, a texture
//! cache), filters, the selected image large with the label form (the sentence generated
//! from the fields, editable, checked by the parser), a keyboard flow, undo/redo, every edit
//! saved at once, counts per state, a reviewer mode and agreement per field.

use super::Command;
use dexdiff_annotate::agreement::{corpus_agreement, FieldAgreement};
use dexdiff_annotate::{Corpus, ImageFilter, ImageRow, Label, ReviewState};
use dexdiff_core::{Direction, Skill, Structure};
use egui::{Color32, Key, Sense, Vec2};
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, HashSet, VecDeque};
use std::path::PathBuf;
use std::sync::mpsc::{Receiver, Sender};

/// Thumbnails kept as textures at most (an LRU); the grid shows far fewer at once.
const TEXTURE_CACHE: usize = 800;
pub const THUMB: u32 = 96;

/// The panel's persisted settings.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default)]
pub struct AnnotateSettings {
    pub corpus: String,
    pub annotator: String,
    pub reviewer: bool,
    pub filter: ImageFilter,
    pub thumb: f32,
}

impl Default for AnnotateSettings {
    fn default() -> Self {
        Self { corpus: "corpus/sim".into(), annotator: std::env::var("USER").unwrap_or_else(|_| "annotator".into()), reviewer: false, filter: ImageFilter::default(), thumb: 96.0 }
    }
}

/// One keyboard binding of the Annotate panel (also listed in the help overlay).
pub struct AnnotateKey {
    pub key: Key,
    pub shift: bool,
    pub keys: &'static str,
    pub action: &'static str,
    pub op: KeyOp,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum KeyOp {
    Next,
    Previous,
    Push(Direction),
    Structure(Option<Structure>),
    Submit,
    CopyPrevious,
    Accept,
    Reject,
}

/// The panel's keymap; `tests` check it has no collisions with itself or the global keys.
pub fn keymap() -> Vec<AnnotateKey> {
    use KeyOp::*;
    let k = |key, keys, action, op| AnnotateKey { key, shift: false, keys, action, op };
    vec![
        k(Key::J, "J / →", "next image", Next),
        k(Key::ArrowRight, "→", "next image", Next),
        k(Key::K, "K / ←", "previous image", Previous),
        k(Key::ArrowLeft, "←", "previous image", Previous),
        k(Key::Num1, "1", "push left", Push(Direction::Left)),
        k(Key::Num2, "2", "push right", Push(Direction::Right)),
        k(Key::Num3, "3", "push to the front", Push(Direction::Front)),
        k(Key::Num4, "4", "push to the back", Push(Direction::Back)),
        k(Key::E, "E", "structure: table edge", Structure(Some(dexdiff_core::Structure::Edge))),
        k(Key::W, "W", "structure: wall", Structure(Some(dexdiff_core::Structure::Wall))),
        k(Key::X, "X", "nothing in reach (no plan)", Structure(None)),
        k(Key::Enter, "Enter", "submit the label", Submit),
        k(Key::C, "C", "copy the previous image's label", CopyPrevious),
        k(Key::A, "A", "reviewer: accept", Accept),
        k(Key::R, "R", "reviewer: reject (type the reason, Enter)", Reject),
    ]
}

/// The decoder thread: paths in, small RGBA thumbnails out.
struct Thumbnailer {
    tx: Sender<(i64, PathBuf)>,
    rx: Receiver<(i64, Result<egui::ColorImage, String>)>,
}

impl Thumbnailer {
    fn start(ctx: egui::Context) -> Self {
        let (tx, job_rx) = std::sync::mpsc::channel::<(i64, PathBuf)>();
        let (res_tx, rx) = std::sync::mpsc::channel();
        std::thread::Builder::new()
            .name("thumbnails".into())
            .spawn(move || {
                // Newest requests first: the rows on screen now matter more than those scrolled past.
                let mut queue: VecDeque<(i64, PathBuf)> = VecDeque::new();
                loop {
                    while let Ok(j) = job_rx.try_recv() {
                        queue.push_front(j);
                    }
                    let Some((id, path)) = queue.pop_front().or_else(|| job_rx.recv().ok()) else { return };
                    let r = image::open(&path).map_err(|e| format!("{}: {e}", path.display())).map(|img| {
                        let t = img.thumbnail(THUMB, THUMB).to_rgba8();
                        egui::ColorImage::from_rgba_unmultiplied([t.width() as usize, t.height() as usize], t.as_raw())
                    });
                    if res_tx.send((id, r)).is_err() {
                        return;
                    }
                    ctx.request_repaint();
                }
            })
            .expect("spawn the thumbnail thread");
        Self { tx, rx }
    }
}

/// An open corpus with the panel's runtime state.
pub struct AnnotateSession {
    pub corpus: Corpus,
    pub rows: Vec<ImageRow>,
    pub selected: usize,
    /// The form: the label being edited for the selected image.
    pub form: Label,
    /// Whether the sentence was typed by hand (else it follows the fields).
    pub sentence_edited: bool,
    /// Whether the form shows the oracle's pre-filled draft (no person has saved it yet).
    pub prefilled: bool,
    pub undo: Vec<(i64, Option<Label>)>,
    pub redo: Vec<(i64, Option<Label>)>,
    pub counts: Vec<(ReviewState, usize)>,
    pub agreement: Vec<FieldAgreement>,
    pub reject_reason: Option<String>,
    pub message: Option<(bool, String)>,
    thumbs: HashMap<i64, egui::TextureHandle>,
    lru: VecDeque<i64>,
    pending: HashSet<i64>,
    failed: HashMap<i64, String>,
    large: Option<(i64, egui::TextureHandle)>,
    thumbnailer: Thumbnailer,
    /// Scroll the grid by this much each frame (the frame-time benchmark).
    pub auto_scroll: Option<f32>,
    scroll_offset: f32,
}

impl AnnotateSession {
    pub fn open(root: &std::path::Path, filter: &ImageFilter, ctx: &egui::Context) -> Result<Self, String> {
        let corpus = Corpus::open(root).map_err(|e| e.to_string())?;
        let mut s = Self {
            corpus,
            rows: vec![],
            selected: 0,
            form: Label::default(),
            sentence_edited: false,
            prefilled: false,
            undo: vec![],
            redo: vec![],
            counts: vec![],
            agreement: vec![],
            reject_reason: None,
            message: None,
            thumbs: HashMap::new(),
            lru: VecDeque::new(),
            pending: HashSet::new(),
            failed: HashMap::new(),
            large: None,
            thumbnailer: Thumbnailer::start(ctx.clone()),
            auto_scroll: None,
            scroll_offset: 0.0,
        };
        s.refresh(filter)?;
        Ok(s)
    }

    /// Re-reads the rows for `filter`, keeping the selected image when it is still listed.
    pub fn refresh(&mut self, filter: &ImageFilter) -> Result<(), String> {
        let keep = self.rows.get(self.selected).map(|r| r.id);
        self.rows = self.corpus.images(filter).map_err(|e| e.to_string())?;
        self.selected = keep.and_then(|id| self.rows.iter().position(|r| r.id == id)).unwrap_or(0).min(self.rows.len().saturating_sub(1));
        self.counts = self.corpus.counts().map_err(|e| e.to_string())?;
        self.agreement = corpus_agreement(&self.corpus).map_err(|e| e.to_string())?;
        self.load_form();
        Ok(())
    }

    pub fn current(&self) -> Option<&ImageRow> {
        self.rows.get(self.selected)
    }

    fn load_form(&mut self) {
        let current = self.current().and_then(|r| self.corpus.current_label(r.id).ok().flatten());
        self.prefilled = current.as_ref().is_some_and(|a| a.prefilled);
        self.form = current.map(|a| a.label).unwrap_or_default();
        if self.form.prompt.is_empty() && !self.form.object.is_empty() {
            self.form.prompt = dexdiff_planner::prompt(&self.form.object);
        }
        self.sentence_edited = !self.form.sentence.is_empty() && self.form.sentence != generated_sentence(&self.form);
        self.reject_reason = None;
    }

    pub fn select(&mut self, i: usize) {
        if i < self.rows.len() && i != self.selected {
            self.selected = i;
            self.load_form();
        }
    }

    fn refresh_row(&mut self) {
        if let Some(id) = self.current().map(|r| r.id) {
            if let Ok(Some(r)) = self.corpus.image(id) {
                self.rows[self.selected] = r;
            }
        }
        self.counts = self.corpus.counts().unwrap_or_default();
    }

    /// Saves the form as `annotator`'s label right away, remembering the previous label for undo.
    pub fn save(&mut self, annotator: &str) {
        let Some(id) = self.current().map(|r| r.id) else { return };
        if !self.sentence_edited {
            self.form.sentence = generated_sentence(&self.form);
        }
        let before = self.corpus.annotations(id).ok().and_then(|v| v.into_iter().find(|a| a.annotator == annotator).map(|a| a.label));
        match self.corpus.save_label(id, annotator, &self.form, false) {
            Ok(()) => {
                self.undo.push((id, before));
                self.redo.clear();
                self.message = None;
                self.prefilled = false;
            }
            Err(e) => self.message = Some((false, e.to_string())),
        }
        self.refresh_row();
    }

    fn restore(&mut self, annotator: &str, from_undo: bool) {
        let stack = if from_undo { &mut self.undo } else { &mut self.redo };
        let Some((id, label)) = stack.pop() else { return };
        let now = self.corpus.annotations(id).ok().and_then(|v| v.into_iter().find(|a| a.annotator == annotator).map(|a| a.label));
        if let Some(i) = self.rows.iter().position(|r| r.id == id) {
            self.selected = i;
        }
        let label = label.unwrap_or_default();
        match self.corpus.save_label(id, annotator, &label, false) {
            Ok(()) => {
                let other = if from_undo { &mut self.redo } else { &mut self.undo };
                other.push((id, now));
                self.message = Some((true, if from_undo { "undone".into() } else { "redone".into() }));
            }
            Err(e) => self.message = Some((false, e.to_string())),
        }
        self.load_form();
        self.refresh_row();
    }

    pub fn undo(&mut self, annotator: &str) {
        self.restore(annotator, true);
    }

    pub fn redo(&mut self, annotator: &str) {
        self.restore(annotator, false);
    }

    /// Submits the selected image's label after checking the sentence with the parser.
    pub fn submit(&mut self, annotator: &str) {
        let Some(id) = self.current().map(|r| r.id) else { return };
        if let Err(e) = sentence_check(&self.form) {
            self.message = Some((false, format!("not submitted: {e}")));
            return;
        }
        self.save(annotator);
        match self.corpus.set_state(id, ReviewState::Submitted, annotator, None) {
            Ok(()) => {
                self.message = Some((true, "submitted".into()));
                self.refresh_row();
                self.select(self.selected + 1);
            }
            Err(e) => {
                self.message = Some((false, e.to_string()));
                self.refresh_row();
            }
        }
    }

    pub fn review(&mut self, reviewer: &str, accept: bool, reason: Option<&str>) {
        let Some(id) = self.current().map(|r| r.id) else { return };
        let to = if accept { ReviewState::Accepted } else { ReviewState::Rejected };
        match self.corpus.set_state(id, to, reviewer, reason) {
            Ok(()) => {
                self.message = Some((true, format!("{to}")));
                self.reject_reason = None;
                self.refresh_row();
                self.agreement = corpus_agreement(&self.corpus).unwrap_or_default();
                self.select(self.selected + 1);
            }
            Err(e) => {
                self.message = Some((false, e.to_string()));
                self.refresh_row();
            }
        }
    }

    /// The previous image's label copied onto this one (and saved).
    pub fn copy_previous(&mut self, annotator: &str) {
        if self.selected == 0 {
            return;
        }
        let prev = self.rows[self.selected - 1].id;
        if let Ok(Some(a)) = self.corpus.current_label(prev) {
            self.form = a.label;
            self.sentence_edited = false;
            self.save(annotator);
        }
    }

    fn texture_for(&mut self, ctx: &egui::Context, row: &ImageRow) -> Option<egui::TextureId> {
        if let Some(t) = self.thumbs.get(&row.id) {
            let id = t.id();
            if let Some(p) = self.lru.iter().position(|&x| x == row.id) {
                self.lru.remove(p);
            }
            self.lru.push_back(row.id);
            return Some(id);
        }
        if !self.pending.contains(&row.id) && !self.failed.contains_key(&row.id) {
            self.pending.insert(row.id);
            let _ = self.thumbnailer.tx.send((row.id, self.corpus.image_path(row)));
        }
        let _ = ctx;
        None
    }

    fn receive_thumbnails(&mut self, ctx: &egui::Context) {
        while let Ok((id, r)) = self.thumbnailer.rx.try_recv() {
            self.pending.remove(&id);
            match r {
                Ok(img) => {
                    let t = ctx.load_texture(format!("thumb-{id}"), img, egui::TextureOptions::LINEAR);
                    self.thumbs.insert(id, t);
                    self.lru.push_back(id);
                    while self.lru.len() > TEXTURE_CACHE {
                        if let Some(old) = self.lru.pop_front() {
                            self.thumbs.remove(&old);
                        }
                    }
                }
                Err(e) => {
                    self.failed.insert(id, e);
                }
            }
        }
    }

    /// Thumbnails asked of the decoder and not back yet.
    pub fn pending_thumbnails(&self) -> usize {
        self.pending.len()
    }

    /// Thumbnails currently held as textures (bounded by the cache size).
    pub fn cached_textures(&self) -> usize {
        self.thumbs.len()
    }
}

/// The canonical sentence for the form's fields ("" when they do not make a plan yet).
pub fn generated_sentence(l: &Label) -> String {
    if l.object.is_empty() {
        return String::new();
    }
    if l.skill == Some(Skill::Push) && l.structure.is_none() && l.push.is_none() {
        return String::new();
    }
    match l.tuple() {
        Some(t) => dexdiff_planner::canonical_sentence(&t),
        None if l.structure.is_none() && l.skill.is_none() => dexdiff_planner::no_plan_sentence(&l.object),
        None => String::new(),
    }
}

/// The parser's reading of the sentence must match the fields.
pub fn sentence_check(l: &Label) -> Result<(), String> {
    let parsed = dexdiff_planner::parse(&l.sentence).map_err(|e| format!("the sentence does not parse: {e}"))?;
    match (parsed.tuple(), l.tuple()) {
        (Some(p), Some(f)) if *p == f => Ok(()),
        (None, None) => Ok(()),
        (p, f) => Err(format!(
            "the sentence says {} but the fields say {}",
            p.map(|t| t.to_string()).unwrap_or_else(|| "no plan".into()),
            f.map(|t| t.to_string()).unwrap_or_else(|| "no plan".into())
        )),
    }
}

fn state_colour(s: ReviewState) -> Color32 {
    match s {
        ReviewState::Todo => Color32::GRAY,
        ReviewState::Draft => Color32::from_rgb(230, 180, 60),
        ReviewState::Submitted => Color32::from_rgb(80, 140, 230),
        ReviewState::Accepted => Color32::from_rgb(60, 180, 90),
        ReviewState::Rejected => Color32::from_rgb(220, 80, 60),
    }
}

/// The panel: settings (persisted) plus the open session (runtime).
#[derive(Default)]
pub struct AnnotatePanel {
    pub session: Option<AnnotateSession>,
    pub error: Option<String>,
}

impl AnnotatePanel {
    pub fn open(&mut self, settings: &AnnotateSettings, ctx: &egui::Context) {
        match AnnotateSession::open(std::path::Path::new(&settings.corpus), &settings.filter, ctx) {
            Ok(s) => {
                self.session = Some(s);
                self.error = None;
            }
            Err(e) => self.error = Some(e),
        }
    }

    /// Keyboard flow; only when no text field has the keyboard.
    pub fn keys(&mut self, ctx: &egui::Context, settings: &AnnotateSettings) {
        let Some(s) = &mut self.session else { return };
        if ctx.egui_wants_keyboard_input() {
            // The reject reason field: Enter confirms.
            if s.reject_reason.is_some() && ctx.input(|i| i.key_pressed(Key::Enter)) {
                let reason = s.reject_reason.clone().unwrap_or_default();
                s.review(&settings.annotator, false, Some(&reason));
            }
            return;
        }
        let (undo, redo) = ctx.input_mut(|i| {
            let redo = i.consume_key(egui::Modifiers::COMMAND | egui::Modifiers::SHIFT, Key::Z) || i.consume_key(egui::Modifiers::COMMAND, Key::Y);
            let undo = i.consume_key(egui::Modifiers::COMMAND, Key::Z);
            (undo, redo)
        });
        if redo {
            s.redo(&settings.annotator);
        } else if undo {
            s.undo(&settings.annotator);
        }
        for k in keymap() {
            if !ctx.input_mut(|i| i.consume_key(egui::Modifiers::NONE, k.key)) {
                continue;
            }
            match k.op {
                KeyOp::Next => s.select(s.selected + 1),
                KeyOp::Previous => s.select(s.selected.saturating_sub(1)),
                KeyOp::Push(d) if !settings.reviewer => {
                    s.form.skill = Some(Skill::Push);
                    s.form.push = Some(d);
                    fill_defaults(&mut s.form);
                    s.save(&settings.annotator);
                }
                KeyOp::Structure(st) if !settings.reviewer => {
                    s.form.structure = st;
                    if st.is_none() {
                        s.form.skill = None;
                        s.form.push = None;
                        s.form.grasp_side = None;
                    } else {
                        s.form.skill = Some(Skill::Push);
                    }
                    fill_defaults(&mut s.form);
                    s.save(&settings.annotator);
                }
                KeyOp::Submit if !settings.reviewer => s.submit(&settings.annotator),
                KeyOp::CopyPrevious if !settings.reviewer => s.copy_previous(&settings.annotator),
                KeyOp::Accept if settings.reviewer => s.review(&settings.annotator, true, None),
                KeyOp::Reject if settings.reviewer => s.reject_reason = Some(String::new()),
                _ => {}
            }
        }
    }

    pub fn ui(&mut self, ui: &mut egui::Ui, settings: &mut AnnotateSettings, cmds: &mut Vec<Command>) {
        ui.horizontal_wrapped(|ui| {
            let label = ui.label("Corpus").id;
            ui.add(egui::TextEdit::singleline(&mut settings.corpus).desired_width(220.0)).labelled_by(label);
            if ui.button("Folder…").clicked() {
                cmds.push(Command::PickFolder(super::FileTarget::AnnotateCorpus));
            }
            if ui.button("Open").clicked() {
                cmds.push(Command::OpenCorpus);
            }
            if ui.button("Import images…").on_hover_text("PNG and JPEG; bad files are reported and skipped").clicked() {
                cmds.push(Command::PickFolder(super::FileTarget::AnnotateImport));
            }
            let label = ui.label("Annotator").id;
            ui.add(egui::TextEdit::singleline(&mut settings.annotator).desired_width(100.0)).labelled_by(label);
            ui.checkbox(&mut settings.reviewer, "reviewer mode");
        });
        if let Some(e) = &self.error {
            ui.colored_label(Color32::from_rgb(220, 80, 60), e);
        }
        let Some(s) = &mut self.session else {
            ui.label("Open a corpus folder (its corpus.sqlite is created if new), then import images or render a scene corpus.");
            return;
        };
        s.receive_thumbnails(ui.ctx());
        // Filters and counts.
        let mut changed = false;
        ui.horizontal_wrapped(|ui| {
            let label = ui.label("State").id;
            let cur = settings.filter.state.map(|s| s.as_str()).unwrap_or("all");
            egui::ComboBox::from_id_salt("ann-state")
                .selected_text(cur)
                .show_ui(ui, |ui| {
                    changed |= ui.selectable_value(&mut settings.filter.state, None, "all").changed();
                    for st in ReviewState::ALL {
                        changed |= ui.selectable_value(&mut settings.filter.state, Some(st), st.as_str()).changed();
                    }
                })
                .response
                .labelled_by(label);
            let label = ui.label("Source").id;
            let cur = settings.filter.source.clone().unwrap_or_else(|| "all".into());
            egui::ComboBox::from_id_salt("ann-source")
                .selected_text(cur)
                .show_ui(ui, |ui| {
                    changed |= ui.selectable_value(&mut settings.filter.source, None, "all").changed();
                    for src in ["rendered", "imported"] {
                        changed |= ui.selectable_value(&mut settings.filter.source, Some(src.to_string()), src).changed();
                    }
                })
                .response
                .labelled_by(label);
            for (name, field) in [("Scene", &mut settings.filter.scene), ("Label", &mut settings.filter.label)] {
                let mut text = field.clone().unwrap_or_default();
                let label = ui.label(name).id;
                if ui.add(egui::TextEdit::singleline(&mut text).desired_width(90.0)).labelled_by(label).changed() {
                    *field = (!text.trim().is_empty()).then(|| text.trim().to_string());
                    changed = true;
                }
            }
            ui.separator();
            for (st, n) in &s.counts {
                ui.colored_label(state_colour(*st), format!("{st} {n}"));
            }
            ui.label(format!("· {} shown", s.rows.len()));
        });
        if changed {
            if let Err(e) = s.refresh(&settings.filter) {
                s.message = Some((false, e));
            }
        }
        ui.separator();
        let avail = ui.available_size();
        let grid_w = (avail.x * 0.45).max(220.0);
        ui.horizontal_top(|ui| {
            ui.vertical(|ui| {
                ui.set_width(grid_w);
                ui.set_height(avail.y);
                grid(ui, s, settings.thumb);
            });
            ui.separator();
            ui.vertical(|ui| {
                detail(ui, s, settings);
            });
        });
    }
}

/// Fills the grasp side, prompt and object from what the fields imply.
fn fill_defaults(l: &mut Label) {
    if l.object.is_empty() {
        l.object = "book".into();
    }
    if l.prompt.is_empty() {
        l.prompt = dexdiff_planner::prompt(&l.object);
    }
    if let Some(t) = l.tuple() {
        l.grasp_side = Some(t.grasp_side());
    }
}

fn grid(ui: &mut egui::Ui, s: &mut AnnotateSession, thumb: f32) {
    let cell = thumb + 8.0;
    let cols = ((ui.available_width() / cell).floor() as usize).max(1);
    let nrows = s.rows.len().div_ceil(cols);
    let ctx = ui.ctx().clone();
    let mut area = egui::ScrollArea::vertical().id_salt("ann-grid").auto_shrink([false, false]);
    if let Some(step) = s.auto_scroll {
        s.scroll_offset = (s.scroll_offset + step) % (nrows as f32 * cell).max(1.0);
        area = area.vertical_scroll_offset(s.scroll_offset);
    }
    let mut clicked = None;
    area.show_rows(ui, cell, nrows, |ui, range| {
        for r in range {
            ui.horizontal(|ui| {
                for c in 0..cols {
                    let i = r * cols + c;
                    let Some(row) = s.rows.get(i).cloned() else { break };
                    let (rect, resp) = ui.allocate_exact_size(Vec2::splat(cell - 4.0), Sense::click());
                    let tex = s.texture_for(&ctx, &row);
                    let inner = rect.shrink(3.0);
                    match tex {
                        Some(t) => {
                            ui.painter().image(t, inner, egui::Rect::from_min_max(egui::pos2(0.0, 0.0), egui::pos2(1.0, 1.0)), Color32::WHITE);
                        }
                        None => {
                            ui.painter().rect_filled(inner, 2.0, ui.visuals().faint_bg_color);
                        }
                    }
                    let stroke = if i == s.selected { egui::Stroke::new(3.0, Color32::WHITE) } else { egui::Stroke::new(2.0, state_colour(row.state)) };
                    ui.painter().rect_stroke(rect.shrink(1.0), 2.0, stroke, egui::StrokeKind::Inside);
                    if resp.clicked() {
                        clicked = Some(i);
                    }
                }
            });
        }
    });
    if let Some(i) = clicked {
        s.select(i);
    }
}

fn detail(ui: &mut egui::Ui, s: &mut AnnotateSession, settings: &mut AnnotateSettings) {
    let Some(row) = s.current().cloned() else {
        ui.label("No images match the filter.");
        return;
    };
    ui.horizontal(|ui| {
        ui.strong(format!("image {} of {}", s.selected + 1, s.rows.len()));
        ui.colored_label(state_colour(row.state), row.state.as_str());
        ui.label(format!("{} · {}×{} · {}", row.path, row.width, row.height, row.source));
    });
    if let Some(r) = &row.reject_reason {
        ui.colored_label(Color32::from_rgb(220, 80, 60), format!("rejected by {}: {r}", row.reviewer.as_deref().unwrap_or("?")));
    }
    // The selected image, large (decoded here: one image, once per selection).
    if s.large.as_ref().map(|l| l.0) != Some(row.id) {
        s.large = image::open(s.corpus.image_path(&row)).ok().map(|img| {
            let t = img.to_rgba8();
            let ci = egui::ColorImage::from_rgba_unmultiplied([t.width() as usize, t.height() as usize], t.as_raw());
            (row.id, ui.ctx().load_texture("ann-large", ci, egui::TextureOptions::LINEAR))
        });
    }
    if let Some((_, tex)) = &s.large {
        let size = tex.size_vec2();
        let scale = (ui.available_width() / size.x).min(360.0 / size.y).min(3.0);
        ui.image((tex.id(), size * scale));
    }
    if s.prefilled {
        ui.colored_label(Color32::from_rgb(230, 180, 60), "pre-filled by the oracle (a draft, not a human label): check it and submit");
    }
    let reviewer = settings.reviewer;
    let mut edited = false;
    ui.add_enabled_ui(!reviewer && row.state != ReviewState::Accepted, |ui| {
        egui::Grid::new("ann-form").num_columns(2).show(ui, |ui| {
            let label = ui.label("Prompt").id;
            edited |= ui.add(egui::TextEdit::singleline(&mut s.form.prompt).desired_width(320.0)).labelled_by(label).lost_focus();
            ui.end_row();
            let label = ui.label("Object").id;
            let r = ui.add(egui::TextEdit::singleline(&mut s.form.object).desired_width(120.0)).labelled_by(label);
            edited |= r.lost_focus();
            ui.end_row();
            let label = ui.label("Skill").id;
            egui::ComboBox::from_id_salt("ann-skill")
                .selected_text(s.form.skill.map(|k| format!("{k:?}").to_lowercase()).unwrap_or_else(|| "none (no plan)".into()))
                .show_ui(ui, |ui| {
                    edited |= ui.selectable_value(&mut s.form.skill, Some(Skill::Push), "push").changed();
                    edited |= ui.selectable_value(&mut s.form.skill, Some(Skill::Grasp), "grasp").changed();
                    edited |= ui.selectable_value(&mut s.form.skill, None, "none (no plan)").changed();
                })
                .response
                .labelled_by(label);
            ui.end_row();
            let label = ui.label("Structure").id;
            egui::ComboBox::from_id_salt("ann-structure")
                .selected_text(s.form.structure.map(|x| x.to_string()).unwrap_or_else(|| "nothing in reach".into()))
                .show_ui(ui, |ui| {
                    edited |= ui.selectable_value(&mut s.form.structure, Some(Structure::Edge), "edge").changed();
                    edited |= ui.selectable_value(&mut s.form.structure, Some(Structure::Wall), "wall").changed();
                    edited |= ui.selectable_value(&mut s.form.structure, None, "nothing in reach").changed();
                })
                .response
                .labelled_by(label);
            ui.end_row();
            for (name, field) in [("Push direction", 0), ("Grasp side", 1)] {
                let label = ui.label(name).id;
                let v = if field == 0 { &mut s.form.push } else { &mut s.form.grasp_side };
                egui::ComboBox::from_id_salt(("ann-dir", field))
                    .selected_text(v.map(|d| d.to_string()).unwrap_or_else(|| "-".into()))
                    .show_ui(ui, |ui| {
                        for d in Direction::ALL {
                            edited |= ui.selectable_value(v, Some(d), d.as_str()).changed();
                        }
                        edited |= ui.selectable_value(v, None, "-").changed();
                    })
                    .response
                    .labelled_by(label);
                ui.end_row();
            }
            let label = ui.label("Sentence").id;
            let r = ui.add(egui::TextEdit::multiline(&mut s.form.sentence).desired_rows(2).desired_width(320.0)).labelled_by(label);
            if r.changed() {
                s.sentence_edited = !s.form.sentence.is_empty();
            }
            edited |= r.lost_focus();
            ui.end_row();
        });
    });
    if edited {
        if let Some(t) = s.form.tuple() {
            s.form.grasp_side.get_or_insert(t.grasp_side());
        }
        s.save(&settings.annotator);
    }
    match sentence_check(&s.form) {
        Ok(()) => ui.colored_label(Color32::from_rgb(60, 180, 90), format!("parser: {}", s.form.tuple().map(|t| t.to_string()).unwrap_or_else(|| "no plan".into()))),
        Err(e) => ui.colored_label(Color32::from_rgb(220, 140, 60), format!("parser: {e}")),
    };
    for p in s.form.problems() {
        ui.weak(format!("• {p}"));
    }
    ui.horizontal(|ui| {
        if !reviewer {
            if ui.button("Submit (Enter)").clicked() {
                s.submit(&settings.annotator);
            }
            if ui.button("Copy previous (C)").clicked() {
                s.copy_previous(&settings.annotator);
            }
            if ui.add_enabled(!s.undo.is_empty(), egui::Button::new("Undo")).clicked() {
                s.undo(&settings.annotator);
            }
            if ui.add_enabled(!s.redo.is_empty(), egui::Button::new("Redo")).clicked() {
                s.redo(&settings.annotator);
            }
        } else {
            if ui.button("Accept (A)").clicked() {
                s.review(&settings.annotator, true, None);
            }
            if ui.button("Reject (R)").clicked() {
                s.reject_reason = Some(String::new());
            }
        }
    });
    if let Some(reason) = &mut s.reject_reason {
        let mut confirm = false;
        ui.horizontal(|ui| {
            let label = ui.label("Reason").id;
            let r = ui.add(egui::TextEdit::singleline(reason).hint_text("why, for the annotator")).labelled_by(label);
            r.request_focus();
            confirm = ui.button("Reject").clicked();
        });
        if confirm {
            let reason = reason.clone();
            s.review(&settings.annotator, false, Some(&reason));
        }
    }
    if let Some((ok, m)) = &s.message {
        ui.colored_label(if *ok { Color32::from_rgb(60, 180, 90) } else { Color32::from_rgb(220, 80, 60) }, m);
    }
    ui.separator();
    ui.collapsing("Agreement (images labelled twice)", |ui| {
        egui::Grid::new("ann-agreement").striped(true).show(ui, |ui| {
            ui.strong("field");
            ui.strong("pairs");
            ui.strong("agreement");
            ui.strong("Cohen's κ");
            ui.end_row();
            for f in &s.agreement {
                ui.label(&f.field);
                ui.label(f.pairs.to_string());
                ui.label(if f.pairs == 0 { "-".into() } else { format!("{:.0}%", 100.0 * f.observed) });
                ui.label(if f.pairs == 0 { "-".into() } else { format!("{:.2}", f.kappa) });
                ui.end_row();
            }
        });
    });
}
