//! A scripted world for exercising the planner without the simulator: a
//! synthetic plume (a meandering corridor of detections downflow of a known
//! source, with seeded dropouts and optional gaps) and a kinematic vehicle
//! (turn-rate-limited heading, drift with the current). Used by the
//! planner's scenario tests and by `cpt demo`. Deterministic for a seed; it
//! is not a plume model (that is `cpt-simulator`'s job).

use crate::{Behavior, Event, Observation, Output, Planner, V2};
use cpt_protocol::angle::{diff_deg, unit_of_compass_deg, wrap_deg_360};
use cpt_protocol::{Command, MissionConfig, Nanos};

/// Concentration reported inside the corridor (above any sane threshold).
pub const CORRIDOR_CONCENTRATION: f64 = 10.0;

/// The corridor plume: detections where, in the flow frame of the source,
/// the along-flow distance lies in `[onset_m, length_m]` and the cross-flow
/// offset is within half the width of the meandering centreline.
#[derive(Clone, Debug)]
pub struct CorridorPlume {
    pub source: V2,
    /// Unit vector downflow.
    pub down: V2,
    /// Detections start this far downflow of the source (a bottom source
    /// reaches the vehicle's altitude only some way downflow).
    pub onset_m: f64,
    pub length_m: f64,
    pub half_width_m: f64,
    /// Half-width growth per metre downflow.
    pub spread_per_m: f64,
    pub meander_amplitude_m: f64,
    pub meander_wavelength_m: f64,
    /// Probability that a reading inside the corridor is below threshold.
    pub dropout: f64,
    /// Along-flow intervals `[from, to]` without any detection.
    pub gaps: [(f64, f64); 2],
    rng: u64,
}

impl CorridorPlume {
    pub fn new(source: V2, flow_toward_deg: f64, seed: u64) -> Self {
        let (e, n) = unit_of_compass_deg(flow_toward_deg);
        CorridorPlume {
            source,
            down: V2::new(e, n),
            onset_m: 5.0,
            length_m: 200.0,
            half_width_m: 4.0,
            spread_per_m: 0.05,
            meander_amplitude_m: 5.0,
            meander_wavelength_m: 80.0,
            dropout: 0.3,
            gaps: [(f64::NAN, f64::NAN); 2],
            rng: seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1,
        }
    }

    /// The corridor's upflow end: the most upflow point a detector can hit.
    pub fn upflow_end(&self) -> V2 {
        self.source + self.down * self.onset_m
    }

    fn uniform(&mut self) -> f64 {
        // xorshift64*: tiny, deterministic, good enough for dropouts.
        self.rng ^= self.rng >> 12;
        self.rng ^= self.rng << 25;
        self.rng ^= self.rng >> 27;
        (self.rng.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }

    pub fn inside(&self, p: V2) -> bool {
        let cross_axis = V2::new(-self.down.y, self.down.x);
        let d = p - self.source;
        let (a, c) = (d.dot(&self.down), d.dot(&cross_axis));
        if a < self.onset_m || a > self.length_m {
            return false;
        }
        if self.gaps.iter().any(|&(g0, g1)| a >= g0 && a <= g1) {
            return false;
        }
        let centre = self.meander_amplitude_m
            * (std::f64::consts::TAU * a / self.meander_wavelength_m).sin()
            * (a / self.length_m).min(1.0);
        (c - centre).abs() <= self.half_width_m + self.spread_per_m * a
    }

    /// Reading at `p`: the corridor concentration or 0, with dropouts.
    pub fn concentration(&mut self, p: V2) -> f64 {
        let u = self.uniform();
        if self.inside(p) && u >= self.dropout {
            CORRIDOR_CONCENTRATION
        } else {
            0.0
        }
    }
}

/// Kinematic vehicle: heading slews toward the command at the turn-rate
/// limit, speed follows the command at once, ground velocity = water
/// velocity + current.
#[derive(Clone, Copy, Debug)]
pub struct KinematicVehicle {
    pub p: V2,
    pub heading_deg: f64,
    pub speed_mps: f64,
    pub max_turn_rate_dps: f64,
    pub current_mps: V2,
}

impl KinematicVehicle {
    pub fn step(&mut self, cmd: &Command, dt_s: f64) {
        let max = self.max_turn_rate_dps * dt_s;
        let turn = diff_deg(cmd.heading_deg, self.heading_deg).clamp(-max, max);
        self.heading_deg = wrap_deg_360(self.heading_deg + turn);
        self.speed_mps = cmd.speed_mps;
        let (e, n) = unit_of_compass_deg(self.heading_deg);
        self.p += (V2::new(e, n) * self.speed_mps + self.current_mps) * dt_s;
    }
}

/// A scripted mission: planner + corridor plume + kinematic vehicle.
pub struct ScriptedMission {
    pub planner: Planner,
    pub plume: Option<CorridorPlume>,
    /// Further corridors in the same water (several sources): their
    /// concentrations add to `plume`'s; the flow stays `plume`'s.
    pub more_plumes: Vec<CorridorPlume>,
    pub vehicle: KinematicVehicle,
    pub dt: Nanos,
    pub t: Nanos,
}

/// One tick of a scripted mission, as recorded.
#[derive(Clone, Copy, Debug)]
pub struct TraceTick {
    pub t: Nanos,
    pub p: V2,
    pub output: Output,
}

impl ScriptedMission {
    /// The vehicle starts at the mission's home, heading north, at rest.
    pub fn new(cfg: &MissionConfig, plume: Option<CorridorPlume>, current_mps: V2) -> Self {
        let planner = Planner::new(cfg).expect("scripted missions take a valid config");
        ScriptedMission {
            planner,
            plume,
            more_plumes: Vec::new(),
            vehicle: KinematicVehicle {
                p: V2::new(cfg.home.x_m, cfg.home.y_m),
                heading_deg: 0.0,
                speed_mps: 0.0,
                max_turn_rate_dps: cfg.vehicle.max_turn_rate_dps,
                current_mps,
            },
            dt: Nanos::from_secs_f64(1.0 / cfg.rates.sample_hz),
            t: Nanos::ZERO,
        }
    }

