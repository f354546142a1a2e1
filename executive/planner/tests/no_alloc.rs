//! The planner allocates nothing per tick: a counting global allocator
//! watches 10 000 steady-state ticks of a scripted mission (after the
//! planner and the world are built) and must see zero allocations.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use cpt_planner::scripted::{CorridorPlume, ScriptedMission};
use cpt_planner::{Behavior, V2};
use cpt_protocol::MissionConfig;

struct Counting;

// Only the test's own thread counts: the test harness's other threads may
// allocate (output capture, timers) while the ticks run.
thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

fn counting() -> bool {
    COUNTING.try_with(Cell::get).unwrap_or(false)
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if counting() {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if counting() {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn planner_ticks_allocate_nothing() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/mission.toml");
    let cfg = MissionConfig::load(&path).unwrap();
    let mut plume = CorridorPlume::new(V2::new(-100.0, 25.0), 135.0, 11);
    plume.gaps[0] = (60.0, 72.0);
    let mut mission = ScriptedMission::new(&cfg, Some(plume), V2::zeros());
    let mut seen = [false; Behavior::ALL.len()];

    COUNTING.with(|c| c.set(true));
    for _ in 0..10_000 {
        let tick = mission.step();
        seen[tick.output.behavior as usize] = true;
    }
    COUNTING.with(|c| c.set(false));

    assert_eq!(
        ALLOCATIONS.load(Ordering::SeqCst),
        0,
        "allocations in 10 000 ticks"
    );
    // The ticks covered the search, not just a transit.
    for b in [
        Behavior::FindPlume,
        Behavior::TrackIn,
        Behavior::TrackOut,
        Behavior::Reacquire,
    ] {
        assert!(
            seen[b as usize],
            "{b:?} not reached in 10 000 ticks: {seen:?}"
        );
    }
}
