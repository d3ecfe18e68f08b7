//! The recorder's logic without transport: one handler per topic that validates the message,
//! detects lost ticks, and logs it to a [`RecordingStream`] at the stack time of its tick.

use std::collections::VecDeque;
use std::time::Duration;

use nalgebra::UnitQuaternion;
use rerun::{
    Asset3D, BarChart, LineStrips2D, LineStrips3D, MediaType, RecordingStream, Scalars, TextLog,
    Transform3D, ViewCoordinates,
};
use unstuck_model::{euler_zyx, ArmModel, JointVec};
use unstuck_msgs::{
    check_finite, BridgeEvent, BridgeEventKind, CommandMsg, FrictionMsg, FrictionStatsMsg, Mode,
    ModeEvent, ModeReason, MsgError, PlanMsg, PlanStatus, PlannerStatus, RunReport, SessionChange,
    SessionWatch, StateMsg, TickOrder, TrajectoryMsg, NJ, TICK,
};

use crate::series::Columns;
use crate::{RecorderConfig, TIMELINE};

/// The Panda's vendored collision meshes (binary STL), by entity under `arm/`: the base, links
/// 1–7 and the hand.
pub const PANDA_MESHES: [(&str, &[u8]); 9] = [
    (
        "link0",
        include_bytes!("../../../shared/model/robot/panda_description/meshes/collision/link0.stl"),
    ),
    (
        "link1",
        include_bytes!("../../../shared/model/robot/panda_description/meshes/collision/link1.stl"),
    ),
    (
        "link2",
        include_bytes!("../../../shared/model/robot/panda_description/meshes/collision/link2.stl"),
    ),
    (
        "link3",
        include_bytes!("../../../shared/model/robot/panda_description/meshes/collision/link3.stl"),
    ),
    (
        "link4",
        include_bytes!("../../../shared/model/robot/panda_description/meshes/collision/link4.stl"),
    ),
    (
        "link5",
        include_bytes!("../../../shared/model/robot/panda_description/meshes/collision/link5.stl"),
    ),
    (
        "link6",
        include_bytes!("../../../shared/model/robot/panda_description/meshes/collision/link6.stl"),
    ),
    (
        "link7",
        include_bytes!("../../../shared/model/robot/panda_description/meshes/collision/link7.stl"),
    ),
    (
        "hand",
        include_bytes!("../../../shared/model/robot/panda_description/meshes/collision/hand.stl"),
    ),
];

/// The FR3's vendored collision meshes (binary STL), by entity under `arm/`: the base and links
/// 1–7 (its description has no hand).
pub const FR3_MESHES: [(&str, &[u8]); 8] = [
    (
        "link0",
        include_bytes!("../../../shared/model/robot/fr3_description/meshes/collision/link0.stl"),
    ),
    (
        "link1",
        include_bytes!("../../../shared/model/robot/fr3_description/meshes/collision/link1.stl"),
    ),
    (
        "link2",
        include_bytes!("../../../shared/model/robot/fr3_description/meshes/collision/link2.stl"),
    ),
    (
        "link3",
        include_bytes!("../../../shared/model/robot/fr3_description/meshes/collision/link3.stl"),
    ),
    (
        "link4",
        include_bytes!("../../../shared/model/robot/fr3_description/meshes/collision/link4.stl"),
    ),
    (
        "link5",
        include_bytes!("../../../shared/model/robot/fr3_description/meshes/collision/link5.stl"),
    ),
    (
        "link6",
        include_bytes!("../../../shared/model/robot/fr3_description/meshes/collision/link6.stl"),
    ),
    (
        "link7",
        include_bytes!("../../../shared/model/robot/fr3_description/meshes/collision/link7.stl"),
    ),
];

/// The meshes drawn for `arm`: entry 0 is the base (fixed), entries 1–7 follow links 1–7, an
/// entry 8 (the Panda's hand) follows the flange.
pub fn meshes(arm: unstuck_model::Arm) -> &'static [(&'static str, &'static [u8])] {
    match arm {
        unstuck_model::Arm::Panda => &PANDA_MESHES,
        unstuck_model::Arm::Fr3 => &FR3_MESHES,
    }
}

/// The per-tick topics whose lost ticks are counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// `state`.
    State = 0,
    /// `trajectory`.
    Trajectory = 1,
    /// `command`.
    Command = 2,
    /// `friction`.
    Friction = 3,
}

impl Stream {
    /// The topic name.
    pub fn name(self) -> &'static str {
        ["state", "trajectory", "command", "friction"][self as usize]
    }
}

/// What the recorder has seen.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Messages accepted per per-tick stream ([`Stream`] order).
    pub received: [u64; 4],
    /// Ticks lost by the recorder per per-tick stream: overwritten in its subscriber buffer
    /// while it was behind.
    pub dropped: [u64; 4],
    /// Ticks missing per per-tick stream that were never published (the publisher skipped
    /// them; e.g. a realtime shaper that answers only the newest state).
    pub missing: [u64; 4],
    /// Messages refused (invalid, stale or out of order), every topic.
    pub bad: u64,
    /// Plans logged (solve time and cost).
    pub plans: u64,
    /// Plans drawn as `plans/j*` strips (at most one per `plan_period`).
    pub plans_drawn: u64,
    /// Mode events logged.
    pub mode_events: u64,
    /// Bridge events logged.
    pub bridge_events: u64,
    /// Friction statistics logged.
    pub friction_stats: u64,
    /// Run reports logged.
    pub run_reports: u64,
    /// Arm poses logged.
    pub arm_poses: u64,
}

impl Counters {
    /// Every dropped tick, all streams.
    pub fn dropped_total(&self) -> u64 {
        self.dropped.iter().sum()
    }
}

/// What a handler did with a message.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Logged.
    Logged,
    /// Logged; `n` ticks before it were missing.
    Gap(u64),
    /// Refused, changing nothing.
    Refused(MsgError),
}

/// Series per state row before the two counters: q, q̇, τ_ext per joint, EE xyz and ZYX.
const Q_SERIES: usize = 3 * NJ + 6;

/// The recorder: owns the stream and the buffers.
#[derive(Debug)]
pub struct Recorder {
    rec: RecordingStream,
    panda: ArmModel,
    config: RecorderConfig,
    state: Columns,
    trajectory: Columns,
    command: Columns,
    friction: Columns,
    /// Solve time and cost of every plan, at its deploy tick (a plan per tick at
    /// `[planner] metaperiod = 0.001`: buffered like the per-tick series).
    plan: Columns,
    order: [TickOrder; 4],
    mode_order: TickOrder,
    /// The bridge session of the states recorded.
    session: SessionWatch,
    counters: Counters,
    path: VecDeque<[f32; 3]>,
    last_arm: Option<u64>,
    last_path: Option<u64>,
    last_tick: u64,
    missed_total: u64,
    plan_misses: u64,
    last_deadline_log: [Option<u64>; 2],
    last_gap_log: [Option<u64>; 8],
    pending: [(u64, u64); 4],
    planner: Option<(u32, u64, u64)>,
    plan_paths: Vec<String>,
    /// Deploy tick of the last plan drawn (`plan_period`).
    last_plan_strip: Option<u64>,
    friction_paths: Vec<[String; 4]>,
    /// Tick of the newest planner status that had one.
    planner_tick: Option<u64>,
    /// The end effector's ZYX angles made continuous (the viewer plots them as they come).
    ee_angles: Unwrap<3>,
}

