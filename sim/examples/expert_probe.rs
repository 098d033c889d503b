// Development probe: run an expert on a few seeds and print what happened.
use dexdiff_sim::expert::{rollout, NoiseConfig};
use dexdiff_sim::{scenarios, Env, EnvConfig, RobotSource};
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let scene = &args[1];
    let n: u64 = args[2].parse().unwrap();
    let plan_s = args.get(3).cloned();
    let spec = scenarios::load(scene).unwrap();
    let mut env = Env::new(EnvConfig { spec, robot: RobotSource::Builtin }).unwrap();
    let mut ok = 0;
    let first: u64 = std::env::var("FIRST").ok().and_then(|v| v.parse().ok()).unwrap_or(0);
    for seed in first..first + n {
        let plan = plan_s.as_ref().map(|s| s.parse().unwrap()).unwrap_or_else(|| dexdiff_sim::env::default_plan(env.spec()));
        let r = rollout(&mut env, &plan, NoiseConfig::NONE, seed).unwrap();
        if r.info.success { ok += 1; }
        println!("seed {seed}: success {} D {:.3} lift {:.3} both {} tilt {:.1} active {} final {} ik {:.4}", r.info.success, r.info.distance_error, r.info.lift_height, r.info.both_fingers, r.info.object_tilt.to_degrees(), r.active_actions, r.final_phase, env.start_ik_error);
        if std::env::var("TRACE").is_ok() {
            for (i, t) in r.transitions.iter().enumerate() { println!("  {i} {} a={:?} obj={:?}", t.phase, t.action.map(|v| (v*100.0).round()/100.0), &t.obs[7..10].iter().map(|v| (v*1000.0).round()/1000.0).collect::<Vec<_>>()); }
        }
    }
    println!("{ok}/{n}");
}
