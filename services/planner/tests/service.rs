//! The planner service over iceoryx2, in-process: `service::run` on a thread, and the test as a
//! lockstep bridge whose robot is a perfect integrator of the plans (it follows the plan in force
//! exactly, switching at each plan's deploy tick). Nothing else answers. Shows: goals answered
//! before any state (Pending) and rejected with a reason, a replan every metaperiod with the right
//! deploy ticks, an acknowledgement of every state, KeptPrevious on an infeasible replan, and
//! suspension / fresh restart on mode events. Bad states are dropped without an answer.

#![allow(clippy::needless_range_loop)]

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use unstuck_msgs::{
    GoalStatus, Mode, ModeEvent, ModeReason, PlanMsg, PlanStatus, PlannerState, PlannerStatus,
    StateMsg, NJ, NO_TICK, TICK,
};
use unstuck_planner::{service, PlannerConfig};
use unstuck_runtime::{ClockSetting, Ipc, StackSection};
use unstuck_testkit::build;
use unstuck_trajectory::Plan;

const Q0: [f64; NJ] = [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0];
const WHOLE_TEST: Duration = Duration::from_secs(240);

/// An operator's switch to `mode` at `tick`, the `switches`-th.
fn mode_event(tick: u64, mode: Mode, switches: u64) -> ModeEvent {
    build::mode_event(tick)
        .to(mode)
        .reason(ModeReason::OperatorRequest)
        .switches(switches)
        .build()
}

struct Bridge {
    states: unstuck_runtime::Publisher<StateMsg>,
    modes: unstuck_runtime::Publisher<ModeEvent>,
    plans: unstuck_runtime::Subscriber<PlanMsg>,
    status: unstuck_runtime::Subscriber<PlannerStatus>,
    start: Instant,
}

impl Bridge {
    /// Waits for a status answering `tick` (or any status when `tick` is None); returns every
    /// status received meanwhile, in order.
    fn wait_status(&self, tick: Option<u64>) -> Vec<PlannerStatus> {
        let mut got = Vec::new();
        loop {
            while let Some(s) = self.status.receive().expect("receive") {
                got.push(s);
            }
            let done = match tick {
                None => !got.is_empty(),
                Some(k) => got.iter().any(|s| s.tick != NO_TICK && s.tick >= k),
            };
            if done {
                return got;
            }
            assert!(
                self.start.elapsed() < WHOLE_TEST,
                "no planner status for tick {tick:?}"
            );
            self.status
                .wait(Duration::from_millis(50))
                .expect("wait status");
        }
    }

    fn drain_plans(&self) -> Vec<PlanMsg> {
        let mut v = Vec::new();
        while let Some(p) = self.plans.receive().expect("receive plan") {
            v.push(p);
        }
        v
    }
}

