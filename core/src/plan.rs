//! The plan vocabulary shared by planner, policy and sim.
//!
//! Directions are as seen in the front camera's image: left and right of the image,
//! front = towards the camera, back = away from it. `dexdiff_sim::directions` is the one
//! place that turns a direction into a world axis.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Direction {
    Left,
    Right,
    Front,
    Back,
}

impl Direction {
    pub const ALL: [Direction; 4] = [Direction::Left, Direction::Right, Direction::Front, Direction::Back];

    pub fn opposite(self) -> Self {
        match self {
            Direction::Left => Direction::Right,
            Direction::Right => Direction::Left,
            Direction::Front => Direction::Back,
            Direction::Back => Direction::Front,
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Direction::Left => "left",
            Direction::Right => "right",
            Direction::Front => "front",
            Direction::Back => "back",
        }
    }
}

impl fmt::Display for Direction {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Direction {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim().to_ascii_lowercase().as_str() {
            "left" => Ok(Direction::Left),
            "right" => Ok(Direction::Right),
            "front" => Ok(Direction::Front),
            "back" => Ok(Direction::Back),
            other => Err(format!("unknown direction '{other}' (expected left, right, front or back)")),
        }
    }
}

/// The external structure used for extrinsic dexterity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Structure {
    /// The edge of the table: push until the object overhangs, grasp the overhanging side.
    Edge,
    /// A wall: push against it, lift the free side by friction, grasp it.
    Wall,
}

impl Structure {
    pub fn as_str(self) -> &'static str {
        match self {
            Structure::Edge => "edge",
            Structure::Wall => "wall",
        }
    }
}

impl fmt::Display for Structure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Structure {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim().to_ascii_lowercase().as_str() {
            "edge" => Ok(Structure::Edge),
            "wall" => Ok(Structure::Wall),
            other => Err(format!("unknown structure '{other}' (expected edge or wall)")),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Skill {
    Push,
    Grasp,
}

/// A relational plan tuple such as `right<book, edge>`: push the object towards `push`
/// using `structure`, then grasp it from `grasp_side()`.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct PlanTuple {
    pub push: Direction,
    pub object: String,
    pub structure: Structure,
}

impl PlanTuple {
    pub fn new(push: Direction, object: impl Into<String>, structure: Structure) -> Self {
        Self { push, object: object.into(), structure }
    }

    /// The side the gripper grasps from: the overhanging side for an edge, the free side
    /// (opposite the wall) for a wall.
    pub fn grasp_side(&self) -> Direction {
        match self.structure {
            Structure::Edge => self.push,
            Structure::Wall => self.push.opposite(),
        }
    }
}

impl fmt::Display for PlanTuple {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}<{}, {}>", self.push, self.object, self.structure)
    }
}

impl FromStr for PlanTuple {
    type Err = String;
    /// Parses the tuple notation `right<book, edge>`.
    fn from_str(s: &str) -> Result<Self, String> {
        let s = s.trim();
        let open = s.find('<').ok_or_else(|| format!("'{s}' is not a tuple: no '<'"))?;
        if !s.ends_with('>') {
            return Err(format!("'{s}' is not a tuple: no closing '>'"));
        }
        let push: Direction = s[..open].parse()?;
        let inner = &s[open + 1..s.len() - 1];
        let (object, structure) = inner.rsplit_once(',').ok_or_else(|| format!("'{s}' is not a tuple: expected <object, structure>"))?;
        let object = object.trim();
        if object.is_empty() {
            return Err(format!("'{s}' names no object"));
        }
        Ok(PlanTuple { push, object: object.to_string(), structure: structure.parse()? })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tuple_round_trips_through_text() {
        let t = PlanTuple::new(Direction::Right, "book", Structure::Edge);
        assert_eq!(t.to_string(), "right<book, edge>");
        assert_eq!("right<book, edge>".parse::<PlanTuple>().unwrap(), t);
        assert_eq!(" left< tool box ,wall>".parse::<PlanTuple>().unwrap().object, "tool box");
    }

    #[test]
    fn grasp_side_follows_structure() {
        assert_eq!(PlanTuple::new(Direction::Right, "box", Structure::Edge).grasp_side(), Direction::Right);
        assert_eq!(PlanTuple::new(Direction::Front, "box", Structure::Wall).grasp_side(), Direction::Back);
    }

    #[test]
    fn bad_tuples_are_rejected_with_a_reason() {
        assert!("up<book, edge>".parse::<PlanTuple>().unwrap_err().contains("unknown direction"));
        assert!("right<book, shelf>".parse::<PlanTuple>().unwrap_err().contains("unknown structure"));
        assert!("right book edge".parse::<PlanTuple>().unwrap_err().contains("no '<'"));
    }
}
