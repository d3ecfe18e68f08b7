//! The friction estimate of eq. (24), ARCHITECTURE §7:
//!
//! τ̂_fric = τ_applied − (M(q) q̈ + C(q, q̇) q̇ + g(q)),   τ_applied = τ_d + g_robot + τ̂_ext,
//!
//! with the sign of the simulator's `Truth::tau_fric` (M q̈ + C q̇ + g + τ_f = τ_motor + τ_ext):
//! positive friction opposes positive velocity. `state.tau_d + state.gravity` is the motor
//! torque the robot applied during the step that produced the state (the torque command, or the
//! internal controller's output, plus its gravity compensation), and `state.tau_ext_hat` the
//! external torque the environment applies to the joints.
//!
//! q, q̇, q̈ come from a centred Savitzky–Golay cubic fit over the measured positions of ticks
//! k − m … k + m ([`crate::savgol`]); the torques are taken at the same centre tick (raw) or
//! through the same window ([`TorqueFilter`]). So the estimate for tick k − m exists when state
//! k has arrived, and [`FrictionMsg::tick`] is the tick the estimate is *for*.

use unstuck_model::{ArmModel, JointVec};
use unstuck_msgs::{FrictionMsg, StateMsg, NJ, TICK};

use crate::config::TorqueFilter;
use crate::savgol::{SavitzkyGolay, MAX_WINDOW};

/// Ring capacity (samples); at least [`MAX_WINDOW`].
const RING: usize = 128;
const _: () = assert!(RING >= MAX_WINDOW);

/// One estimate, with the robot mode of its (centre) tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// The message to publish.
    pub msg: FrictionMsg,
    /// `state.robot_mode` at the estimate's tick.
    pub robot_mode: u32,
}

/// The sliding-window friction estimator. Fixed-size; [`FrictionEstimator::push`] does not
/// allocate.
#[derive(Debug, Clone)]
pub struct FrictionEstimator {
    panda: ArmModel,
    sg: SavitzkyGolay,
    torque_filter: TorqueFilter,
    q: [[f64; NJ]; RING],
    tau: [[f64; NJ]; RING],
    mode: [u32; RING],
    /// Consecutive ticks in the ring, ending at `last`.
    filled: usize,
    last: Option<u64>,
    gaps: u64,
    scratch: [f64; MAX_WINDOW],
}

impl FrictionEstimator {
    /// An estimator with half-width `window` (ticks).
    pub fn new(
        panda: ArmModel,
        window: usize,
        torque_filter: TorqueFilter,
    ) -> Result<Self, String> {
        let sg = SavitzkyGolay::new(window).map_err(|e| format!("window: {e}"))?;
        Ok(FrictionEstimator {
            panda,
            sg,
            torque_filter,
            q: [[0.0; NJ]; RING],
            tau: [[0.0; NJ]; RING],
            mode: [0; RING],
            filled: 0,
            last: None,
            gaps: 0,
            scratch: [0.0; MAX_WINDOW],
        })
    }

    /// The half-width m: the delay of the estimate (ticks).
    pub fn delay(&self) -> usize {
        self.sg.half_width()
    }

    /// Tick discontinuities seen (each one restarts the filter).
    pub fn gaps(&self) -> u64 {
        self.gaps
    }

    /// Whether the window is full (estimates are produced).
    pub fn is_filled(&self) -> bool {
        self.filled >= self.sg.len()
    }

    /// Forgets the window (the next state starts filling it again); not counted as a gap.
    pub fn reset(&mut self) {
        self.filled = 0;
        self.last = None;
    }

    /// Takes the next state (already validated, ticks increasing) and returns the estimate for
    /// tick `state.tick − m` once 2m + 1 consecutive ticks are in the window. A tick that does
    /// not follow the previous one (states lost) counts a gap and restarts the window.
    pub fn push(&mut self, s: &StateMsg) -> Option<Estimate> {
        if let Some(last) = self.last {
            if s.tick != last.wrapping_add(1) {
                self.gaps += 1;
                self.filled = 0;
            }
        }
        self.last = Some(s.tick);
        let slot = (s.tick % RING as u64) as usize;
        self.q[slot] = s.q;
        for i in 0..NJ {
            self.tau[slot][i] = s.tau_d[i] + s.gravity[i] + s.tau_ext_hat[i];
        }
        self.mode[slot] = s.robot_mode;
        self.filled = (self.filled + 1).min(RING);
        if !self.is_filled() {
            return None;
        }
        Some(self.estimate(s.tick))
    }

