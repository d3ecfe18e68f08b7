//! The stack's config file: one TOML file, a section per process. Every field has a default;
//! unknown sections and unknown fields are errors that name them; each process reads the shared
//! `[stack]` section and its own.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// The sections a config file may have.
pub const SECTIONS: &[&str] = &[
    "stack",
    "bridge",
    "planner",
    "shaper",
    "supervisor",
    "friction",
    "recorder",
    "fci",
    "runtime",
];

/// Why a config file was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("config {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Not TOML, an unknown section, an unknown field, or a wrong type.
    #[error("config {path}: {detail}")]
    Parse {
        /// The file (or `<default>`).
        path: String,
        /// What is wrong, naming the section and field.
        detail: String,
    },
    /// A value outside its accepted range.
    #[error("config {path}: [{section}] {detail}")]
    Invalid {
        /// The file (or `<default>`).
        path: String,
        /// The section.
        section: &'static str,
        /// The field and its accepted range.
        detail: String,
    },
}

/// A parsed config file: its sections, still as TOML, checked against [`SECTIONS`].
#[derive(Debug, Clone, Default)]
pub struct ConfigFile {
    path: Option<PathBuf>,
    table: toml::Table,
}

impl ConfigFile {
    /// Reads and checks the top level of a config file; `None` is the all-default config.
    pub fn read(path: Option<&Path>) -> Result<Self, ConfigError> {
        match path {
            None => Ok(Self::default()),
            Some(p) => {
                let text = std::fs::read_to_string(p).map_err(|source| ConfigError::Read {
                    path: p.to_path_buf(),
                    source,
                })?;
                Self::parse(&text, Some(p.to_path_buf()))
            }
        }
    }

    /// Parses config text.
    pub fn parse(text: &str, path: Option<PathBuf>) -> Result<Self, ConfigError> {
        let name = path
            .as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_else(|| "<text>".into());
        let table: toml::Table = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: name.clone(),
            detail: toml_error(&e, Some(text)),
        })?;
        for (key, value) in &table {
            if !SECTIONS.contains(&key.as_str()) {
                return Err(ConfigError::Parse {
                    path: name,
                    detail: format!(
                        "unknown section [{key}]; expected one of {}",
                        SECTIONS.join(", ")
                    ),
                });
            }
            if !value.is_table() {
                return Err(ConfigError::Parse {
                    path: name,
                    detail: format!("`{key}` must be a [section]"),
                });
            }
        }
        Ok(ConfigFile { path, table })
    }

    fn name(&self) -> String {
        self.path
            .as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_else(|| "<default>".into())
    }

    /// Deserialises one section (absent: all defaults). Field errors name the section.
    pub fn section<T: DeserializeOwned + Default>(
        &self,
        section: &'static str,
    ) -> Result<T, ConfigError> {
        match self.table.get(section) {
            None => Ok(T::default()),
            Some(v) => T::deserialize(v.clone()).map_err(|e| ConfigError::Parse {
                path: self.name(),
                detail: format!("[{section}] {}", toml_error(&e, None)),
            }),
        }
    }

    /// An `Invalid` error for this file.
    pub fn invalid(&self, section: &'static str, detail: impl std::fmt::Display) -> ConfigError {
        ConfigError::Invalid {
            path: self.name(),
            section,
            detail: detail.to_string(),
        }
    }
}

/// A TOML error in one line that says where: `line L, column C: …` for a syntax error in
/// `text`; `key.path: …` for a value that does not fit its field (toml names the path when it
/// deserialises a table); else its message.
pub fn toml_error(e: &toml::de::Error, text: Option<&str>) -> String {
    if let (Some(text), Some(span)) = (text, e.span()) {
        let before = text.get(..span.start).unwrap_or(text);
        let line = before.matches('\n').count() + 1;
        let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
        return format!("line {line}, column {column}: {}", e.message());
    }
    let shown = e.to_string();
    let path = shown.lines().find_map(|l| {
        l.trim()
            .strip_prefix("in `")
            .and_then(|p| p.strip_suffix('`'))
    });
    match path {
        Some(p) => format!("{p}: {}", e.message()),
        None => e.message().to_string(),
    }
}

/// Reads the `[stack]` section and the process's own, and validates both with `validate`.
pub fn load_config<T: DeserializeOwned + Default>(
    path: Option<&Path>,
    section: &'static str,
    validate: impl FnOnce(&T) -> Result<(), String>,
) -> Result<(StackSection, T), ConfigError> {
    sections(&ConfigFile::read(path)?, section, validate)
}

/// [`load_config`] on a config file's text.
pub fn parse_config<T: DeserializeOwned + Default>(
    text: &str,
    section: &'static str,
    validate: impl FnOnce(&T) -> Result<(), String>,
) -> Result<(StackSection, T), ConfigError> {
    sections(&ConfigFile::parse(text, None)?, section, validate)
}

fn sections<T: DeserializeOwned + Default>(
    file: &ConfigFile,
    section: &'static str,
    validate: impl FnOnce(&T) -> Result<(), String>,
) -> Result<(StackSection, T), ConfigError> {
    let stack: StackSection = file.section("stack")?;
    stack.validate().map_err(|d| file.invalid("stack", d))?;
    let own: T = file.section(section)?;
    validate(&own).map_err(|d| file.invalid(section, d))?;
    Ok((stack, own))
}

/// The clock mode setting.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ClockSetting {
    /// Deterministic, as fast as the processes allow.
    Lockstep,
    /// 1 kHz wall clock.
    Realtime,
}