fn joint_paths(what: &str) -> Vec<String> {
    (1..=NJ).map(|j| format!("joints/j{j}/{what}")).collect()
}

impl Recorder {
    /// Logs the static parts (view coordinates, meshes, blueprint) and prepares the buffers.
    pub fn new(
        rec: RecordingStream,
        panda: ArmModel,
        config: RecorderConfig,
    ) -> anyhow::Result<Self> {
        let batch = config.batch_ticks();
        let state_paths: Vec<String> = [
            joint_paths("q/measured"),
            joint_paths("dq/measured"),
            joint_paths("tau_ext"),
            ["x", "y", "z"]
                .iter()
                .map(|a| format!("ee/position/{a}"))
                .collect(),
            ["yaw_z", "pitch_y", "roll_x"]
                .iter()
                .map(|a| format!("ee/orientation/{a}"))
                .collect(),
            vec!["deadlines/missed_commands".into(), "robot/mode".into()],
        ]
        .concat();
        debug_assert_eq!(state_paths.len(), Q_SERIES + 2);
        let trajectory_paths: Vec<String> = [
            joint_paths("q/plan"),
            joint_paths("dq/mpc"),
            joint_paths("dq/ns"),
            joint_paths("dq/ref"),
            vec![
                "deadlines/plan_misses".into(),
                "nullspace/scale".into(),
                "nullspace/on".into(),
                "nullspace/jacobian_rank".into(),
            ],
        ]
        .concat();
        let command_paths: Vec<String> = [
            joint_paths("command"),
            vec!["mode/commanded".into(), "safety/gated_joints".into()],
        ]
        .concat();
        let friction_paths: Vec<String> = (1..=NJ)
            .map(|j| format!("friction/estimate/j{j}"))
            .collect();

        rec.log_static("arm", &ViewCoordinates::RIGHT_HAND_Z_UP())?;
        for (name, bytes) in meshes(panda.arm()) {
            rec.log_static(
                format!("arm/{name}"),
                &Asset3D::from_file_contents(bytes.to_vec(), Some(MediaType::stl())),
            )?;
        }
        crate::blueprint::send(&rec)?;

        Ok(Recorder {
            rec,
            panda,
            state: Columns::new(state_paths, batch),
            trajectory: Columns::new(trajectory_paths, batch),
            command: Columns::new(command_paths, batch),
            friction: Columns::new(friction_paths, batch),
            plan: Columns::new(
                vec!["planner/solve_time_ms".into(), "planner/cost".into()],
                batch,
            ),
            order: [TickOrder::new(); 4],
            mode_order: TickOrder::new(),
            session: SessionWatch::new(),
            counters: Counters::default(),
            path: VecDeque::with_capacity(config.path_max_points),
            last_arm: None,
            last_path: None,
            last_tick: 0,
            missed_total: 0,
            plan_misses: 0,
            last_deadline_log: [None; 2],
            last_gap_log: [None; 8],
            pending: [(0, 0); 4],
            planner: None,
            plan_paths: (1..=NJ).map(|j| format!("plans/j{j}")).collect(),
            last_plan_strip: None,
            friction_paths: (1..=NJ)
                .map(|j| {
                    [
                        format!("friction/j{j}/mean"),
                        format!("friction/j{j}/std"),
                        format!("friction/dispersion/j{j}/near_zero"),
                        format!("friction/dispersion/j{j}/elsewhere"),
                    ]
                })
                .collect(),
            planner_tick: None,
            ee_angles: Unwrap::new(),
            config,
        })
    }

    /// The stream.
    pub fn stream(&self) -> &RecordingStream {
        &self.rec
    }

    /// What was seen so far.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// The newest stack tick seen on any topic.
    pub fn last_tick(&self) -> u64 {
        self.last_tick
    }

    fn at(&self, tick: u64) {
        self.rec.set_duration_secs(TIMELINE, tick as f64 * TICK);
    }

    fn see(&mut self, tick: u64) {
        self.last_tick = self.last_tick.max(tick);
    }

    /// Tick order and lost ticks of a per-tick stream. A gap is kept pending until the drain
    /// ends ([`Recorder::end_drain`]) tells whether the recorder's buffer overflowed.
    fn accept(&mut self, s: Stream, tick: u64) -> Result<u64, MsgError> {
        let i = s as usize;
        let last = self.order[i].last();
        self.order[i].accept(s.name(), tick)?;
        self.counters.received[i] += 1;
        let gap = match last {
            Some(l) if tick > l + 1 => tick - l - 1,
            _ => 0,
        };
        if gap > 0 {
            self.pending[i].0 += gap;
            self.pending[i].1 = tick;
        }
        Ok(gap)
    }

    /// Ends one drain of a per-tick stream: `read` messages were read from a subscriber buffer
    /// of `buffer` samples. The ticks missing in this drain were lost by the recorder (the
    /// buffer overflowed, so the oldest samples were overwritten) if it was full (`read ≥
    /// buffer`); otherwise nothing was overwritten and they were never published (the
    /// publisher skipped them). Returns the lost count and whether the recorder lost them.
    pub fn end_drain(&mut self, s: Stream, read: usize, buffer: usize) -> Option<(u64, bool)> {
        let i = s as usize;
        let (gap, tick) = std::mem::take(&mut self.pending[i]);
        if gap == 0 {
            return None;
        }
        let ours = read >= buffer;
        if ours {
            self.counters.dropped[i] += gap;
        } else {
            self.counters.missing[i] += gap;
        }
        // A text line per gap, at most one per second of stack time per stream and kind.
        let k = i * 2 + usize::from(ours);
        if self.last_gap_log[k].is_none_or(|t| tick >= t + 1000) {
            self.last_gap_log[k] = Some(tick);
            self.at(tick);
            let text = if ours {
                format!(
                    "{}: {gap} ticks lost by the recorder before tick {tick} (it fell behind; \
                     {} dropped so far)",
                    s.name(),
                    self.counters.dropped[i]
                )
            } else {
                format!(
                    "{}: {gap} ticks never published before tick {tick} ({} so far)",
                    s.name(),
                    self.counters.missing[i]
                )
            };
            let level = if ours {
                rerun::TextLogLevel::WARN
            } else {
                rerun::TextLogLevel::INFO
            };
            let _ = self
                .rec
                .log("events/recorder", &TextLog::new(text).with_level(level));
        }
        Some((gap, ours))
    }

