//! The safety gate: the last thing a command passes before it leaves for the robot. Whatever it
//! is given (NaN, huge steps, sign flips), what comes out stays inside the arm's limits scaled
//! by (1 − margin), judged the way the robot judges it (relative to what the robot last applied).
//!
//! **Velocity commands.** Per joint, an interval for the command v is built from, in increasing
//! priority (a later one wins when they conflict):
//!
//! 1. *position braking*: v ≤ √(2·a_b·d_up), v ≥ −√(2·a_b·d_low), d the distance to the limit
//!    less `position_margin` (measured q and the robot's q_d, whichever is closer to the limit),
//!    a_b = ½ q̈_max(1 − m) (half, so that the jerk limit leaves room to build the deceleration);
//! 2. *velocity*: v within the robot's velocity bounds at its position, scaled by (1 − m):
//!    ±q̇_max(1 − m) on a Panda, narrower towards the ends of an FR3's joints
//!    ([`Limits::dq_bounds_over`] the measured q and q_d), and, while the robot continues a
//!    motion, the acceleration towards the limit is capped so that the jerk limit can bring it
//!    to 0 before the velocity limit: v₀ + a·dt + a²dt/(2J) ≤ V, J = jerk_max(1 − m)·dt (this
//!    keeps the interval below non-empty at every tick, by induction);
//! 3. *rate*: |v − v₀|/dt ≤ q̈_max(1 − m) and |(v − v₀)/dt − a₀|/dt ≤ jerk_max(1 − m).
//!
//! v₀, a₀ are the robot's: v₀ = `state.dq_d` (the velocity it last applied) and a₀ =
//! (dq_d[k] − dq_d[k−1])/dt while it continues a velocity motion. When a motion starts (the
//! robot was idle, in torque mode, or applying somebody else's command) the robot compares the
//! first command with its *measured* velocity and starts from zero acceleration (no jerk check):
//! then v₀ = `state.dq`, a₀ = 0. In `SafeStop` (the bridge's own commands) both bases apply: the
//! command must be within the acceleration limit of both dq_d and dq.
//!
//! **Torque commands.** The request τ and the sensed external torque τ_ext give the arm the
//! acceleration a = M(q)⁻¹(τ + τ_ext) (the robot compensates gravity). Per joint it is kept
//! within ±q̈_max ([`TORQUE_ACCEL_SHARE`]) and towards the torque-mode speed limits
//! ([`Gate::torque_speed_limits`]: `torque_velocity_limit`, and towards a position limit
//! [`TORQUE_ENVELOPE_SHARE`] of [`Limits::torque_speed_bound`], less `position_margin`) to no
//! more than a = (v_lim − q̇)/T, T = [`VELOCITY_BRAKE_TIME`], which also brakes a joint over its
//! limit; the clamped acceleration maps back to τ = M a − τ_ext. Clamping accelerations rather
//! than torques keeps the coupling between joints from defeating it: a person guiding the arm
//! cannot drive it past a safe speed, whatever the torque sensor reads. Then |τ + g(q)| ≤
//! τ_max(1 − m) (g = `state.gravity`, what the robot adds) and |τ − `state.tau_d`| ≤
//! τ̇_max(1 − m)·dt, by one scale for every joint, so that the torque, and the acceleration it
//! gives, move on straight lines from what the robot applies now.
//!
//! Torque mode has no feed-forward of the arm's motion, and its first commands start within
//! τ̇_max·dt of the velocity controller's last torque: a moving arm is slowed in the velocity
//! interface first ([`Gate::handover_brake`]).
//!
//! A non-finite entry anywhere in a request replaces the whole request by a hold: velocity 0
//! (braked within the rate limits) or torque 0 (gravity compensation only, within the envelope,
//! rate-limited).
//! `gated_joints` bit i is set when joint i+1's output differs from its request.

use unstuck_model::{JointMatrix, JointVec, Limits};
use unstuck_msgs::{CommandKind, RobotModeCode, StateMsg, NJ, NO_TICK, TICK};

/// Commands remembered to tell which one the robot applied (`state.applied_command_tick`).
const HISTORY: usize = 16;

#[derive(Debug, Clone, Copy)]
struct Sent {
    tick: u64,
    kind: CommandKind,
    /// The command's acceleration as the robot sees it (0 at a motion start).
    accel: JointVec,
}

#[derive(Debug, Clone, Copy)]
struct Observed {
    tick: u64,
    dq_d: JointVec,
    /// The robot is in `Move` applying one of our velocity commands.
    continuing: bool,
}

/// The gate's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GateSettings {
    /// Relative margin on every limit.
    pub margin: f64,
    /// Distance kept from the position limits (rad).
    pub position_margin: f64,
    /// Torque mode: joint speed (rad/s) above which the gate cancels any torque that pushes the
    /// joint faster and brakes it back (a simulated or real hand can push harder than is safe).
    pub torque_velocity_limit: [f64; NJ],
}

