//! The built-in scenes (compiled in, so the binary needs no asset files) and lookup of a
//! scene by name or by path.

use dexdiff_core::{ScenarioSpec, SpecError};
use std::path::Path;

pub const BUILTIN: [(&str, &str); 4] = [
    ("basic", include_str!("../../assets/scenarios/basic.toml")),
    ("empty", include_str!("../../assets/scenarios/empty.toml")),
    ("broad", include_str!("../../assets/scenarios/broad.toml")),
    ("surround", include_str!("../../assets/scenarios/surround.toml")),
];

pub fn names() -> Vec<&'static str> {
    BUILTIN.iter().map(|(n, _)| *n).collect()
}

/// A scene by built-in name (`basic`) or by the path of a spec file.
pub fn load(name_or_path: &str) -> Result<ScenarioSpec, SpecError> {
    if let Some((n, src)) = BUILTIN.iter().find(|(n, _)| *n == name_or_path) {
        return ScenarioSpec::from_toml(src, &format!("assets/scenarios/{n}.toml"));
    }
    let p = Path::new(name_or_path);
    if p.exists() || name_or_path.ends_with(".toml") || name_or_path.contains('/') {
        return ScenarioSpec::from_file(p);
    }
    Err(SpecError {
        file: name_or_path.to_string(),
        key: String::new(),
        line: None,
        message: format!("no built-in scene '{name_or_path}' (built-in: {}) and no such file", names().join(", ")),
    })
}
