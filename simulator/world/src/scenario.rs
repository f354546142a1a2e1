//! The scenario file: the simulated ocean, plume, vehicle and instruments,
//! layered over a mission file.
//!
//! Contract:
//! * Parsing is strict (`deny_unknown_fields`); every quantity carries its
//!   unit in its name; a feature that can be off is an optional section
//!   (absent = off): `[flow.meander]`, `flow.tide_rotation_dph`,
//!   `[vehicle.altitude_bias]`, `[start]`, `plume.max_filaments` (absent =
//!   an automatic cap that is still enforced and reported).
//! * [`Scenario::validate`] reports every violated requirement at once, each
//!   naming field, value and requirement; [`Scenario::check_against`] adds
//!   the checks that need the mission (source inside the simulated domain,
//!   start inside the OpArea, grid not too large).
//! * [`Scenario::load`] and [`Scenario::load_for`] never panic: missing
//!   files, directories, binary garbage, syntax errors and invalid values all
//!   come back as a [`ScenarioError`] naming the file.

use std::path::Path;

use cpt_protocol::config::{
    read_config_text, Checks, ConfigError, FileKind, MissionConfig, Num, Rule, Violation,
    MAX_SPEED_MPS, MAX_TURN_RATE_DPS, MIN_TURN_RATE_DPS,
};
use cpt_protocol::MAX_SOURCES;
use serde::Deserialize;

use crate::campaign::CampaignSpec;

/// Largest flow grid accepted (nodes), so a typo in the spacing cannot ask
/// for gigabytes.
pub const MAX_GRID_NODES: usize = 4_000_000;
/// Largest filament capacity accepted.
pub const MAX_FILAMENTS: u32 = 20_000_000;
/// Largest number of flow substeps per plume step accepted.
pub const MAX_FLOW_SUBSTEPS: usize = 10_000;
/// Longest spin-up accepted, s (about 12 days).
pub const MAX_SPINUP_S: f64 = 1.0e6;
/// Slowest and fastest mean flow, m/s: 0.1 mm/s is still water (an ADCP
/// resolves millimetres a second), and 5 m/s is a tidal race faster than
/// any vehicle cpt flies can hold station in.
pub const MIN_FLOW_SPEED_MPS: f64 = 1e-4;
pub const MAX_FLOW_SPEED_MPS: f64 = 5.0;
/// Slowest climb or dive the vehicle model accepts, m/s: at 1 cm/s a 2 m
/// altitude change takes over three minutes; a vehicle climbs no faster
/// than it moves (`cpt_protocol::config::MAX_SPEED_MPS`).
pub const MIN_VERTICAL_SPEED_MPS: f64 = 0.01;
/// Highest altitude above the bed, m (the vehicle's and a campaign's).
pub const MAX_ALTITUDE_M: f64 = 1000.0;

/// The whole scenario file.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Default world seed when the operator gives none.
    pub seed: Option<u64>,
    /// The flow field: the mean current and its meander.
    pub flow: FlowSpec,
    /// The filament plume: the source and how its dye spreads.
    pub plume: PlumeSpec,
    /// The simulated vehicle's kinematics beyond what the mission file says.
    #[serde(default)]
    pub vehicle: VehicleSpec,
    /// The simulated instruments' errors.
    #[serde(default)]
    pub instruments: Instruments,
    /// Absent = the vehicle starts at the mission's `[start]`, heading north.
    pub start: Option<StartSpec>,
    /// Per-seed ranges (see [`crate::campaign`]). Absent = every mission
    /// of the scenario has the same geometry.
    pub campaign: Option<CampaignSpec>,
}

/// Flow field (Farrell et al. 2002): mean flow plus boundary-driven meander.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct FlowSpec {
    /// Speed of the mean flow.
    pub mean_speed_mps: f64,
    /// Compass degrees the water flows *toward* (at mission time 0).
    pub direction_deg: f64,
    /// Grid node spacing Δ.
    #[serde(default = "defaults::grid_spacing_m")]
    pub grid_spacing_m: f64,
    /// The grid (and the plume domain) extends this far beyond the OpArea.
    #[serde(default = "defaults::grid_margin_m")]
    pub grid_margin_m: f64,
    /// K in the advection–diffusion equations (Kx = Ky = K).
    #[serde(default = "defaults::diffusivity_m2ps")]
    pub diffusivity_m2ps: f64,
    /// Slow rotation of the mean direction (tide), degrees per hour,
    /// positive clockwise. Absent = fixed direction.
    pub tide_rotation_dph: Option<f64>,
    /// Absent = steady, uniform flow.
    pub meander: Option<Meander>,
}