#[test]
fn lockstep_replans_acks_keeps_previous_and_suspends() {
    let ns = unstuck_testkit::namespace("svc");
    let stack = StackSection {
        namespace: ns.clone(),
        clock: ClockSetting::Lockstep,
        ..Default::default()
    };
    let cfg = PlannerConfig::default();
    let (delay_ticks, mp_ticks) = (cfg.delay_ticks() as u64, cfg.metaperiod_ticks() as u64);

    // The bridge's ports exist before the planner starts, so its first status reaches them.
    let ipc = Ipc::new("fakebridge", &ns).expect("node");
    let bridge = Bridge {
        states: ipc.publisher().expect("state"),
        modes: ipc.publisher().expect("mode"),
        plans: ipc.subscriber().expect("plan"),
        status: ipc.subscriber().expect("status"),
        start: Instant::now(),
    };
    let goals = ipc.goal_client().expect("goal client");

    let stop = Arc::new(AtomicBool::new(false));
    let planner = {
        let (stop, stack, ns) = (stop.clone(), stack.clone(), ns.clone());
        std::thread::spawn(move || {
            let ipc = Ipc::new("planner", &ns).expect("planner node");
            service::run(&ipc, &stack, &cfg, &stop)
        })
    };

    // Announcement before any state.
    let first = bridge.wait_status(None);
    assert_eq!(first[0].tick, NO_TICK);
    assert_eq!(first[0].planner_state().unwrap(), PlannerState::Idle);
    assert_eq!(first[0].delay_ticks as u64, delay_ticks);
    assert_eq!(first[0].metaperiod_ticks as u64, mp_ticks);

    // A goal before any state: accepted, Pending.
    let t_f = 1.5;
    let q_f = [0.3, -0.6, 0.0, -2.1, 0.0, 1.8, 0.3];
    let goal = build::goal_request(7).q_f(q_f).t_f(t_f);
    let r = goals
        .request(&goal.build(), Duration::from_secs(20))
        .expect("request")
        .expect("an answer");
    assert_eq!(
        r.goal_status().unwrap(),
        GoalStatus::Accepted,
        "{}",
        r.reason
    );
    let st = bridge.wait_status(None);
    let last = st.last().unwrap();
    assert_eq!(last.planner_state().unwrap(), PlannerState::Pending);
    assert_eq!((last.goal_id, last.goal_q, last.t_f), (7, q_f, t_f));

    // A bad goal: rejected with the joint and limit; nothing changes.
    let bad = goal.id(8).with(|g| g.q_f[3] = 1.0).build();
    let r = goals
        .request(&bad, Duration::from_secs(20))
        .expect("request")
        .expect("an answer");
    assert_eq!(r.goal_status().unwrap(), GoalStatus::Rejected);
    assert!(r.reason.as_str().contains("joint 4"), "{}", r.reason);

    // The run. The hand moves joint 1 at 0.25 rad/s during the intervention (ticks 600-800) and
    // until the plan after it deploys.
    let (enter, leave) = (600u64, 800u64);
    let hand = 0.25;
    let perturb_tick = leave + 1 + 4 * mp_ticks; // a replan slot after the restart
    let end = 1600u64;
    let mut active: Option<PlanMsg> = None;
    let mut queue: Vec<PlanMsg> = Vec::new();
    let mut all_plans: Vec<PlanMsg> = Vec::new();
    let mut statuses: Vec<PlannerStatus> = Vec::new();
    let mut q = Q0;
    let mut dq = [0.0; NJ];
    let mut hand_moving = false;
    for k in 0..=end {
        let t = k as f64 * TICK;
        // The robot at tick k.
        if let Some(i) = queue.iter().position(|p| p.deploy_tick <= k) {
            let p = queue.remove(i);
            if p.status().unwrap() == PlanStatus::Solved {
                active = Some(p);
                // The hand lets go once the plan made after the intervention takes over.
                if p.plan.state_tick > leave {
                    hand_moving = false;
                }
            }
        }
        if hand_moving {
            q[0] += hand * TICK;
            dq = [0.0; NJ];
            dq[0] = hand;
        } else if let Some(p) = &active {
            let s = p.plan.sample(t);
            (q, dq) = (s.q, s.dq);
        }
        if k == enter {
            hand_moving = true;
        }
        let state = |tick| build::state(tick).q(q).dq(dq).build();
        let mut s = state(k);
        if k == perturb_tick {
            s.q[0] += 1.0; // a jump the remaining time cannot absorb
        }
        if k == 300 {
            // Bad states first: NaN, then a stale tick. Dropped, never acknowledged.
            let mut nan = state(k);
            nan.q[2] = f64::NAN;
            bridge.states.send(&nan).expect("send");
            bridge.states.send(&state(k - 5)).expect("send");
        }
        bridge.states.send(&s).expect("send state");
        let got = bridge.wait_status(Some(k));
        // Announcements (tick NO_TICK, re-sent while no state flowed yet) acknowledge nothing.
        for st in got.iter().filter(|st| st.tick != unstuck_msgs::NO_TICK) {
            assert!(st.tick <= k, "status ahead: {} at {k}", st.tick);
        }
        let ack = *got.iter().rev().find(|x| x.tick == k).expect("ack of k");
        statuses.push(ack);
        // The plan is published before the acknowledgement.
        for p in bridge.drain_plans() {
            assert_eq!(p.deploy_tick, k + delay_ticks, "plan answers state {k}");
            if p.status().unwrap() == PlanStatus::Solved {
                assert_eq!(p.plan.state_tick, k);
            }
            assert_eq!(p.goal_id, 7);
            p.validate().expect("valid plan");
            queue.push(p);
            all_plans.push(p);
        }
        // The supervisor publishes a mode event before the command that lets tick k+1 happen.
        if k == enter {
            bridge
                .modes
                .send(&mode_event(enter, Mode::Admittance, 1))
                .expect("mode");
        }
        if k == leave {
            bridge
                .modes
                .send(&mode_event(leave, Mode::Trajectory, 2))
                .expect("mode");
        }
    }

    stop.store(true, Ordering::Relaxed);
    planner.join().expect("thread").expect("service ok");

    // Replans: every metaperiod from tick 0 until the intervention, then from the first state
    // after it, on a fresh schedule.
    let slot = |p: &PlanMsg| p.deploy_tick - delay_ticks;
    let ticks: Vec<u64> = all_plans.iter().map(slot).collect();
    let before: Vec<u64> = (0..=enter).step_by(mp_ticks as usize).collect();
    let after: Vec<u64> = (leave + 1..)
        .step_by(mp_ticks as usize)
        .take_while(|&k| (k + delay_ticks) as f64 * TICK <= t_f - cfg.min_remaining + 1e-9)
        .collect();
    assert_eq!(
        ticks,
        [before.clone(), after.clone()].concat(),
        "replan ticks"
    );
    for p in all_plans
        .iter()
        .filter(|p| p.status().unwrap() == PlanStatus::Solved)
    {
        assert!((p.plan.t_k - p.deploy_tick as f64 * TICK).abs() < 1e-9);
        assert!((p.plan.t_f - t_f).abs() < 1e-9);
    }
    // next_deploy_tick: the next plan of the same schedule, NO_TICK after the last.
    for w in all_plans.windows(2) {
        if slot(&w[0]) == enter {
            continue; // the schedule was cut by the intervention
        }
        assert_eq!(w[0].next_deploy_tick, w[1].deploy_tick);
    }
    assert_eq!(all_plans.last().unwrap().next_deploy_tick, NO_TICK);
    // The first plans (goal, restart) start from the measured state; the restart with the hand's
    // velocity carried over δ.
    let restart = all_plans
        .iter()
        .find(|p| p.plan.state_tick == leave + 1)
        .unwrap();
    assert_eq!(restart.closed_loop, 1);
    assert!(
        (restart.plan.dq[0][0] - hand).abs() < 1e-9,
        "{}",
        restart.plan.dq[0][0]
    );
    // KeptPrevious on the infeasible replan, with the plan in force.
    let kept: Vec<&PlanMsg> = all_plans
        .iter()
        .filter(|p| p.status().unwrap() == PlanStatus::KeptPrevious)
        .collect();
    assert_eq!(kept.len(), 1);
    assert_eq!(slot(kept[0]), perturb_tick);
    let prev = all_plans
        .iter()
        .rev()
        .find(|p| slot(p) < perturb_tick)
        .unwrap();
    assert_eq!(kept[0].plan, prev.plan, "the plan in force, unchanged");
    assert_eq!(kept[0].plan.seq, prev.plan.seq);

    // Acknowledgements: every state, in order, exactly once per tick.
    assert_eq!(statuses.len() as u64, end + 1);
    let st_at = |k: u64| statuses[k as usize];
    assert_eq!(st_at(10).planner_state().unwrap(), PlannerState::Active);
    assert_eq!(
        st_at(enter + 1).planner_state().unwrap(),
        PlannerState::Suspended
    );
    assert_eq!(
        st_at(leave).planner_state().unwrap(),
        PlannerState::Suspended
    );
    assert_eq!(
        st_at(leave + 1).planner_state().unwrap(),
        PlannerState::Active
    );
    assert_eq!(st_at(leave + 1).next_slot_tick, leave + 1 + mp_ticks);
    let after_kept = st_at(perturb_tick);
    assert_eq!(after_kept.failures, 1);
    assert!(
        after_kept
            .last_error
            .as_str()
            .contains("infeasible: joint 1"),
        "{}",
        after_kept.last_error
    );
    let last_slot = *after.last().unwrap();
    assert_eq!(
        st_at(last_slot).planner_state().unwrap(),
        PlannerState::Finishing
    );
    assert_eq!(st_at(last_slot).next_slot_tick, NO_TICK);
    assert_eq!(st_at(end).planner_state().unwrap(), PlannerState::Idle);
    assert_eq!(
        st_at(end).replans as usize,
        before.len() + after.len() - 1,
        "solved replans"
    );

    // The perfect integrator ends at the goal.
    let p: &Plan = &active.unwrap().plan;
    let s = p.sample(t_f);
    for i in 0..NJ {
        assert!(
            (s.q[i] - q_f[i]).abs() < 1e-6,
            "joint {}: {} vs {}",
            i + 1,
            s.q[i],
            q_f[i]
        );
        assert!(s.dq[i].abs() < 1e-6);
    }
}
