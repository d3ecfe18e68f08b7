//! The `"sustained"` null-space profile: the scale s(t) of the unit null-space vector q̇_nsu
//! planned from the MPC's own plan so that every joint the null space can move keeps moving,
//! smoothly, where the paper's sine (eq. 18) spends long stretches near zero.
//!
//! The reference is q̇_ref = q̇_MPC + s q̇_nsu (eq. 19), u = q̇_nsu (eq. 17). A joint that stands
//! still sticks in static friction, and a joint that changes direction stands still for as long
//! as its velocity takes to pass the stiction band (|q̇| < 0.01 rad/s) plus the time its
//! controller needs to build the breakaway torque. With the smooth bounds below that is
//! 0.02/(|uᵢ| |ṡ|) ≈ 50–250 ms per crossing, so the profile is built to make as few crossings as
//! possible, and to make the ones it cannot avoid at its full rate. Per tick, with v = q̇_MPC:
//!
//! 1. **Movable joints** M: a joint enters at |uᵢ| ≥ `movable` and leaves below
//!    [`LEAVE`]·`movable` (hysteresis: a component near the threshold does not switch its demand
//!    on and off); a joint of M is kept at |vᵢ + s uᵢ| ≥ `min_speed`. A joint entering M makes
//!    the target jump, never s: the tracking of step 7 smooths it.
//! 2. **Budget.** |s| ≤ α and vᵢ ± |s| uᵢ within joint i's velocity bounds at the measured q
//!    (`Limits::dq_bounds`; the planner keeps α of velocity free, Sec. II-B). The null-space
//!    part's own acceleration and jerk are bounded **per joint**: |uᵢ ṡ| ≤ `max_nullspace_accel`
//!    (0.5 rad/s²) and |uᵢ s̈| ≤ `max_nullspace_jerk` (10 rad/s³), i.e. |ṡ| ≤ A/‖u‖∞ and
//!    |s̈| ≤ J/‖u‖∞, besides |ṡ| ≤ `max_scale_rate`, |s̈| ≤ `max_scale_jerk` and what the MPC's
//!    motion leaves of q̈_max and the jerk limits (at least a tenth of the setting, so that the
//!    motion can always end; the supervisor's gate holds the limits in any case). Why these
//!    numbers: the paper's sine on the default 5 s motion has |ṡ| up to α·2π/T = 0.63 rad/s²
//!    and |s̈| up to α(2π/T)² = 0.79 rad/s³, on a 3 s motion 1.05 rad/s² and 2.2 rad/s³ — the
//!    motion the issue calls free of corners. 0.5 rad/s² per joint is of that order (and the
//!    "few tenths of rad/s²" a hand on the elbow does not feel), 3–7 % of the Panda's q̈_max
//!    (7.5–20 rad/s²); 10 rad/s³ is 0.1–0.2 % of its jerk limits (5000–10000 rad/s³), so the
//!    plan keeps nearly all of both. A point of a link 0.4 m from the joint follows 0.5 rad/s²
//!    as 0.2 m/s² (2 % of g), with no step in it: s̈ is bounded, so the acceleration ramps over
//!    ≥ A/J = 50 ms instead of jumping within a tick (the old profile: 4.4 rad/s² reached in
//!    ~10 ms). The jerk bound is higher than the sine's (1.6 rad/s³ on a 3 s motion) because the
//!    start of a fast motion needs s to build as fast as the MPC's own velocity does (at 3 rad/s³
//!    a 3 s reach left joint 1 cancelled for 46 ms at the start of the interior: 2 %).
//! 3. **Sides, not speeds.** Each movable joint keeps the sign pᵢ of its commanded total
//!    velocity xᵢ = vᵢ + s uᵢ (at s = v = 0: the sign of σuᵢ). In direction σ, with s = σS,
//!    pᵢ xᵢ ≥ `min_speed` is a half-line in S: S ≥ bᵢ when the null space carries the joint
//!    (pᵢσuᵢ > 0), S ≤ bᵢ when the MPC does and the null space runs against it (pᵢσuᵢ < 0). The
//!    feasible S is one interval [lo, hi] ∩ [0, s_cap] (`keep`), and the profile takes its lower
//!    end: it never lets the smallest free S take a joint across 0 just because the MPC has
//!    become fast enough to carry it the other way (the old per-tick choice did, and chattered).
//! 4. **Looking ahead.** The shaper hands the profile the plan's q̇_MPC ([`Outlook`]): `near`,
//!    every 0.1 s over the next 2 s, and `far`, over the whole rest of the motion to T_F (the
//!    shrinking-horizon plan always reaches T_F, Sec. II-A). The target is the rate-limited
//!    envelope S* = max_m (lo_m − a_plan·(τ_m − t)), a_plan = [`PLAN_RATE`] of the |ṡ| budget,
//!    capped by this tick's hi: s rises before an MPC joint running against the null space
//!    would cancel it, instead of after. Where the sides of step 3 become infeasible (a joint
//!    whose MPC velocity outgrows what α can answer, or two joints whose MPC velocities pull S
//!    apart), the joints that entered M after the goal's first tick yield first: the sides of
//!    those movable from the start are kept alone (`keep_core`), and a late joint, weak at the
//!    start, drops below `min_speed` or crosses instead of forcing one of them across 0 (the
//!    default 5 s motion: joint 2, its component 0.02 at the start and 0.23 later, yields to joint
//!    5). Where even those cannot be kept, a crossing is unavoidable: s keeps every side until
//!    that moment, then takes the band solution (the smallest S that leaves no joint
//!    in its band, any side: `bands`; it depends on the plan's velocity only, so it holds still
//!    while the joint crosses), reached at full rate, so the crossing is as fast as the bounds
//!    allow. **Economy**: when keeping every side would take φ past ±`excursion` (a reversal,
//!    which takes every joint through 0), the target is the band solution instead, so that a
//!    joint the MPC carries against the null space crosses once to the MPC's side and the travel
//!    drops (on above the bound, off below 0.8 of it).
//! 5. **Direction, planned.** σ is chosen for the whole motion on the first tick of the goal, as
//!    the direction whose plan over `far` needs the fewest crossings (then the least ∫S dt),
//!    counting one more if the null-space coordinate φ = ∫ s dt would leave ±`excursion` on the
//!    way. It is never re-decided tick by tick against the MPC's velocity (the old rule that
//!    chattered at about 5 Hz on slow motions is gone); it reverses only (a) when φ would pass
//!    ±`excursion` before s can stop, or a joint would come within [`POSITION_MARGIN`] of a
//!    position limit (both bound how far the configuration wanders along the self-motion
//!    manifold), or (b) earlier, at a chosen time, when the plan would take φ past the bound:
//!    once φ is past half of it, at the first tick at which the sweep through 0 costs the joints
//!    (`sweep_cost`: each joint the sweep takes through its band, weighted 1/|uᵢ|) under 90 % of
//!    the cheapest sweep at the samples of `far` still inside the bound — where the MPC carries
//!    the most joints through it. After a reversal φ is near the other bound, so the next one is
//!    about 2·`excursion`/S away (hysteresis by construction), and [`MIN_DWELL`] apart in any
//!    case. Blocked both ways (joints pinned at opposite limits): s goes to 0. The sides of
//!    step 3 are state: a joint changes side once its commanded velocity is half of `min_speed`
//!    past 0, so they do not flip back and forth while a joint crosses.
//! 6. **Ending.** Once the time left before T_F is within [`END_FACTOR`] × the stopping time
//!    (|s|/a + a/j, plus the time to turn a rate running away from 0) plus 50 ms, the target is
//!    0, so that the last command of the window is 0 as with the paper's sine.
//! 7. **Tracking.** s follows the target as a jerk-limited double integrator: ṡ is driven towards
//!    the braking curve sign(e)·min(a, √(2 j |e|), |e|/Δt) (e the error to the target), s̈
//!    clamped to ±j, ṡ to ±a: an S-curve, the time-optimal velocity profile with bounded
//!    acceleration and jerk (Biagiotti & Melchiorri, *Trajectory Planning for Automatic Machines
//!    and Robots*, 2008, ch. 3) applied to the scalar null-space coordinate.
//!
//! The unit vector itself is the paper's (eq. 17, sampled every `nullspace_period`, sign kept
//! continuous), so the profile inherits its behaviour at singular configurations; `near` and
//! `far` use the vector of this tick (it turns slowly against the plan's horizon). Everything is
//! fixed-size arrays: no allocation per tick.

