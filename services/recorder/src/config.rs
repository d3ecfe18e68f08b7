//! `[recorder]`: the sinks (file, viewer), the reduced rates of the 3D arm and the end-effector
//! path, and how often the per-tick series are handed to Rerun; and, from the run's `[friction]`
//! section, the velocity below which the friction dispersion counts as near zero.

use std::net::IpAddr;
use std::path::Path;

use serde::{Deserialize, Serialize};
use unstuck_friction::FrictionConfig;
use unstuck_runtime::config::{load_config, ConfigError};

/// `[recorder]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecorderConfig {
    /// The `.rrd` file written (relative to the working directory); `""` writes no file.
    pub file: String,
    /// gRPC URL of a Rerun viewer to stream to, e.g. `rerun+http://127.0.0.1:9876/proxy`; `""`
    /// streams nowhere. Loopback hosts only (`localhost`, `127.0.0.0/8`, `::1`).
    pub connect: String,
    /// Period (s of stack time) of the arm's link transforms, [0.001, 10].
    pub arm_period: f64,
    /// Period (s of stack time) at which the growing end-effector path is logged again,
    /// [0.001, 10]; its points are sampled every `arm_period`.
    pub path_period: f64,
    /// Most points kept in the end-effector path (the oldest go first), [2, 1000000].
    pub path_max_points: usize,
    /// Least time (s of stack time) between two plans drawn as `plans/j*` strips, [0.001, 10]:
    /// with a replan on every tick (`[planner] metaperiod = 0.001`) drawing each plan's 26 knots
    /// on 7 joints would cost the recorder more than the rest of a tick's data; the solve time
    /// and cost of every plan are still logged. Default 0.01 (every plan at the default 0.1 s
    /// metaperiod).
    pub plan_period: f64,
    /// The per-tick series (1 kHz) are buffered and sent to Rerun as columns every
    /// `batch_period` seconds of stack time, [0.001, 1]. A SIGKILL loses at most this much
    /// (plus what Rerun's own batcher holds, ≤ 0.2 s).
    pub batch_period: f64,
    /// After the bridge's `Finished` event, how long (s, wall clock) to wait for the friction
    /// estimator's final statistics before exiting, [0, 60].
    pub final_wait: f64,
    /// Longest wait (s) for the sinks to take everything at a flush (end of run, SIGTERM),
    /// [0.1, 600].
    pub flush_timeout: f64,
    /// The run's `[friction] near_zero` (rad/s): the bins inside ±`near_zero` are "near zero
    /// velocity" in the logged dispersion, as in the friction estimator's and the launcher's
    /// summary. Not a `[recorder]` field: [`RecorderConfig::with_friction`] reads it from the
    /// config file's `[friction]` section; the friction estimator's default until then.
    #[serde(skip)]
    pub near_zero: f64,
}

impl Default for RecorderConfig {
    fn default() -> Self {
        RecorderConfig {
            file: "unstuck.rrd".into(),
            connect: String::new(),
            arm_period: 0.02,
            path_period: 0.1,
            path_max_points: 10_000,
            plan_period: 0.01,
            batch_period: 0.1,
            final_wait: 1.0,
            flush_timeout: 10.0,
            near_zero: FrictionConfig::default().near_zero,
        }
    }
}

fn range(field: &str, v: f64, lo: f64, hi: f64, unit: &str) -> Result<(), String> {
    if !(v >= lo && v <= hi) {
        return Err(format!(
            "{field} = {v} {unit} is outside [{lo}, {hi}] {unit}"
        ));
    }
    Ok(())
}

