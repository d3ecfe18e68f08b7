//! [`Supervisor`]: Algorithm 1 (hybrid dual-mode controller) behind the safety gate, no
//! transport.

use unstuck_model::{ArmModel, JointVec};
use unstuck_msgs::{
    CommandKind, CommandMsg, Mode, ModeEvent, ModeRequest, MsgError, SessionChange, SessionWatch,
    StateMsg, TickOrder, TrajectoryMsg, NJ,
};

use crate::gate::{Gate, GateSettings};
use crate::modes::ModeMachine;
use crate::offset::{regressor, OffsetEstimator};
use crate::SupervisorConfig;

/// The release brake ramps in over this long once the arm coasts (s, §6.1).
const COAST_RAMP: f64 = 0.2;

/// What one tick produces: the mode event (publish it first) and the command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Output {
    /// A mode switch that takes effect with this command.
    pub event: Option<ModeEvent>,
    /// Command `k`.
    pub command: CommandMsg,
}

/// Why a trajectory got no command.
#[derive(Debug, Clone, PartialEq)]
pub enum StepError {
    /// The trajectory itself is bad (validation, stale tick).
    Bad(MsgError),
    /// State `tick` has not been seen (the latest is `latest`, if any).
    NoState {
        /// Trajectory tick.
        tick: u64,
        /// Latest state tick.
        latest: Option<u64>,
    },
}

impl std::fmt::Display for StepError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StepError::Bad(e) => e.fmt(f),
            StepError::NoState { tick, latest } => match latest {
                Some(l) => write!(f, "no state for trajectory tick {tick} (latest state {l})"),
                None => write!(f, "no state for trajectory tick {tick} (no state yet)"),
            },
        }
    }
}

impl StepError {
    /// Whether the trajectory is for a tick the states have already passed (a newer state is
    /// in): it is skipped, not left unanswered.
    pub fn is_passed(&self) -> bool {
        matches!(self, StepError::NoState { tick, latest: Some(l) } if l > tick)
    }
}

/// The supervisor (protocol step 3). Feed it every state ([`Supervisor::on_state`]), operator
/// requests ([`Supervisor::request`]), and each trajectory ([`Supervisor::step`]).
#[derive(Debug, Clone)]
pub struct Supervisor {
    config: SupervisorConfig,
    modes: ModeMachine,
    gate: Gate,
    state_order: TickOrder,
    traj_order: TickOrder,
    latest: Option<StateMsg>,
    session: SessionWatch,
    /// The robot model, for the joint inertias the torque-mode speed brake needs.
    panda: ArmModel,
    /// In admittance: torque commands have taken over (after [`Gate::handover_brake`]).
    torque_handed_over: bool,
    /// The external-torque offset while nobody touches the arm (§6.1, `offset.rs`).
    offset: OffsetEstimator,
    /// The offset fit waits until this tick after a switch out of admittance.
    offset_from: u64,
    /// In admittance: the tick since which every |τ_h,i| < `coast_threshold` (a coasting arm).
    coasting_since: Option<u64>,
}

impl Supervisor {
    /// A supervisor for the robot's `limits` with a validated config.
    pub fn new(panda: ArmModel, config: SupervisorConfig) -> Result<Self, String> {
        config.validate()?;
        Ok(Supervisor {
            offset: OffsetEstimator::new(config.offset_time_constant),
            offset_from: 0,
            coasting_since: None,
            modes: ModeMachine::new(&config),
            gate: Self::gate(&panda, &config),
            config,
            state_order: TickOrder::new(),
            traj_order: TickOrder::new(),
            latest: None,
            session: SessionWatch::new(),
            panda,
            torque_handed_over: false,
        })
    }

    fn gate(panda: &ArmModel, config: &SupervisorConfig) -> Gate {
        Gate::new(
            *panda.limits(),
            GateSettings {
                margin: config.gate_margin,
                position_margin: config.position_margin,
                torque_velocity_limit: config.admittance_max_velocity,
            },
        )
    }

