//! `cpt-drivers`: the byte formats of the instruments and the front seat,
//! pure. Frames in, typed readings out; typed readings in, frames out (the
//! simulator's byte-level HIL speaks the same formats).
//!
//! Contract:
//! * Pure: no clock, no I/O, no threads. Reception times come in as data
//!   ([`Nanos`]); [`timing`] maps an instrument's own time stamps onto them.
//! * No allocation in any per-frame path: framing, parsing and encoding
//!   work on `&[u8]`, fixed-size arrays and caller-provided buffers
//!   ([`text::LineBuf`] for the text formats, `&mut [u8]` for PD0).
//!   `tests/no_alloc.rs` proves it with a counting allocator.
//! * Any input is answered, never a panic: bytes from a serial line may be
//!   anything (non-UTF-8, truncated, garbage between frames). A frame that
//!   is not accepted is a [`ParseError`]: a [`Reject`] reason and the field
//!   it was found in. [`fuzz`] exercises every parser with mutated frames.
//! * Fail closed: a frame the instrument itself marks invalid (NMEA status
//!   `V`, GGA quality 0, PD6 status `V`, a PD0 profile with no good
//!   velocity) is rejected as [`Reject::NotValid`], never passed on as a
//!   reading.
//!
//! Modules: [`byteclock`] (reception by byte count in a synchronous
//! simulated run), [`framing`] (bytes to frames), [`nmea`] (GGA, RMC, HDT, HDG),
//! [`eco`] (ECO-series fluorometer lines), [`pd6`] and [`pd0`] (RDI ADCP
//! ASCII and binary output), [`timing`] (instrument time to receiver
//! time), [`fuzz`] (the deterministic fuzz harness), [`text`] (the
//! fixed-capacity line buffer the text encoders write into).

use std::fmt;

pub use cpt_protocol::Nanos;

pub mod byteclock;
pub mod eco;
pub mod framing;
pub mod fuzz;
pub mod nmea;
pub mod pd0;
pub mod pd6;
pub mod text;
pub mod timing;

cpt_protocol::closed_enum! {
    /// Why a frame (or a time stamp) was not accepted.
    pub enum Reject: "frame reject" {
        /// A line or ensemble longer than the framer's buffer.
        TooLong = 0 => "too_long",
        /// Bytes before a frame start (`$`/`!`, `:`, 0x7F 0x7F).
        NoStart = 1 => "no_start",
        /// A format that requires a checksum, without one.
        MissingChecksum = 2 => "missing_checksum",
        /// The checksum does not match the frame.
        Checksum = 3 => "checksum",
        /// The structure is wrong: a missing `*`, bad hex, a byte that is
        /// not printable ASCII, a malformed address.
        Format = 4 => "format",
        /// A well-formed frame of a type this crate does not read.
        UnknownSentence = 5 => "unknown_sentence",
        /// Too few or too many fields (for PD0: a required data type is
        /// missing).
        FieldCount = 6 => "field_count",
        /// A field that does not parse as its type.
        BadField = 7 => "bad_field",
        /// A field that parses but lies outside its physical or format range.
        OutOfRange = 8 => "out_of_range",
        /// The instrument itself says the data is invalid.
        NotValid = 9 => "not_valid",
        /// A PD0 byte count or offset inconsistent with the frame.
        Length = 10 => "length",
        /// The same time stamp as the previous accepted frame.
        Duplicate = 11 => "duplicate",
        /// A time stamp earlier than the previous accepted frame.
        OutOfOrder = 12 => "out_of_order",
        /// The frame's time stamp disagrees with the receiver's clock by
        /// more than the configured bound.
        TimeOffset = 13 => "time_offset",
    }
}

/// A rejected frame: why, and where.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct ParseError {
    /// Why.
    pub reject: Reject,
    /// 0 for the frame as a whole; otherwise the 1-based index of the
    /// offending field (text formats: the comma or whitespace field after
    /// the address/identifier, so field 1 is the first data field; PD0:
    /// the 1-based index of the data type in the offset table).
    pub field: u8,
}

