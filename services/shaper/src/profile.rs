//! The `"sustained"` null-space profile: the scale s(t) of the unit null-space vector q̇_nsu
//! chosen tick by tick so that every joint the null space can move stays above the stiction
//! threshold, where the paper's sine (eq. 18) spends long stretches near zero.
//!
//! The reference is q̇_ref = q̇_MPC + s q̇_nsu (eq. 19). Per tick, with v = q̇_MPC:
//!
//! 1. **Movable joints** M = {i : |q̇_nsu,i| ≥ `movable`}: the ones the null space can move.
//! 2. **Target speed.** Of the direction σ = ±1 in force, the smallest magnitude S ≥ S_base =
//!    `min_speed` / min_{i∈M} |q̇_nsu,i| for which every movable joint runs at least
//!    `min_speed`: |vᵢ + σ S q̇_nsu,i| ≥ `min_speed`. Each joint rules out one open interval of S
//!    (where the null-space motion would cancel the MPC's), so the answer is S_base or the upper
//!    end of one of the intervals: 1-D interval elimination over 7 joints.
//! 3. **Budget.** S ≤ α and vᵢ ± S q̇_nsu,i within joint i's velocity bounds at the measured q
//!    (±q̇_max,i on a Panda, narrower near the ends of an FR3's joints: `Limits::dq_bounds`; the
//!    planner keeps α of velocity free, Sec. II-B); |ṡ| ≤ min(`accel`, minᵢ (q̈_max,i − |q̈_MPC,i|)/|q̇_nsu,i|) and |s̈| ≤
//!    min(`jerk`, minᵢ (jerk_max,i − |jerk_MPC,i|)/|q̇_nsu,i|): what the MPC's motion leaves of
//!    the acceleration and jerk limits (each at least a tenth of the setting, so that the motion
//!    can always end; the supervisor's gate holds the limits in any case).
//! 4. **Direction.** σ reverses when (a) the null-space coordinate φ = ∫ s dt would pass
//!    ±`excursion` before s can stop (this bounds how far the configuration wanders along the
//!    self-motion manifold, and makes the reversals periodic but few: one per 2·`excursion`/S
//!    seconds), (b) a joint would come within [`POSITION_MARGIN`] of a position limit before s
//!    can stop, or (c) no S within budget keeps every movable joint moving in this direction but
//!    one does in the other, at most once per [`MIN_DWELL`]. Blocked both ways (joints pinned
//!    at opposite limits): s goes to 0.
//! 5. **Ending.** Once the time left before T_F is within twice the stopping time (plus 50 ms), the
//!    target is 0, so that the last command of the window is 0 as with the paper's sine.
//! 6. **Tracking.** s follows the target as a jerk-limited double integrator: the rate ṡ is driven
//!    towards the braking curve sign(e)·min(a, √(2 j |e|), |e|/Δt) (e the error to the target),
//!    s̈ clamped to ±j, ṡ to ±a. A reversal is thus a fast constant-acceleration sweep through 0
//!    (2S/a seconds, a few tens of ms), not a sine's slow crossing.
//!
//! The unit vector itself is the paper's (eq. 17, sampled every `nullspace_period`, sign kept
//! continuous), so the profile inherits its behaviour at singular configurations. The shape —
//! cruise at a chosen speed, reverse at a bound with a jerk-limited S-curve — is the classic
//! time-optimal point-to-point velocity profile with bounded acceleration and jerk (e.g.
//! Biagiotti & Melchiorri, *Trajectory Planning for Automatic Machines and Robots*, 2008, ch. 3)
//! applied to the scalar null-space coordinate; the choice of speed against stiction follows the
//! paper's own threshold argument (Sec. II-B).

use unstuck_model::{JointVec, Limits, NJ};
use unstuck_msgs::TICK;

/// Distance kept between a joint and its position limits by the null-space motion (rad).
pub const POSITION_MARGIN: f64 = 0.15;
/// Shortest time between two reversals chosen only to avoid a cancelled joint (s).
pub const MIN_DWELL: f64 = 0.5;
/// A joint whose total velocity has to change sign is given CROSSING × `min_speed` on the far
/// side.
pub const CROSSING: f64 = 3.0;
/// Time kept in hand when ending before T_F, on top of twice the stopping time (s).
const END_MARGIN: f64 = 0.05;