/// Coloured noise on the eight corner channels (second-order filter).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct Meander {
    /// Stationary std of each corner velocity component as a fraction of
    /// `mean_speed_mps`. Give exactly one of this and `corner_std_mps`.
    pub corner_std_fraction: Option<f64>,
    /// Stationary std of each corner velocity component, m/s.
    pub corner_std_mps: Option<f64>,
    /// Natural period 2π/ω of the shaping filter.
    pub period_s: f64,
    /// Damping ratio ζ of the shaping filter.
    pub damping: f64,
}

impl Meander {
    /// Corner std in m/s for a given mean speed.
    pub fn corner_std_for(&self, mean_speed_mps: f64) -> f64 {
        match (self.corner_std_fraction, self.corner_std_mps) {
            (Some(f), _) => f * mean_speed_mps,
            (None, Some(s)) => s,
            (None, None) => 0.0,
        }
    }
}

/// Filament plume.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct PlumeSpec {
    /// The source, east of the origin (inside the simulated domain).
    pub source_x_m: f64,
    /// The source, north of the origin (inside the simulated domain).
    pub source_y_m: f64,
    /// Height of the source above the bed (0 = a bottom source).
    #[serde(default)]
    pub source_altitude_m: f64,
    /// Mean of the Poisson release process.
    pub release_rate_hz: f64,
    /// Q carried by each filament (fluorometer units x m^3).
    pub q_per_filament: f64,
    /// Horizontal centre-relative dispersion: each step adds
    /// σ_v·sqrt(dt)·N(0, I), so the spread grows as σ² = σ_v²·t.
    pub sigma_v_m_per_sqrt_s: f64,
    /// Vertical random walk of the filament centres (reflecting at the bed).
    #[serde(default)]
    pub sigma_z_m_per_sqrt_s: f64,
    /// Filament radius R² = R0² + γ·age.
    #[serde(default = "defaults::r0_sq_m2")]
    pub r0_sq_m2: f64,
    /// γ: how fast a filament's R² grows with its age (see `r0_sq_m2`).
    #[serde(default = "defaults::gamma_m2ps")]
    pub gamma_m2ps: f64,
    /// Plume and flow step.
    #[serde(default = "defaults::plume_step_s")]
    pub step_s: f64,
    /// Filament capacity. Absent = automatic (see [`PlumeSpec::capacity`]);
    /// either way, filaments not released because of the cap are counted.
    pub max_filaments: Option<u32>,
    /// Plume history before mission time 0. Absent = automatic: long enough
    /// for the first filaments of the source farthest upflow to cross the
    /// domain.
    pub spinup_s: Option<f64>,
    /// Further sources in the same water (`[[plume.more_sources]]`, at
    /// most `cpt_protocol::MAX_SOURCES` sources with the one above). Each
    /// releases its own filaments (its own release and dispersion streams,
    /// with the same filament count, capacity and dispersion as the
    /// source above); they share the one flow field, and the fluorometer
    /// reads the sum of every plume's concentration (the dye is a passive
    /// tracer: superposition is exact). Absent = one source.
    #[serde(default)]
    pub more_sources: Vec<SourceSpec>,
}

/// A further source of the plume (see `plume.more_sources`).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct SourceSpec {
    /// East of the origin (inside the simulated domain).
    pub x_m: f64,
    /// North of the origin (inside the simulated domain).
    pub y_m: f64,
    /// Height above the bed. Absent = `plume.source_altitude_m`.
    pub altitude_m: Option<f64>,
    /// Its release relative to the first source's, in
    /// [`MIN_RELEASE_RATIO`, `MAX_RELEASE_RATIO`]: the dye each filament
    /// carries (`plume.q_per_filament`) is scaled by it, the number of
    /// filaments kept (so the plume's intermittency is the first's and its
    /// concentrations are this many times stronger). Absent = 1.
    pub release_ratio: Option<f64>,
}

/// The range of a source's release relative to the first source's.
pub const MIN_RELEASE_RATIO: f64 = 0.01;
pub const MAX_RELEASE_RATIO: f64 = 100.0;