use unstuck_model::{JointVec, Limits, NJ};
use unstuck_msgs::TICK;

/// Distance kept between a joint and its position limits by the null-space motion (rad).
pub const POSITION_MARGIN: f64 = 0.15;
/// Shortest time between a reversal and a planned one (step 5(b), s).
pub const MIN_DWELL: f64 = 1.0;
/// When nothing fits (`best_effort`), a joint that has to cross 0 or break away counts at
/// 1/CROSSING of its speed.
pub const CROSSING: f64 = 3.0;
/// Samples of [`Outlook::near`].
pub const NEAR: usize = 21;
/// Span of [`Outlook::near`] (s): longer than s needs to rise from 0 to α at `PLAN_RATE`.
pub const NEAR_SPAN: f64 = 2.0;
/// Samples of [`Outlook::far`].
pub const FAR: usize = 32;
/// A joint leaves the movable set below this share of `movable` (hysteresis, step 1).
pub const LEAVE: f64 = 0.8;
/// Time kept in hand when ending before T_F, on top of END_FACTOR × the stopping time (s).
const END_MARGIN: f64 = 0.05;
/// The ending starts END_FACTOR × the stopping time before T_F: late, so that a joint the MPC
/// carries against the null space crosses back to the MPC's side in the motion's last tenth
/// rather than inside it; the S-curve's braking is time-optimal, so 1.3 leaves room.
pub const END_FACTOR: f64 = 1.3;
/// The look-ahead envelope rises at this share of the |ṡ| budget (step 4): below 1 so that the
/// jerk phases of the tracking keep up with it.
pub const PLAN_RATE: f64 = 0.8;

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
    /// Largest |q̈_NS,i| = |uᵢ ṡ| of any joint (rad/s²).
    pub joint_accel: f64,
    /// Largest |uᵢ s̈| of any joint (rad/s³).
    pub joint_jerk: f64,
}

/// The plan's q̇_MPC ahead of this tick, for the profile's look-ahead (step 4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outlook {
    /// q̇_MPC at t + m·`near_dt`, m = 0..[`NEAR`].
    pub near: [[f64; NJ]; NEAR],
    /// Spacing of `near` (s), ≥ 0.
    pub near_dt: f64,
    /// q̇_MPC at t + m·`far_dt`, m = 0..[`FAR`], the last one at T_F.
    pub far: [[f64; NJ]; FAR],
    /// Spacing of `far` (s), ≥ 0.
    pub far_dt: f64,
}

impl Outlook {
    /// An MPC at rest for the rest of the motion (a hold).
    pub fn still(remaining: f64) -> Self {
        let mut o = Outlook {
            near: [[0.0; NJ]; NEAR],
            near_dt: 0.0,
            far: [[0.0; NJ]; FAR],
            far_dt: 0.0,
        };
        o.set_spacing(remaining);
        o
    }

    /// Sets `near_dt` and `far_dt` for `remaining` s to T_F.
    pub fn set_spacing(&mut self, remaining: f64) {
        let r = remaining.max(0.0);
        self.near_dt = NEAR_SPAN.min(r) / (NEAR - 1) as f64;
        self.far_dt = r / (FAR - 1) as f64;
    }

    /// Fills both from `velocity(t)`, the MPC's q̇ at time t (s) from now.
    pub fn fill(&mut self, remaining: f64, mut velocity: impl FnMut(f64) -> [f64; NJ]) {
        self.set_spacing(remaining);
        for m in 0..NEAR {
            self.near[m] = velocity(m as f64 * self.near_dt);
        }
        for m in 0..FAR {
            self.far[m] = velocity(m as f64 * self.far_dt);
        }
    }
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
    /// The plan's q̇_MPC ahead.
    pub outlook: &'a Outlook,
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
    chosen: bool,
    movable: [bool; NJ],
    side: [f64; NJ],
    economy: bool,
    core: [bool; NJ],
}

impl Default for Sustained {
    fn default() -> Self {
        Sustained {
            s: 0.0,
            ds: 0.0,
            phi: 0.0,
            sigma: 1.0,
            since_reversal: 0.0,
            reversals: 0,
            chosen: false,
            movable: [false; NJ],
            side: [0.0; NJ],
            economy: false,
            core: [false; NJ],
        }
    }
}