    /// The config in use.
    pub fn config(&self) -> &SupervisorConfig {
        &self.config
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        self.modes.mode()
    }

    /// Mode switches so far.
    pub fn switches(&self) -> u64 {
        self.modes.switches()
    }

    /// The external-torque offset estimate (§6.1).
    pub fn offset(&self) -> &OffsetEstimator {
        &self.offset
    }

    /// The offset τ̂_off(q) predicted at `q` (zero with `offset_estimate = false`).
    pub fn offset_at(&self, q: &[f64; NJ]) -> [f64; NJ] {
        if self.config.offset_estimate {
            self.offset.predict(&self.panda, q)
        } else {
            [0.0; NJ]
        }
    }

    /// Tick of the latest state accepted.
    pub fn latest_state_tick(&self) -> Option<u64> {
        self.latest.map(|s| s.tick)
    }

    /// Whether the state trajectory `t` answers has not arrived yet: state `k` normally comes
    /// before trajectory `k`, and the service waits for it briefly (`state_wait`).
    pub fn awaits_state(&self, t: &TrajectoryMsg) -> bool {
        self.latest_state_tick().is_none_or(|s| s < t.tick)
    }

    /// Accepts a state read from shared memory (`validate()`, ticks strictly increasing); a
    /// refused one changes nothing.
    ///
    /// A state of another session (a bridge started again, once the one before went silent)
    /// starts over: the tick orders and the gate's memory of what the robot applied belong to
    /// the bridge before; the mode stays.
    pub fn on_state(&mut self, state: &StateMsg) -> Result<(), MsgError> {
        state.validate()?;
        let new = self.session.check("state", state.session)? == SessionChange::New;
        let mut order = if new {
            TickOrder::new()
        } else {
            self.state_order
        };
        order.accept("state", state.tick)?;
        if new {
            self.traj_order = TickOrder::new();
            self.gate = Self::gate(&self.panda, &self.config);
            self.torque_handed_over = false;
        }
        self.state_order = order;
        self.session.heard(state.session);
        self.gate.observe(state);
        self.latest = Some(*state);
        Ok(())
    }

    /// Checks a trajectory read from shared memory without accepting its tick.
    pub fn check_trajectory(&self, t: &TrajectoryMsg) -> Result<(), MsgError> {
        t.validate()?;
        let mut order = self.traj_order;
        order.accept("trajectory", t.tick)
    }

    /// An operator's request (topic `mode_request`), applied with the next command.
    pub fn request(&mut self, r: &ModeRequest) -> Result<Mode, MsgError> {
        let mode = r.validate()?;
        self.modes.request(mode);
        Ok(mode)
    }