/// The profile's settings (`[shaper]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SustainedSettings {
    /// Largest |s| (rad/s): the velocity margin the planner keeps (α).
    pub alpha: f64,
    /// Speed every movable joint is kept at or above (rad/s).
    pub min_speed: f64,
    /// Smallest |q̇_nsu,i| of a joint the profile keeps moving.
    pub movable: f64,
    /// Bound on the null-space coordinate |∫ s dt| (rad).
    pub excursion: f64,
    /// Largest |ṡ| (rad/s²).
    pub accel: f64,
    /// Largest |s̈| (rad/s³).
    pub jerk: f64,
}

/// What the MPC's motion does at this tick, and where the arm is.
#[derive(Debug, Clone, Copy)]
pub struct TickInput<'a> {
    /// The unit null-space vector in force.
    pub unit: &'a JointVec,
    /// Measured joint positions (rad).
    pub q: &'a JointVec,
    /// q̇_MPC over this tick (rad/s).
    pub dq: &'a [f64; NJ],
    /// Measured joint velocities (rad/s).
    pub measured: &'a [f64; NJ],
    /// q̈_MPC (rad/s²).
    pub ddq: &'a [f64; NJ],
    /// The plan's jerk (rad/s³).
    pub jerk: &'a [f64; NJ],
    /// Time left to the end of the window, T_F − t (s).
    pub remaining: f64,
}

/// The state of the profile for one goal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sustained {
    s: f64,
    ds: f64,
    phi: f64,
    sigma: f64,
    since_reversal: f64,
    reversals: u64,
}

impl Default for Sustained {
    fn default() -> Self {
        Sustained {
            s: 0.0,
            ds: 0.0,
            phi: 0.0,
            sigma: 1.0,
            // The first direction is free to choose.
            since_reversal: MIN_DWELL,
            reversals: 0,
        }
    }
}

impl Sustained {
    /// The scale s (rad/s) in force.
    pub fn scale(&self) -> f64 {
        self.s
    }

    /// The null-space coordinate φ = ∫ s dt (rad).
    pub fn coordinate(&self) -> f64 {
        self.phi
    }

    /// Direction reversals so far (the first choice of direction not counted).
    pub fn reversals(&self) -> u64 {
        self.reversals
    }

    /// Advances one tick and returns s for the step t → t + 1 ms.
    pub fn step(&mut self, set: &SustainedSettings, limits: &Limits, inp: &TickInput) -> f64 {
        let u = inp.unit;
        // 3. The budget the MPC's motion leaves.
        let mut s_cap = set.alpha;
        let mut a_cap = set.accel;
        let mut j_cap = set.jerk;
        for i in 0..NJ {
            let w = u[i].abs();
            if w < 1e-9 {
                continue;
            }
            // The velocity bound at the measured q (position-dependent on an FR3), either way.
            let (lo, hi) = limits.dq_bounds_joint(i, inp.q[i]);
            let room = (hi - inp.dq[i]).min(inp.dq[i] - lo);
            s_cap = s_cap.min(room.max(0.0) / w);
            a_cap = a_cap.min((limits.ddq_max[i] - inp.ddq[i].abs()).max(0.0) / w);
            j_cap = j_cap.min((limits.jerk_max[i] - inp.jerk[i].abs()).max(0.0) / w);
        }
        let a_cap = a_cap.max(0.1 * set.accel);
        let j_cap = j_cap.max(0.1 * set.jerk);
        let stop_time = self.s.abs() / a_cap + a_cap / j_cap;
        // Distance φ still travels while s brakes to 0 (a bound: the jerk phases counted whole).
        let stop_dist = self.s * self.s / (2.0 * a_cap) + self.s.abs() * a_cap / j_cap;

        let target = if inp.remaining <= 2.0 * stop_time + END_MARGIN {
            // 5. Ending.
            0.0
        } else {
            self.choose(set, limits, inp, s_cap, stop_dist)
        };

        // 6. Jerk-limited tracking of the target.
        let e = target - self.s;
        let ds_goal = e.signum()
            * a_cap
                .min((2.0 * j_cap * e.abs()).sqrt())
                .min(e.abs() / TICK);
        let dds = ((ds_goal - self.ds) / TICK).clamp(-j_cap, j_cap);
        self.ds = (self.ds + dds * TICK).clamp(-set.accel, set.accel);
        self.s += self.ds * TICK;
        self.phi += self.s * TICK;
        self.since_reversal += TICK;
        self.s
    }

