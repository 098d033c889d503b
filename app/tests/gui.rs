//! The studio window driven through egui_kittest (headless: no display, real MuJoCo physics
//! and rendering on the worker threads): the rollout panel's play/step/reset and metrics, the
//! denoising inspector with a real checkpoint, jobs started and cancelled from the GUI, the
//! help overlay, and the clear refusal without a display.

use egui_kittest::kittest::Queryable;
use egui_kittest::Harness;
use std::path::PathBuf;
use std::process::Command as Process;
use std::time::{Duration, Instant};
use studio::gui::job_runner::JobState;
use studio::gui::rollout::{ControllerChoice, RolloutCommand};
use studio::gui::{shortcuts, Command, Panel, StudioApp, StudioState};

type App = Option<StudioApp>;

fn harness(state: StudioState) -> Harness<'static, App> {
    let mut initial = Some(state);
    Harness::builder().with_size([1500.0, 1000.0]).build_ui_state(
        move |ui, app: &mut App| {
            if app.is_none() {
                *app = Some(StudioApp::new(ui.ctx(), initial.take().unwrap_or_default()));
            }
            app.as_mut().unwrap().show(ui);
        },
        None,
    )
}

fn app<'h>(h: &'h Harness<'_, App>) -> &'h StudioApp {
    h.state().as_ref().expect("the app starts on the first frame")
}

fn app_mut<'h>(h: &'h mut Harness<'_, App>) -> &'h mut StudioApp {
    h.state_mut().as_mut().expect("the app starts on the first frame")
}

