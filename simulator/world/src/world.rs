//! The simulated world: flow field, plume, vehicle and instruments stepped
//! together at a fixed physics step.
//!
//! Contract:
//! * [`World::new`] builds everything from `(&MissionConfig, &Scenario,
//!   seed)` (the scenario's campaign ranges drawn for the seed first, see
//!   [`Scenario::for_seed`]), runs the plume spin-up (plume history before mission time 0)
//!   and allocates everything it will ever need; [`World::step`] allocates
//!   nothing and reads no clock.
//! * One step advances the vehicle by [`World::dt`] (0.1 s or less) under
//!   the given command, the flow and plume by their own coarser step when
//!   it falls due, and returns the readings that fell due (stamped with the
//!   world time at the end of the step).
//! * Same mission, scenario, seed and commands → bit-identical evolution.
//!   The flow and plume never read the vehicle, and every part draws from
//!   its own random stream, so different commands leave the plume unchanged.
//! * Every source of the scenario has its own [`Plume`] (own release and
//!   dispersion streams, see [`Plume::of_source`]); all share the one flow
//!   field, and the concentration is the sum over the plumes. The first
//!   plume is the one a single-source world has, bit for bit.
//! * The truth accessors (position, sources, flow, concentration) are for
//!   the evaluator; the planner must only ever see [`Readings`].

use cpt_protocol::angle::unit_of_compass_deg;
use cpt_protocol::config::{MissionConfig, Point, Violation};
use cpt_protocol::{Command, Nanos};

use crate::campaign::Geometry;
use crate::flow::{FlowField, Velocity};
use crate::instruments::{FlowSensor, Fluorometer, HeadingSensor, NavSensor, Readings};
use crate::isa::Isa;
use crate::plume::Plume;
use crate::scenario::{Domain, Scenario};
use crate::vehicle::{Vehicle, VehicleParams, VehicleTruth};

/// Automatic spin-up covers this multiple of the time the mean flow takes
/// from the source to the far edge of the domain.
const SPINUP_MARGIN: f64 = 1.2;

/// Why a world could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    #[error("{} invalid scenario value(s) for this mission:\n{}", .0.len(), cpt_protocol::config::list(.0))]
    Invalid(Vec<Violation>),
}

/// Mean flow at the current time (truth).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeanFlow {
    pub speed_mps: f64,
    /// Compass degrees the water flows toward.
    pub direction_deg: f64,
}

/// One true source (evaluator only).
pub use crate::scenario::TrueSource;

#[derive(Clone, Debug)]
pub struct World {
    flow: FlowField,
    /// One per source, the scenario's own first (never empty).
    plumes: Vec<Plume>,
    vehicle: Vehicle,
    nav: NavSensor,
    heading: HeadingSensor,
    fluorometer: Fluorometer,
    flow_sensor: FlowSensor,
    t: Nanos,
    dt: Nanos,
    env_step: Nanos,
    next_env: Nanos,
    spinup_steps: u64,
    mean_speed_mps: f64,
    geometry: Geometry,
    sources: Vec<TrueSource>,
}

impl World {
    /// Build a world and run its plume spin-up. Errors list every scenario
    /// value that is invalid on its own or for this mission.
    pub fn new(
        mission: &MissionConfig,
        scenario: &Scenario,
        seed: u64,
    ) -> Result<World, SetupError> {
        World::with_kernels(mission, scenario, seed, Isa::detect())
    }

