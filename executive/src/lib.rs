//! `cpt-executive`: the CPT planner as a pure library ([`planner`]); the
//! executive and watchdog daemons that wrap it come with the HIL stack.

pub mod daemon;
pub mod missionlog;
pub mod planner;
pub mod scripted;
pub mod watchdog;
pub mod watchdog_daemon;

pub use planner::{Behavior, Event, Fault, Observation, Output, Planner, SwitchReason, V2};
