//! The rollout session behind the Rollout panel: a worker thread that owns the MuJoCo env,
//! its offscreen renderer and the controller (zero, scripted expert or a policy checkpoint),
//! takes commands (load, play, pause, step, reset, view) and publishes a snapshot the UI
//! draws. No egui in here: the UI only reads [`RolloutSnapshot`] and sends [`RolloutCommand`].

use crate::jobs::sim::{step_record, Actor, SimPolicy};
use crate::record::RolloutRecorder;
pub use crate::record::DenoiseTrace;
use dexdiff_core::{PlanTuple, Pose};
use dexdiff_policy::Policy;
use dexdiff_sim::render::{CameraModel, Renderer, RgbImage, View};
use dexdiff_sim::{scenarios, Env, EnvConfig, EpisodeInfo, RobotSource};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Who acts in the rollout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ControllerChoice {
    Zero,
    Expert,
    Policy,
}

impl ControllerChoice {
    pub const ALL: [ControllerChoice; 3] = [ControllerChoice::Zero, ControllerChoice::Expert, ControllerChoice::Policy];
    pub fn label(self) -> &'static str {
        match self {
            ControllerChoice::Zero => "zero (hold)",
            ControllerChoice::Expert => "scripted expert",
            ControllerChoice::Policy => "policy checkpoint",
        }
    }
}

/// What to load: a scene, a seed, a controller and (for a policy) its checkpoint and target return.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RolloutRequest {
    /// A built-in scene name or a spec file path.
    pub scenario: String,
    pub seed: u64,
    pub controller: ControllerChoice,
    pub checkpoint: Option<PathBuf>,
    /// The return the policy is asked for (None: the checkpoint's target).
    pub target_return: Option<f64>,
    /// The plan to execute (None: the scene's optimal plan).
    pub plan: Option<String>,
}

/// Which camera the viewport shows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum ViewChoice {
    /// A named camera of the scene.
    Camera(String),
    /// The free camera, orbited, panned and zoomed with the mouse.
    Free { lookat: [f64; 3], azimuth: f64, elevation: f64, distance: f64 },
}

impl ViewChoice {
    pub fn default_free() -> Self {
        ViewChoice::Free { lookat: [0.55, 0.0, 0.05], azimuth: 180.0, elevation: -35.0, distance: 1.6 }
    }
}

#[derive(Debug, Clone)]
pub enum RolloutCommand {
    Load(RolloutRequest),
    Reset,
    Step,
    Play,
    Pause,
    View(ViewChoice),
    /// Actions per second while playing.
    Speed(f64),
    Resize(usize, usize),
    Shutdown,
}

/// Everything the UI shows about the rollout; replaced wholesale after each change.
#[derive(Debug, Clone, Default)]
pub struct RolloutSnapshot {
    pub loaded: Option<RolloutRequest>,
    pub scenario: String,
    pub plan: String,
    pub cameras: Vec<String>,
    pub frame: Option<Arc<RgbImage>>,
    pub frame_id: u64,
    pub camera: Option<CameraModel>,
    pub step: usize,
    pub horizon: usize,
    pub playing: bool,
    pub rewards: Vec<f64>,
    /// The return-to-go the controller was conditioned on before each action (policies), or
    /// the target minus the return so far (others, when a target is known).
    pub rtg: Vec<f64>,
    pub distance: Vec<f64>,
    pub target_return: Option<f64>,
    pub episode: Option<EpisodeInfo>,
    pub tcp: Option<Pose>,
    pub object: Option<Pose>,
    pub goal: Option<Pose>,
    pub denoise: Option<DenoiseTrace>,
    pub error: Option<String>,
    pub busy: Option<String>,
}

impl RolloutSnapshot {
    /// The realized return-to-go over the episode (known once it has ended).
    pub fn realized_rtg(&self) -> Option<Vec<f64>> {
        self.episode.as_ref()?;
        let r: Vec<f32> = self.rewards.iter().map(|&r| r as f32).collect();
        Some(dexdiff_core::dataset::returns_to_go(&r).into_iter().map(|v| v as f64).collect())
    }
}

