//! Reception times in a simulated domain: a byte's kernel (or read) time on
//! the monotonic clock, placed on the simulator's clock (pure, fixed size).
//!
//! The simulator writes a step's bytes, then publishes its clock tick
//! stamped with the monotonic time of publication. So bytes received at
//! monotonic `w` were written in the step of the first tick stamped at or
//! after `w`, and that tick's simulated time is their reception time,
//! however late the reader was scheduled: a stall of the reader no longer
//! turns into warp × stall of apparent transport delay.

/// Ticks remembered: at 10 Hz simulated and 30× warp, 1024 ticks are 3.4 s
/// of wall time, the depth of the clock's subscriber queue.
pub const TICKS: usize = 1024;

/// The recent ticks, (monotonic stamp, simulated time), oldest first.
pub struct ClockMap {
    stamp: [u64; TICKS],
    t: [u64; TICKS],
    /// Index of the oldest.
    head: usize,
    len: usize,
}

impl Default for ClockMap {
    fn default() -> ClockMap {
        ClockMap {
            stamp: [0; TICKS],
            t: [0; TICKS],
            head: 0,
            len: 0,
        }
    }
}

impl ClockMap {
    /// A tick as read from the clock (in order of publication).
    pub fn tick(&mut self, stamp_ns: u64, t_ns: u64) {
        let at = (self.head + self.len) % TICKS;
        self.stamp[at] = stamp_ns;
        self.t[at] = t_ns;
        if self.len < TICKS {
            self.len += 1;
        } else {
            self.head = (self.head + 1) % TICKS;
        }
    }

    /// The simulated time of the newest tick (0 before any).
    pub fn newest(&self) -> u64 {
        match self.len {
            0 => 0,
            n => self.t[(self.head + n - 1) % TICKS],
        }
    }

    /// Simulated reception time of bytes received at monotonic `w`: the
    /// first tick stamped at or after it; bytes newer than every tick read
    /// so far (their step's tick not yet published) get the newest tick,
    /// and bytes older than the oldest remembered the oldest.
    pub fn reception(&self, w: u64) -> u64 {
        if self.len == 0 {
            return 0;
        }
        let at = |i: usize| (self.head + i) % TICKS;
        // Stamps are non-decreasing: binary search for the first >= w.
        let (mut lo, mut hi) = (0, self.len);
        while lo < hi {
            let mid = (lo + hi) / 2;
            if self.stamp[at(mid)] < w {
                lo = mid + 1;
            } else {
                hi = mid;
            }
        }
        self.t[at(lo.min(self.len - 1))]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bytes_take_the_time_of_the_first_tick_published_after_them() {
        let mut m = ClockMap::default();
        assert_eq!(m.reception(5), 0);
        // Ticks every 3 ms of wall, 100 ms of simulation.
        for k in 1..=10u64 {
            m.tick(1_000 + 3 * k, 100 * k);
        }
        assert_eq!(m.newest(), 1_000);
        // Received just before tick 4 was published: step 4's bytes.
        assert_eq!(m.reception(1_011), 400);
        assert_eq!(m.reception(1_012), 400);
        assert_eq!(m.reception(1_013), 500);
        // Before every tick: the oldest; after every tick: the newest.
        assert_eq!(m.reception(0), 100);
        assert_eq!(m.reception(u64::MAX), 1_000);
    }

    #[test]
    fn the_map_keeps_the_newest_ticks_once_full() {
        let mut m = ClockMap::default();
        let n = TICKS as u64 + 100;
        for k in 0..n {
            m.tick(10 * k, k);
        }
        assert_eq!(m.newest(), n - 1);
        // The first 100 were forgotten: anything before maps to the oldest.
        assert_eq!(m.reception(0), 100);
        assert_eq!(m.reception(10 * 500 - 1), 500);
        assert_eq!(m.reception(10 * (n - 1)), n - 1);
    }
}
