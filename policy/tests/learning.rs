//! What the policy code must do: every parameter learns, diffusion keeps both modes where BC
//! averages them, GCAD follows the return it is asked for, checkpoints round-trip exactly and
//! a checkpoint of the wrong shape is refused.

use dexdiff_policy::checkpoint::CheckpointError;
use dexdiff_policy::data::{Episode, Normalizer, Prepared, Trajectories};
use dexdiff_policy::nn::Ctx;
use dexdiff_policy::schedule::NoiseSchedule;
use dexdiff_policy::train::{batch_loss, build, init_weights, loss_and_gradients, sorted_vars, train, Batch};
use dexdiff_policy::{Controller, Method, Policy, PolicyConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

const OBS: usize = 3;
const ACT: usize = 2;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dexdiff-policy-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Episodes whose observations carry no information about which of two behaviours they
/// show: `mode_a` acts (+0.8, +0.8), the others (−0.8, −0.8); `reward` is the terminal reward.
fn episodes(n: usize, len: usize, seed: u64, mode_of: impl Fn(usize) -> (bool, f32)) -> Trajectories {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let episodes = (0..n)
        .map(|i| {
            let (a, r_end) = mode_of(i);
            let v = if a { 0.8 } else { -0.8 };
            let obs: Vec<f32> = (0..len).flat_map(|t| [t as f32 / len as f32, rng.gen_range(-0.01..0.01), 0.5]).collect();
            let actions: Vec<f32> = (0..len).flat_map(|_| [v + rng.gen_range(-0.02..0.02), v + rng.gen_range(-0.02..0.02)]).collect();
            let mut rewards = vec![-0.01f32; len];
            rewards[len - 1] = r_end;
            Episode { obs, actions, rewards, success: r_end > 0.0 }
        })
        .collect();
    Trajectories { obs_dim: OBS, action_dim: ACT, episodes }
}

fn cfg(method: Method, steps: usize) -> PolicyConfig {
    let mut c = PolicyConfig::preset(method, "tiny", OBS, ACT).unwrap();
    c.train.steps = steps;
    c
}

#[test]
fn every_parameter_of_every_network_receives_a_gradient() {
    let data = episodes(8, 12, 1, |i| (i % 2 == 0, if i % 2 == 0 { 1.0 } else { -1.0 }));
    let norm = Normalizer::fit(&data);
    let prep = Prepared::new(&data, &norm);
    let dev = candle_core::Device::Cpu;
    for method in Method::ALL {
        let mut c = cfg(method, 1);
        c.train.batch_size = 16;
        let (vm, net) = build(&c, &dev).unwrap();
        init_weights(&vm, method, 3).unwrap();
        let sched = NoiseSchedule::squared_cosine(100);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let loss = batch_loss(&c, &net, &sched, &prep, &mut rng, &Ctx::train(0), &dev).unwrap();
        let grads = loss.backward().unwrap();
        let vars = sorted_vars(&vm);
        assert!(vars.len() > 4, "{method:?} has parameters");
        for (name, v) in &vars {
            let g = grads.get(v.as_tensor()).unwrap_or_else(|| panic!("{method:?}: no gradient for {name}"));
            let n = g.sqr().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap();
            assert!(n > 0.0 && n.is_finite(), "{method:?}: zero gradient for {name}");
        }
    }
}

/// Data-parallel training must take the same step as one thread: the parts' gradients sum to
/// the whole batch's, for every network (an odd batch so the parts differ in size; DT's
/// parts hold different numbers of padded steps).
#[test]
fn data_parallel_gradients_equal_the_whole_batch() {
    let data = episodes(8, 12, 2, |i| (i % 2 == 0, if i % 2 == 0 { 1.0 } else { -1.0 }));
    let norm = Normalizer::fit(&data);
    let prep = Prepared::new(&data, &norm);
    let dev = candle_core::Device::Cpu;
    let sched = NoiseSchedule::squared_cosine(100);
    for method in Method::ALL {
        let mut c = cfg(method, 1);
        c.train.batch_size = 15;
        let (vm, net) = build(&c, &dev).unwrap();
        init_weights(&vm, method, 5).unwrap();
        let vars = sorted_vars(&vm);
        let batch = Batch::draw(&c, &sched, &prep, &mut ChaCha8Rng::seed_from_u64(4), &dev).unwrap();
        let (l1, g1) = loss_and_gradients(&net, &batch, &vars, &mut [Ctx::train(0)]).unwrap();
        let (l3, g3) = loss_and_gradients(&net, &batch, &vars, &mut [Ctx::train(0), Ctx::train(1), Ctx::train(2)]).unwrap();
        assert!((l1 - l3).abs() <= 1e-5 * l1.abs().max(1e-3), "{method:?}: loss {l1} on one thread, {l3} on three");
        for (name, v) in &vars {
            let (a, b) = (g1.get(v.as_tensor()).unwrap(), g3.get(v.as_tensor()).unwrap_or_else(|| panic!("{method:?}: {name} lost its gradient")));
            let diff = (a - b).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
            let scale = a.abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
            assert!(diff <= 1e-4 * scale.max(1e-6), "{method:?}: {name} gradient differs by {diff} (max {scale})");
        }
    }
}

fn sample_means(p: &Policy, rtg: f64, n: usize) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let obs = vec![vec![0.5, 0.0, 0.5]; p.cfg.obs_horizon];
    (0..n)
        .map(|_| {
            // The first action the controller would execute (index T_o − 1 of the chunk).
            let s = p.sample(&obs, rtg, &mut rng, false).unwrap();
            let a = &s.chunk[p.cfg.obs_horizon - 1];
            a.iter().sum::<f64>() / a.len() as f64
        })
        .collect()
}

