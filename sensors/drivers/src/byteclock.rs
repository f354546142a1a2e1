//! Reception times of a byte stream in a synchronous simulated run: each
//! byte is placed on the simulated step that wrote it, by count.
//!
//! The simulator publishes, with each clock tick, how many bytes it has
//! written to the stream so far. The reader hands every chunk it reads to
//! [`ByteClock::split`], which passes each part on with the time of the
//! first tick whose count covers it. Bytes no tick read so far covers
//! (their step's tick not yet read) are held until one does. So the
//! reception of every byte is a function of the simulator's steps alone,
//! however late the reader was scheduled: the same run gives the same
//! receptions, bit for bit.
//!
//! Contract: pure, fixed size (the held bytes too), no allocation. Ticks
//! come in order of publication with counts that never decrease; a count
//! that falls (a restarted simulator) starts the stream over.

/// Ticks remembered that cover bytes not yet read: the depth of the
/// clock's subscriber queue.
pub const TICKS: usize = 1024;
/// Bytes held waiting for their tick: far more than a step writes.
pub const HELD: usize = 64 * 1024;

pub struct ByteClock {
    count: [u64; TICKS],
    t: [u64; TICKS],
    head: usize,
    len: usize,
    /// Bytes passed on so far (the stream offset of the first held byte).
    consumed: u64,
    held: [u8; HELD],
    n_held: usize,
    /// Bytes passed on with the newest tick's time because they did not fit
    /// the held buffer (a reader far behind; counted, never silent).
    pub overflow: u64,
    /// Ticks forgotten unused because the ring was full (their bytes then
    /// take a later tick's time), and bytes held when the writer started
    /// over (dropped with the old stream).
    pub ticks_forgotten: u64,
    pub bytes_discarded: u64,
    /// The newest tick's count and time.
    newest: Option<(u64, u64)>,
}

impl Default for ByteClock {
    fn default() -> ByteClock {
        ByteClock {
            count: [0; TICKS],
            t: [0; TICKS],
            head: 0,
            len: 0,
            consumed: 0,
            held: [0; HELD],
            n_held: 0,
            overflow: 0,
            ticks_forgotten: 0,
            bytes_discarded: 0,
            newest: None,
        }
    }
}

impl ByteClock {
    /// A tick as read from the clock: `count` bytes written by the end of
    /// the step at simulated time `t_ns`.
    pub fn tick(&mut self, count: u64, t_ns: u64) {
        if self.newest.is_some_and(|(c, _)| count < c) {
            // The writer started over: so does the stream.
            self.bytes_discarded += self.n_held as u64;
            self.len = 0;
            self.consumed = 0;
            self.n_held = 0;
        }
        self.newest = Some((count, t_ns));
        if self.len > 0 && self.count[(self.head + self.len - 1) % TICKS] >= count {
            // No new bytes: the earlier tick's time stands for them.
            return;
        }
        if self.len == TICKS {
            self.head = (self.head + 1) % TICKS;
            self.len -= 1;
            self.ticks_forgotten += 1;
        }
        let at = (self.head + self.len) % TICKS;
        self.count[at] = count;
        self.t[at] = t_ns;
        self.len += 1;
    }

    /// Bytes written by the newest tick read (0 before any).
    /// Take the bytes written up to the newest tick and not yet received
    /// as lost (a datagram dropped on the way): the next bytes received are
    /// those written next, placed on their own steps. Returns how many.
    pub fn skip_to_written(&mut self) -> u64 {
        let written = self.written();
        if self.n_held > 0 || self.consumed >= written {
            // Held bytes are beyond the newest tick: nothing is missing.
            return 0;
        }
        let skipped = written - self.consumed;
        self.consumed = written;
        // The ticks up to here are spent; keep the newest.
        while self.len > 1 && self.count[self.head] <= written {
            self.head = (self.head + 1) % TICKS;
            self.len -= 1;
        }
        skipped
    }

    pub fn written(&self) -> u64 {
        self.newest.map_or(0, |(c, _)| c)
    }

    /// Bytes passed on so far.
    pub fn consumed(&self) -> u64 {
        self.consumed
    }

    /// Take `bytes` (the next bytes of the stream) and pass on, in order,
    /// every part a tick covers with that tick's simulated time; hold the
    /// rest. Held bytes come out at a later call, after their tick.
    pub fn split(&mut self, bytes: &[u8], mut f: impl FnMut(&[u8], u64)) {
        let room = HELD - self.n_held;
        let (keep, spill) = bytes.split_at(bytes.len().min(room));
        self.held[self.n_held..self.n_held + keep.len()].copy_from_slice(keep);
        self.n_held += keep.len();
        self.release(&mut f);
        if !spill.is_empty() {
            // No room: what is held goes out with the newest time, then
            // the rest of this chunk.
            let t = self.newest.map_or(0, |(_, t)| t);
            if self.n_held > 0 {
                f(&self.held[..self.n_held], t);
                self.consumed += self.n_held as u64;
                self.overflow += self.n_held as u64;
                self.n_held = 0;
            }
            f(spill, t);
            self.consumed += spill.len() as u64;
            self.overflow += spill.len() as u64;
        }
    }

