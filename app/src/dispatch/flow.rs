//! The approval state machine: proposed → previewed → approved → dispatched → done | failed |
//! stopped, and rejected with a reason. Approval is bound to the hashes of the exact plan and
//! preview the operator saw; an edited plan needs a new preview; dispatch refuses without a
//! matching approval or when the start state drifted from the preview's.

use super::audit::AuditLog;
use super::robot::{load_policy, run_closed_loop, ExecutionReport, RobotLink, StartState};
use crate::jobs::sim::SimPolicy;
use dexdiff_core::PlanTuple;
use dexdiff_sim::{scenarios, Env, EnvConfig, RobotSource};
use serde::{Deserialize, Serialize};
use sha2::Digest;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

/// What would be executed: the scene and seed, the plan, and who executes it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanRequest {
    pub scenario: String,
    pub seed: u64,
    pub plan: PlanTuple,
    pub sentence: String,
    pub controller: SimPolicy,
    pub checkpoint: Option<PathBuf>,
    pub target_return: Option<f64>,
}

fn sha(v: &impl Serialize) -> String {
    let bytes = serde_json::to_vec(v).expect("serializable");
    sha2::Sha256::digest(&bytes).iter().map(|b| format!("{b:02x}")).collect()
}

impl PlanRequest {
    pub fn hash(&self) -> String {
        sha(self)
    }
}

/// The policy executing the plan in simulation, as the operator saw it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Preview {
    pub plan_hash: String,
    pub start: StartState,
    pub report: ExecutionReport,
    /// The gripper path of the preview (for replay in the viewport).
    pub tcp_path: Vec<[f64; 3]>,
    pub distance: Vec<f64>,
    pub rewards: Vec<f64>,
}

impl Preview {
    /// The realized return-to-go over the preview.
    pub fn returns_to_go(&self) -> Vec<f64> {
        let r: Vec<f32> = self.rewards.iter().map(|&x| x as f32).collect();
        dexdiff_core::dataset::returns_to_go(&r).into_iter().map(|v| v as f64).collect()
    }
}