/// One source of a concrete scenario, the scenario's own first.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct TrueSource {
    pub x_m: f64,
    pub y_m: f64,
    /// Height above the bed.
    pub altitude_m: f64,
    /// Its release relative to the scenario's `plume.release_rate_hz`
    /// and `q_per_filament`: 1 for the scenario's own source.
    pub release_ratio: f64,
}

/// Vehicle kinematics beyond what the mission file says.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct VehicleSpec {
    /// Altitude above the bed the vehicle holds (the fluorometer's height)
    /// unless a command asks for another.
    pub altitude_m: f64,
    /// First-order response of the altitude to a new setpoint, and the
    /// fastest the vehicle climbs or dives (a REMUS 100 pitches about 10°
    /// at 1.5 m/s: 0.25 m/s).
    pub altitude_tau_s: f64,
    /// The fastest the vehicle climbs or dives (see `altitude_tau_s`).
    pub max_vertical_speed_mps: f64,
    /// First-order speed response time constant.
    pub speed_tau_s: f64,
    /// First-order heading response time constant.
    pub yaw_tau_s: f64,
    /// Absent = the mission's `vehicle.max_turn_rate_dps`.
    pub max_turn_rate_dps: Option<f64>,
    /// Vehicle integration step (reduced automatically so no instrument
    /// falls due twice in one step).
    pub step_s: f64,
    /// Absent = flat bottom, exact altitude keeping.
    pub altitude_bias: Option<AltitudeBias>,
}

impl Default for VehicleSpec {
    fn default() -> Self {
        VehicleSpec {
            altitude_m: 2.0,
            altitude_tau_s: 4.0,
            max_vertical_speed_mps: 0.25,
            speed_tau_s: 2.0,
            yaw_tau_s: 1.0,
            max_turn_rate_dps: None,
            step_s: 0.1,
            altitude_bias: None,
        }
    }
}

/// Paper section IV: over a sloping bottom the altitude controller lags, so
/// the vehicle flies higher over deepening water and lower over shoaling.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct AltitudeBias {
    /// Compass direction in which the water deepens.
    pub offshore_dir_deg: f64,
    /// Depth increase per metre travelled offshore (dimensionless).
    pub bottom_slope: f64,
    /// Lag of the altitude controller: altitude error approaches
    /// `lag_s · d(depth)/dt`.
    pub lag_s: f64,
}

#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct Instruments {
    /// Navigation fixes.
    pub nav: NavSpec,
    /// The compass.
    pub heading: HeadingSpec,
    /// The fluorometer.
    pub fluorometer: FluorometerSpec,
    /// The current sensor (ADCP).
    pub flow: FlowSensorSpec,
}

/// How the navigation error evolves between fixes.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[cfg_attr(feature = "schema", derive(serde::Serialize, schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum NavModel {
    /// Dead reckoning without fixes: a random-walk drift whose per-axis std
    /// grows as `drift_m_per_sqrt_s · sqrt(t)`, without bound.
    #[default]
    DeadReckoning,
    /// Long-baseline acoustic navigation: a bounded error, fix noise plus
    /// a slowly varying bias from transponder position errors (buoys that
    /// move on their moorings), a first-order Gauss–Markov process per
    /// axis with std `bias_std_m` and time constant `bias_tau_s`.
    Lbl,
}

/// Navigation error: noisy fixes plus a drift (dead reckoning) or a
/// bounded bias (LBL).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct NavSpec {
    /// How the navigation error evolves between fixes.
    pub model: NavModel,
    /// Dead reckoning: per-axis std grows as `drift · sqrt(t)`.
    pub drift_m_per_sqrt_s: f64,
    /// Independent per-axis noise on every fix.
    pub fix_noise_std_m: f64,
    /// LBL: stationary per-axis std of the bias.
    pub bias_std_m: f64,
    /// LBL: correlation time of the bias.
    pub bias_tau_s: f64,
    /// Noise of the altitude above the bed the fix carries (the DVL's
    /// bottom-track range), m.
    pub altitude_noise_std_m: f64,
}

impl Default for NavSpec {
    fn default() -> Self {
        // Dead reckoning at 0.1 m/sqrt(s): about 6 m radial after 1800 s.
        // The LBL figures, used when `model = "lbl"` gives no others: a
        // 3 m per-axis bias (about 7 m radial at 95 %, the paper's "about
        // 10 m at worst") that wanders over 15 minutes.
        NavSpec {
            model: NavModel::DeadReckoning,
            drift_m_per_sqrt_s: 0.1,
            fix_noise_std_m: 1.0,
            bias_std_m: 3.0,
            bias_tau_s: 900.0,
            // A DVL's range to the bed at 2 m: centimetres.
            altitude_noise_std_m: 0.05,
        }
    }
}