/// Share of [`Limits::torque_speed_bound`] (the bridge's guard for torque commands) a joint
/// may move at towards a position limit in torque mode (less `position_margin`): braked to it
/// early, the joint is never driven into the guard by the torque-rate-limited brake, and a
/// velocity motion taking over from there brakes within its own position envelope.
pub const TORQUE_ENVELOPE_SHARE: f64 = 0.8;

/// Share of q̈_max torque mode lets the arm accelerate at (the hand's push and the admittance
/// torque together): a guided arm has no business accelerating harder.
pub const TORQUE_ACCEL_SHARE: f64 = 1.0;

/// [`Gate::handover_brake`]: share of the torque-mode speed limits within which a moving robot
/// is handed over to torque commands.
pub const HANDOVER_SHARE: f64 = 0.9;
/// [`Gate::handover_brake`]: speed (rad/s) allowed beyond [`HANDOVER_SHARE`] (measurement noise,
/// and a joint at rest where it may not move towards a limit).
pub const HANDOVER_SLACK: f64 = 0.01;
/// [`Gate::handover_brake`]: share of the torque-mode speed limits the braking aims at.
pub const BRAKE_TARGET_SHARE: f64 = 0.75;

/// Time constant of torque mode's approach to its speed limits (s): a joint may accelerate
/// towards its limit by at most (v_lim − q̇)/T, and one over it is braked at that rate; stable
/// at 1 kHz since T ≫ 1 ms.
pub const VELOCITY_BRAKE_TIME: f64 = 0.02;

/// The safety gate. Feed it every state ([`Gate::observe`]) and pass every command through
/// [`Gate::velocity`] or [`Gate::torque`].
#[derive(Debug, Clone)]
pub struct Gate {
    limits: Limits,
    s: GateSettings,
    sent: [Option<Sent>; HISTORY],
    next: usize,
    prev: Option<Observed>,
    cur: Option<Observed>,
}

/// Clamps into `[lo, hi]` when the interval is not empty; leaves `x` otherwise.
fn clamp_if(x: f64, lo: f64, hi: f64) -> f64 {
    if lo <= hi {
        x.clamp(lo, hi)
    } else {
        x
    }
}

/// The largest acceleration a ≥ 0 with v₀ + a·dt + a²dt/(2J) ≤ v₀ + room (J per tick).
fn approach_accel(room: f64, j: f64) -> f64 {
    if room >= 0.0 {
        j * ((1.0 + 2.0 * room / (j * TICK)).sqrt() - 1.0)
    } else {
        room / TICK
    }
}

impl Gate {
    /// A gate for `limits`.
    pub fn new(limits: Limits, settings: GateSettings) -> Self {
        Gate {
            limits,
            s: settings,
            sent: [None; HISTORY],
            next: 0,
            prev: None,
            cur: None,
        }
    }

    fn sent_at(&self, tick: u64) -> Option<&Sent> {
        if tick == NO_TICK {
            return None;
        }
        self.sent.iter().flatten().find(|s| s.tick == tick)
    }

    fn remember(&mut self, tick: u64, kind: CommandKind, accel: JointVec) {
        self.sent[self.next] = Some(Sent { tick, kind, accel });
        self.next = (self.next + 1) % HISTORY;
    }

    /// Records state `k` (call for every state, in tick order, before gating command `k`).
    pub fn observe(&mut self, state: &StateMsg) {
        let continuing = state.robot_mode == RobotModeCode::Move as u32
            && self
                .sent_at(state.applied_command_tick)
                .is_some_and(|s| s.kind == CommandKind::Velocity);
        self.prev = self.cur;
        self.cur = Some(Observed {
            tick: state.tick,
            dq_d: JointVec::from(state.dq_d),
            continuing,
        });
    }

    /// Velocity base (v₀, a₀, jerk rows apply) for a command answering `state`.
    fn base(&self, state: &StateMsg) -> (JointVec, JointVec, bool) {
        let dq_d = JointVec::from(state.dq_d);
        let cur = self.cur.filter(|c| c.tick == state.tick);
        let safe_stop = state.robot_mode == RobotModeCode::SafeStop as u32;
        let continuing = cur.is_some_and(|c| c.continuing);
        if !(continuing || safe_stop) {
            return (JointVec::from(state.dq), JointVec::zeros(), false);
        }
        let a0 = match self.prev {
            Some(p) if state.tick > 0 && p.tick == state.tick - 1 => {
                if p.continuing || safe_stop {
                    (dq_d - p.dq_d) / TICK
                } else {
                    JointVec::zeros() // the previous command started the motion
                }
            }
            _ => self
                .sent_at(state.applied_command_tick)
                .map_or(JointVec::zeros(), |s| s.accel),
        };
        (dq_d, a0, true)
    }

