//! The hot loop never allocates: a counting global allocator watches
//! thousands of steady-state steps.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use cpt_protocol::Command;
use cpt_simulator::scenario::Meander;
use cpt_simulator::World;

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

// Only the test's own thread counts: the test harness's other threads may
// allocate while the steps run.
thread_local! {
    static COUNTING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

fn count() {
    if COUNTING.try_with(std::cell::Cell::get).unwrap_or(false) {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn stepping_the_world_allocates_nothing() {
    let m = common::mission();
    let mut s = common::base();
    s.flow.meander = Some(Meander {
        corner_std_fraction: Some(0.5),
        corner_std_mps: None,
        period_s: 300.0,
        damping: 0.3,
    });
    s.flow.tide_rotation_dph = Some(10.0);
    let mut w = World::new(&m, &s, 1).unwrap();
    let before = ALLOCS.load(Ordering::SeqCst);
    COUNTING.with(|c| c.set(true));
    let mut seen = 0usize;
    for k in 0..5000 {
        let cmd = Command {
            heading_deg: if (k / 200) % 2 == 0 { 250.0 } else { 340.0 },
            speed_mps: 1.5,
        };
        let r = w.step(&cmd);
        seen += usize::from(r.fluorometer.is_some());
        std::hint::black_box(w.concentration_at(-60.0, 0.0, 2.0));
    }
    COUNTING.with(|c| c.set(false));
    let after = ALLOCS.load(Ordering::SeqCst);
    assert!(seen > 0);
    assert_eq!(
        after - before,
        0,
        "{} allocations in 5000 steps",
        after - before
    );
}
