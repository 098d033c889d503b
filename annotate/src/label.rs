//! A plan label on an image and the review states an image moves through.

use dexdiff_core::{Direction, PlanTuple, Skill, Structure};
use serde::{Deserialize, Serialize};

/// What an annotator says about an image: the prompt and the plan (skill, object,
/// structure, push direction, grasp side) with its sentence. `structure = None` means
/// "nothing in reach: the object cannot be grasped".
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct Label {
    pub prompt: String,
    pub skill: Option<Skill>,
    pub object: String,
    pub structure: Option<Structure>,
    pub push: Option<Direction>,
    pub grasp_side: Option<Direction>,
    pub sentence: String,
}

impl Label {
    /// The label of a plan tuple, with the canonical prompt and the given sentence.
    pub fn of_plan(t: &PlanTuple, sentence: impl Into<String>) -> Self {
        Self {
            prompt: format!("How to grasp the {}?", t.object),
            skill: Some(Skill::Push),
            object: t.object.clone(),
            structure: Some(t.structure),
            push: Some(t.push),
            grasp_side: Some(t.grasp_side()),
            sentence: sentence.into(),
        }
    }

    /// The label saying nothing is in reach (no skill, no structure), with the given sentence.
    pub fn no_plan(object: &str, sentence: impl Into<String>) -> Self {
        Self { prompt: format!("How to grasp the {object}?"), object: object.into(), sentence: sentence.into(), ..Default::default() }
    }

    /// The plan tuple, when the label names a push with a structure and a direction.
    pub fn tuple(&self) -> Option<PlanTuple> {
        Some(PlanTuple::new(self.push?, self.object.clone(), self.structure?))
    }

    /// What is missing or inconsistent before the label can be submitted (empty: complete).
    pub fn problems(&self) -> Vec<String> {
        let mut p = vec![];
        if self.prompt.trim().is_empty() {
            p.push("no prompt".to_string());
        }
        if self.object.trim().is_empty() {
            p.push("no object".to_string());
        }
        // No skill and no structure is the "nothing in reach" answer.
        if self.skill.is_none() && (self.structure.is_some() || self.push.is_some()) {
            p.push("no skill".to_string());
        }
        if self.skill == Some(Skill::Push) {
            if self.structure.is_none() {
                p.push("a push needs a structure (edge or wall)".to_string());
            }
            if self.push.is_none() {
                p.push("a push needs a direction".to_string());
            }
            if let Some(t) = self.tuple() {
                if let Some(g) = self.grasp_side {
                    if g != t.grasp_side() {
                        p.push(format!("grasp side {g} contradicts {t} (grasp from the {})", t.grasp_side()));
                    }
                }
            }
        }
        if self.sentence.trim().is_empty() {
            p.push("no plan sentence".to_string());
        }
        p
    }

    /// The labelled fields by name, for agreement and filters.
    pub fn fields(&self) -> [(&'static str, String); 5] {
        let o = |v: Option<String>| v.unwrap_or_else(|| "-".into());
        [
            ("skill", o(self.skill.map(|s| format!("{s:?}").to_lowercase()))),
            ("object", self.object.clone()),
            ("structure", o(self.structure.map(|s| s.to_string()))),
            ("push", o(self.push.map(|d| d.to_string()))),
            ("grasp_side", o(self.grasp_side.map(|d| d.to_string()))),
        ]
    }
}

/// Where an image is in review.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "lowercase")]
pub enum ReviewState {
    Todo,
    Draft,
    Submitted,
    Accepted,
    Rejected,
}

impl ReviewState {
    pub const ALL: [ReviewState; 5] = [ReviewState::Todo, ReviewState::Draft, ReviewState::Submitted, ReviewState::Accepted, ReviewState::Rejected];

    pub fn as_str(self) -> &'static str {
        match self {
            ReviewState::Todo => "todo",
            ReviewState::Draft => "draft",
            ReviewState::Submitted => "submitted",
            ReviewState::Accepted => "accepted",
            ReviewState::Rejected => "rejected",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|r| r.as_str() == s)
    }

    /// Whether a review may move an image from `self` to `to`. Editing a label (→ draft) is
    /// allowed from any state but accepted; submitting needs a draft (or a rejected label
    /// that was fixed); accept and reject need a submission.
    pub fn can_move_to(self, to: ReviewState) -> bool {
        use ReviewState::*;
        matches!(
            (self, to),
            (Todo, Draft)
                | (Draft, Draft)
                | (Submitted, Draft)
                | (Rejected, Draft)
                | (Draft, Submitted)
                | (Submitted, Accepted)
                | (Submitted, Rejected)
                | (Accepted, Submitted)
        )
    }
}

impl std::fmt::Display for ReviewState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}