impl RecorderConfig {
    /// Checks every field; the error names the field and its accepted range.
    pub fn validate(&self) -> Result<(), String> {
        if self.file.is_empty() && self.connect.is_empty() {
            return Err(
                "file and connect are both empty: nothing to record to (set file = \"run.rrd\" \
                 or connect = \"rerun+http://127.0.0.1:9876/proxy\")"
                    .into(),
            );
        }
        if !self.connect.is_empty() {
            check_loopback_url(&self.connect)
                .map_err(|e| format!("connect = {:?}: {e}", self.connect))?;
        }
        range("arm_period", self.arm_period, 0.001, 10.0, "s")?;
        range("path_period", self.path_period, 0.001, 10.0, "s")?;
        if !(2..=1_000_000).contains(&self.path_max_points) {
            return Err(format!(
                "path_max_points = {} is outside [2, 1000000]",
                self.path_max_points
            ));
        }
        range("plan_period", self.plan_period, 0.001, 10.0, "s")?;
        range("batch_period", self.batch_period, 0.001, 1.0, "s")?;
        range("final_wait", self.final_wait, 0.0, 60.0, "s")?;
        range("flush_timeout", self.flush_timeout, 0.1, 600.0, "s")?;
        Ok(())
    }

    /// With `near_zero` from the `[friction]` section of the config file at `path` (none: the
    /// defaults), read and checked as the friction estimator reads it: the dispersion the
    /// recorder logs is the one the run's estimator and summary mean.
    pub fn with_friction(self, path: Option<&Path>) -> Result<Self, ConfigError> {
        let (_, friction) =
            load_config::<FrictionConfig>(path, "friction", FrictionConfig::validate)?;
        Ok(RecorderConfig {
            near_zero: friction.near_zero,
            ..self
        })
    }

    /// `arm_period` in ticks (≥ 1).
    pub fn arm_ticks(&self) -> u64 {
        ticks(self.arm_period)
    }

    /// `path_period` in ticks (≥ 1).
    pub fn path_ticks(&self) -> u64 {
        ticks(self.path_period)
    }

    /// `plan_period` in ticks (≥ 1).
    pub fn plan_ticks(&self) -> u64 {
        ticks(self.plan_period)
    }

    /// `batch_period` in ticks (≥ 1).
    pub fn batch_ticks(&self) -> usize {
        ticks(self.batch_period) as usize
    }
}

fn ticks(period: f64) -> u64 {
    ((period / unstuck_msgs::TICK).round() as u64).max(1)
}

/// Checks that `url` is a Rerun proxy URL (`rerun+http://HOST:PORT/proxy`) whose host is
/// loopback: the recorder never sends a run anywhere but this machine.
pub fn check_loopback_url(url: &str) -> Result<(), String> {
    let uri: rerun::external::re_uri::RedapUri = url.parse().map_err(|e| {
        format!("not a Rerun URL ({e}); expected rerun+http://127.0.0.1:9876/proxy")
    })?;
    let rerun::external::re_uri::RedapUri::Proxy(proxy) = &uri else {
        return Err("not a viewer (proxy) URL; expected rerun+http://127.0.0.1:9876/proxy".into());
    };
    let host = proxy.origin.host.to_string();
    if is_loopback_host(&host) {
        Ok(())
    } else {
        Err(format!(
            "host {host} is not loopback: the recorder streams only to a viewer on this machine \
             (localhost, 127.0.0.1, [::1])"
        ))
    }
}

