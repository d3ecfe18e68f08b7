//! The `[fci]` config section and its checks.

use std::net::Ipv4Addr;
use std::path::Path;

use serde::{Deserialize, Serialize};
use unstuck_model::{Arm, JointVec, Limits, NJ};
use unstuck_sim::SimConfig;

/// How the emulator paces the robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Clock {
    /// A state every 1 ms of wall clock, the physics stepped every ms (as the robot).
    Realtime,
    /// Deterministic: during a motion the physics steps once per command.
    Lockstep,
}

impl Clock {
    /// Its name in the config and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Clock::Realtime => "realtime",
            Clock::Lockstep => "lockstep",
        }
    }

    /// Parses `realtime` / `lockstep`.
    pub fn parse(s: &str) -> Option<Clock> {
        match s {
            "realtime" => Some(Clock::Realtime),
            "lockstep" => Some(Clock::Lockstep),
            _ => None,
        }
    }
}

/// The `[fci]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FciConfig {
    /// Which arm: `panda` (FCI protocol version 5) or `fr3` (version 10).
    pub arm: Arm,
    /// IPv4 loopback address to listen on (TCP port 1337, UDP from an ephemeral port).
    pub address: String,
    /// `realtime` or `lockstep`.
    pub clock: Clock,
    /// Lockstep: how long (s) a motion waits for the client's next command before it is
    /// aborted with `communication_constraints_violation`.
    pub lockstep_timeout: f64,
    /// The simulator (`unstuck_sim::SimConfig`).
    pub sim: SimConfig,
}

impl Default for FciConfig {
    fn default() -> Self {
        FciConfig {
            arm: Arm::Panda,
            address: "127.0.0.1".into(),
            clock: Clock::Realtime,
            lockstep_timeout: 10.0,
            sim: SimConfig::default(),
        }
    }
}

/// A bad config value or flag: which one, and what is accepted. Shown as one line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{name}: {problem}")]
pub struct InputError {
    /// The flag (`--q0`) or field (`fci.sim.seed`).
    pub name: String,
    /// What is wrong and the accepted range.
    pub problem: String,
}

impl InputError {
    /// An error about `name`.
    pub fn new(name: impl Into<String>, problem: impl Into<String>) -> Self {
        InputError {
            name: name.into(),
            problem: problem.into(),
        }
    }
}

/// Range of `lockstep_timeout` (s).
pub const LOCKSTEP_TIMEOUT_RANGE: (f64, f64) = (0.01, 86400.0);

#[derive(Serialize)]
struct File<'a> {
    fci: &'a FciConfig,
}

impl FciConfig {
    /// The parsed address (checked by [`FciConfig::validate`]).
    pub fn ip(&self) -> Result<Ipv4Addr, InputError> {
        parse_address(&self.address, "fci.address")
    }

    /// Checks every field; the error names it with its accepted range.
    pub fn validate(&self) -> Result<(), InputError> {
        self.ip()?;
        let (lo, hi) = LOCKSTEP_TIMEOUT_RANGE;
        if !(self.lockstep_timeout >= lo && self.lockstep_timeout <= hi) {
            return Err(InputError::new(
                "fci.lockstep_timeout",
                format!("{} is outside [{lo}, {hi}] s", self.lockstep_timeout),
            ));
        }
        self.sim.validate().map_err(|e| {
            InputError::new(
                format!("fci.sim.{}", e.field),
                format!("{} is outside the accepted range {}", e.value, e.range),
            )
        })?;
        check_q0(self.arm, &self.sim.q0, "fci.sim.q0")?;
        Ok(())
    }

    /// Reads the `[fci]` section of a TOML document (other sections are ignored; a missing
    /// `[fci]` means every default).
    pub fn from_toml(text: &str, origin: &str) -> Result<FciConfig, InputError> {
        let table: toml::Table =
            toml::from_str(text).map_err(|e| InputError::new(origin, one_line(&e, text)))?;
        let Some(section) = table.get("fci") else {
            return Ok(FciConfig::default());
        };
        if !section.is_table() {
            return Err(InputError::new(origin, "`fci` must be a [section]"));
        }
        FciConfig::deserialize(section.clone()).map_err(|e| {
            // toml names the field's path when it deserialises a table ("in `sim.q0`").
            let shown = e.to_string();
            let path = shown.lines().find_map(|l| {
                l.trim()
                    .strip_prefix("in `")
                    .and_then(|p| p.strip_suffix('`'))
            });
            let name = match path {
                Some(p) => format!("{origin} [fci] {p}"),
                None => format!("{origin} [fci]"),
            };
            InputError::new(name, e.message().to_string())
        })
    }

    /// Reads a config file's `[fci]` section.
    pub fn from_file(path: &Path) -> Result<FciConfig, InputError> {
        let origin = format!("--config {}", path.display());
        let text = std::fs::read_to_string(path)
            .map_err(|e| InputError::new(&origin, format!("cannot read: {e}")))?;
        FciConfig::from_toml(&text, &origin)
    }

    /// `[fci]` with every value, as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(&File { fci: self }).unwrap_or_default()
    }
}

fn one_line(e: &toml::de::Error, text: &str) -> String {
    let line = e
        .span()
        .map(|s| text[..s.start.min(text.len())].lines().count().max(1));
    match line {
        Some(l) => format!("line {l}: {}", e.message()),
        None => e.message().to_string(),
    }
}