    fn estimate(&mut self, newest: u64) -> Estimate {
        let m = self.sg.half_width() as u64;
        let n = self.sg.len();
        let centre = newest - m;
        let first = newest - 2 * m;
        let slot = |k: u64| (k % RING as u64) as usize;
        let mut q = JointVec::zeros();
        let mut dq = JointVec::zeros();
        let mut ddq = JointVec::zeros();
        let mut tau = JointVec::zeros();
        for i in 0..NJ {
            for j in 0..n {
                self.scratch[j] = self.q[slot(first + j as u64)][i];
            }
            let (v, d1, d2) = self.sg.apply(&self.scratch[..n], TICK);
            q[i] = v;
            dq[i] = d1;
            ddq[i] = d2;
            tau[i] = match self.torque_filter {
                TorqueFilter::Raw => self.tau[slot(centre)][i],
                TorqueFilter::Savgol => {
                    for j in 0..n {
                        self.scratch[j] = self.tau[slot(first + j as u64)][i];
                    }
                    self.sg.apply(&self.scratch[..n], TICK).0
                }
            };
        }
        // M(q) q̈ + C(q, q̇) q̇ + g(q) in one RNEA pass.
        let model = self.panda.inverse_dynamics(&q, &dq, &ddq);
        let fric = tau - model;
        Estimate {
            msg: FrictionMsg {
                tick: centre,
                tau_fric: fric.into(),
                dq: dq.into(),
                ddq: ddq.into(),
            },
            robot_mode: self.mode[slot(centre)],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use unstuck_testkit::build;

    /// A state on a known trajectory whose torques follow the model exactly plus a friction f:
    /// τ_d + g + τ_ext = M q̈ + C q̇ + g + f.
    fn state_on(panda: &ArmModel, tick: u64, friction: &JointVec) -> StateMsg {
        let t = tick as f64 * TICK;
        let mut q = JointVec::from([0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0]);
        let mut dq = JointVec::zeros();
        let mut ddq = JointVec::zeros();
        for i in 0..NJ {
            // A cubic in time per joint: exact for the filter.
            let (a, b, c) = (0.2 + 0.05 * i as f64, -0.3, 0.4);
            q[i] += a * t + b * t * t + c * t * t * t;
            dq[i] = a + 2.0 * b * t + 3.0 * c * t * t;
            ddq[i] = 2.0 * b + 6.0 * c * t;
        }
        let tau = panda.inverse_dynamics(&q, &dq, &ddq) + friction;
        let g = panda.gravity(&q);
        // Split the applied torque between motor and external parts: only the sum matters.
        let ext = JointVec::from_element(0.25);
        build::state(tick)
            .q(q.into())
            .gravity(g.into())
            .tau_ext_hat(ext.into())
            .tau_d((tau - g - ext).into())
            .build()
    }

    #[test]
    fn recovers_the_friction_of_an_exact_trajectory() {
        let panda = ArmModel::panda().expect("model");
        let f = JointVec::from([0.3, -0.2, 0.1, 0.5, -0.4, 0.05, 0.2]);
        for filter in [TorqueFilter::Raw, TorqueFilter::Savgol] {
            let mut est = FrictionEstimator::new(panda.clone(), 10, filter).expect("estimator");
            let mut last = None;
            for k in 0..100 {
                let e = est.push(&state_on(&panda, k, &f));
                assert_eq!(e.is_some(), k >= 20, "tick {k}");
                if let Some(e) = e {
                    assert_eq!(e.msg.tick, k - 10);
                    last = Some(e.msg);
                }
            }
            let e = last.expect("estimates");
            let t = e.tick as f64 * TICK;
            for i in 0..NJ {
                assert!(
                    (e.tau_fric[i] - f[i]).abs() < 1e-6,
                    "{filter:?} joint {i}: {e:?}"
                );
                let dq = 0.2 + 0.05 * i as f64 - 0.6 * t + 1.2 * t * t;
                assert!((e.dq[i] - dq).abs() < 1e-9, "q̇ {i}");
                assert!((e.ddq[i] - (-0.6 + 2.4 * t)).abs() < 1e-6, "q̈ {i}");
            }
        }
    }

    #[test]
    fn a_gap_restarts_the_window() {
        let panda = ArmModel::panda().expect("model");
        let f = JointVec::zeros();
        let mut est = FrictionEstimator::new(panda.clone(), 3, TorqueFilter::Raw).expect("est");
        for k in 0..7 {
            let e = est.push(&state_on(&panda, k, &f));
            assert_eq!(e.is_some(), k == 6);
        }
        // Ticks 7..9 lost.
        for k in 10..16 {
            assert!(est.push(&state_on(&panda, k, &f)).is_none(), "tick {k}");
        }
        assert_eq!(est.gaps(), 1);
        let e = est.push(&state_on(&panda, 16, &f)).expect("refilled");
        assert_eq!(e.msg.tick, 13);
        est.reset();
        assert!(est.push(&state_on(&panda, 40, &f)).is_none());
        assert_eq!(est.gaps(), 1);
    }
}