#[test]
fn diffusion_keeps_both_modes_where_bc_averages_them() {
    let data = episodes(40, 10, 2, |i| (i % 2 == 0, 1.0));
    for method in [Method::Dpt, Method::Dpc, Method::Bc] {
        let out = tmp(&format!("modes-{}", method.as_str()));
        let steps = match method {
            Method::Bc => 300,
            Method::Dpc => 1000,
            _ => 800,
        };
        train(&cfg(method, steps), &data, &out, None, 1, |_, _| true).unwrap();
        let p = Policy::load(&out.join("checkpoint"), Some(method)).unwrap();
        let m = sample_means(&p, 0.0, 40);
        let hi = m.iter().filter(|&&v| v > 0.5).count();
        let lo = m.iter().filter(|&&v| v < -0.5).count();
        let mid = m.iter().filter(|&&v| v.abs() < 0.3).count();
        if method == Method::Bc {
            assert_eq!(mid, 40, "BC should average the modes into the middle: {m:?}");
        } else {
            assert!(hi >= 8 && lo >= 8, "{method:?} should produce both modes: hi {hi} lo {lo} ({m:?})");
            assert!(mid <= 6, "{method:?} should not average: {mid} samples in the middle");
        }
    }
}

#[test]
fn gcad_acts_like_the_return_it_is_asked_for_and_dpt_cannot() {
    // High-return episodes act +0.8, low-return ones −0.8, from the same observations.
    let data = episodes(40, 10, 3, |i| if i % 2 == 0 { (true, 1.0) } else { (false, -1.0) });
    let out = tmp("rtg-gcad");
    train(&cfg(Method::Gcad, 600), &data, &out, None, 1, |_, _| true).unwrap();
    let p = Policy::load(&out.join("checkpoint"), Some(Method::Gcad)).unwrap();
    let high: f64 = sample_means(&p, 1.0 - 0.09, 20).iter().sum::<f64>() / 20.0;
    let low: f64 = sample_means(&p, -1.0 - 0.09, 20).iter().sum::<f64>() / 20.0;
    assert!(high > 0.5, "asked for a high return, GCAD acted {high:.2}");
    assert!(low < -0.5, "asked for a low return, GCAD acted {low:.2}");
    // The checkpoint's target return is the successful episodes' (high).
    assert!((p.meta.target_return - 0.91).abs() < 0.02, "target {}", p.meta.target_return);

    let out = tmp("rtg-dpt");
    train(&cfg(Method::Dpt, 600), &data, &out, None, 1, |_, _| true).unwrap();
    let p = Policy::load(&out.join("checkpoint"), Some(Method::Dpt)).unwrap();
    let a = sample_means(&p, 1.0, 30);
    let b = sample_means(&p, -1.0, 30);
    assert_eq!(a, b, "DP-T takes no return: the same samples whatever is asked");
    let hi = a.iter().filter(|&&v| v > 0.5).count();
    assert!(hi > 5 && hi < 25, "DP-T mixes both behaviours: {hi}/30 high");
}