    /// As [`World::new`], with the flow and plume kernels compiled for
    /// `isa` (or the portable ones when the CPU lacks it): the same world,
    /// bit for bit, only faster or slower.
    pub fn with_kernels(
        mission: &MissionConfig,
        scenario: &Scenario,
        seed: u64,
        isa: Isa,
    ) -> Result<World, SetupError> {
        // The geometry of this seed (a copy when the scenario has no
        // campaign ranges).
        let scenario = &scenario.for_seed(seed, &mission.oparea);
        let mut v = scenario.validate();
        if v.is_empty() {
            v.extend(scenario.check_against(mission));
        }
        if !v.is_empty() {
            return Err(SetupError::Invalid(v));
        }
        let r = &mission.rates;
        let max_hz = r
            .nav_hz
            .max(r.heading_hz)
            .max(r.fluorometer_hz)
            .max(r.flow_hz);
        let dt = Nanos::from_secs_f64(scenario.vehicle.step_s.min(1.0 / max_hz)).max(Nanos(1));
        // The environment step is a whole number of vehicle steps.
        let ratio = (scenario.plume.step_s / dt.as_secs_f64()).round().max(1.0) as u64;
        let env_step = Nanos(dt.0 * ratio);
        let env_step_s = env_step.as_secs_f64();

        let spinup_s = scenario
            .plume
            .spinup_s
            .unwrap_or_else(|| auto_spinup_s(mission, scenario));
        let spinup_steps = (spinup_s / env_step_s).ceil() as u64;
        let t_start = -(spinup_steps as f64) * env_step_s;

        let mut flow = FlowField::new(&mission.oparea, &scenario.flow, env_step_s, t_start, seed);
        let mut plumes: Vec<Plume> = (0..scenario.plume.source_count())
            .map(|k| {
                Plume::of_source(
                    &mission.oparea,
                    &scenario.flow,
                    &scenario.plume,
                    k,
                    env_step_s,
                    t_start,
                    seed,
                )
            })
            .collect();
        flow.use_isa(isa);
        for p in &mut plumes {
            p.use_isa(isa);
        }
        for _ in 0..spinup_steps {
            for p in &mut plumes {
                p.step(&flow);
            }
            flow.advance();
        }

        let vs = &scenario.vehicle;
        let params = VehicleParams {
            speed_tau_s: vs.speed_tau_s,
            yaw_tau_s: vs.yaw_tau_s,
            max_turn_rate_dps: vs
                .max_turn_rate_dps
                .unwrap_or(mission.vehicle.max_turn_rate_dps),
            max_speed_mps: mission.vehicle.max_speed_mps,
            altitude_m: vs.altitude_m,
            altitude_tau_s: vs.altitude_tau_s,
            max_vertical_speed_mps: vs.max_vertical_speed_mps,
            altitude_bias: vs.altitude_bias,
        };
        let (sx, sy, sh) = match &scenario.start {
            Some(s) => (s.x_m, s.y_m, s.heading_deg.unwrap_or(0.0)),
            None => (mission.start.x_m, mission.start.y_m, 0.0),
        };
        let ins = &scenario.instruments;
        Ok(World {
            flow,
            plumes,
            vehicle: Vehicle::new(params, sx, sy, sh, dt.as_secs_f64()),
            nav: NavSensor::new(ins.nav, r.nav_hz, seed),
            heading: HeadingSensor::new(ins.heading, r.heading_hz, seed),
            fluorometer: Fluorometer::new(ins.fluorometer, r.fluorometer_hz, seed),
            flow_sensor: FlowSensor::new(ins.flow, r.flow_hz, seed),
            t: Nanos::ZERO,
            dt,
            env_step,
            next_env: env_step,
            spinup_steps,
            mean_speed_mps: scenario.flow.mean_speed_mps,
            geometry: Geometry::of(scenario, mission),
            sources: scenario.plume.sources().collect(),
        })
    }

    /// Advance one physics step under `cmd`; the readings that fell due.
    pub fn step(&mut self, cmd: &Command) -> Readings {
        let (x, y) = self.vehicle.position();
        self.vehicle.step(cmd, self.flow.velocity_at(x, y));
        self.t = self.t.saturating_add(self.dt);
        while self.t >= self.next_env {
            for p in &mut self.plumes {
                p.step(&self.flow);
            }
            self.flow.advance();
            self.next_env = self.next_env.saturating_add(self.env_step);
        }
        self.sample()
    }

    fn sample(&mut self) -> Readings {
        let t = self.t;
        let (x, y) = self.vehicle.position();
        let mut out = Readings::default();
        if self.nav.schedule.due(t) {
            out.nav = Some(self.nav.sample(t, x, y, self.vehicle.altitude_m()));
        }
        if self.heading.schedule.due(t) {
            let h = self.vehicle.truth().heading_deg;
            out.heading = Some(self.heading.sample(t, h));
        }
        if self.fluorometer.schedule.due(t) {
            let c = self.concentration_at(x, y, self.vehicle.altitude_m());
            out.fluorometer = Some(self.fluorometer.sample(t, c));
        }
        if self.flow_sensor.schedule.due(t) {
            let v = self.flow.velocity_at(x, y);
            out.flow = Some(self.flow_sensor.sample(t, v));
        }
        out
    }

