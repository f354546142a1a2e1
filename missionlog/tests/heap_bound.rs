//! The mission log's memory is bounded by a file's, not by the mission's
//! length: a live-heap counter watches the log writer through 12 hours of
//! a mission logged the way the executive logs it (a chunk every few
//! seconds), with the default rotation's hour per file and, as the
//! control, without rotation (an MCAP writer keeps every chunk's index
//! until its file is closed).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicIsize, Ordering};

use cpt_missionlog::{
    CommandKind, CommandRecord, Entry, LogMeta, LogWriter, Overflow, Rotation, SampleRecord,
};
use cpt_protocol::sample::SensorSample;
use cpt_protocol::wire::AbortMsg;

/// Bytes allocated and not yet freed, by every thread.
static LIVE: AtomicIsize = AtomicIsize::new(0);

struct LiveHeap;

// SAFETY: every call is forwarded unchanged to the system allocator; the
// counter is a side effect that neither allocates nor touches the memory.
unsafe impl GlobalAlloc for LiveHeap {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        LIVE.fetch_add(layout.size() as isize, Ordering::Relaxed);
        // SAFETY: the caller's contract for `alloc`, passed on.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE.fetch_sub(layout.size() as isize, Ordering::Relaxed);
        // SAFETY: the caller's contract for `dealloc`, passed on.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        LIVE.fetch_add(
            new_size as isize - layout.size() as isize,
            Ordering::Relaxed,
        );
        // SAFETY: the caller's contract for `realloc`, passed on.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: LiveHeap = LiveHeap;

/// Mission time between two chunks: the executive flushes every 5 s of
/// wall time, 150 s of mission at 30x; 10 s is the 1x-to-2x case.
const CHUNK_EVERY_S: u64 = 10;
const HOUR_S: u64 = 3600;
const MISSION_S: u64 = 12 * HOUR_S;

/// Log `MISSION_S` of a 1 Hz mission into `dir`; the live heap after the
/// first two hours and at the end (with the writer still open).
fn heap_growth(dir: &std::path::Path, rotation: Option<Rotation>) -> (isize, isize, u32) {
    let path = dir.join("mission.mcap");
    let mut meta = LogMeta::default().fact("mode", "test").attach(
        "mission.toml",
        "application/toml",
        vec![b'#'; 4096],
    );
    if let Some(r) = rotation {
        meta = meta.rotation(r);
    }
    let w = LogWriter::create(&path, &meta, Overflow::Wait).unwrap();
    let mut after_two_hours = 0;
    for s in 1..=MISSION_S {
        let t_ns = s * 1_000_000_000;
        w.push(Entry::Sample(SampleRecord {
            stamp_ns: t_ns,
            sample: SensorSample {
                seq: s,
                t_ns,
                ..Default::default()
            },
        }));
        w.push(Entry::Command(CommandRecord {
            t_ns,
            stamp_ns: t_ns,
            sample_seq: s,
            heading_deg: (s % 360) as f64,
            speed_mps: 1.5,
            altitude_m: None,
            kind: CommandKind::Planner,
        }));
        if s % CHUNK_EVERY_S == 0 {
            // A key entry: the writer closes the chunk and syncs, as the
            // daemon's periodic flush does.
            let mut a = AbortMsg::default();
            a.header.t_ns = t_ns;
            w.push(Entry::Abort(a));
        }
        if s == 2 * HOUR_S {
            // Let the writer take everything queued before measuring.
            std::thread::sleep(std::time::Duration::from_millis(200));
            after_two_hours = LIVE.load(Ordering::Relaxed);
        }
    }
    std::thread::sleep(std::time::Duration::from_millis(200));
    let end = LIVE.load(Ordering::Relaxed);
    let written = w.finish().unwrap();
    assert_eq!(written.dropped, 0);
    let log = cpt_missionlog::read(&path).unwrap();
    assert_eq!(
        log.samples.len() as u64,
        MISSION_S,
        "every sample read back"
    );
    assert!(log.closed);
    (after_two_hours, end, log.files)
}

/// Growth the rotated log may show over ten hours: the writer's buffers
/// and one file's chunk indexes (360 chunks at most).
const BOUND_BYTES: isize = 256 * 1024;

#[test]
fn a_rotated_log_writers_heap_does_not_grow_with_the_mission() {
    let dir = std::env::temp_dir().join(format!("cpt-heap-bound-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let rotation = Rotation {
        max_bytes: 256 * 1024 * 1024,
        max_span_ns: HOUR_S * 1_000_000_000,
    };
    let (two, end, files) = heap_growth(&dir, Some(rotation));
    eprintln!("rotated: {files} files, heap {two} B at hour 2, {end} B at hour 12");
    assert_eq!(files, 12, "one file an hour");
    assert!(
        end - two < BOUND_BYTES,
        "rotated: the heap grew {} bytes from hour 2 to hour 12",
        end - two
    );
    // The control: without rotation the same mission's index grows, so
    // the bound above measures what it says.
    let (two, end, files) = heap_growth(&dir, None);
    eprintln!("unrotated: {files} file, heap {two} B at hour 2, {end} B at hour 12");
    assert_eq!(files, 1);
    assert!(
        end - two > BOUND_BYTES,
        "unrotated: the heap grew only {} bytes from hour 2 to hour 12",
        end - two
    );
    let _ = std::fs::remove_dir_all(&dir);
}