    /// Gates a velocity request (rad/s) answering `state`; returns the command and the gated
    /// joint bits.
    pub fn velocity(&mut self, state: &StateMsg, request: &[f64; NJ]) -> ([f64; NJ], u32) {
        let hold = request.iter().any(|x| !x.is_finite());
        let (v0, a0, jerk_rows) = self.base(state);
        let safe_stop = state.robot_mode == RobotModeCode::SafeStop as u32;
        let l = &self.limits;
        let k = 1.0 - self.s.margin;
        let mut out = [0.0; NJ];
        let mut accel = JointVec::zeros();
        let mut bits = 0u32;
        for i in 0..NJ {
            let want = if hold { 0.0 } else { request[i] };
            let a_max = l.ddq_max[i] * k;
            let j_tick = l.jerk_max[i] * k * TICK;
            // 1. Position braking (soft).
            let q_hi = state.q[i].max(state.q_d[i]);
            let q_lo = state.q[i].min(state.q_d[i]);
            // The velocity bounds at the robot's position, the tighter of measured q and q_d
            // (±q̇_max on a Panda; narrower towards the ends of an FR3's joints).
            let (b_lo, b_hi) = l.dq_bounds_over(i, q_lo, q_hi);
            let (v_up, v_down) = (b_hi * k, -b_lo * k);
            let d_up = (l.q_max[i] - self.s.position_margin - q_hi).max(0.0);
            let d_low = (q_lo - l.q_min[i] - self.s.position_margin).max(0.0);
            let a_b = 0.5 * a_max;
            let mut v = clamp_if(want, -(2.0 * a_b * d_low).sqrt(), (2.0 * a_b * d_up).sqrt());
            // 2. Velocity, with the jerk-aware approach while continuing.
            let (mut lo, mut hi) = (-v_down, v_up);
            if jerk_rows {
                hi = hi.min(v0[i] + TICK * approach_accel(v_up - v0[i], j_tick));
                lo = lo.max(v0[i] - TICK * approach_accel(v_down + v0[i], j_tick));
            }
            v = clamp_if(v, lo, hi);
            // 3. Rate: acceleration and jerk relative to the robot's last command.
            let (mut a_lo, mut a_hi) = (-a_max, a_max);
            if jerk_rows {
                a_lo = a_lo.max(a0[i] - j_tick);
                a_hi = a_hi.min(a0[i] + j_tick);
                if a_lo > a_hi {
                    // The robot's own acceleration is out of range: get back as fast as allowed.
                    let a = a0[i].clamp(-a_max, a_max);
                    (a_lo, a_hi) = (a, a);
                }
            }
            let (mut r_lo, mut r_hi) = (v0[i] + a_lo * TICK, v0[i] + a_hi * TICK);
            if safe_stop {
                let (m_lo, m_hi) = (state.dq[i] - a_max * TICK, state.dq[i] + a_max * TICK);
                if m_lo.max(r_lo) <= m_hi.min(r_hi) {
                    (r_lo, r_hi) = (m_lo.max(r_lo), m_hi.min(r_hi));
                }
            }
            v = v.clamp(r_lo, r_hi);
            if hold || (v - request[i]).abs() > 1e-12 {
                bits |= 1 << i;
            }
            out[i] = v;
            accel[i] = if jerk_rows { (v - v0[i]) / TICK } else { 0.0 };
        }
        self.remember(state.tick, CommandKind::Velocity, accel);
        (out, bits)
    }

    /// The speeds (rad/s) each joint may move at in torque mode at `state.q`, (towards the lower
    /// limit, towards the upper limit), both ≥ 0: the admittance speed limit, and towards a
    /// position limit [`TORQUE_ENVELOPE_SHARE`] of the bridge's torque guard (less
    /// `position_margin`); 0 where the joint may not move towards that limit at all.
    pub fn torque_speed_limits(&self, state: &StateMsg) -> [(f64, f64); NJ] {
        let l = &self.limits;
        std::array::from_fn(|i| {
            let v = self.s.torque_velocity_limit[i];
            let envelope = |room: f64| {
                TORQUE_ENVELOPE_SHARE * l.torque_speed_bound(i, room - self.s.position_margin)
            };
            (
                v.min(envelope(state.q[i] - l.q_min[i])),
                v.min(envelope(l.q_max[i] - state.q[i])),
            )
        })
    }

    /// Torque mode's joint accelerations (rad/s², (lowest, highest) per joint) at `state`:
    /// within ±[`TORQUE_ACCEL_SHARE`] q̈_max, and towards each joint's
    /// [`Gate::torque_speed_limits`] no more than what closes the gap in
    /// [`VELOCITY_BRAKE_TIME`]: a = (v_lim − q̇)/T, which brakes a joint over its limit back
    /// (beyond the acceleration bound if need be). `None` when the state is not finite.
    fn acceleration_envelope(&self, state: &StateMsg) -> Option<[(f64, f64); NJ]> {
        let speeds = self.torque_speed_limits(state);
        let bounds: [(f64, f64); NJ] = std::array::from_fn(|i| {
            let a_max = TORQUE_ACCEL_SHARE * self.limits.ddq_max[i];
            let (lo, hi) = speeds[i];
            let dq = state.dq[i];
            let upper = ((hi - dq) / VELOCITY_BRAKE_TIME).min(a_max);
            let lower = ((-lo - dq) / VELOCITY_BRAKE_TIME).max(-a_max);
            // Over the limit one way, the brake may exceed a_max: both ends brake then.
            (lower.min(upper), upper.max(lower))
        });
        bounds
            .iter()
            .all(|(lo, hi)| lo.is_finite() && hi.is_finite())
            .then_some(bounds)
    }