#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct HeadingSpec {
    /// Gaussian noise on every heading reading.
    pub noise_std_deg: f64,
}

impl Default for HeadingSpec {
    fn default() -> Self {
        HeadingSpec { noise_std_deg: 1.0 }
    }
}

#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct FluorometerSpec {
    /// First-order lag (0 = none).
    pub lag_tau_s: f64,
    /// Additive Gaussian noise floor, fluorometer units.
    pub noise_std: f64,
}

impl Default for FluorometerSpec {
    fn default() -> Self {
        FluorometerSpec {
            lag_tau_s: 0.5,
            noise_std: 0.02,
        }
    }
}

#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct FlowSensorSpec {
    /// Per-component Gaussian noise on the measured current.
    pub noise_std_mps: f64,
}

impl Default for FlowSensorSpec {
    fn default() -> Self {
        FlowSensorSpec {
            noise_std_mps: 0.005,
        }
    }
}

/// Overrides the mission's start.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct StartSpec {
    /// Start, east of the origin (inside the OpArea).
    pub x_m: f64,
    /// Start, north of the origin (inside the OpArea).
    pub y_m: f64,
    /// Absent = north.
    pub heading_deg: Option<f64>,
}

mod defaults {
    pub fn grid_spacing_m() -> f64 {
        10.0
    }
    pub fn grid_margin_m() -> f64 {
        40.0
    }
    pub fn diffusivity_m2ps() -> f64 {
        2.0
    }
    pub fn r0_sq_m2() -> f64 {
        0.001
    }
    pub fn gamma_m2ps() -> f64 {
        0.001
    }
    pub fn plume_step_s() -> f64 {
        1.0
    }
}

/// Why a scenario file was not accepted.
/// A scenario file refused: the same errors as a mission file's.
pub type ScenarioError = ConfigError;