/// Parses an IPv4 loopback address.
pub fn parse_address(s: &str, name: &str) -> Result<Ipv4Addr, InputError> {
    match s.parse::<Ipv4Addr>() {
        Ok(ip) if ip.is_loopback() => Ok(ip),
        _ => Err(InputError::new(
            name,
            format!("{s:?} is not an IPv4 loopback address (127.0.0.0/8, e.g. 127.0.0.1)"),
        )),
    }
}

/// Parses 7 comma-separated radians (checked against the arm's joint limits by
/// [`FciConfig::validate`]).
pub fn parse_q(s: &str, name: &str) -> Result<[f64; NJ], InputError> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != NJ {
        return Err(InputError::new(
            name,
            format!(
                "expected 7 comma-separated numbers (rad), got {}",
                parts.len()
            ),
        ));
    }
    let mut q = [0.0; NJ];
    for (i, p) in parts.iter().enumerate() {
        q[i] = p.parse::<f64>().map_err(|_| {
            InputError::new(
                name,
                format!("joint {}: {p:?} is not a number (rad)", i + 1),
            )
        })?;
    }
    if let Some(i) = q.iter().position(|x| !x.is_finite()) {
        return Err(InputError::new(
            name,
            format!("joint {}: {} is not a finite number (rad)", i + 1, q[i]),
        ));
    }
    Ok(q)
}

/// Checks `q` against `arm`'s joint limits.
pub fn check_q0(arm: Arm, q: &[f64; NJ], name: &str) -> Result<(), InputError> {
    Limits::for_arm(arm)
        .check_q(&JointVec::from(*q))
        .map_err(|v| InputError::new(name, format!("{v} (the {arm}'s joint limits)")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_round_trips_through_toml() {
        let c = FciConfig::default();
        let text = c.to_toml();
        assert!(text.starts_with("[fci]"), "{text}");
        assert_eq!(FciConfig::from_toml(&text, "x").unwrap(), c);
        c.validate().unwrap();
    }

    #[test]
    fn errors_name_the_field() {
        let e = FciConfig::from_toml("[fci]\nclock = \"fast\"\n", "f").unwrap_err();
        assert!(e.problem.contains("fast"), "{e}");
        let e = FciConfig::from_toml("[fci]\nbogus = 1\n", "f").unwrap_err();
        assert!(e.problem.contains("bogus"), "{e}");
        let e = FciConfig::from_toml("[fci.sim]\nseed = \"x\"\n", "f").unwrap_err();
        assert_eq!(e.name, "f [fci] sim.seed", "{e}");
        let c = FciConfig::from_toml("[fci]\nlockstep_timeout = -1.0\n", "f").unwrap();
        assert_eq!(c.validate().unwrap_err().name, "fci.lockstep_timeout");
        let c = FciConfig::from_toml("[fci.sim]\nsubsteps = 0\n", "f").unwrap();
        assert_eq!(c.validate().unwrap_err().name, "fci.sim.substeps");
        let c = FciConfig::from_toml("[fci]\naddress = \"10.0.0.2\"\n", "f").unwrap();
        assert_eq!(c.validate().unwrap_err().name, "fci.address");
        let c = FciConfig::from_toml("[other]\nx = 1\n", "f").unwrap();
        assert_eq!(c, FciConfig::default());
    }

    #[test]
    fn fuzzed_config_files_are_refused_by_name_or_read_back_the_same() {
        // Random bytes, damaged and valid-ish `[fci]` sections: never a panic, a refusal names
        // the field or the line, and what is accepted reads back the same from its rendering.
        let parse = |t: &str| {
            let c = FciConfig::from_toml(t, "config")?;
            c.validate()?;
            Ok::<_, InputError>(c)
        };
        let parse = |t: &str| parse(t).map_err(|e| e.to_string());
        let base = FciConfig::default().to_toml();
        let tally =
            unstuck_testkit::fuzz::check_parser("[fci]", &base, 8, 3000, parse, |c| c.to_toml());
        eprintln!("fci: {tally:?}");
        assert!(tally.accepted > 100 && tally.refused > 100, "{tally:?}");
    }

    #[test]
    fn q_parsing() {
        assert!(parse_q("0,-0.79,0,-2.36,0,1.57,0", "--q0").is_ok());
        assert!(parse_q("0,0,0", "--q0").unwrap_err().problem.contains("7"));
        assert!(parse_q("0,-0.79,0,-2.36,0,1.57,x", "--q0").is_err());
        let e = check_q0(
            Arm::Panda,
            &parse_q("0,-0.79,0,0.5,0,1.57,0", "--q0").unwrap(),
            "--q0",
        )
        .unwrap_err();
        assert!(e.problem.contains("joint 4"), "{e}");
        // q6 = 0.3 is inside the Panda's range, below the FR3's (0.5445).
        let q = parse_q("0,-0.79,0,-2.36,0,0.3,0", "--q0").unwrap();
        assert!(check_q0(Arm::Panda, &q, "--q0").is_ok());
        let e = check_q0(Arm::Fr3, &q, "--q0").unwrap_err();
        assert!(
            e.problem.contains("joint 6") && e.problem.contains("fr3"),
            "{e}"
        );
        let c = FciConfig::from_toml("[fci]\narm = \"ur5\"\n", "f").unwrap_err();
        assert!(c.problem.contains("ur5"), "{c}");
        assert!(parse_q("0,-0.79,0,-2.36,0,1.57,NaN", "--q0").is_err());
    }
}
