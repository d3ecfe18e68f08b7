//! Parsing of the command line's joint vectors and other shared arguments. Every error names the
//! flag and the accepted form or range, in one line.

use anyhow::{bail, Result};
use unstuck_model::{JointVec, LimitKind, Limits, NJ};
use unstuck_planner::SolverKind;

/// Parses `Q`: exactly 7 comma-separated finite numbers.
pub fn parse_vec<const N: usize>(flag: &str, text: &str, unit: &str) -> Result<[f64; N]> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    if parts.len() != N {
        bail!(
            "{flag}: expected {N} comma-separated numbers ({unit}), got {} in '{text}'",
            parts.len()
        );
    }
    let mut out = [0.0; N];
    for (i, p) in parts.iter().enumerate() {
        let v: f64 = p.parse().map_err(|_| {
            anyhow::anyhow!(
                "{flag}: entry {} is not a number: '{p}' (expected {N} numbers in {unit})",
                i + 1
            )
        })?;
        if !v.is_finite() {
            bail!(
                "{flag}: entry {} is {v}; every entry must be a finite number ({unit})",
                i + 1
            );
        }
        out[i] = v;
    }
    Ok(out)
}

/// Parses a joint vector and checks it against one kind of limit.
pub fn parse_joints(flag: &str, text: &str, limits: &Limits, kind: LimitKind) -> Result<JointVec> {
    let v = JointVec::from(parse_vec::<NJ>(flag, text, kind.unit())?);
    if let Err(e) = limits.check(kind, &v, 0.0) {
        bail!("{flag}: {e}");
    }
    Ok(v)
}

/// Parses a QP solver's name (`active-set`, `clarabel`, [`SolverKind::as_str`]).
pub fn parse_solver(flag: &str, text: &str) -> Result<SolverKind> {
    SolverKind::parse(text.trim()).map_err(|_| {
        let names: Vec<String> = SolverKind::ALL.iter().map(|k| format!("\"{k}\"")).collect();
        anyhow::anyhow!(
            "{flag}: {text:?} is not a solver; accepted: {} (default \"{}\")",
            names.join(", "),
            SolverKind::default()
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_name_the_flag() {
        let l = Limits::panda();
        let e = parse_joints("--q", "0,0,0,-1,0,1", &l, LimitKind::Position).unwrap_err();
        assert_eq!(
            e.to_string(),
            "--q: expected 7 comma-separated numbers (rad), got 6 in '0,0,0,-1,0,1'"
        );
        let e = parse_joints("--q", "0,0,0,-1,0,1,NaN", &l, LimitKind::Position).unwrap_err();
        assert!(e.to_string().contains("entry 7 is NaN"), "{e}");
        let e = parse_joints("--q", "0,0,0,1,0,1,0", &l, LimitKind::Position).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("--q: joint 4 q = 1 rad is outside [-3.0718, -0.0698]"),
            "{e}"
        );
        let e = parse_joints("--q", "0,x,0,-1,0,1,0", &l, LimitKind::Position).unwrap_err();
        assert!(
            e.to_string().contains("entry 2 is not a number: 'x'"),
            "{e}"
        );
        assert!(parse_joints("--q", " 0, 0,0,-1,0,1,0 ", &l, LimitKind::Position).is_ok());
    }

    #[test]
    fn solver_names() {
        assert_eq!(
            parse_solver("--solver", "clarabel").unwrap(),
            SolverKind::Clarabel
        );
        assert_eq!(
            parse_solver("--solver", "active-set").unwrap(),
            SolverKind::ActiveSet
        );
        let e = parse_solver("--solver", "osqp").unwrap_err();
        assert_eq!(
            e.to_string(),
            "--solver: \"osqp\" is not a solver; accepted: \"active-set\", \"clarabel\" \
             (default \"active-set\")"
        );
    }
}