    fn refuse(&mut self, e: MsgError) -> Outcome {
        self.counters.bad += 1;
        Outcome::Refused(e)
    }

    fn outcome(gap: u64) -> Outcome {
        if gap > 0 {
            Outcome::Gap(gap)
        } else {
            Outcome::Logged
        }
    }

    /// Forgets every stream's last tick: a bridge restarted its clock or started a new session.
    fn restart_orders(&mut self) {
        self.order = [TickOrder::new(); 4];
        self.mode_order = TickOrder::new();
    }

    /// Measured q, q̇, τ_ext per joint; end-effector position and ZYX angles (FK of the measured
    /// q); the command deadline counter; the arm and the end-effector path at reduced rates.
    pub fn on_state(&mut self, s: &StateMsg) -> anyhow::Result<Outcome> {
        if let Err(e) = s.validate() {
            return Ok(self.refuse(e));
        }
        match self.session.check("state", s.session) {
            // A bridge started again: its ticks are its own.
            Ok(SessionChange::New) => self.restart_orders(),
            Ok(_) => {}
            Err(e) => return Ok(self.refuse(e)),
        }
        let gap = match self.accept(Stream::State, s.tick) {
            Ok(g) => g,
            Err(e) => return Ok(self.refuse(e)),
        };
        self.session.heard(s.session);
        self.see(s.tick);
        let q = JointVec::from(s.q);
        let poses = self.panda.link_poses(&q);
        let (p, zyx) = ee_position_zyx(&self.panda, &poses);
        let zyx = self.ee_angles.next(zyx);
        let mut row = [0.0; Q_SERIES + 2];
        row[..NJ].copy_from_slice(&s.q);
        row[NJ..2 * NJ].copy_from_slice(&s.dq);
        row[2 * NJ..3 * NJ].copy_from_slice(&s.tau_ext_hat);
        row[3 * NJ..3 * NJ + 3].copy_from_slice(&p);
        row[3 * NJ + 3..3 * NJ + 6].copy_from_slice(&zyx);
        row[Q_SERIES] = s.missed_total as f64;
        row[Q_SERIES + 1] = f64::from(s.robot_mode);
        if self.state.push(s.tick, &row) {
            self.state.send(&self.rec)?;
        }
        if s.missed_total > self.missed_total {
            let new = s.missed_total - self.missed_total;
            self.missed_total = s.missed_total;
            self.deadline_text(0, s.tick, || {
                format!(
                    "command deadline missed ({new} more, {} in total, {} in a row)",
                    s.missed_total, s.missed_in_a_row
                )
            });
        }

        if self
            .last_arm
            .is_none_or(|l| s.tick >= l + self.config.arm_ticks())
        {
            self.last_arm = Some(s.tick);
            self.log_arm(s.tick, &poses, [p[0] as f32, p[1] as f32, p[2] as f32])?;
        }
        Ok(Self::outcome(gap))
    }

    fn log_arm(
        &mut self,
        tick: u64,
        poses: &[nalgebra::Isometry3<f64>; NJ + 1],
        ee: [f32; 3],
    ) -> anyhow::Result<()> {
        self.at(tick);
        let hand = poses[NJ]
            * nalgebra::Isometry3::rotation(
                nalgebra::Vector3::z() * (-std::f64::consts::FRAC_PI_4),
            );
        for (k, (name, _)) in meshes(self.panda.arm()).iter().enumerate().skip(1) {
            let pose = if k <= NJ { &poses[k - 1] } else { &hand };
            self.rec.log(format!("arm/{name}"), &transform(pose))?;
        }
        if self.path.len() >= self.config.path_max_points {
            self.path.pop_front();
        }
        self.path.push_back(ee);
        self.counters.arm_poses += 1;
        if self
            .last_path
            .is_none_or(|l| tick >= l + self.config.path_ticks())
        {
            self.last_path = Some(tick);
            self.log_path()?;
        }
        Ok(())
    }

    fn log_path(&self) -> anyhow::Result<()> {
        let strip: Vec<[f32; 3]> = self.path.iter().copied().collect();
        self.rec.log(
            "arm/ee_path",
            &LineStrips3D::new([strip])
                .with_radii([0.003])
                .with_colors([rerun::Color::from_rgb(230, 120, 20)]),
        )?;
        Ok(())
    }

    fn deadline_text(&mut self, which: usize, tick: u64, text: impl FnOnce() -> String) {
        // At most one line per 100 ms of stack time per kind (the counters are series too).
        if self.last_deadline_log[which].is_none_or(|t| tick >= t + 100) {
            self.last_deadline_log[which] = Some(tick);
            self.at(tick);
            let _ = self.rec.log(
                "events/deadlines",
                &TextLog::new(text()).with_level(rerun::TextLogLevel::WARN),
            );
        }
    }

    /// q_mpc, q̇_MPC, q̇_NS, q̇_ref per joint (Fig. 5), plan deadline misses, null-space scale.
    pub fn on_trajectory(&mut self, t: &TrajectoryMsg) -> anyhow::Result<Outcome> {
        if let Err(e) = t.validate() {
            return Ok(self.refuse(e));
        }
        let gap = match self.accept(Stream::Trajectory, t.tick) {
            Ok(g) => g,
            Err(e) => return Ok(self.refuse(e)),
        };
        self.see(t.tick);
        let mut row = [0.0; 4 * NJ + 4];
        row[..NJ].copy_from_slice(&t.q_mpc);
        row[NJ..2 * NJ].copy_from_slice(&t.dq_mpc);
        row[2 * NJ..3 * NJ].copy_from_slice(&t.dq_ns);
        row[3 * NJ..4 * NJ].copy_from_slice(&t.dq_ref);
        row[4 * NJ] = t.plan_misses as f64;
        row[4 * NJ + 1] = t.ns_scale;
        row[4 * NJ + 2] = f64::from(t.nullspace_on);
        row[4 * NJ + 3] = f64::from(t.jacobian_rank);
        if self.trajectory.push(t.tick, &row) {
            self.trajectory.send(&self.rec)?;
        }
        if t.plan_misses > self.plan_misses {
            let new = t.plan_misses - self.plan_misses;
            self.plan_misses = t.plan_misses;
            self.deadline_text(1, t.tick, || {
                format!(
                    "plan deadline missed ({new} more, {} in total)",
                    t.plan_misses
                )
            });
        }
        Ok(Self::outcome(gap))
    }

