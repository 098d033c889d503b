//! Injected noise and deliberate mistakes, so that a dataset mixes good and bad behaviour
//! (return-to-go conditioning only matters when it does).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Hash)]
#[serde(rename_all = "snake_case")]
pub enum Mistake {
    /// No mistake.
    None,
    /// Edge: stop pushing before the object overhangs enough to grasp.
    ShortPush,
    /// Edge: push so far that the object tips over the edge.
    OverPush,
    /// Wall: start lifting before the object reaches the wall.
    EarlyLift,
    /// Wall: let go of the object at 40° instead of letting it stand against the wall.
    HighLift,
    /// Either: stop acting (hold still) part-way through the push or the lift.
    Stall,
}

impl Mistake {
    pub fn as_str(self) -> &'static str {
        match self {
            Mistake::None => "none",
            Mistake::ShortPush => "short_push",
            Mistake::OverPush => "over_push",
            Mistake::EarlyLift => "early_lift",
            Mistake::HighLift => "high_lift",
            Mistake::Stall => "stall",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NoiseConfig {
    /// Standard deviation of Gaussian noise added to every action component.
    pub action_std: f64,
    pub mistake: Mistake,
}

impl NoiseConfig {
    pub const NONE: NoiseConfig = NoiseConfig { action_std: 0.0, mistake: Mistake::None };
}

/// Applies the action noise (deterministic per seed).
pub struct ActionNoise {
    rng: ChaCha8Rng,
    std: f64,
}

impl ActionNoise {
    pub fn new(std: f64, seed: u64) -> Self {
        Self { rng: ChaCha8Rng::seed_from_u64(seed ^ 0xA11CE), std }
    }

    pub fn apply(&mut self, a: [f64; 6]) -> [f64; 6] {
        if self.std <= 0.0 {
            return a;
        }
        let mut out = a;
        for v in &mut out {
            // Box-Muller: two uniforms give one standard normal.
            let u1: f64 = self.rng.gen_range(1e-12..1.0);
            let u2: f64 = self.rng.gen_range(0.0..1.0);
            let n = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
            *v = (*v + self.std * n).clamp(-1.0, 1.0);
        }
        out
    }
}
