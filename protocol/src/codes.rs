//! The closed code tables carried on the wire, in the latch file and in
//! the mission log: processes, planner behaviors, abort causes and the
//! watchdog's verdict.
//!
//! Each table converts from its `u8` code with `TryFrom`, and an unknown
//! code is an error ([`UnknownCode`]), never a fallback: a receiver that
//! cannot name what it got says so (and safety code treats it as an abort).

use std::fmt;

/// A code that is in no table.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UnknownCode {
    /// Which table was asked.
    pub table: &'static str,
    pub code: u8,
}

impl fmt::Display for UnknownCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "unknown {} code {}", self.table, self.code)
    }
}

impl std::error::Error for UnknownCode {}

/// `TryFrom<u8>` by lookup in the table's `ALL` (whose order is the code).
macro_rules! code_table {
    ($ty:ident, $table:literal) => {
        impl TryFrom<u8> for $ty {
            type Error = UnknownCode;
            fn try_from(code: u8) -> Result<$ty, UnknownCode> {
                $ty::ALL
                    .iter()
                    .copied()
                    .find(|v| *v as u8 == code)
                    .ok_or(UnknownCode {
                        table: $table,
                        code,
                    })
            }
        }

        impl fmt::Display for $ty {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.name())
            }
        }
    };
}

/// The processes of the stack.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Process {
    Sim = 0,
    Sensors = 1,
    Executive = 2,
    Watchdog = 3,
}

impl Process {
    pub const ALL: [Process; 4] = [
        Process::Sim,
        Process::Sensors,
        Process::Executive,
        Process::Watchdog,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Process::Sim => "cpt-sim",
            Process::Sensors => "cpt-sensors",
            Process::Executive => "cpt-executive",
            Process::Watchdog => "cpt-watchdog",
        }
    }
}

code_table!(Process, "process");

/// The active behavior. `Complete` and `Aborted` are terminal.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum Behavior {
    GoToStart = 0,
    FindPlume = 1,
    TrackIn = 2,
    TrackOut = 3,
    Reacquire = 4,
    FlyBy = 5,
    GoToHome = 6,
    Complete = 7,
    Aborted = 8,
}

impl Behavior {
    pub const ALL: [Behavior; 9] = [
        Behavior::GoToStart,
        Behavior::FindPlume,
        Behavior::TrackIn,
        Behavior::TrackOut,
        Behavior::Reacquire,
        Behavior::FlyBy,
        Behavior::GoToHome,
        Behavior::Complete,
        Behavior::Aborted,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Behavior::GoToStart => "goto_start",
            Behavior::FindPlume => "find_plume",
            Behavior::TrackIn => "track_in",
            Behavior::TrackOut => "track_out",
            Behavior::Reacquire => "reacquire",
            Behavior::FlyBy => "flyby",
            Behavior::GoToHome => "goto_home",
            Behavior::Complete => "complete",
            Behavior::Aborted => "aborted",
        }
    }

    pub fn is_terminal(self) -> bool {
        matches!(self, Behavior::Complete | Behavior::Aborted)
    }

    /// Behaviors of the search proper, where the Cage applies.
    pub fn is_caged(self) -> bool {
        matches!(
            self,
            Behavior::FindPlume
                | Behavior::TrackIn
                | Behavior::TrackOut
                | Behavior::Reacquire
                | Behavior::FlyBy
        )
    }

    /// Behaviors that steer in the flow frame.
    pub fn needs_flow(self) -> bool {
        matches!(
            self,
            Behavior::FindPlume | Behavior::TrackIn | Behavior::TrackOut | Behavior::Reacquire
        )
    }

    /// Behaviors in which a detection means something (Go-To, Fly-By and
    /// the terminal states ignore the fluorometer).
    pub fn listens(self) -> bool {
        self.needs_flow()
    }
}

code_table!(Behavior, "behavior");

/// Why the watchdog aborted the mission: the code on the wire
/// (`AbortMsg::cause`) and in the latch file. 0 is "not latched" on the
/// wire and is in no table.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum AbortCode {
    /// More than `cage.abort_outside_m` outside the OpArea.
    Cage = 1,
    /// No navigation within its budget.
    NavStale = 2,
    /// No command from the executive within its budget.
    ExecutiveSilent = 3,
    /// A peer process's node is dead.
    PeerDead = 4,
    /// No sample from cpt-sensors within its budget (policy "abort").
    SamplesStale = 5,
    /// A daemon missed too many deadlines in one window.
    DeadlineMisses = 6,
    /// The persisted latch exists but cannot be read or parsed (fail
    /// closed: treated as latched).
    LatchUnreadable = 7,
}

impl AbortCode {
    pub const ALL: [AbortCode; 7] = [
        AbortCode::Cage,
        AbortCode::NavStale,
        AbortCode::ExecutiveSilent,
        AbortCode::PeerDead,
        AbortCode::SamplesStale,
        AbortCode::DeadlineMisses,
        AbortCode::LatchUnreadable,
    ];

    pub fn name(self) -> &'static str {
        match self {
            AbortCode::Cage => "cage",
            AbortCode::NavStale => "nav_stale",
            AbortCode::ExecutiveSilent => "executive_silent",
            AbortCode::PeerDead => "peer_dead",
            AbortCode::SamplesStale => "samples_stale",
            AbortCode::DeadlineMisses => "deadline_misses",
            AbortCode::LatchUnreadable => "latch_unreadable",
        }
    }

    /// By name, as written in the latch file and the logs.
    pub fn from_name(name: &str) -> Option<AbortCode> {
        AbortCode::ALL.into_iter().find(|c| c.name() == name)
    }

    /// The wire's cause field: 0 when nothing is latched.
    pub fn decode_cause(code: u8) -> Result<Option<AbortCode>, UnknownCode> {
        if code == 0 {
            Ok(None)
        } else {
            AbortCode::try_from(code).map(Some)
        }
    }
}

code_table!(AbortCode, "abort cause");

/// The watchdog's verdict class on the wire (`AbortMsg::verdict`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum VerdictCode {
    Healthy = 0,
    Degraded = 1,
    Abort = 2,
}

impl VerdictCode {
    pub const ALL: [VerdictCode; 3] = [
        VerdictCode::Healthy,
        VerdictCode::Degraded,
        VerdictCode::Abort,
    ];

    pub fn name(self) -> &'static str {
        match self {
            VerdictCode::Healthy => "healthy",
            VerdictCode::Degraded => "degraded",
            VerdictCode::Abort => "abort",
        }
    }
}

code_table!(VerdictCode, "verdict");

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_code_round_trips_and_unknown_codes_are_errors() {
        for p in Process::ALL {
            assert_eq!(Process::try_from(p as u8), Ok(p));
        }
        for b in Behavior::ALL {
            assert_eq!(Behavior::try_from(b as u8), Ok(b));
        }
        for c in AbortCode::ALL {
            assert_eq!(AbortCode::try_from(c as u8), Ok(c));
            assert_eq!(AbortCode::from_name(c.name()), Some(c));
        }
        for v in VerdictCode::ALL {
            assert_eq!(VerdictCode::try_from(v as u8), Ok(v));
        }
        assert_eq!(
            Process::try_from(9),
            Err(UnknownCode {
                table: "process",
                code: 9
            })
        );
        assert!(Behavior::try_from(Behavior::ALL.len() as u8).is_err());
        assert!(AbortCode::try_from(0).is_err());
        assert_eq!(AbortCode::decode_cause(0), Ok(None));
        assert!(AbortCode::decode_cause(200).is_err());
        assert!(VerdictCode::try_from(3).is_err());
    }
}
