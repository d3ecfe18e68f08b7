//! The simulated operator: pushes on the end effector with a given wrench profile, and a hand
//! that guides the end effector along a path (lead-through, the paper's Experiment 4).

use nalgebra::{Vector3, Vector6};
use serde::{Deserialize, Serialize};

use crate::config::{check_range, ConfigError};

/// One push of the operator on the end effector (the model's end-effector frame origin: the
/// flange, or the tool frame if one is configured). Force and moment are in the base frame.
///
/// The wrench ramps in over `ramp` seconds with a raised cosine, holds, and ramps out over the
/// last `ramp` seconds of `duration`: w(t) = s(t)·[moment; force], with
/// s = ½(1 − cos(π (t − start)/ramp)) on the way in and the mirror image on the way out.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Push {
    /// Start time (s from the start of the simulation).
    pub start: f64,
    /// Total duration, ramps included (s).
    pub duration: f64,
    /// Ramp-in and ramp-out time (s), at most half the duration.
    pub ramp: f64,
    /// Force on the end effector, base frame (N).
    pub force: [f64; 3],
    /// Moment on the end effector, base frame (Nm).
    pub moment: [f64; 3],
}

impl Default for Push {
    fn default() -> Self {
        Self {
            start: 1.0,
            duration: 1.0,
            ramp: 0.2,
            force: [0.0; 3],
            moment: [0.0; 3],
        }
    }
}

impl Push {
    /// Profile s(t) ∈ [0, 1] at time `t` (s).
    pub fn profile(&self, t: f64) -> f64 {
        let tau = t - self.start;
        if !(tau > 0.0 && tau < self.duration) {
            return 0.0;
        }
        let edge = tau.min(self.duration - tau);
        if self.ramp <= 0.0 || edge >= self.ramp {
            1.0
        } else {
            0.5 * (1.0 - (std::f64::consts::PI * edge / self.ramp).cos())
        }
    }

    /// The wrench [moment; force] at time `t`, in the Jacobian's [ω; v] row order.
    pub fn wrench(&self, t: f64) -> Vector6<f64> {
        let s = self.profile(t);
        if s == 0.0 {
            return Vector6::zeros();
        }
        let [mx, my, mz] = self.moment;
        let [fx, fy, fz] = self.force;
        Vector6::new(mx, my, mz, fx, fy, fz) * s
    }

    pub(crate) fn validate(&self, field: &str) -> Result<(), ConfigError> {
        check_range(&format!("{field}.start"), self.start, 0.0, 1e6)?;
        check_range(&format!("{field}.duration"), self.duration, 1e-3, 1e6)?;
        check_range(
            &format!("{field}.ramp"),
            self.ramp,
            0.0,
            0.5 * self.duration,
        )?;
        for k in 0..3 {
            check_range(&format!("{field}.force[{k}]"), self.force[k], -500.0, 500.0)?;
            check_range(
                &format!("{field}.moment[{k}]"),
                self.moment[k],
                -100.0,
                100.0,
            )?;
        }
        Ok(())
    }
}