/// Steps frames until `cond` holds (the work happens on worker threads).
fn wait_for(h: &mut Harness<'_, App>, what: &str, secs: u64, cond: impl Fn(&StudioApp) -> bool) {
    let t0 = Instant::now();
    loop {
        h.step();
        if cond(app(h)) {
            h.step();
            return;
        }
        assert!(t0.elapsed() < Duration::from_secs(secs), "timed out after {secs} s waiting for {what}; rollout: {:?}", app(h).rollout.snapshot().error);
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn studio_bin() -> Process {
    Process::new(env!("CARGO_BIN_EXE_studio"))
}

#[test]
fn the_rollout_panel_loads_steps_resets_and_plays_the_expert_to_success() {
    let mut h = harness(StudioState::default());
    h.step();
    h.get_by_label("Load").click();
    wait_for(&mut h, "the scene to load", 60, |a| a.rollout.snapshot().frame.is_some());
    let s = app(&h).rollout.snapshot();
    assert_eq!((s.scenario.as_str(), s.step, s.plan.as_str()), ("basic", 0, "right<book, edge>"));
    let f = s.frame.unwrap();
    assert_eq!((f.width, f.height), (640, 480));
    assert!(f.data.iter().any(|&v| v > 40), "the viewport shows the rendered scene");

    h.get_by_label("Step").click();
    wait_for(&mut h, "one step", 30, |a| a.rollout.snapshot().step == 1);
    // The keyboard single-steps too (N), and R resets.
    h.key_press(egui::Key::N);
    wait_for(&mut h, "a second step", 30, |a| a.rollout.snapshot().step == 2);
    assert_eq!(app(&h).rollout.snapshot().rewards.len(), 2);
    h.get_by_label("Reset").click();
    wait_for(&mut h, "the reset", 30, |a| a.rollout.snapshot().step == 0 && a.rollout.snapshot().rewards.is_empty());

    h.state_mut().as_mut().unwrap().apply(Command::Rollout(RolloutCommand::Speed(500.0)));
    h.get_by_label("Play").click();
    wait_for(&mut h, "the episode to end", 120, |a| a.rollout.snapshot().episode.is_some());
    let s = app(&h).rollout.snapshot();
    let e = s.episode.clone().unwrap();
    assert!(e.success, "the scripted expert succeeds on basic seed 1: {e:?}");
    assert_eq!(s.step, s.horizon);
    assert_eq!(s.rewards.len(), s.horizon);
    assert_eq!(s.distance.len(), s.horizon);
    assert!(*s.distance.last().unwrap() < 0.2, "D at the end {:?}", s.distance.last());
    // The realized return-to-go starts at the episode's return and ends at the last reward.
    let rtg = s.realized_rtg().unwrap();
    assert!((rtg[0] - e.episode_return).abs() < 1e-3, "{} vs {}", rtg[0], e.episode_return);
    assert!((rtg.last().unwrap() - s.rewards.last().unwrap()).abs() < 1e-4);
    assert!(h.query_by_label("SUCCESS").is_some(), "the final metrics show the outcome");
    assert!(h.query_by_label_contains("lift").is_some());
    // Play stays off once the episode is over.
    assert!(!s.playing);
}

#[test]
fn a_bad_checkpoint_is_reported_in_the_panel_and_nothing_else_changes() {
    let mut st = StudioState::default();
    st.rollout.request.controller = ControllerChoice::Policy;
    st.rollout.request.checkpoint = Some(PathBuf::from("/nonexistent/run"));
    let mut h = harness(st);
    h.step();
    h.get_by_label("Load").click();
    wait_for(&mut h, "the error", 60, |a| a.rollout.snapshot().error.is_some());
    let err = app(&h).rollout.snapshot().error.unwrap();
    assert!(err.contains("/nonexistent/run"), "the error names the path: {err}");
    assert!(h.query_by_label_contains("/nonexistent/run").is_some(), "and the panel shows it");
}

/// A tiny GCAD trained on a 4-episode dataset, in its own folder per caller (tests run in parallel).
fn tiny_checkpoint(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dexdiff-gui-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let data = dir.join("data");
    let run = dir.join("run");
    let ok = |mut c: Process| {
        let o = c.output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    let mut c = studio_bin();
    c.args(["--headless", "--json", "collect", "--scenario", "basic", "--episodes", "4", "--out"]).arg(&data);
    ok(c);
    let mut c = studio_bin();
    c.args(["--headless", "--json", "train", "--method", "gcad", "--preset", "tiny", "--steps", "20", "--data"]).arg(&data).arg("--out").arg(&run);
    ok(c);
    run
}

#[test]
fn the_denoising_inspector_shows_every_iteration_of_a_real_checkpoint() {
    let run = tiny_checkpoint("denoise");
    let mut st = StudioState::default();
    st.rollout.request.controller = ControllerChoice::Policy;
    st.rollout.request.checkpoint = Some(run.clone());
    let mut h = harness(st);
    h.step();
    h.get_by_label("Load").click();
    wait_for(&mut h, "the policy to load", 60, |a| a.rollout.snapshot().frame.is_some());
    assert!(app(&h).rollout.snapshot().target_return.is_some(), "a policy rollout has a target return");
    h.get_by_label("Step").click();
    wait_for(&mut h, "a policy step", 60, |a| a.rollout.snapshot().step == 1);
    let s = app(&h).rollout.snapshot();
    let d = s.denoise.expect("the policy's first chunk has a trace");
    let cfg = dexdiff_policy::checkpoint::load_config(&run.join("checkpoint")).unwrap();
    assert_eq!(d.iterations.len(), cfg.inference_steps + 1, "A^K … A^0");
    assert_eq!(d.iterations[0].0, cfg.diffusion_steps, "the trace starts from pure noise at k = K");
    assert_eq!(d.iterations.last().unwrap().0, 0);
    assert!(d.iterations.iter().all(|(_, c)| c.len() == cfg.pred_horizon && c.iter().all(|a| a.len() == 6)));
    // The gripper path: the start plus one point per action from the first executed one.
    assert_eq!(d.path(0).len(), cfg.pred_horizon - (cfg.obs_horizon - 1) + 1);
    assert_eq!(s.rtg.len(), 1, "the conditioning return-to-go is plotted per step");
    assert!(h.query_by_label_contains("Denoising inspector").is_some());
    // '[' walks back through the iterations.
    let last = d.iterations.len() - 1;
    h.state_mut().as_mut().unwrap().state.rollout.denoise_index = Some(last);
    h.key_press(egui::Key::OpenBracket);
    h.run_steps(3);
    assert_eq!(app(&h).state.rollout.denoise_index, Some(last - 1));
    assert!(h.query_by_label_contains(&format!("k = {}", d.iterations[last - 1].0)).is_some());
}

#[test]
fn jobs_start_from_the_gui_show_their_result_and_can_be_cancelled() {
    let mut h = harness(StudioState::default());
    h.step();
    h.get_by_label("Jobs").click();
    h.run_steps(3);
    assert_eq!(app(&h).state.panel, Panel::Jobs);
    // The form's default: the scripted expert on basic, seed 1 — the same job as `studio --headless sim`.
    h.get_by_label("Start sim").click();
    wait_for(&mut h, "the sim job", 120, |a| a.runner.jobs.len() == 1 && a.runner.jobs[0].state() != JobState::Running);
    let j = &app(&h).runner.jobs[0];
    assert_eq!(j.state(), JobState::Done, "{:?}", j.state());
    let out = j.output().unwrap();
    assert!(out.summary.contains("success=true"), "{}", out.summary);
    assert!(h.query_by_label_contains("success=true").is_some(), "the result is shown");
    assert!(j.shared.log.lock().unwrap().iter().any(|l| l.contains("\"job\":\"sim\"")), "the log keeps the config");

    // A long expert evaluation, cancelled from its row.
    h.get_by_label("expert").click();
    h.run_steps(3);
    h.state_mut().as_mut().unwrap().state.jobs.form.episodes = 400;
    h.step();
    h.get_by_label("Start expert").click();
    wait_for(&mut h, "the expert job to start", 30, |a| a.runner.jobs.len() == 2 && a.runner.jobs[1].shared.progress.lock().unwrap().total == 400);
    h.get_by_label("Cancel").click();
    wait_for(&mut h, "the cancellation", 60, |a| a.runner.jobs[1].state() != JobState::Running);
    assert_eq!(app(&h).runner.jobs[1].state(), JobState::Cancelled);
    assert!(app(&h).runner.jobs[1].shared.progress.lock().unwrap().pos < 400);
    assert!(h.query_by_label("cancelled").is_some());
}

#[test]
fn the_help_overlay_lists_every_shortcut_and_none_collide() {
    let mut h = harness(StudioState::default());
    h.step();
    assert!(h.query_by_label("Keyboard shortcuts").is_none());
    h.key_press(egui::Key::F1);
    h.run_steps(3);
    assert!(h.query_by_label("Keyboard shortcuts").is_some());
    for s in shortcuts() {
        assert!(h.query_by_label(s.action).is_some(), "help lists '{}'", s.action);
    }
    let mut seen = std::collections::HashSet::new();
    for s in shortcuts() {
        assert!(
            seen.insert((
                s.shortcut.modifiers.command,
                s.shortcut.modifiers.ctrl,
                s.shortcut.modifiers.shift,
                s.shortcut.modifiers.alt,
                s.shortcut.logical_key
            )),
            "{} is bound twice",
            s.keys
        );
    }
    // Ctrl+2 … Ctrl+4 switch panels.
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::Num2);
    h.run_steps(3);
    assert_eq!(app(&h).state.panel, Panel::Annotate);
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::Num3);
    h.run_steps(3);
    assert_eq!(app(&h).state.panel, Panel::Dispatch);
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::Num4);
    h.run_steps(3);
    assert_eq!(app(&h).state.panel, Panel::Jobs);
}

