//! Recording a rollout to a rerun `.rrd` file: timelines `step` (env steps) and `denoise`
//! (diffusion iterations k = K … 0 of each sampled chunk), the gripper, object and goal
//! transforms, the object's box, scalars for reward / return-to-go / distance, the plan text.
//! The rerun SDK is a long build, so it sits behind the `rerun` cargo feature; without it,
//! asking for `--rrd` is refused with how to get it.

use dexdiff_core::Pose;
use dexdiff_sim::EpisodeInfo;
use std::path::Path;

/// The denoising trace of the chunk sampled at `step`: A^k for k = K … 0.
#[derive(Debug, Clone)]
pub struct DenoiseTrace {
    pub step: usize,
    /// The gripper position the chunk starts from (the path is drawn from here).
    pub tcp_pos: [f64; 3],
    /// Metres per unit of a translation action (the env's action scale).
    pub max_translation: f64,
    pub iterations: Vec<(usize, Vec<Vec<f64>>)>,
    /// Index in the chunk of the first executed action (T_o − 1).
    pub first_executed: usize,
    pub executed: usize,
}

impl DenoiseTrace {
    /// The gripper path (world positions) that chunk `A^k` (by index into `iterations`)
    /// would drive from the current gripper position.
    pub fn path(&self, iteration: usize) -> Vec<[f64; 3]> {
        let mut p = self.tcp_pos;
        let mut out = vec![p];
        if let Some((_, chunk)) = self.iterations.get(iteration) {
            for a in &chunk[self.first_executed.min(chunk.len())..] {
                for (i, v) in p.iter_mut().enumerate() {
                    *v += a[i].clamp(-1.0, 1.0) * self.max_translation;
                }
                out.push(p);
            }
        }
        out
    }
}

/// One env step as the recorder sees it.
pub struct StepRecord {
    pub step: usize,
    pub tcp: Pose,
    pub object: Pose,
    pub goal: Pose,
    pub object_half_extents: [f64; 3],
    pub reward: f64,
    pub return_so_far: f64,
    /// The return-to-go the policy was conditioned on (policies only).
    pub rtg: Option<f64>,
    pub distance: f64,
}

/// Where a rollout is recorded.
pub trait RolloutRecorder: Send {
    fn begin(&mut self, scenario: &str, seed: u64, plan: &str, controller: &str);
    fn step(&mut self, rec: &StepRecord);
    fn denoise(&mut self, trace: &DenoiseTrace);
    fn end(&mut self, info: &EpisodeInfo);
}

/// A recorder writing `path` (a rerun `.rrd`).
pub fn open_rrd(path: &Path) -> anyhow::Result<Box<dyn RolloutRecorder>> {
    #[cfg(feature = "rerun")]
    {
        Ok(Box::new(rrd::RrdRecorder::save(path)?))
    }
    #[cfg(not(feature = "rerun"))]
    {
        anyhow::bail!(
            "cannot write {}: this studio was built without the `rerun` feature (the rerun SDK is a long build); \
             rebuild with `cargo build --release -p studio --features rerun`",
            path.display()
        )
    }
}

#[cfg(feature = "rerun")]
pub mod rrd {
    use super::*;

    pub struct RrdRecorder {
        pub rec: rerun::RecordingStream,
    }

    fn transform(p: &Pose) -> rerun::Transform3D {
        let q = p.rot.quaternion();
        rerun::Transform3D::from_translation_rotation([p.pos.x as f32, p.pos.y as f32, p.pos.z as f32], rerun::Quaternion::from_xyzw([q.i as f32, q.j as f32, q.k as f32, q.w as f32]))
    }