    /// The command per joint (rad/s in trajectory mode, Nm in admittance), the mode it was
    /// sent in, and how many joints the safety gate limited.
    pub fn on_command(&mut self, c: &CommandMsg) -> anyhow::Result<Outcome> {
        if let Err(e) = c.validate() {
            return Ok(self.refuse(e));
        }
        let gap = match self.accept(Stream::Command, c.tick) {
            Ok(g) => g,
            Err(e) => return Ok(self.refuse(e)),
        };
        self.see(c.tick);
        let mut row = [0.0; NJ + 2];
        row[..NJ].copy_from_slice(&c.values);
        row[NJ] = f64::from(c.mode);
        row[NJ + 1] = f64::from((c.gated_joints & 0x7f).count_ones());
        if self.command.push(c.tick, &row) {
            self.command.send(&self.rec)?;
        }
        Ok(Self::outcome(gap))
    }

    /// τ̂_fric per joint, at the tick the estimate is for.
    pub fn on_friction(&mut self, f: &FrictionMsg) -> anyhow::Result<Outcome> {
        if let Err(e) = check_finite("friction", "tau_fric", &f.tau_fric)
            .and_then(|_| check_finite("friction", "dq", &f.dq))
            .and_then(|_| check_finite("friction", "ddq", &f.ddq))
        {
            return Ok(self.refuse(e));
        }
        let gap = match self.accept(Stream::Friction, f.tick) {
            Ok(g) => g,
            Err(e) => return Ok(self.refuse(e)),
        };
        if self.friction.push(f.tick, &f.tau_fric) {
            self.friction.send(&self.rec)?;
        }
        Ok(Self::outcome(gap))
    }

    /// Mean and standard deviation of τ̂_fric per velocity bin (bar charts, each bar spanning its bin,
    /// Fig. 8) and the dispersion near zero velocity and elsewhere (scalars), per joint.
    pub fn on_friction_stats(&mut self, m: &FrictionStatsMsg) -> anyhow::Result<Outcome> {
        if let Err(e) = unstuck_friction::validate_stats(m) {
            return Ok(self.refuse(e));
        }
        self.at(m.tick);
        let bins = m.bins as usize;
        // Each bar spans its bin: Rerun 0.36 draws a bar from its abscissa to abscissa + width
        // (the default width is 1 in x units: bins 0.005 to 0.2 rad/s wide then covered each
        // other), so the abscissa is the bin's lower edge.
        let lower: Vec<f64> = m.edges[..bins].to_vec();
        let widths: Vec<f32> = (0..bins)
            .map(|b| (m.edges[b + 1] - m.edges[b]) as f32)
            .collect();
        let dispersion = unstuck_friction::dispersion(m, self.config.near_zero);
        for (j, paths) in self.friction_paths.iter().enumerate() {
            let mean: Vec<f64> = m.mean[j][..bins].to_vec();
            let std: Vec<f64> = (0..bins)
                .map(|b| if m.count[j][b] >= 2 { m.std[j][b] } else { 0.0 })
                .collect();
            self.rec.log(
                paths[0].as_str(),
                &BarChart::new(mean)
                    .with_abscissa(lower.clone())
                    .with_widths(widths.iter().copied()),
            )?;
            self.rec.log(
                paths[1].as_str(),
                &BarChart::new(std)
                    .with_abscissa(lower.clone())
                    .with_widths(widths.iter().copied()),
            )?;
            if let Some(v) = dispersion[j].near_zero {
                self.rec.log(paths[2].as_str(), &Scalars::single(v))?;
            }
            if let Some(v) = dispersion[j].elsewhere {
                self.rec.log(paths[3].as_str(), &Scalars::single(v))?;
            }
        }
        self.counters.friction_stats += 1;
        Ok(Outcome::Logged)
    }

    /// A plan as it arrives, logged at its deployment tick: q per joint over the knots as a 2D
    /// line (x = time in s, y = q in rad), its solve time and cost, and a text line when the
    /// planner kept the previous plan.
    pub fn on_plan(&mut self, p: &PlanMsg) -> anyhow::Result<Outcome> {
        if let Err(e) = p.validate() {
            return Ok(self.refuse(e));
        }
        self.at(p.deploy_tick);
        let plan = &p.plan;
        // Drawn at most every `plan_period` (a replan on every tick would cost more than the
        // rest of the tick's data); a plan for an earlier tick (a new goal, a restarted
        // planner) is drawn at once.
        let draw = self
            .last_plan_strip
            .is_none_or(|l| p.deploy_tick >= l + self.config.plan_ticks() || p.deploy_tick < l);
        if draw {
            self.last_plan_strip = Some(p.deploy_tick);
            self.counters.plans_drawn += 1;
        }
        for (j, path) in self.plan_paths.iter().enumerate().filter(|_| draw) {
            let strip: Vec<[f32; 2]> = plan.q[j]
                .iter()
                .enumerate()
                .map(|(i, &q)| [(plan.t_k + i as f64 * plan.h) as f32, q as f32])
                .collect();
            self.rec.log(path.as_str(), &LineStrips2D::new([strip]))?;
        }
        if self
            .plan
            .push(p.deploy_tick, &[p.solve_time_us * 1e-3, p.cost])
        {
            self.plan.send(&self.rec)?;
        }
        if p.status() == Ok(PlanStatus::KeptPrevious) {
            self.rec.log(
                "events/planner",
                &TextLog::new(format!(
                    "plan {} for deploy tick {}: solve failed, previous plan kept",
                    plan.seq, p.deploy_tick
                ))
                .with_level(rerun::TextLogLevel::WARN),
            )?;
        }
        self.counters.plans += 1;
        Ok(Outcome::Logged)
    }

    /// A text line on every planner state change or new failure.
    pub fn on_planner_status(&mut self, s: &PlannerStatus) -> anyhow::Result<Outcome> {
        let state = match s.planner_state() {
            Ok(st) => st,
            Err(e) => return Ok(self.refuse(e)),
        };
        let key = (s.state, s.goal_id, s.failures);
        if self.planner == Some(key) {
            return Ok(Outcome::Logged);
        }
        let failed = self.planner.is_some_and(|(_, _, f)| s.failures > f);
        self.planner = Some(key);
        // Before its first state the planner has no tick (NO_TICK): log at the tick of its last
        // status that had one (0 at the start). Not the newest tick seen: the states that
        // arrived meanwhile put "Idle", "Pending" after the "Active" they came before.
        let tick = if s.tick == unstuck_msgs::NO_TICK {
            self.planner_tick.unwrap_or(0)
        } else {
            self.planner_tick = Some(s.tick);
            s.tick
        };
        self.at(tick);
        let mut text = format!(
            "planner {state:?}: goal {}, {} replans, {} failures",
            s.goal_id, s.replans, s.failures
        );
        let err = s.last_error.as_str();
        if failed && !err.is_empty() {
            text.push_str(": ");
            text.push_str(err);
        }
        let level = if failed {
            rerun::TextLogLevel::WARN
        } else {
            rerun::TextLogLevel::INFO
        };
        self.rec
            .log("events/planner", &TextLog::new(text).with_level(level))?;
        self.rec
            .log("planner/state", &Scalars::single(f64::from(s.state)))?;
        Ok(Outcome::Logged)
    }