#[test]
fn without_a_display_the_window_refuses_clearly() {
    let o = studio_bin().env_remove("DISPLAY").env_remove("WAYLAND_DISPLAY").output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("no display") && err.contains("--headless"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn the_persisted_state_round_trips() {
    let mut st = StudioState::default();
    st.panel = Panel::Jobs;
    st.dark = false;
    st.rollout.request.seed = 42;
    st.jobs.form.out = "runs/x".into();
    let back: StudioState = serde_json::from_str(&serde_json::to_string(&st).unwrap()).unwrap();
    assert_eq!((back.panel, back.dark, back.rollout.request.seed, back.jobs.form.out.as_str()), (Panel::Jobs, false, 42, "runs/x"));
    // An older or partial file still loads, with defaults for what it lacks.
    let partial: StudioState = serde_json::from_str(r#"{"panel":"Jobs"}"#).unwrap();
    assert_eq!(partial.panel, Panel::Jobs);
    assert_eq!(partial.rollout.request.scenario, "basic");
}

/// Runs the real window under Xvfb and returns its screenshot (RGBA, width, height).
fn window_screenshot(name: &str, args: &[&str]) -> (Vec<u8>, usize, usize) {
    let dir = std::env::temp_dir().join(format!("dexdiff-window-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("xdg")).unwrap();
    let png_path = dir.join(format!("{name}.png"));
    let o = Process::new("xvfb-run")
        .args(["-a", "-s", "-screen 0 1600x1000x24"])
        .arg(env!("CARGO_BIN_EXE_studio"))
        .args(args)
        .arg("--screenshot")
        .arg(&png_path)
        // A fresh settings folder: the window starts from its defaults.
        .env("XDG_DATA_HOME", &dir)
        .env("XDG_RUNTIME_DIR", dir.join("xdg"))
        .output()
        .expect("xvfb-run is installed by scripts/setup.sh");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&png_path).unwrap()));
    let mut reader = dec.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgba);
    buf.truncate(info.buffer_size());
    (buf, info.width as usize, info.height as usize)
}

#[test]
fn the_window_under_xvfb_shows_the_rendered_scene_and_the_jobs_panel() {
    let (img, w, h) = window_screenshot("rollout", &["--scenario", "basic", "--seed", "1"]);
    assert!(w >= 800 && h >= 560, "{w}×{h}");
    let px = |x: usize, y: usize| &img[4 * (y * w + x)..4 * (y * w + x) + 3];
    let distinct: std::collections::HashSet<[u8; 3]> =
        (0..h).step_by(7).flat_map(|y| (0..w).step_by(7).map(move |x| (x, y))).map(|(x, y)| [px(x, y)[0], px(x, y)[1], px(x, y)[2]]).collect();
    assert!(distinct.len() > 200, "a real rendering, not a blank window ({} colours)", distinct.len());
    // The viewport shows the scene: the red book and the wooden table, from MuJoCo's renderer.
    let count = |f: &dyn Fn(&[u8]) -> bool| (0..h).flat_map(|y| (0..w).map(move |x| (x, y))).filter(|&(x, y)| f(px(x, y))).count();
    let book = count(&|p| p[0] > 150 && p[1] < 60 && p[2] < 60);
    let table = count(&|p| p[0] > 150 && p[0] < 220 && p[1] > 120 && p[1] < 180 && p[2] > 80 && p[2] < 140);
    assert!(book > 1000, "book pixels: {book}");
    assert!(table > 20_000, "table pixels: {table}");

    let (img, w, h) = window_screenshot("jobs", &["--panel", "jobs"]);
    let distinct: std::collections::HashSet<&[u8]> =
        (0..h).step_by(5).flat_map(|y| (0..w).step_by(5).map(move |x| (x, y))).map(|(x, y)| &img[4 * (y * w + x)..4 * (y * w + x) + 3]).collect();
    assert!(distinct.len() > 20, "the jobs panel is drawn ({} colours)", distinct.len());
}

fn small_corpus(name: &str, n: usize) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dexdiff-annotate-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let src = dir.join("src");
    std::fs::create_dir_all(&src).unwrap();
    for i in 0..n {
        image::RgbImage::from_fn(64, 48, |x, y| image::Rgb([(x * 4) as u8, (y * 5) as u8, (i * 60) as u8])).save(src.join(format!("{i}.png"))).unwrap();
    }
    let root = dir.join("corpus");
    let mut c = dexdiff_annotate::Corpus::open(&root).unwrap();
    let files = dexdiff_annotate::import::list_images(&src).unwrap();
    dexdiff_annotate::import::import_files(&mut c, &files, "test", |_, _| true).unwrap();
    root
}