    impl RrdRecorder {
        pub fn save(path: &Path) -> anyhow::Result<Self> {
            if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir)?;
            }
            let rec = rerun::RecordingStreamBuilder::new("dexdiff_studio").save(path).map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
            Ok(Self { rec })
        }

        /// A recorder into memory (tests read back what was logged).
        pub fn memory() -> anyhow::Result<(Self, rerun::sink::MemorySinkStorage)> {
            let (rec, storage) = rerun::RecordingStreamBuilder::new("dexdiff_studio").memory()?;
            Ok((Self { rec }, storage))
        }

        fn log(&self, path: &str, what: &impl rerun::AsComponents) {
            // A failed log call (a closed sink) must not stop the rollout.
            if let Err(e) = self.rec.log(path, what) {
                eprintln!("rerun: cannot log {path}: {e}");
            }
        }
    }

    impl RolloutRecorder for RrdRecorder {
        fn begin(&mut self, scenario: &str, seed: u64, plan: &str, controller: &str) {
            self.rec.set_time_sequence("step", 0);
            self.log("plan", &rerun::TextDocument::new(format!("scene {scenario}, seed {seed}, controller {controller}\nplan {plan}")));
            self.log("log", &rerun::TextLog::new(format!("episode start: {scenario} seed {seed}, plan {plan}")));
        }

        fn step(&mut self, r: &StepRecord) {
            self.rec.set_time_sequence("step", r.step as i64);
            self.log("world/gripper", &transform(&r.tcp));
            self.log("world/object", &transform(&r.object));
            let h = r.object_half_extents;
            self.log("world/object/box", &rerun::Boxes3D::from_half_sizes([[h[0] as f32, h[1] as f32, h[2] as f32]]));
            self.log("world/goal", &transform(&r.goal));
            self.log("scalars/reward", &rerun::Scalars::single(r.reward));
            self.log("scalars/return", &rerun::Scalars::single(r.return_so_far));
            self.log("scalars/distance", &rerun::Scalars::single(r.distance));
            if let Some(v) = r.rtg {
                self.log("scalars/return_to_go", &rerun::Scalars::single(v));
            }
        }

        fn denoise(&mut self, t: &DenoiseTrace) {
            self.rec.set_time_sequence("step", t.step as i64);
            for (i, (k, _)) in t.iterations.iter().enumerate() {
                self.rec.set_time_sequence("denoise", *k as i64);
                let path: Vec<[f32; 3]> = t.path(i).iter().map(|p| [p[0] as f32, p[1] as f32, p[2] as f32]).collect();
                self.log("world/denoise/gripper_path", &rerun::LineStrips3D::new([path]));
            }
            self.rec.disable_timeline("denoise");
        }

        fn end(&mut self, info: &EpisodeInfo) {
            self.rec.set_time_sequence("step", info.steps as i64);
            self.log(
                "log",
                &rerun::TextLog::new(format!("episode end: success={} D={:.3} lift={:.3} m return={:.3}", info.success, info.distance_error, info.lift_height, info.episode_return)),
            );
            let _ = self.rec.flush_blocking();
        }
    }
}

#[cfg(all(test, feature = "rerun"))]
mod tests {
    use super::rrd::RrdRecorder;
    use super::*;
    use rerun::log::{Chunk, LogMsg};
    use std::collections::{BTreeMap, BTreeSet};

    #[test]
    fn a_recorded_rollout_has_the_step_and_denoise_timelines_and_every_entity() {
        let (mut rec, storage) = RrdRecorder::memory().unwrap();
        let pose = |x: f64| Pose::new(nalgebra::Vector3::new(x, 0.0, 0.1), nalgebra::UnitQuaternion::identity());
        rec.begin("basic", 7, "right<book, edge>", "policy");
        let trace = DenoiseTrace {
            step: 0,
            tcp_pos: [0.5, 0.0, 0.1],
            max_translation: 0.03,
            iterations: (0..=10).rev().map(|k| (k * 10, vec![vec![0.1 * k as f64; 6]; 16])).collect(),
            first_executed: 1,
            executed: 2,
        };
        rec.denoise(&trace);
        for step in 1..=3 {
            rec.step(&StepRecord {
                step,
                tcp: pose(0.5 + 0.01 * step as f64),
                object: pose(0.6),
                goal: pose(0.7),
                object_half_extents: [0.1, 0.15, 0.02],
                reward: -0.1,
                return_so_far: -0.1 * step as f64,
                rtg: Some(10.0 - 0.1 * step as f64),
                distance: 1.0,
            });
        }
        let info = EpisodeInfo {
            seed: 7,
            plan: "right<book, edge>".into(),
            steps: 3,
            success: true,
            distance_error: 0.1,
            pos_error: 0.0,
            rot_error: 0.0,
            lift_height: 0.12,
            both_fingers: true,
            object_tilt: 0.0,
            episode_return: 9.7,
        };
        rec.end(&info);
        drop(rec);
        // Rows per entity and the timelines each entity was logged on.
        let mut rows: BTreeMap<String, usize> = BTreeMap::new();
        let mut timelines: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        for msg in storage.take() {
            if let LogMsg::ArrowMsg(_, arrow) = msg {
                let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
                let e = chunk.entity_path().to_string();
                *rows.entry(e.clone()).or_default() += chunk.num_rows();
                timelines.entry(e).or_default().extend(chunk.timelines().keys().map(|t| t.to_string()));
            }
        }
        for e in ["/world/gripper", "/world/object", "/world/object/box", "/world/goal", "/scalars/reward", "/scalars/return", "/scalars/distance", "/scalars/return_to_go"] {
            assert_eq!(rows.get(e), Some(&3), "{e}: one row per step ({rows:?})");
            assert!(timelines[e].contains("step"), "{e} on the step timeline");
        }
        assert_eq!(rows.get("/world/denoise/gripper_path"), Some(&11), "one path per iteration k = K … 0");
        assert!(timelines["/world/denoise/gripper_path"].contains("denoise"));
        assert!(!timelines["/world/gripper"].contains("denoise"), "the denoise timeline is only on the trace");
        assert_eq!(rows.get("/log"), Some(&2), "start and end of the episode");
        assert_eq!(rows.get("/plan"), Some(&1));
    }
}
