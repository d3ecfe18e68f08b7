//! The safety gate: the last thing a command passes before it leaves for the robot. Whatever it
//! is given (NaN, huge steps, sign flips), what comes out stays inside the Panda's limits scaled
//! by (1 − margin), judged the way the robot judges it (relative to what the robot last applied).
//!
//! **Velocity commands.** Per joint, an interval for the command v is built from, in increasing
//! priority (a later one wins when they conflict):
//!
//! 1. *position braking*: v ≤ √(2·a_b·d_up), v ≥ −√(2·a_b·d_low), d the distance to the limit
//!    less `position_margin` (measured q and the robot's q_d, whichever is closer to the limit),
//!    a_b = ½ q̈_max(1 − m) (half, so that the jerk limit leaves room to build the deceleration);
//! 2. *velocity*: |v| ≤ q̇_max(1 − m), and, while the robot continues a motion, the acceleration
//!    towards the limit is capped so that the jerk limit can bring it to 0 before the velocity
//!    limit: v₀ + a·dt + a²dt/(2J) ≤ V, J = jerk_max(1 − m)·dt (this keeps the interval below
//!    non-empty at every tick, by induction);
//! 3. *rate*: |v − v₀|/dt ≤ q̈_max(1 − m) and |(v − v₀)/dt − a₀|/dt ≤ jerk_max(1 − m).
//!
//! v₀, a₀ are the robot's: v₀ = `state.dq_d` (the velocity it last applied) and a₀ =
//! (dq_d[k] − dq_d[k−1])/dt while it continues a velocity motion. When a motion starts (the
//! robot was idle, in torque mode, or applying somebody else's command) the robot compares the
//! first command with its *measured* velocity and starts from zero acceleration (no jerk check):
//! then v₀ = `state.dq`, a₀ = 0. In `SafeStop` (the bridge's own commands) both bases apply: the
//! command must be within the acceleration limit of both dq_d and dq.
//!
//! **Torque commands.** |τ + g(q)| ≤ τ_max(1 − m) (g = `state.gravity`, what the robot adds) and
//! |τ − `state.tau_d`| ≤ τ̇_max(1 − m)·dt (rate wins), after adding a braking torque in the
//! `brake_zone` before each position limit (spring 0.5 τ_max/brake_zone on the penetration,
//! damper 0.1 τ_max per rad/s on the velocity towards the limit).
//!
//! In torque mode a joint faster than `torque_velocity_limit` — or, towards a position limit,
//! than [`TORQUE_ENVELOPE_SHARE`] of [`Limits::torque_speed_bound`] — gets no torque that pushes
//! it further and the joint-space braking torque −M(q) e / T (e the velocity above the limit, T =
//! [`VELOCITY_BRAKE_TIME`]; the full mass matrix, so that joint coupling cannot defeat it): the person
//! guiding the arm cannot drive it past a safe speed, whatever the torque sensor reads.
//!
//! A non-finite entry anywhere in a request replaces the whole request by a hold: velocity 0
//! (braked within the rate limits) or torque 0 (gravity compensation only, rate-limited).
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
    /// Torque braking zone before the position margin (rad).
    pub brake_zone: f64,
    /// Torque mode: joint speed (rad/s) above which the gate cancels any torque that pushes the
    /// joint faster and brakes it back (a simulated or real hand can push harder than is safe).
    pub torque_velocity_limit: [f64; NJ],
}

/// Share of [`Limits::torque_speed_bound`] (the bridge's guard for torque commands) a joint
/// may move at towards a position limit in torque mode (less `position_margin`): braked to it
/// early, the joint is never driven into the guard by the torque-rate-limited brake, and a
/// velocity motion taking over from there brakes within its own position envelope.
pub const TORQUE_ENVELOPE_SHARE: f64 = 0.8;

