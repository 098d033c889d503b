//! Plan language. The planner answers *"How to grasp the book?"* with a sentence such as
//! *"Push the book to the right to the edge of the table, and grasp it from the right."*;
//! [`parse`] turns that (or a paraphrase a person would write: "slide", "shove", "against the
//! wall", "towards the table's edge", …) into `right<book, edge>` with its grasp side. A
//! sentence it cannot read is rejected with the reason, never guessed.

use dexdiff_core::{Direction, PlanTuple, Skill, Structure};
use rand::seq::SliceRandom;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Object names the corpus uses, with the spellings people write for them.
pub const OBJECTS: [(&str, &[&str]); 5] = [
    ("book", &["book", "notebook"]),
    ("box", &["box", "carton", "cardboard box"]),
    ("folder", &["folder", "file folder"]),
    ("toolbox", &["toolbox", "tool box", "tool-box"]),
    ("pan", &["pan", "frying pan", "skillet"]),
];

/// Verbs meaning the push skill.
pub const PUSH_VERBS: [&str; 7] = ["push", "slide", "shove", "move", "nudge", "drag", "shift"];
/// Verbs meaning the grasp skill.
pub const GRASP_VERBS: [&str; 5] = ["grasp", "grab", "pick", "take", "lift"];
/// Words that start a clause but are not skills we know (rejected by name).
const OTHER_VERBS: [&str; 12] = ["throw", "rotate", "flip", "turn", "tilt", "lift", "pull", "drop", "open", "stack", "place", "put"];

/// The question the planner is asked about an object.
pub fn prompt(object: &str) -> String {
    format!("How to grasp the {object}?")
}

fn dir_phrase(d: Direction) -> &'static str {
    match d {
        Direction::Left => "to the left",
        Direction::Right => "to the right",
        Direction::Front => "to the front",
        Direction::Back => "to the back",
    }
}

fn structure_phrase(s: Structure) -> &'static str {
    match s {
        Structure::Edge => "to the edge of the table",
        Structure::Wall => "against the wall",
    }
}

/// The canonical answer for a plan: what the planner is trained to say.
pub fn canonical_sentence(t: &PlanTuple) -> String {
    format!("Push the {} {} {}, and grasp it from the {}.", t.object, dir_phrase(t.push), structure_phrase(t.structure), t.grasp_side())
}

/// The answer when no structure is usable (nothing in pushing reach).
pub fn no_plan_sentence(object: &str) -> String {
    format!("The {object} cannot be grasped: no edge or wall is within reach.")
}

/// A paraphrase of the plan as a person might write it (seeded by `rng`).
pub fn paraphrase(t: &PlanTuple, rng: &mut impl Rng) -> String {
    let verb = *["Push", "Slide", "Shove", "Move", "Nudge"].choose(rng).unwrap();
    let dir = match t.push {
        Direction::Left => *["to the left", "left", "towards the left", "leftwards"].choose(rng).unwrap(),
        Direction::Right => *["to the right", "right", "towards the right", "rightwards"].choose(rng).unwrap(),
        Direction::Front => *["to the front", "forward", "towards the front", "forwards"].choose(rng).unwrap(),
        Direction::Back => *["to the back", "backward", "towards the back", "backwards"].choose(rng).unwrap(),
    };
    let structure = match t.structure {
        Structure::Edge => *["to the edge of the table", "towards the table's edge", "to the table edge", "until it overhangs the table edge", "over the edge of the table"]
            .choose(rng)
            .unwrap(),
        Structure::Wall => *["against the wall", "to the wall", "up against the wall", "until it touches the wall"].choose(rng).unwrap(),
    };
    let side = t.grasp_side();
    let grasp = [
        format!(", and grasp it from the {side}."),
        format!(", then grab it from the {side} side."),
        format!(" and pick it up from the {side}."),
        format!(". Then grasp it from the {side}."),
    ]
    .choose(rng)
    .unwrap()
    .clone();
    let object = OBJECTS.iter().find(|(n, _)| *n == t.object).map(|(_, s)| *s.choose(rng).unwrap()).unwrap_or(&t.object);
    // Direction and structure in either order ("to the right, against the wall" / "against the wall to the right").
    if rng.gen_bool(0.25) {
        format!("{verb} the {object} {structure} {dir}{grasp}")
    } else {
        format!("{verb} the {object} {dir} {structure}{grasp}")
    }
}

