//! The simulator: one 1 ms [`Sim::step`] = the robot's command checks and internal controller,
//! the plant's substeps, the sensors.

use unstuck_model::{ArmModel, JointVec, LimitKind, LimitViolation, Limits, NJ};

use crate::config::{ConfigError, ControllerConfig, SimConfig};
use crate::dynamics::{Inputs, Plant};
use crate::rng::SimRng;
use crate::state::{Command, ReflexError, RobotMode, RobotState, Truth};

/// The robot's control period (s): 1 kHz.
pub const DT: f64 = 1e-3;

/// Why a simulator could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// A config field is out of range.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The initial position is outside the robot's joint limits.
    #[error("config field `q0`: {0}")]
    InitialPosition(LimitViolation),
}

/// The robot's joint-velocity interface, the torque of one tick without gravity: its motion
/// generator has integrated the commanded velocity `dq_c` into `q_d` (and `ddq` is the
/// commanded acceleration, zero at a motion's start), and its joint impedance controller tracks
/// both, τ = K (q_d − q) + D (q̇_c − q̇) + s·M(q) q̈ (`c`: K, D and the feed-forward scale s,
/// 0 = none). The simulator adds g(q) and clamps to τ_max; the bridge's torque interface sends
/// it as the command of a robot that adds its gravity itself: the same law on both sides.
pub fn velocity_interface_torque(
    c: &ControllerConfig,
    model: &ArmModel,
    q: &JointVec,
    dq: &JointVec,
    q_d: &JointVec,
    dq_c: &JointVec,
    ddq: &JointVec,
) -> JointVec {
    let ff = if c.feedforward_scale > 0.0 {
        model.mass_matrix(q) * ddq * c.feedforward_scale
    } else {
        JointVec::zeros()
    };
    JointVec::from_fn(|i, _| {
        c.stiffness[i] * (q_d[i] - q[i]) + c.damping[i] * (dq_c[i] - dq[i]) + ff[i]
    })
}

/// Which control loop the robot is running.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Interface {
    None,
    Velocity,
    Torque,
}

/// The robot's internal motion generator / controller state.
#[derive(Debug, Clone, Copy)]
struct Internal {
    mode: RobotMode,
    interface: Interface,
    error: Option<ReflexError>,
    q_d: JointVec,
    dq_d: JointVec,
    ddq_d: JointVec,
    /// Last accepted torque command (torque interface).
    tau_c: JointVec,
}

/// The simulated Panda.
#[derive(Debug, Clone)]
pub struct Sim {
    panda: ArmModel,
    config: SimConfig,
    rng: SimRng,
    plant: Plant,
    internal: Internal,
    state: RobotState,
    truth: Truth,
}

impl Sim {
    /// Builds a simulator at `config.q0`, `config.dq0`, in [`RobotMode::Idle`] (holding q0).
    pub fn new(panda: ArmModel, config: SimConfig) -> Result<Sim, SimError> {
        config.validate()?;
        let q0 = JointVec::from(config.q0);
        panda
            .limits()
            .check_q(&q0)
            .map_err(SimError::InitialPosition)?;
        let dq0 = JointVec::from(config.dq0);
        // Draw order: initial breakaway levels (stuck joints, in joint order), then the sensors.
        let mut rng = SimRng::new(config.seed);
        let plant = Plant::new(q0, dq0, &config.friction, config.guides.len(), &mut rng);
        let zero = JointVec::zeros();
        let internal = Internal {
            mode: RobotMode::Idle,
            interface: Interface::None,
            error: None,
            q_d: q0,
            dq_d: zero,
            ddq_d: zero,
            tau_c: zero,
        };
        let truth = Truth {
            q: q0,
            dq: dq0,
            ddq: zero,
            tau_fric: zero,
            tau_motor: zero,
            tau_ext: zero,
            wrench: nalgebra::Vector6::zeros(),
            stuck: plant.stuck,
            breakaway: JointVec::from(plant.breakaway),
        };
        let state = RobotState {
            tick: 0,
            time: 0.0,
            q: q0,
            dq: dq0,
            tau_j: zero,
            tau_ext_hat: zero,
            q_d: q0,
            dq_d: zero,
            ddq_d: zero,
            tau_j_d: zero,
            mode: RobotMode::Idle,
            error: None,
        };
        let mut sim = Sim {
            panda,
            config,
            rng,
            plant,
            internal,
            state,
            truth,
        };
        // The tick-0 ground truth and measurement, with the idle hold torque as the motor torque.
        let tau = sim.hold_torque(&q0, &q0, &dq0);
        sim.finish_tick(0, &tau, &(tau - sim.panda.gravity(&q0)));
        sim.internal.q_d = sim.state.q;
        sim.state.q_d = sim.state.q;
        Ok(sim)
    }