impl ParseError {
    /// A rejection of the frame as a whole.
    pub const fn frame(reject: Reject) -> ParseError {
        ParseError { reject, field: 0 }
    }

    /// A rejection found in field `field` (1-based).
    pub const fn at(reject: Reject, field: u8) -> ParseError {
        ParseError { reject, field }
    }
}

impl From<Reject> for ParseError {
    fn from(reject: Reject) -> ParseError {
        ParseError::frame(reject)
    }
}

impl fmt::Display for ParseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.field == 0 {
            write!(f, "frame: {}", self.reject)
        } else {
            write!(f, "field {}: {}", self.field, self.reject)
        }
    }
}

impl std::error::Error for ParseError {}

cpt_protocol::closed_enum! {
    /// Why an encoder could not write a frame.
    pub enum EncodeError: "encode error" {
        /// The output buffer is too small for the frame.
        TooSmall = 0 => "too_small",
        /// A value the format cannot represent: not finite, out of the
        /// field's range, or inconsistent (a cell count beyond the
        /// velocity table).
        Unrepresentable = 1 => "unrepresentable",
    }
}

impl std::error::Error for EncodeError {}

/// Accepted frames and rejections by reason.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    /// Frames accepted.
    pub accepted: u64,
    /// Indexed by `Reject as usize`.
    pub rejected: [u64; Reject::ALL.len()],
}

impl Counters {
    /// The rejections by reason, `format=3 checksum=1` (for logs and
    /// reports; allocates).
    pub fn reasons(&self) -> String {
        let mut s = String::new();
        for r in Reject::ALL {
            let n = self.rejected(r);
            if n > 0 {
                if !s.is_empty() {
                    s.push(' ');
                }
                s.push_str(&format!("{}={n}", r.name()));
            }
        }
        s
    }

    /// Count one outcome.
    pub fn record<T>(&mut self, r: &Result<T, ParseError>) {
        match r {
            Ok(_) => self.accepted += 1,
            Err(e) => self.reject(e.reject),
        }
    }

    /// Count one rejection.
    pub fn reject(&mut self, r: Reject) {
        if let Some(n) = self.rejected.get_mut(r as usize) {
            *n += 1;
        }
    }

    /// Rejections for one reason.
    pub fn rejected(&self, r: Reject) -> u64 {
        self.rejected.get(r as usize).copied().unwrap_or(0)
    }

    /// Rejections for every reason.
    pub fn total_rejected(&self) -> u64 {
        self.rejected.iter().sum()
    }
}

/// Nanoseconds in one day.
pub const DAY_NS: u64 = 86_400 * Nanos::PER_SECOND;

/// A time of day, nanoseconds since midnight (UTC for NMEA, the
/// instrument's clock for the others), always below [`DAY_NS`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct TimeOfDay(u64);

impl TimeOfDay {
    /// Midnight.
    pub const MIDNIGHT: TimeOfDay = TimeOfDay(0);

    /// From nanoseconds since midnight; `None` from a day or more.
    pub const fn from_ns(ns: u64) -> Option<TimeOfDay> {
        if ns < DAY_NS {
            Some(TimeOfDay(ns))
        } else {
            None
        }
    }

    /// From hours, minutes, seconds and nanoseconds; `None` when any is out
    /// of its range (a leap second, 60, is out of range: the formats here
    /// cannot place it unambiguously).
    pub const fn from_hms_ns(h: u8, m: u8, s: u8, ns: u32) -> Option<TimeOfDay> {
        if h >= 24 || m >= 60 || s >= 60 || ns as u64 >= Nanos::PER_SECOND {
            return None;
        }
        let secs = h as u64 * 3600 + m as u64 * 60 + s as u64;
        Some(TimeOfDay(secs * Nanos::PER_SECOND + ns as u64))
    }

    /// Nanoseconds since midnight.
    pub const fn ns(self) -> u64 {
        self.0
    }