    /// Answers trajectory `k` with command `k`, using state `k` (which must be the latest state
    /// accepted): decides the mode (Algorithm 1, line 1) on the person's torque
    /// τ_h = τ̂_ext − τ̂_off(q) and the velocity, and sends q̇_ref through the velocity interface
    /// (line 4) or τ_h − τ̂_off − D q̇ through the torque interface (line 2, eq. 21 with the
    /// offset cancelled, §6.1), gated. In trajectory mode, with nobody touching the arm, the
    /// state is a sample of the offset.
    pub fn step(&mut self, t: &TrajectoryMsg) -> Result<Output, StepError> {
        t.validate().map_err(StepError::Bad)?;
        let latest = self.latest.map(|s| s.tick);
        let state = match self.latest {
            Some(s) if s.tick == t.tick && s.session != t.session => {
                return Err(StepError::Bad(MsgError::Invalid {
                    msg: "trajectory",
                    field: "session",
                    detail: format!(
                        "{} is not the state's session {} (a reference for a bridge before)",
                        t.session, s.session
                    ),
                }))
            }
            Some(s) if s.tick == t.tick => s,
            _ => {
                return Err(StepError::NoState {
                    tick: t.tick,
                    latest,
                })
            }
        };
        self.traj_order
            .accept("trajectory", t.tick)
            .map_err(StepError::Bad)?;
        // Φ(q) once per tick: the prediction and the fit's sample share it.
        let phi = self
            .config
            .offset_estimate
            .then(|| regressor(&self.panda, &JointVec::from(state.q)));
        let tau_off = phi.as_ref().map_or([0.0; NJ], |p| self.offset.offset(p));
        let tau_h: [f64; NJ] = std::array::from_fn(|i| state.tau_ext_hat[i] - tau_off[i]);
        let event = self.modes.update(state.tick, &tau_h, &state.dq);
        let mode = self.modes.mode();
        let coasting = (0..NJ).all(|i| tau_h[i].abs() < self.config.coast_threshold[i]);
        if mode == Mode::Admittance && coasting {
            self.coasting_since.get_or_insert(state.tick);
        } else {
            self.coasting_since = None;
        }
        if event.is_some() && mode == Mode::Trajectory {
            let hold = (self.config.offset_holdoff / unstuck_msgs::TICK).round() as u64;
            self.offset_from = state.tick.saturating_add(hold);
        }
        // The offset fit (§6.1): samples of trajectory mode while the residual is small, fitted
        // 0.2 s later unless a person's touch (the residual grows, the mode switches) drops
        // them first; none for `offset_holdoff` after an admittance exit.
        let f = self.config.offset_update_fraction;
        let small = self.offset.offered() < crate::offset::WARMUP
            || (0..NJ).all(|i| tau_h[i].abs() < f * self.config.enter_threshold[i]);
        if let Some(phi) = &phi {
            if mode == Mode::Trajectory && state.tick >= self.offset_from && small {
                self.offset.offer(phi, &state.tau_ext_hat);
            } else {
                self.offset.discard();
            }
        }
        let (kind, (values, gated_joints)) = match mode {
            Mode::Trajectory => {
                self.torque_handed_over = false;
                (CommandKind::Velocity, self.gate.velocity(&state, &t.dq_ref))
            }
            Mode::Admittance if !self.torque_handed_over => {
                match self.gate.handover_brake(&state) {
                    // Too fast for torque mode yet: brake in the velocity interface first.
                    Some(brake) => (CommandKind::Velocity, self.gate.velocity(&state, &brake)),
                    None => {
                        self.torque_handed_over = true;
                        self.admittance_torque(&state, &tau_h, &tau_off)
                    }
                }
            }
            Mode::Admittance => self.admittance_torque(&state, &tau_h, &tau_off),
        };
        Ok(Output {
            event,
            command: CommandMsg {
                session: state.session,
                tick: t.tick,
                kind: kind as u32,
                mode: mode as u32,
                gated_joints,
                reserved: 0,
                values,
            },
        })
    }

