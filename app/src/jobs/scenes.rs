//! `scenes`: the scenes with their key facts.

use dexdiff_sim::scenarios;
use serde::Serialize;

#[derive(Debug, Serialize)]
pub struct SceneFacts {
    pub name: String,
    pub description: String,
    pub horizon: usize,
    pub control_hz: f64,
    pub substeps: usize,
    pub object: String,
    pub object_size: [f64; 3],
    pub walls: Vec<String>,
    pub table_size: [f64; 2],
    pub optimal_plan: String,
    pub cameras: Vec<String>,
}

pub fn run() -> anyhow::Result<Vec<SceneFacts>> {
    scenarios::names()
        .into_iter()
        .map(|n| {
            let s = scenarios::load(n)?;
            Ok(SceneFacts {
                optimal_plan: dexdiff_sim::env::default_plan(&s).to_string(),
                name: s.name.clone(),
                description: s.description.clone(),
                horizon: s.horizon,
                control_hz: s.control_hz,
                substeps: s.substeps(),
                object: format!("{} ({:?})", s.object.name, s.object.shape).to_lowercase(),
                object_size: s.object.size,
                walls: s.walls.iter().map(|w| w.name.clone()).collect(),
                table_size: s.table.size,
                cameras: s.cameras.iter().map(|c| c.name.clone()).collect(),
            })
        })
        .collect()
}

pub fn print_table(facts: &[SceneFacts]) {
    println!("{:<10} {:>7} {:>4} {:<16} {:<22} {:<20} description", "scene", "horizon", "Hz", "object", "walls", "optimal plan");
    for f in facts {
        let walls = if f.walls.is_empty() { "none".to_string() } else { f.walls.join(",") };
        println!("{:<10} {:>7} {:>4} {:<16} {:<22} {:<20} {}", f.name, f.horizon, f.control_hz, f.object, walls, f.optimal_plan, f.description);
    }
}