/// A parsed plan: the tuple, the grasp side the sentence stated (or implied), and the skills in order.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ParsedPlan {
    pub tuple: PlanTuple,
    pub grasp_side: Direction,
    pub skills: Vec<Skill>,
}

/// What a sentence says.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum Parsed {
    Plan(ParsedPlan),
    /// The sentence says the object cannot be grasped (no usable structure).
    NoPlan { object: Option<String> },
}

impl Parsed {
    pub fn tuple(&self) -> Option<&PlanTuple> {
        match self {
            Parsed::Plan(p) => Some(&p.tuple),
            Parsed::NoPlan { .. } => None,
        }
    }
}

/// Why a sentence was not understood.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ParseError {
    #[error("the sentence is empty")]
    Empty,
    #[error("unknown skill '{0}' (the skills are push and grasp)")]
    UnknownSkill(String),
    #[error("no skill: the sentence does not say to push (or slide, shove, …) the object")]
    NoSkill,
    #[error("no object: say what to push, e.g. 'push the book …'")]
    NoObject,
    #[error("no structure named: say 'to the edge of the table' or 'against the wall'")]
    NoStructure,
    #[error("two structures named ({0} and {1}); a plan uses one")]
    TwoStructures(Structure, Structure),
    #[error("no push direction: say left, right, front or back")]
    NoDirection,
    #[error("two push directions ({0} and {1}); a plan pushes one way")]
    TwoDirections(Direction, Direction),
    #[error("the grasp side '{stated}' contradicts the plan: pushing {push} {structure} means grasping from the {implied}")]
    GraspSideContradicts { stated: Direction, push: Direction, structure: String, implied: Direction },
}

fn words(s: &str) -> Vec<String> {
    s.to_lowercase()
        .replace("table's", "table")
        .replace(['-'], " ")
        .split(|c: char| !(c.is_alphanumeric() || c == '\''))
        .filter(|w| !w.is_empty())
        .map(|w| w.to_string())
        .collect()
}

fn direction_word(w: &str) -> Option<Direction> {
    Some(match w {
        "left" | "leftward" | "leftwards" => Direction::Left,
        "right" | "rightward" | "rightwards" => Direction::Right,
        "front" | "forward" | "forwards" => Direction::Front,
        "back" | "backward" | "backwards" | "rear" => Direction::Back,
        _ => return None,
    })
}

fn structure_word(w: &str) -> Option<Structure> {
    Some(match w {
        "edge" | "edges" => Structure::Edge,
        "wall" | "walls" => Structure::Wall,
        _ => return None,
    })
}

/// Words that end the object's noun phrase.
const PHRASE_END: [&str; 15] = ["to", "towards", "toward", "against", "into", "onto", "over", "off", "up", "until", "and", "then", "so", "from", "across"];

/// The canonical object name for a noun phrase ("tool box" → "toolbox"); unknown names pass through.
pub fn canonical_object(phrase: &str) -> String {
    let p = phrase.trim().to_lowercase();
    for (name, spellings) in OBJECTS {
        if spellings.iter().any(|s| *s == p) {
            return name.to_string();
        }
    }
    p
}

