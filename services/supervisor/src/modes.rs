//! Algorithm 1, line 1: is a person interacting with the robot? From the person's torque τ_h
//! (the sensed external torque less its offset, [`crate::offset`]; thresholds with hysteresis
//! and dwell times) and the joint velocity, or an operator's request (ARCHITECTURE §6.1).

use unstuck_msgs::{Mode, ModeEvent, ModeReason, NJ, TICK};

use crate::SupervisorConfig;

/// The mode state machine.
///
/// - Trajectory → admittance when some |τ_h,i| > `enter_threshold[i]` at every state for
///   `enter_dwell` (measured in state ticks from the first one above).
/// - Admittance → trajectory when the arm is released: every |τ_h,i| < `exit_threshold[i]`
///   **and** every |q̇ᵢ| < `exit_velocity[i]` (at rest), for `exit_dwell`. A person guiding
///   the arm gently pulls with less than the exit threshold but moves it, so it stays.
/// - An operator's request switches at the next tick. A requested admittance is *latched*: the
///   torque-based exit is off until the operator asks for trajectory again (otherwise an
///   operator who has not touched the arm yet would be thrown out after `exit_dwell`). A
///   requested trajectory re-arms the detection from scratch (if a person still pushes, the
///   mode switches back after `enter_dwell`).
#[derive(Debug, Clone)]
pub struct ModeMachine {
    enter: [f64; NJ],
    exit: [f64; NJ],
    exit_velocity: [f64; NJ],
    enter_dwell: f64,
    exit_dwell: f64,
    mode: Mode,
    since: Option<u64>,
    latched: bool,
    pending: Option<Mode>,
    switches: u64,
}