fn annotate_harness(root: &std::path::Path, who: &str) -> Harness<'static, App> {
    let mut st = StudioState::default();
    st.panel = Panel::Annotate;
    st.annotate.corpus = root.display().to_string();
    st.annotate.annotator = who.into();
    let mut h = harness(st);
    h.step();
    h.state_mut().as_mut().unwrap().apply(Command::OpenCorpus);
    h.run_steps(3);
    assert!(app(&h).annotate.session.is_some(), "{:?}", app(&h).annotate.error);
    h
}

fn press(h: &mut Harness<'_, App>, key: egui::Key) {
    h.key_press(key);
    h.run_steps(2);
}

#[test]
fn an_annotator_labels_submits_undoes_and_goes_on_with_keys_only() {
    let root = small_corpus("keys", 3);
    let mut h = annotate_harness(&root, "ann");
    let id = |h: &Harness<'_, App>, i: usize| app(h).annotate.session.as_ref().unwrap().rows[i].id;
    let (a, b, c) = (id(&h, 0), id(&h, 1), id(&h, 2));
    // Image 1: 2 = push right, E = table edge, Enter = submit (and move on).
    press(&mut h, egui::Key::Num2);
    press(&mut h, egui::Key::E);
    {
        let s = app(&h).annotate.session.as_ref().unwrap();
        assert_eq!(s.form.sentence, "Push the book to the right to the edge of the table, and grasp it from the right.");
        assert_eq!(s.corpus.image(a).unwrap().unwrap().state, dexdiff_annotate::ReviewState::Draft, "saved at once, as a draft");
    }
    assert!(h.query_by_label_contains("parser: right<book, edge>").is_some(), "the parser confirms the sentence");
    press(&mut h, egui::Key::Enter);
    {
        let s = app(&h).annotate.session.as_ref().unwrap();
        assert_eq!(s.corpus.image(a).unwrap().unwrap().state, dexdiff_annotate::ReviewState::Submitted);
        assert_eq!(s.selected, 1, "submit moves to the next image");
    }
    // Image 2: 1 = left, W = wall; undo takes it back, redo restores it.
    press(&mut h, egui::Key::Num1);
    press(&mut h, egui::Key::W);
    let tuple = |h: &Harness<'_, App>, img| {
        app(h).annotate.session.as_ref().unwrap().corpus.human_label(img).unwrap().and_then(|l| l.label.tuple()).map(|t| t.to_string())
    };
    assert_eq!(tuple(&h, b).as_deref(), Some("left<book, wall>"));
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::Z);
    h.run_steps(2);
    assert_eq!(tuple(&h, b), None, "undo: back to the label before W (left, no structure)");
    h.key_press_modifiers(egui::Modifiers::COMMAND | egui::Modifiers::SHIFT, egui::Key::Z);
    h.run_steps(2);
    assert_eq!(tuple(&h, b).as_deref(), Some("left<book, wall>"), "redo");
    press(&mut h, egui::Key::Enter);
    // Image 3: C copies image 2's label; J/K move without changing anything.
    assert_eq!(app(&h).annotate.session.as_ref().unwrap().selected, 2);
    press(&mut h, egui::Key::C);
    assert_eq!(tuple(&h, c).as_deref(), Some("left<book, wall>"));
    press(&mut h, egui::Key::K);
    assert_eq!(app(&h).annotate.session.as_ref().unwrap().selected, 1);
    press(&mut h, egui::Key::J);
    assert_eq!(app(&h).annotate.session.as_ref().unwrap().selected, 2);
    // Every edit is in the event log.
    let events = app(&h).annotate.session.as_ref().unwrap().corpus.events(None).unwrap();
    assert!(events.iter().filter(|e| e.kind == "label").count() >= 7);
}

