//! The scenario's faults (`[[faults]]`, ARCHITECTURE §12) as a schedule: what is due at a
//! stack time and a wall time, for the launcher to do to its processes. A kill happens at a
//! stack time and its restart `restart_after` s of stack time later; a stall (SIGSTOP) ends
//! with SIGCONT `stop_for` s of wall time later (the stack's time stands still while the bridge
//! is stopped), and so does a killed bridge's restart (without a bridge there is no stack time).

use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{anyhow, Result};

use super::proc::{recording_note, Role};
use crate::scenario::Fault;

/// What a fault asks of the launcher at one moment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action {
    /// SIGKILL, its exit expected.
    Kill(Role),
    /// A killed bridge that cannot be started again: the simulated robot ran inside it.
    BridgeNotRestarted,
    /// SIGSTOP for this long (s, wall time).
    Stop(Role, f64),
    /// Start it again (it is not running).
    Restart(Role),
    /// SIGCONT.
    Continue(Role),
}

impl Action {
    /// Its line in the run's events, at stack time `now`; `recording` is the file a restarted
    /// recorder goes on in.
    pub fn event(&self, now: f64, recording: Option<&Path>) -> String {
        match *self {
            Action::Kill(r) => format!("t={now:.3} s fault: killed {r} (SIGKILL)"),
            Action::BridgeNotRestarted => format!(
                "t={now:.3} s fault: the bridge is not started again: the simulated robot ran \
                 inside it (a new bridge would start a new robot); run with --backend emulator \
                 for a robot that outlives its bridge"
            ),
            Action::Stop(r, d) => format!("t={now:.3} s fault: stopped {r} (SIGSTOP for {d} s)"),
            Action::Restart(Role::Bridge) => format!(
                "t={now:.3} s fault: restarted the bridge (a new session; the clock continues)"
            ),
            Action::Restart(r) => format!(
                "t={now:.3} s fault: restarted {r}{}",
                recording_note(recording)
            ),
            Action::Continue(r) => format!("t={now:.3} s fault: continued {r} (SIGCONT)"),
        }
    }
}

/// What the schedule acts on: the stack's processes (or, in tests, a record of the actions).
pub trait Target {
    /// Whether the process of `role` runs (a killed one runs until its exit is seen).
    fn running(&self, role: Role) -> bool;
    /// Whether the run has a process of `role` (the recorder may not run).
    fn has(&self, role: Role) -> bool;
    /// Does `action` at stack time `now`.
    fn apply(&mut self, action: Action, now: f64) -> Result<()>;
}

/// One fault and how far it got.
#[derive(Debug, Clone)]
struct State {
    role: Role,
    fault: Fault,
    started: bool,
    /// Stack time at which a killed process starts again.
    restart_at: Option<f64>,
    /// Wall time at which a stopped process continues.
    cont_at: Option<Instant>,
    /// Wall time at which a killed bridge starts again.
    bridge_restart_at: Option<Instant>,
}

/// The scenario's faults, in the scenario's order.
#[derive(Debug, Clone)]
pub struct Schedule {
    faults: Vec<State>,
    /// The robot is a process of its own (a Panda, unstuck-fci), so a killed bridge can be
    /// started again and reconnect; with the simulator inside the bridge the robot goes with it.
    robot_outlives_bridge: bool,
}

impl Schedule {
    /// The schedule of `faults` (each hits one of the stack's processes, which
    /// [`crate::scenario::Scenario::validate`] checked).
    pub fn new(faults: &[Fault], robot_outlives_bridge: bool) -> Result<Schedule> {
        let faults = faults
            .iter()
            .map(|f| {
                let role = Role::of_stack(f.process()).ok_or_else(|| {
                    anyhow!(
                        "fault at {} s: {:?} is not one of {}",
                        f.at,
                        f.process(),
                        Role::stack_names()
                    )
                })?;
                Ok(State {
                    role,
                    fault: f.clone(),
                    started: false,
                    restart_at: None,
                    cont_at: None,
                    bridge_restart_at: None,
                })
            })
            .collect::<Result<_>>()?;
        Ok(Schedule {
            faults,
            robot_outlives_bridge,
        })
    }

