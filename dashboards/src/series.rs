//! [`Series`]: the per-tick quantities of a run that the figures need, recorded from the topics
//! the launcher reads, saved as `series.csv` (+ `friction_stats.csv`) in the run directory.

use std::collections::VecDeque;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use unstuck_model::{euler_zyx, ArmModel, JointVec};
use unstuck_msgs::{
    FrictionStatsMsg, Mode, ModeEvent, StateMsg, TickOrder, TrajectoryMsg, MAX_VELOCITY_BINS, NJ,
};

/// File name of the time series in a run directory.
pub const SERIES_FILE: &str = "series.csv";
/// File name of the last friction statistics in a run directory.
pub const FRICTION_FILE: &str = "friction_stats.csv";

/// How many trajectory messages may wait for their state. An observer drains the states, then
/// the trajectories; in a fast lockstep run the shaper answers several newer states meanwhile
/// (one such slot lost 44 ticks of a run at 1 ms replanning).
const EARLY_MAX: usize = 1024;

/// Why a series could not be built or saved.
#[derive(Debug, thiserror::Error)]
pub enum SeriesError {
    /// The robot model did not load.
    #[error("robot model: {0}")]
    Model(String),
    /// A file could not be written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

/// One tick of the run.
#[derive(Debug, Clone, Copy)]
struct Row {
    tick: u64,
    time: f64,
    q: [f64; NJ],
    dq: [f64; NJ],
    /// q̇_MPC, q̇_NS, q̇_ref of the trajectory message answering this state (NaN until it comes).
    dq_mpc: [f64; NJ],
    dq_ns: [f64; NJ],
    dq_ref: [f64; NJ],
}

/// Counters of what was dropped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SeriesCounters {
    /// States rejected: invalid, stale or out of order.
    pub bad_states: u64,
    /// Trajectory messages rejected: invalid, or answering no recorded tick.
    pub bad_trajectories: u64,
    /// Mode events rejected (unknown codes).
    pub bad_modes: u64,
    /// Friction statistics rejected (inconsistent).
    pub bad_friction_stats: u64,
}

/// The files [`Series::save`] wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SavedFiles {
    /// `series.csv`.
    pub series: PathBuf,
    /// `friction_stats.csv`, when friction statistics arrived.
    pub friction: Option<PathBuf>,
}

/// The per-tick record of a run (states, the shaper's references, mode switches) and the last
/// friction statistics. Every input is validated; a bad one is dropped and counted.
///
/// The end-effector pose is computed at [`Series::save`] (forward kinematics of the measured q),
/// so recording costs one row copy per tick.
#[derive(Debug)]
pub struct Series {
    panda: ArmModel,
    rows: Vec<Row>,
    order: TickOrder,
    /// (tick at which it takes effect, mode), in arrival order.
    modes: Vec<(u64, Mode)>,
    initial_mode: Mode,
    /// Trajectories that arrived before the states they answer, in tick order.
    early: VecDeque<TrajectoryMsg>,
    friction: Option<Box<FrictionStatsMsg>>,
    counters: SeriesCounters,
}

impl Series {
    /// An empty series with the vendored Panda model; room for `capacity` ticks before growing.
    pub fn new(capacity: usize) -> Result<Self, SeriesError> {
        let model = ArmModel::panda().map_err(|e| SeriesError::Model(e.to_string()))?;
        Ok(Self::with_panda(model, capacity))
    }

    /// An empty series computing the end-effector pose with `panda` (any arm's model, e.g.
    /// with a tool set).
    pub fn with_panda(panda: ArmModel, capacity: usize) -> Self {
        Series {
            panda,
            rows: Vec::with_capacity(capacity),
            order: TickOrder::new(),
            modes: Vec::new(),
            initial_mode: Mode::Trajectory,
            early: VecDeque::with_capacity(EARLY_MAX),
            friction: None,
            counters: SeriesCounters::default(),
        }
    }