/// What the plan over `far` costs in one direction: crossings, then ∫ S dt.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Cost {
    crossings: u32,
    travel: f64,
}

impl Sustained {
    /// The scale s (rad/s) in force.
    pub fn scale(&self) -> f64 {
        self.s
    }

    /// The rate ṡ (rad/s²) in force.
    pub fn rate(&self) -> f64 {
        self.ds
    }

    /// The null-space coordinate φ = ∫ s dt (rad).
    pub fn coordinate(&self) -> f64 {
        self.phi
    }

    /// Direction reversals so far (the first choice of direction not counted).
    pub fn reversals(&self) -> u64 {
        self.reversals
    }

    /// The caps on |ṡ| and |s̈| at this tick (step 2).
    pub fn rate_caps(set: &SustainedSettings, limits: &Limits, inp: &TickInput) -> (f64, f64) {
        let u = inp.unit;
        let umax = u.iter().fold(0.0f64, |m, x| m.max(x.abs())).max(1e-9);
        let mut a_cap = set.accel.min(set.joint_accel / umax);
        let mut j_cap = set.jerk.min(set.joint_jerk / umax);
        let (a_set, j_set) = (a_cap, j_cap);
        for i in 0..NJ {
            let w = u[i].abs();
            if w < 1e-9 {
                continue;
            }
            a_cap = a_cap.min((limits.ddq_max[i] - inp.ddq[i].abs()).max(0.0) / w);
            j_cap = j_cap.min((limits.jerk_max[i] - inp.jerk[i].abs()).max(0.0) / w);
        }
        (a_cap.max(0.1 * a_set), j_cap.max(0.1 * j_set))
    }

    /// Advances one tick and returns s for the step t → t + 1 ms.
    pub fn step(&mut self, set: &SustainedSettings, limits: &Limits, inp: &TickInput) -> f64 {
        let u = inp.unit;
        update_movable(set, u, &mut self.movable);
        for i in 0..NJ {
            if !self.movable[i] {
                self.side[i] = 0.0;
            } else if self.side[i] == 0.0 {
                // A joint entering M: the side it runs on (the null space's at rest).
                self.side[i] = side_of(inp.dq[i] + self.s * u[i], inp.dq[i], self.sigma * u[i]);
            }
        }
        // 2. The budget the MPC's motion leaves.
        let mut s_cap = set.alpha;
        for i in 0..NJ {
            let w = u[i].abs();
            if w < 1e-9 {
                continue;
            }
            // The velocity bound at the measured q (position-dependent on an FR3), either way.
            let (lo, hi) = limits.dq_bounds_joint(i, inp.q[i]);
            let room = (hi - inp.dq[i]).min(inp.dq[i] - lo);
            s_cap = s_cap.min(room.max(0.0) / w);
        }
        let (a_cap, j_cap) = Self::rate_caps(set, limits, inp);
        // A rate running away from 0 has to turn first (|ṡ|/j more).
        let away = if self.s * self.ds > 0.0 {
            self.ds.abs() / j_cap
        } else {
            0.0
        };
        let stop_time = self.s.abs() / a_cap + a_cap / j_cap + 2.0 * away;
        // Distance φ still travels while s brakes to 0 (a bound: the jerk phases counted whole).
        let stop_dist = self.s * self.s / (2.0 * a_cap) + self.s.abs() * a_cap / j_cap;

        let target = if inp.remaining <= END_FACTOR * stop_time + END_MARGIN {
            // 6. Ending.
            0.0
        } else {
            self.choose(set, limits, inp, s_cap, PLAN_RATE * a_cap, stop_dist)
        };

        // 7. Jerk-limited tracking of the target.
        let e = target - self.s;
        let ds_goal = e.signum()
            * a_cap
                .min((2.0 * j_cap * e.abs()).sqrt())
                .min(e.abs() / TICK);
        let dds = ((ds_goal - self.ds) / TICK).clamp(-j_cap, j_cap);
        self.ds = (self.ds + dds * TICK).clamp(-a_cap, a_cap);
        self.s += self.ds * TICK;
        self.phi += self.s * TICK;
        // Step 3: a joint changes side once its commanded velocity is clearly on the other one
        // (half of `min_speed` past 0): hysteresis, so that the sides — and with them the
        // target — do not flip back and forth while a joint crosses.
        for i in 0..NJ {
            let x = inp.dq[i] + self.s * u[i];
            if self.side[i] * x < -0.5 * set.min_speed {
                self.side[i] = -self.side[i];
            }
        }
        self.since_reversal += TICK;
        self.s
    }

    /// Steps 3–5: the direction and the target s (signed).
    fn choose(
        &mut self,
        set: &SustainedSettings,
        limits: &Limits,
        inp: &TickInput,
        s_cap: f64,
        a_plan: f64,
        stop_dist: f64,
    ) -> f64 {
        if !self.chosen {
            // 5. The first choice of direction, for the whole motion: free at s = 0.
            let (plus, minus) = (
                self.cost(set, inp, 1.0, s_cap),
                self.cost(set, inp, -1.0, s_cap),
            );
            self.sigma = if better(minus, plus) { -1.0 } else { 1.0 };
            self.chosen = true;
            self.core = self.movable;
            for i in 0..NJ {
                if self.movable[i] {
                    let v = inp.dq[i];
                    self.side[i] = side_of(v + self.s * inp.unit[i], v, self.sigma * inp.unit[i]);
                }
            }
            tracing::debug!(?plus, ?minus, sigma = self.sigma, "null-space direction");
        }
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
        // Economy (step 4): when keeping every side would take φ past the bound — a reversal,
        // which takes every joint through 0 — the target is the band solution instead, so that a
        // joint the MPC carries against the null space crosses once, to the MPC's side, and s
        // drops. Hysteresis: on above the bound, off below 0.8 of it.
        let travel = sigma * self.phi + self.cost(set, inp, sigma, s_cap).travel;
        self.economy = if self.economy {
            travel > 0.8 * set.excursion
        } else {
            travel > set.excursion
        };
        let second_half = sigma * self.phi >= 0.5 * set.excursion;
        if !reverse && !there && heading && second_half && self.since_reversal >= MIN_DWELL {
            let mut planned = [0.0; FAR];
            let stay = self.cost_with(set, inp, sigma, s_cap, &mut planned);
            let s_new = self.target(set, inp, -sigma, s_cap, a_plan);
            let now = sweep_cost(set, &self.movable, inp.unit, inp.dq, self.s, -sigma * s_new);
            if sigma * self.phi + stay.travel > set.excursion {
                // (c) The plan leaves ±excursion: a reversal is due before it does. Taken at the
                // cheapest time of the window in which it can still be (φ within the bound),
                // judged by what the sweep costs the joints (`sweep_cost`) now and at the
                // samples of `far` ahead; a flat cost waits for the bound.
                let o = inp.outlook;
                let mut phi = sigma * self.phi;
                let mut later = f64::INFINITY;
                for m in 1..FAR - 1 {
                    phi += planned[m - 1] * o.far_dt;
                    if phi + planned[m] * planned[m] / a_plan >= set.excursion {
                        break;
                    }
                    let v = &o.far[m];
                    let back =
                        bands(set, &self.movable, inp.unit, v, -sigma, s_cap).unwrap_or(s_cap);
                    later = later.min(sweep_cost(
                        set,
                        &self.movable,
                        inp.unit,
                        v,
                        sigma * planned[m],
                        -sigma * back,
                    ));
                }
                reverse = now < 0.9 * later;
            }
        }
        if reverse {
            tracing::debug!(
                here,
                past_excursion,
                phi = self.phi,
                s = self.s,
                "null-space reversal"
            );
            self.reversals += 1;
            self.sigma = -sigma;
            self.since_reversal = 0.0;
        }
        self.sigma * self.target(set, inp, self.sigma, s_cap, a_plan)
    }