    /// Pass on the held bytes that ticks cover.
    fn release(&mut self, f: &mut impl FnMut(&[u8], u64)) {
        let mut from = 0usize;
        while self.len > 0 && from < self.n_held {
            let (count, t) = (self.count[self.head], self.t[self.head]);
            let end_abs = count.min(self.consumed + self.n_held as u64);
            if end_abs > self.consumed + from as u64 {
                let end = (end_abs - self.consumed) as usize;
                f(&self.held[from..end], t);
                from = end;
            }
            if count <= self.consumed + from as u64 && from < self.n_held {
                // This tick covers no more of what is held: the next one.
                self.head = (self.head + 1) % TICKS;
                self.len -= 1;
            } else {
                break;
            }
        }
        // Ticks wholly behind what is passed on are done.
        let passed = self.consumed + from as u64;
        while self.len > 1 && self.count[self.head] <= passed {
            self.head = (self.head + 1) % TICKS;
            self.len -= 1;
        }
        self.held.copy_within(from..self.n_held, 0);
        self.n_held -= from;
        self.consumed = passed;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parts(c: &mut ByteClock, bytes: &[u8]) -> Vec<(Vec<u8>, u64)> {
        let mut v = Vec::new();
        c.split(bytes, |b, t| v.push((b.to_vec(), t)));
        v
    }

    #[test]
    fn each_byte_gets_the_time_of_the_step_that_wrote_it_however_late_it_is_read() {
        let mut c = ByteClock::default();
        // Steps at 100 and 200 ms wrote 3 and then 2 more bytes; the
        // reader sees them in one read after both ticks.
        c.tick(3, 100);
        c.tick(5, 200);
        let p = parts(&mut c, b"abcde");
        assert_eq!(p, vec![(b"abc".to_vec(), 100), (b"de".to_vec(), 200)]);
        assert_eq!(c.consumed(), 5);
        // A step that wrote nothing, then one that wrote a byte.
        c.tick(5, 300);
        c.tick(6, 400);
        assert_eq!(parts(&mut c, b"f"), vec![(b"f".to_vec(), 400)]);
    }

    #[test]
    fn after_a_lost_datagram_the_next_ones_land_on_their_own_steps() {
        let mut c = ByteClock::default();
        c.tick(4, 100);
        assert_eq!(parts(&mut c, b"abcd"), vec![(b"abcd".to_vec(), 100)]);
        // The datagram of step 200 never comes; the reader gives it up.
        c.tick(8, 200);
        assert_eq!(parts(&mut c, b""), vec![]);
        assert_eq!(c.skip_to_written(), 4);
        assert_eq!(c.skip_to_written(), 0);
        c.tick(12, 300);
        assert_eq!(parts(&mut c, b"ijkl"), vec![(b"ijkl".to_vec(), 300)]);
        assert_eq!(c.consumed(), c.written());
        // Bytes read ahead of their tick are not missing ones.
        assert_eq!(parts(&mut c, b"mn"), vec![]);
        assert_eq!(c.skip_to_written(), 0);
        c.tick(14, 400);
        assert_eq!(parts(&mut c, b""), vec![(b"mn".to_vec(), 400)]);
    }

    #[test]
    fn bytes_read_before_their_tick_wait_for_it() {
        let mut c = ByteClock::default();
        c.tick(2, 100);
        // Four bytes read: two are the 100 ms step's, two a step whose
        // tick is not read yet.
        assert_eq!(parts(&mut c, b"abcd"), vec![(b"ab".to_vec(), 100)]);
        assert_eq!(c.consumed(), 2);
        c.tick(4, 200);
        assert_eq!(parts(&mut c, b""), vec![(b"cd".to_vec(), 200)]);
        // Split reads of one step's bytes get the same time.
        c.tick(8, 300);
        assert_eq!(parts(&mut c, b"ef"), vec![(b"ef".to_vec(), 300)]);
        assert_eq!(parts(&mut c, b"gh"), vec![(b"gh".to_vec(), 300)]);
        assert_eq!(c.consumed(), c.written());
    }

    #[test]
    fn a_count_that_falls_starts_the_stream_over() {
        let mut c = ByteClock::default();
        c.tick(4, 100);
        assert_eq!(parts(&mut c, b"abcd").len(), 1);
        c.tick(2, 50);
        assert_eq!(parts(&mut c, b"xy"), vec![(b"xy".to_vec(), 50)]);
    }

    #[test]
    fn a_reader_far_behind_passes_its_bytes_on_with_the_newest_time_and_counts_them() {
        let mut c = ByteClock::default();
        c.tick(1, 100);
        let big = vec![b'x'; HELD + 10];
        let p = parts(&mut c, &big);
        let total: usize = p.iter().map(|(b, _)| b.len()).sum();
        assert_eq!(total, big.len(), "nothing lost");
        assert!(c.overflow > 0);
    }
}
