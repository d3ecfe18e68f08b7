//! The run summary (DESIGN §4): accumulated tick by tick from the measured robot state, printed
//! for people and written as JSON with the contract's field names.

use serde::Serialize;
use unstuck_model::{JointVec, Limits, Panda, NJ};

/// Velocity below which a joint counts as still for the stiction exposure (rad/s).
pub const STILL_VELOCITY: f64 = 0.01;

/// The JSON summary of one run.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub scenario: String,
    pub status: String,
    pub final_q: [f64; NJ],
    pub goal_q: [f64; NJ],
    /// Eq. (23): distance of the final end-effector position from the goal's (mm).
    pub final_position_error_mm: f64,
    pub final_orientation_error_deg: f64,
    pub max_abs_dq: [f64; NJ],
    pub limit_violations: u64,
    /// Per joint: the fraction of ticks in [0.1 T_F, 0.9 T_F] with |q̇ᵢ| < 0.01 rad/s.
    pub stiction_exposure: [f64; NJ],
    pub deadline_misses: u64,
    pub ticks: u64,
    pub mode_switches: u64,
    /// Simulated seconds.
    pub simulated_s: f64,
}

/// Accumulates a [`Summary`] from each tick's measured state.
#[derive(Debug, Clone)]
pub struct SummaryBuilder {
    limits: Limits,
    tf: f64,
    max_abs_dq: [f64; NJ],
    still: [u64; NJ],
    interior: u64,
    limit_violations: u64,
    ticks: u64,
    last_q: JointVec,
    last_t: f64,
}

impl SummaryBuilder {
    /// Starts a summary for a motion with final time `tf`.
    pub fn new(limits: Limits, tf: f64, q0: JointVec) -> Self {
        SummaryBuilder {
            limits,
            tf,
            max_abs_dq: [0.0; NJ],
            still: [0; NJ],
            interior: 0,
            limit_violations: 0,
            ticks: 0,
            last_q: q0,
            last_t: 0.0,
        }
    }

    /// Adds one tick's measured joint positions and velocities at time `t` (s).
    pub fn tick(&mut self, t: f64, q: &JointVec, dq: &JointVec) {
        self.ticks += 1;
        for i in 0..NJ {
            self.max_abs_dq[i] = self.max_abs_dq[i].max(dq[i].abs());
        }
        if self.limits.check_q(q).is_err() || self.limits.check_dq(dq).is_err() {
            self.limit_violations += 1;
        }
        if t >= 0.1 * self.tf && t <= 0.9 * self.tf {
            self.interior += 1;
            for i in 0..NJ {
                if dq[i].abs() < STILL_VELOCITY {
                    self.still[i] += 1;
                }
            }
        }
        self.last_q = *q;
        self.last_t = t;
    }

    /// The summary, with the end-effector errors of the last measured q against `goal`.
    pub fn finish(&self, panda: &Panda, scenario: &str, status: &str, goal: &JointVec) -> Summary {
        let reached = panda.ee_pose(&self.last_q);
        let target = panda.ee_pose(goal);
        let pos_err = (reached.translation.vector - target.translation.vector).norm();
        let rot_err = (target.rotation * reached.rotation.inverse()).angle();
        let exposure = std::array::from_fn(|i| {
            if self.interior == 0 {
                0.0
            } else {
                self.still[i] as f64 / self.interior as f64
            }
        });
        Summary {
            scenario: scenario.to_string(),
            status: status.to_string(),
            final_q: self.last_q.into(),
            goal_q: (*goal).into(),
            final_position_error_mm: pos_err * 1e3,
            final_orientation_error_deg: rot_err.to_degrees(),
            max_abs_dq: self.max_abs_dq,
            limit_violations: self.limit_violations,
            stiction_exposure: exposure,
            deadline_misses: 0,
            ticks: self.ticks,
            mode_switches: 0,
            simulated_s: self.last_t,
        }
    }
}

impl Summary {
    /// Prints the summary for people.
    pub fn print_human(&self) {
        let row = |v: &[f64; NJ], scale: f64| {
            v.iter()
                .map(|x| format!("{:>8.3}", x * scale))
                .collect::<Vec<_>>()
                .join(" ")
        };
        println!("scenario      {}", self.scenario);
        println!("status        {}", self.status);
        println!(
            "ticks         {} ({:.3} s simulated)",
            self.ticks, self.simulated_s
        );
        println!("final q       {} rad", row(&self.final_q, 1.0));
        println!("goal q        {} rad", row(&self.goal_q, 1.0));
        println!(
            "final error   {:.3} mm, {:.3} deg (end effector, eq. 23)",
            self.final_position_error_mm, self.final_orientation_error_deg
        );
        println!("max |dq|      {} rad/s", row(&self.max_abs_dq, 1.0));
        println!(
            "still (%)     {}   (|dq| < {STILL_VELOCITY} rad/s in [0.1, 0.9] T_F)",
            row(&self.stiction_exposure, 100.0)
        );
        println!(
            "limit violations {}   deadline misses {}   mode switches {}",
            self.limit_violations, self.deadline_misses, self.mode_switches
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exposure_counts_only_the_interior() {
        let p = Panda::from_embedded().expect("urdf");
        let q = JointVec::from_column_slice(&[0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0]);
        let mut b = SummaryBuilder::new(*p.limits(), 1.0, q);
        for k in 0..=1000 {
            let t = k as f64 * 1e-3;
            // Joint 1 moves only inside the interior's first half; joint 2 always moves.
            let mut dq = JointVec::zeros();
            dq[0] = if t < 0.5 { 0.1 } else { 0.0 };
            dq[1] = 0.2;
            b.tick(t, &q, &dq);
        }
        let s = b.finish(&p, "t", "ok", &q);
        assert!(
            (s.stiction_exposure[0] - 0.5).abs() < 0.01,
            "{}",
            s.stiction_exposure[0]
        );
        assert_eq!(s.stiction_exposure[1], 0.0);
        assert_eq!(s.stiction_exposure[2], 1.0);
        assert!(s.final_position_error_mm < 1e-9);
        assert_eq!(s.ticks, 1001);
        assert_eq!(s.max_abs_dq[1], 0.2);
    }
}