    /// A mode switch: a text line and the mode as a scalar at the tick it takes effect.
    pub fn on_mode(&mut self, e: &ModeEvent) -> anyhow::Result<Outcome> {
        let (mode, previous, reason) = match e.validate() {
            Ok(v) => v,
            Err(err) => return Ok(self.refuse(err)),
        };
        if !e.tau_ext_max.is_finite() {
            return Ok(self.refuse(MsgError::NotFinite {
                msg: "mode",
                field: "tau_ext_max".into(),
                value: e.tau_ext_max,
            }));
        }
        if let Err(err) = self.mode_order.accept("mode", e.tick) {
            return Ok(self.refuse(err));
        }
        self.at(e.tick);
        let why = match reason {
            ModeReason::ExternalTorque => format!("external torque {:.2} Nm", e.tau_ext_max),
            ModeReason::OperatorRequest => "operator request".to_string(),
        };
        self.rec.log(
            "events/mode",
            &TextLog::new(format!(
                "mode {} → {} ({why}; switch {})",
                previous.name(),
                mode.name(),
                e.switches
            ))
            .with_level(if mode == Mode::Admittance {
                rerun::TextLogLevel::WARN
            } else {
                rerun::TextLogLevel::INFO
            }),
        )?;
        self.rec
            .log("mode/switched", &Scalars::single(f64::from(e.mode)))?;
        self.counters.mode_events += 1;
        Ok(Outcome::Logged)
    }

    /// A bridge event as a text line (safety events at WARN/ERROR). Returns its kind.
    pub fn on_bridge_event(
        &mut self,
        e: &BridgeEvent,
    ) -> anyhow::Result<Result<BridgeEventKind, MsgError>> {
        let kind = match e.event_kind() {
            Ok(k) => k,
            Err(err) => {
                self.counters.bad += 1;
                return Ok(Err(err));
            }
        };
        if kind == BridgeEventKind::Started && e.count > 1 {
            // The bridge restarted its clock: ticks start again.
            self.restart_orders();
        }
        self.see(e.tick);
        self.at(e.tick);
        let level = match kind {
            BridgeEventKind::Started | BridgeEventKind::Resumed | BridgeEventKind::Finished => {
                rerun::TextLogLevel::INFO
            }
            BridgeEventKind::SafeStop | BridgeEventKind::BadInput => rerun::TextLogLevel::WARN,
            BridgeEventKind::Reflex | BridgeEventKind::LockstepTimeout => {
                rerun::TextLogLevel::ERROR
            }
        };
        let detail = e.detail.as_str();
        let text = if detail.is_empty() {
            format!("{kind:?} (#{})", e.count)
        } else {
            format!("{kind:?} (#{}): {detail}", e.count)
        };
        self.rec
            .log("events/bridge", &TextLog::new(text).with_level(level))?;
        self.counters.bridge_events += 1;
        Ok(Ok(kind))
    }

    /// The bridge's run statistics as scalars at the report's tick. Returns `finished`.
    pub fn on_run_report(&mut self, r: &RunReport) -> anyhow::Result<Result<bool, MsgError>> {
        for (field, v) in [
            ("latency_p50_us", r.latency_p50_us),
            ("latency_p99_us", r.latency_p99_us),
            ("latency_max_us", r.latency_max_us),
        ] {
            if !v.is_finite() {
                self.counters.bad += 1;
                return Ok(Err(MsgError::NotFinite {
                    msg: "run_report",
                    field: field.into(),
                    value: v,
                }));
            }
        }
        if let Err(e) = check_finite("run_report", "final_q", &r.final_q) {
            self.counters.bad += 1;
            return Ok(Err(e));
        }
        self.see(r.tick);
        self.at(r.tick);
        for (path, v) in [
            ("run/missed_commands", r.missed_commands as f64),
            ("run/safe_stops", r.safe_stops as f64),
            ("run/reflexes", r.reflexes as f64),
            ("run/bad_commands", r.bad_commands as f64),
            ("run/rate_limited_commands", r.rate_limited_commands as f64),
            ("run/limit_violations", r.limit_violations as f64),
            ("run/latency_p99_us", r.latency_p99_us),
        ] {
            self.rec.log(path, &Scalars::single(v))?;
        }
        self.counters.run_reports += 1;
        Ok(Ok(r.finished == 1))
    }

    /// Sends every buffered row and waits up to `timeout` for the sinks to take it all (a sink
    /// that does not is a warning, not an error).
    pub fn flush(&mut self, timeout: Duration) -> anyhow::Result<()> {
        self.send_buffers()?;
        // A sink that cannot take everything in time (a viewer that is not there) is not a
        // failure of the recording: the file sink is local and has what was sent.
        if let Err(e) = self.rec.flush_with_timeout(timeout) {
            tracing::warn!("flush: {e} (a viewer may be missing part of the run)");
        }
        Ok(())
    }

    /// Hands every buffered row to Rerun (no waiting).
    pub fn send_buffers(&mut self) -> anyhow::Result<()> {
        self.state.send(&self.rec)?;
        self.trajectory.send(&self.rec)?;
        self.command.send(&self.rec)?;
        self.friction.send(&self.rec)?;
        self.plan.send(&self.rec)?;
        Ok(())
    }

    /// The end of the recording: the last path, a summary text line, then a flush.
    pub fn finish(&mut self, timeout: Duration) -> anyhow::Result<()> {
        for s in [
            Stream::State,
            Stream::Trajectory,
            Stream::Command,
            Stream::Friction,
        ] {
            self.end_drain(s, 0, usize::MAX);
        }
        let tick = self.last_tick;
        self.at(tick);
        if !self.path.is_empty() {
            self.log_path()?;
        }
        let c = self.counters;
        self.rec.log(
            "events/recorder",
            &TextLog::new(summary(&c)).with_level(if c.dropped_total() > 0 {
                rerun::TextLogLevel::WARN
            } else {
                rerun::TextLogLevel::INFO
            }),
        )?;
        self.rec.log(
            "deadlines/recorder_dropped",
            &Scalars::single(c.dropped_total() as f64),
        )?;
        self.flush(timeout)
    }
}

/// One line: what was recorded and what was lost.
pub fn summary(c: &Counters) -> String {
    format!(
        "recorded {} states, {} trajectories, {} commands, {} friction estimates, {} plans \
         ({} drawn), {} mode events, {} bridge events, {} friction stats, {} arm poses; dropped {} \
         (state {}, trajectory {}, command {}, friction {}); never published {} (state {}, \
         trajectory {}, command {}, friction {}); refused {}",
        c.received[0],
        c.received[1],
        c.received[2],
        c.received[3],
        c.plans,
        c.plans_drawn,
        c.mode_events,
        c.bridge_events,
        c.friction_stats,
        c.arm_poses,
        c.dropped_total(),
        c.dropped[0],
        c.dropped[1],
        c.dropped[2],
        c.dropped[3],
        c.missing.iter().sum::<u64>(),
        c.missing[0],
        c.missing[1],
        c.missing[2],
        c.missing[3],
        c.bad
    )
}

