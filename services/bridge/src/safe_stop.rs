//! Bringing the arm to rest without the robot's help, and rate-limiting velocity commands: the
//! bridge's last line of defence when commands stop arriving (ARCHITECTURE §3.3).
//!
//! Everything here works on the discrete 1 ms sequence of velocity commands v₀, v₁, … that the
//! robot receives, with the robot's own definitions (libfranka, and the simulator's checks):
//! acceleration aₖ = (vₖ − vₖ₋₁)/Δ, jerk (aₖ − aₖ₋₁)/Δ, each against its per-joint limit.

use unstuck_model::{JointVec, Limits, NJ};

/// The tick (s).
const DT: f64 = 1e-3;

/// A safe stop uses this fraction of q̈_max and of the jerk limit: headroom for rounding and for
/// a starting acceleration that is itself at the limit.
pub const SAFE_STOP_SCALE: f64 = 0.95;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// Decelerating as hard as the limits allow.
    Brake,
    /// Taking the acceleration back to zero at the jerk limit; lands exactly at rest.
    Ramp,
    /// At rest.
    Done,
}

/// A jerk-limited per-joint deceleration from the last applied velocity and acceleration to
/// rest, sampled at 1 ms.
///
/// Each joint is independent. Per tick, with (v, a) the last applied velocity and acceleration,
/// the next acceleration a′ may be anything in [a − jΔ, a + jΔ] ∩ [−A, A]. Let G(a′) be the
/// velocity the joint ends at if it applies a′ now and then takes the acceleration back to zero
/// as fast as the jerk limit allows (a′ ∓ jΔ, a′ ∓ 2jΔ, … clipped at 0); G is continuous and
/// increasing in a′ and has a closed form. The stop brakes with the extreme a′ while even that
/// cannot reach zero (G(lo) > 0, or G(hi) < 0 the other way), and otherwise picks the a′ with
/// G(a′) = 0 (bisection) and then follows that ramp, which lands at v = 0 with a = 0. Braking at
/// the extreme keeps the landing reachable next tick (continuing the ramp from it is one of the
/// next tick's choices), so the profile never overshoots and is time-optimal for this
/// bang-bang structure. The velocity is never pushed beyond the start's except, when the start
/// accelerates away from rest, by a²/(2j) while the acceleration is taken back (≤ 0.015 rad/s
/// for a start at full acceleration, 0.7 % of q̇_max).
#[derive(Debug, Clone, Copy)]
pub struct SafeStop {
    v: [f64; NJ],
    a: [f64; NJ],
    phase: [Phase; NJ],
    amax: [f64; NJ],
    da: [f64; NJ],
}

/// Velocity change Δ·Σ of the ramp that takes acceleration `a` back to zero in steps of `da`
/// (the accelerations a ∓ da, a ∓ 2da, … clipped at zero), excluding `a` itself.
fn ramp_sum(a: f64, da: f64) -> f64 {
    let m = a.abs();
    if m <= da {
        return 0.0;
    }
    let n = ((m / da).ceil() - 1.0).max(0.0);
    a.signum() * (n * m - da * n * (n + 1.0) / 2.0) * DT
}

/// Final velocity when `a1` is applied from velocity `v` and then ramped back to zero.
fn landing(v: f64, a1: f64, da: f64) -> f64 {
    v + a1 * DT + ramp_sum(a1, da)
}

/// The admissible next accelerations from `a`.
fn window(a: f64, amax: f64, da: f64) -> (f64, f64) {
    let mut lo = (a - da).max(-amax);
    let mut hi = (a + da).min(amax);
    if lo > hi {
        // |a| beyond the limit: bring it back as fast as the jerk limit allows.
        if a > 0.0 {
            hi = lo;
        } else {
            lo = hi;
        }
    }
    (lo, hi)
}

impl SafeStop {
    /// Starts from the velocity `v` and acceleration `a` the robot last applied (its `dq_d` and
    /// `ddq_d`), within `limits` scaled by [`SAFE_STOP_SCALE`].
    pub fn new(v: &JointVec, a: &JointVec, limits: &Limits) -> Self {
        let mut s = SafeStop {
            v: [0.0; NJ],
            a: [0.0; NJ],
            phase: [Phase::Brake; NJ],
            amax: [0.0; NJ],
            da: [0.0; NJ],
        };
        for i in 0..NJ {
            s.v[i] = v[i];
            s.a[i] = a[i];
            s.amax[i] = SAFE_STOP_SCALE * limits.ddq_max[i];
            s.da[i] = SAFE_STOP_SCALE * limits.jerk_max[i] * DT;
        }
        s
    }

