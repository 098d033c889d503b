//! The approval state machine and dispatch to the simulated robot, as operators rely on it:
//! nothing reaches the robot without an approval of the exact plan and preview, a drifted
//! start is refused, a stop leaves the robot stopped and the audit log complete.

use dexdiff_core::{Direction, PlanTuple, Structure};
use std::sync::atomic::{AtomicBool, Ordering};
use studio::dispatch::{AuditLog, DispatchFlow, FlowError, PlanRequest, RobotLink, SimRobot, Stage};
use studio::jobs::sim::SimPolicy;

fn request() -> PlanRequest {
    let plan = PlanTuple::new(Direction::Right, "book", Structure::Edge);
    PlanRequest {
        scenario: "basic".into(),
        seed: 1,
        sentence: dexdiff_planner::canonical_sentence(&plan),
        plan,
        controller: SimPolicy::Expert,
        checkpoint: None,
        target_return: None,
    }
}

fn events(log: &AuditLog, flow: &str) -> Vec<String> {
    log.entries(Some(flow)).unwrap().into_iter().map(|e| e.event).collect()
}

#[test]
fn nothing_is_dispatched_without_an_approval_of_what_was_previewed() {
    let log = AuditLog::memory().unwrap();
    let mut robot = SimRobot::new("basic", 1).unwrap();
    let stop = AtomicBool::new(false);
    let mut flow = DispatchFlow::propose(&log, request(), "planner", "oracle").unwrap();
    // Proposed: no dispatch.
    let e = flow.dispatch(&log, "ann", &mut robot, &stop, &mut |_, _| {}).unwrap_err();
    assert_eq!(e, FlowError::WrongStage { action: "dispatch", stage: Stage::Proposed });
    // Previewed: still no dispatch, and no approval before a preview.
    let p = flow.preview(&log, "ann").unwrap().clone();
    assert_eq!(p.report.success, Some(true), "the expert's preview succeeds: {:?}", p.report);
    assert_eq!(p.tcp_path.len(), p.report.steps);
    assert!(matches!(flow.dispatch(&log, "ann", &mut robot, &stop, &mut |_, _| {}), Err(FlowError::WrongStage { stage: Stage::Previewed, .. })));
    let (plan_hash, preview_hash) = (flow.request.hash(), p.hash());
    // An approval for another preview, or another plan, is refused.
    assert!(matches!(flow.approve(&log, "ann", &plan_hash, "0000"), Err(FlowError::PreviewChanged { .. })));
    assert!(matches!(flow.approve(&log, "ann", "1111", &preview_hash), Err(FlowError::PlanChanged { .. })));
    assert_eq!(flow.approve(&log, " ", &plan_hash, &preview_hash), Err(FlowError::NoOperator));
    assert_eq!(flow.stage, Stage::Previewed);
    // An edited plan needs a new preview: the old approval hashes no longer fit.
    flow.edit(
        &log,
        "ann",
        PlanTuple::new(Direction::Left, "book", Structure::Wall),
        "Push the book to the left against the wall, and grasp it from the right.".into(),
    )
    .unwrap();
    assert!(matches!(flow.approve(&log, "ann", &plan_hash, &preview_hash), Err(FlowError::WrongStage { stage: Stage::Proposed, .. })));
    let p2 = flow.preview(&log, "ann").unwrap().clone();
    assert!(
        matches!(flow.approve(&log, "ann", &plan_hash, &p2.hash()), Err(FlowError::PlanChanged { .. })),
        "approving the plan seen before the edit is refused"
    );
    flow.approve(&log, "ann", &flow.request.hash(), &p2.hash()).unwrap();
    assert_eq!(flow.stage, Stage::Approved);
    // A rejected flow cannot be approved or dispatched.
    let mut other = DispatchFlow::propose(&log, request(), "planner", "oracle").unwrap();
    assert_eq!(other.reject(&log, "ann", ""), Err(FlowError::NoReason));
    other.reject(&log, "ann", "the wall is closer").unwrap();
    assert!(other.approve(&log, "ann", "x", "y").is_err());
    assert!(other.dispatch(&log, "ann", &mut robot, &stop, &mut |_, _| {}).is_err());
    assert_eq!(events(&log, &other.id), ["proposed", "rejected", "refused"]);
    assert_eq!(events(&log, &flow.id), ["proposed", "refused", "previewed", "refused", "refused", "refused", "edited", "previewed", "refused", "approved"]);
}

#[test]
fn an_approved_plan_runs_on_the_sim_robot_and_the_trail_is_complete() {
    let log = AuditLog::memory().unwrap();
    let mut flow = DispatchFlow::propose(&log, request(), "planner", "oracle").unwrap();
    let p = flow.preview(&log, "ann").unwrap().clone();
    flow.approve(&log, "ann", &flow.request.hash(), &p.hash()).unwrap();
    let mut robot = SimRobot::new("basic", 1).unwrap();
    let mut steps = 0;
    let r = flow.dispatch(&log, "ann", &mut robot, &AtomicBool::new(false), &mut |_, _| steps += 1).unwrap();
    assert_eq!(r.success, Some(true), "{r:?}");
    assert_eq!(steps, r.steps);
    assert_eq!(flow.stage, Stage::Done);
    assert!(robot.is_stopped());
    assert_eq!(events(&log, &flow.id), ["proposed", "previewed", "approved", "start-check", "dispatched", "done"]);
    // Every entry names the plan it is about; the approval names the operator.
    let trail = log.entries(Some(&flow.id)).unwrap();
    assert!(trail.iter().all(|e| e.plan_hash == flow.request.hash()));
    assert_eq!(trail[2].actor, "ann");
    // The log cannot be rewritten.
    assert!(log.connection().execute("UPDATE audit SET actor = 'mallory'", []).is_err());
    assert!(log.connection().execute("DELETE FROM audit", []).is_err());
    assert_eq!(log.entries(Some(&flow.id)).unwrap().len(), 6);
}

