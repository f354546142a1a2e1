//! `cpt-protocol`: the types every cpt process agrees on.
//!
//! * [`time`]: the one monotonic nanosecond time type carried in messages.
//! * [`geo`]: the local tangent-plane frame (x east, y north) and its
//!   conversion to and from geodetic coordinates, including the paper's
//!   degrees-and-decimal-minutes form (`32N58.859 118W32.247`).
//! * [`angle`]: compass/mathematical angle conversions used at the edges.
//! * [`config`]: the mission file schema, strict parsing and validation.
//! * [`interface`]: the `[interface]` section: instrument ports and
//!   formats, the front seat.
//! * [`sample`]: the fixed-rate `SensorSample` and the raw readings.
//! * [`codes`]: the closed code tables (process, behavior, abort cause,
//!   verdict), `TryFrom<u8>` with an error for an unknown code.
//! * `wire` (feature `wire`): every iceoryx2 message, service name and QoS
//!   of the process stack; `layout` (feature `wire`): each wire type's
//!   byte layout as data, and `python` the Python module generated from it
//!   (`cpt python-types`), for outside tools. The pure crates (planner, monitor, ingestion,
//!   simulator) leave the feature off and build without iceoryx2.
//!
//! Nothing here does I/O except [`config::MissionConfig::load`], which
//! reads the one file it is given. The runtime (iceoryx2 ports, daemons,
//! loop statistics) is the `cpt-runtime` crate.

pub mod angle;
pub mod codes;
pub mod command;
pub mod config;
pub mod geo;
pub mod interface;
#[cfg(feature = "wire")]
pub mod layout;
#[cfg(feature = "wire")]
pub mod python;
pub mod sample;
pub mod time;
#[cfg(feature = "wire")]
pub mod wire;

pub use command::Command;
pub use config::{ConfigError, MissionConfig, Violation};
pub use time::Nanos;

/// Most sources a mission looks for and a scenario holds: the planner's
/// declarations, the status and the truth messages carry up to this many.
pub const MAX_SOURCES: usize = 4;
