//! Which arm: the Franka Emika Panda (FER, FCI protocol version 5) or the Franka Research 3
//! (FR3, FCI protocol version 10). Everything arm-specific (URDF, link names, limits) is looked
//! up from an [`Arm`]; nothing else in the stack names an arm.

use std::fmt;
use std::str::FromStr;

/// A Franka arm the stack can drive.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum Arm {
    /// Franka Emika Panda (FER): FCI protocol version 5, system ≤ 4.2.x.
    #[default]
    Panda,
    /// Franka Research 3: FCI protocol version 10 (libfranka 0.18–0.21).
    Fr3,
}

impl Arm {
    /// Every arm, in the order the command line lists them.
    pub const ALL: [Arm; 2] = [Arm::Panda, Arm::Fr3];

    /// The name used on the command line, in config files and in summaries.
    pub fn name(self) -> &'static str {
        match self {
            Arm::Panda => "panda",
            Arm::Fr3 => "fr3",
        }
    }

    /// The FCI protocol version the arm's controller speaks.
    pub fn fci_version(self) -> u16 {
        match self {
            Arm::Panda => 5,
            Arm::Fr3 => 10,
        }
    }

    /// The arm that speaks FCI protocol version `v`, if any.
    pub fn from_fci_version(v: u16) -> Option<Arm> {
        Arm::ALL.into_iter().find(|a| a.fci_version() == v)
    }

    /// The prefix of the arm's link and joint names in its description (`panda_link0`,
    /// `fr3_joint1`).
    pub fn prefix(self) -> &'static str {
        self.name()
    }
}

impl fmt::Display for Arm {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// An arm name that is none of [`Arm::ALL`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown arm {0:?}: expected panda or fr3")]
pub struct UnknownArm(pub String);

impl FromStr for Arm {
    type Err = UnknownArm;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Arm::ALL
            .into_iter()
            .find(|a| a.name() == s)
            .ok_or_else(|| UnknownArm(s.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_versions_round_trip() {
        for a in Arm::ALL {
            assert_eq!(a.name().parse::<Arm>(), Ok(a));
            assert_eq!(Arm::from_fci_version(a.fci_version()), Some(a));
        }
        assert_eq!(Arm::from_fci_version(4), None);
        let e = "ur5".parse::<Arm>().unwrap_err().to_string();
        assert!(e.contains("panda or fr3"), "{e}");
    }
}