/// The handle the UI keeps: a command channel and the shared snapshot.
pub struct RolloutSession {
    tx: Sender<RolloutCommand>,
    pub snapshot: Arc<Mutex<RolloutSnapshot>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl RolloutSession {
    pub fn start(width: usize, height: usize, recorder: Option<Box<dyn RolloutRecorder>>, repaint: impl Fn() + Send + 'static) -> Self {
        let (tx, rx) = std::sync::mpsc::channel();
        let snapshot = Arc::new(Mutex::new(RolloutSnapshot::default()));
        let snap = snapshot.clone();
        let thread = std::thread::Builder::new()
            .name("rollout".into())
            .spawn(move || Worker::new(snap, Box::new(repaint), width, height, recorder).run(rx))
            .expect("spawn the rollout thread");
        Self { tx, snapshot, thread: Some(thread) }
    }

    pub fn send(&self, cmd: RolloutCommand) {
        let _ = self.tx.send(cmd);
    }

    pub fn snapshot(&self) -> RolloutSnapshot {
        self.snapshot.lock().unwrap().clone()
    }
}

impl Drop for RolloutSession {
    fn drop(&mut self) {
        let _ = self.tx.send(RolloutCommand::Shutdown);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

struct Worker {
    snap: Arc<Mutex<RolloutSnapshot>>,
    repaint: Box<dyn Fn() + Send>,
    size: (usize, usize),
    env: Option<Env>,
    renderer: Option<Renderer>,
    policy: Option<(PathBuf, Arc<Policy>)>,
    actor: Actor,
    request: Option<RolloutRequest>,
    plan: Option<PlanTuple>,
    view: ViewChoice,
    speed: f64,
    playing: bool,
    obs: Vec<f64>,
    prev_reward: Option<f64>,
    state: RolloutSnapshot,
    recorder: Option<Box<dyn RolloutRecorder>>,
}

impl Worker {
    fn new(snap: Arc<Mutex<RolloutSnapshot>>, repaint: Box<dyn Fn() + Send>, width: usize, height: usize, recorder: Option<Box<dyn RolloutRecorder>>) -> Self {
        Self {
            recorder,
            snap,
            repaint,
            size: (width, height),
            env: None,
            renderer: None,
            policy: None,
            actor: Actor::Zero,
            request: None,
            plan: None,
            view: ViewChoice::Camera("front".into()),
            speed: 4.0,
            playing: false,
            obs: vec![],
            prev_reward: None,
            state: RolloutSnapshot::default(),
        }
    }

    fn run(mut self, rx: Receiver<RolloutCommand>) {
        let mut next_step = Instant::now();
        loop {
            let cmd = if self.playing {
                let wait = next_step.saturating_duration_since(Instant::now());
                match rx.recv_timeout(wait) {
                    Ok(c) => Some(c),
                    Err(RecvTimeoutError::Timeout) => None,
                    Err(RecvTimeoutError::Disconnected) => return,
                }
            } else {
                match rx.recv() {
                    Ok(c) => Some(c),
                    Err(_) => return,
                }
            };
            match cmd {
                Some(RolloutCommand::Shutdown) => return,
                Some(c) => {
                    if let Err(e) = self.handle(c) {
                        self.playing = false;
                        self.state.error = Some(format!("{e:#}"));
                        self.state.busy = None;
                        self.publish();
                    }
                }
                None => {
                    next_step = Instant::now() + Duration::from_secs_f64(1.0 / self.speed.max(0.1));
                    if let Err(e) = self.step() {
                        self.playing = false;
                        self.state.error = Some(format!("{e:#}"));
                        self.publish();
                    }
                }
            }
        }
    }

    fn handle(&mut self, cmd: RolloutCommand) -> anyhow::Result<()> {
        match cmd {
            RolloutCommand::Load(req) => self.load(req)?,
            RolloutCommand::Reset => {
                if let Some(req) = self.request.clone() {
                    self.reset(&req)?;
                }
            }
            RolloutCommand::Step => {
                self.playing = false;
                self.step()?;
            }
            RolloutCommand::Play => {
                self.playing = self.env.as_ref().is_some_and(|e| !e.done);
                self.publish();
            }
            RolloutCommand::Pause => {
                self.playing = false;
                self.publish();
            }
            RolloutCommand::View(v) => {
                self.view = v;
                self.render()?;
                self.publish();
            }
            RolloutCommand::Speed(s) => self.speed = s,
            RolloutCommand::Resize(w, h) => {
                if (w, h) != self.size && w >= 16 && h >= 16 {
                    self.size = (w, h);
                    self.renderer = None;
                    self.render()?;
                    self.publish();
                }
            }
            RolloutCommand::Shutdown => {}
        }
        Ok(())
    }

    fn load(&mut self, req: RolloutRequest) -> anyhow::Result<()> {
        self.playing = false;
        self.state.busy = Some(format!("loading {}", req.scenario));
        self.state.error = None;
        self.publish();
        let spec = scenarios::load(&req.scenario)?;
        let same_scene = self.env.as_ref().is_some_and(|e| *e.spec() == spec);
        if !same_scene {
            self.env = Some(Env::new(EnvConfig { spec, robot: RobotSource::Builtin })?);
            self.renderer = None;
        }
        if req.controller == ControllerChoice::Policy {
            let dir = req
                .checkpoint
                .clone()
                .or_else(|| crate::jobs::eval::default_checkpoint(&req.scenario))
                .ok_or_else(|| anyhow::anyhow!("choose a policy checkpoint (a run folder or its checkpoint/); no default model ships for '{}'", req.scenario))?;
            let dir = crate::jobs::eval::checkpoint_dir(dir);
            if self.policy.as_ref().map(|p| &p.0) != Some(&dir) {
                self.policy = Some((dir.clone(), Arc::new(Policy::load(&dir, None)?)));
            }
        }
        self.request = Some(req.clone());
        self.reset(&req)
    }

    fn reset(&mut self, req: &RolloutRequest) -> anyhow::Result<()> {
        self.playing = false;
        let env = self.env.as_mut().ok_or_else(|| anyhow::anyhow!("no scene loaded"))?;
        let plan: PlanTuple = match &req.plan {
            Some(p) => p.parse().map_err(anyhow::Error::msg)?,
            None => dexdiff_sim::env::default_plan(env.spec()),
        };
        self.obs = env.reset_with_plan(req.seed, plan.clone())?;
        self.prev_reward = None;
        let kind = match req.controller {
            ControllerChoice::Zero => SimPolicy::Zero,
            ControllerChoice::Expert => SimPolicy::Expert,
            ControllerChoice::Policy => SimPolicy::Policy,
        };
        let policy = self.policy.as_ref().map(|p| p.1.clone()).filter(|_| kind == SimPolicy::Policy);
        self.actor = Actor::new(kind, env, &plan, req.seed, policy, req.target_return, true)?;
        let target = self.actor.return_to_go();
        self.plan = Some(plan.clone());
        if let Some(r) = &mut self.recorder {
            r.begin(&env.spec().name, req.seed, &plan.to_string(), req.controller.label());
        }
        let cameras = env.spec().cameras.iter().map(|c| c.name.clone()).collect();
        self.state = RolloutSnapshot {
            loaded: Some(req.clone()),
            scenario: env.spec().name.clone(),
            plan: plan.to_string(),
            cameras,
            horizon: env.spec().horizon,
            target_return: target,
            frame_id: self.state.frame_id,
            ..Default::default()
        };
        self.update_poses();
        self.render()?;
        self.publish();
        Ok(())
    }

    fn step(&mut self) -> anyhow::Result<()> {
        let Some(env) = self.env.as_mut() else {
            return Ok(());
        };
        if env.done {
            self.playing = false;
            self.publish();
            return Ok(());
        }
        let (a, rtg, trace) = self.actor.act(env, &self.obs, self.prev_reward)?;
        if let Some(t) = trace {
            if let Some(r) = &mut self.recorder {
                r.denoise(&t);
            }
            self.state.denoise = Some(t);
        }
        let r = env.step(&a)?;
        self.prev_reward = Some(r.reward);
        self.obs = r.obs.clone();
        self.state.rewards.push(r.reward);
        self.state.distance.push(r.distance_error);
        let so_far: f64 = self.state.rewards.iter().sum();
        if let Some(v) = rtg.or(self.state.target_return.map(|t| t - (so_far - r.reward))) {
            self.state.rtg.push(v);
        }
        self.state.step = env.step_count;
        if let Some(rec) = &mut self.recorder {
            rec.step(&step_record(env, &r, so_far, rtg));
            if let Some(info) = &r.episode {
                rec.end(info);
            }
        }
        if r.episode.is_some() {
            self.state.episode = r.episode;
            self.playing = false;
        }
        self.update_poses();
        self.render()?;
        self.publish();
        Ok(())
    }

    fn update_poses(&mut self) {
        if let Some(env) = &self.env {
            self.state.tcp = Some(env.tcp_pose());
            self.state.object = Some(env.object_pose());
            self.state.goal = Some(env.goal_pose_world());
        }
    }

    fn resolve_view(&self, env: &Env) -> View {
        match &self.view {
            ViewChoice::Camera(name) => match env.world.idx.camera(name) {
                Some(id) => View::Fixed(id),
                None => resolve_free(&ViewChoice::default_free()),
            },
            free => resolve_free(free),
        }
    }

    fn render(&mut self) -> anyhow::Result<()> {
        let Some(env) = self.env.as_ref() else {
            return Ok(());
        };
        let view = self.resolve_view(env);
        let env = self.env.as_mut().unwrap();
        if self.renderer.is_none() {
            self.renderer = Some(Renderer::new(env.world.model(), self.size.0, self.size.1)?);
        }
        let r = self.renderer.as_mut().unwrap();
        r.set_view(env.world.model(), view);
        let img = r.render(&mut env.world.data)?;
        self.state.camera = Some(dexdiff_sim::render::camera_of_view(env.world.model(), &env.world.data, view));
        self.state.frame = Some(Arc::new(img));
        self.state.frame_id += 1;
        Ok(())
    }

    fn publish(&mut self) {
        self.state.playing = self.playing;
        if self.state.error.is_none() {
            self.state.busy = None;
        }
        *self.snap.lock().unwrap() = self.state.clone();
        (self.repaint)();
    }
}

fn resolve_free(v: &ViewChoice) -> View {
    match *v {
        ViewChoice::Free { lookat, azimuth, elevation, distance } => View::Orbit { lookat, azimuth, elevation, distance },
        ViewChoice::Camera(_) => unreachable!("only free views here"),
    }
}