    /// What the vehicle's instruments would report now (perfect sensors;
    /// the current sensor reports the current).
    pub fn observe(&mut self) -> Observation {
        let p = self.vehicle.p;
        let c = self.plume.as_mut().map_or(0.0, |pl| pl.concentration(p))
            + self
                .more_plumes
                .iter_mut()
                .map(|pl| pl.concentration(p))
                .sum::<f64>();
        Observation {
            t: self.t,
            position_m: Some(p),
            heading_deg: Some(self.vehicle.heading_deg),
            flow_mps: Some(self.current_mps()),
            concentration: Some(c),
            altitude_m: None,
        }
    }

    fn current_mps(&self) -> V2 {
        // The corridor's flow direction when there is a plume, else the
        // vehicle's current; a still sea still has a measurable drift.
        match &self.plume {
            Some(pl) if self.vehicle.current_mps.norm() == 0.0 => pl.down * 0.05,
            _ => self.vehicle.current_mps,
        }
    }

    /// Advance one tick with a given observation (tests corrupt it).
    pub fn step_with(&mut self, obs: &Observation) -> TraceTick {
        let p = self.vehicle.p;
        let output = self.planner.step(obs);
        self.vehicle.step(&output.command, self.dt.as_secs_f64());
        let tick = TraceTick {
            t: self.t,
            p,
            output,
        };
        self.t = self.t.saturating_add(self.dt);
        tick
    }

    pub fn step(&mut self) -> TraceTick {
        let obs = self.observe();
        self.step_with(&obs)
    }

    /// Run until a terminal behavior or `limit`, calling `f` on every tick.
    pub fn run(&mut self, limit: Nanos, mut f: impl FnMut(&TraceTick)) -> Behavior {
        while self.t < limit {
            let tick = self.step();
            f(&tick);
            if tick.output.behavior.is_terminal() {
                break;
            }
        }
        self.planner.behavior()
    }
}

/// Counts of what a mission did, from its events.
#[derive(Clone, Debug, Default)]
pub struct EventTally {
    pub detections: usize,
    pub switches: Vec<(Behavior, Behavior)>,
    pub declaration_points: usize,
    pub declared: Option<V2>,
    pub cloverleaves: usize,
    pub cage_overrides: usize,
}

impl EventTally {
    pub fn add(&mut self, out: &Output) {
        for e in out.events.as_slice() {
            match *e {
                Event::Detection { .. } => self.detections += 1,
                Event::Switched { from, to, .. } => self.switches.push((from, to)),
                Event::DeclarationPoint { .. } => self.declaration_points += 1,
                Event::SourceDeclared { at, .. } => self.declared = Some(at),
                Event::CloverleafDone { .. } => self.cloverleaves += 1,
                Event::CageOverride { .. } => self.cage_overrides += 1,
                _ => {}
            }
        }
    }

    pub fn entered(&self, b: Behavior) -> usize {
        self.switches.iter().filter(|(_, to)| *to == b).count()
    }
}