    /// Records one measured state. Invalid, stale or repeated ticks are dropped and counted.
    pub fn on_state(&mut self, s: &StateMsg) {
        if s.validate().is_err() || self.order.accept("state", s.tick).is_err() {
            self.counters.bad_states += 1;
            return;
        }
        let nan = [f64::NAN; NJ];
        let mut row = Row {
            tick: s.tick,
            time: s.time,
            q: s.q,
            dq: s.dq,
            dq_mpc: nan,
            dq_ns: nan,
            dq_ref: nan,
        };
        // Waiting trajectories for older ticks will never find their state.
        while self.early.front().is_some_and(|t| t.tick < s.tick) {
            self.early.pop_front();
            self.counters.bad_trajectories += 1;
        }
        if self.early.front().is_some_and(|t| t.tick == s.tick) {
            if let Some(t) = self.early.pop_front() {
                fill(&mut row, &t);
            }
        }
        self.rows.push(row);
    }

    /// Records the shaper's reference for the state tick it answers (`t.tick`). One that
    /// arrives before its state is held until that state comes.
    pub fn on_trajectory(&mut self, t: &TrajectoryMsg) {
        if t.validate().is_err() {
            self.counters.bad_trajectories += 1;
            return;
        }
        let newest = self.rows.last().map(|r| r.tick);
        if newest.is_none_or(|n| t.tick > n) {
            if self.early.back().is_some_and(|b| b.tick >= t.tick) || self.early.len() == EARLY_MAX
            {
                self.counters.bad_trajectories += 1;
            } else {
                self.early.push_back(*t);
            }
            return;
        }
        // Rows are in strictly increasing tick order (`TickOrder`): a trajectory finds its
        // state however many newer states the observer read first.
        match self.rows.binary_search_by_key(&t.tick, |r| r.tick) {
            Ok(k) => fill(&mut self.rows[k], t),
            Err(_) => self.counters.bad_trajectories += 1,
        }
    }

    /// Records a mode switch (it takes effect at `e.tick`).
    pub fn on_mode(&mut self, e: &ModeEvent) {
        match e.validate() {
            Ok((mode, previous, _)) => {
                if self.modes.is_empty() {
                    self.initial_mode = previous;
                }
                self.modes.push((e.tick, mode));
            }
            Err(_) => self.counters.bad_modes += 1,
        }
    }

    /// Keeps the friction statistics (the newest one is saved).
    pub fn on_friction_stats(&mut self, m: &FrictionStatsMsg) {
        if unstuck_friction::validate_stats(m).is_err() {
            self.counters.bad_friction_stats += 1;
            return;
        }
        match &mut self.friction {
            Some(f) if f.tick > m.tick => self.counters.bad_friction_stats += 1,
            Some(f) => **f = *m,
            None => self.friction = Some(Box::new(*m)),
        }
    }

    /// Ticks recorded.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// No tick recorded yet.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// What was dropped.
    pub fn counters(&self) -> SeriesCounters {
        self.counters
    }