#[test]
fn a_reviewer_accepts_and_rejects_with_a_reason() {
    let root = small_corpus("review", 2);
    {
        let mut c = dexdiff_annotate::Corpus::open(&root).unwrap();
        for row in c.images(&Default::default()).unwrap() {
            let t = dexdiff_core::PlanTuple::new(dexdiff_core::Direction::Right, "book", dexdiff_core::Structure::Edge);
            c.save_label(row.id, "ann", &dexdiff_annotate::Label::of_plan(&t, dexdiff_planner::canonical_sentence(&t)), false).unwrap();
            c.set_state(row.id, dexdiff_annotate::ReviewState::Submitted, "ann", None).unwrap();
        }
    }
    let mut h = annotate_harness(&root, "rev");
    h.state_mut().as_mut().unwrap().state.annotate.reviewer = true;
    h.run_steps(2);
    // Keys that edit do nothing in reviewer mode.
    press(&mut h, egui::Key::Num1);
    let s = app(&h).annotate.session.as_ref().unwrap();
    let (a, b) = (s.rows[0].id, s.rows[1].id);
    assert_eq!(s.corpus.human_label(a).unwrap().unwrap().label.push, Some(dexdiff_core::Direction::Right));
    press(&mut h, egui::Key::A);
    let state = |h: &Harness<'_, App>, i| app(h).annotate.session.as_ref().unwrap().corpus.image(i).unwrap().unwrap();
    assert_eq!(state(&h, a).state, dexdiff_annotate::ReviewState::Accepted);
    assert_eq!(state(&h, a).reviewer.as_deref(), Some("rev"));
    // R opens the reason field; the typed reason goes with the rejection.
    press(&mut h, egui::Key::R);
    h.get_by_label("Reason").type_text("the wall is closer");
    h.run_steps(2);
    h.key_press(egui::Key::Enter);
    h.run_steps(3);
    let row = state(&h, b);
    assert_eq!(row.state, dexdiff_annotate::ReviewState::Rejected);
    assert_eq!(row.reject_reason.as_deref(), Some("the wall is closer"));
    assert!(h.query_by_label_contains("accepted 1").is_some() && h.query_by_label_contains("rejected 1").is_some(), "the counts per state update");
}

