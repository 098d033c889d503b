//! The demonstration recipe: which strategy, noise and mistake each episode of a dataset
//! gets (a pure function of the dataset seed and the episode index, so the same dataset
//! comes out whatever the thread count), and turning a rollout into a dataset record.

use crate::env::{default_plan, Env};
use crate::expert::{rollout, rollout_with, Mistake, NoiseConfig, Rollout};
use crate::render::{Renderer, View};
use crate::SimError;
use dexdiff_core::dataset::{EpisodeMeta, EpisodeRecord, GOAL_DIM};
use dexdiff_core::{ObservationLayout, PlanTuple, ScenarioSpec, Structure};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Episode seeds of a dataset: `seed · 100000 + index`. Evaluation seeds start at
/// [`EVAL_SEED_BASE`], so they never meet a collected one.
pub const SEEDS_PER_DATASET: u64 = 100_000;
pub const EVAL_SEED_BASE: u64 = 1_000_000_000;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodePlan {
    pub index: usize,
    pub seed: u64,
    pub plan: PlanTuple,
    pub noise: NoiseConfig,
}

/// Shares of the mix: clean demonstrations, noisy ones, deliberate mistakes.
pub const CLEAN_SHARE: f64 = 0.45;
pub const NOISY_SHARE: f64 = 0.25;
/// Probability of the optimal strategy when the scene has alternatives.
pub const OPTIMAL_SHARE: f64 = 0.6;

pub fn episode_plan(spec: &ScenarioSpec, dataset_seed: u64, index: usize) -> EpisodePlan {
    let mut rng = ChaCha8Rng::seed_from_u64(dataset_seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ index as u64);
    let optimal = default_plan(spec);
    let plan = if spec.alternatives.is_empty() || rng.gen_bool(OPTIMAL_SHARE) {
        optimal
    } else {
        let k = rng.gen_range(0..spec.alternatives.len());
        let a = &spec.alternatives[k];
        PlanTuple::new(a.push, spec.object.name.clone(), a.structure)
    };
    let q: f64 = rng.gen_range(0.0..1.0);
    let noise = if q < CLEAN_SHARE {
        NoiseConfig { action_std: 0.02, mistake: Mistake::None }
    } else if q < CLEAN_SHARE + NOISY_SHARE {
        NoiseConfig { action_std: rng.gen_range(0.2..0.5), mistake: Mistake::None }
    } else {
        // Measured on 400-episode datasets: over-push always fails, a short push mostly
        // still gets a pinch grasp; for push-to-wall, lifting early or letting go at 40°
        // still succeeded every time (the high-friction fingers recover), so the wall's
        // mistake is stalling part-way.
        let mistake = match (plan.structure, rng.gen_bool(0.5)) {
            (Structure::Edge, true) => Mistake::ShortPush,
            (Structure::Edge, false) => Mistake::OverPush,
            (Structure::Wall, _) => Mistake::Stall,
        };
        NoiseConfig { action_std: 0.02, mistake }
    };
    EpisodePlan { index, seed: dataset_seed * SEEDS_PER_DATASET + index as u64, plan, noise }
}

/// Runs one planned episode and records it (with images from `camera` when a renderer is given).
pub fn collect_episode(env: &mut Env, ep: &EpisodePlan, images: Option<(&mut Renderer, usize)>) -> Result<(EpisodeRecord, Rollout), SimError> {
    let Some((renderer, cam)) = images else {
        let r = rollout(env, &ep.plan, ep.noise, ep.seed)?;
        return Ok((record(env, ep, &r, None), r));
    };
    let mut frames = Vec::new();
    let mut view_set = false;
    let r = rollout_with(env, &ep.plan, ep.noise, ep.seed, |env| {
        if !view_set {
            renderer.set_view(env.world.model(), View::Fixed(cam));
            view_set = true;
        }
        frames.push(renderer.render(&mut env.world.data)?.to_png_bytes());
        Ok(())
    })?;
    Ok((record(env, ep, &r, Some(frames)), r))
}

fn record(env: &Env, ep: &EpisodePlan, r: &Rollout, images: Option<Vec<Vec<u8>>>) -> EpisodeRecord {
    let to32 = |v: &[f64]| -> [f32; ObservationLayout::DIM] { std::array::from_fn(|i| v[i] as f32) };
    let states: Vec<_> = r.transitions.iter().map(|t| to32(&t.obs)).collect();
    let goals = r.transitions.iter().map(|t| std::array::from_fn::<f32, GOAL_DIM, _>(|i| t.obs[ObservationLayout::GOAL_IN_OBJECT.start + i] as f32)).collect();
    EpisodeRecord {
        meta: EpisodeMeta {
            episode_index: ep.index,
            scene: env.spec().name.clone(),
            seed: ep.seed,
            strategy: ep.plan.to_string(),
            noise_std: ep.noise.action_std,
            mistake: ep.noise.mistake.as_str().into(),
            success: r.info.success,
            distance_error: r.info.distance_error,
            episode_return: r.info.episode_return,
            lift_height: r.info.lift_height,
            length: r.transitions.len(),
            from_index: 0,
        },
        states,
        goals,
        actions: r.transitions.iter().map(|t| t.action.map(|v| v as f32)).collect(),
        rewards: r.transitions.iter().map(|t| t.reward as f32).collect(),
        dones: r.transitions.iter().map(|t| t.done).collect(),
        images,
    }
}