/// A hand that guides the end effector along a path, as a person leading the arm through
/// (the paper's Experiment 4, Sec. III-E): it grips the end effector at `start`, moves a hand
/// point through `waypoints` with minimum-jerk timing, and lets go after the last one.
///
/// The hand point starts where the end effector is at `start` (the grip) and visits
/// `waypoints`, given as **offsets in m from that grip point, base frame**; segment k goes from
/// waypoint k−1 (the grip point for k = 0) to waypoint k in `durations[k]` seconds with the
/// minimum-jerk profile s(u) = 10u³ − 15u⁴ + 6u⁵, u = (t − t_k)/durations[k] (Flash & Hogan
/// 1985: the profile of point-to-point human arm movements), at rest at every waypoint.
///
/// `pauses` (optional, s, one per waypoint or empty) are hesitations: the hand point rests at
/// waypoint k for `pauses[k]` seconds before segment k+1 starts (after the last waypoint, before
/// the release ramp), still gripping. [`Guide::duration`] includes them. Empty = no pauses.
///
/// The hand pulls the end effector toward the moving hand point through the arm's and hand's
/// own compliance: f = s_g(t)·[K (p_h − p) + D (ṗ_h − ṗ)], capped at |f| ≤ `max_force`, and
/// an optional grip moment −D_r ω (capped at `max_moment`) that damps the end effector's
/// rotation. s_g ramps the grip in and out over `ramp` seconds (raised cosine, as [`Push`]).
/// p, ṗ, ω are the true end-effector position, velocity and angular velocity: the force
/// depends on the arm's state and is evaluated inside the integrator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Guide {
    /// When the hand grips the end effector (s from the start of the simulation).
    pub start: f64,
    /// Hand-point waypoints: offsets (m, base frame) from the end-effector position at `start`.
    pub waypoints: Vec<[f64; 3]>,
    /// Duration of each segment (s), one per waypoint.
    pub durations: Vec<f64>,
    /// Rest at each waypoint (s), one per waypoint or empty (no pauses): the hand point holds
    /// waypoint k for `pauses[k]` before segment k+1, the grip held.
    pub pauses: Vec<f64>,
    /// Hand stiffness K (N/m): the hand's and arm's muscle stiffness in a grip (a relaxed human
    /// arm is 100–500 N/m, Mussa-Ivaldi, Hogan & Bizzi 1985; higher when it guides a load).
    pub stiffness: f64,
    /// Hand damping D (N·s/m).
    pub damping: f64,
    /// Largest force the hand applies (N).
    pub max_force: f64,
    /// Grip-in and release time (s), at most half the total duration.
    pub ramp: f64,
    /// Rotational damping of the grip (N·m·s/rad); 0 = a point grip.
    pub moment_damping: f64,
    /// Largest grip moment (N·m).
    pub max_moment: f64,
}

impl Default for Guide {
    fn default() -> Self {
        Self {
            start: 0.5,
            waypoints: Vec::new(),
            durations: Vec::new(),
            pauses: Vec::new(),
            stiffness: 300.0,
            damping: 20.0,
            max_force: 30.0,
            ramp: 0.2,
            moment_damping: 0.0,
            max_moment: 2.0,
        }
    }
}

/// Minimum-jerk position fraction s(u) and its rate ds/du, u clamped to [0, 1].
fn min_jerk(u: f64) -> (f64, f64) {
    let u = u.clamp(0.0, 1.0);
    let u2 = u * u;
    (
        u2 * u * (10.0 - 15.0 * u + 6.0 * u2),
        30.0 * u2 * (1.0 - u) * (1.0 - u),
    )
}

impl Guide {
    /// Total duration of the guide (s): the sum of the segment durations and the pauses.
    pub fn duration(&self) -> f64 {
        self.durations.iter().sum::<f64>() + self.pauses.iter().sum::<f64>()
    }

    /// Pause after waypoint `k` (s): 0 when `pauses` is empty.
    fn pause(&self, k: usize) -> f64 {
        self.pauses.get(k).copied().unwrap_or(0.0)
    }

    /// The hand point's offset from the grip point and its velocity at time `t` (m, m/s, base
    /// frame). Before `start` the offset is 0; during a pause it rests at its waypoint; after
    /// the last segment it rests at the last waypoint.
    pub fn hand(&self, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        let mut from = Vector3::zeros();
        let mut t0 = self.start;
        for (k, (w, &d)) in self.waypoints.iter().zip(&self.durations).enumerate() {
            let to = Vector3::from(*w);
            if t < t0 + d {
                if t <= t0 {
                    return (from, Vector3::zeros());
                }
                let (s, ds) = min_jerk((t - t0) / d);
                return (from + (to - from) * s, (to - from) * (ds / d));
            }
            from = to;
            t0 += d + self.pause(k);
        }
        (from, Vector3::zeros())
    }

    /// Grip profile s_g(t) ∈ [0, 1]: raised-cosine in over `ramp` after `start`, out over the
    /// last `ramp` before the end, 0 outside.
    pub fn grip(&self, t: f64) -> f64 {
        let p = Push {
            start: self.start,
            duration: self.duration(),
            ramp: self.ramp,
            ..Push::default()
        };
        p.profile(t)
    }

