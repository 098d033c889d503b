//! `eval`: shards merge into the same report as one run; the heuristic planner chooses each
//! episode's plan from its start image.

use std::path::Path;
use std::process::Command;

fn studio(args: &[&str]) -> serde_json::Value {
    let o = Command::new(env!("CARGO_BIN_EXE_studio")).args(args).output().unwrap();
    assert!(o.status.success(), "{:?}: {}", args, String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap_or(serde_json::Value::Null)
}

#[test]
fn shards_merge_into_the_unsharded_report_and_the_heuristic_plans_each_episode() {
    let dir = std::env::temp_dir().join(format!("dexdiff-eval-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let p = |x: &str| dir.join(x).display().to_string();
    studio(&["--headless", "--json", "collect", "--scenario", "basic", "--episodes", "4", "--out", &p("data")]);
    studio(&["--headless", "--json", "train", "--method", "bc", "--preset", "tiny", "--steps", "20", "--data", &p("data"), "--out", &p("run")]);
    let base = ["--headless", "--json", "eval", "--scenario", "basic", "--checkpoint", &p("run"), "--episodes", "4", "--threads", "1"];
    let whole = studio(&[&base[..], &["--planner", "heuristic", "--out", &p("whole.json")]].concat());
    for i in 0..2 {
        studio(&[&base[..], &["--planner", "heuristic", "--shard", &format!("{i}/2"), "--out", &p(&format!("s{i}.json"))]].concat());
    }
    let merged = studio(&["--headless", "--json", "eval", "merge", &p("s0.json"), &p("s1.json")]);
    assert_eq!(merged["successes"], whole["successes"]);
    assert_eq!(merged["episodes"], whole["episodes"], "the same episodes, seed for seed");
    assert_eq!(merged["planner"], "heuristic");
    // Each episode records the plan the heuristic chose from its own start image.
    for e in whole["episodes"].as_array().unwrap() {
        let plan = e["plan"].as_str().unwrap();
        assert!(plan == "none" || plan.parse::<dexdiff_core::PlanTuple>().is_ok(), "{plan}");
        assert!(e["seed"].as_u64().unwrap() >= 1_000_000_000, "evaluation seeds never meet collected ones");
    }
    // A shard twice is refused.
    let o = Command::new(env!("CARGO_BIN_EXE_studio")).args(["--headless", "eval", "merge", &p("s0.json"), &p("s0.json")]).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("in two shards"));
    assert!(Path::new(&p("whole.config.json")).exists(), "the config is written beside the report");
    // The vision-language planner that ships plans each episode from its start image too.
    let vlm =
        studio(&["--headless", "--json", "eval", "--scenario", "basic", "--checkpoint", &p("run"), "--episodes", "2", "--threads", "1", "--planner", "vlm"]);
    assert_eq!(vlm["planner"], "vlm");
    for e in vlm["episodes"].as_array().unwrap() {
        let plan = e["plan"].as_str().unwrap();
        assert!(plan == "none" || plan.parse::<dexdiff_core::PlanTuple>().is_ok(), "{plan}");
    }
}

#[test]
fn the_shipped_default_model_loads_for_its_scene() {
    let dir = studio::jobs::eval::default_checkpoint("basic").expect("assets/models/basic-gcad ships");
    let p = dexdiff_policy::Policy::load(&dir, Some(dexdiff_policy::Method::Gcad)).unwrap();
    assert_eq!(p.meta.episodes, 400, "trained on the whole 400-episode basic dataset");
    assert!(p.meta.target_return > 0.0);
    assert_eq!(studio::jobs::eval::default_checkpoint("no-such-scene"), None);
    // The Decision Transformer ships too (the best policy of results/reproduce) for every scene.
    for scene in ["basic", "empty", "broad", "surround"] {
        let dir = studio::jobs::eval::shipped_model(scene, dexdiff_policy::Method::Dt).unwrap_or_else(|| panic!("assets/models/{scene}-dt ships"));
        let p = dexdiff_policy::Policy::load(&dir, Some(dexdiff_policy::Method::Dt)).unwrap();
        assert_eq!(p.meta.episodes, 400, "{scene}");
        assert!(dexdiff_policy::Policy::load(&dir, Some(dexdiff_policy::Method::Gcad)).is_err(), "a DT checkpoint is refused as GCAD");
    }
}
