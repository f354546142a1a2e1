//! `cpt-protocol`: the types every cpt process agrees on.
//!
//! * [`time`]: the one monotonic nanosecond time type carried in messages.
//! * [`geo`]: the local tangent-plane frame (x east, y north) and its
//!   conversion to and from geodetic coordinates, including the paper's
//!   degrees-and-decimal-minutes form (`32N58.859 118W32.247`).
//! * [`angle`]: compass/mathematical angle conversions used at the edges.
//! * [`config`]: the mission file schema, strict parsing and validation.
//! * [`sample`]: the fixed-rate `SensorSample` and the raw readings.
//! * [`wire`]: every message, service name and QoS of the process stack.
//!
//! * [`ipc`] and [`daemon`]: the iceoryx2 plumbing and the runtime shared by
//!   the daemons (domain, typed ports, clock, cyclic loop, signals, RT).
//!
//! The pure parts (config, geo, time, sample, wire) do no I/O except
//! [`config::MissionConfig::load`], which reads the one file it is given.

pub mod angle;
pub mod command;
pub mod config;
pub mod daemon;
pub mod geo;
pub mod ipc;
pub mod loopstats;
pub mod sample;
pub mod time;
pub mod wire;

pub use command::Command;
pub use config::{ConfigError, MissionConfig, Violation};
pub use time::Nanos;