    /// Advances the simulation by exactly one tick (1 ms) under `command`, and returns the state
    /// measured at the end of the tick.
    ///
    /// A command the robot refuses puts it into [`RobotMode::Reflex`] (the error is in
    /// [`RobotState::error`]): it stops and holds, ignoring commands until [`Sim::recover`].
    pub fn step(&mut self, command: &Command) -> &RobotState {
        let meas_q = self.state.q;
        let meas_dq = self.state.dq;
        let g = self.panda.gravity(&meas_q);
        let (tau, tau_j_d) = match self.control(command, &meas_q, &meas_dq, &g) {
            Ok(t) => t,
            Err(e) => {
                self.enter_reflex(e, &meas_q);
                let t = self.hold_torque(&self.internal.q_d, &meas_q, &meas_dq);
                (t, t - g)
            }
        };
        let tau_motor = if self.config.motors {
            tau
        } else {
            JointVec::zeros()
        };
        let inputs = Inputs {
            tau_motor,
            pushes: &self.config.pushes,
            guides: &self.config.guides,
            load: self.load_wrench(),
        };
        let n = self.config.substeps;
        let h = DT / f64::from(n);
        let t0 = self.state.tick as f64 * DT;
        for k in 0..n {
            self.plant.substep(
                &self.panda,
                &inputs,
                t0 + f64::from(k) * h,
                h,
                &mut self.rng,
            );
        }
        self.finish_tick(self.state.tick + 1, &tau_motor, &tau_j_d);
        &self.state
    }

    /// libfranka's automatic error recovery: leaves [`RobotMode::Reflex`] for
    /// [`RobotMode::Idle`], holding the current position. Returns the error it cleared.
    pub fn recover(&mut self) -> Option<ReflexError> {
        if self.internal.mode != RobotMode::Reflex {
            return None;
        }
        let e = self.internal.error.take();
        self.internal.mode = RobotMode::Idle;
        self.internal.interface = Interface::None;
        let q = self.state.q;
        self.hold_here(&q);
        self.state.mode = RobotMode::Idle;
        self.state.error = None;
        e
    }

    /// The last measured state.
    pub fn state(&self) -> &RobotState {
        &self.state
    }

    /// Ground truth at the end of the last tick.
    pub fn truth(&self) -> &Truth {
        &self.truth
    }

    /// Total mechanical energy (kinetic + gravitational potential, J) of the true state.
    pub fn energy(&self) -> f64 {
        self.panda.kinetic_energy(&self.truth.q, &self.truth.dq)
            + self.panda.potential_energy(&self.truth.q)
    }

    /// The robot model the simulator integrates.
    pub fn panda(&self) -> &ArmModel {
        &self.panda
    }

    /// The configuration the simulator was built with.
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// The unmodelled load's wrench [moment; force] at the end effector: its weight.
    fn load_wrench(&self) -> nalgebra::Vector6<f64> {
        let f = self.panda.gravity_vector() * self.config.model_load_error;
        nalgebra::Vector6::new(0.0, 0.0, 0.0, f[0], f[1], f[2])
    }

    fn limits(&self) -> &Limits {
        self.panda.limits()
    }

    fn hold_here(&mut self, q: &JointVec) {
        self.internal.q_d = *q;
        self.internal.dq_d = JointVec::zeros();
        self.internal.ddq_d = JointVec::zeros();
    }

    fn enter_reflex(&mut self, e: ReflexError, meas_q: &JointVec) {
        self.internal.mode = RobotMode::Reflex;
        self.internal.interface = Interface::None;
        self.internal.error = Some(e);
        self.hold_here(meas_q);
    }