impl ModeMachine {
    /// Starts in trajectory mode.
    pub fn new(c: &SupervisorConfig) -> Self {
        ModeMachine {
            enter: c.enter_threshold,
            exit: c.exit_threshold,
            exit_velocity: c.exit_velocity,
            enter_dwell: c.enter_dwell,
            exit_dwell: c.exit_dwell,
            mode: Mode::Trajectory,
            since: None,
            latched: false,
            pending: None,
            switches: 0,
        }
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Switches so far.
    pub fn switches(&self) -> u64 {
        self.switches
    }

    /// An operator's request, applied at the next [`ModeMachine::update`].
    pub fn request(&mut self, mode: Mode) {
        self.pending = Some(mode);
    }

    /// Whether the exit's torque and velocity conditions hold (the arm looks released), whatever
    /// the mode: the dwell is counted by [`ModeMachine::update`].
    pub fn quiet(&self, tau_ext: &[f64; NJ], dq: &[f64; NJ]) -> bool {
        (0..NJ).all(|i| tau_ext[i].abs() < self.exit[i] && dq[i].abs() < self.exit_velocity[i])
    }

    /// Updates the mode from state `tick`'s person's torque `tau_ext` (τ_h) and joint velocity
    /// `dq`; returns the event of a switch (the new mode takes effect with the command of
    /// `tick`).
    pub fn update(&mut self, tick: u64, tau_ext: &[f64; NJ], dq: &[f64; NJ]) -> Option<ModeEvent> {
        let tau_max = tau_ext.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        if let Some(m) = self.pending.take() {
            self.latched = m == Mode::Admittance;
            self.since = None;
            if m != self.mode {
                return Some(self.switch(tick, m, ModeReason::OperatorRequest, tau_max));
            }
            return None;
        }
        let condition = match self.mode {
            Mode::Trajectory => (0..NJ).any(|i| tau_ext[i].abs() > self.enter[i]),
            Mode::Admittance => !self.latched && self.quiet(tau_ext, dq),
        };
        if !condition {
            self.since = None;
            return None;
        }
        let start = *self.since.get_or_insert(tick);
        let dwell = match self.mode {
            Mode::Trajectory => self.enter_dwell,
            Mode::Admittance => self.exit_dwell,
        };
        if tick.saturating_sub(start) as f64 * TICK >= dwell - 1e-9 {
            let to = match self.mode {
                Mode::Trajectory => Mode::Admittance,
                Mode::Admittance => Mode::Trajectory,
            };
            self.since = None;
            return Some(self.switch(tick, to, ModeReason::ExternalTorque, tau_max));
        }
        None
    }

    fn switch(&mut self, tick: u64, to: Mode, reason: ModeReason, tau_max: f64) -> ModeEvent {
        let previous = self.mode;
        self.mode = to;
        self.switches += 1;
        ModeEvent {
            tick,
            mode: to as u32,
            previous: previous as u32,
            reason: reason as u32,
            reserved: 0,
            tau_ext_max: tau_max,
            switches: self.switches,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const REST: [f64; NJ] = [0.0; NJ];

    /// The thresholds these tests are written for (not the defaults, which may move).
    fn config() -> SupervisorConfig {
        SupervisorConfig {
            enter_threshold: [4.0, 4.0, 4.0, 4.0, 2.0, 2.0, 2.0],
            exit_threshold: [2.0, 2.0, 2.0, 2.0, 1.0, 1.0, 1.0],
            exit_velocity: [0.01; NJ],
            enter_dwell: 0.02,
            exit_dwell: 0.3,
            ..SupervisorConfig::default()
        }
    }

    fn machine() -> ModeMachine {
        ModeMachine::new(&config())
    }

    fn push(j: usize, tau: f64) -> [f64; NJ] {
        let mut t = [0.0; NJ];
        t[j] = tau;
        t
    }

    #[test]
    fn enters_after_the_dwell_and_leaves_with_hysteresis() {
        let mut m = machine();
        // Short spikes above the threshold never switch.
        for k in 0..100u64 {
            let tau = if k % 10 < 5 { 6.0 } else { 0.0 };
            assert!(m.update(k, &push(1, tau), &REST).is_none(), "tick {k}");
        }
        // 20 ms continuously above on joint 2 (threshold 4 Nm): switch at the 21st state.
        for k in 100..120u64 {
            assert!(m.update(k, &push(1, 4.5), &REST).is_none(), "tick {k}");
        }
        let e = m.update(120, &push(1, -4.5), &REST).expect("switch");
        assert_eq!((e.tick, e.mode, e.previous), (120, 1, 0));
        assert_eq!(e.reason, ModeReason::ExternalTorque as u32);
        assert_eq!((e.tau_ext_max, e.switches), (4.5, 1));
        assert_eq!(m.mode(), Mode::Admittance);
        // Between the thresholds (2 < 3 < 4 Nm): stays in admittance however long.
        for k in 121..1000u64 {
            assert!(m.update(k, &push(1, 3.0), &REST).is_none());
        }
        // Below the exit threshold for 0.3 s, interrupted once: the dwell restarts.
        for k in 1000..1200u64 {
            assert!(m.update(k, &push(1, 1.0), &REST).is_none());
        }
        assert!(m.update(1200, &push(1, 2.5), &REST).is_none());
        for k in 1201..1501u64 {
            assert!(m.update(k, &push(1, 1.0), &REST).is_none(), "tick {k}");
        }
        let e = m.update(1501, &push(1, 1.0), &REST).expect("leave");
        assert_eq!((e.mode, e.previous, e.switches), (0, 1, 2));
        // Wrist threshold is 2 Nm.
        for k in 2000..2020u64 {
            assert!(m.update(k, &push(6, 2.1), &REST).is_none());
        }
        assert!(m.update(2020, &push(6, 2.1), &REST).is_some());
    }

    #[test]
    fn operator_requests_switch_at_once_and_latch_admittance() {
        let mut m = machine();
        m.request(Mode::Trajectory);
        assert!(m.update(0, &[0.0; NJ], &REST).is_none(), "already there");
        m.request(Mode::Admittance);
        let e = m.update(1, &[0.0; NJ], &REST).expect("switch");
        assert_eq!((e.mode, e.reason), (1, ModeReason::OperatorRequest as u32));
        for k in 2..2000u64 {
            assert!(
                m.update(k, &[0.0; NJ], &REST).is_none(),
                "latched: no torque exit"
            );
        }
        m.request(Mode::Trajectory);
        let e = m.update(2000, &push(0, 10.0), &REST).expect("back");
        assert_eq!(e.mode, 0);
        // A person still pushing: back to admittance after the dwell.
        for k in 2001..2021u64 {
            assert!(m.update(k, &push(0, 10.0), &REST).is_none());
        }
        assert_eq!(
            m.update(2021, &push(0, 10.0), &REST)
                .expect("re-enter")
                .mode,
            1
        );
        // Torque-entered admittance is not latched.
        for k in 2022..2322u64 {
            assert!(m.update(k, &[0.0; NJ], &REST).is_none());
        }
        assert!(m.update(2322, &[0.0; NJ], &REST).is_some());
    }

    #[test]
    fn a_gently_guided_arm_stays_and_a_released_one_is_handed_back() {
        let mut m = machine();
        for k in 0..=20u64 {
            m.update(k, &push(0, 5.0), &REST);
        }
        assert_eq!(m.mode(), Mode::Admittance);
        // A gentle hand: 0.5 Nm, well under the exit threshold, but the arm moves at
        // 0.05 rad/s on joint 3: no exit however long.
        let moving = {
            let mut v = REST;
            v[2] = 0.05;
            v
        };
        for k in 21..3000u64 {
            assert!(m.update(k, &push(0, 0.5), &moving).is_none(), "tick {k}");
        }
        // A turn of the stroke: at rest for 0.2 s (under the dwell), then on again.
        for k in 3000..3200u64 {
            assert!(m.update(k, &push(0, 0.5), &REST).is_none(), "tick {k}");
        }
        assert!(m.update(3200, &push(0, 0.5), &moving).is_none());
        // Released: quiet torque and at rest for the dwell.
        assert!(!m.quiet(&push(0, 0.5), &moving));
        assert!(m.quiet(&push(0, 0.5), &REST));
        for k in 3201..3501u64 {
            assert!(m.update(k, &push(0, 0.2), &REST).is_none(), "tick {k}");
        }
        let e = m.update(3501, &push(0, 0.2), &REST).expect("released");
        assert_eq!((e.mode, e.switches), (Mode::Trajectory as u32, 2));
    }
}