    /// Writes `series.csv` and, when friction statistics arrived, `friction_stats.csv` into
    /// `dir` (created if missing). Columns: see the crate README.
    pub fn save(&self, dir: &Path) -> Result<SavedFiles, SeriesError> {
        std::fs::create_dir_all(dir).map_err(|source| SeriesError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        let series = dir.join(SERIES_FILE);
        write_file(&series, |w| self.write_series(w))?;
        let friction = match &self.friction {
            Some(m) => {
                let path = dir.join(FRICTION_FILE);
                write_file(&path, |w| write_friction(w, m))?;
                Some(path)
            }
            None => None,
        };
        Ok(SavedFiles { series, friction })
    }

    fn write_series(&self, w: &mut dyn std::io::Write) -> std::io::Result<()> {
        writeln!(w, "{}", series_header())?;
        let mut modes = self.modes.clone();
        modes.sort_by_key(|m| m.0);
        let mut next = 0;
        let mut mode = self.initial_mode;
        let mut line = String::with_capacity(1024);
        for r in &self.rows {
            while next < modes.len() && modes[next].0 <= r.tick {
                mode = modes[next].1;
                next += 1;
            }
            let pose = self.panda.ee_pose(&JointVec::from(r.q));
            let p = pose.translation.vector;
            let e = euler_zyx(&pose.rotation);
            line.clear();
            let _ = write!(line, "{},{:.3}", r.tick, r.time);
            for v in [&r.q, &r.dq, &r.dq_mpc, &r.dq_ns, &r.dq_ref] {
                push_values(&mut line, v);
            }
            push_values(&mut line, &[p.x, p.y, p.z, e[0], e[1], e[2]]);
            let _ = write!(line, ",{}", mode as u32);
            writeln!(w, "{line}")?;
        }
        Ok(())
    }
}

/// The header of `series.csv`.
pub fn series_header() -> String {
    let mut h = String::from("tick,time");
    for prefix in ["q", "dq", "dq_mpc", "dq_ns", "dq_ref"] {
        for j in 1..=NJ {
            let _ = write!(h, ",{prefix}{j}");
        }
    }
    h.push_str(",ee_x,ee_y,ee_z,ee_rz,ee_ry,ee_rx,mode");
    h
}

/// The header of `friction_stats.csv`.
pub const FRICTION_HEADER: &str = "tick,joint,bin,lo,hi,count,mean,std";

fn fill(row: &mut Row, t: &TrajectoryMsg) {
    row.dq_mpc = t.dq_mpc;
    row.dq_ns = t.dq_ns;
    row.dq_ref = t.dq_ref;
}

fn push_values(line: &mut String, v: &[f64]) {
    for x in v {
        if x.is_finite() {
            let _ = write!(line, ",{x:.7}");
        } else {
            line.push_str(",NaN");
        }
    }
}

fn write_friction(w: &mut dyn std::io::Write, m: &FrictionStatsMsg) -> std::io::Result<()> {
    writeln!(w, "{FRICTION_HEADER}")?;
    let bins = (m.bins as usize).min(MAX_VELOCITY_BINS);
    for j in 0..NJ {
        for b in 0..bins {
            writeln!(
                w,
                "{},{},{},{},{},{},{:.7},{:.7}",
                m.tick,
                j + 1,
                b,
                m.edges[b],
                m.edges[b + 1],
                m.count[j][b],
                m.mean[j][b],
                m.std[j][b]
            )?;
        }
    }
    Ok(())
}

fn write_file(
    path: &Path,
    body: impl FnOnce(&mut dyn std::io::Write) -> std::io::Result<()>,
) -> Result<(), SeriesError> {
    let io = |source| SeriesError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::create(path).map_err(io)?;
    let mut w = std::io::BufWriter::new(file);
    body(&mut w).map_err(io)?;
    w.flush().map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;
    use unstuck_testkit::build;

    fn state(tick: u64, q0: f64) -> StateMsg {
        build::state(tick)
            .q([q0, 0.0, 0.0, -1.5, 0.0, 1.5, 0.7])
            .build()
    }

    fn traj(tick: u64, v: f64) -> TrajectoryMsg {
        build::trajectory(tick)
            .goal_id(1)
            .dq_mpc([v; NJ])
            .dq_ns([2.0 * v; NJ])
            .dq_ref([3.0 * v; NJ])
            .jacobian_rank(6)
            .nullspace_on(true)
            .build()
    }

    #[test]
    fn trajectories_join_their_state_tick_and_bad_input_is_counted() {
        let mut s = Series::with_panda(ArmModel::panda().unwrap(), 8);
        s.on_state(&state(0, 0.0));
        s.on_trajectory(&traj(0, 0.1));
        s.on_state(&state(1, 0.0));
        s.on_state(&state(1, 0.0)); // repeated
        let mut bad = state(2, 0.0);
        bad.q[2] = f64::NAN;
        s.on_state(&bad);
        s.on_trajectory(&traj(2, 0.2)); // before its state
        s.on_state(&state(2, 0.0));
        s.on_trajectory(&traj(40, 0.3)); // early, then superseded by a stale one
        s.on_state(&state(41, 0.0));
        let mut t = traj(1, 0.0);
        t.dq_ref[0] = f64::INFINITY;
        s.on_trajectory(&t);
        assert_eq!(s.len(), 4);
        assert_eq!(s.rows[0].dq_ref[0], 0.30000000000000004);
        assert!(s.rows[1].dq_ref[0].is_nan());
        assert_eq!(s.rows[2].dq_mpc[6], 0.2);
        assert!(s.rows[3].dq_mpc[0].is_nan());
        let c = s.counters();
        assert_eq!(c.bad_states, 2);
        assert_eq!(c.bad_trajectories, 2);
    }

    #[test]
    fn trajectories_find_their_state_whatever_the_order_of_reading() {
        let mut s = Series::with_panda(ArmModel::panda().unwrap(), 8);
        s.on_state(&state(0, 0.0));
        // The observer drained state 0, then finds the trajectories of ticks 0..=3.
        for k in 0..=3 {
            s.on_trajectory(&traj(k, 0.1 * (k + 1) as f64));
        }
        for k in 1..=3 {
            s.on_state(&state(k, 0.0));
        }
        assert_eq!(s.len(), 4);
        for (k, row) in s.rows.iter().enumerate() {
            assert!(
                (row.dq_mpc[0] - 0.1 * (k + 1) as f64).abs() < 1e-12,
                "tick {k}"
            );
        }
        assert_eq!(s.counters().bad_trajectories, 0);
        // The observer read 200 newer states before the trajectory of tick 4.
        for k in 4..204 {
            s.on_state(&state(k, 0.0));
        }
        s.on_trajectory(&traj(4, 0.5));
        assert_eq!(s.rows[4].dq_mpc[0], 0.5);
        assert_eq!(s.counters().bad_trajectories, 0);
    }

    #[test]
    fn saved_series_has_the_header_columns_modes_and_forward_kinematics() {
        let panda = ArmModel::panda().unwrap();
        let mut s = Series::with_panda(panda.clone(), 8);
        for k in 0..5 {
            s.on_state(&state(k, 0.1 * k as f64));
        }
        s.on_mode(&build::mode_event(3).tau_ext_max(9.0).build());
        // An unknown mode code: counted, not recorded.
        let unknown = build::mode_event(3).switches(2).with(|e| e.mode = 7);
        s.on_mode(&unknown.build());
        let dir = std::env::temp_dir().join(format!("dash-series-{}", std::process::id()));
        let files = s.save(&dir).unwrap();
        assert!(files.friction.is_none());
        assert_eq!(s.counters().bad_modes, 1);
        let text = std::fs::read_to_string(&files.series).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 6);
        let header: Vec<&str> = lines[0].split(',').collect();
        assert_eq!(header.len(), 2 + 5 * NJ + 6 + 1);
        let modes: Vec<&str> = lines[1..]
            .iter()
            .map(|l| l.rsplit(',').next().unwrap())
            .collect();
        assert_eq!(modes, ["0", "0", "0", "1", "1"]);
        // Independent FK check: the pose the model gives for row 4's q.
        let row: Vec<f64> = lines[5].split(',').map(|v| v.parse().unwrap()).collect();
        let col = |name: &str| row[header.iter().position(|h| *h == name).unwrap()];
        let q = JointVec::from([0.4, 0.0, 0.0, -1.5, 0.0, 1.5, 0.7]);
        let pose = panda.ee_pose(&q);
        assert!((col("ee_x") - pose.translation.x).abs() < 1e-6);
        assert!((col("ee_z") - pose.translation.z).abs() < 1e-6);
        let (_, _, yaw) = pose.rotation.euler_angles();
        assert!((col("ee_rz") - yaw).abs() < 1e-6);
        assert!(col("dq_ref3").is_nan());
        std::fs::remove_dir_all(&dir).ok();
    }
}
