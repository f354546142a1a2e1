//! When the next message of a fixed-rate stream will arrive, for a
//! consumer that busy-polls for it (`cpt-executive --spin-us`).
//!
//! The producer publishes message `seq` at `base + seq × period` plus a
//! delay of its own (its wake-up and its work, and those of whoever feeds
//! it): a delay that is never negative, mostly small and sometimes large.
//! Predicting the next arrival from the last one (`last + period`) carries
//! the last delay into the prediction, so a late message makes the
//! consumer start polling late for the next, on-time one, which then
//! waits for an event wake-up (measured under load: one sample in 25,
//! 100–450 µs each, the whole reaction p99). The grid does not move: the
//! prediction here is the grid plus the least delay of the last
//! [`WINDOW`] messages, so one late message shifts nothing.
//!
//! Pure: no clock, no allocation.

/// Messages over which the least delay is taken (3.2 s at 10 Hz): long
/// enough that late messages never set it, short enough to follow a
/// producer whose phase moved (a restart, a skipped release).
pub const WINDOW: usize = 32;

/// The grid of a stream and the least recent delay on it.
#[derive(Clone, Debug)]
pub struct ArrivalPredictor {
    period_ns: u64,
    /// `stamp - seq × period` of the last messages (a ring).
    offsets: [i128; WINDOW],
    len: usize,
    next: usize,
    last_seq: Option<u64>,
}

impl ArrivalPredictor {
    /// A stream with one message every `period_ns` of this clock.
    pub fn new(period_ns: u64) -> ArrivalPredictor {
        ArrivalPredictor {
            period_ns,
            offsets: [0; WINDOW],
            len: 0,
            next: 0,
            last_seq: None,
        }
    }

    /// Message `seq` arrived (was stamped) at `stamp_ns`. A sequence that
    /// goes back (the producer restarted) starts the grid anew.
    pub fn observe(&mut self, seq: u64, stamp_ns: u64) {
        if self.last_seq.is_some_and(|last| seq <= last) {
            self.len = 0;
            self.next = 0;
        }
        self.last_seq = Some(seq);
        self.offsets[self.next] = stamp_ns as i128 - seq as i128 * self.period_ns as i128;
        self.next = (self.next + 1) % WINDOW;
        self.len = (self.len + 1).min(WINDOW);
    }

    /// When the message after the last one observed should arrive: its
    /// grid point plus the least recent delay. None before any message.
    pub fn expected_next_ns(&self) -> Option<u64> {
        let seq = self.last_seq?.checked_add(1)?;
        let base = self.offsets[..self.len].iter().min()?;
        let t = base + seq as i128 * self.period_ns as i128;
        u64::try_from(t).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: u64 = 100_000_000;

    #[test]
    fn one_late_message_does_not_delay_the_next_prediction() {
        let mut a = ArrivalPredictor::new(P);
        assert_eq!(a.expected_next_ns(), None);
        // On the grid at 1 s + 40 us, then one message 1.2 ms late.
        for seq in 1..=10 {
            a.observe(seq, 1_000_000_000 + seq * P + 40_000);
        }
        assert_eq!(a.expected_next_ns(), Some(1_000_000_000 + 11 * P + 40_000));
        a.observe(11, 1_000_000_000 + 11 * P + 1_240_000);
        assert_eq!(a.expected_next_ns(), Some(1_000_000_000 + 12 * P + 40_000));
        // What predicting from the last arrival would have said: 1.2 ms
        // late, past a 1 ms spin lead.
        let from_last = 1_000_000_000 + 11 * P + 1_240_000 + P;
        assert!(from_last - a.expected_next_ns().unwrap() > 1_000_000);
    }

    #[test]
    fn a_gap_in_the_sequence_keeps_the_grid() {
        let mut a = ArrivalPredictor::new(P);
        a.observe(1, P + 50_000);
        a.observe(2, 2 * P + 30_000);
        // Messages 3 and 4 lost.
        a.observe(5, 5 * P + 60_000);
        assert_eq!(a.expected_next_ns(), Some(6 * P + 30_000));
    }

    #[test]
    fn a_moved_phase_is_followed_within_the_window() {
        let mut a = ArrivalPredictor::new(P);
        for seq in 1..=WINDOW as u64 {
            a.observe(seq, seq * P);
        }
        // The producer's phase moves 3 ms later for good (a skipped
        // release would look like this): the old phase holds for a
        // window, then the new one is taken.
        for seq in WINDOW as u64 + 1..=2 * WINDOW as u64 {
            let next = a.expected_next_ns().unwrap();
            assert!(next <= seq * P + 3_000_000);
            a.observe(seq, seq * P + 3_000_000);
        }
        assert_eq!(
            a.expected_next_ns(),
            Some((2 * WINDOW as u64 + 1) * P + 3_000_000)
        );
    }

    #[test]
    fn a_restarted_producer_starts_a_new_grid() {
        let mut a = ArrivalPredictor::new(P);
        for seq in 1..=20 {
            a.observe(seq, 10 * P + seq * P);
        }
        // Restart: sequence from 1 again, on a new phase 7 ms later.
        a.observe(1, 40 * P + 7_000_000);
        assert_eq!(a.expected_next_ns(), Some(41 * P + 7_000_000));
    }

    #[test]
    fn stamps_before_the_grid_origin_do_not_wrap() {
        let mut a = ArrivalPredictor::new(P);
        // A sequence number ahead of the clock (a producer with a long
        // history, a young clock): the grid's origin is negative.
        a.observe(1_000, 5 * P);
        assert_eq!(a.expected_next_ns(), Some(6 * P));
        a.observe(u64::MAX, 0);
        assert_eq!(a.expected_next_ns(), None);
    }
}