#[test]
fn the_annotator_cannot_accept_their_own_label() {
    let root = small_corpus("own", 1);
    let mut h = annotate_harness(&root, "ann");
    press(&mut h, egui::Key::Num2);
    press(&mut h, egui::Key::E);
    press(&mut h, egui::Key::Enter);
    h.state_mut().as_mut().unwrap().state.annotate.reviewer = true;
    press(&mut h, egui::Key::K);
    press(&mut h, egui::Key::A);
    let s = app(&h).annotate.session.as_ref().unwrap();
    assert_eq!(s.corpus.image(s.rows[0].id).unwrap().unwrap().state, dexdiff_annotate::ReviewState::Submitted);
    assert!(s.message.as_ref().is_some_and(|(ok, m)| !ok && m.contains("another person")), "{:?}", s.message);
}

#[test]
fn the_annotate_keymap_has_no_collisions() {
    // Keys that work everywhere (F1 and the Ctrl shortcuts) are never reused by the panel,
    // and no panel key does two different things.
    let global: Vec<egui::KeyboardShortcut> = shortcuts().iter().filter(|s| !s.bare).map(|s| s.shortcut).collect();
    let mut seen = std::collections::HashMap::new();
    for k in studio::gui::annotate_panel::keymap() {
        if let Some(prev) = seen.insert((k.shift, k.key), k.op) {
            assert_eq!(prev, k.op, "{:?} bound to two actions", k.key);
        }
        assert!(!global.iter().any(|g| g.logical_key == k.key && g.modifiers.is_none()), "{:?} is a global key", k.key);
    }
    assert!(seen.len() >= 14);
}