    /// World (mission) time; 0 at the start, after the spin-up.
    pub fn time(&self) -> Nanos {
        self.t
    }

    /// Physics step of [`World::step`].
    pub fn dt(&self) -> Nanos {
        self.dt
    }

    /// Flow and plume step.
    pub fn env_step(&self) -> Nanos {
        self.env_step
    }

    /// Plume history simulated before mission time 0.
    pub fn spinup_s(&self) -> f64 {
        self.spinup_steps as f64 * self.env_step.as_secs_f64()
    }

    /// True vehicle state (evaluator only).
    pub fn vehicle(&self) -> VehicleTruth {
        self.vehicle.truth()
    }

    /// The geometry this mission flies: the scenario's, or its campaign's
    /// draw for the seed (evaluator only).
    pub fn geometry(&self) -> Geometry {
        self.geometry
    }

    /// Every true source, the scenario's own first (evaluator only).
    pub fn sources(&self) -> &[TrueSource] {
        &self.sources
    }

    /// The first true source's position (evaluator only).
    pub fn source(&self) -> Point {
        let s = self.plumes[0].source();
        Point {
            x_m: s[0],
            y_m: s[1],
        }
    }

    pub fn source_altitude_m(&self) -> f64 {
        self.plumes[0].source()[2]
    }

    /// True current at `(x, y)` now.
    pub fn true_flow_at(&self, x_m: f64, y_m: f64) -> Velocity {
        self.flow.velocity_at(x_m, y_m)
    }

    /// Mean flow now (with the tide rotation, if any).
    pub fn mean_flow(&self) -> MeanFlow {
        MeanFlow {
            speed_mps: self.mean_speed_mps,
            direction_deg: self.flow.mean_direction_deg_at(self.t.as_secs_f64()),
        }
    }

    /// Unit vector of the mean flow now (east, north).
    pub fn mean_flow_unit(&self) -> (f64, f64) {
        unit_of_compass_deg(self.mean_flow().direction_deg)
    }

    /// True concentration at `(x, y)` and `altitude_m` above the bed:
    /// the sum over every source's plume.
    pub fn concentration_at(&self, x_m: f64, y_m: f64, altitude_m: f64) -> f64 {
        // Built with one plume per source, never none.
        let mut c = self.plumes[0].concentration(x_m, y_m, altitude_m);
        for p in &self.plumes[1..] {
            c += p.concentration(x_m, y_m, altitude_m);
        }
        c
    }

    /// The first source's plume (filament snapshot, counts).
    pub fn plume(&self) -> &Plume {
        &self.plumes[0]
    }

    /// Every source's plume, in the order of [`World::sources`].
    pub fn plumes(&self) -> &[Plume] {
        &self.plumes
    }

    /// Live filaments of every plume together.
    pub fn live_filaments(&self) -> usize {
        self.plumes.iter().map(Plume::live).sum()
    }

    /// Filaments the capacity refused, every plume together.
    pub fn capped_filaments(&self) -> u64 {
        self.plumes.iter().map(|p| p.counts().capped).sum()
    }

    pub fn flow(&self) -> &FlowField {
        &self.flow
    }

    /// Navigation error now (evaluator only: reported minus true, less the
    /// per-fix noise): the LBL bias or the dead-reckoning drift.
    pub fn nav_drift_m(&self) -> [f64; 2] {
        self.nav.drift_m()
    }
}

/// Time for the mean flow to carry a filament from the source farthest
/// from its downflow edge to the far edge of the domain, times
/// `SPINUP_MARGIN`.
pub fn auto_spinup_s(mission: &MissionConfig, scenario: &Scenario) -> f64 {
    let d = Domain::new(&mission.oparea, &scenario.flow);
    let (ue, un) = unit_of_compass_deg(scenario.flow.direction_deg);
    let l = scenario
        .plume
        .sources()
        .map(|s| {
            let l = crate::campaign::distance_to_edge(
                (s.x_m, s.y_m),
                (ue, un),
                [d.x0, d.x1],
                [d.y0, d.y1],
            );
            if l.is_finite() {
                l.max(0.0)
            } else {
                0.0
            }
        })
        .fold(0.0, f64::max);
    (SPINUP_MARGIN * l / scenario.flow.mean_speed_mps).min(crate::scenario::MAX_SPINUP_S)
}