    /// The hand-over to torque mode, for a robot in a velocity motion at `state`: `None` when
    /// every joint, measured and commanded, is within [`HANDOVER_SHARE`] of its
    /// [`Gate::torque_speed_limits`] (plus [`HANDOVER_SLACK`]): torque commands may take over.
    /// Otherwise the velocity request that brakes towards there first, in the velocity
    /// interface (whose acceleration and jerk limits the robot's own controller meets): the
    /// robot's velocity scaled down uniformly, so that the end effector keeps its direction,
    /// until the fastest joint is at [`BRAKE_TARGET_SHARE`] of its limit.
    ///
    /// Torque mode has no feed-forward of the arm's motion (the robot adds gravity only) and its
    /// first commands are held within τ̇_max·dt of the velocity controller's last torque; a
    /// fast arm handed over as it is outruns the speed brake (joints past q̇_max).
    pub fn handover_brake(&self, state: &StateMsg) -> Option<[f64; NJ]> {
        let limits = self.torque_speed_limits(state);
        let allowed = |i: usize, v: f64, share: f64| {
            let (lo, hi) = limits[i];
            share * if v >= 0.0 { hi } else { lo }
        };
        let slow = (0..NJ).all(|i| {
            [state.dq[i], state.dq_d[i]]
                .iter()
                .all(|v| v.abs() <= allowed(i, *v, HANDOVER_SHARE) + HANDOVER_SLACK)
        });
        if slow {
            return None;
        }
        let scale = (0..NJ).fold(1.0f64, |s, i| {
            let v = state.dq_d[i];
            if v.abs() > 1e-9 {
                s.min(allowed(i, v, BRAKE_TARGET_SHARE) / v.abs())
            } else {
                s
            }
        });
        Some(std::array::from_fn(|i| state.dq_d[i] * scale))
    }

