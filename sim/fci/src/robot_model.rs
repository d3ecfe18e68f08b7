//! The URDF a version-10 robot serves on `GetRobotModel`.
//!
//! libfranka ≥ 0.18 asks for it at connect and refuses to go on unless every arm joint carries
//! a `<position_based_velocity_limits velocity_offset=".." deceleration_limit=".."/>` element
//! beside its `<limit>`: from them (and the limit's `lower`, `upper`, `velocity`) it computes
//! the FR3's position-dependent velocity limits, `min(velocity, max(0, −offset +
//! √(2·deceleration·(upper − q))))` towards the upper end and the mirror image towards the
//! lower one. The vendored description (franka_description 1.0.1) has no such element, so the
//! emulator serves it with one added to each joint, with the offsets and decelerations of
//! libfranka's `rate_limiting.h` (the numbers `unstuck_model::Limits::dq_bounds` enforces).

use unstuck_model::{Arm, NJ};

/// Per joint: velocity offset (rad/s) and deceleration limit (rad/s²) of the FR3's
/// position-dependent velocity limits (`rate_limiting.h`: `−offset + √(2·deceleration·room)`,
/// written there as `√(k·room)` with k = 2·deceleration).
pub const FR3_POSITION_BASED_VELOCITY_LIMITS: [(f64, f64); NJ] = [
    (0.30, 6.0),
    (0.20, 2.585),
    (0.20, 3.5),
    (0.30, 4.0),
    (0.35, 17.0),
    (0.35, 5.5),
    (0.35, 17.0),
];

/// The URDF `arm`'s robot serves: its vendored description, on the FR3 with the
/// position-based velocity limits added to joints 1–7 (see the module doc).
pub fn served_urdf(arm: Arm) -> String {
    let text = arm.urdf();
    if arm != Arm::Fr3 {
        return text.to_string();
    }
    let mut out = String::with_capacity(text.len() + 1024);
    let mut rest = text;
    for (i, (offset, deceleration)) in FR3_POSITION_BASED_VELOCITY_LIMITS.iter().enumerate() {
        let joint = format!("<joint name=\"{}_joint{}\"", arm.prefix(), i + 1);
        let Some(start) = rest.find(&joint) else {
            continue;
        };
        let Some(len) = rest[start..].find("</joint>") else {
            continue;
        };
        let end = start + len;
        out.push_str(&rest[..end]);
        out.push_str(&format!(
            "  <position_based_velocity_limits velocity_offset=\"{offset}\" deceleration_limit=\"{deceleration}\"/>\n  "
        ));
        rest = &rest[end..];
    }
    out.push_str(rest);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use unstuck_model::{JointVec, Limits};

    /// The attribute `name` of the first element `tag` inside `joint`'s element.
    fn attr(urdf: &str, joint: &str, tag: &str, name: &str) -> f64 {
        let j = urdf.find(&format!("<joint name=\"{joint}\"")).unwrap();
        let body = &urdf[j..j + urdf[j..].find("</joint>").unwrap()];
        let t = body.find(&format!("<{tag} ")).unwrap();
        let el = &body[t..t + body[t..].find("/>").unwrap()];
        let a = el.find(&format!(" {name}=\"")).unwrap() + name.len() + 3;
        el[a..a + el[a..].find('"').unwrap()].parse().unwrap()
    }

    #[test]
    fn every_fr3_joint_has_its_limits_and_libfranka_never_allows_more_than_the_model() {
        let urdf = served_urdf(Arm::Fr3);
        let limits = Limits::for_arm(Arm::Fr3);
        for i in 0..NJ {
            let joint = format!("fr3_joint{}", i + 1);
            let get = |tag, name| attr(&urdf, &joint, tag, name);
            let v = get("limit", "velocity");
            let (lo, hi) = (get("limit", "lower"), get("limit", "upper"));
            let offset = get("position_based_velocity_limits", "velocity_offset");
            let decel = get("position_based_velocity_limits", "deceleration_limit");
            // libfranka's formulas (joint_velocity_limits.cpp), without its 1e-3 margin.
            for k in 0..=200 {
                let q = lo + (hi - lo) * f64::from(k) / 200.0;
                let up = v.min((-offset + (2.0 * decel * (hi - q)).max(0.0).sqrt()).max(0.0));
                let down = (-v).max((offset - (2.0 * decel * (q - lo)).max(0.0).sqrt()).min(0.0));
                let mut qv = JointVec::zeros();
                qv[i] = q;
                let (mlo, mhi) = limits.dq_bounds(&qv);
                assert!(
                    up <= mhi[i] + 1e-9 && down >= mlo[i] - 1e-9,
                    "joint {} at {q}",
                    i + 1
                );
            }
        }
        // Mid-range both are the constant limit.
        let mid = Limits::for_arm(Arm::Fr3)
            .dq_bounds(&JointVec::from([0.0, 0.0, 0.0, -1.6, 0.0, 2.5, 0.0]));
        assert_eq!(mid.1, JointVec::from(limits.dq_max));
        assert!(urdf.contains("<robot"));
        assert_eq!(served_urdf(Arm::Panda), Arm::Panda.urdf());
    }
}