    /// Steps 2 and 4: the direction and the target s (signed).
    fn choose(
        &mut self,
        set: &SustainedSettings,
        limits: &Limits,
        inp: &TickInput,
        s_cap: f64,
        stop_dist: f64,
    ) -> f64 {
        let sigma = self.sigma;
        // Only while s moves in the direction in force (not in the middle of a reversal).
        let heading = self.s == 0.0 || self.s.signum() == sigma;
        let blocked = |d: f64| blocked(limits, inp, d, if heading { stop_dist } else { 0.0 });
        let (here, there) = (blocked(sigma), blocked(-sigma));
        if here && there {
            return 0.0;
        }
        let past_excursion = heading && sigma * self.phi + stop_dist >= set.excursion;
        let mut reverse = here || (past_excursion && !there);
        let speed = |d: f64| speed_for(set, inp, d, s_cap);
        let mut found = speed(sigma);
        if !reverse && found.is_none() && self.since_reversal >= MIN_DWELL && !there {
            // Reversing to free a cancelled joint must not make another one cross 0: each
            // crossing costs tens of ms of stiction.
            reverse = speed(-sigma).is_some_and(|x| !crosses(set, inp, -sigma * x));
        }
        if reverse {
            tracing::debug!(
                here,
                past_excursion,
                phi = self.phi,
                s = self.s,
                cancelled = found.is_none(),
                "null-space reversal"
            );
            // The first choice at s = 0 is not a reversal of a motion.
            if self.s != 0.0 || self.reversals > 0 || self.phi != 0.0 {
                self.reversals += 1;
            }
            self.sigma = -sigma;
            self.since_reversal = 0.0;
            found = speed(self.sigma);
        }
        self.sigma * found.unwrap_or_else(|| best_effort(set, inp, self.sigma, s_cap))
    }
}

/// When no S in [S_base, s_cap] keeps every joint out of its band: of 0, s_cap and the band
/// edges, the S that leaves the slowest movable joint fastest, a joint that has to cross 0 (from
/// its measured direction) or break away counting at a third of its speed.
fn best_effort(set: &SustainedSettings, inp: &TickInput, sigma: f64, s_cap: f64) -> f64 {
    let u = inp.unit;
    let ms = set.min_speed;
    let slowest = |s: f64| {
        (0..NJ)
            .filter(|&i| u[i].abs() >= 0.5 * set.movable)
            .map(|i| {
                let x = inp.dq[i] + sigma * s * u[i];
                let m = inp.measured[i];
                if (m >= ms && x > 0.0) || (m <= -ms && x < 0.0) {
                    x.abs()
                } else {
                    x.abs() / CROSSING
                }
            })
            .fold(f64::INFINITY, f64::min)
    };
    let mut best = (slowest(s_cap), s_cap);
    for i in 0..NJ {
        let w = sigma * u[i];
        if w == 0.0 {
            continue;
        }
        for edge in [-CROSSING * ms, -ms, ms, CROSSING * ms] {
            let s = ((edge - inp.dq[i]) / w).clamp(0.0, s_cap);
            let v = slowest(s);
            if v > best.0 {
                best = (v, s);
            }
        }
    }
    best.1
}

/// Whether the signed scale `s` makes a movable joint run against its measured direction.
fn crosses(set: &SustainedSettings, inp: &TickInput, s: f64) -> bool {
    (0..NJ).any(|i| {
        let x = inp.dq[i] + s * inp.unit[i];
        let m = inp.measured[i];
        inp.unit[i].abs() >= 0.5 * set.movable
            && ((m >= set.min_speed && x < 0.0) || (m <= -set.min_speed && x > 0.0))
    })
}

/// Whether joint `i` (signed null-space component `w`) constrains the choice of S: it is
/// movable (at least half of `movable`), or the MPC moves it at `min_speed` or faster.
fn counted(set: &SustainedSettings, inp: &TickInput, w: f64, i: usize) -> bool {
    w.abs() >= 0.5 * set.movable || (inp.dq[i].abs() >= set.min_speed && w != 0.0)
}