#[test]
fn a_checkpoint_round_trip_gives_identical_actions_and_a_wrong_shape_is_refused() {
    let data = episodes(10, 8, 4, |i| (i % 2 == 0, 1.0));
    let out = tmp("roundtrip");
    train(&cfg(Method::Gcad, 40), &data, &out, None, 1, |_, _| true).unwrap();
    let dir = out.join("checkpoint");
    let a = Policy::load(&dir, None).unwrap();
    let b = Policy::load(&dir, None).unwrap();
    let obs = vec![vec![0.1, 0.0, 0.5]; 2];
    let sa = a.sample(&obs, 0.5, &mut ChaCha8Rng::seed_from_u64(5), true).unwrap();
    let sb = b.sample(&obs, 0.5, &mut ChaCha8Rng::seed_from_u64(5), true).unwrap();
    assert_eq!(sa.chunk, sb.chunk);
    assert_eq!(sa.trace.len(), 11, "DDIM-10 trace holds A^K and every step");
    assert_eq!(sa.trace.last().unwrap().1, sa.chunk);
    // The controller executes T_a = 2 actions per sampled chunk.
    let mut c = Controller::new(std::sync::Arc::new(a), 1);
    c.reset(None);
    let first = c.act(&obs[0], None).unwrap();
    assert_eq!(first.len(), ACT);

    // Wrong method for the file.
    let e = Policy::load(&dir, Some(Method::Dpt)).err().unwrap().to_string();
    assert!(e.contains("expected a dpt checkpoint, found a gcad one"), "{e}");
    // A config that no longer matches the weights: a wider network.
    let mut bad = dexdiff_policy::checkpoint::load_config(&dir).unwrap();
    bad.net.n_emb = 48;
    std::fs::write(dir.join("config.json"), serde_json::to_string(&bad).unwrap()).unwrap();
    let e = Policy::load(&dir, None).err().unwrap();
    let msg = e.to_string();
    assert!(matches!(e.downcast_ref::<CheckpointError>(), Some(CheckpointError::Shape { .. })), "{msg}");
    assert!(msg.contains("expects [") && msg.contains("has shape ["), "{msg}");
}

#[test]
fn training_resumes_from_its_checkpoint() {
    let data = episodes(10, 8, 5, |i| (i % 2 == 0, 1.0));
    let out = tmp("resume");
    let r1 = train(&cfg(Method::Bc, 60), &data, &out, None, 1, |s, _| s < 30).unwrap();
    assert_eq!(r1.steps, 30, "stopped early when asked");
    let r2 = train(&cfg(Method::Bc, 60), &data, &out, Some(&out.join("checkpoint")), 1, |_, _| true).unwrap();
    assert_eq!((r2.start_step, r2.steps), (30, 60));
    let log = std::fs::read_to_string(out.join("loss.csv")).unwrap();
    assert!(log.starts_with("step,loss,lr") && log.lines().count() >= 2);
}