    /// Whether a killed bridge is to start again (until then its exit does not end the run).
    pub fn bridge_restart_due(&self) -> bool {
        self.faults.iter().any(|f| f.bridge_restart_at.is_some())
    }

    /// Does what is due at stack time `now` and wall time `wall`, fault by fault: a fault's
    /// start (kill or stall), then a restart whose time has come once the process is seen to
    /// have exited, then the end of a stall.
    pub fn step(&mut self, now: f64, wall: Instant, target: &mut impl Target) -> Result<()> {
        let outlives = self.robot_outlives_bridge;
        for fs in &mut self.faults {
            let role = fs.role;
            if !target.has(role) {
                continue;
            }
            if !fs.started && now >= fs.fault.at {
                fs.started = true;
                if fs.fault.kill.is_some() {
                    target.apply(Action::Kill(role), now)?;
                    match (role, fs.fault.restart_after) {
                        (Role::Bridge, Some(d)) if outlives => {
                            fs.bridge_restart_at = Some(wall + Duration::from_secs_f64(d));
                        }
                        (Role::Bridge, Some(_)) => {
                            target.apply(Action::BridgeNotRestarted, now)?;
                        }
                        (Role::Bridge, None) => {}
                        (_, after) => fs.restart_at = after.map(|d| now + d),
                    }
                } else if let Some(d) = fs.fault.stop_for {
                    target.apply(Action::Stop(role, d), now)?;
                    fs.cont_at = Some(wall + Duration::from_secs_f64(d));
                }
            }
            if fs.restart_at.is_some_and(|at| now >= at) && !target.running(role) {
                fs.restart_at = None;
                target.apply(Action::Restart(role), now)?;
            }
            if fs.bridge_restart_at.is_some_and(|at| wall >= at) && !target.running(role) {
                fs.bridge_restart_at = None;
                target.apply(Action::Restart(role), now)?;
            }
            if fs.cont_at.is_some_and(|at| wall >= at) {
                fs.cont_at = None;
                target.apply(Action::Continue(role), now)?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Processes that die at once on SIGKILL and start on a restart, and the actions done.
    #[derive(Default)]
    struct Fake {
        down: Vec<Role>,
        absent: Vec<Role>,
        done: Vec<(f64, Action)>,
    }

    impl Target for Fake {
        fn running(&self, role: Role) -> bool {
            !self.down.contains(&role)
        }
        fn has(&self, role: Role) -> bool {
            !self.absent.contains(&role)
        }
        fn apply(&mut self, action: Action, now: f64) -> Result<()> {
            match action {
                Action::Kill(r) => self.down.push(r),
                Action::Restart(r) => self.down.retain(|d| *d != r),
                _ => {}
            }
            self.done.push((now, action));
            Ok(())
        }
    }

    fn kill(at: f64, p: &str, restart_after: Option<f64>) -> Fault {
        Fault {
            at,
            kill: Some(p.into()),
            restart_after,
            stop: None,
            stop_for: None,
        }
    }

    fn stall(at: f64, p: &str, stop_for: f64) -> Fault {
        Fault {
            at,
            kill: None,
            restart_after: None,
            stop: Some(p.into()),
            stop_for: Some(stop_for),
        }
    }

    #[test]
    fn a_kill_then_its_restart_in_stack_time() {
        let faults = [kill(2.0, "shaper", Some(0.5)), kill(3.0, "planner", None)];
        let mut s = Schedule::new(&faults, false).unwrap();
        let mut t = Fake::default();
        let wall = Instant::now();
        for k in 0..=4000 {
            s.step(k as f64 * 1e-3, wall, &mut t).unwrap();
        }
        assert_eq!(
            t.done,
            [
                (2.0, Action::Kill(Role::Shaper)),
                (2.5, Action::Restart(Role::Shaper)),
                (3.0, Action::Kill(Role::Planner)),
            ]
        );
        assert_eq!(t.down, [Role::Planner], "never started again");
        assert!(!s.bridge_restart_due());
    }

    #[test]
    fn a_stall_ends_in_wall_time_while_stack_time_stands_still() {
        let mut s = Schedule::new(&[stall(1.0, "bridge", 0.05)], false).unwrap();
        let mut t = Fake::default();
        let wall = Instant::now();
        s.step(1.0, wall, &mut t).unwrap();
        s.step(1.0, wall + Duration::from_millis(49), &mut t)
            .unwrap();
        assert_eq!(t.done, [(1.0, Action::Stop(Role::Bridge, 0.05))]);
        s.step(1.0, wall + Duration::from_millis(50), &mut t)
            .unwrap();
        assert_eq!(t.done[1], (1.0, Action::Continue(Role::Bridge)));
        s.step(1.0, wall + Duration::from_secs(1), &mut t).unwrap();
        assert_eq!(t.done.len(), 2, "once");
    }

    #[test]
    fn a_killed_bridge_restarts_only_when_the_robot_outlives_it() {
        let faults = [kill(1.0, "bridge", Some(0.5))];
        let wall = Instant::now();
        // The emulated Panda: started again 0.5 s of wall time later (stack time stands still).
        let mut s = Schedule::new(&faults, true).unwrap();
        let mut t = Fake::default();
        s.step(1.0, wall, &mut t).unwrap();
        assert!(s.bridge_restart_due());
        s.step(1.0, wall + Duration::from_millis(499), &mut t)
            .unwrap();
        assert_eq!(t.done, [(1.0, Action::Kill(Role::Bridge))]);
        s.step(1.0, wall + Duration::from_millis(500), &mut t)
            .unwrap();
        assert_eq!(t.done[1], (1.0, Action::Restart(Role::Bridge)));
        assert!(!s.bridge_restart_due());
        // The simulator inside the bridge: not started again, and the event says why.
        let mut s = Schedule::new(&faults, false).unwrap();
        let mut t = Fake::default();
        s.step(1.0, wall, &mut t).unwrap();
        s.step(5.0, wall + Duration::from_secs(5), &mut t).unwrap();
        assert_eq!(
            t.done,
            [
                (1.0, Action::Kill(Role::Bridge)),
                (1.0, Action::BridgeNotRestarted)
            ]
        );
        assert!(!s.bridge_restart_due());
    }

    #[test]
    fn a_restart_waits_for_the_exit_and_a_missing_process_is_left_alone() {
        let faults = [
            kill(1.0, "recorder", Some(0.1)),
            kill(1.0, "friction", Some(0.1)),
        ];
        let mut s = Schedule::new(&faults, false).unwrap();
        // No recorder in this run; the friction estimator's exit not seen yet at 1.1 s.
        let mut t = Fake {
            absent: vec![Role::Recorder],
            ..Fake::default()
        };
        let wall = Instant::now();
        s.step(1.0, wall, &mut t).unwrap();
        t.down.clear();
        s.step(1.1, wall, &mut t).unwrap();
        assert_eq!(
            t.done,
            [(1.0, Action::Kill(Role::Friction))],
            "still running: no restart"
        );
        t.down.push(Role::Friction);
        s.step(1.2, wall, &mut t).unwrap();
        assert_eq!(t.done[1], (1.2, Action::Restart(Role::Friction)));
    }

    #[test]
    fn event_lines() {
        let p = Path::new("/r/recording.1.rrd");
        assert_eq!(
            Action::Kill(Role::Shaper).event(2.0, None),
            "t=2.000 s fault: killed shaper (SIGKILL)"
        );
        assert_eq!(
            Action::Stop(Role::Planner, 0.05).event(2.0, None),
            "t=2.000 s fault: stopped planner (SIGSTOP for 0.05 s)"
        );
        assert_eq!(
            Action::Restart(Role::Recorder).event(2.5, Some(p)),
            "t=2.500 s fault: restarted recorder; recording goes on in /r/recording.1.rrd"
        );
        assert_eq!(
            Action::Restart(Role::Bridge).event(2.5, None),
            "t=2.500 s fault: restarted the bridge (a new session; the clock continues)"
        );
        assert_eq!(
            Action::Continue(Role::Bridge).event(2.0, None),
            "t=2.000 s fault: continued bridge (SIGCONT)"
        );
        assert!(Action::BridgeNotRestarted
            .event(1.0, None)
            .starts_with("t=1.000 s fault: the bridge is not started again: the simulated robot"));
        let e = Schedule::new(&[kill(1.0, "fci", None)], false).unwrap_err();
        assert!(
            e.to_string().contains("\"fci\" is not one of planner"),
            "{e}"
        );
    }
}
