//! The vision-language planner's configuration: architecture sizes, training settings and the
//! optional LoRA adapter, saved as `config.json` beside every checkpoint.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VisionConfig {
    /// Input images are resized to image_size × image_size.
    pub image_size: usize,
    /// Square patches of patch × patch pixels (a ViT/SigLIP-style patch embedding).
    pub patch: usize,
    pub dim: usize,
    pub layers: usize,
    pub heads: usize,
    pub mlp: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QueryConfig {
    /// Learned query tokens (BLIP-2's Q-Former uses 32).
    pub queries: usize,
    pub layers: usize,
    pub heads: usize,
    pub mlp: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DecoderConfig {
    pub dim: usize,
    pub layers: usize,
    pub heads: usize,
    pub mlp: usize,
    /// Text tokens (prompt and answer) per sequence, after the query tokens.
    pub max_text: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoraConfig {
    pub rank: usize,
    pub alpha: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VlmTrainConfig {
    pub steps: usize,
    pub batch_size: usize,
    pub lr: f64,
    pub warmup_steps: usize,
    pub weight_decay: f64,
    pub grad_clip: f64,
    pub dropout: f64,
    /// Validation images decoded at the end of training (0: none).
    pub val_images: usize,
    /// Augmentation: each training image shifted by up to this many pixels (edges repeated)
    /// and its brightness scaled by up to ± this fraction; the plan does not change with
    /// either, so the planner learns not to depend on them.
    #[serde(default)]
    pub augment_shift: usize,
    #[serde(default)]
    pub augment_brightness: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VlmConfig {
    pub preset: String,
    pub seed: u64,
    pub vision: VisionConfig,
    pub query: QueryConfig,
    pub decoder: DecoderConfig,
    /// Set on fine-tuned checkpoints: the adapters on every attention projection.
    #[serde(default)]
    pub lora: Option<LoraConfig>,
    pub train: VlmTrainConfig,
}

impl VlmConfig {
    /// Sized for this project's CPU: trains on a few thousand rendered images in minutes and
    /// ships in a few MB.
    pub fn cpu() -> Self {
        Self {
            preset: "cpu".into(),
            seed: 0,
            // 7 × 7 patches of 16 px: 4× the training throughput of 8 px patches here
            // (147 vs 35 samples/s, `cargo run --release -p dexdiff-planner --example speed`).
            vision: VisionConfig { image_size: 112, patch: 16, dim: 64, layers: 2, heads: 4, mlp: 128 },
            query: QueryConfig { queries: 16, layers: 1, heads: 4, mlp: 128 },
            decoder: DecoderConfig { dim: 64, layers: 2, heads: 4, mlp: 128, max_text: 32 },
            lora: None,
            train: VlmTrainConfig {
                steps: 6000,
                batch_size: 32,
                lr: 1e-3,
                warmup_steps: 200,
                weight_decay: 0.05,
                grad_clip: 1.0,
                dropout: 0.1,
                val_images: 300,
                augment_shift: 4,
                augment_brightness: 0.1,
            },
        }
    }

    /// For tests: trains in seconds.
    pub fn tiny() -> Self {
        let mut c = Self::cpu();
        c.preset = "tiny".into();
        c.vision = VisionConfig { image_size: 32, patch: 8, dim: 32, layers: 1, heads: 2, mlp: 64 };
        c.query = QueryConfig { queries: 4, layers: 1, heads: 2, mlp: 64 };
        c.decoder = DecoderConfig { dim: 32, layers: 1, heads: 2, mlp: 64, max_text: 32 };
        c.train = VlmTrainConfig {
            steps: 200,
            batch_size: 8,
            lr: 1e-3,
            warmup_steps: 20,
            weight_decay: 0.01,
            grad_clip: 1.0,
            dropout: 0.0,
            val_images: 8,
            augment_shift: 0,
            augment_brightness: 0.0,
        };
        c
    }

    /// BLIP-2-like proportions at a size a GPU trains in hours (ViT-S/16 tower, 32 queries).
    pub fn gpu() -> Self {
        let mut c = Self::cpu();
        c.preset = "gpu".into();
        c.vision = VisionConfig { image_size: 224, patch: 16, dim: 384, layers: 12, heads: 6, mlp: 1536 };
        c.query = QueryConfig { queries: 32, layers: 6, heads: 6, mlp: 1536 };
        c.decoder = DecoderConfig { dim: 512, layers: 8, heads: 8, mlp: 2048, max_text: 64 };
        c.train = VlmTrainConfig {
            steps: 50_000,
            batch_size: 64,
            lr: 3e-4,
            warmup_steps: 2000,
            weight_decay: 0.05,
            grad_clip: 1.0,
            dropout: 0.1,
            val_images: 1000,
            augment_shift: 8,
            augment_brightness: 0.1,
        };
        c
    }

    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "cpu" => Some(Self::cpu()),
            "tiny" => Some(Self::tiny()),
            "gpu" => Some(Self::gpu()),
            _ => None,
        }
    }

    pub fn patches(&self) -> usize {
        (self.vision.image_size / self.vision.patch).pow(2)
    }

    pub fn validate(&self) -> Result<(), String> {
        let v = &self.vision;
        if v.patch == 0 || v.image_size % v.patch != 0 {
            return Err(format!("vision.image_size {} must be a multiple of vision.patch {}", v.image_size, v.patch));
        }
        for (what, dim, heads) in [("vision", v.dim, v.heads), ("query", v.dim, self.query.heads), ("decoder", self.decoder.dim, self.decoder.heads)] {
            if heads == 0 || dim % heads != 0 {
                return Err(format!("{what}: dim {dim} is not divisible by {heads} heads"));
            }
        }
        if self.query.queries == 0 || self.decoder.max_text < 8 {
            return Err("query.queries must be ≥ 1 and decoder.max_text ≥ 8".into());
        }
        if let Some(l) = &self.lora {
            if l.rank == 0 {
                return Err("lora.rank must be ≥ 1".into());
            }
        }
        Ok(())
    }
}