    /// Joint impedance hold: τ = K (q_hold − q) − D q̇ + g(q), clamped to τ_max.
    fn hold_torque(&self, q_hold: &JointVec, q: &JointVec, dq: &JointVec) -> JointVec {
        let c = &self.config.controller;
        let g = self.panda.gravity(q);
        let tau = JointVec::from_fn(|i, _| {
            c.stiffness[i] * (q_hold[i] - q[i]) - c.damping[i] * dq[i] + g[i]
        });
        self.clamp_tau(&tau)
    }

    fn clamp_tau(&self, tau: &JointVec) -> JointVec {
        let m = &self.limits().tau_max;
        JointVec::from_fn(|i, _| tau[i].clamp(-m[i], m[i]))
    }

    /// Checks `v` against `kind` with the relative reflex tolerance; non-finite values are
    /// reported as [`ReflexError::NonFiniteCommand`], other violations through `wrap`.
    fn check(
        &self,
        kind: LimitKind,
        v: &JointVec,
        wrap: fn(LimitViolation) -> ReflexError,
    ) -> Result<(), ReflexError> {
        let tol = self.config.reflex.tolerance;
        for i in 0..NJ {
            let (lo, hi) = self.limits().range(kind, i);
            let margin = tol * hi.abs().max(lo.abs());
            // Velocities against the bounds at the commanded position: the constant ones on a
            // Panda, narrower towards the ends of an FR3's joints (`Limits::dq_bounds`).
            let (lo, hi) = match kind {
                LimitKind::Velocity => self.limits().dq_bounds_joint(i, self.internal.q_d[i]),
                _ => (lo, hi),
            };
            let x = v[i];
            if !(x >= lo - margin && x <= hi + margin) {
                let viol = LimitViolation {
                    joint: i + 1,
                    kind,
                    value: x,
                    lower: lo,
                    upper: hi,
                };
                return Err(if x.is_finite() {
                    wrap(viol)
                } else {
                    ReflexError::NonFiniteCommand(viol)
                });
            }
        }
        Ok(())
    }

    /// Position limits: a joint beyond its limit that is moving (or commanded) further out.
    fn check_position(&self, q: &JointVec, outward_speed: &JointVec) -> Result<(), ReflexError> {
        let l = self.limits();
        for i in 0..NJ {
            let out = (q[i] > l.q_max[i] && outward_speed[i] > 0.0)
                || (q[i] < l.q_min[i] && outward_speed[i] < 0.0);
            if out {
                return Err(ReflexError::JointPositionLimitsViolation(LimitViolation {
                    joint: i + 1,
                    kind: LimitKind::Position,
                    value: q[i],
                    lower: l.q_min[i],
                    upper: l.q_max[i],
                }));
            }
        }
        Ok(())
    }