impl Scenario {
    /// Read, parse and validate a scenario file on its own.
    pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
        let text = read_text(path)?;
        Self::from_toml_str(&text, path)
    }

    /// Read, parse and validate a scenario file, including the checks
    /// against the mission it will run with.
    pub fn load_for(path: &Path, mission: &MissionConfig) -> Result<Scenario, ScenarioError> {
        let text = read_text(path)?;
        Self::from_toml_str_for(&text, path, mission)
    }

    /// Parse and validate scenario text; `path` only labels the errors.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Scenario, ScenarioError> {
        let s = parse(text, path)?;
        finish(s, path, |s| s.validate())
    }

    /// [`Scenario::from_toml_str`] plus [`Scenario::check_against`].
    pub fn from_toml_str_for(
        text: &str,
        path: &Path,
        mission: &MissionConfig,
    ) -> Result<Scenario, ScenarioError> {
        let s = parse(text, path)?;
        finish(s, path, |s| {
            let mut v = s.validate();
            v.extend(s.check_against(mission));
            v
        })
    }

    /// Every violated requirement of the file on its own; empty when valid.
    pub fn validate(&self) -> Vec<Violation> {
        let mut c = Checks::default();
        self.check_alone(&mut c);
        c.out
    }

    /// Every rule the validation checks on this file and against
    /// `mission` ([`Scenario::validate`] and [`Scenario::check_against`]),
    /// met or not, in order (the checks' recording mode): for a file with
    /// every optional section present, the ranges the code enforces.
    pub fn checked_rules(&self, mission: &MissionConfig) -> Vec<Rule> {
        let mut c = Checks::recording();
        self.check_alone(&mut c);
        self.check_against_into(mission, &mut c);
        c.rules.unwrap_or_default()
    }

    fn check_alone(&self, c: &mut Checks) {
        self.check_flow(c);
        self.check_plume(c);
        self.check_vehicle(c);
        self.check_instruments(c);
        if let Some(s) = &self.start {
            c.finite("start.x_m", s.x_m);
            c.finite("start.y_m", s.y_m);
            if let Some(h) = s.heading_deg {
                c.compass_deg("start.heading_deg", h);
            }
        }
        if let Some(k) = &self.campaign {
            k.check(self, c);
        }
    }

    /// Requirements that involve the mission file; empty when consistent.
    /// Assumes both files passed their own validation (values finite).
    pub fn check_against(&self, mission: &MissionConfig) -> Vec<Violation> {
        let mut c = Checks::default();
        self.check_against_into(mission, &mut c);
        c.out
    }

    fn check_against_into(&self, mission: &MissionConfig, c: &mut Checks) {
        let d = Domain::new(&mission.oparea, &self.flow);
        if let Some(k) = &self.campaign {
            let (src, start) = k.extremes(self, mission);
            let all_finite = |b: &crate::campaign::Box2| {
                b.corners()
                    .iter()
                    .all(|(x, y)| x.is_finite() && y.is_finite())
            };
            if all_finite(&src) {
                c.require(
                    src.corners().iter().all(|&(x, y)| d.strictly_inside(x, y)),
                    "campaign.source_x_m, campaign.source_y_m",
                    format!(
                        "x [{}, {}], y [{}, {}]",
                        Num(src.x[0]),
                        Num(src.x[1]),
                        Num(src.y[0]),
                        Num(src.y[1])
                    ),
                    format!(
                        "every drawn source must lie inside the simulated domain x [{}, {}], y [{}, {}] m (the OpArea plus flow.grid_margin_m)",
                        Num(d.x0), Num(d.x1), Num(d.y0), Num(d.y1)
                    ),
                );
            }
            if all_finite(&start) {
                c.require(
                    start
                        .corners()
                        .iter()
                        .all(|&(x, y)| mission.oparea.contains(x, y)),
                    "campaign.start_x_m, campaign.start_y_m",
                    format!(
                        "x [{}, {}], y [{}, {}]",
                        Num(start.x[0]),
                        Num(start.x[1]),
                        Num(start.y[0]),
                        Num(start.y[1])
                    ),
                    "every drawn start must lie inside the OpArea (the search starts there)",
                );
            }
        }
        let p = &self.plume;
        if p.source_x_m.is_finite() && p.source_y_m.is_finite() {
            c.require(
                d.strictly_inside(p.source_x_m, p.source_y_m),
                "plume.source_x_m, plume.source_y_m",
                format!("{}, {}", Num(p.source_x_m), Num(p.source_y_m)),
                format!(
                    "must lie inside the simulated domain x [{}, {}], y [{}, {}] m (the OpArea plus flow.grid_margin_m)",
                    Num(d.x0), Num(d.x1), Num(d.y0), Num(d.y1)
                ),
            );
        }
        for (i, m) in p.more_sources.iter().enumerate() {
            if m.x_m.is_finite() && m.y_m.is_finite() {
                c.require(
                    d.strictly_inside(m.x_m, m.y_m),
                    &format!("plume.more_sources[{i}]"),
                    format!("x_m {}, y_m {}", Num(m.x_m), Num(m.y_m)),
                    format!(
                        "must lie inside the simulated domain x [{}, {}], y [{}, {}] m (the OpArea plus flow.grid_margin_m)",
                        Num(d.x0), Num(d.x1), Num(d.y0), Num(d.y1)
                    ),
                );
            }
        }
        match d.nodes() {
            Some(n) => c.require(
                n <= MAX_GRID_NODES,
                "flow.grid_spacing_m",
                Num(self.flow.grid_spacing_m),
                format!(
                    "gives {n} grid nodes over the OpArea plus margin; at most {MAX_GRID_NODES} are allowed"
                ),
            ),
            None => c.require(
                false,
                "flow.grid_spacing_m",
                Num(self.flow.grid_spacing_m),
                "gives more grid nodes over the OpArea plus margin than can be counted",
            ),
        }
        if let Some(s) = &self.start {
            if s.x_m.is_finite() && s.y_m.is_finite() {
                c.require(
                    mission.oparea.contains(s.x_m, s.y_m),
                    "start",
                    format!("{}, {}", Num(s.x_m), Num(s.y_m)),
                    "must lie inside the OpArea (the search starts there)",
                );
            }
        }
        let turn = self
            .vehicle
            .max_turn_rate_dps
            .unwrap_or(mission.vehicle.max_turn_rate_dps);
        if self.vehicle.max_turn_rate_dps.is_none() {
            c.within(
                "vehicle.max_turn_rate_dps (mission)",
                turn,
                MIN_TURN_RATE_DPS,
                MAX_TURN_RATE_DPS,
            );
        }
    }

    /// Seed to use when the operator gives none.
    pub fn default_seed(&self) -> u64 {
        self.seed.unwrap_or(1)
    }

    fn check_flow(&self, c: &mut Checks) {
        let f = &self.flow;
        c.within(
            "flow.mean_speed_mps",
            f.mean_speed_mps,
            MIN_FLOW_SPEED_MPS,
            MAX_FLOW_SPEED_MPS,
        );
        c.compass_deg("flow.direction_deg", f.direction_deg);
        c.within("flow.grid_spacing_m", f.grid_spacing_m, 0.5, 1000.0);
        c.within("flow.grid_margin_m", f.grid_margin_m, 0.0, 10_000.0);
        c.within("flow.diffusivity_m2ps", f.diffusivity_m2ps, 0.0, 1.0e4);
        if let Some(r) = f.tide_rotation_dph {
            c.within("flow.tide_rotation_dph", r, -360.0, 360.0);
        }
        if let Some(m) = &f.meander {
            match (m.corner_std_fraction, m.corner_std_mps) {
                (Some(x), None) => c.within("flow.meander.corner_std_fraction", x, 0.0, 5.0),
                (None, Some(x)) => c.within("flow.meander.corner_std_mps", x, 0.0, 5.0),
                (a, b) => c.require(
                    false,
                    "flow.meander.corner_std_fraction, flow.meander.corner_std_mps",
                    format!("{}, {}", opt(a), opt(b)),
                    "exactly one of the two must be given",
                ),
            }
            c.within("flow.meander.period_s", m.period_s, 1.0, 1.0e6);
            c.within("flow.meander.damping", m.damping, 0.01, 10.0);
        }
        // Substeps the flow grid needs per plume step (stability).
        if let Some(n) = flow_substeps(f, self.plume.step_s) {
            c.require(
                n <= MAX_FLOW_SUBSTEPS,
                "flow.grid_spacing_m",
                Num(f.grid_spacing_m),
                format!(
                    "needs {n} flow substeps per plume step for stability (at most {MAX_FLOW_SUBSTEPS}): use a coarser grid, a smaller diffusivity or a shorter plume.step_s"
                ),
            );
        }
    }

    fn check_plume(&self, c: &mut Checks) {
        let p = &self.plume;
        c.finite("plume.source_x_m", p.source_x_m);
        c.finite("plume.source_y_m", p.source_y_m);
        c.within("plume.source_altitude_m", p.source_altitude_m, 0.0, 1000.0);
        c.within("plume.release_rate_hz", p.release_rate_hz, 1e-6, 1.0e5);
        c.in_open_closed("plume.q_per_filament", p.q_per_filament, 0.0, 1e15);
        c.within(
            "plume.sigma_v_m_per_sqrt_s",
            p.sigma_v_m_per_sqrt_s,
            0.0,
            100.0,
        );
        c.within(
            "plume.sigma_z_m_per_sqrt_s",
            p.sigma_z_m_per_sqrt_s,
            0.0,
            100.0,
        );
        c.within("plume.r0_sq_m2", p.r0_sq_m2, 1e-12, 1.0e4);
        c.within("plume.gamma_m2ps", p.gamma_m2ps, 0.0, 100.0);
        c.within("plume.step_s", p.step_s, 0.01, 10.0);
        if let Some(n) = p.max_filaments {
            c.require(
                (1..=MAX_FILAMENTS).contains(&n),
                "plume.max_filaments",
                n,
                format!("must be in [1, {MAX_FILAMENTS}]"),
            );
        }
        if let Some(s) = p.spinup_s {
            c.within("plume.spinup_s", s, 0.0, MAX_SPINUP_S);
        }
        c.require(
            p.source_count() <= MAX_SOURCES,
            "plume.more_sources",
            format!("{} further sources", p.more_sources.len()),
            format!(
                "at most {} sources in all (cpt_protocol::MAX_SOURCES), the first included",
                MAX_SOURCES
            ),
        );
        for (i, m) in p.more_sources.iter().enumerate() {
            c.finite(&format!("plume.more_sources[{i}].x_m"), m.x_m);
            c.finite(&format!("plume.more_sources[{i}].y_m"), m.y_m);
            if let Some(a) = m.altitude_m {
                c.within(
                    &format!("plume.more_sources[{i}].altitude_m"),
                    a,
                    0.0,
                    MAX_ALTITUDE_M,
                );
            }
            if let Some(r) = m.release_ratio {
                c.within(
                    &format!("plume.more_sources[{i}].release_ratio"),
                    r,
                    MIN_RELEASE_RATIO,
                    MAX_RELEASE_RATIO,
                );
            }
        }
        if p.release_rate_hz.is_finite() && p.step_s.is_finite() && p.max_filaments.is_none() {
            c.require(
                p.release_rate_hz * p.step_s <= 1.0e5,
                "plume.release_rate_hz",
                Num(p.release_rate_hz),
                "times plume.step_s must be <= 1e5 filaments per step",
            );
        }
    }

    fn check_vehicle(&self, c: &mut Checks) {
        let v = &self.vehicle;
        c.within("vehicle.altitude_m", v.altitude_m, 0.0, MAX_ALTITUDE_M);
        c.within("vehicle.altitude_tau_s", v.altitude_tau_s, 0.0, 600.0);
        c.within(
            "vehicle.max_vertical_speed_mps",
            v.max_vertical_speed_mps,
            MIN_VERTICAL_SPEED_MPS,
            MAX_SPEED_MPS,
        );
        c.within("vehicle.speed_tau_s", v.speed_tau_s, 0.0, 600.0);
        c.within("vehicle.yaw_tau_s", v.yaw_tau_s, 0.0, 600.0);
        c.within("vehicle.step_s", v.step_s, 0.001, 1.0);
        if let Some(r) = v.max_turn_rate_dps {
            c.within(
                "vehicle.max_turn_rate_dps",
                r,
                MIN_TURN_RATE_DPS,
                MAX_TURN_RATE_DPS,
            );
        }
        if let Some(b) = &v.altitude_bias {
            c.compass_deg("vehicle.altitude_bias.offshore_dir_deg", b.offshore_dir_deg);
            c.within(
                "vehicle.altitude_bias.bottom_slope",
                b.bottom_slope,
                0.0,
                1.0,
            );
            c.within("vehicle.altitude_bias.lag_s", b.lag_s, 0.0, 600.0);
        }
        if self.plume.step_s.is_finite() && v.step_s.is_finite() {
            c.require(
                v.step_s <= self.plume.step_s,
                "vehicle.step_s",
                Num(v.step_s),
                format!("must be <= plume.step_s ({})", Num(self.plume.step_s)),
            );
        }
    }

    fn check_instruments(&self, c: &mut Checks) {
        let i = &self.instruments;
        c.within(
            "instruments.nav.drift_m_per_sqrt_s",
            i.nav.drift_m_per_sqrt_s,
            0.0,
            100.0,
        );
        c.within(
            "instruments.nav.fix_noise_std_m",
            i.nav.fix_noise_std_m,
            0.0,
            1000.0,
        );
        c.within("instruments.nav.bias_std_m", i.nav.bias_std_m, 0.0, 1000.0);
        c.within("instruments.nav.bias_tau_s", i.nav.bias_tau_s, 1.0, 1.0e6);
        c.within(
            "instruments.nav.altitude_noise_std_m",
            i.nav.altitude_noise_std_m,
            0.0,
            10.0,
        );
        c.within(
            "instruments.heading.noise_std_deg",
            i.heading.noise_std_deg,
            0.0,
            180.0,
        );
        c.within(
            "instruments.fluorometer.lag_tau_s",
            i.fluorometer.lag_tau_s,
            0.0,
            600.0,
        );
        c.within(
            "instruments.fluorometer.noise_std",
            i.fluorometer.noise_std,
            0.0,
            1e12,
        );
        c.within(
            "instruments.flow.noise_std_mps",
            i.flow.noise_std_mps,
            0.0,
            10.0,
        );
    }
}