    /// The wrench [moment; force] the hand applies at time `t` to an end effector gripped at
    /// `grip` (position when the guide started) that is now at `p` with velocity `v` and angular
    /// velocity `w` (base frame).
    pub fn wrench(
        &self,
        t: f64,
        grip: &Vector3<f64>,
        p: &Vector3<f64>,
        v: &Vector3<f64>,
        w: &Vector3<f64>,
    ) -> Vector6<f64> {
        let s = self.grip(t);
        if s == 0.0 {
            return Vector6::zeros();
        }
        let (off, vel) = self.hand(t);
        let mut f = ((grip + off - p) * self.stiffness + (vel - v) * self.damping) * s;
        let n = f.norm();
        if n > self.max_force {
            f *= self.max_force / n;
        }
        let mut m = -w * (self.moment_damping * s);
        let n = m.norm();
        if n > self.max_moment {
            m *= self.max_moment / n;
        }
        Vector6::new(m[0], m[1], m[2], f[0], f[1], f[2])
    }

    pub(crate) fn validate(&self, field: &str) -> Result<(), ConfigError> {
        check_range(&format!("{field}.start"), self.start, 0.0, 1e6)?;
        if self.waypoints.is_empty() || self.waypoints.len() > 1000 {
            return Err(ConfigError {
                field: format!("{field}.waypoints"),
                value: format!("{} waypoints", self.waypoints.len()),
                range: "1 to 1000 waypoints".into(),
            });
        }
        if self.durations.len() != self.waypoints.len() {
            return Err(ConfigError {
                field: format!("{field}.durations"),
                value: format!("{} durations", self.durations.len()),
                range: format!("one per waypoint ({})", self.waypoints.len()),
            });
        }
        for (k, w) in self.waypoints.iter().enumerate() {
            for (c, &x) in w.iter().enumerate() {
                check_range(&format!("{field}.waypoints[{k}][{c}]"), x, -1.5, 1.5)?;
            }
        }
        for (k, &d) in self.durations.iter().enumerate() {
            check_range(&format!("{field}.durations[{k}]"), d, 0.01, 600.0)?;
        }
        if !self.pauses.is_empty() && self.pauses.len() != self.waypoints.len() {
            return Err(ConfigError {
                field: format!("{field}.pauses"),
                value: format!("{} pauses", self.pauses.len()),
                range: format!("empty or one per waypoint ({})", self.waypoints.len()),
            });
        }
        for (k, &d) in self.pauses.iter().enumerate() {
            check_range(&format!("{field}.pauses[{k}]"), d, 0.0, 600.0)?;
        }
        check_range(&format!("{field}.stiffness"), self.stiffness, 0.0, 5000.0)?;
        check_range(&format!("{field}.damping"), self.damping, 0.0, 500.0)?;
        check_range(&format!("{field}.max_force"), self.max_force, 0.0, 200.0)?;
        check_range(
            &format!("{field}.ramp"),
            self.ramp,
            0.0,
            0.5 * self.duration(),
        )?;
        check_range(
            &format!("{field}.moment_damping"),
            self.moment_damping,
            0.0,
            20.0,
        )?;
        check_range(&format!("{field}.max_moment"), self.max_moment, 0.0, 50.0)
    }
}