/// Whether moving along σ·q̇_nsu for `dist` (rad of φ) more brings a joint within
/// [`POSITION_MARGIN`] of a position limit, or one is already there and would go further.
fn blocked(limits: &Limits, inp: &TickInput, sigma: f64, dist: f64) -> bool {
    (0..NJ).any(|i| {
        let step = sigma * inp.unit[i];
        let q_end = inp.q[i] + step * dist;
        (step > 0.0 && q_end >= limits.q_max[i] - POSITION_MARGIN)
            || (step < 0.0 && q_end <= limits.q_min[i] + POSITION_MARGIN)
    })
}

/// The smallest magnitude S in [S_base, s_cap] at which, in direction σ, every movable joint
/// moves at `min_speed` or faster and no joint the MPC moves is slowed below it, if there is
/// one.
///
/// S_base = maxᵢ wᵢ `min_speed`/|q̇_nsu,i| with a weight wᵢ rising linearly from 0 at half of
/// `movable` to 1 at `movable`, so that S_base does not jump when a joint's component crosses
/// the threshold. Each joint i then rules out the S at which its total velocity x = vᵢ + σ S
/// q̇_nsu,i falls in a band around 0: |x| < `min_speed` for a movable joint or one the MPC moves
/// at `min_speed` or faster (the null-space motion must not cancel it), widened to CROSSING ×
/// `min_speed` on the far side of 0 from where the joint runs now (measured), and on both
/// sides when it is measured slower than `min_speed` (stuck, or starting): a joint that has to
/// change direction, or break away, is given a speed that overcomes its static friction fast
/// (landing just above the threshold, a simulated joint with stiction stays stuck for tens of
/// ms).
fn speed_for(set: &SustainedSettings, inp: &TickInput, sigma: f64, s_cap: f64) -> Option<f64> {
    let u = inp.unit;
    let ms = set.min_speed;
    let mut base: f64 = 0.0;
    let mut bad = [(0.0, 0.0); NJ];
    for i in 0..NJ {
        let w = sigma * u[i];
        if !counted(set, inp, w, i) {
            continue;
        }
        let movable = w.abs() >= 0.5 * set.movable;
        if movable {
            let weight = ((w.abs() / set.movable - 0.5) * 2.0).min(1.0);
            base = base.max(weight * ms / w.abs());
        }
        let m = inp.measured[i];
        let (below, above) = if !movable {
            (ms, ms)
        } else if m >= ms {
            (CROSSING * ms, ms)
        } else if m <= -ms {
            (ms, CROSSING * ms)
        } else {
            (CROSSING * ms, CROSSING * ms)
        };
        let a = (-below - inp.dq[i]) / w;
        let b = (above - inp.dq[i]) / w;
        bad[i] = (a.min(b), a.max(b));
    }
    let free = |s: f64| bad.iter().all(|&(lo, hi)| !(s > lo && s < hi));
    let mut best: Option<f64> = None;
    for s in std::iter::once(base).chain(bad.iter().map(|&(_, hi)| hi)) {
        if s >= base && s <= s_cap && free(s) && best.is_none_or(|b| s < b) {
            best = Some(s);
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings() -> SustainedSettings {
        SustainedSettings {
            alpha: 0.5,
            min_speed: 0.03,
            movable: 0.1,
            excursion: 0.4,
            accel: 6.0,
            jerk: 500.0,
        }
    }

    fn unit() -> JointVec {
        JointVec::from([0.6, -0.1, 0.5, 0.3, -0.4, 0.2, 0.3]).normalize()
    }

    const ZERO: [f64; NJ] = [0.0; NJ];

    /// One tick's input with the MPC at rest (no q̇, q̈ or jerk of its own): `unit` at measured
    /// `q` and velocity `measured`, `remaining` s left of the window.
    fn at_rest<'a>(
        unit: &'a JointVec,
        q: &'a JointVec,
        measured: &'a [f64; NJ],
        remaining: f64,
    ) -> TickInput<'a> {
        TickInput {
            unit,
            q,
            dq: &ZERO,
            measured,
            ddq: &ZERO,
            jerk: &ZERO,
            remaining,
        }
    }

    /// Runs the profile with the MPC at rest for `ticks` ticks from `q` (the arm following
    /// s·unit exactly) and returns the scales.
    fn hold(set: &SustainedSettings, ticks: usize, q0: JointVec, u: JointVec) -> Vec<f64> {
        let limits = Limits::panda();
        let mut p = Sustained::default();
        let mut q = q0;
        let mut measured = [0.0; NJ];
        (0..ticks)
            .map(|k| {
                let inp = at_rest(&u, &q, &measured, (ticks - k) as f64 * TICK);
                let s = p.step(set, &limits, &inp);
                q += u * s * TICK;
                measured = (u * s).into();
                s
            })
            .collect()
    }

    /// On an FR3 the budget is the velocity bound at the measured q: with joint 1 near the end
    /// of its range, s settles at what the bound there leaves, below what the constant q̇_max
    /// (the Panda's, at the same q) allows.
    #[test]
    fn the_budget_keeps_an_fr3_joint_within_its_bound_at_q() {
        // A minimum speed no budget meets: s runs at its cap.
        let set = SustainedSettings {
            alpha: 5.0,
            min_speed: 3.0,
            ..settings()
        };
        let u = unit();
        let q = JointVec::from([2.6, -0.4, 0.0, -1.6, 0.0, 1.8, 0.0]);
        let settle = |limits: &Limits| {
            let mut p = Sustained::default();
            let mut measured = [0.0; NJ];
            let mut s = 0.0;
            for k in 0..3000 {
                let inp = at_rest(&u, &q, &measured, (100_000 - k) as f64 * TICK);
                s = p.step(&set, limits, &inp);
                measured = (u * s).into();
            }
            s.abs()
        };
        // By hand: joint 1 may rise at −0.30 + √(12 (2.7501 − 2.6)) = 1.0420 rad/s; the other
        // joints' bounds are their constant q̇_max here.
        let cap = |v: [f64; NJ]| {
            (0..NJ)
                .map(|i| v[i] / u[i].abs())
                .fold(f64::INFINITY, f64::min)
        };
        let mut fr3_v = fr3_constant();
        fr3_v[0] = -0.30 + (12.0_f64 * (2.7501 - 2.6)).sqrt();
        let fr3 = settle(&Limits::for_arm(unstuck_model::Arm::Fr3));
        assert!((fr3 - cap(fr3_v)).abs() < 1e-6, "{fr3} vs {}", cap(fr3_v));
        let panda = settle(&Limits::panda());
        assert!(
            (panda - cap(Limits::panda().dq_max)).abs() < 1e-6,
            "{panda}"
        );
        assert!(fr3 < panda);
    }

    fn fr3_constant() -> [f64; NJ] {
        Limits::for_arm(unstuck_model::Arm::Fr3).dq_max
    }

    #[test]
    fn interval_elimination_finds_the_smallest_speed_that_moves_every_joint() {
        let set = settings();
        let u = unit();
        let ms = set.min_speed;
        let inp = |dq: &'static [f64; NJ], measured: &'static [f64; NJ]| TickInput {
            unit: &u,
            q: &u,
            dq,
            measured,
            ddq: &ZERO,
            jerk: &ZERO,
            remaining: 10.0,
        };
        // The rule of `speed_for`'s docs, checked by brute force over a fine grid of S.
        let ok = |dq: &[f64; NJ], measured: &[f64; NJ], s: f64| {
            let base = (0..NJ)
                .filter(|&i| u[i].abs() >= 0.05)
                .map(|i| ((u[i].abs() / 0.1 - 0.5) * 2.0).min(1.0) * ms / u[i].abs())
                .fold(0.0, f64::max);
            s >= base
                && (0..NJ).all(|i| {
                    let x = dq[i] + s * u[i];
                    let counted = u[i].abs() >= 0.05 || (dq[i].abs() >= ms && u[i] != 0.0);
                    let (below, above) = if u[i].abs() < 0.05 {
                        (ms, ms)
                    } else if measured[i] >= ms {
                        (CROSSING * ms, ms)
                    } else if measured[i] <= -ms {
                        (ms, CROSSING * ms)
                    } else {
                        (CROSSING * ms, CROSSING * ms)
                    };
                    !counted || x >= above - 1e-12 || x <= -below + 1e-12
                })
        };
        static DQ: [f64; NJ] = [-0.05, 0.0, 0.02, 0.0, 0.0, -0.03, 0.0];
        static MOVING: [f64; NJ] = [0.1, -0.1, 0.1, 0.1, -0.1, 0.1, 0.1];
        let mut solved = 0;
        for (dq, measured) in [(&ZERO, &MOVING), (&DQ, &MOVING), (&DQ, &DQ), (&ZERO, &ZERO)] {
            let found = speed_for(&set, &inp(dq, measured), 1.0, 0.5);
            let grid = (0..=500_000)
                .map(|n| n as f64 * 1e-6)
                .find(|&s| ok(dq, measured, s));
            match (found, grid) {
                (Some(f), Some(g)) => {
                    assert!(ok(dq, measured, f), "{f}");
                    assert!((f - g).abs() < 2e-6, "{f} vs grid {g}");
                    solved += 1;
                }
                (None, None) => {}
                other => panic!("{other:?}"),
            }
        }
        assert!(solved >= 2);
        // At rest and moving: S_base = min_speed / the smallest movable component.
        let lowest = u
            .iter()
            .map(|x| x.abs())
            .filter(|&x| x >= 0.1)
            .fold(1.0, f64::min);
        let s = speed_for(&set, &inp(&ZERO, &MOVING), 1.0, 0.5).expect("free");
        assert!((s - ms / lowest).abs() < 1e-12, "{s}");
        // No speed within a small cap: none.
        assert!(speed_for(&set, &inp(&DQ, &MOVING), 1.0, 0.05).is_none());
    }

    #[test]
    fn holding_a_pose_keeps_every_movable_joint_above_the_threshold() {
        let set = settings();
        let u = unit();
        let q0 = JointVec::from([0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0]);
        let n = 8000;
        let s = hold(&set, n, q0, u);
        let (lo, hi) = (n / 10, 9 * n / 10);
        for i in 0..NJ {
            if u[i].abs() < 0.1 {
                continue;
            }
            let still = s[lo..hi]
                .iter()
                .filter(|&&x| (x * u[i]).abs() < 0.01)
                .count();
            let share = still as f64 / (hi - lo) as f64;
            assert!(
                share <= 0.02,
                "joint {} still {:.1} %",
                i + 1,
                100.0 * share
            );
        }
        // It starts and ends at 0, and |s| <= alpha; φ stays within the excursion (plus the
        // braking distance overshoot of a discrete step).
        assert_eq!(s[n - 1], 0.0);
        assert!(s[0].abs() < 1e-3);
        assert!(s.iter().all(|x| x.abs() <= set.alpha + 1e-12));
        let mut phi: f64 = 0.0;
        for x in &s {
            phi += x * TICK;
            assert!(phi.abs() <= set.excursion + 1e-3, "phi {phi}");
        }
    }

    #[test]
    fn rate_and_jerk_stay_inside_the_settings() {
        let set = settings();
        let s = hold(
            &set,
            6000,
            JointVec::from([0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0]),
            unit(),
        );
        let s: Vec<f64> = std::iter::once(0.0).chain(s).collect();
        let mut prev_rate = 0.0;
        for w in s.windows(2) {
            let rate = (w[1] - w[0]) / TICK;
            assert!(rate.abs() <= set.accel + 1e-9, "rate {rate}");
            assert!(((rate - prev_rate) / TICK).abs() <= set.jerk + 1e-6);
            prev_rate = rate;
        }
    }

    #[test]
    fn a_joint_near_its_limit_turns_the_motion_back() {
        let set = settings();
        let u = unit();
        let limits = Limits::panda();
        // Joint 1 (component 0.6 of the unit vector) starts 0.3 rad below its upper limit: the
        // motion must not bring it within the margin.
        let mut q0 = JointVec::from([0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0]);
        q0[0] = limits.q_max[0] - 0.3;
        let mut q = q0;
        for x in hold(&set, 5000, q0, u) {
            q += u * x * TICK;
            assert!(
                q[0] <= limits.q_max[0] - POSITION_MARGIN + 1e-3,
                "q1 {}",
                q[0]
            );
        }
    }
}
