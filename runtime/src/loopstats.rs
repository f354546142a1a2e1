//! Per-cycle accounting of a daemon loop: wake-up lateness against the
//! ideal release, compute time, deadline misses and skipped releases, in
//! fixed-size histograms (allocated once; recording never allocates), and
//! the 1 Hz [`LoopStatsMsg`] summary (the last window and since start).

use hdrhistogram::Histogram;

use cpt_protocol::wire::{LoopStatsMsg, LoopWindow};
use cpt_protocol::Nanos;

/// Largest value the histograms hold (larger ones saturate), ns.
const MAX_NS: u64 = 60_000_000_000;

fn hist() -> Histogram<u64> {
    // 1 ns .. 60 s at 3 significant figures: about 40 KiB. The bounds are
    // constants that satisfy the crate's rules (low >= 1, high >= 2 low,
    // sigfig <= 5), so this cannot fail at run time.
    Histogram::new_with_bounds(1, MAX_NS, 3).expect("constant histogram bounds are valid")
}

#[derive(Clone, Debug)]
struct Window {
    late: Histogram<u64>,
    compute: Histogram<u64>,
    misses: u64,
    skips: u64,
}

impl Window {
    fn new() -> Window {
        Window {
            late: hist(),
            compute: hist(),
            misses: 0,
            skips: 0,
        }
    }

    fn summary(&self) -> LoopWindow {
        let q = |h: &Histogram<u64>, q: f64| {
            if h.is_empty() {
                0
            } else {
                h.value_at_quantile(q)
            }
        };
        LoopWindow {
            cycles: self.late.len(),
            late_p50_ns: q(&self.late, 0.5),
            late_p99_ns: q(&self.late, 0.99),
            late_p999_ns: q(&self.late, 0.999),
            late_max_ns: self.late.max(),
            compute_p50_ns: q(&self.compute, 0.5),
            compute_p99_ns: q(&self.compute, 0.99),
            compute_max_ns: self.compute.max(),
            misses: self.misses,
            skips: self.skips,
        }
    }
}

/// Accounting of one loop.
#[derive(Clone, Debug)]
pub struct LoopAccounting {
    window: Window,
    total: Window,
}

impl Default for LoopAccounting {
    fn default() -> Self {
        Self::new()
    }
}

impl LoopAccounting {
    pub fn new() -> LoopAccounting {
        LoopAccounting {
            window: Window::new(),
            total: Window::new(),
        }
    }

    /// One cycle: how late it woke, how long it worked, whether it missed
    /// its deadline and how many releases it skipped.
    pub fn record(&mut self, late_ns: u64, compute_ns: u64, missed: bool, skipped: u64) {
        for w in [&mut self.window, &mut self.total] {
            w.late.saturating_record(late_ns.max(1));
            w.compute.saturating_record(compute_ns.max(1));
            w.misses += u64::from(missed);
            w.skips += skipped;
        }
    }

    pub fn total_misses(&self) -> u64 {
        self.total.misses
    }

    /// Fill the statistics of `msg` and start a new window.
    pub fn publish_into(&mut self, msg: &mut LoopStatsMsg) {
        msg.window = self.window.summary();
        msg.total = self.total.summary();
        self.window.late.reset();
        self.window.compute.reset();
        self.window.misses = 0;
        self.window.skips = 0;
    }
}

/// A latency histogram (the executive's reaction latency).
#[derive(Clone, Debug)]
pub struct Latency {
    hist: Histogram<u64>,
}

impl Default for Latency {
    fn default() -> Self {
        Latency { hist: hist() }
    }
}

impl Latency {
    pub fn record(&mut self, ns: u64) {
        self.hist.saturating_record(ns.max(1));
    }

    /// (p50, p99, p99.9, max, count, p90) in ns.
    pub fn summary(&self) -> [u64; 6] {
        if self.hist.is_empty() {
            return [0; 6];
        }
        let h = &self.hist;
        [
            h.value_at_quantile(0.5),
            h.value_at_quantile(0.99),
            h.value_at_quantile(0.999),
            h.max(),
            h.len(),
            h.value_at_quantile(0.9),
        ]
    }
}

/// The statistics window of every daemon, and so the period of its
/// `LoopStatsMsg` (which is also its heartbeat to the watchdog).
pub const STATS_WINDOW: Nanos = Nanos::from_millis(1000);

/// When the next loop statistics (heartbeat) are due: once per
/// [`STATS_WINDOW`] of wall time, the first at start.
#[derive(Clone, Copy, Debug)]
pub struct Heartbeat {
    next_ns: u64,
}

impl Heartbeat {
    /// The first heartbeat is due at `now_ns`.
    pub fn new(now_ns: u64) -> Heartbeat {
        Heartbeat { next_ns: now_ns }
    }

    /// Whether a heartbeat is due at `now_ns`; if so the next one is due a
    /// window later.
    pub fn due(&mut self, now_ns: u64) -> bool {
        let due = now_ns >= self.next_ns;
        if due {
            self.next_ns = now_ns.saturating_add(STATS_WINDOW.0);
        }
        due
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_reset_and_totals_accumulate() {
        let mut a = LoopAccounting::new();
        for i in 0..1000u64 {
            a.record(1000 + i, 500, i == 10, u64::from(i == 10) * 2);
        }
        let mut m = LoopStatsMsg::default();
        a.publish_into(&mut m);
        assert_eq!(m.window.cycles, 1000);
        assert_eq!((m.window.misses, m.window.skips), (1, 2));
        assert!(
            (1490..=1510).contains(&m.window.late_p50_ns),
            "{}",
            m.window.late_p50_ns
        );
        assert!(m.window.late_max_ns >= 1999);
        a.record(5, 5, false, 0);
        a.publish_into(&mut m);
        assert_eq!(m.window.cycles, 1);
        assert_eq!(m.window.misses, 0);
        assert_eq!(m.total.cycles, 1001);
        assert_eq!(m.total.misses, 1);
    }
}
