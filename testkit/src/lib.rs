//! Test fixtures shared by the cpt crates. A dev-dependency only: nothing
//! here is linked into a product binary.
//!
//! * [`CountingAlloc`] and [`allocations_during`]: the zero-allocation
//!   proofs of the hot loops (only the calling thread is counted, so the
//!   harness's own threads cannot spoil the count).
//! * [`config_dir`]: the repository's `config/` (the shipped mission and
//!   scenario files).
//! * [`daemon_refuses_unreadable_mission`]: the start-up check every daemon
//!   binary's test runs.
//! * [`json_schema::validate`]: what cpt writes checked against the JSON
//!   schema it publishes for it.

pub mod json_schema;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::PathBuf;
use std::process::Command;
use std::sync::atomic::{AtomicUsize, Ordering};

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

fn counting() -> bool {
    COUNTING.try_with(Cell::get).unwrap_or(false)
}

/// The system allocator, counting allocations and reallocations made on a
/// thread inside [`allocations_during`]. Install it in a test binary:
///
/// ```ignore
/// #[global_allocator]
/// static GLOBAL: cpt_testkit::CountingAlloc = cpt_testkit::CountingAlloc;
/// ```
pub struct CountingAlloc;

// SAFETY: every call is forwarded unchanged to the system allocator; the
// counter is a side effect that neither allocates nor touches the memory.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if counting() {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: the caller's contract for `alloc`, passed on.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: the caller's contract for `dealloc`, passed on.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if counting() {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: the caller's contract for `realloc`, passed on.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Run `f` and return its result and the allocations this thread made
/// meanwhile (requires [`CountingAlloc`] as the global allocator; without
/// it the count is always 0, so install it).
pub fn allocations_during<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    COUNTING.with(|c| c.set(true));
    let out = f();
    COUNTING.with(|c| c.set(false));
    (out, ALLOCATIONS.load(Ordering::SeqCst) - before)
}

/// The smallest valid mission file: the paper's OpArea and origin, every
/// optional key left to its default but the rates (spelled out for the
/// tests that step a world). Shared by the validator and simulator tests.
pub const MINIMAL_MISSION: &str = r#"
[origin]
lat_deg = 32.98083
lon_deg = -118.53767

[oparea]
x_min_m = -150.0
x_max_m = 150.0
y_min_m = -50.0
y_max_m = 50.0

[home]
x_m = 0.0
y_m = -60.0

[start]
x_m = 120.0
y_m = -30.0

[detection]
threshold = 1.0

[rates]
sample_hz = 10.0
nav_hz = 5.0
heading_hz = 10.0
fluorometer_hz = 5.0
flow_hz = 1.0
"#;

/// The repository's `config/` directory.
pub fn config_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config")
}

/// A Python interpreter that imports `module`: the one `env_var` names (it
/// must import it), else the CI venv (`.ci/venv`), else a `python3` that
/// has it, else a venv made under `target/<venv>` with `pip install
/// <pip_spec>` (requirements separated by spaces; `module` may name
/// several, `a, b`). None at all fails the calling test: it never passes
/// unchecked.
pub fn python_with(module: &str, pip_spec: &str, env_var: &str, venv: &str) -> String {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let imports = |py: &str| {
        Command::new(py)
            .args(["-c", &format!("import {module}")])
            .output()
            .is_ok_and(|o| o.status.success())
    };
    if let Ok(py) = std::env::var(env_var) {
        assert!(imports(&py), "{env_var}={py} cannot import {module}");
        return py;
    }
    for py in [
        root.join(".ci/venv/bin/python").display().to_string(),
        "python3".to_string(),
    ] {
        if imports(&py) {
            return py;
        }
    }
    let venv = root.join("target").join(venv);
    let py = venv.join("bin/python").display().to_string();
    // Tests running at once (threads of one binary, or nextest's
    // processes) make the venv one at a time: the others wait, then find
    // it made.
    let _ = std::fs::create_dir_all(root.join("target"));
    let lock = std::fs::File::create(venv.with_extension("lock"));
    let _held = lock.as_ref().map(|f| f.lock());
    if !imports(&py) {
        let made = Command::new("python3")
            .args(["-m", "venv"])
            .arg(&venv)
            .status()
            .is_ok_and(|s| s.success())
            && Command::new(&py)
                .args(["-m", "pip", "install", "-q"])
                .args(pip_spec.split_whitespace())
                .status()
                .is_ok_and(|s| s.success());
        assert!(
            made && imports(&py),
            "no Python with {module}: python3 -m pip install '{pip_spec}', or set {env_var}"
        );
    }
    py
}

/// A daemon binary given a mission file that cannot be read exits with
/// EX_CONFIG (78, which the units do not restart) and names the file on
/// stderr, before it opens any shared memory.
pub fn daemon_refuses_unreadable_mission(binary: &str) {
    let missing = "/nonexistent/cpt-start-test/mission.toml";
    let out = Command::new(binary)
        .args(["--config", missing, "--domain", "start-test"])
        .output()
        .unwrap_or_else(|e| panic!("{binary}: cannot start: {e}"));
    assert_eq!(
        out.status.code(),
        Some(78),
        "{binary}: exit status {}",
        out.status
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(missing),
        "{binary}: stderr does not name the file: {err}"
    );
}

/// Each case `(from, to, want)` edits `base` (the first `from` replaced by
/// `to`) and asserts that `violations` of the edited text include `want`:
/// the table-driven check of a validator's messages.
pub fn assert_each_edit_is_refused(
    base: &str,
    cases: &[(&str, &str, &str)],
    violations: impl Fn(&str) -> Vec<String>,
) {
    for &(from, to, want) in cases {
        assert!(base.contains(from), "fixture lacks {from:?}");
        let got = violations(&base.replacen(from, to, 1));
        assert!(
            got.iter().any(|g| g == want),
            "replacing {from:?} by {to:?}: want {want:?}, got {got:?}"
        );
    }
}
