//! `bench sim`: what users wait on in the simulator, measured here.

use dexdiff_sim::render::{Renderer, View};
use dexdiff_sim::{scenarios, Env, EnvConfig, RobotSource};
use rand::{Rng, SeedableRng};
use serde::Serialize;
use std::time::Instant;

#[derive(Debug, Serialize)]
pub struct SimBench {
    pub scenario: String,
    pub control_hz: f64,
    pub substeps_per_action: usize,
    pub env_steps_per_s: f64,
    pub env_step_ms: f64,
    pub osc_substep_us: f64,
    pub bare_substep_us: f64,
    pub osc_over_bare: f64,
    pub render: Vec<RenderBench>,
}

#[derive(Debug, Serialize)]
pub struct RenderBench {
    pub size: usize,
    pub frames_per_s: f64,
}

pub fn sim(scenario: &str, actions: usize, frames: usize) -> anyhow::Result<SimBench> {
    let spec = scenarios::load(scenario)?;
    let mut env = Env::new(EnvConfig { spec, robot: RobotSource::Builtin })?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    // Env steps with random actions, across episodes.
    env.reset(0)?;
    let t0 = Instant::now();
    let mut episode = 0;
    for _ in 0..actions {
        if env.done {
            episode += 1;
            env.reset(episode)?;
        }
        let a: [f64; 6] = std::array::from_fn(|_| rng.gen_range(-1.0..1.0));
        env.step(&a)?;
    }
    let per_step = t0.elapsed().as_secs_f64() / actions as f64;
    let timing = env.time_substeps(3, 5000)?;
    let mut render = Vec::new();
    for size in [128usize, 256] {
        env.reset(1)?;
        let cam = env.world.idx.camera("front").unwrap();
        let mut r = Renderer::new(env.world.model(), size, size)?;
        r.set_view(env.world.model(), View::Fixed(cam));
        r.render(&mut env.world.data)?; // warm-up
        let t0 = Instant::now();
        for _ in 0..frames {
            r.render(&mut env.world.data)?;
        }
        render.push(RenderBench { size, frames_per_s: frames as f64 / t0.elapsed().as_secs_f64() });
    }
    Ok(SimBench {
        scenario: env.spec().name.clone(),
        control_hz: env.spec().control_hz,
        substeps_per_action: env.spec().substeps(),
        env_steps_per_s: 1.0 / per_step,
        env_step_ms: per_step * 1e3,
        osc_substep_us: timing.osc_step_s * 1e6,
        bare_substep_us: timing.bare_step_s * 1e6,
        osc_over_bare: timing.osc_step_s / timing.bare_step_s,
        render,
    })
}

pub fn print_sim(b: &SimBench) {
    println!("| what | value |");
    println!("|---|---|");
    println!(
        "| env steps/s on `{}` ({} Hz, {} substeps/action, random actions) | {:.2} ({:.1} ms/step) |",
        b.scenario, b.control_hz, b.substeps_per_action, b.env_steps_per_s, b.env_step_ms
    );
    println!("| physics + OSC per substep | {:.1} µs |", b.osc_substep_us);
    println!("| bare mj_step per substep | {:.1} µs |", b.bare_substep_us);
    println!("| ratio (target ≤ 1.3) | {:.2} |", b.osc_over_bare);
    for r in &b.render {
        println!("| render {0}×{0} (front camera, sync + render + readback) | {1:.0} fps |", r.size, r.frames_per_s);
    }
}

#[derive(Debug, Serialize)]
pub struct PolicyBench {
    pub method: String,
    pub preset: String,
    pub parameters: usize,
    pub batch_size: usize,
    /// (sampler, steps, threads, ms per chunk)
    pub latency: Vec<(String, usize, usize, f64)>,
    /// (threads, samples/s)
    pub training: Vec<(usize, f64)>,
}

/// Inference latency per action chunk and training throughput of a method's preset, on
/// synthetic data of the real observation/action sizes.
pub fn policy(method: dexdiff_policy::Method, preset: &str, reps: usize, train_steps: usize) -> anyhow::Result<PolicyBench> {
    use dexdiff_policy::data::{Episode, Trajectories};
    use dexdiff_policy::{Policy, PolicyConfig};
    let (od, ad) = (dexdiff_core::ObservationLayout::DIM, dexdiff_core::obs::ActionLayout::DIM);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let episodes = (0..40)
        .map(|_| Episode {
            obs: (0..70 * od).map(|_| rng.gen_range(-1.0..1.0)).collect(),
            actions: (0..70 * ad).map(|_| rng.gen_range(-1.0..1.0)).collect(),
            rewards: (0..70).map(|_| rng.gen_range(-0.1..0.0)).collect(),
            success: true,
        })
        .collect();
    let data = Trajectories { obs_dim: od, action_dim: ad, episodes };
    let dir = std::env::temp_dir().join(format!("dexdiff-bench-{}", std::process::id()));
    let mut cfg = PolicyConfig::preset(method, preset, od, ad).map_err(anyhow::Error::msg)?;
    cfg.train.steps = train_steps;
    cfg.train.checkpoint_every = 0;
    let mut training = Vec::new();
    let mut parameters = 0;
    for threads in [1usize, 2] {
        std::env::set_var("RAYON_NUM_THREADS", threads.to_string());
        let r = dexdiff_policy::train::train(&cfg, &data, &dir, None, |_, _| true)?;
        parameters = r.parameters;
        training.push((threads, r.samples_per_s));
    }
    let mut latency = Vec::new();
    if method.is_diffusion() || method == dexdiff_policy::Method::Bc {
        let mut policy = Policy::load(&dir.join("checkpoint"), None)?;
        let window = vec![vec![0.1; od]; policy.cfg.obs_horizon];
        let samplers: Vec<(&str, usize)> = if method.is_diffusion() { vec![("ddpm", 100), ("ddim", 10)] } else { vec![("mlp", 1)] };
        for (sampler, steps) in samplers {
            if method.is_diffusion() {
                policy.cfg.sampler = sampler.to_string();
                policy.cfg.inference_steps = steps;
            }
            for threads in [1usize, 2] {
                std::env::set_var("RAYON_NUM_THREADS", threads.to_string());
                policy.sample(&window, 0.0, &mut rng, false)?; // warm-up
                let t0 = Instant::now();
                for _ in 0..reps {
                    policy.sample(&window, 0.0, &mut rng, false)?;
                }
                latency.push((sampler.to_string(), steps, threads, t0.elapsed().as_secs_f64() * 1e3 / reps as f64));
            }
        }
    }
    std::env::remove_var("RAYON_NUM_THREADS");
    let _ = std::fs::remove_dir_all(&dir);
    Ok(PolicyBench { method: method.as_str().into(), preset: preset.into(), parameters, batch_size: cfg.train.batch_size, latency, training })
}

pub fn print_policy(b: &PolicyBench) {
    println!("{} ({} preset, {} parameters)", b.method, b.preset, b.parameters);
    println!("| what | threads | value |");
    println!("|---|---|---|");
    for (s, n, t, ms) in &b.latency {
        println!("| inference per action chunk, {s} {n} steps | {t} | {ms:.2} ms |");
    }
    for (t, sps) in &b.training {
        println!("| training, batch {} | {t} | {sps:.0} samples/s |", b.batch_size);
    }
}