    /// As [`SafeStop::new`], for a robot that fills a cycle the bridge misses by repeating the
    /// last command (the Panda: its acceleration drops to zero for that cycle): the deceleration
    /// stays within jerk_max · 1 ms as well, so that neither the repeated cycle nor the command
    /// after it jumps the acceleration by more than the jerk limit allows. Re-create it from the
    /// robot's `dq_d`, `ddq_d` every cycle (closed loop): the profile then follows what the robot
    /// really applied.
    pub fn gap_tolerant(v: &JointVec, a: &JointVec, limits: &Limits) -> Self {
        let mut s = SafeStop::new(v, a, limits);
        for i in 0..NJ {
            s.amax[i] = s.amax[i].min(s.da[i]);
        }
        s
    }

    /// The next 1 ms velocity command.
    pub fn next_command(&mut self) -> JointVec {
        for i in 0..NJ {
            self.step_joint(i);
        }
        JointVec::from(self.v)
    }

    /// Whether every joint is at rest (v = 0 and a = 0).
    pub fn at_rest(&self) -> bool {
        self.phase.iter().all(|p| *p == Phase::Done)
    }

    fn step_joint(&mut self, i: usize) {
        let (v, a, da) = (self.v[i], self.a[i], self.da[i]);
        let next_a = match self.phase[i] {
            Phase::Done => {
                self.v[i] = 0.0;
                self.a[i] = 0.0;
                return;
            }
            Phase::Ramp => a.signum() * (a.abs() - da).max(0.0),
            Phase::Brake => {
                let (lo, hi) = window(a, self.amax[i], da);
                if landing(v, lo, da) > 0.0 {
                    lo
                } else if landing(v, hi, da) < 0.0 {
                    hi
                } else {
                    // G(lo) <= 0 <= G(hi): land exactly.
                    let (mut l, mut h) = (lo, hi);
                    for _ in 0..80 {
                        let m = 0.5 * (l + h);
                        if landing(v, m, da) > 0.0 {
                            h = m;
                        } else {
                            l = m;
                        }
                    }
                    self.phase[i] = Phase::Ramp;
                    0.5 * (l + h)
                }
            }
        };
        self.a[i] = next_a;
        if self.phase[i] == Phase::Ramp && next_a == 0.0 {
            // The ramp has landed; what is left is rounding (~1e-16 rad/s).
            self.v[i] = 0.0;
            self.phase[i] = Phase::Done;
        } else {
            self.v[i] = v + next_a * DT;
        }
    }
}

/// Limits a velocity command so that it is reachable from the last applied velocity `v` and
/// acceleration `a` within the robot's q̈ and jerk limits: the next acceleration is clamped into
/// [a − jΔ, a + jΔ] ∩ [−A, A]. Returns the command to apply and whether it was changed. A command
/// already within the limits (to 1e-9 relative) comes back unchanged, bit for bit.
pub fn rate_limit(
    v: &JointVec,
    a: &JointVec,
    target: &JointVec,
    limits: &Limits,
) -> (JointVec, bool) {
    per_joint(target, |i| {
        let amax = limits.ddq_max[i];
        let da = limits.jerk_max[i] * DT;
        let (lo, hi) = window(a[i], amax, da);
        let want = (target[i] - v[i]) / DT;
        let eps = 1e-9 * amax;
        (!(want >= lo - eps && want <= hi + eps)).then(|| v[i] + want.clamp(lo, hi) * DT)
    })
}

/// `target` with joint i replaced by `limit(i)` where that is `Some`, and whether any was: the
/// loop of every limiter here.
fn per_joint(target: &JointVec, mut limit: impl FnMut(usize) -> Option<f64>) -> (JointVec, bool) {
    let mut out = *target;
    let mut changed = false;
    for i in 0..NJ {
        if let Some(v) = limit(i) {
            out[i] = v;
            changed = true;
        }
    }
    (out, changed)
}