    /// Eq. (21) with damping and the offset cancelled, τ = τ_h − τ̂_off − (D + D_r) q̇ (D_r the
    /// release brake, [`SupervisorConfig::release_damping`]), through the
    /// gate's torque path. The arm feels τ + τ_ext,true = 2 τ_h + (τ_off,true − τ̂_off)·2 − D q̇:
    /// the person's torque doubled as in eq. (21), the offset cancelled instead of doubled
    /// (§6.1).
    fn admittance_torque(
        &mut self,
        state: &StateMsg,
        tau_h: &[f64; NJ],
        tau_off: &[f64; NJ],
    ) -> (CommandKind, ([f64; NJ], u32)) {
        let c = &self.config;
        // The release brake (§6.1): with the person's torque quiet, more damping the slower
        // the arm moves, and the coast brake at any speed once it has coasted for `coast_dwell`.
        let quiet = (0..NJ).all(|i| tau_h[i].abs() < c.exit_threshold[i]);
        let fastest = state.dq.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let slow = (1.0 - fastest / c.release_velocity).max(0.0);
        let coast = self.coasting_since.map_or(0.0, |since| {
            let t = state.tick.saturating_sub(since) as f64 * unstuck_msgs::TICK;
            ((t - c.coast_dwell) / COAST_RAMP).clamp(0.0, 1.0)
        });
        let (slow, coast) = if quiet { (slow, coast) } else { (0.0, 0.0) };
        let tau: [f64; NJ] = std::array::from_fn(|i| {
            let brake = (slow * c.release_damping[i]).max(coast * c.coast_damping[i]);
            let d = c.admittance_damping[i] + brake;
            tau_h[i] - tau_off[i] - d * state.dq[i]
        });
        let m = self.panda.mass_matrix(&JointVec::from(state.q));
        (CommandKind::Torque, self.gate.torque(state, &tau, &m))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use unstuck_msgs::{RobotModeCode, NO_TICK, TICK};
    use unstuck_testkit::build;

    const Q0: [f64; NJ] = [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0];

    fn traj(k: u64, dq_ref: [f64; NJ]) -> TrajectoryMsg {
        build::trajectory(k)
            .goal_id(1)
            .q_mpc(Q0)
            .dq_mpc(dq_ref)
            .dq_ref(dq_ref)
            .jacobian_rank(6)
            .build()
    }

    fn state(k: u64, tau_ext: [f64; NJ], applied: u64) -> StateMsg {
        build::state(k)
            .q(Q0)
            .q_d(Q0)
            .tau_ext_hat(tau_ext)
            .dq([0.1; NJ])
            .dq_d([0.1; NJ])
            .mode(RobotModeCode::Move)
            .applied_command_tick(applied)
            .build()
    }

    fn sup() -> Supervisor {
        Supervisor::new(
            ArmModel::panda().expect("urdf"),
            SupervisorConfig::default(),
        )
        .expect("config")
    }

    #[test]
    fn trajectory_mode_forwards_the_reference() {
        let mut s = sup();
        s.on_state(&state(0, [0.0; NJ], NO_TICK)).expect("valid");
        let out = s.step(&traj(0, [0.1; NJ])).expect("answered");
        assert!(out.event.is_none());
        let c = out.command;
        assert_eq!((c.tick, c.kind, c.mode, c.gated_joints), (0, 0, 0, 0));
        assert_eq!(c.values, [0.1; NJ]);
        assert!(c.validate().is_ok());
    }

    #[test]
    fn admittance_sends_tau_ext_plus_damping_gated() {
        // A push small enough for the acceleration envelope (a = M⁻¹(τ + τ_ext) ≈ 2.4 rad/s²
        // on joint 2, against 7.5), above a lowered threshold.
        // The paper's raw τ_ext (no offset estimate: the push is there from the first state).
        let mut config = SupervisorConfig {
            offset_estimate: false,
            ..SupervisorConfig::default()
        };
        config.enter_threshold[1] = 1.0;
        config.exit_threshold[1] = 0.5;
        let mut s = Supervisor::new(ArmModel::panda().expect("urdf"), config).expect("config");
        let push = [0.0, 1.5, 0.0, 0.0, 0.0, 0.0, 0.0];
        let mut event_at = None;
        for k in 0..60u64 {
            let applied = if k == 0 { NO_TICK } else { k - 1 };
            let mut st = state(k, push, applied);
            // The robot applied what we sent: the torque it holds is the last command.
            st.tau_d = [0.3; NJ];
            s.on_state(&st).expect("valid");
            let out = s.step(&traj(k, [0.1; NJ])).expect("answered");
            if let Some(e) = out.event {
                assert_eq!(e.mode, Mode::Admittance as u32);
                event_at = Some(k);
                // Slow enough (0.1 rad/s): torque commands take over at once.
                assert_eq!(out.command.kind, CommandKind::Torque as u32);
            }
            if out.command.kind == CommandKind::Torque as u32 {
                let d = SupervisorConfig::default().admittance_damping;
                let want: [f64; NJ] = std::array::from_fn(|i| push[i] - d[i] * 0.1);
                // From tau_d = 0.3 Nm at most 0.99 Nm per tick, every joint on the straight
                // line to τ_ext − D q̇.
                let step = 0.99 * 1000.0 * TICK;
                let far = want.iter().fold(0.0f64, |m, w| m.max((w - 0.3).abs()));
                let scale = (step / far).min(1.0);
                for (i, (w, got)) in want.iter().zip(out.command.values).enumerate() {
                    let expect = 0.3 + scale * (w - 0.3);
                    assert!(
                        (got - expect).abs() < 1e-12,
                        "tick {k} joint {i}: {got} vs {expect}"
                    );
                }
            }
        }
        assert_eq!(event_at, Some(20));
        assert_eq!(s.mode(), Mode::Admittance);
        // Pure eq. (21) with zero damping and a settled torque: τ = τ_ext exactly.
        let mut s = Supervisor::new(
            ArmModel::panda().expect("urdf"),
            SupervisorConfig {
                admittance_damping: [0.0; NJ],
                ..SupervisorConfig::default()
            },
        )
        .expect("config");
        s.request(&build::mode_request(Mode::Admittance).build())
            .expect("valid request");
        let push = [0.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let mut st = state(0, push, NO_TICK);
        st.tau_d = push;
        s.on_state(&st).expect("valid");
        let out = s.step(&traj(0, [0.0; NJ])).expect("answered");
        assert_eq!(out.event.expect("operator switch").reason, 1);
        assert_eq!(out.command.values, push);
        assert_eq!(out.command.gated_joints, 0);
    }

    #[test]
    fn the_offset_is_learnt_at_rest_cancelled_in_admittance_and_a_released_arm_is_braked() {
        // An unmodelled 0.3 kg at the flange: τ_load = Jᵀ [0; m g] (computed here from the
        // Jacobian, as the simulator does), reported in τ_ext at rest.
        let model = ArmModel::panda().expect("urdf");
        let c = SupervisorConfig::default();
        let mut s = sup();
        let j = model.jacobian(&JointVec::from(Q0));
        let f = model.gravity_vector() * 0.3;
        let w = nalgebra::Vector6::new(0.0, 0.0, 0.0, f[0], f[1], f[2]);
        let load: [f64; NJ] = (j.transpose() * w).into();
        assert!(load.iter().any(|x| x.abs() > 0.5), "{load:?}");
        let at = |k: u64, tau: [f64; NJ], dq: f64, tau_d: [f64; NJ]| {
            let mut st = state(k, tau, if k == 0 { NO_TICK } else { k - 1 });
            st.dq = [dq; NJ];
            st.dq_d = [dq; NJ];
            st.tau_d = tau_d;
            st
        };
        for k in 0..1000u64 {
            s.on_state(&at(k, load, 0.0, [0.0; NJ])).expect("valid");
            let out = s.step(&traj(k, [0.0; NJ])).expect("answered");
            assert!(out.event.is_none(), "tick {k}: the load is no person");
        }
        let off = s.offset_at(&Q0);
        for i in 0..NJ {
            assert!((off[i] - load[i]).abs() < 1e-3, "{off:?} vs {load:?}");
        }
        // A person pushes joint 1 with 2 Nm on top of the load: admittance after the dwell,
        // commanding τ_h − τ̂_off − D q̇ = push − load − D q̇ (the load cancelled, not doubled).
        let dq = 0.05;
        let mut push = load;
        push[0] += 2.0;
        let want: [f64; NJ] =
            std::array::from_fn(|i| push[i] - load[i] - load[i] - c.admittance_damping[i] * dq);
        let mut entered = None;
        for k in 1000..1100u64 {
            s.on_state(&at(k, push, dq, want)).expect("valid");
            let out = s.step(&traj(k, [0.0; NJ])).expect("answered");
            if out.event.is_some() {
                entered = Some(k);
            }
            if entered.is_some_and(|e| k > e) {
                assert_eq!(out.command.kind, CommandKind::Torque as u32);
                for i in 0..NJ {
                    let got = out.command.values[i];
                    assert!(
                        (got - want[i]).abs() < 1e-3,
                        "tick {k} joint {i}: {got} vs {want:?}"
                    );
                }
            }
        }
        assert_eq!(entered, Some(1020));
        // Let go with the arm creeping at 5 mrad/s: the release brake adds 95 % of
        // release_damping, and at rest the supervisor hands over after exit_dwell.
        let creep = 0.005;
        let brake = 1.0 - creep / c.release_velocity;
        let want: [f64; NJ] = std::array::from_fn(|i| {
            -load[i] - (c.admittance_damping[i] + brake * c.release_damping[i]) * creep
        });
        s.on_state(&at(1100, load, creep, want)).expect("valid");
        let out = s.step(&traj(1100, [0.0; NJ])).expect("answered");
        for i in 0..NJ {
            let got = out.command.values[i];
            assert!((got - want[i]).abs() < 1e-3, "joint {i}: {got} vs {want:?}");
        }
        let mut left = None;
        for k in 1101..2000u64 {
            s.on_state(&at(k, load, 0.0, [0.0; NJ])).expect("valid");
            if s.step(&traj(k, [0.0; NJ]))
                .expect("answered")
                .event
                .is_some()
            {
                left = Some(k);
                break;
            }
        }
        let dwell = (c.exit_dwell / TICK).round() as u64;
        assert_eq!(
            left,
            Some(1100 + dwell),
            "handed back after the dwell at rest"
        );
        assert_eq!(s.mode(), Mode::Trajectory);
    }

    #[test]
    fn an_arm_let_go_at_speed_gets_the_coast_brake_after_the_coast_dwell() {
        // Admittance requested (latched: no exit), nobody touching, joint 1 coasting at
        // 0.3 rad/s: its damping is eq. (21)'s D until coast_dwell, then the coast brake ramps
        // in over 0.2 s to D + coast_damping (the command's torque over the speed).
        let c = SupervisorConfig {
            offset_estimate: false,
            ..SupervisorConfig::default()
        };
        let mut s = Supervisor::new(ArmModel::panda().expect("urdf"), c.clone()).expect("config");
        s.request(&build::mode_request(Mode::Admittance).build())
            .expect("valid request");
        let v = 0.3;
        let mut held = 0.0;
        let mut damping_at = |s: &mut Supervisor, k: u64| {
            let mut st = state(k, [0.0; NJ], if k == 0 { NO_TICK } else { k - 1 });
            st.dq = [v, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
            st.dq_d = st.dq;
            // The robot holds what was sent last.
            st.tau_d = [held, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
            s.on_state(&st).expect("valid");
            let out = s.step(&traj(k, [0.0; NJ])).expect("answered");
            assert_eq!(out.command.kind, CommandKind::Torque as u32, "tick {k}");
            held = out.command.values[0];
            (-held / v, out.command.gated_joints & 1 == 1)
        };
        let dwell = (c.coast_dwell / TICK).round() as u64;
        // The first ticks ramp the torque from 0 within the torque rate.
        for k in 0..5 {
            damping_at(&mut s, k);
        }
        for k in 5..=dwell {
            let (d, gated) = damping_at(&mut s, k);
            assert!(!gated, "tick {k}");
            assert!((d - c.admittance_damping[0]).abs() < 1e-9, "tick {k}: {d}");
        }
        for k in dwell + 1..dwell + 300 {
            let (d, gated) = damping_at(&mut s, k);
            let ramp = ((k - dwell) as f64 * TICK / 0.2).min(1.0);
            let want = c.admittance_damping[0] + ramp * c.coast_damping[0];
            if gated {
                // The gate's acceleration envelope cuts a large brake torque; it never adds.
                assert!(k > dwell + 100, "tick {k}: gated early");
                assert!(
                    d <= want + 1e-9 && d > c.admittance_damping[0],
                    "tick {k}: {d}"
                );
            } else {
                assert!((d - want).abs() < 1e-6, "tick {k}: {d} vs {want}");
            }
        }
    }

    #[test]
    fn a_push_on_a_fast_arm_brakes_it_in_the_velocity_interface_before_torque_takes_over() {
        let mut s = sup();
        let push = [0.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let fast = |k: u64, v: f64| {
            let mut st = state(k, push, if k == 0 { NO_TICK } else { k - 1 });
            st.dq[0] = v;
            st.dq_d[0] = v;
            st
        };
        // Joint 1 at 1.5 rad/s, over the admittance limit (1.0875): the switch is made, the
        // command stays a velocity that slows the arm down.
        let mut switched = None;
        for k in 0..40u64 {
            s.on_state(&fast(k, 1.5)).expect("valid");
            let out = s
                .step(&traj(k, [1.5, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]))
                .expect("answered");
            if out.event.is_some() {
                switched = Some(k);
            }
            if switched.is_some() {
                assert_eq!(s.mode(), Mode::Admittance);
                assert_eq!(out.command.kind, CommandKind::Velocity as u32, "tick {k}");
                assert!(out.command.values[0] < 1.5, "tick {k}: not braking");
            }
        }
        assert_eq!(switched, Some(20));
        // Slowed down to the admittance speed: torque commands take over.
        s.on_state(&fast(40, 0.8)).expect("valid");
        let out = s.step(&traj(40, [0.1; NJ])).expect("answered");
        assert_eq!(out.command.kind, CommandKind::Torque as u32);
        // And stay in charge, however fast the person then moves the arm (the gate brakes it).
        s.on_state(&fast(41, 1.5)).expect("valid");
        let out = s.step(&traj(41, [0.1; NJ])).expect("answered");
        assert_eq!(out.command.kind, CommandKind::Torque as u32);
    }

    #[test]
    fn a_trajectory_awaits_its_state_and_one_for_a_passed_tick_is_skipped() {
        let mut s = sup();
        assert!(s.awaits_state(&traj(0, [0.0; NJ])), "no state yet");
        s.on_state(&state(5, [0.0; NJ], NO_TICK)).expect("valid");
        assert!(s.awaits_state(&traj(6, [0.0; NJ])), "state 6 not in yet");
        assert!(!s.awaits_state(&traj(5, [0.0; NJ])));
        assert!(!s.awaits_state(&traj(4, [0.0; NJ])));
        let passed = s.step(&traj(4, [0.0; NJ])).expect_err("state 4 is gone");
        assert!(passed.is_passed(), "{passed}");
        let early = s.step(&traj(6, [0.0; NJ])).expect_err("state 6 not in");
        assert!(!early.is_passed(), "{early}: unanswered, not skipped");
        let none = StepError::NoState {
            tick: 0,
            latest: None,
        };
        assert!(!none.is_passed());
    }

    #[test]
    fn missing_or_bad_input_gets_no_command_and_changes_nothing() {
        let mut s = sup();
        assert!(matches!(
            s.step(&traj(0, [0.0; NJ])),
            Err(StepError::NoState {
                tick: 0,
                latest: None
            })
        ));
        s.on_state(&state(5, [0.0; NJ], NO_TICK)).expect("valid");
        assert!(s.on_state(&state(5, [0.0; NJ], NO_TICK)).is_err(), "repeat");
        let mut bad = state(6, [0.0; NJ], NO_TICK);
        bad.tau_ext_hat[2] = f64::NAN;
        assert!(s.on_state(&bad).is_err());
        assert_eq!(s.latest_state_tick(), Some(5));
        assert!(s.step(&traj(4, [0.0; NJ])).is_err(), "not the latest state");
        let mut t = traj(5, [0.0; NJ]);
        t.dq_ref[0] = f64::INFINITY;
        assert!(matches!(s.step(&t), Err(StepError::Bad(_))));
        assert!(s
            .request(&build::mode_request(Mode::Admittance).id(0).build())
            .is_err());
        assert!(s
            .request(
                &build::mode_request(Mode::Admittance)
                    .id(3)
                    .with(|r| r.mode = 9)
                    .build()
            )
            .is_err());
        assert_eq!(s.mode(), Mode::Trajectory);
        s.step(&traj(5, [0.0; NJ])).expect("answered");
        assert!(s.check_trajectory(&traj(5, [0.0; NJ])).is_err(), "stale");
    }
}