/// `[stack]`: what every process of one stack shares.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StackSection {
    /// Namespace of the stack's shared memory (the iceoryx2 prefix): stacks with different
    /// namespaces do not see each other. Letters, digits, `_` and `-`, 1–32 characters.
    pub namespace: String,
    /// Clock mode (the bridge owns the clock; the others adapt their waiting to it).
    pub clock: ClockSetting,
    /// Lockstep: how long a participant may take to answer before the run is stopped and the
    /// participant reported (s).
    pub lockstep_timeout: f64,
    /// Which arm the stack drives: `"panda"` (Franka Emika Panda) or `"fr3"` (Franka Research
    /// 3). Every service builds its model and limits from it (`ArmModel::new(arm)`); the
    /// simulator simulates it. Default `"panda"`.
    pub arm: unstuck_model::Arm,
}

impl Default for StackSection {
    fn default() -> Self {
        StackSection {
            namespace: "unstuck".into(),
            clock: ClockSetting::Lockstep,
            lockstep_timeout: 5.0,
            arm: unstuck_model::Arm::Panda,
        }
    }
}

impl StackSection {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), String> {
        let ok = !self.namespace.is_empty()
            && self.namespace.len() <= 32
            && self
                .namespace
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        if !ok {
            return Err(format!(
                "namespace = {:?} must be 1-32 characters of letters, digits, '_' or '-'",
                self.namespace
            ));
        }
        if !(self.lockstep_timeout >= 0.01 && self.lockstep_timeout <= 3600.0) {
            return Err(format!(
                "lockstep_timeout = {} s is outside [0.01, 3600] s",
                self.lockstep_timeout
            ));
        }
        Ok(())
    }
}

/// Renders a section's default as TOML with its `[name]` header.
pub fn default_section_toml<T: Serialize + Default>(section: &str) -> String {
    section_toml(section, &T::default())
}

/// Renders a section as TOML with its `[name]` header.
pub fn section_toml<T: Serialize>(section: &str, value: &T) -> String {
    let mut t = toml::Table::new();
    match toml::Table::try_from(value) {
        Ok(inner) => {
            t.insert(section.to_string(), toml::Value::Table(inner));
        }
        Err(e) => return format!("# [{section}] cannot be rendered: {e}\n"),
    }
    toml::to_string(&t).unwrap_or_else(|e| format!("# [{section}] cannot be rendered: {e}\n"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Default, Deserialize, Serialize, PartialEq)]
    #[serde(deny_unknown_fields, default)]
    struct Demo {
        gain: f64,
    }

    #[test]
    fn sections_and_fields_are_checked() {
        let f = ConfigFile::parse("[stack]\nnamespace = \"t1\"\n[shaper]\ngain = 2.0\n", None)
            .expect("valid");
        let s: StackSection = f.section("stack").expect("stack");
        assert_eq!(s.namespace, "t1");
        assert_eq!(s.clock, ClockSetting::Lockstep);
        let d: Demo = f.section("shaper").expect("shaper");
        assert_eq!(d.gain, 2.0);
        let d: Demo = f.section("planner").expect("absent is default");
        assert_eq!(d, Demo::default());

        let e = ConfigFile::parse("[shapr]\n", None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown section [shapr]"), "{e}");
        let f = ConfigFile::parse("[shaper]\ngian = 1.0\n", None).expect("top level ok");
        let e = f.section::<Demo>("shaper").unwrap_err().to_string();
        assert!(e.contains("[shaper] unknown field `gian`"), "{e}");
        let f = ConfigFile::parse("[stack]\nclock = \"fast\"\n", None).expect("top level ok");
        let e = f.section::<StackSection>("stack").unwrap_err().to_string();
        assert!(e.contains("[stack] clock: unknown variant `fast`"), "{e}");
        let f = ConfigFile::parse("[stack]\narm = \"ur5\"\n", None).expect("top level ok");
        let e = f.section::<StackSection>("stack").unwrap_err().to_string();
        assert!(e.contains("[stack] arm: unknown variant `ur5`"), "{e}");
        assert!(e.contains("`panda`") && e.contains("`fr3`"), "{e}");
        let f = ConfigFile::parse("[stack]\narm = \"fr3\"\n", None).expect("valid");
        let s: StackSection = f.section("stack").expect("stack");
        assert_eq!(s.arm, unstuck_model::Arm::Fr3);
        let f = ConfigFile::parse("[shaper]\ngain = \"x\"\n", None).expect("top level ok");
        let e = f.section::<Demo>("shaper").unwrap_err().to_string();
        assert!(
            e.ends_with("[shaper] gain: invalid type: string \"x\", expected f64"),
            "{e}"
        );
        let e = ConfigFile::parse("[stack]\nnamespace = \"a\"\nclock = \n", None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("<text>: line 3, column 9: "), "{e}");
    }

    #[test]
    fn stack_validation() {
        let mut s = StackSection::default();
        assert!(s.validate().is_ok());
        s.namespace = "a b".into();
        assert!(s.validate().unwrap_err().contains("namespace"));
        s.namespace = "ok".into();
        s.lockstep_timeout = 0.0;
        assert!(s.validate().unwrap_err().contains("lockstep_timeout"));
    }

    #[test]
    fn default_renders() {
        let t = default_section_toml::<StackSection>("stack");
        assert!(
            t.contains("[stack]")
                && t.contains("namespace = \"unstuck\"")
                && t.contains("arm = \"panda\""),
            "{t}"
        );
        let back = ConfigFile::parse(&t, None).expect("parses");
        assert_eq!(
            back.section::<StackSection>("stack").expect("stack"),
            StackSection::default()
        );
    }
}