    /// Hours, minutes, seconds and nanoseconds.
    pub const fn hms_ns(self) -> (u8, u8, u8, u32) {
        let secs = self.0 / Nanos::PER_SECOND;
        let ns = (self.0 % Nanos::PER_SECOND) as u32;
        (
            (secs / 3600) as u8,
            ((secs / 60) % 60) as u8,
            (secs % 60) as u8,
            ns,
        )
    }
}

/// A calendar date (proleptic Gregorian). Valid when made by [`Date::new`]
/// or [`Date::from_yy`], as every parser's dates are; one built field by
/// field is the caller's to check (the encoders write it as it is, and
/// nothing panics on a bad one).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Date {
    /// The full year (2024, not 24).
    pub year: u16,
    /// 1 to 12.
    pub month: u8,
    /// 1 to the month's last day.
    pub day: u8,
}

/// Two-digit years below this are 20yy, the others 19yy (the NMEA and ECO
/// formats carry two digits; GPS receivers and these instruments postdate
/// 1980).
pub const TWO_DIGIT_YEAR_PIVOT: u8 = 80;

impl Date {
    /// A date, or `None` when the month or the day does not exist.
    pub const fn new(year: u16, month: u8, day: u8) -> Option<Date> {
        if month == 0 || month > 12 || day == 0 || day > days_in_month(year, month) {
            return None;
        }
        Some(Date { year, month, day })
    }

    /// From a two-digit year (see [`TWO_DIGIT_YEAR_PIVOT`]).
    pub const fn from_yy(yy: u8, month: u8, day: u8) -> Option<Date> {
        if yy > 99 {
            return None;
        }
        let year = if yy < TWO_DIGIT_YEAR_PIVOT {
            2000 + yy as u16
        } else {
            1900 + yy as u16
        };
        Date::new(year, month, day)
    }

    /// The last two digits of the year.
    pub const fn yy(self) -> u8 {
        (self.year % 100) as u8
    }

    /// Days since 1970-01-01 (negative before), by the civil-from-days
    /// arithmetic of the proleptic Gregorian calendar.
    pub const fn days_since_unix_epoch(self) -> i64 {
        let y = self.year as i64 - if self.month <= 2 { 1 } else { 0 };
        let era = y.div_euclid(400);
        let yoe = y - era * 400;
        let m = self.month as i64;
        let mp = if m > 2 { m - 3 } else { m + 9 };
        let doy = (153 * mp + 2) / 5 + self.day as i64 - 1;
        let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
        era * 146_097 + doe - 719_468
    }

    /// The date `days` after 1970-01-01 (the inverse of
    /// [`Date::days_since_unix_epoch`]), or `None` outside years 0-65535.
    pub const fn from_days_since_unix_epoch(days: i64) -> Option<Date> {
        let z = days + 719_468;
        let era = z.div_euclid(146_097);
        let doe = z - era * 146_097;
        let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
        let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
        let mp = (5 * doy + 2) / 153;
        let day = doy - (153 * mp + 2) / 5 + 1;
        let month = if mp < 10 { mp + 3 } else { mp - 9 };
        let year = yoe + era * 400 + if month <= 2 { 1 } else { 0 };
        if year < 0 || year > u16::MAX as i64 {
            return None;
        }
        Date::new(year as u16, month as u8, day as u8)
    }

    /// Nanoseconds since the Unix epoch of `time` on this date, or `None`
    /// before 1970 (the receiver's [`Nanos`] is unsigned).
    pub fn unix_ns(self, time: TimeOfDay) -> Option<Nanos> {
        let days = u64::try_from(self.days_since_unix_epoch()).ok()?;
        days.checked_mul(DAY_NS)?.checked_add(time.ns()).map(Nanos)
    }
}

const fn is_leap(year: u16) -> bool {
    (year.is_multiple_of(4) && !year.is_multiple_of(100)) || year.is_multiple_of(400)
}

