//! Helpers shared by the planner's integration tests.
#![allow(dead_code)]

use unstuck_model::{JointVec, Limits, NJ};
use unstuck_planner::{JointState, PlanningLimits};
use unstuck_trajectory::Plan;

pub const Q_HOME: [f64; NJ] = [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0];

pub fn panda() -> Limits {
    Limits::panda()
}

/// Evaluates the plan every 1 ms from `t_k` to the end (and at each knot) and returns the
/// largest ratio |value| / limit found for each kind (q as distance outside the box, ≤ 0 inside).
pub fn worst_sampled(p: &Plan, lim: &PlanningLimits) -> [f64; 4] {
    let mut worst = [f64::NEG_INFINITY; 4];
    let mut ts: Vec<f64> = (0..=unstuck_trajectory::HORIZON)
        .map(|j| p.knot_time(j))
        .collect();
    let mut t = p.t_k;
    while t <= p.end_time() {
        ts.push(t);
        t += 1e-3;
    }
    for t in ts {
        let s = p.sample(t);
        for i in 0..NJ {
            let out = (lim.q_min[i] - s.q[i]).max(s.q[i] - lim.q_max[i]);
            worst[0] = worst[0].max(out);
            worst[1] = worst[1].max(s.dq[i].abs() / lim.dq_max[i]);
            worst[2] = worst[2].max(s.ddq[i].abs() / lim.ddq_max[i]);
            worst[3] = worst[3].max(s.jerk[i].abs() / lim.jerk_max[i]);
        }
    }
    worst
}

pub fn assert_within(p: &Plan, lim: &PlanningLimits) {
    let w = worst_sampled(p, lim);
    assert!(w[0] <= 0.0, "position outside by {}", w[0]);
    assert!(w[1] <= 1.0, "velocity ratio {}", w[1]);
    assert!(w[2] <= 1.0, "acceleration ratio {}", w[2]);
    assert!(w[3] <= 1.0, "jerk ratio {}", w[3]);
    lim.check_plan(p).expect("control points inside");
}

pub fn terminal_error(p: &Plan, q_f: &[f64; NJ]) -> f64 {
    let h = unstuck_trajectory::HORIZON;
    (0..NJ)
        .map(|i| {
            (p.q[i][h] - q_f[i])
                .abs()
                .max(p.dq[i][h].abs())
                .max(p.ddq[i][h].abs())
        })
        .fold(0.0, f64::max)
}

pub fn rest(q: [f64; NJ]) -> JointState {
    JointState::at_rest(q)
}

/// What the shaper does with plans, for a simulator loop: a new plan waits until its
/// deployment time `t_k`, and the velocity command is the plan in force's average velocity over
/// the 1 ms step (the robot integrates it into its desired position, so that follows the plan's
/// positions exactly); zero before the first plan.
#[derive(Debug, Default)]
pub struct Follower {
    active: Option<Plan>,
    pending: Option<Plan>,
}

impl Follower {
    /// A new plan, deployed at its `t_k`.
    pub fn offer(&mut self, p: Plan) {
        self.pending = Some(p);
    }

    /// Whether a plan is in force.
    pub fn following(&self) -> bool {
        self.active.is_some()
    }

    /// What the planner is given of the simulator's state `s`: its positions, its velocities
    /// once a plan is in force (zero before, the arm at rest), no acceleration.
    pub fn measured(&self, s: &unstuck_sim::RobotState) -> JointState {
        JointState {
            q: s.q.into(),
            dq: if self.following() {
                s.dq.into()
            } else {
                [0.0; NJ]
            },
            ddq: [0.0; NJ],
        }
    }

    /// The velocity command for the step from `t` to `t + dt` (a pending plan due by `t` takes
    /// over first).
    pub fn command(&mut self, t: f64, dt: f64) -> JointVec {
        if let Some(p) = self.pending {
            if t + 1e-9 >= p.t_k {
                self.active = Some(p);
                self.pending = None;
            }
        }
        match &self.active {
            Some(p) => {
                let (a, b) = (p.sample(t), p.sample(t + dt));
                JointVec::from_fn(|i, _| (b.q[i] - a.q[i]) / dt)
            }
            None => JointVec::zeros(),
        }
    }
}
