//! Logging a state on change without flapping: a state that flips every
//! cycle (a verdict at the OpArea's edge, a heartbeat at its budget) gives
//! at most one journal line per interval, and the line says how many
//! changes it stands for. Pure: time comes in as data, nothing allocates.
//!
//! Rule: the first state is logged at once; a change is logged at once
//! when the last line is at least `interval` old; otherwise it is held,
//! and once `interval` has passed since the last line the state then
//! current is logged with the number of changes held (also when it is the
//! state last logged: the flapping shows). Nothing is lost but the order
//! of the held flips.

use cpt_protocol::Nanos;

/// One line to log: the state, and how many changes since the previous
/// line it stands for (1 for a plain change; more when flips were held).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Line<T> {
    pub state: T,
    pub changes: u32,
}

/// See the module docs.
#[derive(Clone, Debug)]
pub struct ChangeLog<T> {
    interval: Nanos,
    current: Option<T>,
    last_line: Nanos,
    held: u32,
}

impl<T: Copy + PartialEq> ChangeLog<T> {
    pub fn new(interval: Nanos) -> ChangeLog<T> {
        ChangeLog {
            interval,
            current: None,
            last_line: Nanos::ZERO,
            held: 0,
        }
    }

    /// The state at `now`; `Some` when a line is due.
    pub fn observe(&mut self, now: Nanos, state: T) -> Option<Line<T>> {
        let Some(current) = self.current else {
            self.current = Some(state);
            self.last_line = now;
            return Some(Line { state, changes: 0 });
        };
        if current != state {
            self.current = Some(state);
            self.held += 1;
        }
        let quiet = now.0.saturating_sub(self.last_line.0) >= self.interval.0;
        if self.held > 0 && quiet {
            let changes = self.held;
            self.held = 0;
            self.last_line = now;
            return Some(Line { state, changes });
        }
        None
    }

    /// Changes held back and not logged yet (for a final line).
    pub fn held(&self) -> u32 {
        self.held
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn a_state_flipping_every_200_ms_gives_at_most_one_line_a_second_with_its_count() {
        let mut log = ChangeLog::new(Nanos(1000 * MS));
        let mut lines = Vec::new();
        // 50 Hz for 60 s, the state flipping every 200 ms.
        for cycle in 0..3000u64 {
            let now = Nanos(cycle * 20 * MS);
            let state = (cycle / 10) % 2 == 1;
            if let Some(l) = log.observe(now, state) {
                lines.push((now, l));
            }
        }
        assert!(lines.len() <= 61, "{} lines", lines.len());
        for w in lines.windows(2) {
            assert!(w[1].0 .0 - w[0].0 .0 >= 1000 * MS, "{:?}", w);
        }
        // Every change is accounted for: 299 flips after the first state.
        let counted: u32 = lines.iter().map(|(_, l)| l.changes).sum::<u32>() + log.held();
        assert_eq!(counted, 299);
    }

    #[test]
    fn a_rare_change_is_logged_at_once_and_a_held_one_once_the_interval_passes() {
        let mut log = ChangeLog::new(Nanos(1000 * MS));
        assert_eq!(
            log.observe(Nanos(0), 'h'),
            Some(Line {
                state: 'h',
                changes: 0
            })
        );
        assert_eq!(log.observe(Nanos(10 * MS), 'h'), None);
        assert_eq!(
            log.observe(Nanos(5000 * MS), 'd'),
            Some(Line {
                state: 'd',
                changes: 1
            })
        );
        // Back within the interval: held, then logged as it stands.
        assert_eq!(log.observe(Nanos(5200 * MS), 'h'), None);
        assert_eq!(log.observe(Nanos(5900 * MS), 'h'), None);
        assert_eq!(
            log.observe(Nanos(6000 * MS), 'h'),
            Some(Line {
                state: 'h',
                changes: 1
            })
        );
        assert_eq!(log.observe(Nanos(9000 * MS), 'h'), None);
    }
}
