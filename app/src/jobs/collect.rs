//! `collect`: a scene's mixed-quality demonstration dataset (LeRobot v3.0 layout).

use super::{parallel_map, Progress};
use dexdiff_core::dataset::{begin_dataset, write_dataset, EpisodeRecord};
use dexdiff_sim::collect::{collect_episode, episode_plan};
use dexdiff_sim::render::Renderer;
use dexdiff_sim::{scenarios, Env, EnvConfig, RobotSource};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CollectConfig {
    pub scenario: String,
    pub episodes: usize,
    pub out: PathBuf,
    pub seed: u64,
    pub threads: usize,
    /// Camera and square image size, e.g. ("front", 96).
    pub images: Option<(String, usize)>,
}

#[derive(Debug, Serialize)]
pub struct CollectReport {
    pub scenario: String,
    pub out: PathBuf,
    pub episodes: usize,
    pub frames: usize,
    pub success_rate: f64,
    pub strategies: Vec<(String, usize, f64)>,
    pub wall_time_s: f64,
    pub episodes_per_s: f64,
    pub threads: usize,
}

impl CollectReport {
    pub fn summary(&self) -> String {
        let strat: Vec<String> = self.strategies.iter().map(|(s, n, r)| format!("{s} ×{n} ({:.0}% ok)", 100.0 * r)).collect();
        format!(
            "collected {} episodes ({} frames) of {} into {}: {:.0}% successes; {}; {:.1} s ({:.2} episodes/s, {} threads)",
            self.episodes,
            self.frames,
            self.scenario,
            self.out.display(),
            100.0 * self.success_rate,
            strat.join(", "),
            self.wall_time_s,
            self.episodes_per_s,
            self.threads
        )
    }
}

/// "CAMERA:SIZE" (e.g. "front:96") → ("front", 96).
pub fn parse_images(s: &str) -> anyhow::Result<(String, usize)> {
    let (cam, size) = s.split_once(':').ok_or_else(|| anyhow::anyhow!("--images takes CAMERA:SIZE, e.g. front:96"))?;
    let size = size.parse().map_err(|_| anyhow::anyhow!("--images: '{size}' is not a size in pixels"))?;
    Ok((cam.to_string(), size))
}

pub fn run(cfg: &CollectConfig, progress: &dyn Progress) -> anyhow::Result<CollectReport> {
    let spec = scenarios::load(&cfg.scenario)?;
    let t0 = std::time::Instant::now();
    begin_dataset(&cfg.out, &serde_json::to_value(cfg)?)?;
    progress.start("collect", cfg.episodes as u64);
    let records: Vec<EpisodeRecord> = parallel_map(
        cfg.episodes,
        cfg.threads,
        progress,
        || -> anyhow::Result<(Env, Option<(Renderer, usize)>)> {
            let env = Env::new(EnvConfig { spec: spec.clone(), robot: RobotSource::Builtin })?;
            let renderer = match &cfg.images {
                Some((cam, size)) => {
                    let id = env.world.idx.camera(cam).ok_or_else(|| anyhow::anyhow!("no camera '{cam}' in {}", spec.name))?;
                    Some((Renderer::new(env.world.model(), *size, *size)?, id))
                }
                None => None,
            };
            Ok((env, renderer))
        },
        |(env, renderer), i| -> anyhow::Result<EpisodeRecord> {
            let plan = episode_plan(&spec, cfg.seed, i);
            let (rec, _) = collect_episode(env, &plan, renderer.as_mut().map(|(r, c)| (r, *c)))?;
            Ok(rec)
        },
    )?;
    progress.finish();
    let fps = spec.control_hz;
    let image = cfg.images.as_ref().map(|(c, s)| (c.as_str(), *s));
    let info = write_dataset(&cfg.out, &spec.name, fps, image, &records, &serde_json::to_value(cfg)?)?;
    let wall = t0.elapsed().as_secs_f64();
    let mut strategies: Vec<(String, usize, f64)> = Vec::new();
    for r in &records {
        match strategies.iter_mut().find(|s| s.0 == r.meta.strategy) {
            Some(s) => {
                s.1 += 1;
                s.2 += r.meta.success as u8 as f64;
            }
            None => strategies.push((r.meta.strategy.clone(), 1, r.meta.success as u8 as f64)),
        }
    }
    for s in &mut strategies {
        s.2 /= s.1 as f64;
    }
    Ok(CollectReport {
        scenario: spec.name.clone(),
        out: cfg.out.clone(),
        episodes: info.total_episodes,
        frames: info.total_frames,
        success_rate: records.iter().filter(|r| r.meta.success).count() as f64 / records.len().max(1) as f64,
        strategies,
        wall_time_s: wall,
        episodes_per_s: records.len() as f64 / wall,
        threads: cfg.threads,
    })
}