/// Time constant of the torque-mode speed brake (s): τ_b = −M e / T (e the velocity above the
/// limit), stable at 1 kHz since T ≫ 1 ms.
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
            let v_max = l.dq_max[i] * k;
            // 1. Position braking (soft).
            let q_hi = state.q[i].max(state.q_d[i]);
            let q_lo = state.q[i].min(state.q_d[i]);
            let d_up = (l.q_max[i] - self.s.position_margin - q_hi).max(0.0);
            let d_low = (q_lo - l.q_min[i] - self.s.position_margin).max(0.0);
            let a_b = 0.5 * a_max;
            let mut v = clamp_if(want, -(2.0 * a_b * d_low).sqrt(), (2.0 * a_b * d_up).sqrt());
            // 2. Velocity, with the jerk-aware approach while continuing.
            let (mut lo, mut hi) = (-v_max, v_max);
            if jerk_rows {
                hi = hi.min(v0[i] + TICK * approach_accel(v_max - v0[i], j_tick));
                lo = lo.max(v0[i] - TICK * approach_accel(v_max + v0[i], j_tick));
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
        // Speed brake, in joint space so that the coupling between joints does not defeat it:
        // τ_b = −M e / T with e the velocity in excess of the limit: the admittance speed
        // limit, and towards a position limit the envelope inside the bridge's torque guard.
        let speed_limits: [(f64, f64); NJ] = std::array::from_fn(|i| {
            let v = self.s.torque_velocity_limit[i];
            let envelope = |room: f64| {
                TORQUE_ENVELOPE_SHARE * l.torque_speed_bound(i, room - self.s.position_margin)
            };
            (
                v.min(envelope(state.q[i] - l.q_min[i])),
                v.min(envelope(l.q_max[i] - state.q[i])),
            )
        });
        let excess = JointVec::from_fn(|i, _| {
            let (lo, hi) = speed_limits[i];
            state.dq[i] - state.dq[i].clamp(-lo, hi)
        });
        let brake = if excess.iter().all(|e| *e == 0.0) {
            JointVec::zeros()
        } else {
            -(mass * excess) / VELOCITY_BRAKE_TIME
        };
        let mut out = [0.0; NJ];
        let mut bits = 0u32;
        for i in 0..NJ {
            let mut tau = if hold { 0.0 } else { request[i] };
            // A joint over the limit gets no torque that pushes it further, and none towards a
            // position limit it may no longer move towards at all.
            let (lo, hi) = speed_limits[i];
            if (excess[i] != 0.0 && tau * state.dq[i] > 0.0)
                || (hi == 0.0 && tau > 0.0)
                || (lo == 0.0 && tau < 0.0)
            {
                tau = 0.0;
            }
            if brake[i].is_finite() {
                tau += brake[i];
            }
            // Braking torque in the zone before each position limit.
            let spring = 0.5 * l.tau_max[i] / self.s.brake_zone;
            let damper = 0.1 * l.tau_max[i];
            let (q, dq) = (state.q[i], state.dq[i]);
            let up = q - (l.q_max[i] - self.s.position_margin - self.s.brake_zone);
            if up > 0.0 {
                tau -= spring * up + damper * dq.max(0.0);
            }
            let low = (l.q_min[i] + self.s.position_margin + self.s.brake_zone) - q;
            if low > 0.0 {
                tau += spring * low - damper * dq.min(0.0);
            }
            let t_max = l.tau_max[i] * k;
            let g = state.gravity[i];
            tau = clamp_if(tau, -t_max - g, t_max - g);
            let step = l.dtau_max[i] * k * TICK;
            tau = tau.clamp(state.tau_d[i] - step, state.tau_d[i] + step);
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

    const Q0: [f64; NJ] = [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0];

    fn gate() -> Gate {
        Gate::new(
            Limits::panda(),
            GateSettings {
                margin: 0.01,
                position_margin: 0.02,
                brake_zone: 0.1,
                torque_velocity_limit: [1.0; NJ],
            },
        )
    }

    #[test]
    fn torque_mode_never_pushes_a_fast_joint_faster() {
        let mut g = gate();
        let mut s = StateMsg::zeroed(1);
        s.q = Q0;
        s.dq[4] = 1.5; // over the 1 rad/s limit
        s.dq[5] = -1.2;
        // The robot already applies what the gate will ask for, so the rate limit stays out of it.
        s.tau_d = [3.0, 3.0, 3.0, 3.0, -1.25, 3.5, 3.0];
        g.observe(&s);
        let mass =
            JointMatrix::from_diagonal(&JointVec::from([0.5, 1.5, 1.0, 1.0, 0.05, 0.05, 0.007]));
        let (cmd, bits) = g.torque(&s, &[3.0; NJ], &mass);
        // Joint 5: the pushing torque is dropped, the brake is M (|q̇| − 1)/T = 0.05·0.5/0.02.
        assert!(
            (cmd[4] + 0.05 * 0.5 / VELOCITY_BRAKE_TIME).abs() < 1e-12,
            "{}",
            cmd[4]
        );
        // Joint 6 moves the other way: the request (+3) brakes it already, and more is added.
        assert!(
            (cmd[5] - (3.0 + 0.05 * 0.2 / VELOCITY_BRAKE_TIME)).abs() < 1e-12,
            "{}",
            cmd[5]
        );
        assert_eq!(cmd[0], 3.0);
        assert!(bits & (1 << 4) != 0 && bits & (1 << 5) != 0 && bits & 1 == 0);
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
            Robot {
                limits: Limits::panda(),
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
            let mut s = StateMsg::zeroed(self.tick);
            s.q = self.q;
            s.q_d = self.q;
            for i in 0..NJ {
                let n = (self.uniform() - 0.5) * 2.0 * self.noise;
                s.dq[i] = self.dq_d[i] + n;
            }
            s.dq_d = self.dq_d;
            s.tau_d = self.tau_d;
            s.gravity = self.gravity;
            s.robot_mode = if self.interface.is_some() {
                RobotModeCode::Move as u32
            } else {
                RobotModeCode::Idle as u32
            };
            s.applied_command_tick = self.applied;
            s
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
                        self.worst[0] = self.worst[0].max(v.abs() / l.dq_max[i]);
                        self.worst[1] = self.worst[1].max(a.abs() / l.ddq_max[i]);
                        assert!(
                            v.abs() <= l.dq_max[i] + eps,
                            "tick {} joint {i} dq {v}",
                            self.tick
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
        let mut s = StateMsg::zeroed(10);
        s.q = Q0;
        s.q_d = Q0;
        s.robot_mode = RobotModeCode::Move as u32;
        s.dq = [0.3; NJ]; // moving in torque mode
        s.dq_d = [0.3; NJ];
        g.observe(&s);
        g.torque(&s, &[0.0; NJ], &JointMatrix::identity());
        s.tick = 11;
        s.time = 0.011;
        s.applied_command_tick = 10;
        s.dq = [0.31; NJ];
        s.dq_d = [0.31; NJ];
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
        let panda = unstuck_model::Panda::from_embedded().expect("model");
        let l = *panda.limits();
        let mut g = Gate::new(
            l,
            GateSettings {
                margin: 0.01,
                position_margin: 0.02,
                brake_zone: 0.1,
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
            let mut s = StateMsg::zeroed(k);
            s.q = q.into();
            s.dq = dq.into();
            s.tau_d = tau_d.into();
            s.tau_ext_hat[1] = push;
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
            // Up to the brake zone (the bound is 0 from TORQUE_STOP_ROOM on).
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
        // The push (10 Nm) against the brake zone's spring (0.5 τ_max / 0.1 rad), which starts
        // where the envelope ends (position_margin + TORQUE_STOP_ROOM): 23 mm into it.
        let rest = l.q_max[1] - q[1];
        let want = 0.12 - push / (0.5 * l.tau_max[1] / 0.1);
        assert!(
            (rest - want).abs() < 0.005,
            "joint 2 came to rest {rest} rad from its limit (want {want})"
        );
        assert!(dq[1].abs() < 0.05, "joint 2 still moves at {}", dq[1]);
    }
}
