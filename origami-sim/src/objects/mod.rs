//! The task objects: the folding ruler and the three utility knives, as [`ObjectSpec`]s.

pub mod knife;
pub mod ruler;

use crate::object::ObjectSpec;
use origami_core::{OrigamiError, Result};
use serde::{Deserialize, Serialize};

/// The simulated tasks (FORMATS.md task names).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Task {
    /// The 3-link folding ruler.
    #[serde(rename = "ruler")]
    Ruler,
    /// Utility knife a (stands in for PartNet-Mobility 101057).
    #[serde(rename = "knife-a")]
    KnifeA,
    /// Utility knife b (stands in for 101062).
    #[serde(rename = "knife-b")]
    KnifeB,
    /// Utility knife c (stands in for 101085).
    #[serde(rename = "knife-c")]
    KnifeC,
}

impl Task {
    /// Every task, in the order of FORMATS.md.
    pub const ALL: [Task; 4] = [Task::Ruler, Task::KnifeA, Task::KnifeB, Task::KnifeC];

    /// The task's name in files and command lines.
    pub fn name(self) -> &'static str {
        match self {
            Self::Ruler => "ruler",
            Self::KnifeA => "knife-a",
            Self::KnifeB => "knife-b",
            Self::KnifeC => "knife-c",
        }
    }

    /// The task called `name` (`ruler`, `knife-a`, `knife-b`, `knife-c`; `knife` = `knife-a`).
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "ruler" => Ok(Self::Ruler),
            "knife-a" | "knife" => Ok(Self::KnifeA),
            "knife-b" => Ok(Self::KnifeB),
            "knife-c" => Ok(Self::KnifeC),
            other => Err(OrigamiError::invalid(format!(
                "unknown task {other:?}: expected ruler, knife-a, knife-b or knife-c"
            ))),
        }
    }

    /// True for the knives.
    pub fn is_knife(self) -> bool {
        !matches!(self, Self::Ruler)
    }

    /// The task's object.
    pub fn object(self) -> ObjectSpec {
        match self {
            Self::Ruler => ruler::RulerParams::default().object(),
            Self::KnifeA => knife::KnifeParams::variant_a().object(self.name()),
            Self::KnifeB => knife::KnifeParams::variant_b().object(self.name()),
            Self::KnifeC => knife::KnifeParams::variant_c().object(self.name()),
        }
    }
}
