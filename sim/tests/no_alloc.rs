//! `Sim::step` allocates nothing: a counting global allocator watches it.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use unstuck_model::JointVec;
use unstuck_sim::{Command, Push, SimConfig};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator, only counting calls.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn step_does_not_allocate() {
    let cfg = SimConfig {
        pushes: vec![Push {
            start: 0.1,
            duration: 0.3,
            ramp: 0.1,
            force: [10.0, 0.0, 0.0],
            moment: [0.0; 3],
        }],
        ..SimConfig::default()
    };
    let mut s = common::sim(cfg);
    let mut acc = 0.0;
    let before = ALLOCS.load(Ordering::SeqCst);
    // Every path of a tick: idle, velocity (with stick-slip), torque, a refusal, reflex, recovery.
    for k in 0..600 {
        let t = k as f64 * 1e-3;
        let c = match k {
            0..=49 => Command::Idle,
            50..=399 => Command::Velocity(JointVec::from_element(0.1 * (5.0 * t).sin())),
            400..=449 => Command::Idle,
            450..=499 => Command::Torque(JointVec::from_element(0.01)),
            500 => Command::Torque(JointVec::from_element(f64::NAN)),
            _ => Command::Idle,
        };
        if k == 550 {
            acc += f64::from(u8::from(s.recover().is_some()));
        }
        acc += s.step(&c).q[0] + s.truth().tau_fric[3];
    }
    let after = ALLOCS.load(Ordering::SeqCst);
    assert!(acc.is_finite());
    assert_eq!(
        after - before,
        0,
        "step() allocated {} times",
        after - before
    );
}
