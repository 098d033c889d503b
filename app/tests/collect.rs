//! The `collect` job end to end: a dataset pyarrow can read, the same data whatever the
//! thread count, and a killed collection that never looks complete.

use dexdiff_core::dataset::Dataset;
use std::path::{Path, PathBuf};
use std::process::Command;

fn studio() -> Command {
    Command::new(env!("CARGO_BIN_EXE_studio"))
}

fn workdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dexdiff-collect-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn collect(out: &Path, scene: &str, episodes: usize, threads: usize, extra: &[&str]) {
    let st = studio()
        .args([
            "--headless",
            "--json",
            "collect",
            "--scenario",
            scene,
            "--episodes",
            &episodes.to_string(),
            "--threads",
            &threads.to_string(),
            "--seed",
            "3",
            "--out",
        ])
        .arg(out)
        .args(extra)
        .output()
        .unwrap();
    assert!(st.status.success(), "collect failed: {}", String::from_utf8_lossy(&st.stderr));
}

fn python() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../.deps/venv/bin/python")
}

#[test]
fn a_collected_dataset_reads_in_pyarrow_and_the_same_in_rust() {
    let dir = workdir("interop");
    let out = dir.join("broad");
    collect(&out, "broad", 3, 2, &["--images", "front:48"]);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/interop/check_lerobot_layout.py");
    let py = python();
    assert!(py.exists(), "run scripts/setup.sh first: no {}", py.display());
    let r = Command::new(&py).arg(&script).arg(&out).output().unwrap();
    assert!(r.status.success(), "pyarrow check: {}{}", String::from_utf8_lossy(&r.stdout), String::from_utf8_lossy(&r.stderr));
    let ds = Dataset::open(&out).unwrap();
    assert_eq!(ds.episodes.len(), 3);
    assert_eq!(ds.frames(), 3 * 40);
    assert_eq!(ds.info.image_size, Some(48));
    // Seeds of dataset seed 3 are 300000 + index.
    assert_eq!(ds.episodes.iter().map(|e| e.seed).collect::<Vec<_>>(), vec![300_000, 300_001, 300_002]);
    let inspect = studio().args(["--headless", "--json", "dataset", "inspect"]).arg(&out).output().unwrap();
    assert!(inspect.status.success());
    let v: serde_json::Value = serde_json::from_slice(&inspect.stdout).unwrap();
    assert_eq!(v["episodes"], 3);
    assert_eq!(v["frames"], 120);
}

#[test]
fn one_thread_and_two_threads_collect_the_same_dataset() {
    let dir = workdir("threads");
    collect(&dir.join("one"), "broad", 4, 1, &[]);
    collect(&dir.join("two"), "broad", 4, 2, &[]);
    let (a, b) = (Dataset::open(&dir.join("one")).unwrap(), Dataset::open(&dir.join("two")).unwrap());
    assert_eq!(a.episodes, b.episodes);
    assert_eq!(a.states, b.states);
    assert_eq!(a.actions, b.actions);
    assert_eq!(a.rtg, b.rtg);
}

#[test]
fn a_killed_collection_is_never_left_looking_complete() {
    let dir = workdir("kill");
    let out = dir.join("basic");
    let mut child = studio().args(["--headless", "--json", "collect", "--scenario", "basic", "--episodes", "400", "--out"]).arg(&out).spawn().unwrap();
    let partial = dir.join("basic.partial");
    let t0 = std::time::Instant::now();
    while !partial.join("COLLECTING").exists() {
        assert!(t0.elapsed().as_secs() < 30, "collection never started");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    std::thread::sleep(std::time::Duration::from_millis(1500));
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    assert!(!out.join("meta/info.json").exists(), "a killed collection left a complete-looking dataset");
    let e = Dataset::open(&out).unwrap_err();
    assert!(e.to_string().contains("incomplete"), "{e}");
    let inspect = studio().args(["--headless", "dataset", "inspect"]).arg(&out).output().unwrap();
    assert!(!inspect.status.success());
    assert!(String::from_utf8_lossy(&inspect.stderr).contains("incomplete"));
    // Collecting again replaces the partial one.
    collect(&out, "basic", 2, 2, &[]);
    assert_eq!(Dataset::open(&out).unwrap().episodes.len(), 2);
    assert!(!partial.exists());
}