    /// The robot's side of one tick: checks the command, runs the internal controller. Returns
    /// the motor torque and libfranka's `tau_J_d` (motor torque without gravity).
    fn control(
        &mut self,
        command: &Command,
        q: &JointVec,
        dq: &JointVec,
        g: &JointVec,
    ) -> Result<(JointVec, JointVec), ReflexError> {
        if self.internal.mode == RobotMode::Reflex {
            let t = self.hold_torque(&self.internal.q_d, q, dq);
            return Ok((t, t - g));
        }
        match command {
            Command::Idle => {
                if self.internal.mode != RobotMode::Idle {
                    self.internal.mode = RobotMode::Idle;
                    self.internal.interface = Interface::None;
                    self.hold_here(q);
                }
                let t = self.hold_torque(&self.internal.q_d, q, dq);
                Ok((t, t - g))
            }
            Command::Velocity(dq_c) => {
                use ReflexError as E;
                self.check(
                    LimitKind::Velocity,
                    dq_c,
                    E::JointMotionGeneratorVelocityLimitsViolation,
                )?;
                let continuing = self.internal.interface == Interface::Velocity;
                // A new motion starts from the measured velocity with zero acceleration.
                let dq_prev = if continuing { self.internal.dq_d } else { *dq };
                let ddq = (dq_c - dq_prev) / DT;
                self.check(
                    LimitKind::Acceleration,
                    &ddq,
                    E::JointMotionGeneratorVelocityDiscontinuity,
                )?;
                if continuing {
                    let jerk = (ddq - self.internal.ddq_d) / DT;
                    self.check(
                        LimitKind::Jerk,
                        &jerk,
                        E::JointMotionGeneratorAccelerationDiscontinuity,
                    )?;
                }
                // At the start of a motion the difference from the measured (noisy) velocity
                // is only checked; the motion generator starts with zero acceleration.
                let ddq = if continuing { ddq } else { JointVec::zeros() };
                self.check_position(q, dq_c)?;
                if !continuing {
                    self.internal.q_d = *q;
                }
                self.internal.mode = RobotMode::Move;
                self.internal.interface = Interface::Velocity;
                self.internal.q_d += dq_c * DT;
                self.internal.dq_d = *dq_c;
                self.internal.ddq_d = ddq;
                let qd = self.internal.q_d;
                let law = velocity_interface_torque(
                    &self.config.controller,
                    &self.panda,
                    q,
                    dq,
                    &qd,
                    dq_c,
                    &ddq,
                );
                let tau = JointVec::from_fn(|i, _| law[i] + g[i]);
                let tau = self.clamp_tau(&tau);
                Ok((tau, tau - g))
            }
            Command::Torque(tau_c) => {
                use ReflexError as E;
                if let Some(i) = tau_c.iter().position(|x| !x.is_finite()) {
                    let (lower, upper) = self.limits().range(LimitKind::Torque, i);
                    return Err(E::NonFiniteCommand(LimitViolation {
                        joint: i + 1,
                        kind: LimitKind::Torque,
                        value: tau_c[i],
                        lower,
                        upper,
                    }));
                }
                let tau = tau_c + g;
                self.check(LimitKind::Torque, &tau, E::TauJRangeViolation)?;
                if self.internal.interface == Interface::Torque {
                    let rate = (tau_c - self.internal.tau_c) / DT;
                    self.check(
                        LimitKind::TorqueRate,
                        &rate,
                        E::ControllerTorqueDiscontinuity,
                    )?;
                }
                self.check_position(q, dq)?;
                self.internal.mode = RobotMode::Move;
                self.internal.interface = Interface::Torque;
                self.internal.tau_c = *tau_c;
                self.internal.q_d = *q;
                self.internal.dq_d = *dq;
                self.internal.ddq_d = JointVec::zeros();
                Ok((tau, *tau_c))
            }
        }
    }

    /// Ground truth and measurements at the end of a tick. Sensor draw order: q (7), q̇ (7),
    /// τ_J (7), τ_ext (7).
    fn finish_tick(&mut self, tick: u64, tau_motor: &JointVec, tau_j_d: &JointVec) {
        let p = &self.plant;
        let inputs = Inputs {
            tau_motor: *tau_motor,
            pushes: &self.config.pushes,
            guides: &self.config.guides,
            load: self.load_wrench(),
        };
        let time = tick as f64 * DT;
        let ev = p.eval(&self.panda, &p.q, &p.dq, &p.stuck, &inputs, time);
        self.truth = Truth {
            q: p.q,
            dq: p.dq,
            ddq: ev.ddq,
            tau_fric: ev.tau_fric,
            tau_motor: *tau_motor,
            tau_ext: ev.tau_ext,
            wrench: ev.wrench,
            stuck: p.stuck,
            breakaway: JointVec::from(p.breakaway),
        };
        let s = &self.config.sensors;
        let rng = &mut self.rng;
        let mut q = JointVec::zeros();
        for i in 0..NJ {
            let x = p.q[i] + s.q_noise * rng.normal();
            q[i] = if s.q_resolution > 0.0 {
                (x / s.q_resolution).round() * s.q_resolution
            } else {
                x
            };
        }
        let dq = JointVec::from_fn(|i, _| p.dq[i] + s.dq_noise * rng.normal());
        let tau_j =
            JointVec::from_fn(|i, _| tau_motor[i] - ev.tau_fric[i] + s.tau_j_noise * rng.normal());
        let tau_ext_hat = JointVec::from_fn(|i, _| ev.tau_ext[i] + s.tau_ext_noise * rng.normal());
        self.state = RobotState {
            tick,
            time,
            q,
            dq,
            tau_j,
            tau_ext_hat,
            q_d: self.internal.q_d,
            dq_d: self.internal.dq_d,
            ddq_d: self.internal.ddq_d,
            tau_j_d: *tau_j_d,
            mode: self.internal.mode,
            error: self.internal.error,
        };
    }
}