/// Sum of all pushes' wrenches at time `t`.
pub(crate) fn total_wrench(pushes: &[Push], t: f64) -> Vector6<f64> {
    pushes.iter().fold(Vector6::zeros(), |w, p| w + p.wrench(t))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raised_cosine_profile() {
        let p = Push {
            start: 1.0,
            duration: 2.0,
            ramp: 0.5,
            force: [10.0, 0.0, 0.0],
            moment: [0.0, 0.0, 1.0],
        };
        assert_eq!(p.profile(0.99), 0.0);
        assert!((p.profile(1.25) - 0.5).abs() < 1e-12);
        assert_eq!(p.profile(2.0), 1.0);
        assert!((p.profile(2.75) - 0.5).abs() < 1e-12);
        assert_eq!(p.profile(3.0), 0.0);
        let w = p.wrench(2.0);
        assert_eq!(w[2], 1.0);
        assert_eq!(w[3], 10.0);
    }

    fn guide() -> Guide {
        Guide {
            start: 1.0,
            waypoints: vec![[0.1, 0.0, 0.0], [0.1, -0.2, 0.05]],
            durations: vec![1.0, 2.0],
            pauses: Vec::new(),
            stiffness: 400.0,
            damping: 30.0,
            max_force: 25.0,
            ramp: 0.2,
            moment_damping: 0.5,
            max_moment: 1.0,
        }
    }

    #[test]
    fn min_jerk_path_hits_its_waypoints_at_rest() {
        let g = guide();
        let close = |a: Vector3<f64>, b: [f64; 3]| (a - Vector3::from(b)).norm() < 1e-12;
        let (p, v) = g.hand(0.5);
        assert!(close(p, [0.0; 3]) && v.norm() == 0.0);
        let (p, v) = g.hand(1.0);
        assert!(close(p, [0.0; 3]) && v.norm() < 1e-12);
        let (p, v) = g.hand(2.0);
        assert!(close(p, [0.1, 0.0, 0.0]) && v.norm() < 1e-12, "{p} {v}");
        let (p, v) = g.hand(4.0);
        assert!(close(p, [0.1, -0.2, 0.05]) && v.norm() < 1e-12);
        let (p, _) = g.hand(100.0);
        assert!(close(p, [0.1, -0.2, 0.05]));
        // Midpoint of a segment: s(1/2) = 1/2, peak speed 15/8 of the mean speed.
        let (p, v) = g.hand(1.5);
        assert!(close(p, [0.05, 0.0, 0.0]));
        assert!((v[0] - 1.875 * 0.1 / 1.0).abs() < 1e-12, "{v}");
        // The velocity is the derivative of the position (central difference).
        let h = 1e-6;
        for t in [1.3, 2.7, 3.9] {
            let d = (g.hand(t + h).0 - g.hand(t - h).0) / (2.0 * h);
            assert!((d - g.hand(t).1).norm() < 1e-6, "t {t}");
        }
    }

    #[test]
    fn pauses_hold_the_hand_at_its_waypoints() {
        let g = Guide {
            pauses: vec![0.5, 0.25],
            ..guide()
        };
        // Segments 1 s and 2 s, pauses 0.5 s and 0.25 s: 3.75 s in all.
        assert!((g.duration() - 3.75).abs() < 1e-12);
        let plain = guide();
        let close = |a: Vector3<f64>, b: [f64; 3]| (a - Vector3::from(b)).norm() < 1e-12;
        // The first segment is unchanged.
        for t in [1.2, 1.5, 1.9] {
            assert_eq!(g.hand(t), plain.hand(t));
        }
        // The pause after waypoint 0: at rest on it from t = 2 to 2.5 s.
        for t in [2.0, 2.2, 2.49] {
            let (p, v) = g.hand(t);
            assert!(
                close(p, [0.1, 0.0, 0.0]) && v.norm() < 1e-12,
                "t {t}: {p} {v}"
            );
        }
        // The second segment is the plain one shifted by the pause.
        for t in [2.6, 3.5, 4.4] {
            let (a, b) = (g.hand(t + 0.5), plain.hand(t));
            assert!(
                (a.0 - b.0).norm() < 1e-12 && (a.1 - b.1).norm() < 1e-12,
                "t {t}"
            );
        }
        // The last pause holds the last waypoint with the grip on; the grip ends at 4.75 s.
        let (p, v) = g.hand(4.52);
        assert!(close(p, [0.1, -0.2, 0.05]) && v.norm() < 1e-12);
        assert_eq!(g.grip(4.52), 1.0);
        assert!(g.grip(4.7) > 0.0 && g.grip(4.7) < 1.0);
        assert_eq!(g.grip(4.76), 0.0);
        // A zero pause is no pause.
        let z = Guide {
            pauses: vec![0.0, 0.0],
            ..guide()
        };
        for t in [0.5, 1.5, 2.0, 2.5, 3.9, 5.0] {
            assert_eq!(z.hand(t), plain.hand(t));
        }
    }

    #[test]
    fn guide_force_is_a_capped_spring_damper() {
        let g = guide();
        let grip = Vector3::new(0.3, 0.0, 0.5);
        let zero = Vector3::zeros();
        // Outside the grip window: nothing.
        assert_eq!(g.wrench(0.9, &grip, &grip, &zero, &zero), Vector6::zeros());
        assert_eq!(g.wrench(4.01, &grip, &grip, &zero, &zero), Vector6::zeros());
        // A 1 cm lag behind the hand at rest (t = 2, mid-grip): K·0.01 = 4 N along x.
        let p = grip + Vector3::new(0.09, 0.0, 0.0);
        let w = g.wrench(2.0, &grip, &p, &zero, &zero);
        assert!((w[3] - 4.0).abs() < 1e-9 && w[4].abs() < 1e-12, "{w}");
        // Far from the hand: capped at max_force, pointing at the hand point.
        let w = g.wrench(
            2.0,
            &grip,
            &(grip - Vector3::new(0.0, 1.0, 0.0)),
            &zero,
            &zero,
        );
        let f = Vector3::new(w[3], w[4], w[5]);
        assert!((f.norm() - 25.0).abs() < 1e-9, "{f}");
        assert!(f[1] > 0.0 && f[0] > 0.0);
        // Damping and the moment cap.
        let w = g.wrench(
            2.0,
            &grip,
            &p,
            &Vector3::new(0.1, 0.0, 0.0),
            &Vector3::new(0.0, 0.0, 1.0),
        );
        assert!((w[3] - (4.0 - 3.0)).abs() < 1e-9, "{w}");
        assert!((w[2] + 0.5).abs() < 1e-12);
        let w = g.wrench(2.0, &grip, &p, &zero, &Vector3::new(0.0, 0.0, 10.0));
        assert!((w[2] + 1.0).abs() < 1e-12);
        // Ramp-in: half the force a ramp/2 after the start.
        let w = g.wrench(
            1.1,
            &grip,
            &(grip - Vector3::new(0.01, 0.0, 0.0)),
            &zero,
            &zero,
        );
        let (off, vel) = g.hand(1.1);
        let full = (off[0] + 0.01) * 400.0 + vel[0] * 30.0;
        assert!((w[3] - 0.5 * full).abs() < 1e-9, "{w} {full}");
    }

    #[test]
    fn guide_validation_names_the_field_and_range() {
        let ok = guide();
        ok.validate("guides[0]").expect("valid");
        let e = Guide {
            waypoints: vec![],
            durations: vec![],
            ..guide()
        }
        .validate("guides[0]")
        .unwrap_err();
        assert_eq!(e.field, "guides[0].waypoints");
        let e = Guide {
            durations: vec![1.0],
            ..guide()
        }
        .validate("guides[1]")
        .unwrap_err();
        assert_eq!(e.field, "guides[1].durations");
        assert!(e.to_string().contains("one per waypoint (2)"), "{e}");
        let mut g = guide();
        g.waypoints[1][2] = 2.0;
        let e = g.validate("guides[0]").unwrap_err();
        assert_eq!(e.field, "guides[0].waypoints[1][2]");
        assert!(e.to_string().contains("[-1.5, 1.5]"), "{e}");
        let e = Guide {
            durations: vec![1.0, 0.0],
            ..guide()
        }
        .validate("g")
        .unwrap_err();
        assert_eq!(e.field, "g.durations[1]");
        let e = Guide {
            max_force: -1.0,
            ..guide()
        }
        .validate("g")
        .unwrap_err();
        assert_eq!(e.field, "g.max_force");
        let e = Guide {
            stiffness: f64::NAN,
            ..guide()
        }
        .validate("g")
        .unwrap_err();
        assert_eq!(e.field, "g.stiffness");
        let e = Guide {
            ramp: 2.0,
            ..guide()
        }
        .validate("g")
        .unwrap_err();
        assert_eq!(e.field, "g.ramp");
        assert!(e.to_string().contains("[0, 1.5]"), "{e}");
        let e = Guide {
            pauses: vec![0.3],
            ..guide()
        }
        .validate("g")
        .unwrap_err();
        assert_eq!(e.field, "g.pauses");
        assert!(
            e.to_string().contains("empty or one per waypoint (2)"),
            "{e}"
        );
        let e = Guide {
            pauses: vec![0.3, -0.1],
            ..guide()
        }
        .validate("g")
        .unwrap_err();
        assert_eq!(e.field, "g.pauses[1]");
        assert!(e.to_string().contains("[0, 600]"), "{e}");
        let e = Guide {
            pauses: vec![f64::NAN, 0.0],
            ..guide()
        }
        .validate("g")
        .unwrap_err();
        assert_eq!(e.field, "g.pauses[0]");
        Guide {
            pauses: vec![0.3, 600.0],
            ..guide()
        }
        .validate("g")
        .expect("pauses in range");
    }

    #[test]
    fn ramp_longer_than_half_is_rejected() {
        let p = Push {
            duration: 1.0,
            ramp: 0.6,
            ..Push::default()
        };
        assert_eq!(p.validate("pushes[0]").unwrap_err().field, "pushes[0].ramp");
    }
}