/// How far from a position limit a joint braked by [`position_guard`] comes to rest at the
/// latest (rad): room for the jerk-limited start of its braking (v·q̈_max/jerk_max ≤ 6 mm on
/// the Panda) and for the last tick's travel.
pub const POSITION_GUARD_MARGIN: f64 = 0.01;

/// Limits a velocity command so that every joint can still stop before its position limit:
/// towards the limit it may move at most √(q̈_max·(d − [`POSITION_GUARD_MARGIN`])), d its
/// distance from the limit (from the measured `q` or the robot's `q_d`, whichever is closer),
/// which braking at half of q̈_max — well within what [`rate_limit`] allows — reaches at rest
/// before the limit; away from the limit it may move as it likes. The supervisor's gate brakes
/// earlier (its `position_margin`, its scaled limits), so its commands pass unchanged: this is
/// for a command from elsewhere (a second publisher on the topic) that would drive a joint
/// into its limit. Returns the command and whether it changed.
pub fn position_guard(
    q: &JointVec,
    q_d: &JointVec,
    target: &JointVec,
    limits: &Limits,
) -> (JointVec, bool) {
    per_joint(target, |i| {
        let reach = |d: f64| (limits.ddq_max[i] * (d - POSITION_GUARD_MARGIN).max(0.0)).sqrt();
        let v = target[i];
        let bound = if v > 0.0 {
            reach(limits.q_max[i] - q[i].max(q_d[i]))
        } else {
            -reach(q[i].min(q_d[i]) - limits.q_min[i])
        };
        (v.abs() > bound.abs()).then_some(bound)
    })
}

/// Share of q̈_max·Δ by which a clamped first velocity command of a motion differs from the
/// measured velocity; the rest is room for the velocity sensor's noise.
pub const MOTION_START_SCALE: f64 = 0.7;

