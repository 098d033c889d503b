//! `dataset inspect`: what a dataset holds.

use dexdiff_core::dataset::{Dataset, FeatureStats};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Debug, Serialize)]
pub struct StrategySummary {
    pub strategy: String,
    pub episodes: usize,
    pub successes: usize,
    pub mean_return: f64,
}

#[derive(Debug, Serialize)]
pub struct DatasetReport {
    pub root: String,
    pub scene: String,
    pub episodes: usize,
    pub frames: usize,
    pub fps: f64,
    pub success_rate: f64,
    pub strategies: Vec<StrategySummary>,
    pub mistakes: BTreeMap<String, (usize, usize)>,
    pub images: Option<String>,
    pub stats: BTreeMap<String, FeatureStats>,
}

pub fn inspect(root: &Path) -> anyhow::Result<DatasetReport> {
    let ds = Dataset::open(root)?;
    let mut strategies: Vec<StrategySummary> = Vec::new();
    let mut mistakes: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    for e in &ds.episodes {
        let s = match strategies.iter_mut().position(|s| s.strategy == e.strategy) {
            Some(i) => &mut strategies[i],
            None => {
                strategies.push(StrategySummary { strategy: e.strategy.clone(), episodes: 0, successes: 0, mean_return: 0.0 });
                strategies.last_mut().unwrap()
            }
        };
        s.episodes += 1;
        s.successes += e.success as usize;
        s.mean_return += e.episode_return;
        let m = mistakes.entry(e.mistake.clone()).or_default();
        m.0 += 1;
        m.1 += e.success as usize;
    }
    for s in &mut strategies {
        s.mean_return /= s.episodes as f64;
    }
    Ok(DatasetReport {
        root: root.display().to_string(),
        scene: ds.info.scene.clone(),
        episodes: ds.episodes.len(),
        frames: ds.frames(),
        fps: ds.info.fps,
        success_rate: ds.success_rate(),
        strategies,
        mistakes,
        images: ds.info.image_camera.clone().map(|c| format!("{c} {0}×{0}", ds.info.image_size.unwrap_or(0))),
        stats: ds.stats.clone(),
    })
}

pub fn print(r: &DatasetReport) {
    println!(
        "dataset {} (scene {}): {} episodes, {} frames at {} fps, {:.1}% successes{}",
        r.root,
        r.scene,
        r.episodes,
        r.frames,
        r.fps,
        100.0 * r.success_rate,
        r.images.as_ref().map(|i| format!(", images {i}")).unwrap_or_default()
    );
    println!("{:<24} {:>8} {:>9} {:>12}", "strategy", "episodes", "successes", "mean return");
    for s in &r.strategies {
        println!("{:<24} {:>8} {:>9} {:>12.3}", s.strategy, s.episodes, s.successes, s.mean_return);
    }
    println!("{:<24} {:>8} {:>9}", "mistake", "episodes", "successes");
    for (m, (n, ok)) in &r.mistakes {
        println!("{m:<24} {n:>8} {ok:>9}");
    }
    println!("{:<20} {:>5} {:>10} {:>10} {:>10}", "feature", "dims", "min", "max", "mean");
    for (name, s) in &r.stats {
        let lo = s.min.iter().cloned().fold(f64::INFINITY, f64::min);
        let hi = s.max.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let mean = s.mean.iter().sum::<f64>() / s.mean.len().max(1) as f64;
        println!("{name:<20} {:>5} {lo:>10.3} {hi:>10.3} {mean:>10.3}", s.min.len());
    }
}
