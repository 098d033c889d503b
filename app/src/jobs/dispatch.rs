//! `dispatch`: the whole operator flow on the simulated robot, headless: the planner proposes
//! from the scene's start image, the plan is previewed in simulation, approved by the named
//! operator (only with `--approve`), dispatched to `SimRobot`, and the audit trail printed.

use crate::dispatch::{AuditLog, DispatchFlow, PlanRequest, SimRobot, Stage};
use crate::jobs::sim::SimPolicy;
use dexdiff_core::PlanTuple;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DispatchJob {
    pub scenario: String,
    pub seed: u64,
    /// oracle (the scene's designed plan) or heuristic (from the rendered start image).
    pub planner: String,
    /// The vision-language planner's checkpoint (default: the one that ships).
    #[serde(default)]
    pub planner_checkpoint: Option<std::path::PathBuf>,
    pub checkpoint: Option<PathBuf>,
    pub operator: String,
    pub approve: bool,
    pub audit: PathBuf,
    /// A UR5e's host name or address (default: the simulated robot).
    #[serde(default)]
    pub ur5e: Option<String>,
}

#[derive(Debug, Serialize)]
pub struct DispatchReport {
    pub flow: String,
    pub stage: Stage,
    pub plan: String,
    pub sentence: String,
    pub plan_hash: String,
    pub preview_hash: Option<String>,
    pub preview_success: Option<bool>,
    pub result: Option<crate::dispatch::ExecutionReport>,
    pub audit: PathBuf,
}

/// A planner's plan for a scene's start state, the sentence it said, and the start image an
/// operator approves it by: the very image an image planner saw.
pub struct Proposal {
    pub plan: PlanTuple,
    pub sentence: String,
    pub start_image: dexdiff_sim::render::RgbImage,
}

/// The size image planners see the scene at (and the operator with them).
const PLANNER_VIEW: usize = 224;

fn start_env(spec: dexdiff_core::ScenarioSpec) -> anyhow::Result<(dexdiff_sim::Env, dexdiff_sim::render::Renderer)> {
    let env = dexdiff_sim::Env::new(dexdiff_sim::EnvConfig { spec, robot: dexdiff_sim::RobotSource::Builtin })?;
    let r = dexdiff_sim::render::Renderer::new(env.world.model(), PLANNER_VIEW, PLANNER_VIEW)?;
    Ok((env, r))
}

fn start_image_of(spec: dexdiff_core::ScenarioSpec, seed: u64) -> anyhow::Result<dexdiff_sim::render::RgbImage> {
    let (mut env, mut r) = start_env(spec)?;
    super::planner::start_image(&mut env, &mut r, seed)
}

/// The start state of episode `seed` of `scenario` as the planners see it.
pub fn start_image(scenario: &str, seed: u64) -> anyhow::Result<dexdiff_sim::render::RgbImage> {
    start_image_of(dexdiff_sim::scenarios::load(scenario)?, seed)
}

/// The planner's proposal for the scene's start state.
pub fn propose_plan(scenario: &str, seed: u64, planner: &str, planner_checkpoint: Option<&std::path::Path>) -> anyhow::Result<Proposal> {
    let spec = dexdiff_sim::scenarios::load(scenario)?;
    match planner {
        "oracle" => {
            let plan = dexdiff_sim::env::default_plan(&spec).clone();
            let start_image = start_image_of(spec, seed)?;
            Ok(Proposal { sentence: dexdiff_planner::canonical_sentence(&plan), plan, start_image })
        }
        "heuristic" | "vlm" => {
            let image_planner = super::planner::ImagePlanner::load(planner, planner_checkpoint)?;
            let (mut env, mut r) = start_env(spec)?;
            let (p, start_image) = super::planner::plan_start_state(&mut env, &mut r, seed, &image_planner)?;
            let plan = p.plan.ok_or_else(|| {
                anyhow::anyhow!("the {planner} planner has no plan: {}{}", p.sentence, p.rejected.map(|r| format!(" ({r})")).unwrap_or_default())
            })?;
            Ok(Proposal { plan, sentence: p.sentence, start_image })
        }
        other => anyhow::bail!("unknown planner '{other}' (oracle, heuristic, vlm)"),
    }
}

pub fn run(job: &DispatchJob) -> anyhow::Result<DispatchReport> {
    let log = AuditLog::open(&job.audit)?;
    let Proposal { plan, sentence, .. } = propose_plan(&job.scenario, job.seed, &job.planner, job.planner_checkpoint.as_deref())?;
    let request = PlanRequest {
        scenario: job.scenario.clone(),
        seed: job.seed,
        plan,
        sentence,
        controller: if job.checkpoint.is_some() { SimPolicy::Policy } else { SimPolicy::Expert },
        checkpoint: job.checkpoint.clone(),
        target_return: None,
    };
    let mut flow = DispatchFlow::propose(&log, request, &format!("planner:{}", job.planner), &job.planner)?;
    let preview = flow.preview(&log, &job.operator)?.clone();
    let plan_hash = flow.request.hash();
    let preview_hash = preview.hash();
    eprintln!(
        "preview of {} ({}): success={:?}, D {:.3}, {} actions; plan {} preview {}",
        flow.request.plan,
        flow.request.sentence,
        preview.report.success,
        preview.report.distance_error,
        preview.report.steps,
        &plan_hash[..12],
        &preview_hash[..12]
    );
    let mut result = None;
    if job.approve {
        // The operator approves what was just shown: these exact hashes.
        flow.approve(&log, &job.operator, &plan_hash, &preview_hash)?;
        let stop = AtomicBool::new(false);
        let mut robot: Box<dyn crate::dispatch::RobotLink> = match &job.ur5e {
            Some(host) => Box::new(crate::dispatch::ur::Ur5eLink::connect(
                host,
                crate::dispatch::ur::RTDE_PORT,
                crate::dispatch::ur::DASHBOARD_PORT,
                std::time::Duration::from_secs(5),
            )?),
            None => Box::new(SimRobot::new(&job.scenario, job.seed)?),
        };
        let r = flow.dispatch(&log, &job.operator, robot.as_mut(), &stop, &mut |_, _| {})?;
        result = Some(r);
    }
    Ok(DispatchReport {
        flow: flow.id.clone(),
        stage: flow.stage,
        plan: flow.request.plan.to_string(),
        sentence: flow.request.sentence.clone(),
        plan_hash,
        preview_hash: Some(preview_hash),
        preview_success: preview.report.success,
        result,
        audit: job.audit.clone(),
    })
}