fn is_loopback_host(host: &str) -> bool {
    if host.eq_ignore_ascii_case("localhost") {
        return true;
    }
    let bare = host.trim_start_matches('[').trim_end_matches(']');
    bare.parse::<IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_rates_in_ticks() {
        let c = RecorderConfig::default();
        c.validate().unwrap();
        assert_eq!(c.arm_ticks(), 20);
        assert_eq!(c.path_ticks(), 100);
        assert_eq!(c.batch_ticks(), 100);
    }

    #[test]
    fn ranges_name_the_field() {
        let mut c = RecorderConfig {
            arm_period: 0.0,
            ..Default::default()
        };
        assert_eq!(
            c.validate().unwrap_err(),
            "arm_period = 0 s is outside [0.001, 10] s"
        );
        c.arm_period = f64::NAN;
        assert!(c.validate().unwrap_err().starts_with("arm_period = NaN"));
        c = RecorderConfig {
            path_max_points: 1,
            ..Default::default()
        };
        assert!(c.validate().unwrap_err().starts_with("path_max_points = 1"));
        c = RecorderConfig {
            batch_period: 2.0,
            ..Default::default()
        };
        assert!(c.validate().unwrap_err().starts_with("batch_period = 2"));
        c = RecorderConfig {
            plan_period: 0.0,
            ..Default::default()
        };
        assert_eq!(
            c.validate().unwrap_err(),
            "plan_period = 0 s is outside [0.001, 10] s"
        );
        assert_eq!(RecorderConfig::default().plan_ticks(), 10);
        c = RecorderConfig {
            file: String::new(),
            ..Default::default()
        };
        assert!(c.validate().unwrap_err().contains("nothing to record to"));
    }

    #[test]
    fn near_zero_comes_from_the_runs_friction_section() {
        let dir = std::env::temp_dir().join(format!("unstuck-recorder-nz-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("config.toml");
        std::fs::write(
            &file,
            "[friction]\nnear_zero = 0.05\n[recorder]\nfile = \"x.rrd\"\n",
        )
        .unwrap();
        let c = RecorderConfig::default()
            .with_friction(Some(&file))
            .unwrap();
        assert_eq!(c.near_zero, 0.05);
        let none = RecorderConfig::default().with_friction(None).unwrap();
        assert_eq!(none.near_zero, FrictionConfig::default().near_zero);
        // A bad value is the friction estimator's own refusal, naming the section and field.
        std::fs::write(&file, "[friction]\nnear_zero = -1.0\n").unwrap();
        let e = RecorderConfig::default()
            .with_friction(Some(&file))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("[friction] near_zero = -1 rad/s is outside"),
            "{e}"
        );
        // Not a [recorder] field.
        let e = unstuck_runtime::config::parse_config::<RecorderConfig>(
            "[recorder]\nnear_zero = 0.05\n",
            "recorder",
            RecorderConfig::validate,
        )
        .unwrap_err();
        assert!(e.to_string().contains("unknown field `near_zero`"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn connect_is_loopback_only() {
        for ok in [
            "rerun+http://127.0.0.1:9876/proxy",
            "rerun+http://localhost:9876/proxy",
            "rerun+http://127.3.0.1:9000/proxy",
            "rerun+http://[::1]:9876/proxy",
        ] {
            check_loopback_url(ok).unwrap_or_else(|e| panic!("{ok}: {e}"));
        }
        for bad in [
            "rerun+http://10.0.0.5:9876/proxy",
            "rerun+http://0.0.0.0:9876/proxy",
            "rerun+http://example.invalid:9876/proxy",
            "rerun+http://192.168.1.2:9876/proxy",
        ] {
            let e = check_loopback_url(bad).unwrap_err();
            assert!(e.contains("not loopback"), "{bad}: {e}");
        }
        assert!(check_loopback_url("http//nonsense").is_err());
        let c = RecorderConfig {
            connect: "rerun+http://10.1.2.3:9876/proxy".into(),
            ..Default::default()
        };
        assert!(c.validate().unwrap_err().starts_with("connect = "));
    }

    #[test]
    fn fuzzed_config_files_are_refused_by_name_or_read_back_the_same() {
        // Random bytes, damaged and valid-ish config files through the process's own loading
        // path ([stack] and [recorder], each validated): never a panic, a refusal names the
        // field or the line, and what is accepted reads back the same from its rendering.
        use unstuck_runtime::config::{parse_config, section_toml, StackSection};
        let render = |(stack, c): &(StackSection, RecorderConfig)| {
            format!(
                "{}{}",
                section_toml("stack", stack),
                section_toml("recorder", c)
            )
        };
        let base = render(&(StackSection::default(), RecorderConfig::default()));
        let parse = |t: &str| {
            parse_config::<RecorderConfig>(t, "recorder", RecorderConfig::validate)
                .map_err(|e| e.to_string())
        };
        let tally =
            unstuck_testkit::fuzz::check_parser("[recorder]", &base, 6, 3000, parse, render);
        eprintln!("recorder: {tally:?}");
        assert!(tally.accepted > 100 && tally.refused > 100, "{tally:?}");
    }
}
