//! The vision-language planner learns, decodes, saves, loads, refuses a wrong checkpoint and
//! fine-tunes only its LoRA adapters.

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use dexdiff_nn::optim::sorted_vars;
use dexdiff_nn::Ctx;
use dexdiff_planner::heuristic::Rgb;
use dexdiff_planner::vlm::model::VlmNet;
use dexdiff_planner::vlm::{self, Decoding, FinetuneOptions, LoraConfig, Sample, VlmConfig, VlmPlanner};
use dexdiff_planner::Parsed;

const RIGHT: &str = "Push the book to the right to the edge of the table, and grasp it from the right.";
const WALL: &str = "Push the book to the front against the wall, and grasp it from the back.";

/// A tan table with a red block on the left or the right half of the image.
fn scene(size: usize, right: bool) -> Vec<u8> {
    let mut v = vec![0u8; size * size * 3];
    for y in 0..size {
        for x in 0..size {
            let red = (y > size / 3 && y < 2 * size / 3) && if right { x > size / 2 + 2 } else { x < size / 2 - 2 };
            let c = if red { [200, 30, 30] } else { [180, 140, 100] };
            v[3 * (y * size + x)..3 * (y * size + x) + 3].copy_from_slice(&c);
        }
    }
    v
}

fn samples(size: usize, swap: bool) -> Vec<Sample> {
    [(true, RIGHT), (false, WALL)]
        .iter()
        .map(|&(right, answer)| Sample {
            image: scene(size, right ^ swap),
            prompt: "How to grasp the book?".into(),
            answer: answer.into(),
            object: "book".into(),
        })
        .collect()
}

fn tiny() -> VlmConfig {
    let mut c = VlmConfig::tiny();
    c.train.steps = std::env::var("VLM_STEPS").ok().and_then(|v| v.parse().ok()).unwrap_or(300);
    c.train.lr = 1e-3;
    c
}

#[test]
fn the_test_answers_are_the_canonical_sentences() {
    use dexdiff_core::{Direction, PlanTuple, Structure};
    assert_eq!(dexdiff_planner::canonical_sentence(&PlanTuple::new(Direction::Right, "book", Structure::Edge)), RIGHT);
    assert_eq!(dexdiff_planner::canonical_sentence(&PlanTuple::new(Direction::Front, "book", Structure::Wall)), WALL);
}

#[test]
fn every_parameter_gets_a_gradient() {
    let dev = Device::Cpu;
    let mut cfg = tiny();
    cfg.lora = Some(LoraConfig { rank: 2, alpha: 4.0 });
    let (base, lora) = (VarMap::new(), VarMap::new());
    let net = VlmNet::new(&cfg, 30, VarBuilder::from_varmap(&base, DType::F32, &dev), Some(VarBuilder::from_varmap(&lora, DType::F32, &dev))).unwrap();
    // LoRA's B starts at zero, which leaves A without a gradient: give B values first.
    for (n, v) in sorted_vars(&lora) {
        if n.ends_with("lora_b") {
            v.set(&Tensor::randn(0f32, 0.1, v.shape(), &dev).unwrap()).unwrap();
        }
    }
    let s = cfg.vision.image_size;
    let images = Tensor::randn(0f32, 1.0, (2, 3, s, s), &dev).unwrap();
    let tokens = Tensor::from_vec((0..2 * 12).map(|i| (i % 30) as u32).collect::<Vec<_>>(), (2, 12), &dev).unwrap();
    let scored = Tensor::ones((2, 12), DType::F32, &dev).unwrap();
    let loss = net.loss(&images, &tokens, &scored, &Ctx::train(0)).unwrap();
    let grads = loss.backward().unwrap();
    let all: Vec<_> = sorted_vars(&base).into_iter().chain(sorted_vars(&lora)).collect();
    assert!(all.len() > 40, "{} parameters", all.len());
    for (name, v) in all {
        let g = grads.get(v.as_tensor()).unwrap_or_else(|| panic!("{name} gets no gradient"));
        let norm = g.sqr().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap();
        assert!(norm > 0.0, "{name}: zero gradient");
    }
}

