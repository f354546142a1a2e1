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

/// A closed enum with stable `u8` codes and stable names: the enum, its
/// `ALL` table (in code order), `name`, `from_name`, `TryFrom<u8>` (an
/// unknown code is an [`UnknownCode`], never a fallback) and `Display`.
///
/// ```
/// cpt_protocol::closed_enum! {
///     /// A colour.
///     pub enum Colour: "colour" {
///         Red = 0 => "red",
///         Blue = 1 => "blue",
///     }
/// }
/// assert_eq!(Colour::try_from(1), Ok(Colour::Blue));
/// assert!(Colour::try_from(2).is_err());
/// assert_eq!(Colour::from_name("red"), Some(Colour::Red));
/// ```
#[macro_export]
macro_rules! closed_enum {
    (
        $(#[$meta:meta])*
        $vis:vis enum $ty:ident : $table:literal {
            $( $(#[$vmeta:meta])* $variant:ident = $code:literal => $text:literal ),+ $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
        #[repr(u8)]
        $vis enum $ty {
            $( $(#[$vmeta])* $variant = $code ),+
        }

        impl $ty {
    /// Every value, in code order.
            pub const ALL: [$ty; [$($code),+].len()] = [$($ty::$variant),+];

    /// The stable name (logs, files, the command line).
            pub fn name(self) -> &'static str {
                match self {
                    $( $ty::$variant => $text ),+
                }
            }

    /// The value of a stable name.
            pub fn from_name(name: &str) -> Option<$ty> {
                $ty::ALL.into_iter().find(|v| v.name() == name)
            }
        }

        impl TryFrom<u8> for $ty {
            type Error = $crate::codes::UnknownCode;
            fn try_from(code: u8) -> Result<$ty, $crate::codes::UnknownCode> {
                $ty::ALL
                    .into_iter()
                    .find(|v| *v as u8 == code)
                    .ok_or($crate::codes::UnknownCode { table: $table, code })
            }
        }

        impl ::core::fmt::Display for $ty {
            fn fmt(&self, f: &mut ::core::fmt::Formatter<'_>) -> ::core::fmt::Result {
                f.write_str(self.name())
            }
        }
    };
}

crate::closed_enum! {
    /// The processes of the stack.
    pub enum Process: "process" {
        Sim = 0 => "cpt-sim",
        Sensors = 1 => "cpt-sensors",
        Executive = 2 => "cpt-executive",
        Watchdog = 3 => "cpt-watchdog",
        /// Between the executive and the vehicle's autopilot
        /// (`[interface.frontseat]`).
        Frontseat = 4 => "cpt-frontseat",
    }
}

crate::closed_enum! {
    /// The active behavior. `Complete` and `Aborted` are terminal.
    pub enum Behavior: "behavior" {
        GoToStart = 0 => "goto_start",
        FindPlume = 1 => "find_plume",
        TrackIn = 2 => "track_in",
        TrackOut = 3 => "track_out",
        Reacquire = 4 => "reacquire",
        FlyBy = 5 => "flyby",
        GoToHome = 6 => "goto_home",
        Complete = 7 => "complete",
        Aborted = 8 => "aborted",
    }
}

impl Behavior {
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

crate::closed_enum! {
    /// Why the watchdog aborted the mission: the code on the wire
    /// (`AbortMsg::cause`) and in the latch file. 0 is "not latched" on the
    /// wire and is in no table.
    pub enum AbortCode: "abort cause" {
        /// More than `cage.abort_outside_m` outside the OpArea.
        Cage = 1 => "cage",
        /// No navigation within its budget.
        NavStale = 2 => "nav_stale",
        /// No command from the executive within its budget.
        ExecutiveSilent = 3 => "executive_silent",
        /// A peer process's node is dead.
        PeerDead = 4 => "peer_dead",
        /// No sample from cpt-sensors within its budget (policy "abort").
        SamplesStale = 5 => "samples_stale",
        /// A daemon missed too many deadlines in one window.
        DeadlineMisses = 6 => "deadline_misses",
        /// The persisted latch exists but cannot be read or parsed (fail
        /// closed: treated as latched).
        LatchUnreadable = 7 => "latch_unreadable",
        /// A payload instrument's readings invalid for its budget (policy
        /// "abort").
        InstrumentStale = 8 => "instrument_stale",
    }
}

impl AbortCode {
    /// The wire's cause field: 0 when nothing is latched.
    pub fn decode_cause(code: u8) -> Result<Option<AbortCode>, UnknownCode> {
        if code == 0 {
            Ok(None)
        } else {
            AbortCode::try_from(code).map(Some)
        }
    }
}

crate::closed_enum! {
    /// Whether the latch file, the record of the watchdog's latch, agrees
    /// with the latch it holds in memory (`AbortMsg::latch_record`). The
    /// latch is the watchdog's state: whatever its record says, an abort
    /// stays latched until an operator's reset.
    pub enum LatchRecord: "latch record" {
        /// The record agrees: no file while nothing is latched, the cause
        /// while latched.
        Ok = 0 => "ok",
        /// The latch is being written and is not confirmed yet.
        Pending = 1 => "pending",
        /// Latched, but the file is gone (being written again).
        Missing = 2 => "missing",
        /// Something other than a private regular file of the watchdog's
        /// user is at the path: a symlink, FIFO, socket, directory, or a
        /// file another user owns or others may read or write.
        NotPrivate = 3 => "not_private",
        /// The file cannot be read, or holds no cause code.
        Unreadable = 4 => "unreadable",
        /// The latch cannot be written (a read-only or full file system,
        /// a missing directory).
        Unwritable = 5 => "unwritable",
        /// The file holds another cause than the one latched.
        Disagrees = 6 => "disagrees",
    }
}

crate::closed_enum! {
    /// The watchdog's verdict class on the wire (`AbortMsg::verdict`).
    pub enum VerdictCode: "verdict" {
        Healthy = 0 => "healthy",
        Degraded = 1 => "degraded",
        Abort = 2 => "abort",
    }
}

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