/// End-effector position (m) and ZYX Euler angles [yaw about z, pitch about y, roll about x]
/// (rad) from the link poses of the measured q (the flange, times the tool if set).
pub fn ee_position_zyx(
    panda: &ArmModel,
    poses: &[nalgebra::Isometry3<f64>; NJ + 1],
) -> ([f64; 3], [f64; 3]) {
    let ee = match panda.tool() {
        Some(t) => poses[NJ] * t,
        None => poses[NJ],
    };
    let p = ee.translation.vector;
    ([p.x, p.y, p.z], euler_zyx(&ee.rotation))
}

/// Continuous angles from wrapped ones (rad): each new value is moved by a whole number of
/// turns (±2π, ±4π, …) to lie within π of the previous continuous value, so a rotation through
/// ±π is a continuous curve instead of a 2π jump. The first value is kept as it is; a value
/// that is not finite is passed through and does not move the reference.
#[derive(Debug, Clone, Copy, Default)]
pub struct Unwrap<const N: usize> {
    prev: Option<[f64; N]>,
}

impl<const N: usize> Unwrap<N> {
    /// Nothing seen yet.
    pub fn new() -> Self {
        Unwrap { prev: None }
    }

    /// The continuous values of `wrapped`.
    pub fn next(&mut self, wrapped: [f64; N]) -> [f64; N] {
        let mut out = wrapped;
        let prev = self.prev.get_or_insert(wrapped);
        for ((o, p), &x) in out.iter_mut().zip(prev.iter_mut()).zip(wrapped.iter()) {
            if x.is_finite() && p.is_finite() {
                *o = unwrap_angle(*p, x);
                *p = *o;
            } else if x.is_finite() {
                *p = x;
            }
        }
        out
    }
}

/// `x` plus the whole number of turns that brings it within π of `prev` (both in rad).
pub fn unwrap_angle(prev: f64, x: f64) -> f64 {
    use std::f64::consts::TAU;
    x + TAU * ((prev - x) / TAU).round()
}