/// Limits the first velocity command of a motion — after the torque interface, when the robot
/// starts its motion generator from the measured velocity `dq` — that is further than
/// q̈_max·Δ from it (the robot's velocity-discontinuity reflex) to within
/// [`MOTION_START_SCALE`]·q̈_max·Δ of it. A command the robot would take (the supervisor's
/// first after admittance) passes unchanged; one computed for another motion (from a second
/// publisher racing it with torque commands) does not. Returns the command and whether it
/// changed.
pub fn start_limit(dq: &JointVec, target: &JointVec, limits: &Limits) -> (JointVec, bool) {
    per_joint(target, |i| {
        let reach = limits.ddq_max[i] * DT;
        let step = MOTION_START_SCALE * reach;
        ((target[i] - dq[i]).abs() > reach).then(|| target[i].clamp(dq[i] - step, dq[i] + step))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use unstuck_model::ArmModel;
    use unstuck_sim::{Command, RobotMode, Sim, SimConfig};

    /// Runs a stop from (v0, a0) and checks every tick against the unscaled limits, returning
    /// the number of ticks to rest.
    fn check_stop(v0: JointVec, a0: JointVec) -> usize {
        let l = Limits::panda();
        let mut s = SafeStop::new(&v0, &a0, &l);
        let (mut v, mut a) = (v0, a0);
        let mut peak = v0.abs();
        for k in 0..2000 {
            let vn = s.next_command();
            for i in 0..NJ {
                let an = (vn[i] - v[i]) / DT;
                let jerk = (an - a[i]) / DT;
                assert!(
                    an.abs() <= l.ddq_max[i] * (1.0 + 1e-9),
                    "tick {k} joint {}: |q̈| = {an} above {}",
                    i + 1,
                    l.ddq_max[i]
                );
                assert!(
                    jerk.abs() <= l.jerk_max[i] * (1.0 + 1e-9),
                    "tick {k} joint {}: |jerk| = {jerk} above {}",
                    i + 1,
                    l.jerk_max[i]
                );
                peak[i] = peak[i].max(vn[i].abs());
                a[i] = an;
            }
            v = vn;
            if s.at_rest() {
                assert_eq!(v, JointVec::zeros());
                // It stays at rest.
                assert_eq!(s.next_command(), JointVec::zeros());
                // Beyond the start only by a²/(2j) (accelerating starts).
                for i in 0..NJ {
                    let extra = a0[i] * a0[i] / (2.0 * SAFE_STOP_SCALE * l.jerk_max[i]) + 1e-9;
                    assert!(peak[i] <= v0[i].abs() + extra, "joint {} overshoots", i + 1);
                }
                return k + 1;
            }
        }
        panic!("not at rest after 2 s");
    }

    #[test]
    fn from_full_speed_within_limits_and_to_rest() {
        let l = Limits::panda();
        let vmax = JointVec::from(l.dq_max);
        let n = check_stop(vmax, JointVec::zeros());
        // Time-optimal within the scaled limits: the slowest joint (2: 2.175 rad/s at
        // 0.95 · 7.5 rad/s²) needs about v/A + A/j ≈ 0.307 s.
        let t = (0..NJ)
            .map(|i| l.dq_max[i] / (SAFE_STOP_SCALE * l.ddq_max[i]) + l.ddq_max[i] / l.jerk_max[i])
            .fold(0.0, f64::max);
        let got = n as f64 * DT;
        assert!(
            got <= t + 0.003 && got >= t - 0.003,
            "{n} ticks, expected about {t} s"
        );
        check_stop(-vmax, JointVec::zeros());
    }

    #[test]
    fn from_any_acceleration_within_limits_and_to_rest() {
        let l = Limits::panda();
        let vmax = JointVec::from(l.dq_max);
        let amax = JointVec::from(l.ddq_max);
        // Accelerating away from rest at full acceleration, braking already, at rest but
        // accelerating, tiny velocities, mixed signs.
        let cases = [
            (vmax * 0.9, amax),
            (vmax * 0.9, -amax),
            (JointVec::zeros(), amax),
            (JointVec::zeros(), -amax * 0.3),
            (JointVec::from_element(1e-6), JointVec::zeros()),
            (
                JointVec::from_fn(|i, _| if i % 2 == 0 { 1.0 } else { -0.5 }),
                JointVec::from_fn(|i, _| if i % 3 == 0 { -4.0 } else { 7.0 }),
            ),
            (JointVec::zeros(), JointVec::zeros()),
        ];
        for (v, a) in cases {
            check_stop(v, a);
        }
    }

    #[test]
    fn closed_form_ramp_matches_a_loop() {
        for &(a, da) in &[
            (15.0, 7.5),
            (14.2, 7.125),
            (-3.3, 1.0),
            (0.4, 1.0),
            (-7.5, 7.5),
        ] {
            let mut x: f64 = a;
            let mut sum = 0.0;
            loop {
                x = x.signum() * (x.abs() - da).max(0.0);
                if x == 0.0 {
                    break;
                }
                sum += x * DT;
            }
            assert!((ramp_sum(a, da) - sum).abs() < 1e-15, "{a} {da}");
        }
    }

    #[test]
    fn the_simulated_robot_accepts_the_stop() {
        // Ramp the simulated arm up to 60 % of q̇_max on every joint with the rate limiter, then
        // stop: the robot's own checks (with its reflex tolerance) never refuse a command, and
        // the arm comes to rest.
        let panda = ArmModel::panda().expect("model");
        let l = *panda.limits();
        let mut sim = Sim::new(panda, SimConfig::default()).expect("sim");
        assert!(sim.config().reflex.tolerance <= 0.01);
        let target = JointVec::from(l.dq_max) * 0.6;
        for _ in 0..120 {
            // From what the robot applied (it starts a motion at zero acceleration).
            let s = *sim.state();
            let (c, _) = rate_limit(&s.dq_d, &s.ddq_d, &target, &l);
            let s = *sim.step(&Command::Velocity(c));
            assert_eq!(s.mode, RobotMode::Move, "{:?}", s.error);
        }
        let s = *sim.state();
        let mut stop = SafeStop::new(&s.dq_d, &s.ddq_d, &l);
        let mut ticks = 0;
        while !stop.at_rest() {
            let c = stop.next_command();
            let s = *sim.step(&Command::Velocity(c));
            assert_eq!(s.mode, RobotMode::Move, "tick {ticks}: {:?}", s.error);
            ticks += 1;
        }
        for _ in 0..800 {
            let s = *sim.step(&Command::Velocity(stop.next_command()));
            assert_eq!(s.mode, RobotMode::Move);
        }
        assert_eq!(sim.state().dq_d, JointVec::zeros());
        let dq = sim.truth().dq;
        assert!(dq.amax() < 1e-3, "still moving: {dq:?}");
        assert!(ticks < 200, "{ticks}");
    }

    #[test]
    fn a_joint_driven_at_its_limit_stops_before_it() {
        let l = Limits::panda();
        // Joint 4 at full speed towards its upper limit, commanded on: through the guard and
        // the rate limiter it brakes and comes to rest before the limit.
        let (mut q, mut v, mut a) = (
            JointVec::from(l.q_min),
            JointVec::zeros(),
            JointVec::zeros(),
        );
        q[3] = l.q_max[3] - 1.0;
        let mut cmd = JointVec::zeros();
        cmd[3] = l.dq_max[3];
        cmd[0] = -l.dq_max[0]; // joint 1 at its lower limit, pushed further: stays
        let mut guarded = 0;
        for _ in 0..3000 {
            let (g, changed) = position_guard(&q, &q, &cmd, &l);
            guarded += usize::from(changed);
            let (vn, _) = rate_limit(&v, &a, &g, &l);
            a = (vn - v) / DT;
            v = vn;
            q += v * DT;
            for i in 0..NJ {
                assert!(
                    q[i] >= l.q_min[i] && q[i] <= l.q_max[i],
                    "joint {} at {}",
                    i + 1,
                    q[i]
                );
                assert!(a[i].abs() <= l.ddq_max[i] * (1.0 + 1e-9));
            }
        }
        assert!(guarded > 0);
        assert!(v[3].abs() < 1e-6, "at rest: {}", v[3]);
        assert!(q[3] > l.q_max[3] - 2.0 * POSITION_GUARD_MARGIN, "{}", q[3]);
        // In the middle of the range: unchanged, bit for bit, at full speed either way.
        let q = (JointVec::from(l.q_min) + JointVec::from(l.q_max)) / 2.0;
        let t = JointVec::from(l.dq_max);
        assert_eq!(position_guard(&q, &q, &t, &l), (t, false));
        assert_eq!(position_guard(&q, &q, &(-t), &l), (-t, false));
    }

    #[test]
    fn a_motion_starts_from_the_measured_velocity() {
        let l = Limits::panda();
        let dq = JointVec::from_element(0.3);
        // Within q̈_max·Δ: the robot takes it, unchanged.
        let near = dq + JointVec::from_element(7e-3);
        assert_eq!(start_limit(&dq, &near, &l), (near, false));
        let (v, changed) = start_limit(&dq, &JointVec::zeros(), &l);
        assert!(changed);
        for i in 0..NJ {
            let ddq = (v[i] - dq[i]) / DT;
            assert!(
                ddq.abs() <= MOTION_START_SCALE * l.ddq_max[i] * (1.0 + 1e-9),
                "{ddq}"
            );
        }
    }

    #[test]
    fn rate_limit_passes_good_commands_and_clamps_jumps() {
        let l = Limits::panda();
        let v = JointVec::from_element(0.5);
        let a = JointVec::from_element(2.0);
        // Within the limits: unchanged, bit for bit.
        let t = v + JointVec::from_element(3.0 * DT);
        assert_eq!(rate_limit(&v, &a, &t, &l), (t, false));
        // A jump: the acceleration moves by at most jerk·Δ and stays within q̈_max.
        let t = JointVec::zeros();
        let (c, changed) = rate_limit(&v, &a, &t, &l);
        assert!(changed);
        for i in 0..NJ {
            let an = (c[i] - v[i]) / DT;
            assert!(an.abs() <= l.ddq_max[i] * (1.0 + 1e-12));
            assert!(((an - a[i]) / DT).abs() <= l.jerk_max[i] * (1.0 + 1e-9));
        }
        // Holding the last command after an acceleration: the acceleration goes to zero within
        // the jerk limit instead of jumping.
        let a = JointVec::from(l.ddq_max);
        let (c, changed) = rate_limit(&v, &a, &v, &l);
        assert!(changed);
        for i in 0..NJ {
            let an = (c[i] - v[i]) / DT;
            assert!(((an - a[i]) / DT).abs() <= l.jerk_max[i] * (1.0 + 1e-9));
        }
    }
}