impl PlumeSpec {
    /// Every source, the one of `source_x_m`/`source_y_m` first, then
    /// `more_sources` in their order.
    pub fn sources(&self) -> impl Iterator<Item = TrueSource> + '_ {
        let first = TrueSource {
            x_m: self.source_x_m,
            y_m: self.source_y_m,
            altitude_m: self.source_altitude_m,
            release_ratio: 1.0,
        };
        std::iter::once(first).chain(self.more_sources.iter().map(|m| TrueSource {
            x_m: m.x_m,
            y_m: m.y_m,
            altitude_m: m.altitude_m.unwrap_or(self.source_altitude_m),
            release_ratio: m.release_ratio.unwrap_or(1.0),
        }))
    }

    /// The number of sources (at least 1).
    pub fn source_count(&self) -> usize {
        1 + self.more_sources.len()
    }

    /// Filament capacity: `max_filaments`, or automatically three times the
    /// steady population n·L/ū for a path L of the domain diagonal, at least
    /// 1000.
    pub fn capacity(&self, domain_diagonal_m: f64, mean_speed_mps: f64) -> usize {
        if let Some(n) = self.max_filaments {
            return n as usize;
        }
        let life_s = domain_diagonal_m / mean_speed_mps.max(1e-4);
        let est = 3.0 * self.release_rate_hz * life_s;
        (est.clamp(1000.0, MAX_FILAMENTS as f64)) as usize
    }
}