/// Parses a plan sentence (see the module docs). Never guesses: any doubt is an error.
pub fn parse(sentence: &str) -> Result<Parsed, ParseError> {
    let w = words(sentence);
    if w.is_empty() {
        return Err(ParseError::Empty);
    }
    // The object's noun phrase after word i: (canonical name, index just past the phrase).
    let object_after = |i: usize| -> Option<(String, usize)> {
        let mut j = i + 1;
        while j < w.len() && matches!(w[j].as_str(), "the" | "a" | "an" | "this" | "that" | "it") {
            if w[j] == "it" {
                return None;
            }
            j += 1;
        }
        let start = j;
        while j < w.len() && !PHRASE_END.contains(&w[j].as_str()) && direction_word(&w[j]).is_none() && j - start < 3 {
            j += 1;
        }
        (j > start).then(|| (canonical_object(&w[start..j].join(" ")), j))
    };
    // "The book cannot be grasped: no edge or wall is within reach."
    let negated = w.iter().any(|x| matches!(x.as_str(), "cannot" | "can't" | "impossible" | "unreachable")) || w.windows(2).any(|p| p[0] == "not" && p[1] == "possible");
    if negated && !w.iter().any(|x| PUSH_VERBS.contains(&x.as_str())) {
        let object = w.iter().position(|x| x == "the").and_then(|i| {
            let phrase: Vec<&str> = w[i + 1..].iter().take_while(|x| !matches!(x.as_str(), "cannot" | "can't" | "is" | "can")).map(|s| s.as_str()).collect();
            (!phrase.is_empty()).then(|| canonical_object(&phrase.join(" ")))
        });
        return Ok(Parsed::NoPlan { object });
    }
    // The push clause: from the push verb to the grasp verb (or the end).
    let push_at = w.iter().position(|x| PUSH_VERBS.contains(&x.as_str()));
    let Some(push_at) = push_at else {
        if let Some(v) = w.iter().find(|x| OTHER_VERBS.contains(&x.as_str()) && !GRASP_VERBS.contains(&x.as_str())) {
            return Err(ParseError::UnknownSkill(v.clone()));
        }
        return Err(ParseError::NoSkill);
    };
    if push_at > 0 {
        if let Some(v) = w[..push_at].iter().find(|x| OTHER_VERBS.contains(&x.as_str())) {
            return Err(ParseError::UnknownSkill(v.clone()));
        }
    }
    let grasp_at = w[push_at..].iter().position(|x| GRASP_VERBS.contains(&x.as_str())).map(|i| i + push_at);
    let push_clause = &w[push_at..grasp_at.unwrap_or(w.len())];
    let (object, object_end) = object_after(push_at).ok_or(ParseError::NoObject)?;
    let rest = &push_clause[1..];
    let mut structures: Vec<Structure> = rest.iter().filter_map(|x| structure_word(x)).collect();
    structures.dedup();
    let structure = match structures.as_slice() {
        [] => return Err(ParseError::NoStructure),
        [s] => *s,
        [a, b, ..] => return Err(ParseError::TwoStructures(*a, *b)),
    };
    // Directions in the push clause after the object's own words.
    let mut dirs: Vec<Direction> = push_clause.iter().skip(object_end - push_at).filter_map(|x| direction_word(x)).collect();
    dirs.dedup();
    let push = match dirs.as_slice() {
        [] => return Err(ParseError::NoDirection),
        [d] => *d,
        [a, b, ..] => return Err(ParseError::TwoDirections(*a, *b)),
    };
    let tuple = PlanTuple::new(push, object, structure);
    let implied = tuple.grasp_side();
    let mut skills = vec![Skill::Push];
    let mut grasp_side = implied;
    if let Some(g) = grasp_at {
        skills.push(Skill::Grasp);
        let stated: Vec<Direction> = w[g..].iter().filter_map(|x| direction_word(x)).collect();
        if let Some(&s) = stated.first() {
            if s != implied {
                return Err(ParseError::GraspSideContradicts { stated: s, push, structure: structure_phrase(structure).to_string(), implied });
            }
            grasp_side = s;
        }
    }
    Ok(Parsed::Plan(ParsedPlan { tuple, grasp_side, skills }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn all_tuples() -> Vec<PlanTuple> {
        let mut v = vec![];
        for (o, _) in OBJECTS {
            for d in Direction::ALL {
                for s in [Structure::Edge, Structure::Wall] {
                    v.push(PlanTuple::new(d, o, s));
                }
            }
        }
        v
    }

    #[test]
    fn the_papers_sentence_parses_to_its_tuple() {
        let p = parse("Push the toolbox to the right to the edge of the table, and grasp it from the right.").unwrap();
        let Parsed::Plan(p) = p else { panic!() };
        assert_eq!(p.tuple.to_string(), "right<toolbox, edge>");
        assert_eq!(p.grasp_side, Direction::Right);
        assert_eq!(p.skills, vec![Skill::Push, Skill::Grasp]);
    }

    #[test]
    fn every_canonical_sentence_round_trips() {
        for t in all_tuples() {
            let s = canonical_sentence(&t);
            assert_eq!(parse(&s).unwrap().tuple(), Some(&t), "{s}");
        }
    }

    #[test]
    fn paraphrases_parse_to_the_same_tuple() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for t in all_tuples() {
            for _ in 0..25 {
                let s = paraphrase(&t, &mut rng);
                assert_eq!(parse(&s).map(|p| p.tuple().cloned()), Ok(Some(t.clone())), "{s}");
            }
        }
    }

    #[test]
    fn hand_written_variants_parse() {
        for (s, want) in [
            ("slide the book left against the wall then grab it from the right side", "left<book, wall>"),
            ("Shove the tool box towards the table's edge, to the front. Pick it up from the front.", "front<toolbox, edge>"),
            ("nudge the frying pan backwards over the edge of the table", "back<pan, edge>"),
            ("move the notebook until it touches the wall on the right and grasp it from the left", "right<book, wall>"),
        ] {
            assert_eq!(parse(s).unwrap().tuple().map(|t| t.to_string()), Some(want.to_string()), "{s}");
        }
    }

    #[test]
    fn sentences_it_cannot_read_are_rejected_with_the_reason() {
        assert_eq!(parse("  "), Err(ParseError::Empty));
        assert_eq!(parse("Push the book to the right and grasp it."), Err(ParseError::NoStructure));
        assert_eq!(parse("Push the book to the right to the edge, against the wall"), Err(ParseError::TwoStructures(Structure::Edge, Structure::Wall)));
        assert_eq!(parse("Push the book to the left and then to the right to the edge"), Err(ParseError::TwoDirections(Direction::Left, Direction::Right)));
        assert_eq!(parse("Push the book to the edge of the table"), Err(ParseError::NoDirection));
        assert_eq!(parse("Throw the book to the right to the edge"), Err(ParseError::UnknownSkill("throw".into())));
        assert_eq!(parse("The weather is nice"), Err(ParseError::NoSkill));
        assert_eq!(parse("Push it to the right to the edge"), Err(ParseError::NoObject));
        let e = parse("Push the book to the right to the edge of the table, and grasp it from the left.").unwrap_err();
        assert!(matches!(e, ParseError::GraspSideContradicts { stated: Direction::Left, implied: Direction::Right, .. }), "{e}");
        assert!(e.to_string().contains("grasping from the right"), "{e}");
    }

    #[test]
    fn the_no_plan_answer_is_understood() {
        assert_eq!(parse(&no_plan_sentence("pan")), Ok(Parsed::NoPlan { object: Some("pan".into()) }));
    }

    #[test]
    fn object_names_are_canonical() {
        assert_eq!(canonical_object("Tool box"), "toolbox");
        assert_eq!(canonical_object("skillet"), "pan");
        assert_eq!(canonical_object("teapot"), "teapot", "unknown objects pass through");
        assert_eq!(prompt("book"), "How to grasp the book?");
    }
}