const fn days_in_month(year: u16, month: u8) -> u8 {
    match month {
        1 | 3 | 5 | 7 | 8 | 10 | 12 => 31,
        4 | 6 | 9 | 11 => 30,
        2 if is_leap(year) => 29,
        2 => 28,
        _ => 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn days_since_the_epoch_and_back_give_the_same_date() {
        for days in (-700_000..800_000)
            .step_by(997)
            .chain([0, 59, 60, 365, 10_957, 20_454])
        {
            let d = Date::from_days_since_unix_epoch(days).unwrap();
            assert_eq!(d.days_since_unix_epoch(), days, "{d:?}");
        }
        assert_eq!(
            Date::from_days_since_unix_epoch(
                Date::new(2024, 2, 29).unwrap().days_since_unix_epoch() + 1
            ),
            Date::new(2024, 3, 1)
        );
        assert_eq!(Date::from_days_since_unix_epoch(-719_529), None);
    }

    #[test]
    fn parse_error_names_the_field_and_the_reason() {
        assert_eq!(
            ParseError::at(Reject::BadField, 3).to_string(),
            "field 3: bad_field"
        );
        assert_eq!(
            ParseError::frame(Reject::Checksum).to_string(),
            "frame: checksum"
        );
    }

    #[test]
    fn reject_codes_and_names_are_stable() {
        for (i, r) in Reject::ALL.iter().enumerate() {
            assert_eq!(*r as usize, i);
            assert_eq!(Reject::from_name(r.name()), Some(*r));
        }
        assert!(Reject::try_from(Reject::ALL.len() as u8).is_err());
    }

    #[test]
    fn counters_count_by_reason() {
        let mut c = Counters::default();
        c.record(&Ok::<(), ParseError>(()));
        c.record(&Err::<(), _>(ParseError::at(Reject::Checksum, 0)));
        c.record(&Err::<(), _>(ParseError::at(Reject::Checksum, 2)));
        c.record(&Err::<(), _>(ParseError::frame(Reject::Length)));
        assert_eq!(c.accepted, 1);
        assert_eq!(c.rejected(Reject::Checksum), 2);
        assert_eq!(c.rejected(Reject::Length), 1);
        assert_eq!(c.rejected(Reject::Format), 0);
        assert_eq!(c.total_rejected(), 3);
    }

    #[test]
    fn dates_are_validated_with_leap_years() {
        assert!(Date::new(2024, 2, 29).is_some());
        assert!(Date::new(2023, 2, 29).is_none());
        assert!(Date::new(2000, 2, 29).is_some());
        assert!(Date::new(1900, 2, 29).is_none());
        assert!(Date::new(2023, 4, 31).is_none());
        assert!(Date::new(2023, 13, 1).is_none());
        assert!(Date::new(2023, 0, 1).is_none());
        assert!(Date::new(2023, 1, 0).is_none());
        assert_eq!(Date::from_yy(94, 3, 23), Date::new(1994, 3, 23));
        assert_eq!(Date::from_yy(24, 3, 23), Date::new(2024, 3, 23));
    }

    #[test]
    fn unix_days_match_known_dates() {
        let d = |y, m, dd| Date::new(y, m, dd).unwrap().days_since_unix_epoch();
        assert_eq!(d(1970, 1, 1), 0);
        assert_eq!(d(2000, 3, 1), 11_017);
        assert_eq!(d(2024, 2, 29), 19_782);
        assert_eq!(d(1969, 12, 31), -1);
        assert_eq!(
            Date::new(1970, 1, 2)
                .unwrap()
                .unix_ns(TimeOfDay::from_hms_ns(0, 0, 1, 0).unwrap()),
            Some(Nanos(DAY_NS + Nanos::PER_SECOND))
        );
    }

    #[test]
    fn time_of_day_round_trips_and_refuses_out_of_range() {
        let t = TimeOfDay::from_hms_ns(23, 59, 59, 999_999_999).unwrap();
        assert_eq!(t.ns(), DAY_NS - 1);
        assert_eq!(t.hms_ns(), (23, 59, 59, 999_999_999));
        assert!(TimeOfDay::from_hms_ns(24, 0, 0, 0).is_none());
        assert!(TimeOfDay::from_hms_ns(0, 60, 0, 0).is_none());
        assert!(TimeOfDay::from_hms_ns(0, 0, 60, 0).is_none());
        assert!(TimeOfDay::from_ns(DAY_NS).is_none());
    }
}