/// The simulated rectangle: the OpArea plus the grid margin.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Domain {
    pub x0: f64,
    pub x1: f64,
    pub y0: f64,
    pub y1: f64,
    pub spacing: f64,
}

impl Domain {
    pub fn new(a: &cpt_protocol::config::OpArea, f: &FlowSpec) -> Domain {
        let m = f.grid_margin_m;
        Domain {
            x0: a.x_min_m - m,
            x1: a.x_max_m + m,
            y0: a.y_min_m - m,
            y1: a.y_max_m + m,
            spacing: f.grid_spacing_m,
        }
    }

    /// Node counts (nx, ny) covering the rectangle, or None when not finite.
    pub fn node_counts(&self) -> Option<(usize, usize)> {
        let nx = ((self.x1 - self.x0) / self.spacing).ceil() + 1.0;
        let ny = ((self.y1 - self.y0) / self.spacing).ceil() + 1.0;
        if nx.is_finite() && ny.is_finite() && nx >= 2.0 && ny >= 2.0 && nx * ny < 1e15 {
            Some((nx as usize, ny as usize))
        } else {
            None
        }
    }

    pub fn nodes(&self) -> Option<usize> {
        self.node_counts().map(|(a, b)| a * b)
    }

    /// Inside the domain as the plume keeps filaments: the upper edges
    /// pulled in by [`Domain::upper_margin`].
    pub fn strictly_inside(&self, x: f64, y: f64) -> bool {
        let m = self.upper_margin();
        x > self.x0 && x < self.x1 - m && y > self.y0 && y < self.y1 - m
    }