fn transform(pose: &nalgebra::Isometry3<f64>) -> Transform3D {
    let t = pose.translation.vector;
    let r: &UnitQuaternion<f64> = &pose.rotation;
    Transform3D::from_translation_rotation(
        [t.x as f32, t.y as f32, t.z as f32],
        rerun::Quaternion::from_xyzw([r.i as f32, r.j as f32, r.k as f32, r.w as f32]),
    )
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use std::f64::consts::TAU;

    use nalgebra::{Rotation3, Vector3};
    use rerun::log::{Chunk, LogMsg};
    use rerun::RecordingStreamBuilder;
    use unstuck_msgs::PlannerState;
    use unstuck_testkit::build;

    use super::*;

    fn recorder() -> (Recorder, rerun::sink::MemorySinkStorage) {
        recorder_of(unstuck_model::Arm::Panda)
    }

    fn recorder_of(arm: unstuck_model::Arm) -> (Recorder, rerun::sink::MemorySinkStorage) {
        let (rec, storage) = RecordingStreamBuilder::new("unstuck-test")
            .memory()
            .expect("memory stream");
        let config = RecorderConfig {
            batch_period: 0.05,
            ..Default::default()
        };
        let r = Recorder::new(rec, ArmModel::new(arm).unwrap(), config).unwrap();
        (r, storage)
    }

    /// Each arm is drawn with its own meshes: the FR3's eight (no hand), posed every 20 ticks,
    /// the Panda's nine; the mesh bytes are the vendored STL files of that arm.
    #[test]
    fn each_arm_is_drawn_with_its_meshes() {
        for (arm, n) in [(unstuck_model::Arm::Panda, 9), (unstuck_model::Arm::Fr3, 8)] {
            let (mut r, storage) = recorder_of(arm);
            for k in 0..40 {
                r.on_state(&state(k)).unwrap();
            }
            r.finish(Duration::from_secs(5)).unwrap();
            let all = chunks(&storage);
            let statics: std::collections::BTreeSet<&str> = all
                .iter()
                .filter(|(e, c)| c.is_static() && (e.starts_with("arm/link") || e == "arm/hand"))
                .map(|(e, _)| e.as_str())
                .collect();
            assert_eq!(statics.len(), n, "{arm}: {statics:?}");
            assert_eq!(
                statics.contains("arm/hand"),
                arm == unstuck_model::Arm::Panda
            );
            let posed = all
                .iter()
                .filter(|(e, c)| e == "arm/link7" && !c.is_static())
                .map(|(_, c)| c.num_rows())
                .sum::<usize>();
            assert_eq!(posed, 2, "{arm}: ticks 0 and 20");
            let file = format!(
                "{}/../../shared/model/robot/{}_description/meshes/collision/link7.stl",
                env!("CARGO_MANIFEST_DIR"),
                arm
            );
            assert_eq!(meshes(arm)[7].1, std::fs::read(file).unwrap().as_slice());
        }
    }

    /// The recording's chunks sent to the memory sink so far, with their entity paths (no
    /// leading `/`).
    fn chunks(storage: &rerun::sink::MemorySinkStorage) -> Vec<(String, Chunk)> {
        storage
            .take()
            .into_iter()
            .filter_map(|msg| match msg {
                LogMsg::ArrowMsg(store, arrow) if store.kind() == rerun::StoreKind::Recording => {
                    let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
                    let e = chunk.entity_path().to_string();
                    Some((e.trim_start_matches('/').to_string(), chunk))
                }
                _ => None,
            })
            .collect()
    }

    fn rows(storage: &rerun::sink::MemorySinkStorage) -> BTreeMap<String, usize> {
        let mut out = BTreeMap::new();
        for (e, chunk) in chunks(storage) {
            if !chunk.is_static() {
                *out.entry(e).or_default() += chunk.num_rows();
            }
        }
        out
    }

    fn state(k: u64) -> StateMsg {
        build::state(k)
            .q([0.1, -0.7, 0.2, -2.3, 0.1, 1.6, 0.8])
            .build()
    }

    #[test]
    fn ee_angles_rebuild_the_rotation_and_the_position_is_the_models() {
        let panda = ArmModel::panda().unwrap();
        for q in [
            [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785],
            [0.5, 0.3, -0.4, -1.5, 0.7, 2.0, -1.0],
            [-1.2, 1.0, 1.5, -0.5, -2.0, 0.5, 2.5],
        ] {
            let q = JointVec::from(q);
            let (p, [yaw, pitch, roll]) = ee_position_zyx(&panda, &panda.link_poses(&q));
            let ee = panda.ee_pose(&q);
            // Independent: R = Rz(yaw) · Ry(pitch) · Rx(roll) must be the pose's rotation.
            let r = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw)
                * Rotation3::from_axis_angle(&Vector3::y_axis(), pitch)
                * Rotation3::from_axis_angle(&Vector3::x_axis(), roll);
            let err = (r.matrix() - ee.rotation.to_rotation_matrix().matrix())
                .abs()
                .max();
            assert!(err < 1e-12, "rotation error {err}");
            let dp = (Vector3::from(p) - ee.translation.vector).norm();
            assert!(dp < 1e-12, "position error {dp}");
        }
    }

    /// The values logged to each `entity` (in the order sent), from the memory sink.
    fn scalars(
        storage: &rerun::sink::MemorySinkStorage,
        entities: &[&str],
    ) -> BTreeMap<String, Vec<f64>> {
        let component = Scalars::descriptor_scalars().component;
        let mut out = BTreeMap::new();
        for (e, chunk) in chunks(storage) {
            if entities.contains(&e.as_str()) {
                let v: &mut Vec<f64> = out.entry(e).or_default();
                for s in chunk.iter_slices::<f64>(component) {
                    v.extend_from_slice(s);
                }
            }
        }
        out
    }

    /// Wraps to (−π, π] (independent of `unwrap_angle`).
    fn wrap(a: f64) -> f64 {
        a.sin().atan2(a.cos())
    }

    #[test]
    fn a_rotation_through_pi_gives_continuous_zyx_angles_that_wrap_back_to_the_originals() {
        // Yaw sweeps 2.0 → 4.5 rad (through +π), roll −2.5 → −4.0 rad (through −π), pitch
        // wobbles: the angles as euler_zyx gives them jump by 2π; unwrapped they must follow
        // the sweep itself.
        let n = 1000;
        let mut unwrap = Unwrap::<3>::new();
        let (mut jumps, mut prev_wrapped) = (0, None::<[f64; 3]>);
        let mut prev_out = None::<[f64; 3]>;
        for i in 0..=n {
            let s = i as f64 / n as f64;
            let truth = [2.0 + 2.5 * s, 0.4 * (6.0 * s).sin(), -2.5 - 1.5 * s];
            let r = Rotation3::from_axis_angle(&Vector3::z_axis(), truth[0])
                * Rotation3::from_axis_angle(&Vector3::y_axis(), truth[1])
                * Rotation3::from_axis_angle(&Vector3::x_axis(), truth[2]);
            let wrapped = euler_zyx(&UnitQuaternion::from_rotation_matrix(&r));
            let out = unwrap.next(wrapped);
            for k in 0..3 {
                assert!(
                    (out[k] - truth[k]).abs() < 1e-9,
                    "step {i} angle {k}: {} vs the sweep's {}",
                    out[k],
                    truth[k]
                );
                assert!(
                    (wrap(out[k]) - wrapped[k]).abs() < 1e-9,
                    "step {i} angle {k}: {} does not wrap back to {}",
                    out[k],
                    wrapped[k]
                );
                if let (Some(pw), Some(po)) = (prev_wrapped, prev_out) {
                    if (wrapped[k] - pw[k]).abs() > 6.0 {
                        jumps += 1;
                    }
                    assert!((out[k] - po[k]).abs() < 0.05, "step {i} angle {k} jumps");
                }
            }
            prev_wrapped = Some(wrapped);
            prev_out = Some(out);
        }
        assert_eq!(
            jumps, 2,
            "the sweep crosses ±π once for yaw and once for roll"
        );
        // A value that is not finite passes through and leaves the reference alone.
        let mut u = Unwrap::<1>::new();
        assert_eq!(u.next([3.1]), [3.1]);
        assert!(u.next([f64::NAN])[0].is_nan());
        assert!((u.next([-3.1])[0] - (TAU - 3.1)).abs() < 1e-12);
    }

    #[test]
    fn the_recorder_logs_continuous_ee_angles_through_pi() {
        // The hand pointing down (roll ≈ π) and joint 6 swinging the hand through it: the
        // roll from euler_zyx flips between +π and −π, the logged one must not.
        let panda = ArmModel::panda().unwrap();
        let (mut r, storage) = recorder();
        let q_at = |k: u64| {
            let mut q = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];
            q[5] += 0.3 * (k as f64 * 0.02).sin();
            q
        };
        let mut wrapped_jumps = 0;
        let mut prev = None;
        for k in 0..400 {
            let mut s = state(k);
            s.q = q_at(k);
            let (_, zyx) = ee_position_zyx(&panda, &panda.link_poses(&JointVec::from(s.q)));
            if let Some(p) = prev {
                let p: [f64; 3] = p;
                wrapped_jumps += (0..3).filter(|&i| (zyx[i] - p[i]).abs() > 6.0).count();
            }
            prev = Some(zyx);
            assert_eq!(r.on_state(&s).unwrap(), Outcome::Logged);
        }
        assert!(wrapped_jumps > 0, "the poses cross ±π");
        r.finish(Duration::from_secs(5)).unwrap();
        let names = [
            "ee/orientation/yaw_z",
            "ee/orientation/pitch_y",
            "ee/orientation/roll_x",
        ];
        let logged = scalars(&storage, &names);
        for name in names {
            let v = &logged[name];
            assert_eq!(v.len(), 400, "{name}");
            let max_step = v
                .windows(2)
                .map(|w| (w[1] - w[0]).abs())
                .fold(0.0, f64::max);
            assert!(max_step < 0.1, "{name} steps by {max_step} rad");
        }
    }

    #[test]
    fn planner_states_before_the_first_state_are_logged_before_the_first_plan() {
        let (mut r, storage) = recorder();
        for k in 0..3 {
            r.on_state(&state(k)).unwrap();
        }
        let status = |tick: u64, st: PlannerState| {
            build::planner_status(tick)
                .state(st)
                .goal_id(u64::from(st != PlannerState::Idle))
                .t_f(5.0)
                .build()
        };
        // Idle and Pending (no tick yet) arrive after states 0..2; Active answers state 0.
        for st in [
            status(unstuck_msgs::NO_TICK, PlannerState::Idle),
            status(unstuck_msgs::NO_TICK, PlannerState::Pending),
            status(0, PlannerState::Active),
        ] {
            assert_eq!(r.on_planner_status(&st).unwrap(), Outcome::Logged);
        }
        r.finish(Duration::from_secs(5)).unwrap();
        let mut times = Vec::new();
        for msg in storage.take() {
            if let LogMsg::ArrowMsg(store, arrow) = msg {
                if store.kind() != rerun::StoreKind::Recording {
                    continue;
                }
                let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
                if chunk.entity_path().to_string().trim_start_matches('/') == "planner/state" {
                    let t = &chunk.timelines()[&rerun::TimelineName::from(TIMELINE)];
                    times.extend_from_slice(t.times_raw());
                }
            }
        }
        assert_eq!(
            times,
            vec![0, 0, 0],
            "in the order they happened, none after Active"
        );
    }

    #[test]
    fn the_blueprint_comes_whole_with_the_3d_camera_and_is_activated() {
        let (_r, storage) = recorder();
        let msgs = storage.take();
        let command = msgs
            .iter()
            .find_map(|m| match m {
                LogMsg::BlueprintActivationCommand(c) => Some(c.clone()),
                _ => None,
            })
            .expect("an activation command");
        assert!(command.make_active && command.make_default);
        let mut entities = Vec::new();
        for m in &msgs {
            if let LogMsg::ArrowMsg(id, arrow) = m {
                if *id == command.blueprint_id {
                    let chunk = Chunk::from_arrow_msg(arrow).unwrap();
                    entities.push(chunk.entity_path().to_string());
                }
            }
        }
        // The layout itself and the camera added to it, in the activated blueprint.
        for part in ["viewport", "time_panel", "EyeControls3D"] {
            assert!(
                entities.iter().any(|e| e.ends_with(part)),
                "{part} missing from {entities:?}"
            );
        }
        // …sent before the command that activates it.
        let at = |pred: &dyn Fn(&LogMsg) -> bool| msgs.iter().position(pred).unwrap();
        assert!(
            at(&|m| matches!(m, LogMsg::ArrowMsg(id, _) if *id == command.blueprint_id))
                < at(&|m| matches!(m, LogMsg::BlueprintActivationCommand(_)))
        );
    }

    #[test]
    fn gaps_are_counted_and_bad_messages_change_nothing() {
        let (mut r, storage) = recorder();
        for k in 0..100 {
            assert_eq!(r.on_state(&state(k)).unwrap(), Outcome::Logged);
        }
        assert_eq!(r.on_state(&state(150)).unwrap(), Outcome::Gap(50));
        // Read a full buffer: the recorder lost them.
        assert_eq!(r.end_drain(Stream::State, 256, 256), Some((50, true)));
        assert_eq!(r.end_drain(Stream::State, 256, 256), None);
        assert_eq!(r.on_state(&state(153)).unwrap(), Outcome::Gap(2));
        // Fewer than a buffer: nothing was overwritten, the publisher skipped them.
        assert_eq!(r.end_drain(Stream::State, 3, 256), Some((2, false)));
        for k in 154..200 {
            r.on_state(&state(k)).unwrap();
        }
        // Stale, out of order, NaN: refused.
        assert!(matches!(
            r.on_state(&state(120)).unwrap(),
            Outcome::Refused(_)
        ));
        let mut bad = state(200);
        bad.dq[3] = f64::NAN;
        assert!(matches!(r.on_state(&bad).unwrap(), Outcome::Refused(_)));
        // …and the NaN state did not take tick 200.
        assert_eq!(r.on_state(&state(200)).unwrap(), Outcome::Logged);
        let c = *r.counters();
        assert_eq!(c.received[0], 149);
        assert_eq!(c.dropped, [50, 0, 0, 0]);
        assert_eq!(c.missing, [2, 0, 0, 0]);
        assert_eq!(c.bad, 2);
        r.finish(Duration::from_secs(5)).unwrap();
        let rows = rows(&storage);
        assert_eq!(rows["joints/j1/q/measured"], 149);
        assert_eq!(rows["ee/orientation/roll_x"], 149);
        // Arm every 20 ticks of the accepted ones: 0, 20, …, 80, 150, 170, 190.
        assert_eq!(rows["arm/link3"], 8);
        assert!(rows["events/recorder"] >= 2, "gap line and summary");
    }

    #[test]
    fn a_plan_every_tick_is_logged_and_drawn_once_per_plan_period() {
        let (mut r, storage) = recorder();
        let plan = |k: u64| {
            build::plan(k)
                .hold(state(k).q)
                .with(|m| m.plan.seq = k + 1)
                .next_deploy_tick(k + 1)
                .solve_time_us(20.0)
                .cost(1.0)
                .build()
        };
        // `[planner] metaperiod = 0.001`: a plan deployed at every tick, 100 ticks.
        for k in 1..=100 {
            assert_eq!(r.on_plan(&plan(k)).unwrap(), Outcome::Logged);
        }
        let c = *r.counters();
        assert_eq!(c.plans, 100, "every plan's solve time and cost");
        // plan_period 0.01 s: ticks 1, 11, …, 91.
        assert_eq!(c.plans_drawn, 10);
        r.finish(Duration::from_secs(5)).unwrap();
        let rows = rows(&storage);
        assert_eq!(rows["planner/solve_time_ms"], 100);
        assert_eq!(rows["planner/cost"], 100);
        assert_eq!(rows["plans/j7"], 10);
    }

    #[test]
    fn refused_events_and_reports_are_counted() {
        let (mut r, _storage) = recorder();
        let mut e = build::mode_event(5).tau_ext_max(10.0).build();
        assert_eq!(r.on_mode(&e).unwrap(), Outcome::Logged);
        assert!(
            matches!(r.on_mode(&e).unwrap(), Outcome::Refused(_)),
            "same tick"
        );
        e.tick = 6;
        e.mode = 9;
        assert!(matches!(r.on_mode(&e).unwrap(), Outcome::Refused(_)));
        let ev = build::bridge_event(1, BridgeEventKind::Started)
            .with(|e| e.kind = 77)
            .build();
        assert!(r.on_bridge_event(&ev).unwrap().is_err());
        let mut t = build::trajectory(1).goal_id(1).jacobian_rank(9).build();
        assert!(matches!(r.on_trajectory(&t).unwrap(), Outcome::Refused(_)));
        t.jacobian_rank = 6;
        assert_eq!(r.on_trajectory(&t).unwrap(), Outcome::Logged);
        assert_eq!(r.counters().bad, 4);
        assert_eq!(r.counters().mode_events, 1);
    }

    #[test]
    fn the_dispersion_is_logged_for_the_runs_near_zero() {
        // Four bins, σ 1, 2, 4, 8 Nm: with the run's near_zero = 0.05 rad/s the middle two are
        // near zero (3 Nm) and the outer two elsewhere (4.5 Nm); the default 0.02 would put
        // every bin elsewhere.
        let (mut r, storage) = recorder();
        r.config.near_zero = 0.05;
        let mut b =
            unstuck_testkit::build::friction_stats(500).edges(&[-0.1, -0.04, 0.0, 0.04, 0.1]);
        for (k, std) in [1.0, 2.0, 4.0, 8.0].into_iter().enumerate() {
            b = b.bin(0, k, 10, 0.0, std);
        }
        let m = b.build();
        assert_eq!(r.on_friction_stats(&m).unwrap(), Outcome::Logged);
        r.finish(Duration::from_secs(5)).unwrap();
        let names = [
            "friction/dispersion/j1/near_zero",
            "friction/dispersion/j1/elsewhere",
        ];
        let logged = scalars(&storage, &names);
        assert_eq!(logged[names[0]], vec![3.0]);
        assert_eq!(logged[names[1]], vec![4.5]);
    }
}
