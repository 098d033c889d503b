//! Inter-annotator agreement per label field, on images labelled by two or more people:
//! observed agreement and Cohen's κ over all pairs of annotators of the same image.

use crate::store::{AnnotationRow, Corpus, Result};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FieldAgreement {
    pub field: String,
    /// Pairs of labels of the same image compared.
    pub pairs: usize,
    pub observed: f64,
    /// Cohen's κ = (p_o − p_e) / (1 − p_e), with p_e from the pooled category frequencies.
    pub kappa: f64,
}

/// Agreement per field over the annotations (pre-filled oracle drafts excluded).
pub fn agreement(annotations: &[AnnotationRow]) -> Vec<FieldAgreement> {
    let mut by_image: BTreeMap<i64, Vec<&AnnotationRow>> = BTreeMap::new();
    for a in annotations.iter().filter(|a| !a.prefilled) {
        by_image.entry(a.image_id).or_default().push(a);
    }
    let fields = ["skill", "object", "structure", "push", "grasp_side"];
    fields
        .iter()
        .enumerate()
        .map(|(fi, name)| {
            let mut pairs = 0usize;
            let mut agree = 0usize;
            let mut freq: HashMap<String, usize> = HashMap::new();
            let mut total = 0usize;
            for labels in by_image.values().filter(|v| v.len() >= 2) {
                let values: Vec<String> = labels.iter().map(|a| a.label.fields()[fi].1.clone()).collect();
                for i in 0..values.len() {
                    for j in i + 1..values.len() {
                        pairs += 1;
                        agree += (values[i] == values[j]) as usize;
                        *freq.entry(values[i].clone()).or_default() += 1;
                        *freq.entry(values[j].clone()).or_default() += 1;
                        total += 2;
                    }
                }
            }
            let observed = if pairs == 0 { f64::NAN } else { agree as f64 / pairs as f64 };
            let pe: f64 = freq.values().map(|&n| (n as f64 / total.max(1) as f64).powi(2)).sum();
            let kappa = if pairs == 0 {
                f64::NAN
            } else if (1.0 - pe).abs() < 1e-12 {
                1.0
            } else {
                (observed - pe) / (1.0 - pe)
            };
            FieldAgreement { field: name.to_string(), pairs, observed, kappa }
        })
        .collect()
}

pub fn corpus_agreement(corpus: &Corpus) -> Result<Vec<FieldAgreement>> {
    Ok(agreement(&corpus.all_annotations()?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::label::Label;
    use dexdiff_core::{Direction, PlanTuple, Structure};

    fn ann(image: i64, who: &str, push: Direction, s: Structure) -> AnnotationRow {
        AnnotationRow { image_id: image, annotator: who.into(), label: Label::of_plan(&PlanTuple::new(push, "book", s), "x"), prefilled: false, updated_at: 0.0 }
    }

    #[test]
    fn kappa_matches_a_worked_example() {
        // Two raters, 10 images, 'structure' field: 7 agreements; pooled frequencies edge 11/20,
        // wall 9/20 → p_e = 0.55² + 0.45² = 0.505, κ = (0.7 − 0.505) / 0.495 = 0.3939.
        let mut v = vec![];
        let a = ["edge", "edge", "edge", "edge", "edge", "wall", "wall", "wall", "edge", "wall"];
        let b = ["edge", "edge", "edge", "edge", "wall", "wall", "wall", "edge", "wall", "wall"];
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            v.push(ann(i as i64, "ann", Direction::Right, x.parse().unwrap()));
            v.push(ann(i as i64, "bob", Direction::Right, y.parse().unwrap()));
        }
        let r = agreement(&v);
        let s = r.iter().find(|f| f.field == "structure").unwrap();
        assert_eq!(s.pairs, 10);
        assert!((s.observed - 0.7).abs() < 1e-12);
        assert!((s.kappa - 0.393939).abs() < 1e-5, "{}", s.kappa);
        // Everyone said "right": perfect agreement on push.
        let p = r.iter().find(|f| f.field == "push").unwrap();
        assert_eq!((p.observed, p.kappa), (1.0, 1.0));
    }

    #[test]
    fn single_labels_and_oracle_drafts_do_not_count() {
        let mut v = vec![ann(1, "ann", Direction::Left, Structure::Wall), ann(2, "ann", Direction::Left, Structure::Wall)];
        let mut o = ann(1, "oracle", Direction::Right, Structure::Edge);
        o.prefilled = true;
        v.push(o);
        assert!(agreement(&v).iter().all(|f| f.pairs == 0 && f.observed.is_nan()));
    }
}