    /// Step 3: the sides in direction `d`: the committed ones for the direction in force; for the
    /// other, the MPC's sign where it moves a joint at `min_speed` or faster, else the null
    /// space's (what a reversal would leave).
    fn sides_for(&self, set: &SustainedSettings, inp: &TickInput, d: f64) -> [f64; NJ] {
        if d == self.sigma && self.chosen {
            return self.side;
        }
        std::array::from_fn(|i| {
            if !self.movable[i] {
                return 0.0;
            }
            let v = inp.dq[i];
            let carried = if v.abs() >= set.min_speed { v } else { 0.0 };
            side_of(0.0, carried, d * inp.unit[i])
        })
    }

    /// Steps 3 and 4: the magnitude S in direction `d`.
    fn target(
        &self,
        set: &SustainedSettings,
        inp: &TickInput,
        d: f64,
        s_cap: f64,
        a_plan: f64,
    ) -> f64 {
        let o = inp.outlook;
        let side = self.sides_for(set, inp, d);
        if self.economy && d == self.sigma {
            let v = inp.dq;
            if let Some(b) = bands(set, &self.movable, inp.unit, v, d, s_cap) {
                return b;
            }
        }
        let mut envelope: f64 = 0.0;
        // What keeps the sides now (the upper end at m = 0): the envelope never takes a joint
        // into its band ahead of a crossing; a crossing is made when it is due, at full rate.
        let mut now_hi = s_cap;
        for m in 0..NEAR {
            let ahead = m as f64 * o.near_dt;
            let v = if m == 0 { inp.dq } else { &o.near[m] };
            match self.keep_core(set, inp.unit, v, &side, d, s_cap) {
                Some((lo, hi)) => {
                    if m == 0 {
                        now_hi = hi;
                    }
                    envelope = envelope.max(lo - a_plan * ahead);
                }
                None if m == 0 => {
                    // A crossing now: the band solution, reached at full rate. It depends on the
                    // MPC's velocity only, not on s or the measured velocities, so that it holds
                    // still while the joint crosses (a target that moves with s chatters).
                    return bands(set, &self.movable, inp.unit, v, d, s_cap)
                        .unwrap_or_else(|| best_effort(set, inp, d, s_cap));
                }
                // A crossing ahead: keep the sides until then.
                None => break,
            }
        }
        envelope.min(now_hi).min(s_cap)
    }

    /// Step 5: what direction `d` costs over the rest of the motion (`far`), from this tick's
    /// sides: each sample at which the sides cannot be kept is a crossing (the sides then taken
    /// from the band solution there), and leaving ±`excursion` on the way is one more.
    fn cost(&self, set: &SustainedSettings, inp: &TickInput, d: f64, s_cap: f64) -> Cost {
        self.cost_with(set, inp, d, s_cap, &mut [0.0; FAR])
    }

    /// [`Sustained::cost`], and the magnitude S planned at each sample of `far`.
    fn cost_with(
        &self,
        set: &SustainedSettings,
        inp: &TickInput,
        d: f64,
        s_cap: f64,
        planned: &mut [f64; FAR],
    ) -> Cost {
        let o = inp.outlook;
        let u = inp.unit;
        let mut side = self.sides_for(set, inp, d);
        let mut cost = Cost {
            crossings: 0,
            travel: 0.0,
        };
        for (m, slot) in planned.iter_mut().enumerate().take(FAR - 1) {
            let v = if m == 0 { inp.dq } else { &o.far[m] };
            let s = match self.keep_core(set, u, v, &side, d, s_cap) {
                Some((lo, _)) => lo,
                None => {
                    cost.crossings += 1;
                    let b = bands(set, &self.movable, u, v, d, s_cap).unwrap_or(s_cap);
                    for i in 0..NJ {
                        if self.movable[i] {
                            side[i] = side_of(v[i] + d * b * u[i], v[i], d * u[i]);
                        }
                    }
                    b
                }
            };
            *slot = s;
            cost.travel += s * o.far_dt;
        }
        if d * self.phi + cost.travel > set.excursion {
            cost.crossings += 1;
        }
        cost
    }
}

impl Sustained {
    /// Step 3 with yielding: [`keep`] for every side; where that is empty, for the sides of the
    /// joints movable on the goal's first tick only, so that a joint that entered M during the
    /// motion (its component weak at the start) drops below `min_speed`, or crosses, instead of
    /// forcing one of the others across 0.
    fn keep_core(
        &self,
        set: &SustainedSettings,
        u: &JointVec,
        v: &[f64; NJ],
        p: &[f64; NJ],
        d: f64,
        s_cap: f64,
    ) -> Option<(f64, f64)> {
        keep(set, u, v, p, d, s_cap).or_else(|| {
            if !self.chosen || self.core.iter().zip(p).all(|(&c, &pi)| c || pi == 0.0) {
                return None;
            }
            let core: [f64; NJ] = std::array::from_fn(|i| if self.core[i] { p[i] } else { 0.0 });
            keep(set, u, v, &core, d, s_cap)
        })
    }
}