impl Preview {
    pub fn hash(&self) -> String {
        sha(self)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Approval {
    pub operator: String,
    pub plan_hash: String,
    pub preview_hash: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    Proposed,
    Previewed,
    Approved,
    Rejected,
    Dispatched,
    Done,
    Failed,
    Stopped,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FlowError {
    #[error("cannot {action} a plan that is {stage:?}")]
    WrongStage { action: &'static str, stage: Stage },
    #[error("the approval does not match: it was given for plan {approved} but the plan is now {current}")]
    PlanChanged { approved: String, current: String },
    #[error("the approval does not match: it was given for preview {approved} but the preview is now {current}")]
    PreviewChanged { approved: String, current: String },
    #[error("an approval needs the operator's name")]
    NoOperator,
    #[error("a rejection needs a reason")]
    NoReason,
    #[error("the start state drifted from the preview's by {0:.3} m / {1:.3} rad (limits 0.01 m / 0.05 rad): preview again")]
    StartDrifted(f64, f64),
    #[error("{0}")]
    Other(String),
}

/// Start states closer than this are the same start.
pub const MAX_DRIFT: (f64, f64) = (0.01, 0.05);

pub struct DispatchFlow {
    pub id: String,
    pub request: PlanRequest,
    pub stage: Stage,
    pub preview: Option<Preview>,
    pub approval: Option<Approval>,
    pub reject_reason: Option<String>,
    pub result: Option<ExecutionReport>,
}

fn other(e: impl std::fmt::Display) -> FlowError {
    FlowError::Other(e.to_string())
}

impl DispatchFlow {
    /// A new proposal (from a planner or typed by the operator), logged.
    pub fn propose(log: &AuditLog, request: PlanRequest, actor: &str, source: &str) -> Result<Self, FlowError> {
        let id = sha(&(&request, std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos()).unwrap_or(0)))[..12].to_string();
        log.append(&id, actor, "proposed", &request.hash(), serde_json::json!({"request": request, "source": source})).map_err(other)?;
        Ok(Self { id, request, stage: Stage::Proposed, preview: None, approval: None, reject_reason: None, result: None })
    }

    fn expect(&self, action: &'static str, ok: &[Stage]) -> Result<(), FlowError> {
        if ok.contains(&self.stage) {
            Ok(())
        } else {
            Err(FlowError::WrongStage { action, stage: self.stage })
        }
    }

    /// Runs the plan in simulation from the scene's start state and records what happened.
    pub fn preview(&mut self, log: &AuditLog, actor: &str) -> Result<&Preview, FlowError> {
        self.expect("preview", &[Stage::Proposed, Stage::Previewed])?;
        let req = &self.request;
        let spec = scenarios::load(&req.scenario).map_err(other)?;
        let mut env = Env::new(EnvConfig { spec, robot: RobotSource::Builtin }).map_err(other)?;
        env.reset_with_plan(req.seed, req.plan.clone()).map_err(other)?;
        let start = StartState::of(&env.object_pose(), &env.tcp_pose());
        let policy = load_policy(req).map_err(other)?;
        let (mut path, mut distance, mut rewards) = (vec![], vec![], vec![]);
        let never = AtomicBool::new(false);
        let mut on_step = |e: &Env, d: f64, r: f64| {
            let tcp = e.tcp_pose().pos;
            path.push([tcp.x, tcp.y, tcp.z]);
            distance.push(d);
            rewards.push(r);
        };
        let report = run_closed_loop(&mut env, req, policy, &never, &mut on_step).map_err(other)?;
        let preview = Preview { plan_hash: req.hash(), start, report, tcp_path: path, distance, rewards };
        log.append(&self.id, actor, "previewed", &preview.plan_hash, serde_json::json!({"preview_hash": preview.hash(), "summary": preview.report})).map_err(other)?;
        self.preview = Some(preview);
        self.approval = None;
        self.stage = Stage::Previewed;
        Ok(self.preview.as_ref().unwrap())
    }

    /// The operator changes the plan: the old preview and any approval no longer count.
    pub fn edit(&mut self, log: &AuditLog, actor: &str, plan: PlanTuple, sentence: String) -> Result<(), FlowError> {
        self.expect("edit", &[Stage::Proposed, Stage::Previewed, Stage::Approved])?;
        self.request.plan = plan;
        self.request.sentence = sentence;
        self.preview = None;
        self.approval = None;
        self.stage = Stage::Proposed;
        log.append(&self.id, actor, "edited", &self.request.hash(), serde_json::json!({"plan": self.request.plan.to_string()})).map_err(other)?;
        Ok(())
    }

    /// Approval of the plan and preview the operator saw (their hashes, from the screen).
    pub fn approve(&mut self, log: &AuditLog, operator: &str, seen_plan: &str, seen_preview: &str) -> Result<(), FlowError> {
        self.expect("approve", &[Stage::Previewed])?;
        if operator.trim().is_empty() {
            return Err(FlowError::NoOperator);
        }
        let current_plan = self.request.hash();
        let current_preview = self.preview.as_ref().map(|p| p.hash()).unwrap_or_default();
        let refuse = |e: FlowError| -> Result<(), FlowError> {
            log.append(&self.id, operator, "refused", &current_plan, serde_json::json!({"action": "approve", "why": e.to_string()})).map_err(other)?;
            Err(e)
        };
        if seen_plan != current_plan {
            return refuse(FlowError::PlanChanged { approved: seen_plan.into(), current: current_plan.clone() });
        }
        if seen_preview != current_preview {
            return refuse(FlowError::PreviewChanged { approved: seen_preview.into(), current: current_preview.clone() });
        }
        self.approval = Some(Approval { operator: operator.into(), plan_hash: current_plan.clone(), preview_hash: current_preview.clone() });
        self.stage = Stage::Approved;
        log.append(&self.id, operator, "approved", &current_plan, serde_json::json!({"preview_hash": current_preview, "summary": self.preview.as_ref().map(|p| &p.report)})).map_err(other)?;
        Ok(())
    }

    pub fn reject(&mut self, log: &AuditLog, operator: &str, reason: &str) -> Result<(), FlowError> {
        self.expect("reject", &[Stage::Proposed, Stage::Previewed, Stage::Approved])?;
        if reason.trim().is_empty() {
            return Err(FlowError::NoReason);
        }
        self.stage = Stage::Rejected;
        self.reject_reason = Some(reason.into());
        log.append(&self.id, operator, "rejected", &self.request.hash(), serde_json::json!({"reason": reason})).map_err(other)?;
        Ok(())
    }

    /// Sends the approved plan to `robot`: checks the approval against the plan and preview
    /// and the robot's start state against the preview's, then executes until done or `stop`.
    pub fn dispatch(&mut self, log: &AuditLog, actor: &str, robot: &mut dyn RobotLink, stop: &AtomicBool, on_step: &mut dyn FnMut(usize, f64)) -> Result<ExecutionReport, FlowError> {
        let plan_hash = self.request.hash();
        let refuse = |e: FlowError| -> Result<ExecutionReport, FlowError> {
            log.append(&self.id, actor, "refused", &plan_hash, serde_json::json!({"action": "dispatch", "why": e.to_string()})).map_err(other)?;
            Err(e)
        };
        if self.stage != Stage::Approved {
            return refuse(FlowError::WrongStage { action: "dispatch", stage: self.stage });
        }
        let (Some(approval), Some(preview)) = (&self.approval, &self.preview) else {
            return refuse(FlowError::WrongStage { action: "dispatch", stage: self.stage });
        };
        if approval.plan_hash != plan_hash {
            return refuse(FlowError::PlanChanged { approved: approval.plan_hash.clone(), current: plan_hash.clone() });
        }
        if approval.preview_hash != preview.hash() {
            return refuse(FlowError::PreviewChanged { approved: approval.preview_hash.clone(), current: preview.hash() });
        }
        let now = robot.start_state().map_err(other)?;
        let (dp, dr) = now.drift(&preview.start);
        log.append(&self.id, actor, "start-check", &plan_hash, serde_json::json!({"robot": robot.name(), "drift_m": dp, "drift_rad": dr})).map_err(other)?;
        if dp > MAX_DRIFT.0 || dr > MAX_DRIFT.1 {
            return refuse(FlowError::StartDrifted(dp, dr));
        }
        self.stage = Stage::Dispatched;
        log.append(&self.id, actor, "dispatched", &plan_hash, serde_json::json!({"robot": robot.name(), "approved_by": approval.operator})).map_err(other)?;
        let r = robot.execute(&self.request, stop, on_step);
        match r {
            Ok(rep) => {
                // A real arm cannot tell success (no object perception): its completed motion is done.
                self.stage = if rep.stopped {
                    Stage::Stopped
                } else if rep.success == Some(false) {
                    Stage::Failed
                } else {
                    Stage::Done
                };
                let event = match self.stage {
                    Stage::Stopped => "stopped",
                    Stage::Done => "done",
                    _ => "failed",
                };
                log.append(&self.id, actor, event, &plan_hash, serde_json::json!({"report": rep, "robot_stopped": robot.is_stopped()})).map_err(other)?;
                self.result = Some(rep.clone());
                Ok(rep)
            }
            Err(e) => {
                self.stage = Stage::Failed;
                log.append(&self.id, actor, "failed", &plan_hash, serde_json::json!({"error": format!("{e:#}"), "robot_stopped": robot.is_stopped()})).map_err(other)?;
                Err(other(format!("{e:#}")))
            }
        }
    }
}
