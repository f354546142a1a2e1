//! `cpt-simulator`: the pure simulated world for cpt — flow field, filament
//! plume, REMUS-100 kinematics and instruments (after Farrell et al. 2002
//! for the plume and Farrell, Pang, Li, Arrieta, OCEANS 2003 for the
//! vehicle and the water regime).
//!
//! * [`scenario`]: the scenario file layered over the mission file.
//! * [`campaign`]: per-seed geometry drawn from a scenario's ranges.
//! * [`flow`]: grid flow field with coloured-noise meander.
//! * [`plume`]: filament plume, bottom source, bucket-grid concentration.
//! * [`vehicle`]: kinematics with first-order speed/heading and a turn-rate
//!   limit.
//! * [`instruments`]: navigation, heading, fluorometer, current sensor.
//! * [`world`]: everything together, stepped by `Command`s.
//! * [`emulate`]: the vehicle's byte interfaces (the Huxley front seat,
//!   ECO lines, PD0 ensembles), for the byte-level HIL and its lockstep
//!   twin.
//! * [`rng`]: the deterministic random streams.
//! * [`normals`]: batched standard normals (the dispersion kicks).
//! * [`isa`]: the run-time choice of the vector kernels; every variant
//!   gives the same bits.
//!
//! No I/O except [`Scenario::load`]/[`Scenario::load_for`]; no clock reads;
//! no allocation in [`World::step`].

pub mod campaign;
pub mod emulate;
pub mod flow;
pub mod instruments;
pub mod isa;
pub mod normals;
pub mod plume;
pub mod rng;
pub mod scenario;
pub mod vehicle;
pub mod world;

pub use campaign::Geometry;
pub use flow::Velocity;
pub use instruments::{FlowReading, FluorometerReading, HeadingReading, NavFix, Readings};
pub use plume::{Filament, Filaments, PlumeCounts};
pub use scenario::{Scenario, ScenarioError};
pub use vehicle::VehicleTruth;
pub use world::{MeanFlow, SetupError, TrueSource, World};