/// Whether cost `a` is better than `b`: fewer crossings, then less travel.
fn better(a: Cost, b: Cost) -> bool {
    a.crossings < b.crossings || (a.crossings == b.crossings && a.travel < b.travel)
}

/// Step 1: the movable set, with hysteresis: a joint enters it at |uᵢ| ≥ `movable` and leaves
/// it below [`LEAVE`] × `movable`, so that a component near the threshold does not switch its
/// demand on and off tick by tick.
fn update_movable(set: &SustainedSettings, u: &JointVec, mv: &mut [bool; NJ]) {
    for i in 0..NJ {
        let w = u[i].abs();
        mv[i] = if mv[i] {
            w >= LEAVE * set.movable
        } else {
            w >= set.movable
        };
    }
}

/// Step 3: the side of a joint whose total velocity is `x`: its sign; where it is 0, the MPC's
/// (`v`), else the null space's (`w`, the signed component in the direction in force).
fn side_of(x: f64, v: f64, w: f64) -> f64 {
    if x.abs() > 1e-9 {
        x.signum()
    } else if v.abs() > 1e-9 {
        v.signum()
    } else {
        w.signum()
    }
}

/// Step 3: the interval [lo, hi] ∩ [0, s_cap] of magnitudes S at which, in direction `d`, every
/// movable joint keeps its side `p` at `min_speed` or faster: pᵢ (vᵢ + d S uᵢ) ≥ `min_speed`. `None` when it is empty.
fn keep(
    set: &SustainedSettings,
    u: &JointVec,
    v: &[f64; NJ],
    p: &[f64; NJ],
    d: f64,
    s_cap: f64,
) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (0.0f64, s_cap);
    for i in 0..NJ {
        if p[i] == 0.0 {
            continue;
        }
        let need = set.min_speed - p[i] * v[i];
        let w = p[i] * d * u[i];
        if w > 0.0 {
            lo = lo.max(need / w);
        } else if w < 0.0 {
            hi = hi.min(-need / -w);
        } else if need > 0.0 {
            return None;
        }
    }
    (lo <= hi).then_some((lo, hi))
}

/// The band solution at MPC velocity `v`: the smallest S in [0, s_cap] at which, in direction
/// `d`, no movable joint is in its band |vᵢ + d S uᵢ| < `min_speed`, whatever its side.
fn bands(
    set: &SustainedSettings,
    mv: &[bool; NJ],
    u: &JointVec,
    v: &[f64; NJ],
    d: f64,
    s_cap: f64,
) -> Option<f64> {
    let mut bad = [(0.0, 0.0); NJ];
    let m = set.min_speed;
    for i in 0..NJ {
        let w = d * u[i];
        if !mv[i] {
            continue;
        }
        let (a, b) = ((-m - v[i]) / w, (m - v[i]) / w);
        bad[i] = (a.min(b), a.max(b));
    }
    let free = |s: f64| bad.iter().all(|&(lo, hi)| !(s > lo && s < hi));
    std::iter::once(0.0)
        .chain(bad.iter().map(|&(_, hi)| hi))
        .filter(|&s| (0.0..=s_cap).contains(&s) && free(s))
        .fold(None, |b: Option<f64>, s| Some(b.map_or(s, |b| b.min(s))))
}

