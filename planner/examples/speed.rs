//! Training throughput of planner sizes: `cargo run --release -p dexdiff-planner --example speed -- SIZE PATCH DIM QUERIES`.
use dexdiff_planner::vlm::{self, Sample, VlmConfig};
fn main() {
    let a: Vec<usize> = std::env::args().skip(1).map(|x| x.parse().unwrap()).collect();
    let mut cfg = VlmConfig::cpu();
    cfg.vision.image_size = a[0];
    cfg.vision.patch = a[1];
    cfg.vision.dim = a[2];
    cfg.decoder.dim = a[2];
    cfg.query.queries = a[3];
    cfg.train.steps = 10;
    cfg.train.val_images = 0;
    let s = cfg.vision.image_size;
    let samples: Vec<Sample> = (0..8)
        .map(|i| Sample {
            image: vec![(i * 30) as u8; 3 * s * s],
            prompt: "How to grasp the book?".into(),
            answer: "Push the book to the right to the edge of the table, and grasp it from the right.".into(),
            object: "book".into(),
        })
        .collect();
    let r = vlm::train(&cfg, &samples, &[], &std::env::temp_dir().join("speed"), |_, _| true).unwrap();
    println!("{:?} {} params {:.0} samples/s", a, r.parameters, r.samples_per_s);
}