#[test]
fn a_drifted_start_is_refused_and_a_stop_leaves_the_robot_stopped() {
    let log = AuditLog::memory().unwrap();
    let mut flow = DispatchFlow::propose(&log, request(), "planner", "oracle").unwrap();
    let p = flow.preview(&log, "ann").unwrap().clone();
    flow.approve(&log, "ann", &flow.request.hash(), &p.hash()).unwrap();
    // Someone moved the book 3 cm since the preview.
    let mut robot = SimRobot::new("basic", 1).unwrap();
    let mut moved = robot.env.object_pose();
    moved.pos.y += 0.03;
    robot.env.set_object_pose(&moved);
    let e = flow.dispatch(&log, "ann", &mut robot, &AtomicBool::new(false), &mut |_, _| {}).unwrap_err();
    assert!(matches!(e, FlowError::StartDrifted(d, _) if (d - 0.03).abs() < 0.005), "{e:?}");
    assert_eq!(flow.stage, Stage::Approved, "nothing moved");
    // The real start: dispatched, then stopped after 5 actions by the operator.
    let mut robot = SimRobot::new("basic", 1).unwrap();
    let stop = AtomicBool::new(false);
    let r = flow.dispatch(&log, "ann", &mut robot, &stop, &mut |step, _| {
        if step == 5 {
            stop.store(true, Ordering::SeqCst);
        }
    });
    let r = r.unwrap();
    assert!(r.stopped && r.steps == 5 && r.success.is_none(), "{r:?}");
    assert_eq!(flow.stage, Stage::Stopped);
    assert!(robot.is_stopped());
    assert_eq!(events(&log, &flow.id), ["proposed", "previewed", "approved", "start-check", "refused", "start-check", "dispatched", "stopped"]);
    let last = log.entries(Some(&flow.id)).unwrap().pop().unwrap();
    assert_eq!(last.detail["robot_stopped"], true);
}

#[test]
fn the_headless_dispatch_runs_the_whole_flow_and_prints_the_trail() {
    let dir = std::env::temp_dir().join(format!("dexdiff-dispatch-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let db = dir.join("audit.sqlite");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_studio"))
        .args([
            "--headless",
            "--json",
            "dispatch",
            "--scenario",
            "empty",
            "--seed",
            "3",
            "--planner",
            "heuristic",
            "--operator",
            "olga",
            "--approve",
            "--audit",
        ])
        .arg(&db)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["report"]["stage"], "done", "{v}");
    assert_eq!(v["report"]["plan"], "right<book, edge>");
    let ev: Vec<&str> = v["audit"].as_array().unwrap().iter().map(|e| e["event"].as_str().unwrap()).collect();
    assert_eq!(ev, ["proposed", "previewed", "approved", "start-check", "dispatched", "done"]);
    // Without --approve it stops after the preview, and nothing is dispatched.
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_studio"))
        .args(["--headless", "--json", "dispatch", "--scenario", "empty", "--seed", "3", "--planner", "oracle", "--operator", "olga", "--audit"])
        .arg(&db)
        .output()
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["report"]["stage"], "previewed");
    assert!(v["audit"].as_array().unwrap().iter().all(|e| e["event"] != "dispatched"));
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_studio")).args(["--headless", "--json", "audit", "--db"]).arg(&db).output().unwrap();
    let all: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(all.as_array().unwrap().len(), 8);
    // The vision-language planner that ships proposes from the rendered start image; the
    // whole flow runs on its plan.
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_studio"))
        .args(["--headless", "--json", "dispatch", "--scenario", "basic", "--seed", "1", "--planner", "vlm", "--operator", "olga", "--approve", "--audit"])
        .arg(&db)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let plan = v["report"]["plan"].as_str().unwrap();
    assert!(plan.parse::<dexdiff_core::PlanTuple>().is_ok(), "{plan}");
    let ev: Vec<&str> = v["audit"].as_array().unwrap().iter().map(|e| e["event"].as_str().unwrap()).collect();
    assert_eq!(&ev[..5], ["proposed", "previewed", "approved", "start-check", "dispatched"], "{ev:?}");
    assert_eq!(v["audit"][0]["actor"], "planner:vlm");
}

/// An operator approves a plan by the image it was made from: the proposal carries the
/// planner's own view of the start state (planning that view again gives the same plan),
/// and it is this episode's start, not another's.
#[test]
fn a_proposal_carries_the_start_image_the_planner_saw() {
    use studio::jobs::dispatch::{propose_plan, start_image};
    let p = propose_plan("empty", 3, "heuristic", None).unwrap();
    let again = start_image("empty", 3).unwrap();
    assert_eq!((p.start_image.width, p.start_image.height), (224, 224));
    assert!(p.start_image.data == again.data, "the proposal's image is not the start state's");
    let spec = dexdiff_sim::scenarios::load("empty").unwrap();
    let planner = studio::jobs::planner::ImagePlanner::load("heuristic", None).unwrap();
    let replanned = planner.plan(Some(&spec), "front", again.width, again.height, &again.data, &spec.object.name).unwrap();
    assert_eq!(replanned.plan.as_ref(), Some(&p.plan));
    let other = start_image("empty", 4).unwrap();
    assert!(other.data != again.data, "episodes 3 and 4 start alike");
}