/// Step 5(b, c): what taking s from `from` to `to` (signed) costs the movable joints at MPC
/// velocity `v`: each joint whose total velocity vᵢ + s uᵢ passes through its band
/// (|·| < `min_speed`) on the way counts 1/|uᵢ| — the time it spends near 0 is inversely
/// proportional to its component at a given ṡ. 0: the sweep is free (each joint keeps its sign
/// and its minimum speed; the velocity is linear in s, so then all the way).
fn sweep_cost(
    set: &SustainedSettings,
    mv: &[bool; NJ],
    u: &JointVec,
    v: &[f64; NJ],
    from: f64,
    to: f64,
) -> f64 {
    let mut cost = 0.0;
    let m = set.min_speed;
    for i in 0..NJ {
        if !mv[i] {
            continue;
        }
        let (a, b) = (v[i] + from * u[i], v[i] + to * u[i]);
        let clear = a.signum() == b.signum() && a.abs() >= m && b.abs() >= m;
        if !clear {
            cost += 1.0 / u[i].abs();
        }
    }
    cost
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
#[cfg(test)]
mod tests {
    use super::*;

    fn settings() -> SustainedSettings {
        SustainedSettings {
            alpha: 0.5,
            min_speed: 0.03,
            movable: 0.1,
            excursion: 1.2,
            accel: 6.0,
            jerk: 500.0,
            joint_accel: 0.5,
            joint_jerk: 3.0,
        }
    }

    /// Near the Panda's null-space vector at the paper's q0 (eq. 22), with small components on
    /// the joints it leaves.
    fn unit() -> JointVec {
        JointVec::from([0.72, 0.0, -0.46, 0.03, -0.33, 0.06, 0.39]).normalize()
    }

    /// A unit vector with a weak movable joint (joint 2 at 0.1) and every joint non-zero.
    fn spread() -> JointVec {
        JointVec::from([0.6, -0.1, 0.5, 0.3, -0.4, 0.2, 0.3]).normalize()
    }

    /// The side of each movable joint at total velocity v + s u.
    fn sides(mv: &[bool; NJ], u: &JointVec, v: &[f64; NJ], s: f64, d: f64) -> [f64; NJ] {
        std::array::from_fn(|i| {
            if mv[i] {
                side_of(v[i] + s * u[i], v[i], d * u[i])
            } else {
                0.0
            }
        })
    }

    /// The movable set of `u` (no hysteresis history).
    fn mask(u: &JointVec) -> [bool; NJ] {
        std::array::from_fn(|i| u[i].abs() >= 0.1)
    }

    const ZERO: [f64; NJ] = [0.0; NJ];
    const Q0: [f64; NJ] = [0.0, -0.79, 0.0, -2.36, 0.0, 1.57, 0.0];

    /// One tick's input with the MPC at rest (no q̇, q̈ or jerk of its own): `unit` at measured
    /// `q` and velocity `measured`, `remaining` s left of the window.
    fn at_rest<'a>(
        unit: &'a JointVec,
        q: &'a JointVec,
        measured: &'a [f64; NJ],
        remaining: f64,
        outlook: &'a Outlook,
    ) -> TickInput<'a> {
        TickInput {
            unit,
            q,
            dq: &ZERO,
            measured,
            ddq: &ZERO,
            jerk: &ZERO,
            remaining,
            outlook,
        }
    }

    /// Runs the profile for `ticks` ticks from `q0` with the MPC's velocity `v(t)` (its plan:
    /// the outlook is sampled from it), the arm following v + s·u exactly; returns the scales
    /// and the joints' total velocities.
    fn run(
        set: &SustainedSettings,
        ticks: usize,
        q0: JointVec,
        u: JointVec,
        v: impl Fn(f64) -> [f64; NJ],
    ) -> (Vec<f64>, Vec<[f64; NJ]>, Sustained) {
        let limits = Limits::panda();
        let mut p = Sustained::default();
        let mut q = q0;
        let mut measured = [0.0; NJ];
        let mut outlook = Outlook::still(0.0);
        let (mut s_out, mut x_out) = (vec![], vec![]);
        for k in 0..ticks {
            let t = k as f64 * TICK;
            let remaining = (ticks - k) as f64 * TICK;
            outlook.fill(remaining, |dt| v(t + dt));
            let dq = v(t);
            let inp = TickInput {
                unit: &u,
                q: &q,
                dq: &dq,
                measured: &measured,
                ddq: &ZERO,
                jerk: &ZERO,
                remaining,
                outlook: &outlook,
            };
            let s = p.step(set, &limits, &inp);
            let x: [f64; NJ] = std::array::from_fn(|i| dq[i] + s * u[i]);
            q += JointVec::from(x) * TICK;
            measured = x;
            s_out.push(s);
            x_out.push(x);
        }
        (s_out, x_out, p)
    }

    /// Share of [0.1, 0.9] of the run in which joint i (|uᵢ| ≥ 0.1) is below 0.01 rad/s, worst
    /// joint.
    fn worst_still(x: &[[f64; NJ]], u: &JointVec) -> (usize, f64) {
        let n = x.len();
        let (lo, hi) = (n / 10, 9 * n / 10);
        (0..NJ)
            .filter(|&i| u[i].abs() >= 0.1)
            .map(|i| {
                let still = x[lo..hi].iter().filter(|r| r[i].abs() < 0.01).count();
                (i, still as f64 / (hi - lo) as f64)
            })
            .fold((0, 0.0), |b, c| if c.1 > b.1 { c } else { b })
    }

    /// A minimum-jerk velocity profile: `delta` rad over `tf` s.
    fn min_jerk(delta: f64, tf: f64, t: f64) -> f64 {
        let tau = (t / tf).clamp(0.0, 1.0);
        delta / tf * 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau)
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
            joint_accel: 5.0,
            joint_jerk: 100.0,
            ..settings()
        };
        let u = unit();
        let q = JointVec::from([2.6, -0.4, 0.0, -1.6, 0.0, 1.8, 0.0]);
        let still = Outlook::still(100.0);
        let settle = |limits: &Limits| {
            let mut p = Sustained::default();
            let mut measured = [0.0; NJ];
            let mut s = 0.0;
            for k in 0..4000 {
                let inp = at_rest(&u, &q, &measured, (100_000 - k) as f64 * TICK, &still);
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
        let mut fr3_v = Limits::for_arm(unstuck_model::Arm::Fr3).dq_max;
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

    /// `keep` against brute force: the S on a fine grid at which every movable joint keeps its
    /// side at its weighted minimum speed form exactly the interval it returns.
    #[test]
    fn the_side_keeping_interval_is_what_a_grid_search_finds() {
        let set = settings();
        let u = spread();
        let mv = mask(&u);
        let cases: [[f64; NJ]; 4] = [
            ZERO,
            [0.05, 0.0, -0.02, 0.01, 0.06, 0.0, -0.04],
            [-0.2, 0.03, 0.1, -0.05, 0.0, 0.02, 0.1],
            [0.3, -0.3, 0.3, -0.3, 0.3, -0.3, 0.3],
        ];
        let mut nonempty = 0;
        for v in &cases {
            for d in [1.0, -1.0] {
                for s_now in [0.0, 0.1, -0.2] {
                    let p = sides(&mv, &u, v, s_now, d);
                    let ok = |s: f64| {
                        (0..NJ).all(|i| {
                            u[i].abs() < 0.1 || p[i] * (v[i] + d * s * u[i]) >= 0.03 - 1e-12
                        })
                    };
                    let grid: Vec<f64> = (0..=50_000)
                        .map(|n| n as f64 * 1e-5)
                        .filter(|&s| ok(s))
                        .collect();
                    match keep(&set, &u, v, &p, d, 0.5) {
                        Some((lo, hi)) => {
                            nonempty += 1;
                            let (g0, g1) = (grid[0], grid[grid.len() - 1]);
                            assert!((lo - g0).abs() < 2e-5 && (hi - g1).abs() < 2e-5);
                            // One interval: every grid point between its ends is feasible.
                            assert_eq!(grid.len(), ((g1 - g0) / 1e-5).round() as usize + 1);
                        }
                        None => assert!(grid.is_empty(), "{v:?} {d} {s_now}: {grid:?}"),
                    }
                }
            }
        }
        assert!(nonempty >= 8, "{nonempty}");
        // At rest from s = 0: the joints all on the null space's side, lo = 0.03 / the smallest
        // movable component.
        let p = sides(&mv, &u, &ZERO, 0.0, 1.0);
        let lowest = u
            .iter()
            .map(|x| x.abs())
            .filter(|&x| x >= 0.1)
            .fold(1.0, f64::min);
        let (lo, _) = keep(&set, &u, &ZERO, &p, 1.0, 0.5).expect("feasible");
        assert!((lo - 0.03 / lowest).abs() < 1e-12, "{lo}");
    }

    /// Where the MPC makes the sides of a joint movable from the start (joint 5) and of one that
    /// entered M during the motion (joint 2) exclusive, the late joint yields: the interval keeps
    /// joint 5 on its side, and without the first tick's set the sides are infeasible.
    #[test]
    fn a_joint_that_entered_late_yields_to_the_ones_movable_from_the_start() {
        let set = settings();
        let u = spread();
        let mv = mask(&u);
        // Joint 5 (u = −0.4) carried at +0.1 by the MPC, kept negative: S ≥ 0.325; joint 2
        // (u = −0.1) carried at +0.05, kept positive: S ≤ 0.2.
        let v = [0.0, 0.05, 0.0, 0.0, 0.1, 0.0, 0.0];
        let mut p = sides(&mv, &u, &ZERO, 0.0, 1.0);
        p[1] = 1.0;
        assert_eq!(p[4], -1.0);
        assert!(keep(&set, &u, &v, &p, 1.0, 0.5).is_none());
        let mut core = mv;
        core[1] = false;
        let late = Sustained {
            chosen: true,
            movable: mv,
            core,
            ..Sustained::default()
        };
        let (lo, hi) = late
            .keep_core(&set, &u, &v, &p, 1.0, 0.5)
            .expect("joint 2 yields");
        assert!((lo - 0.325).abs() < 1e-12 && hi == 0.5, "{lo} {hi}");
        // Every joint movable from the start: nothing yields.
        let all = Sustained {
            chosen: true,
            movable: mv,
            core: mv,
            ..Sustained::default()
        };
        assert!(all.keep_core(&set, &u, &v, &p, 1.0, 0.5).is_none());
    }

    /// `bands` against brute force: the smallest S on a fine grid at which no movable joint's
    /// total velocity is inside ±`min_speed`.
    #[test]
    fn the_band_solution_is_the_smallest_free_speed_a_grid_search_finds() {
        let set = settings();
        let u = spread();
        let mv = mask(&u);
        let ok = |v: &[f64; NJ], d: f64, s: f64| {
            (0..NJ).all(|i| u[i].abs() < 0.1 || (v[i] + d * s * u[i]).abs() >= 0.03 - 1e-12)
        };
        let cases: [[f64; NJ]; 4] = [
            ZERO,
            [-0.05, 0.0, 0.02, 0.0, 0.0, -0.03, 0.0],
            [0.1, -0.02, -0.12, 0.05, 0.04, 0.0, -0.08],
            [0.3, -0.3, 0.3, -0.3, 0.3, -0.3, 0.3],
        ];
        let mut solved = 0;
        for v in &cases {
            for d in [1.0, -1.0] {
                let found = bands(&set, &mv, &u, v, d, 0.5);
                let grid = (0..=500_000)
                    .map(|n| n as f64 * 1e-6)
                    .find(|&s| ok(v, d, s));
                match (found, grid) {
                    (Some(f), Some(g)) => {
                        assert!(ok(v, d, f), "{f}");
                        assert!((f - g).abs() < 2e-6, "{f} vs grid {g}");
                        solved += 1;
                    }
                    (None, None) => {}
                    other => panic!("{v:?} {d}: {other:?}"),
                }
            }
        }
        assert!(solved >= 4, "{solved}");
        // At rest: 0.03 / the smallest movable component.
        let lowest = u
            .iter()
            .map(|x| x.abs())
            .filter(|&x| x >= 0.1)
            .fold(1.0, f64::min);
        let s = bands(&set, &mv, &u, &ZERO, 1.0, 0.5).expect("free");
        assert!((s - 0.03 / lowest).abs() < 1e-12, "{s}");
    }

    /// Closed form: holding a pose, s is an S-curve from 0 to S = 0.03/min|uᵢ| (jerk phases of
    /// a/j, a constant-rate phase between), then constant, with no reversal in 8 s (the
    /// excursion allows it), then brakes to exactly 0 at the end; every movable joint is still
    /// (< 0.01 rad/s) for none of the interior.
    #[test]
    fn holding_a_pose_is_an_s_curve_to_the_smallest_speed_and_keeps_every_joint_moving() {
        let set = settings();
        let u = unit();
        let n = 8000;
        let (s, x, p) = run(&set, n, JointVec::from(Q0), u, |_| ZERO);
        let lowest = u
            .iter()
            .map(|x| x.abs())
            .filter(|&x| x >= 0.1)
            .fold(1.0, f64::min);
        let target = 0.03 / lowest;
        let umax = u.amax();
        let j = 3.0 / umax;
        // Time-optimal from rest with |s̈| ≤ j, the rate never reaching its bound here
        // (target < a²/j): s̈ = +j then −j, T/2 = √(target/j) each, s = j t²/2 on the first half.
        assert!(target < (0.5 / umax) * (0.5 / umax) / j);
        let half = (target / j).sqrt();
        let reached = s
            .iter()
            .position(|&x| (x - target).abs() < 1e-6)
            .expect("reached") as f64
            * TICK;
        assert!(
            (reached - 2.0 * half).abs() < 0.03,
            "{reached} vs {}",
            2.0 * half
        );
        let k = (0.5 * half / TICK) as usize;
        let t = k as f64 * TICK;
        assert!(
            (s[k] - 0.5 * j * t * t).abs() < 1e-3,
            "{} vs {}",
            s[k],
            0.5 * j * t * t
        );
        assert_eq!(p.reversals(), 0);
        assert_eq!(s[n - 1], 0.0);
        let (i, share) = worst_still(&x, &u);
        assert!(share == 0.0, "joint {} still {:.2} %", i + 1, 100.0 * share);
    }

    /// The bounds of step 2 by finite differences of the output, over long random inputs: the
    /// MPC's velocity and its plan jumping at random, the unit vector turning, the end of the
    /// window at random. |Δs|/Δt ≤ min(accel, A/‖u‖∞) and |Δ²s|/Δt² ≤ min(jerk, J/‖u‖∞) at
    /// every tick, so |uᵢ ṡ| ≤ A for every joint.
    #[test]
    fn rate_and_jerk_stay_inside_the_bounds_on_random_input() {
        let set = settings();
        let limits = Limits::panda();
        let mut rng = 0x9e37_79b9_7f4a_7c15u64;
        let mut uniform = move || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut worst = (0.0f64, 0.0f64, 0.0f64);
        let mut moved = 0.0f64;
        for _episode in 0..6 {
            let mut p = Sustained::default();
            let ticks = 4000 + (uniform() * 6000.0) as usize;
            let mut base = [0.0; NJ];
            let mut dir = [0.0; NJ];
            for i in 0..NJ {
                base[i] = uniform() - 0.5;
                dir[i] = uniform() - 0.5;
            }
            let mut v = [0.0; NJ];
            let mut outlook = Outlook::still(0.0);
            let (mut prev_s, mut prev_rate) = (0.0, 0.0);
            let q = JointVec::from(Q0);
            for k in 0..ticks {
                if uniform() < 0.002 {
                    for x in v.iter_mut() {
                        *x = 0.3 * (uniform() - 0.5);
                    }
                }
                let turn = k as f64 * 1e-4;
                let u = JointVec::from_fn(|i, _| base[i] + turn * dir[i]).normalize();
                let remaining = (ticks - k) as f64 * TICK;
                let vv = v;
                outlook.fill(remaining, |dt| {
                    std::array::from_fn(|i| vv[i] * (1.0 - 0.2 * dt))
                });
                let inp = TickInput {
                    unit: &u,
                    q: &q,
                    dq: &v,
                    measured: &v,
                    ddq: &ZERO,
                    jerk: &ZERO,
                    remaining,
                    outlook: &outlook,
                };
                let s = p.step(&set, &limits, &inp);
                let umax = u.amax();
                let (a, j) = (set.accel.min(0.5 / umax), set.jerk.min(3.0 / umax));
                let rate = (s - prev_s) / TICK;
                let jerk = (rate - prev_rate) / TICK;
                assert!(rate.abs() <= a + 1e-9, "rate {rate} > {a}");
                assert!(jerk.abs() <= j + 1e-6, "jerk {jerk} > {j}");
                worst.0 = worst.0.max(rate.abs() / a);
                worst.1 = worst.1.max(jerk.abs() / j);
                worst.2 = worst.2.max(rate.abs() * umax);
                moved = moved.max(s.abs());
                prev_s = s;
                prev_rate = rate;
            }
            assert_eq!(prev_s, 0.0, "ends at 0");
        }
        // The bounds are reached (the test can fail), and no joint's q̈_NS passes 0.5 rad/s².
        assert!(worst.0 > 0.99 && worst.1 > 0.99, "{worst:?}");
        assert!(worst.2 <= 0.5 + 1e-9, "{worst:?}");
        assert!(moved > 0.2);
    }

    /// A slow motion (25 s, minimum-jerk, the default scenario's joint motion: MPC peaks up to
    /// 0.045 rad/s) in which some joints run against the null space: the direction is chosen
    /// once and never chatters, every movable joint is still at most 1 % of the interior and
    /// changes sign at most twice.
    #[test]
    fn a_slow_motion_keeps_every_movable_joint_moving_without_chattering() {
        let set = settings();
        let u = unit();
        let tf = 25.0;
        let delta = [0.5, 0.39, 0.0, 0.36, 0.3, 0.33, 0.6];
        let n = (tf / TICK) as usize;
        let (_, x, p) = run(&set, n, JointVec::from(Q0), u, |t| {
            std::array::from_fn(|i| min_jerk(delta[i], tf, t))
        });
        assert!(p.reversals() <= 1, "{} reversals", p.reversals());
        let (i, share) = worst_still(&x, &u);
        assert!(
            share <= 0.01,
            "joint {} still {:.2} %",
            i + 1,
            100.0 * share
        );
        for i in (0..NJ).filter(|&i| u[i].abs() >= 0.1) {
            let flips = x[n / 10..9 * n / 10]
                .windows(2)
                .filter(|w| w[0][i].signum() != w[1][i].signum())
                .count();
            assert!(flips <= 2, "joint {} flips {flips} times", i + 1);
        }
    }

    /// Step 5: a motion in which one joint's MPC velocity outgrows what α can answer. In the
    /// direction where the null space runs against it that joint must cross 0 twice; the
    /// profile picks the other direction on the first tick and never reverses.
    #[test]
    fn the_direction_is_the_one_the_plan_needs_no_crossing_in() {
        let set = settings();
        let u = unit();
        let tf = 6.0;
        let n = (tf / TICK) as usize;
        // Joint 1 (u₁ = 0.72) moves −1.2 rad: peak −0.375 rad/s, more than α u₁ = 0.36.
        assert!(1.2 / tf * 1.875 > set.alpha * u[0]);
        let v = |t: f64| {
            let mut v = [0.0; NJ];
            v[0] = min_jerk(-1.2, tf, t);
            v
        };
        let (s, x, p) = run(&set, n, JointVec::from(Q0), u, v);
        let sigma = s.iter().find(|x| x.abs() > 1e-6).map(|x| x.signum());
        assert_eq!(sigma, Some(-1.0), "s·u₁ runs with joint 1");
        assert_eq!(p.reversals(), 0);
        let flips = x
            .windows(2)
            .filter(|w| w[0][0].signum() != w[1][0].signum())
            .count();
        assert_eq!(flips, 0);
        let (i, share) = worst_still(&x, &u);
        assert!(
            share <= 0.01,
            "joint {} still {:.2} %",
            i + 1,
            100.0 * share
        );
    }

    #[test]
    fn a_joint_near_its_limit_turns_the_motion_back() {
        let set = settings();
        let u = unit();
        let limits = Limits::panda();
        // Joint 1 (component 0.6 of the unit vector) starts 0.3 rad below its upper limit: the
        // motion must not bring it within the margin.
        let mut q0 = JointVec::from(Q0);
        q0[0] = limits.q_max[0] - 0.3;
        let (s, _, _) = run(&set, 5000, q0, u, |_| ZERO);
        let mut q = q0;
        for x in s {
            q += u * x * TICK;
            assert!(
                q[0] <= limits.q_max[0] - POSITION_MARGIN + 1e-3,
                "q1 {}",
                q[0]
            );
        }
    }

    /// The excursion bound: over a 30 s hold |φ| stays within it (plus the braking overshoot of
    /// a discrete step), by reversals.
    #[test]
    fn a_long_hold_reverses_at_the_excursion_bound() {
        let set = SustainedSettings {
            excursion: 0.5,
            ..settings()
        };
        let u = unit();
        let (s, _, p) = run(&set, 30_000, JointVec::from(Q0), u, |_| ZERO);
        let mut phi: f64 = 0.0;
        for x in &s {
            phi += x * TICK;
            assert!(phi.abs() <= set.excursion + 1e-3, "phi {phi}");
        }
        assert!(p.reversals() >= 2, "{}", p.reversals());
    }
}