#[test]
fn learns_to_answer_from_the_image_saves_loads_and_refuses_a_wrong_checkpoint() {
    let cfg = tiny();
    let data = samples(cfg.vision.image_size, false);
    let dir = std::env::temp_dir().join(format!("dexdiff-vlm-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let report = vlm::train(&cfg, &data, &data, &dir, |_, _| true).unwrap();
    assert!(report.final_loss < 0.3, "loss {}", report.final_loss);
    let p = VlmPlanner::load(&dir.join("checkpoint")).unwrap();
    assert_eq!(report.val_tuple_accuracy, Some(1.0));
    let s = cfg.vision.image_size;
    for (right, answer) in [(true, RIGHT), (false, WALL)] {
        let img = scene(s, right);
        let rgb = Rgb { width: s, height: s, data: &img };
        for dec in [Decoding::Greedy, Decoding::Beam(3)] {
            let a = p.plan(&rgb, "How to grasp the book?", dec).unwrap();
            assert_eq!(a.sentence, answer, "{dec:?}");
            assert!(matches!(a.parsed, Ok(Parsed::Plan(_))));
        }
        // An object the corpus never named is copied from the prompt.
        let a = p.plan(&rgb, "How to grasp the stapler?", Decoding::Greedy).unwrap();
        assert!(a.sentence.contains("the stapler"), "{}", a.sentence);
    }
    // A larger image is resized to the planner's input.
    let small = scene(s, true);
    let big: Vec<u8> = (0..16 * s * s)
        .flat_map(|i| {
            let (y, x) = (i / (4 * s) / 4, i % (4 * s) / 4);
            small[3 * (y * s + x)..3 * (y * s + x) + 3].to_vec()
        })
        .collect();
    assert_eq!(p.plan(&Rgb { width: 4 * s, height: 4 * s, data: &big }, "How to grasp the book?", Decoding::Greedy).unwrap().sentence, RIGHT);

    // A config whose sizes differ from the weights is refused with what was expected.
    let ck = dir.join("checkpoint");
    let mut wrong = cfg.clone();
    wrong.decoder.mlp *= 2;
    std::fs::write(ck.join("config.json"), serde_json::to_string(&wrong).unwrap()).unwrap();
    let e = VlmPlanner::load(&ck).err().unwrap().to_string();
    assert!(e.contains("has shape") && e.contains("expects"), "{e}");
    std::fs::write(ck.join("config.json"), serde_json::to_string(&cfg).unwrap()).unwrap();
    // A directory that is no checkpoint says so.
    let e = VlmPlanner::load(&dir).err().unwrap().to_string();
    assert!(e.contains("config.json") || e.contains("meta.json"), "{e}");

    // LoRA: on a corpus where the answers are swapped, only the adapters train; the base's
    // weights are copied unchanged and the tuned planner gives the new answers.
    let swapped = samples(s, true);
    let opts = FinetuneOptions { lora: LoraConfig { rank: 4, alpha: 8.0 }, steps: 150, batch_size: 8, lr: 1e-2, seed: 1, val_images: 2 };
    let tuned_dir = dir.join("tuned");
    let r = vlm::finetune(&ck, &opts, &swapped, &swapped, &tuned_dir, |_, _| true).unwrap();
    assert!(r.trained_parameters < r.parameters / 3, "{} of {}", r.trained_parameters, r.parameters);
    assert_eq!(r.val_tuple_accuracy, Some(1.0), "loss {}", r.final_loss);
    let tc = tuned_dir.join("checkpoint");
    assert_eq!(std::fs::read(ck.join("model.safetensors")).unwrap(), std::fs::read(tc.join("model.safetensors")).unwrap());
    let tuned = VlmPlanner::load(&tc).unwrap();
    let img = scene(s, true);
    assert_eq!(tuned.plan(&Rgb { width: s, height: s, data: &img }, "How to grasp the book?", Decoding::Greedy).unwrap().sentence, WALL);
    // Fine-tuning a fine-tuned planner is refused (adapters stack on a base).
    assert!(vlm::finetune(&tc, &opts, &swapped, &[], &dir.join("again"), |_, _| true).is_err());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn augmentation_shifts_and_rescales_without_changing_the_size() {
    use rand::SeedableRng;
    let s = 16;
    let img = scene(s, true);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    assert_eq!(vlm::train::augment(&img, s, 0, 0.0, &mut rng), img, "no augmentation: the image itself");
    let mut moved = 0;
    for _ in 0..20 {
        let a = vlm::train::augment(&img, s, 3, 0.1, &mut rng);
        assert_eq!(a.len(), img.len());
        // Still a red block on a tan table: the number of reddish pixels changes by at most the shifted rows/columns.
        let red = |v: &[u8]| v.chunks(3).filter(|p| p[0] > 150 && p[1] < 80).count();
        assert!((red(&a) as i64 - red(&img) as i64).abs() <= 3 * 16 * 2, "{} vs {}", red(&a), red(&img));
        moved += (a != img) as usize;
    }
    assert!(moved >= 18, "augmented copies differ from the original");
}
