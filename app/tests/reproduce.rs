//! A tiny end-to-end `reproduce`: its tables agree with the per-episode records, and a second
//! run redoes nothing.

use std::process::Command;

fn studio(args: &[&str]) -> serde_json::Value {
    let o = Command::new(env!("CARGO_BIN_EXE_studio")).args(args).output().unwrap();
    assert!(o.status.success(), "{:?}: {}", args, String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn a_tiny_reproduce_writes_tables_consistent_with_its_episodes_and_resumes() {
    let dir = std::env::temp_dir().join(format!("dexdiff-repro-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let p = |x: &str| dir.join(x).display().to_string();
    let args = [
        "--headless",
        "--json",
        "reproduce",
        "--out",
        &p("results"),
        "--data",
        &p("data"),
        "--runs",
        &p("runs"),
        "--scenario",
        "basic",
        "--scenario",
        "empty",
        "--method",
        "gcad",
        "--method",
        "bc",
        "--planner",
        "vlm",
        "--planner",
        "heuristic",
        "--preset",
        "tiny",
        "--steps",
        "20",
        "--steps",
        "bc=30",
        "--collect-episodes",
        "3",
        "--episodes",
        "2",
        "--threads",
        "2",
        "--generalization",
    ];
    let first = studio(&args);
    let report = &first;
    assert_eq!(report["cells"].as_array().unwrap().len(), 2 * 2 * 2, "planners × methods × scenes");
    // Every table row matches the evaluation's own episode records.
    let csv = std::fs::read_to_string(dir.join("results/table1.csv")).unwrap();
    let rows: Vec<Vec<String>> = csv.lines().skip(1).map(|l| l.split(',').map(String::from).collect()).collect();
    assert_eq!(rows.len(), 4, "{csv}");
    for r in &rows {
        assert_eq!(r[0], "vlm", "Table 1 is the first planner's");
        let eval: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join(format!("results/evals/vlm-{}-{}.json", r[1], r[2]))).unwrap()).unwrap();
        let eps = eval["episodes"].as_array().unwrap();
        let k = eps.iter().filter(|e| e["success"] == true).count();
        assert_eq!(r[3].parse::<usize>().unwrap(), eps.len());
        assert_eq!(r[4].parse::<usize>().unwrap(), k);
        let (lo, hi): (f64, f64) = (r[6].parse().unwrap(), r[7].parse().unwrap());
        let rate: f64 = r[5].parse().unwrap();
        assert!(lo <= rate && rate <= hi && (0.0..=1.0).contains(&lo) && hi <= 1.0, "Wilson interval {lo}..{hi} around {rate}");
        assert!(!r[9].is_empty() || r[1] == "bc", "the paper's success rate is beside ours: {r:?}");
        let steps = if r[1] == "bc" { "30" } else { "20" };
        assert_eq!(r[11], steps, "each run trained for its method's steps: {r:?}");
    }
    // The planner table pools the scenes of each (planner, method).
    let pcsv = std::fs::read_to_string(dir.join("results/planners.csv")).unwrap();
    for l in pcsv.lines().skip(1) {
        let f: Vec<&str> = l.split(',').collect();
        let mut k = 0;
        for scene in ["basic", "empty"] {
            let eval: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(dir.join(format!("results/evals/{}-{}-{scene}.json", f[0], f[1]))).unwrap()).unwrap();
            k += eval["episodes"].as_array().unwrap().iter().filter(|e| e["success"] == true).count();
        }
        assert_eq!(f[2].parse::<usize>().unwrap(), k, "{l}");
        assert_eq!(f[3], "4");
    }
    let md = std::fs::read_to_string(dir.join("results/table1.md")).unwrap();
    assert!(md.contains("| gcad |") && md.contains("(0.85)"), "the paper's GCAD number on basic is beside ours:\n{md}");
    assert!(md.contains("Where the failures happened"));
    for png in ["success.png", "distance.png"] {
        let img = image::open(dir.join("results").join(png)).unwrap();
        assert!(img.width() > 400, "{png}");
    }
    assert!(dir.join("results/config.json").is_file());
    // The generalization table: every method on each scene's variant beyond the training ranges.
    let g = std::fs::read_to_string(dir.join("results/generalization.csv")).unwrap();
    assert_eq!(g.lines().count(), 1 + 2 * 2, "{g}");
    for l in g.lines().skip(1) {
        let f: Vec<&str> = l.split(',').collect();
        let eval: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join(format!("results/evals/vlm-{}-{}-ood.json", f[1], f[2]))).unwrap()).unwrap();
        assert_eq!(eval["scenario"], format!("{}-ood", f[2]), "evaluated on the variant");
        assert!(!f[9].is_empty(), "beside the in-distribution rate");
    }
    // Resumable: a second run reuses every dataset, run and evaluation.
    let again = studio(&args);
    let stages = again["stages"].as_array().unwrap();
    assert!(!stages.is_empty() && stages.iter().all(|s| s["ran"] == false), "{stages:?}");
    assert_eq!(again["cells"], first["cells"]);
    let _ = std::fs::remove_dir_all(&dir);
}