    /// Gates a torque request (Nm, without gravity) answering `state`; returns the command and
    /// the gated joint bits.
    /// `mass` is the mass matrix M(q) at `state.q` (kg·m²), for the speed brake.
    pub fn torque(
        &mut self,
        state: &StateMsg,
        request: &[f64; NJ],
        mass: &JointMatrix,
    ) -> ([f64; NJ], u32) {
        let hold = request.iter().any(|x| !x.is_finite());
        let l = &self.limits;
        let k = 1.0 - self.s.margin;
        let want = JointVec::from_fn(|i, _| if hold { 0.0 } else { request[i] });
        // The acceleration envelope, in joint space so that the coupling between joints does
        // not defeat it: the acceleration the request and the sensed external torque give,
        // a = M⁻¹(τ + τ_ext), clamped per joint and mapped back, τ = M a − τ_ext.
        let tau_ext = JointVec::from(state.tau_ext_hat);
        let envelope = self
            .acceleration_envelope(state)
            .zip(mass.try_inverse())
            .map(|(bounds, m_inv)| {
                let a = m_inv * (want + tau_ext);
                let clamped = JointVec::from_fn(|i, _| {
                    let (lo, hi) = bounds[i];
                    // The bound that brakes wins where the joint is over its speed limit.
                    a[i].max(lo).min(hi)
                });
                (clamped != a).then(|| mass * clamped - tau_ext)
            });
        let shaped = match envelope {
            Some(Some(tau)) => tau,
            Some(None) => want,
            // No usable inertia (never for a Panda): gravity compensation only.
            None => JointVec::zeros(),
        };
        let mut target = [0.0; NJ];
        for i in 0..NJ {
            let t_max = l.tau_max[i] * k;
            let g = state.gravity[i];
            target[i] = clamp_if(shaped[i], -t_max - g, t_max - g);
        }
        // The torque rate: one scale for every joint's step, so that the torque moves on the
        // straight line from the robot's τ_d to the target, and the acceleration it gives on
        // the straight line between the two (per-joint clipping would drive coupled joints).
        let scale = (0..NJ).fold(1.0f64, |s, i| {
            let change = (target[i] - state.tau_d[i]).abs();
            let step = l.dtau_max[i] * k * TICK;
            if change > step {
                s.min(step / change)
            } else {
                s
            }
        });
        let mut out = [0.0; NJ];
        let mut bits = 0u32;
        for i in 0..NJ {
            let tau = if scale == 1.0 {
                target[i]
            } else {
                state.tau_d[i] + scale * (target[i] - state.tau_d[i])
            };
            if hold || (tau - request[i]).abs() > 1e-12 {
                bits |= 1 << i;
            }
            out[i] = tau;
        }
        self.remember(state.tick, CommandKind::Torque, JointVec::zeros());
        (out, bits)
    }
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)] // the stand-in robot indexes several arrays per joint
mod tests {
    use super::*;
    use rand_core::{Rng, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;
    use unstuck_testkit::build;

    const Q0: [f64; NJ] = [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0];

    fn gate() -> Gate {
        gate_for(Limits::panda())
    }

    fn gate_for(limits: Limits) -> Gate {
        Gate::new(
            limits,
            GateSettings {
                margin: 0.01,
                position_margin: 0.02,
                torque_velocity_limit: [1.0; NJ],
            },
        )
    }

    #[test]
    fn torque_mode_brakes_a_fast_joint_and_caps_the_acceleration() {
        let mut g = gate();
        let mut s = StateMsg::zeroed(1);
        s.q = Q0;
        s.dq[4] = 1.5; // over the 1 rad/s limit
        s.dq[5] = -1.2; // over it the other way
        s.tau_ext_hat[0] = 1.0;
        let m = [0.5, 1.5, 1.0, 1.0, 0.05, 0.05, 0.007];
        let mass = JointMatrix::from_diagonal(&JointVec::from(m));
        let mut request = [3.0; NJ];
        request[1] = 30.0;
        // The accelerations a = M⁻¹(τ + τ_ext) the gate is to allow, in closed form (M is
        // diagonal; a_max = q̈_max): joint 1 (3 + 1)/0.5 = 8, under its 15, as asked; joint 2
        // 30/1.5 = 20 capped at 7.5; joint 5, braked from 1.5 rad/s, may brake at anything
        // from q̈_max (15) to the full (1 − 1.5)/T = 25: the request's +60 gets −15; joint 6,
        // from −1.2 rad/s, must gain at least (−1 + 1.2)/T = 10 and at most q̈_max = 20: the
        // request's 60 gets 20; joint 7 3/0.007 = 428 capped at 20.
        let a = [8.0, 7.5, 3.0, 3.0, -15.0, 20.0, 20.0];
        let expect: [f64; NJ] = std::array::from_fn(|i| m[i] * a[i] - s.tau_ext_hat[i]);
        // The robot already applies it, so the rate limit stays out of it.
        s.tau_d = expect;
        g.observe(&s);
        let (cmd, bits) = g.torque(&s, &request, &mass);
        for i in 0..NJ {
            assert!(
                (cmd[i] - expect[i]).abs() < 1e-12,
                "joint {}: {} vs {}",
                i + 1,
                cmd[i],
                expect[i]
            );
        }
        // Joints 2, 5, 6, 7 clamped; 1, 3, 4 get their request.
        assert_eq!(bits, 0b111_0010);
        // Within the envelope: the request passes as it is (eq. 21).
        let mut s = StateMsg::zeroed(2);
        s.q = Q0;
        s.tau_d = [1.0; NJ];
        g.observe(&s);
        let (cmd, bits) = g.torque(&s, &[1.0; NJ], &JointMatrix::identity());
        assert_eq!((cmd, bits), ([1.0; NJ], 0));
    }

    #[test]
    fn the_torque_rate_moves_every_joint_on_one_straight_line() {
        let mut g = gate();
        let mut s = StateMsg::zeroed(1);
        s.q = Q0;
        s.tau_d = [0.0, 10.0, 0.0, -5.0, 0.0, 0.0, 0.0];
        g.observe(&s);
        let request = [0.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0];
        let (cmd, _) = g.torque(&s, &request, &JointMatrix::identity());
        // Joint 2 has the farthest to go (10 Nm): it moves the full 0.99 Nm step, every
        // other joint the same share of its way.
        let share = 0.99 / 10.0;
        for i in 0..NJ {
            let expect = s.tau_d[i] + share * (request[i] - s.tau_d[i]);
            assert!((cmd[i] - expect).abs() < 1e-12, "joint {}", i + 1);
        }
    }

    /// A stand-in robot that applies commands the way the Panda (and the simulator) does and
    /// checks each one independently: the derivatives are recomputed from the command
    /// sequence itself and compared with the exact (unscaled) limits.
    struct Robot {
        limits: Limits,
        tick: u64,
        q: [f64; NJ],
        dq_d: [f64; NJ],
        ddq_d: [f64; NJ],
        tau_d: [f64; NJ],
        gravity: [f64; NJ],
        interface: Option<CommandKind>,
        applied: u64,
        noise: f64,
        rng: Xoshiro256PlusPlus,
        worst: [f64; 5],
    }

    impl Robot {
        fn new(seed: u64) -> Self {
            Self::with_limits(seed, Limits::panda())
        }

        fn with_limits(seed: u64, limits: Limits) -> Self {
            Robot {
                limits,
                tick: 0,
                q: Q0,
                dq_d: [0.0; NJ],
                ddq_d: [0.0; NJ],
                tau_d: [0.0; NJ],
                gravity: [0.0, -20.0, 0.5, 15.0, 0.3, 1.5, 0.0],
                interface: None,
                applied: NO_TICK,
                noise: 5e-4,
                rng: Xoshiro256PlusPlus::seed_from_u64(seed),
                worst: [0.0; 5],
            }
        }

        fn uniform(&mut self) -> f64 {
            (self.rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
        }

        fn state(&mut self) -> StateMsg {
            let dq: [f64; NJ] = std::array::from_fn(|i| {
                let n = (self.uniform() - 0.5) * 2.0 * self.noise;
                self.dq_d[i] + n
            });
            let mode = if self.interface.is_some() {
                RobotModeCode::Move
            } else {
                RobotModeCode::Idle
            };
            build::state(self.tick)
                .q(self.q)
                .q_d(self.q)
                .dq(dq)
                .dq_d(self.dq_d)
                .tau_d(self.tau_d)
                .gravity(self.gravity)
                .mode(mode)
                .applied_command_tick(self.applied)
                .build()
        }

        /// Applies `cmd`; panics naming the limit if the robot would refuse it.
        fn apply(&mut self, kind: CommandKind, cmd: &[f64; NJ], measured_dq: &[f64; NJ]) {
            let l = self.limits;
            let eps = 1e-9;
            for i in 0..NJ {
                assert!(
                    cmd[i].is_finite(),
                    "tick {} joint {i}: non-finite",
                    self.tick
                );
            }
            match kind {
                CommandKind::Velocity => {
                    let continuing = self.interface == Some(CommandKind::Velocity);
                    for i in 0..NJ {
                        let v = cmd[i];
                        let base = if continuing {
                            self.dq_d[i]
                        } else {
                            measured_dq[i]
                        };
                        let a = (v - base) / TICK;
                        // The velocity bounds at the robot's position (±q̇_max on a Panda).
                        let (lo, hi) = l.dq_bounds_joint(i, self.q[i]);
                        self.worst[0] =
                            self.worst[0].max(v / hi.max(1e-12)).max(v / lo.min(-1e-12));
                        self.worst[1] = self.worst[1].max(a.abs() / l.ddq_max[i]);
                        assert!(
                            v >= lo - eps && v <= hi + eps,
                            "tick {} joint {i} dq {v} outside [{lo}, {hi}] at q {}",
                            self.tick,
                            self.q[i]
                        );
                        assert!(
                            a.abs() <= l.ddq_max[i] * (1.0 + eps),
                            "tick {} joint {i} ddq {a}",
                            self.tick
                        );
                        let a = if continuing {
                            let j = (a - self.ddq_d[i]) / TICK;
                            self.worst[2] = self.worst[2].max(j.abs() / l.jerk_max[i]);
                            assert!(
                                j.abs() <= l.jerk_max[i] * (1.0 + eps),
                                "tick {} joint {i} jerk {j}",
                                self.tick
                            );
                            a
                        } else {
                            0.0
                        };
                        self.dq_d[i] = v;
                        self.ddq_d[i] = a;
                        self.q[i] += v * TICK;
                        assert!(
                            self.q[i] >= l.q_min[i] && self.q[i] <= l.q_max[i],
                            "tick {} joint {i} q {}",
                            self.tick,
                            self.q[i]
                        );
                    }
                    self.tau_d = [0.0; NJ];
                }
                CommandKind::Torque => {
                    let continuing = self.interface == Some(CommandKind::Torque);
                    for i in 0..NJ {
                        let t = cmd[i] + self.gravity[i];
                        self.worst[3] = self.worst[3].max(t.abs() / l.tau_max[i]);
                        assert!(
                            t.abs() <= l.tau_max[i] + eps,
                            "tick {} joint {i} tau {t}",
                            self.tick
                        );
                        if continuing {
                            let r = (cmd[i] - self.tau_d[i]) / TICK;
                            self.worst[4] = self.worst[4].max(r.abs() / l.dtau_max[i]);
                            assert!(
                                r.abs() <= l.dtau_max[i] * (1.0 + eps),
                                "tick {} joint {i} dtau {r}",
                                self.tick
                            );
                        }
                    }
                    self.tau_d = *cmd;
                    // In torque mode the arm drifts a little with the measured velocity.
                    self.dq_d = *measured_dq;
                    self.ddq_d = [0.0; NJ];
                }
            }
            self.interface = Some(kind);
            self.applied = self.tick;
            self.tick += 1;
        }
    }

    fn adversarial(rng: &mut Robot, k: u64, prev: &[f64; NJ]) -> [f64; NJ] {
        let mut r = [0.0; NJ];
        let pick = rng.rng.next_u64() % 8;
        for (i, x) in r.iter_mut().enumerate() {
            let u = rng.uniform() * 2.0 - 1.0;
            *x = match pick {
                0 => u * 1e6, // huge
                1 => {
                    if k.is_multiple_of(2) {
                        50.0
                    } else {
                        -50.0
                    }
                } // sign flips
                2 => -prev[i], // flip
                3 if i == 3 && k.is_multiple_of(7) => f64::NAN, // NaN
                4 => f64::INFINITY,
                5 => 3.0 * u,            // beyond the velocity limit
                _ => prev[i] + 0.05 * u, // a random walk
            };
        }
        r
    }

    #[test]
    fn velocity_commands_never_break_a_limit() {
        for seed in 1..=4 {
            let mut robot = Robot::new(seed);
            let mut g = gate();
            let mut req = [0.0; NJ];
            for k in 0..4000 {
                let s = robot.state();
                g.observe(&s);
                req = adversarial(&mut robot, k, &req);
                // Occasionally push hard towards a position limit for a long time.
                if (1000..2500).contains(&k) {
                    req = [2.0, 2.0, -2.0, 2.0, 2.5, 2.5, 2.5];
                }
                let (cmd, _) = g.velocity(&s, &req);
                robot.apply(CommandKind::Velocity, &cmd, &s.dq);
            }
            eprintln!(
                "seed {seed}: worst fraction of dq, ddq, jerk limits {:?}",
                &robot.worst[..3]
            );
        }
    }

    /// On an FR3, pushed hard towards the ends of its joints, where its velocity bounds narrow
    /// with the position: every command inside the bounds at the robot's position.
    #[test]
    fn fr3_velocity_commands_keep_its_position_dependent_bounds() {
        let fr3 = Limits::for_arm(unstuck_model::Arm::Fr3);
        for seed in 1..=3 {
            let mut robot = Robot::with_limits(seed, fr3);
            let mut g = gate_for(fr3);
            let mut req = [0.0; NJ];
            let mut closest = [f64::INFINITY; NJ];
            for k in 0..5000 {
                let s = robot.state();
                g.observe(&s);
                req = adversarial(&mut robot, k, &req);
                if (500..2500).contains(&k) {
                    req = [3.0, 3.0, 3.0, 3.0, 6.0, 5.0, 6.0];
                } else if (2500..4500).contains(&k) {
                    req = [-3.0, -3.0, -3.0, -3.0, -6.0, -5.0, -6.0];
                }
                let (cmd, _) = g.velocity(&s, &req);
                robot.apply(CommandKind::Velocity, &cmd, &s.dq);
                for (i, c) in closest.iter_mut().enumerate() {
                    let d = (robot.q[i] - fr3.q_min[i]).min(fr3.q_max[i] - robot.q[i]);
                    *c = c.min(d);
                }
            }
            // The pushes reached the ends, where the bounds are far below q̇_max.
            for (i, c) in closest.iter().enumerate() {
                assert!(
                    *c < 0.1,
                    "seed {seed}: joint {} stayed {c} rad from its ends",
                    i + 1
                );
            }
        }
    }

    #[test]
    fn mixed_modes_never_break_a_limit() {
        let mut robot = Robot::new(9);
        let mut g = gate();
        let mut req = [0.0; NJ];
        for k in 0..6000u64 {
            let s = robot.state();
            g.observe(&s);
            req = adversarial(&mut robot, k, &req);
            // Switch interface every 250–ish ticks, and sometimes every tick.
            let torque = (k / 250) % 2 == 1 || (k > 5000 && k % 2 == 0);
            if torque {
                let tau = req.map(|x| 100.0 * x);
                let (cmd, _) = g.torque(&s, &tau, &JointMatrix::identity());
                robot.apply(CommandKind::Torque, &cmd, &s.dq);
                // The gravity the robot adds changes a little as the arm moves.
                robot.gravity[1] = -20.0 + 5.0 * (k as f64 * 0.01).sin();
            } else {
                let (cmd, _) = g.velocity(&s, &req);
                robot.apply(CommandKind::Velocity, &cmd, &s.dq);
            }
        }
        eprintln!("mixed: worst fraction of limits {:?}", robot.worst);
    }

    #[test]
    fn a_feasible_smooth_reference_passes_unchanged() {
        let mut robot = Robot::new(3);
        robot.noise = 0.0;
        let mut g = gate();
        for k in 0..3000u64 {
            let s = robot.state();
            g.observe(&s);
            // Two whole periods: the arm ends where it started, away from its limits.
            let t = k as f64 * TICK;
            let req: [f64; NJ] = std::array::from_fn(|i| {
                0.4 * (std::f64::consts::TAU * t / 1.5).sin() * if i % 2 == 0 { 1.0 } else { -0.5 }
            });
            let (cmd, bits) = g.velocity(&s, &req);
            assert_eq!(bits, 0, "tick {k}");
            assert_eq!(cmd, req, "tick {k}");
            robot.apply(CommandKind::Velocity, &cmd, &s.dq);
        }
        // The same for torques within the rate limit.
        for k in 0..500u64 {
            let s = robot.state();
            g.observe(&s);
            let req: [f64; NJ] =
                std::array::from_fn(|i| 2.0 * ((k as f64) * 0.01 + i as f64).sin());
            let (cmd, bits) = g.torque(&s, &req, &JointMatrix::identity());
            if k > 10 {
                assert_eq!((cmd, bits), (req, 0), "tick {k}");
            }
            robot.apply(CommandKind::Torque, &cmd, &s.dq);
        }
    }

    #[test]
    fn nan_holds_and_sets_every_bit() {
        let mut robot = Robot::new(5);
        let mut g = gate();
        let mut req = [0.5; NJ];
        for _ in 0..300 {
            let s = robot.state();
            g.observe(&s);
            let (cmd, _) = g.velocity(&s, &req);
            robot.apply(CommandKind::Velocity, &cmd, &s.dq);
        }
        req[2] = f64::NAN;
        let mut last = [1.0; NJ];
        for _ in 0..400 {
            let s = robot.state();
            g.observe(&s);
            let (cmd, bits) = g.velocity(&s, &req);
            assert_eq!(bits, 0x7f);
            robot.apply(CommandKind::Velocity, &cmd, &s.dq);
            last = cmd;
        }
        assert_eq!(last, [0.0; NJ], "braked to a stop");
    }

    #[test]
    fn a_motion_starts_from_the_measured_velocity() {
        let mut g = gate();
        let at = build::state(10).q(Q0).q_d(Q0).mode(RobotModeCode::Move);
        // Moving in torque mode.
        let s = at.dq([0.3; NJ]).dq_d([0.3; NJ]).build();
        g.observe(&s);
        g.torque(&s, &[0.0; NJ], &JointMatrix::identity());
        let s = at
            .tick(11)
            .applied_command_tick(10)
            .dq([0.31; NJ])
            .dq_d([0.31; NJ])
            .build();
        g.observe(&s);
        let (cmd, _) = g.velocity(&s, &[0.0; NJ]);
        for (i, v) in cmd.iter().enumerate() {
            let a = (0.31 - v) / TICK;
            assert!(
                (a - 0.99 * Limits::panda().ddq_max[i]).abs() < 1e-9,
                "joint {i}: {a}"
            );
        }
    }

    #[test]
    fn torque_braking_near_a_limit() {
        let mut g = gate();
        let l = Limits::panda();
        let mut s = StateMsg::zeroed(1);
        s.q = Q0;
        s.q[0] = l.q_max[0] - 0.05; // inside the brake zone
        s.dq[0] = 0.5;
        s.tau_d = [0.0; NJ];
        g.observe(&s);
        let (cmd, bits) = g.torque(&s, &[0.0; NJ], &JointMatrix::identity());
        assert!(cmd[0] < 0.0 && bits & 1 == 1);
        assert!(cmd[1..].iter().all(|&t| t == 0.0));
    }

    #[test]
    fn an_admittance_push_towards_a_limit_stays_inside_the_bridges_torque_bound() {
        // A person pushes joint 2 towards its upper limit at the admittance speed limit: the
        // arm (the model's mass matrix, gravity compensated, Coriolis left out) integrated at
        // 1 kHz under the gate's commands and the push. Judged by the bound the bridge's
        // guard refuses torques past, and by where the joint comes to rest.
        let panda = unstuck_model::ArmModel::panda().expect("model");
        let l = *panda.limits();
        let mut g = Gate::new(
            l,
            GateSettings {
                margin: 0.01,
                position_margin: 0.02,
                torque_velocity_limit: [1.0875; NJ],
            },
        );
        let push = 10.0; // Nm on joint 2, the whole time
        let damping = 1.0;
        let mut q = JointVec::from(Q0);
        q[1] = l.q_max[1] - 0.8;
        let mut dq = JointVec::zeros();
        dq[1] = 1.0;
        let mut tau_d = JointVec::zeros();
        tau_d[1] = push - damping * dq[1];
        let mut worst = f64::NEG_INFINITY;
        for k in 0..3000u64 {
            let s = build::state(k)
                .q(q.into())
                .dq(dq.into())
                .tau_d(tau_d.into())
                .with(|s| s.tau_ext_hat[1] = push)
                .build();
            g.observe(&s);
            let request: [f64; NJ] = std::array::from_fn(|i| s.tau_ext_hat[i] - damping * s.dq[i]);
            let m = panda.mass_matrix(&q);
            let (cmd, _) = g.torque(&s, &request, &m);
            tau_d = JointVec::from(cmd);
            let mut total = tau_d;
            total[1] += push;
            let ddq = m.try_inverse().expect("invertible") * total;
            dq += ddq * TICK;
            q += dq * TICK;
            // Up to where the bound is 0 (TORQUE_STOP_ROOM).
            let room = l.q_max[1] - q[1];
            if room > 0.02 + 0.1 {
                worst = worst.max(dq[1] - l.torque_speed_bound(1, room));
            }
        }
        // The brake builds up at the torque rate limit against the push: the joint may lag
        // its envelope (0.8 of the bound) by a little, never reach the bound by much.
        assert!(
            worst <= 0.02,
            "joint 2 {worst} rad/s past the bridge's bound"
        );
        // The envelope ends at position_margin + TORQUE_STOP_ROOM: the gate holds the joint
        // there against the push.
        let rest = l.q_max[1] - q[1];
        let want = 0.02 + unstuck_model::TORQUE_STOP_ROOM;
        assert!(
            (rest - want).abs() < 0.005,
            "joint 2 came to rest {rest} rad from its limit (want {want})"
        );
        assert!(dq[1].abs() < 0.05, "joint 2 still moves at {}", dq[1]);
    }
}