    /// A millionth of a flow cell: a point this far inside the upper edges
    /// always indexes a valid flow cell, whatever the rounding.
    pub fn upper_margin(&self) -> f64 {
        1e-6 * self.spacing
    }
}

/// Flow substeps per plume step that keep the explicit upwind/central scheme
/// stable (coefficient sum <= 0.5), with the speed bounded by the mean plus
/// six corner standard deviations per component. None when not computable.
pub(crate) fn flow_substeps(f: &FlowSpec, step_s: f64) -> Option<usize> {
    let sd = f
        .meander
        .as_ref()
        .map(|m| m.corner_std_for(f.mean_speed_mps))
        .unwrap_or(0.0);
    let umax = 2.0 * (f.mean_speed_mps + 6.0 * sd);
    let k = f.diffusivity_m2ps;
    let d = f.grid_spacing_m;
    let rate = umax / d + 2.0 * k / (d * d);
    let n = (step_s * rate / 0.5).ceil().max(1.0);
    if n.is_finite() && n < 1e12 {
        Some(n as usize)
    } else {
        None
    }
}

fn opt(x: Option<f64>) -> String {
    x.map_or("absent".to_string(), |v| Num(v).to_string())
}

fn read_text(path: &Path) -> Result<String, ScenarioError> {
    read_config_text(path, FileKind::Scenario)
}

fn parse(text: &str, path: &Path) -> Result<Scenario, ScenarioError> {
    toml::from_str(text).map_err(|e| ScenarioError::Syntax {
        path: path.to_path_buf(),
        message: e.to_string().trim_end().to_string(),
    })
}

fn finish(
    s: Scenario,
    path: &Path,
    check: impl Fn(&Scenario) -> Vec<Violation>,
) -> Result<Scenario, ScenarioError> {
    let violations = check(&s);
    if violations.is_empty() {
        Ok(s)
    } else {
        Err(ScenarioError::Invalid {
            path: path.to_path_buf(),
            violations,
        })
    }
}
