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

fn tiny_checkpoint() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dexdiff-gui-{}", std::process::id()));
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
    let run = tiny_checkpoint();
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
    // Ctrl+2 switches panels.
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::Num2);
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