#[test]
fn an_operator_previews_approves_dispatches_and_stops_a_plan() {
    let dir = std::env::temp_dir().join(format!("dexdiff-gui-dispatch-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut st = StudioState::default();
    st.panel = Panel::Dispatch;
    st.dispatch.operator = "olga".into();
    st.dispatch.planner = "oracle".into();
    st.dispatch.audit = dir.join("audit.sqlite").display().to_string();
    let mut h = harness(st);
    h.run_steps(2);
    assert!(h.query_by_label_contains("does not replace the robot's hardware emergency stop").is_some());
    // The planner works on a worker thread; the plan is queued when it answers.
    h.get_by_label("Propose").click();
    wait_for(&mut h, "the proposal", 60, |a| !a.dispatch.proposing() && !a.dispatch.queue.is_empty());
    let stage = |h: &Harness<'_, App>| app(h).dispatch.queue[0].flow.lock().unwrap().stage;
    assert_eq!(stage(&h), studio::dispatch::Stage::Proposed);
    // Dispatch is not offered before an approval.
    h.get_by_label("Preview in sim").click();
    wait_for(&mut h, "the preview", 60, |a| {
        a.dispatch.queue[0].busy.lock().unwrap().is_none() && a.dispatch.queue[0].flow.try_lock().is_ok_and(|f| f.stage == studio::dispatch::Stage::Previewed)
    });
    // The preview replays in the Rollout viewport: the same episode, re-run deterministically.
    let preview = app(&h).dispatch.queue[0].flow.lock().unwrap().preview.clone().unwrap();
    h.get_by_label("Replay preview in the viewport").click();
    h.run_steps(3);
    assert_eq!(app(&h).state.panel, Panel::Rollout);
    h.state_mut().as_mut().unwrap().apply(Command::Rollout(RolloutCommand::Speed(500.0)));
    wait_for(&mut h, "the replay", 120, |a| a.rollout.snapshot().episode.is_some());
    let replay = app(&h).rollout.snapshot();
    assert_eq!(replay.distance, preview.distance, "the replay is the previewed episode");
    h.state_mut().as_mut().unwrap().apply(Command::ShowPanel(Panel::Dispatch));
    h.run_steps(3);
    // Approval takes two deliberate steps.
    h.get_by_label("Approve…").click();
    h.run_steps(3);
    assert_eq!(stage(&h), studio::dispatch::Stage::Previewed, "one click is not an approval");
    h.get_by_label("Confirm approval").click();
    h.run_steps(3);
    assert_eq!(stage(&h), studio::dispatch::Stage::Approved);
    h.get_by_label("Dispatch to SimRobot").click();
    // STOP as soon as the robot has moved a few actions.
    wait_for(&mut h, "motion", 60, |a| a.dispatch.queue[0].progress.load(std::sync::atomic::Ordering::SeqCst) >= 3);
    h.get_by_label("STOP").click();
    wait_for(&mut h, "the stop", 60, |a| a.dispatch.queue[0].busy.lock().unwrap().is_none());
    assert_eq!(stage(&h), studio::dispatch::Stage::Stopped);
    let log = studio::dispatch::AuditLog::open(&dir.join("audit.sqlite")).unwrap();
    let ev: Vec<String> = log.entries(None).unwrap().into_iter().map(|e| e.event).collect();
    assert_eq!(ev, ["proposed", "previewed", "approved", "start-check", "dispatched", "stopped"]);
    assert!(log.entries(None).unwrap().iter().filter(|e| e.event != "proposed").all(|e| e.actor == "olga"));
}

#[test]
fn the_jobs_form_builds_every_job_the_command_line_runs() {
    use studio::gui::jobs_panel::{JobForm, JobKind};
    let mut f = JobForm::default();
    for (k, name) in [
        (JobKind::Sim, "sim"),
        (JobKind::Expert, "expert"),
        (JobKind::Collect, "collect"),
        (JobKind::Train, "train"),
        (JobKind::Eval, "eval"),
        (JobKind::CorpusRender, "corpus render"),
        (JobKind::CorpusExport, "corpus export"),
        (JobKind::EvalPlanner, "eval-planner"),
        (JobKind::TrainPlanner, "train-planner"),
        (JobKind::FinetunePlanner, "finetune-planner"),
    ] {
        f.kind = k;
        let spec = f.spec().unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(spec.name(), name);
        // The same config the CLI would write: it round-trips through JSON.
        let back: studio::jobs::JobSpec = serde_json::from_str(&serde_json::to_string(&spec).unwrap()).unwrap();
        assert_eq!(back.name(), name);
    }
    // A missing required field is said, not guessed.
    f.kind = JobKind::Train;
    f.data.clear();
    assert_eq!(f.spec().unwrap_err(), "the dataset folder is required");
}

#[test]
fn the_plans_panel_runs_both_planners_and_opens_a_disagreement() {
    let dir = std::env::temp_dir().join(format!("dexdiff-plans-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    // Randomized layouts: object kinds, edges and walls on any side, each with its oracle label.
    let job = studio::jobs::corpus::RenderJob {
        out: dir.clone(),
        n: 16,
        scenarios: vec!["basic".into()],
        size: 224,
        camera: "front".into(),
        seed: 0,
        threads: 2,
        layouts: Some(dexdiff_sim::layouts::LayoutStyle::Lab),
    };
    studio::jobs::corpus::render(&job, &studio::jobs::Silent).unwrap();
    // Image 1 with a plan (a "nothing in reach" label has no tuple to click).
    let corpus = dexdiff_annotate::Corpus::open(&dir).unwrap();
    let (first_id, label) =
        (1..=16).find_map(|id| corpus.current_label(id).unwrap().and_then(|a| a.label.tuple()).map(|t| (id, t))).expect("some layout has a plan");
    let mut st = StudioState::default();
    st.panel = Panel::Plans;
    st.plans.corpus = dir.display().to_string();
    st.plans.prompt = dexdiff_planner::prompt(&label.object);
    let mut h = harness(st);
    h.run_steps(2);
    let settings = app(&h).state.plans.clone();
    app_mut(&mut h).plans.open_corpus_image(&settings, first_id).unwrap();
    h.run_steps(3);
    assert!(app(&h).plans.image.is_some(), "{:?}", app(&h).plans.message);
    assert!(h.query_by_label_contains(&format!("label: {label}")).is_some());
    h.get_by_label("Run planners").click();
    wait_for(&mut h, "the planners", 30, |a| a.plans.answers.lock().unwrap().len() == 2 && !*a.plans.running.lock().unwrap());
    h.run_steps(2);
    // Both planners answer with a sentence and its parsed tuple (or the reason there is none).
    let answers = app(&h).plans.answers.lock().unwrap().clone();
    for a in &answers {
        assert!(!a.sentence.is_empty(), "{}: {:?}", a.planner, a.tuple);
        assert!(h.query_by_label(&a.sentence).is_some(), "{}'s sentence is shown", a.planner);
    }
    let vlm = answers.iter().find(|a| a.planner == "vlm").unwrap();
    assert!(vlm.tuple.is_ok(), "the shipped VLM's answer parses: {:?}", vlm.tuple);
    let t = answers.iter().find_map(|a| a.tuple.clone().ok().flatten()).expect("a planner proposes a plan");
    assert!(h.query_by_label(&t.to_string()).is_some(), "the tuple is shown");
    // Clicking the tuple shows its goal pose and the return-to-go it implies.
    // The preview rollout runs on a worker: the window keeps drawing meanwhile.
    h.get_by_label(&t.to_string()).click();
    h.run_steps(2);
    assert!(app(&h).plans.explaining() || app(&h).plans.preview_rtg.is_some());
    wait_for(&mut h, "the plan's preview", 60, |a| !a.plans.explaining());
    assert!(app(&h).plans.preview_rtg.as_ref().is_some_and(|r| !r.is_empty()), "{:?}", app(&h).plans.message);
    // The batches over the corpus, run as jobs; the disagreements open one by one.
    h.get_by_label("Run the vlm planner over the corpus").click();
    wait_for(&mut h, "the VLM batch", 60, |a| a.plans.batches.contains_key("vlm") && a.plans.batch_job.is_none());
    h.get_by_label("Run the heuristic planner over the corpus").click();
    wait_for(&mut h, "the heuristic batch", 60, |a| a.plans.batches.contains_key("heuristic") && a.plans.batch_job.is_none());
    let report = app(&h).plans.batches["heuristic"].clone();
    assert_eq!(report.images, 16);
    assert_eq!(app(&h).plans.batches["vlm"].images, 16);
    // VLM against the heuristic: the table lists the images where the two differ.
    let vlm_report = app(&h).plans.batches["vlm"].clone();
    let differ = vlm_report.records.iter().zip(&report.records).filter(|(a, b)| a.predicted != b.predicted).count();
    app_mut(&mut h).plans.batch_planner = "vlm".into();
    h.get_by_label("against the other planner (not the labels)").click();
    h.run_steps(3);
    assert!(h.query_by_label(&format!("{differ} disagreements")).is_some(), "VLM vs heuristic: {differ} images differ");
    h.get_by_label("against the other planner (not the labels)").click();
    app_mut(&mut h).plans.batch_planner = "heuristic".into();
    h.run_steps(3);
    let disagreements: Vec<_> = report.records.iter().filter(|r| r.reference != r.predicted).collect();
    // The heuristic picks the closest structure; the oracle prefers an edge in reach to a wall.
    assert!(!disagreements.is_empty(), "these seeds have disagreements");
    {
        let first = disagreements[0];
        h.get_all_by_label("open").next().unwrap().click();
        h.run_steps(3);
        let shown = app(&h).plans.image.as_ref().unwrap().corpus_id;
        assert!(disagreements.iter().any(|d| Some(d.image_id) == shown), "an opened disagreement is shown");
        h.get_all_by_label("to Annotate").next().unwrap().click();
        h.run_steps(3);
        assert_eq!(app(&h).state.panel, Panel::Annotate);
        let s = app(&h).annotate.session.as_ref().unwrap();
        assert!(disagreements.iter().any(|d| d.image_id == s.current().unwrap().id), "sent to the Annotate panel: {}", first.image_id);
    }
}

#[test]
fn the_plans_panel_takes_the_rollout_image_and_previews_with_a_policy() {
    let run = tiny_checkpoint("plans");
    let mut st = StudioState::default();
    st.plans.checkpoint = run.display().to_string();
    st.plans.dataset = "/nonexistent".into();
    let mut h = harness(st);
    h.step();
    h.get_by_label("Load").click();
    wait_for(&mut h, "the scene", 60, |a| a.rollout.snapshot().frame.is_some());
    h.state_mut().as_mut().unwrap().apply(Command::ShowPanel(Panel::Plans));
    h.run_steps(3);
    h.get_by_label("From the rollout").click();
    h.run_steps(3);
    let img = app(&h).plans.image.clone().expect("the rollout's image");
    assert_eq!((img.rgb.0, img.rgb.1, img.scene.as_deref(), img.seed), (640, 480, Some("basic"), Some(1)));
    h.get_by_label("Run planners").click();
    wait_for(&mut h, "the planners", 30, |a| a.plans.answers.lock().unwrap().len() == 2 && !*a.plans.running.lock().unwrap());
    h.run_steps(2);
    let t = app(&h).plans.answers.lock().unwrap().iter().find(|a| a.planner == "heuristic").unwrap().tuple.clone().unwrap().unwrap();
    h.get_by_label(&t.to_string()).click();
    wait_for(&mut h, "the plan's preview", 60, |a| !a.plans.explaining() && a.plans.preview_rtg.is_some());
    // The preview ran the checkpoint (its target return is shown) although the dataset is missing.
    assert!(app(&h).plans.policy_target.is_some());
    assert!(app(&h).plans.preview_rtg.as_ref().is_some_and(|r| !r.is_empty()));
    assert!(h.query_by_label_contains("target return the policy is given").is_some());
    assert!(app(&h).plans.message.as_deref().is_some_and(|m| m.contains("/nonexistent")), "the missing dataset is reported");
}
