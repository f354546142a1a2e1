//! The mission file: one TOML document every cpt process reads.
//!
//! Contract:
//! * Parsing is strict: unknown keys are rejected, every quantity carries its
//!   unit in its name (`speed_mps`, `d_leaf_m`, `lambda_s`), and a feature
//!   that can be switched off is an optional section (absent = disabled),
//!   never a magic value.
//! * [`MissionConfig::validate`] runs after parsing and reports *every*
//!   violated requirement at once, each naming the field, its value and the
//!   requirement, e.g. `oparea.x_min_m (120) must be < oparea.x_max_m (100)`.
//! * [`MissionConfig::load`] never panics, whatever the file holds: a missing
//!   file, a directory, binary garbage and TOML syntax errors (with line and
//!   column) all come back as a [`ConfigError`].
//!
//! Defaults are the values of Farrell et al. (OCEANS 2003) where the paper
//! gives one (Find-Plume offsets 125/60 deg, declaration spread 4 m over 3
//! points, cage abort 30 m outside the OpArea).

use std::fmt;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::geo::{LatLon, LocalFrame};

/// Capacity of the declaration list (points kept, sorted along the flow).
/// Fixed so the planner never allocates after construction.
pub const DECLARATION_LIST_CAPACITY: usize = 64;

/// Largest rate any loop may be configured to, Hz.
pub const MAX_RATE_HZ: f64 = 1000.0;
/// Slowest instrument or sample rate accepted, Hz (one per 100 s).
pub const MIN_RATE_HZ: f64 = 0.01;
/// Largest coordinate of the local frame, m: 100 km from the origin (the
/// flat-earth frame is not meant for more, and the simulator sizes its
/// flow grid from the OpArea).
pub const MAX_FRAME_M: f64 = 100_000.0;
/// Narrowest side of the OpArea, m: no search pattern (a zigzag, a
/// cloverleaf, a turn) fits in less, and a sliver of 1e-300 m would still
/// hold the start.
pub const MIN_OPAREA_SIDE_M: f64 = 10.0;
/// Highest |latitude| of the origin, deg: the local east-north plane is
/// anchored on the meridian through the origin, and toward a pole the
/// meridians converge (at 90 every longitude is the one point, and a
/// declaration at the pole reads back as "89N59.949 133E01.643").
pub const MAX_ABS_LAT_DEG: f64 = 85.0;
/// Shortest mission, s: a minute. Less is over before the transit to the
/// search start has begun (1e-300 is a timeout at the first sample).
pub const MIN_MISSION_S: f64 = 60.0;
/// Longest mission, s (ten days).
pub const MAX_MISSION_S: f64 = 864_000.0;
/// Longest time constant, timeout or duration a setting may give, s.
pub const MAX_DURATION_S: f64 = 3600.0;
/// Shortest distance setting (leaves, capture radius, passes, spreads, the
/// cage), m: a tenth of a metre, the map's finest cell. The navigation
/// places the vehicle to metres, so a shorter distance is no setting.
pub const MIN_DISTANCE_M: f64 = 0.1;
/// Largest distance setting (leaves, passes, spreads, margins), m.
pub const MAX_DISTANCE_M: f64 = 10_000.0;
/// Slowest speed setting of a moving vehicle, m/s (`vehicle.speed_mps`,
/// `max_speed_mps`): below about 0.1 m/s a REMUS-class AUV has no
/// steerage way (its fins no longer turn it), and 1e-300 m/s is a vehicle
/// that never arrives. `min_speed_mps` may be 0: no lower bound.
pub const MIN_SPEED_MPS: f64 = 0.1;
/// Fastest vehicle speed setting, m/s: about 10 kn, beyond the top speed
/// of a REMUS-class survey AUV (2.5 m/s for a REMUS 100).
pub const MAX_SPEED_MPS: f64 = 5.0;
/// Slowest and fastest autopilot turn rate, deg/s: at 0.5 deg/s the turn
/// radius at 1.5 m/s is 170 m, wider than the OpAreas cpt flies; a
/// torpedo-shaped AUV turns at most a few tens of degrees a second (a
/// REMUS 100 about 10-15).
pub const MIN_TURN_RATE_DPS: f64 = 0.5;
pub const MAX_TURN_RATE_DPS: f64 = 45.0;
/// Lowest and highest detection threshold, fluorometer units: 1e-6 is far
/// below one count of any fluorometer (an ECO's is about 0.01 ug/l), so a
/// lower threshold is any reading above zero.
pub const MIN_THRESHOLD: f64 = 1e-6;
pub const MAX_THRESHOLD: f64 = 1e12;
/// Narrowest heading tolerance, deg: the compass alone is a degree off.
pub const MIN_HEADING_TOLERANCE_DEG: f64 = 1.0;
/// A full turn, deg: compass directions are in `[0, FULL_TURN_DEG)`.
pub const FULL_TURN_DEG: f64 = 360.0;
/// Smallest region the verification may wait for, m^2: the navigation's
/// metres of error keep any 95 % region larger.
pub const MIN_VERIFY_REGION_M2: f64 = 1.0;
/// Smallest `map.region_tempering`: posterior^0.1 is already all but
/// flat (its 95 % region the whole grid); 1e-300 is that exactly.
pub const MIN_REGION_TEMPERING: f64 = 0.1;
/// Largest watchdog or staleness budget, in stream periods.
pub const MAX_PERIODS: f64 = 1000.0;
/// Largest deadline-miss budget per statistics window (about a second):
/// no loop runs faster than `MAX_RATE_HZ`, so a handful of daemons cannot
/// miss more; a larger budget is no budget.
pub const MAX_MISSES_PER_WINDOW: u64 = 10_000;

/// The whole mission file.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct MissionConfig {
    /// The mission's label and time limit.
    #[serde(default)]
    pub mission: MissionSection,
    /// Geodetic origin of the local frame (x east, y north, metres).
    pub origin: Origin,
    /// The operating area (OpArea), a rectangle in the local frame.
    pub oparea: OpArea,
    /// Where the vehicle returns after the declaration (and the Fly-By).
    pub home: Point,
    /// Where the search (Find-Plume) starts.
    pub start: Point,
    /// The vehicle's speed command, envelope and turn rate.
    #[serde(default)]
    pub vehicle: Vehicle,
    /// When a fluorometer reading counts as a detection.
    pub detection: Detection,
    /// How the planner estimates the flow from the measured current.
    #[serde(default)]
    pub flow: FlowEstimate,
    /// Find-Plume (paper Table 1): the zigzag search across the flow.
    #[serde(default)]
    pub find: Find,
    /// Track-In / Track-Out (paper Table 3).
    #[serde(default)]
    pub track: Track,
    /// Reacquire (paper Table 2, Figure 3): the cloverleaf.
    #[serde(default)]
    pub reacquire: Reacquire,
    /// Source declaration (paper III.H).
    #[serde(default)]
    pub declaration: Declaration,
    /// Absent = no Fly-By: after declaration the vehicle goes straight home.
    pub flyby: Option<FlyBy>,
    /// Absent = no source-likelihood map (the paper's planner).
    pub map: Option<SourceMap>,
    /// Absent = the vehicle keeps its own altitude throughout.
    pub verify: Option<Verify>,
    /// The Cage (paper III.F): the OpArea's fence and its abort.
    #[serde(default)]
    pub cage: Cage,
    /// Rates of the fixed-rate streams, Hz.
    #[serde(default)]
    pub rates: Rates,
    /// The safe command (invalid input, abort, mission complete).
    #[serde(default)]
    pub safety: Safety,
    /// Ingestion (cpt-sensors): when a reading is too old to use.
    #[serde(default)]
    pub sensors: Sensors,
    /// The watchdog's stream budgets and reactions.
    #[serde(default)]
    pub watchdog: WatchdogConfig,
    /// How the mission log is split into files.
    #[serde(default)]
    pub log: LogConfig,
    /// The vehicle's byte interfaces (instrument ports, front seat).
    /// Absent = cpt-sim's iceoryx2 raw streams.
    pub interface: Option<crate::interface::Interface>,
}

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct MissionSection {
    /// A label for the mission (in `cpt check`, the logs and summaries); not empty.
    pub name: String,
    /// The mission ends (outcome "timeout") at this sample time.
    pub time_limit_s: f64,
}

impl Default for MissionSection {
    fn default() -> Self {
        MissionSection {
            name: "cpt".to_string(),
            time_limit_s: 1800.0,
        }
    }
}

/// Geodetic origin of the local frame (x east, y north).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct Origin {
    /// Latitude of the origin, WGS-84.
    pub lat_deg: f64,
    /// Longitude of the origin, WGS-84.
    pub lon_deg: f64,
}

/// The operating area, a rectangle in the local frame.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct OpArea {
    /// West edge.
    pub x_min_m: f64,
    /// East edge.
    pub x_max_m: f64,
    /// South edge.
    pub y_min_m: f64,
    /// North edge.
    pub y_max_m: f64,
}

impl OpArea {
    pub fn contains(&self, x: f64, y: f64) -> bool {
        (self.x_min_m..=self.x_max_m).contains(&x) && (self.y_min_m..=self.y_max_m).contains(&y)
    }

    /// Distance from the rectangle (0 inside or on the edge): the one
    /// definition that the planner's Cage and the watchdog both use, so
    /// that they agree to the bit on where the vehicle is.
    pub fn distance_outside_m(&self, x: f64, y: f64) -> f64 {
        let dx = x.clamp(self.x_min_m, self.x_max_m) - x;
        let dy = y.clamp(self.y_min_m, self.y_max_m) - y;
        (dx * dx + dy * dy).sqrt()
    }

    pub fn center(&self) -> (f64, f64) {
        (
            0.5 * (self.x_min_m + self.x_max_m),
            0.5 * (self.y_min_m + self.y_max_m),
        )
    }
}

/// A point in the local frame, metres.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct Point {
    /// East of the origin.
    pub x_m: f64,
    /// North of the origin.
    pub y_m: f64,
}

#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct Vehicle {
    /// The constant speed command v_c of every behavior.
    pub speed_mps: f64,
    /// Envelope every emitted command is checked against.
    pub min_speed_mps: f64,
    /// Upper end of the command envelope (`min_speed_mps` is the lower; 0 = no lower bound).
    pub max_speed_mps: f64,
    /// Autopilot turn-rate limit; sets the turn radius U / r_max that the
    /// Reacquire and Fly-By geometry must respect.
    pub max_turn_rate_dps: f64,
}

impl Default for Vehicle {
    fn default() -> Self {
        Vehicle {
            speed_mps: 1.5,
            min_speed_mps: 0.0,
            max_speed_mps: 2.5,
            max_turn_rate_dps: 5.0,
        }
    }
}

impl Vehicle {
    /// Turn radius at the cruise speed, metres.
    pub fn turn_radius_m(&self) -> f64 {
        self.speed_mps / self.max_turn_rate_dps.to_radians()
    }
}

#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct Detection {
    /// Concentration at or above which the chemical counts as detected
    /// (the fluorometer's units).
    pub threshold: f64,
    /// The fluorometer's response time (its first-order time constant,
    /// from its data sheet): a reading describes the water the vehicle
    /// was in this long ago, and the map places it there (back along the
    /// vehicle's velocity over ground: heading and speed through the water
    /// plus the measured flow). 0 = where the sample says.
    #[serde(default)]
    pub response_time_s: f64,
}

/// How the planner estimates the flow direction from the measured flow.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct FlowEstimate {
    /// Time constant of the first-order filter on the measured flow vector
    /// (0 = use each measurement as it comes).
    pub filter_tau_s: f64,
    /// A flow estimate older than this is no longer trusted (fault).
    pub max_age_s: f64,
    /// Below this speed a measurement says nothing about the direction and
    /// is not fed to the filter.
    pub min_speed_mps: f64,
}

impl Default for FlowEstimate {
    fn default() -> Self {
        FlowEstimate {
            filter_tau_s: 10.0,
            max_age_s: 30.0,
            min_speed_mps: 0.005,
        }
    }
}

/// Find-Plume (paper Table 1).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct Find {
    /// dθ_upflow: heading offset from downflow on upflow legs.
    pub upflow_offset_deg: f64,
    /// dθ_downflow: heading offset from downflow on downflow legs.
    pub downflow_offset_deg: f64,
    /// The zigzag reverses this far inside the OpArea edges, so that the
    /// turn (radius U / r_max, 17 m for a REMUS at 1.5 m/s and 5 deg/s)
    /// stays inside the area instead of being flown under the Cage.
    /// 0 = the paper: reverse at the edge.
    pub boundary_margin_m: f64,
    /// Which bound reverses which sense of the zigzag.
    pub bounds: FindBounds,
    /// The transit to the search start listens: a detection on the way
    /// starts Track-In there (and the map takes the transit's readings).
    /// false = the paper: Go-To ignores the fluorometer.
    pub listen_in_transit: bool,
}

impl Default for Find {
    fn default() -> Self {
        Find {
            upflow_offset_deg: 125.0,
            downflow_offset_deg: 60.0,
            boundary_margin_m: 20.0,
            bounds: FindBounds::Area,
            listen_in_transit: false,
        }
    }
}

/// How Find-Plume's bounds reverse the zigzag (the paper's `X_min..X_max`,
/// `Y_min..Y_max` of Table 1).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[cfg_attr(feature = "schema", derive(serde::Serialize, schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum FindBounds {
    /// The paper as written: the march along the flow reverses beyond the
    /// area's edge on the along-flow line through the vehicle, the sweep
    /// across it beyond the edge on the cross-flow line. For an OpArea
    /// oblique to the flow (the along-shore flows of the paper's water
    /// cross the OpArea at 40-70 deg) both lines end at a long edge, both
    /// senses reverse there, and the zigzag bounces between the long
    /// edges without ever reaching the ends of the area.
    Chord,
    /// The march along the flow reverses as the paper's; the sweep across
    /// the flow only where the whole area ends across the flow (its last
    /// corner, less one turn radius). The paper's rule for an area aligned
    /// with the flow but for that slack; the whole area for an oblique one.
    Area,
}

/// Track-In / Track-Out (paper Table 3).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct Track {
    /// λ: how long Track-Out lasts after the last detection.
    pub lambda_s: f64,
    /// β(t) schedule: the Track-Out offset from upflow ramps linearly from
    /// `beta_start_deg` at the loss of contact to `beta_end_deg` at λ.
    pub beta_start_deg: f64,
    /// The Track-Out offset from upflow at λ (see `beta_start_deg`).
    pub beta_end_deg: f64,
}

impl Default for Track {
    fn default() -> Self {
        Track {
            lambda_s: 10.0,
            beta_start_deg: 30.0,
            beta_end_deg: 75.0,
        }
    }
}

/// Reacquire (paper Table 2, Figure 3).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct Reacquire {
    /// Leaf size: distance from the centre to the far end of each leaf.
    pub d_leaf_m: f64,
    /// Cloverleaves flown without contact before reverting to Find-Plume.
    pub n_re: u32,
    /// A waypoint counts as reached within this distance (or once passed).
    pub capture_radius_m: f64,
    /// What Reacquire flies once the map holds a candidate (its 95 %
    /// region at most `map.reacquire_region_m2`): the paper's cloverleaves
    /// around it, or the cross-flow transects the map expects to learn
    /// most from, chosen one after another.
    pub pattern: ReacquirePattern,
    /// `pattern = "information"`: each transect's half-length across the
    /// flow.
    pub transect_half_m: f64,
}

impl Default for Reacquire {
    fn default() -> Self {
        Reacquire {
            d_leaf_m: 40.0,
            n_re: 2,
            capture_radius_m: 5.0,
            pattern: ReacquirePattern::Cloverleaf,
            transect_half_m: 30.0,
        }
    }
}

/// Reacquire's pattern around the map's candidate.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[cfg_attr(feature = "schema", derive(serde::Serialize, schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum ReacquirePattern {
    /// The paper's: `n_re` cloverleaves of `d_leaf_m` leaves around the
    /// candidate (around the last detection without one).
    Cloverleaf,
    /// Cross-flow transects through and upflow of the candidate, each the
    /// one whose outcome (a detection or none) the map expects to tell it
    /// most per second of flight (the expected information gain over the
    /// map's posterior, by its own plume model), up to `4 · n_re` of them
    /// without contact; the cloverleaves where no transect would teach
    /// the map anything (a flat map) and without a candidate.
    Information,
}

/// Source declaration (paper III.H).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct Declaration {
    /// Declare when the most upflow `points_compared` points of the list lie
    /// within this distance of each other along the flow.
    pub along_flow_spread_m: f64,
    /// How many of the list's most upflow points must agree (rules `paper` and `robust`).
    pub points_compared: u32,
    /// When set, a tracking episode adds its last detection point to the
    /// list only if the vehicle was heading within this many degrees of
    /// upflow at that detection. A vehicle that crosses the plume before it
    /// has turned upflow (a 17 m turn radius against a 10 m wide plume)
    /// loses contact because of the crossing, not because the plume ends;
    /// such points would let three crossings of one spot declare a source
    /// far downflow of the true one. Absent = the paper: every episode counts.
    pub max_heading_off_upflow_deg: Option<f64>,
    /// A loss of contact puts its last detection point on the list once it
    /// has lasted this long (each loss at most once). 0 = the paper's words,
    /// "each time that the Track-In ends"; absent = `track.lambda_s`, only
    /// losses that end the tracking episode. In between, brief dropouts of
    /// an intermittent signal are ignored but every real loss counts, also
    /// one regained within lambda.
    #[serde(default)]
    pub point_after_loss_s: Option<f64>,
    /// Which rule declares the source.
    pub rule: DeclarationRule,
    /// Rule `robust`: how many of the list's most upflow points may be
    /// outliers.
    pub max_outliers: u32,
    /// When nothing has been declared by this mission time, declare the
    /// best estimate there is (the map's, else the list's most upflow
    /// point), flagged low-confidence. Absent = never: the mission can end
    /// at its time limit without a declaration.
    pub at_time_s: Option<f64>,
    /// How many sources the mission looks for (their number unknown, up to
    /// this): 1 is the paper's single source, declared once, then the
    /// Fly-By and home. More needs rule `map`: after each declaration the
    /// map explains away the readings the declared sources account for and
    /// the search goes on for evidence they do not (the book's "Several
    /// sources").
    #[serde(default = "one")]
    pub max_sources: u32,
    /// Several sources: after the latest declaration's Fly-By, search this
    /// long for another before going home (counted while searching: a
    /// plume found in that time is followed to its end). 0 = home after
    /// the Fly-By; absent = until the mission's time limit.
    #[serde(default)]
    pub search_after_last_s: Option<f64>,
}

fn one() -> u32 {
    1
}

impl Default for Declaration {
    fn default() -> Self {
        Declaration {
            along_flow_spread_m: 4.0,
            points_compared: 3,
            max_heading_off_upflow_deg: None,
            point_after_loss_s: None,
            rule: DeclarationRule::Paper,
            max_outliers: 1,
            at_time_s: None,
            max_sources: 1,
            search_after_last_s: None,
        }
    }
}

/// The rule that declares the source.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[cfg_attr(feature = "schema", derive(serde::Serialize, schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum DeclarationRule {
    /// Paper III.H: the first `points_compared` points of the flow-sorted
    /// list agree within `along_flow_spread_m`; declare the most upflow.
    #[default]
    Paper,
    /// The paper's rule robust to outliers at the head of the list: up to
    /// `declaration.max_outliers` of the most upflow points may be left
    /// out (an early detection downflow of a wandering plume, a noise
    /// spike), and the first `points_compared` of the rest must agree.
    Robust,
    /// The source-likelihood map (`[map]`, required): declare its estimate
    /// once its 95 % region is small and the estimate has stopped moving.
    Map,
}

/// The source-likelihood map: a Bayesian grid over the OpArea (plus a
/// margin) in the spirit of Pang and Farrell's source-likelihood mapping.
/// Every detection and non-detection is explained by releases from cells
/// upflow along the measured flow, with a cross-flow spread that grows
/// with the distance travelled, and, for a bottom source seen from the
/// vehicle's altitude, a rise: the dye reaches the fluorometer only some
/// metres downflow. The numbers are priors about the water; the book's
/// design notes (docs/src/design/map.md) say where the defaults come from.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct SourceMap {
    /// Grid cell side.
    pub cell_m: f64,
    /// The grid extends this far beyond the OpArea.
    pub margin_m: f64,
    /// The samples of each such period make one reading (a detection if
    /// any detected).
    pub update_period_s: f64,
    /// Longest distance upflow of a reading that a source is considered
    /// (the map takes at most its grid's diagonal). The default reaches
    /// every cell: a shorter reach never credits a far source with the
    /// detections beyond it, and the map then declares downflow of it.
    pub max_range_m: f64,
    /// Cross-flow variance of the plume at the reading per metre of travel
    /// from the source (sigma_c^2 = near_width_m^2 + this x distance).
    pub cross_spread_m2_per_m: f64,
    /// Cross-flow std of the plume at the source.
    pub near_width_m: f64,
    /// Uncertainty of the flow direction over the travel time (meander),
    /// one std: adds (distance x this)^2 to the cross-flow variance.
    pub direction_sigma_deg: f64,
    /// The path a reading's dye came along: with a value, back through the
    /// measured flow's history (the water's displacement since each
    /// earlier time, as straight pieces about this long), so a plume the
    /// meander has bent is followed round its bends; the flow before the
    /// history begins is taken as its oldest. `None`: straight upflow along
    /// the current flow estimate.
    pub history_segment_m: Option<f64>,
    /// The rise of a bottom source's dye to the vehicle's altitude: the
    /// share of on-axis readings that see it grows as
    /// `1 - exp(-(a / L)^2)` with the distance `a` downflow, where
    /// `L = rise_length_m · (U / reference_speed_mps)^rise_speed_exponent`
    /// for the measured flow speed U (faster water carries the dye farther
    /// before it has mixed up), times `(h / reference_altitude_m)^
    /// rise_altitude_exponent` for the measured altitude h above the bed
    /// (the dye mixes up to h in a time that grows with h). 0 = a source at
    /// the fluorometer's height.
    pub rise_length_m: f64,
    /// How uncertain the rise length is: the share is averaged over
    /// `L / spread`, `L` and `L · spread` (1 = L exactly).
    pub rise_length_spread: f64,
    /// The flow speed `rise_length_m` and `p_detect` are for.
    pub reference_speed_mps: f64,
    /// How the rise length scales with the flow speed: `(U / reference_speed_mps)^this`.
    pub rise_speed_exponent: f64,
    /// The altitude `rise_length_m` is for; a reading without a valid
    /// altitude is taken at this altitude.
    pub reference_altitude_m: f64,
    /// 0 = one rise length whatever the altitude.
    pub rise_altitude_exponent: f64,
    /// Share of readings on the plume's axis, the dye risen, that exceed
    /// the threshold at `reference_speed_mps` (the plume is patchy), and
    /// how it scales with U: `p_detect · (U / reference)^exponent`, at
    /// most `MAX_P_DETECT`.
    pub p_detect: f64,
    /// How `p_detect` scales with the flow speed: `(U / reference_speed_mps)^this`.
    pub p_detect_speed_exponent: f64,
    /// Probability of a detection where no plume is (noise, other dye).
    pub p_false: f64,
    /// Weight of a detection and of a non-detection reading (readings a
    /// period apart are not independent: the patches are metres long).
    pub detection_weight: f64,
    /// Weight of a non-detection reading (see `detection_weight`).
    pub non_detection_weight: f64,
    /// The reported 95 % region is that of the posterior raised to this
    /// power (1 = the posterior itself): the model is simpler than the
    /// water (one rise length for every altitude, a straight plume), and
    /// an untempered region is too small to hold the source 95 % of the
    /// time.
    pub region_tempering: f64,
    /// The navigation's error (1 sigma per axis, metres) the reported
    /// region allows for: the map is built in the navigation frame, and a
    /// source it places exactly lies, in the true frame where a diver
    /// would look, off by the navigation's error at the time (for LBL the
    /// transponder survey's bias). The region is drawn from the tempered
    /// posterior blurred by this Gaussian (at most `MAX_NAV_SIGMA_CELLS`
    /// cells). 0 = the navigation frame's region.
    pub navigation_sigma_m: f64,
    /// The `map` rule declares once the 95 % region is at most this...
    pub declare_region_m2: f64,
    /// ... and the estimate has moved less than `stable_m` ...
    pub stable_m: f64,
    /// ... over this long, after at least `min_detections` detections.
    pub stable_s: f64,
    /// Detecting readings the map must have seen before the `map` rule declares.
    pub min_detections: u32,
    /// A wider region, up to this, also declares once the estimate has
    /// stayed within `stable_m` for `wide_stable_s` (long stability is
    /// evidence too); `None`: only the region above.
    pub wide_region_m2: Option<f64>,
    /// How long the estimate must stay within `stable_m` for a region up to `wide_region_m2` to declare; at least `stable_s`.
    pub wide_stable_s: f64,
    /// Reacquire circles the map's estimate instead of the last detection
    /// once the 95 % region is at most this.
    pub reacquire_region_m2: f64,
    /// Several sources (`declaration.max_sources` above 1): cells within
    /// this of a declared source are that source; the next is sought
    /// beyond it.
    pub source_separation_m: f64,
    /// Several sources: a further source is declared only once the map's
    /// evidence for one more source against none, from the readings the
    /// declared sources do not explain, is at least this (nats of the
    /// tempered likelihood), on top of the region and stability rules.
    pub extra_source_evidence_nats: f64,
    /// Several sources: the flow-direction uncertainty (one std) of a
    /// declared source's plume, as it explains readings (the plume's
    /// width and rise are the map's). Narrower than
    /// `direction_sigma_deg`: that is how far the plume may be from where
    /// the map looks for an unknown source, this is where a known one's
    /// plume runs; every reading it might explain weakens the evidence for
    /// another source there.
    pub explain_direction_sigma_deg: f64,
}

impl Default for SourceMap {
    fn default() -> Self {
        SourceMap {
            cell_m: 2.0,
            margin_m: 10.0,
            update_period_s: 1.0,
            max_range_m: MAX_DISTANCE_M,
            cross_spread_m2_per_m: 1.5,
            near_width_m: 1.0,
            direction_sigma_deg: 8.0,
            history_segment_m: None,
            rise_length_m: 7.0,
            rise_length_spread: 1.0,
            reference_speed_mps: 0.05,
            rise_speed_exponent: 0.77,
            reference_altitude_m: 1.75,
            rise_altitude_exponent: 2.0,
            p_detect: 0.9,
            p_detect_speed_exponent: -0.5,
            p_false: 0.002,
            detection_weight: 0.25,
            non_detection_weight: 0.25,
            region_tempering: 0.5,
            navigation_sigma_m: 0.0,
            declare_region_m2: 300.0,
            stable_m: 3.0,
            stable_s: 100.0,
            min_detections: 10,
            wide_region_m2: None,
            wide_stable_s: 300.0,
            reacquire_region_m2: 2000.0,
            source_separation_m: 20.0,
            extra_source_evidence_nats: 10.0,
            explain_direction_sigma_deg: 6.0,
        }
    }
}

/// Verification at a lower altitude (the paper's lesson: the altitude
/// decides how far downflow a bottom source's dye first shows). Once the
/// map has narrowed the source down, the planner asks the vehicle to fly
/// the rest of the search at `altitude_m` above the bed, where the dye
/// rises to the fluorometer closer to the source; after the declaration
/// (Fly-By, home) and in every safe command it asks for no altitude, and
/// the vehicle returns to its own.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct Verify {
    /// Altitude above the bed asked for while verifying.
    pub altitude_m: f64,
    /// The planner never asks for less (bottom clearance for this vehicle
    /// and bottom); `altitude_m` must be at least this.
    pub min_altitude_m: f64,
    /// Verify once the map's 95 % region is at most this.
    #[serde(default = "default_verify_region_m2")]
    pub region_m2: f64,
}

fn default_verify_region_m2() -> f64 {
    2000.0
}

/// Highest on-axis detection share the map assumes, whatever the flow.
pub const MAX_P_DETECT: f64 = 0.95;

/// Largest `map.navigation_sigma_m` in cells (the blur's cost bound).
pub const MAX_NAV_SIGMA_CELLS: f64 = 10.0;

/// Most cells a source-likelihood map may have (memory and cost bound).
pub const MAX_MAP_CELLS: usize = 1_000_000;

/// Which passes the Fly-By makes over the declared source.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[cfg_attr(feature = "schema", derive(serde::Serialize, schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum FlyByPattern {
    /// Two passes parallel to the flow, one on each side.
    Along,
    /// Two passes across the flow, one on each side.
    Across,
    /// Both of the above.
    AlongAndAcross,
}

/// Fly-By (paper III.E): passes past the declared source suited to a
/// side-scan sonar, which images to either side of the track.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct FlyBy {
    /// Lateral offset of each pass from the declared source.
    pub offset_m: f64,
    /// Length of each pass, centred on the declared source (longer when
    /// the declared region needs it, see `swath_half_width_m`).
    pub leg_length_m: f64,
    /// Which passes the Fly-By makes.
    pub pattern: FlyByPattern,
    /// The imaging sensor's swath to each side of the track (side-scan
    /// sonar range, camera footprint). When given, `offset_m` must be at
    /// most this (the two passes' swaths meet over the declared point) and
    /// each pass is at least four times the radius of the declared region
    /// long, so the passes cover the region. Absent = passes as configured.
    #[serde(default)]
    pub swath_half_width_m: Option<f64>,
}

/// Cage (paper III.F).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct Cage {
    /// More than this far outside the OpArea aborts the mission.
    pub abort_outside_m: f64,
    /// Every behavior turns the way that stays nearer the OpArea when it
    /// asks for a turn of more than 90 degrees near an edge (the
    /// autopilot turns the short way, which near an edge can sweep a turn
    /// diameter outside). False: only a Go-To's first turn does, and the
    /// other behaviors leave the turn to the autopilot, as the paper's
    /// planner does.
    #[serde(default)]
    pub turn_inward: bool,
}

impl Default for Cage {
    fn default() -> Self {
        Cage {
            abort_outside_m: 30.0,
            turn_inward: false,
        }
    }
}

/// Rates of the fixed-rate streams, Hz.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct Rates {
    /// `SensorSample` and planner tick (one `Command` per sample).
    pub sample_hz: f64,
    /// Navigation fixes.
    pub nav_hz: f64,
    /// Heading (compass / AHRS).
    pub heading_hz: f64,
    /// Fluorometer readings.
    pub fluorometer_hz: f64,
    /// Current-sensor (ADCP) readings.
    pub flow_hz: f64,
}

impl Default for Rates {
    fn default() -> Self {
        Rates {
            sample_hz: 10.0,
            nav_hz: 5.0,
            heading_hz: 10.0,
            fluorometer_hz: 5.0,
            flow_hz: 1.0,
        }
    }
}

/// What the planner commands when it cannot do better (invalid input,
/// cage abort, mission complete).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct Safety {
    /// Speed of the safe command (the heading is held); within the vehicle's envelope.
    pub safe_speed_mps: f64,
}

impl Default for Safety {
    fn default() -> Self {
        Safety {
            safe_speed_mps: 0.0,
        }
    }
}

/// Ingestion: when a reading is too old to use.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct Sensors {
    /// A field goes invalid when its newest reading is older than this many
    /// periods of its instrument (`rates.*_hz`).
    pub stale_after_periods: f64,
}

impl Default for Sensors {
    fn default() -> Self {
        Sensors {
            stale_after_periods: 3.0,
        }
    }
}

/// `[log]`: how the mission log is split into files. Each file is a
/// complete MCAP with its own summary (an MCAP writer keeps every chunk's
/// index in memory until the file is closed: a 10-day mission in one file
/// would hold hundreds of MB of index and have none on disk until the
/// end). The files of one mission are `mission.mcap`, `mission.1.mcap`,
/// `mission.2.mcap`, ...; every reader takes them as one mission.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct LogConfig {
    /// A file is closed and the next begun once it holds this many MiB
    /// (checked at each chunk's end).
    pub rotate_mb: f64,
    /// ... or once its messages span this much mission time, s.
    pub rotate_s: f64,
}

impl Default for LogConfig {
    fn default() -> Self {
        LogConfig {
            rotate_mb: 256.0,
            rotate_s: 3600.0,
        }
    }
}

impl LogConfig {
    /// [`LogConfig::rotate_mb`] in bytes.
    pub fn max_bytes(&self) -> u64 {
        (self.rotate_mb * 1024.0 * 1024.0) as u64
    }

    /// [`LogConfig::rotate_s`] in ns.
    pub fn max_span_ns(&self) -> u64 {
        (self.rotate_s * 1e9) as u64
    }
}

/// The `n`-th file of a rotated log or recording whose first is `first`:
/// `mission.mcap`, `mission.1.mcap`, `mission.2.mcap`, ...
pub fn sequence_path(first: &Path, n: u32) -> PathBuf {
    if n == 0 {
        return first.to_path_buf();
    }
    let stem = first.file_stem().unwrap_or_default().to_string_lossy();
    let ext = first
        .extension()
        .map_or(String::new(), |e| format!(".{}", e.to_string_lossy()));
    first.with_file_name(format!("{stem}.{n}{ext}"))
}

/// When a log or byte recording closes a file and begins the next of its
/// sequence ([`sequence_path`]): at the first chunk's end past
/// `max_bytes`, or before the first message `max_span_ns` after the
/// file's first. Each file is complete on its own.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rotation {
    pub max_bytes: u64,
    pub max_span_ns: u64,
}

impl Rotation {
    /// The mission file's `[log]`.
    pub fn from_config(c: &LogConfig) -> Rotation {
        Rotation {
            max_bytes: c.max_bytes(),
            max_span_ns: c.max_span_ns(),
        }
    }
}

/// The smallest file of a rotated log, MiB: below it the summaries and
/// repeated attachments outweigh the data.
pub const MIN_ROTATE_MB: f64 = 1.0;
/// The largest, MiB: larger files are what rotation is for avoiding.
pub const MAX_ROTATE_MB: f64 = 4096.0;
/// The shortest span of a file, s.
pub const MIN_ROTATE_S: f64 = 60.0;

/// The watchdog's stream budgets (in periods of each stream; the daemons
/// divide by the time-warp factor).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct WatchdogConfig {
    /// Navigation silent for this many nav periods aborts.
    pub nav_timeout_periods: f64,
    /// Commands silent for this many sample periods aborts.
    pub command_timeout_periods: f64,
    /// Wall time after start-up before silence counts.
    pub startup_grace_s: f64,
    /// Samples (cpt-sensors) silent for this many sample periods are stale.
    pub sample_timeout_periods: f64,
    /// What stale samples are: an abort (latched), or a degradation that
    /// clears when samples come back.
    pub on_stale_samples: StalePolicy,
    /// A payload instrument (fluorometer, flow) whose field of the samples
    /// is invalid (no reading within `sensors.stale_after_periods`) for
    /// this long in sample time is stale.
    pub instrument_timeout_s: f64,
    /// What a stale instrument is: an abort (latched), or a degradation
    /// that clears when its readings come back.
    pub on_stale_instrument: StalePolicy,
    /// Deadline misses of any daemon within one statistics window (about a
    /// second) beyond this are a fault (Degraded).
    pub miss_budget_per_window: u64,
    /// ... and at or beyond this an abort. Absent: misses never abort.
    pub abort_misses_per_window: Option<u64>,
}

/// The watchdog's reaction to stale samples.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[cfg_attr(feature = "schema", derive(serde::Serialize, schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum StalePolicy {
    /// A latched abort.
    Abort,
    /// A degradation that clears when the stream comes back.
    Degrade,
}

impl Default for WatchdogConfig {
    fn default() -> Self {
        WatchdogConfig {
            nav_timeout_periods: 5.0,
            command_timeout_periods: 10.0,
            startup_grace_s: 5.0,
            sample_timeout_periods: 10.0,
            on_stale_samples: StalePolicy::Abort,
            instrument_timeout_s: 10.0,
            on_stale_instrument: StalePolicy::Abort,
            miss_budget_per_window: 5,
            abort_misses_per_window: None,
        }
    }
}

/// One violated requirement: field, the value found, what is required.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Violation {
    pub field: String,
    pub value: String,
    pub requirement: String,
}

impl fmt::Display for Violation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} ({}) {}", self.field, self.value, self.requirement)
    }
}

/// Why a mission file was not accepted.
/// Which kind of file a [`ConfigError`] is about (said in its message).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FileKind {
    Mission,
    Scenario,
}

impl fmt::Display for FileKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            FileKind::Mission => "a mission file (TOML)",
            FileKind::Scenario => "a scenario file (TOML)",
        })
    }
}

/// The largest mission or scenario file read (a real one is a few kB).
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

/// Why a mission or scenario file was refused: each names the file and,
/// where there is one, the field, its value and what was expected.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: is a directory, expected {kind}")]
    IsDirectory { path: PathBuf, kind: FileKind },
    #[error("{path}: is not a regular file (a FIFO, device or socket), expected {kind}")]
    NotRegular { path: PathBuf, kind: FileKind },
    #[error("{path}: is larger than {limit} bytes, expected {kind}")]
    TooLarge {
        path: PathBuf,
        kind: FileKind,
        limit: u64,
    },
    #[error("{path}: is not UTF-8 text (byte {offset}), expected {kind}")]
    NotText {
        path: PathBuf,
        offset: usize,
        kind: FileKind,
    },
    #[error("{path}: {message}")]
    Syntax { path: PathBuf, message: String },
    #[error("{path}: {} invalid value(s):\n{}", violations.len(), list(violations))]
    Invalid {
        path: PathBuf,
        violations: Vec<Violation>,
    },
}

/// The violations, one per indented line (as the errors print them).
pub fn list(v: &[Violation]) -> String {
    v.iter()
        .map(|v| format!("  {v}"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// Read a mission or scenario file's text: a regular file (never a FIFO,
/// which would block, nor a device such as `/dev/zero`, which never ends)
/// of at most [`MAX_CONFIG_BYTES`], in UTF-8. This is the one file read of
/// the pure crates (the clippy purity rules allow it here alone).
#[allow(clippy::disallowed_methods)]
pub fn read_config_text(path: &Path, kind: FileKind) -> Result<String, ConfigError> {
    use std::io::Read;
    let p = || path.to_path_buf();
    let io = |source| ConfigError::Io { path: p(), source };
    let meta = std::fs::metadata(path).map_err(io)?;
    if meta.is_dir() {
        return Err(ConfigError::IsDirectory { path: p(), kind });
    }
    if !meta.is_file() {
        return Err(ConfigError::NotRegular { path: p(), kind });
    }
    let too_large = || ConfigError::TooLarge {
        path: p(),
        kind,
        limit: MAX_CONFIG_BYTES,
    };
    if meta.len() > MAX_CONFIG_BYTES {
        return Err(too_large());
    }
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .map_err(io)?
        .take(MAX_CONFIG_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(io)?;
    if bytes.len() as u64 > MAX_CONFIG_BYTES {
        return Err(too_large());
    }
    String::from_utf8(bytes).map_err(|e| ConfigError::NotText {
        path: p(),
        offset: e.utf8_error().valid_up_to(),
        kind,
    })
}

impl MissionConfig {
    /// Read, parse and validate a mission file.
    pub fn load(path: &Path) -> Result<MissionConfig, ConfigError> {
        let text = read_config_text(path, FileKind::Mission)?;
        Self::from_toml_str(&text, path)
    }

    /// Parse and validate mission text; `path` only labels the errors.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<MissionConfig, ConfigError> {
        let cfg: MissionConfig = toml::from_str(text).map_err(|e| ConfigError::Syntax {
            path: path.to_path_buf(),
            message: e.to_string().trim_end().to_string(),
        })?;
        let violations = cfg.validate();
        if violations.is_empty() {
            Ok(cfg)
        } else {
            Err(ConfigError::Invalid {
                path: path.to_path_buf(),
                violations,
            })
        }
    }

    /// Every violated requirement, in file order; empty when valid.
    pub fn validate(&self) -> Vec<Violation> {
        let mut v = Checks::default();
        self.check_all(&mut v);
        v.out
    }

    /// Every rule [`MissionConfig::validate`] checks on this file, met or
    /// not, in order (recording mode): for a file with every optional
    /// section present, the ranges the code enforces. A bound taken from
    /// another key shows that key's value in this file.
    pub fn checked_rules(&self) -> Vec<Rule> {
        let mut v = Checks::recording();
        self.check_all(&mut v);
        v.rules.unwrap_or_default()
    }

    fn check_all(&self, v: &mut Checks) {
        self.check_mission(v);
        self.check_geometry(v);
        self.check_vehicle(v);
        self.check_behaviors(v);
        self.check_rates(v);
        self.check_log(v);
        if let Some(i) = &self.interface {
            i.check(v);
        }
    }

    /// The local frame anchored at the configured origin.
    pub fn frame(&self) -> LocalFrame {
        LocalFrame::new(LatLon {
            lat_deg: self.origin.lat_deg,
            lon_deg: self.origin.lon_deg,
        })
    }

    /// One line for `cpt check`.
    pub fn summary(&self) -> String {
        let a = &self.oparea;
        format!(
            "mission {:?}: OpArea {:.0} x {:.0} m at {:.5},{:.5}; start ({:.0}, {:.0}) m, home ({:.0}, {:.0}) m; {:.2} m/s; threshold {}; Fly-By {}; time limit {:.0} s",
            self.mission.name,
            a.x_max_m - a.x_min_m,
            a.y_max_m - a.y_min_m,
            self.origin.lat_deg,
            self.origin.lon_deg,
            self.start.x_m,
            self.start.y_m,
            self.home.x_m,
            self.home.y_m,
            self.vehicle.speed_mps,
            self.detection.threshold,
            if self.flyby.is_some() { "on" } else { "off" },
            self.mission.time_limit_s,
        ) + &self.interface.as_ref().map_or(String::new(), |i| {
            let mut ports = Vec::new();
            if let Some(f) = &i.frontseat {
                ports.push(format!("front seat {}", f.port.describe()));
            }
            if let Some(f) = &i.fluorometer {
                ports.push(format!("fluorometer {}", f.port.describe()));
            }
            if let Some(f) = &i.flow {
                ports.push(format!("flow {}", f.port.describe()));
            }
            if let Some(n) = &i.nav {
                ports.push(format!("nav {}", n.port.describe()));
            }
            format!("; interface: {}", ports.join(", "))
        })
    }

    fn check_mission(&self, v: &mut Checks) {
        v.within(
            "mission.time_limit_s",
            self.mission.time_limit_s,
            MIN_MISSION_S,
            MAX_MISSION_S,
        );
        v.require(
            !self.mission.name.trim().is_empty(),
            "mission.name",
            format!("{:?}", self.mission.name),
            "must not be empty",
        );
        let o = &self.origin;
        v.within(
            "origin.lat_deg",
            o.lat_deg,
            -MAX_ABS_LAT_DEG,
            MAX_ABS_LAT_DEG,
        );
        v.within("origin.lon_deg", o.lon_deg, -180.0, 180.0);
    }

    fn check_geometry(&self, v: &mut Checks) {
        let a = &self.oparea;
        for (field, x) in [
            ("oparea.x_min_m", a.x_min_m),
            ("oparea.x_max_m", a.x_max_m),
            ("oparea.y_min_m", a.y_min_m),
            ("oparea.y_max_m", a.y_max_m),
            ("start.x_m", self.start.x_m),
            ("start.y_m", self.start.y_m),
            ("home.x_m", self.home.x_m),
            ("home.y_m", self.home.y_m),
        ] {
            v.within(field, x, -MAX_FRAME_M, MAX_FRAME_M);
        }
        v.less("oparea.x_min_m", a.x_min_m, "oparea.x_max_m", a.x_max_m);
        v.less("oparea.y_min_m", a.y_min_m, "oparea.y_max_m", a.y_max_m);
        for (field, lo_name, lo, hi) in [
            ("oparea.x_max_m", "oparea.x_min_m", a.x_min_m, a.x_max_m),
            ("oparea.y_max_m", "oparea.y_min_m", a.y_min_m, a.y_max_m),
        ] {
            if lo < hi && (hi - lo).is_finite() {
                v.require(
                    hi - lo >= MIN_OPAREA_SIDE_M,
                    field,
                    Num(hi),
                    format!(
                        "must be at least {MIN_OPAREA_SIDE_M} m more than {lo_name} ({}): no search pattern fits a narrower OpArea",
                        Num(lo)
                    ),
                );
            }
        }
        let ok_area = a.x_min_m < a.x_max_m && a.y_min_m < a.y_max_m;
        if ok_area && self.start.x_m.is_finite() && self.start.y_m.is_finite() {
            v.require(
                a.contains(self.start.x_m, self.start.y_m),
                "start",
                format!("{}, {}", Num(self.start.x_m), Num(self.start.y_m)),
                "must lie inside the OpArea (the search starts there)",
            );
        }
        v.within(
            "cage.abort_outside_m",
            self.cage.abort_outside_m,
            MIN_DISTANCE_M,
            MAX_DISTANCE_M,
        );
        if ok_area && self.home.x_m.is_finite() && self.home.y_m.is_finite() {
            let out = a.distance_outside_m(self.home.x_m, self.home.y_m);
            v.require(
                out < self.cage.abort_outside_m || !self.cage.abort_outside_m.is_finite(),
                "home",
                format!("{}, {}", Num(self.home.x_m), Num(self.home.y_m)),
                format!(
                    "is {out:.1} m outside the OpArea: must be within cage.abort_outside_m ({}) or the return home aborts",
                    Num(self.cage.abort_outside_m)
                ),
            );
        }
    }

    fn check_vehicle(&self, v: &mut Checks) {
        let s = &self.vehicle;
        // min_speed_mps 0 is "no lower bound"; a positive one is a real
        // floor below max_speed_mps.
        v.within("vehicle.min_speed_mps", s.min_speed_mps, 0.0, MAX_SPEED_MPS);
        v.within(
            "vehicle.max_speed_mps",
            s.max_speed_mps,
            MIN_SPEED_MPS,
            MAX_SPEED_MPS,
        );
        v.less(
            "vehicle.min_speed_mps",
            s.min_speed_mps,
            "vehicle.max_speed_mps",
            s.max_speed_mps,
        );
        v.within(
            "vehicle.speed_mps",
            s.speed_mps,
            MIN_SPEED_MPS,
            MAX_SPEED_MPS,
        );
        if (MIN_SPEED_MPS..=MAX_SPEED_MPS).contains(&s.speed_mps)
            && s.min_speed_mps.is_finite()
            && s.max_speed_mps.is_finite()
        {
            v.require(
                (s.min_speed_mps..=s.max_speed_mps).contains(&s.speed_mps),
                "vehicle.speed_mps",
                Num(s.speed_mps),
                format!(
                    "must be in [vehicle.min_speed_mps, vehicle.max_speed_mps] ([{}, {}]): every command is checked against them",
                    Num(s.min_speed_mps),
                    Num(s.max_speed_mps)
                ),
            );
        }
        v.within(
            "vehicle.max_turn_rate_dps",
            s.max_turn_rate_dps,
            MIN_TURN_RATE_DPS,
            MAX_TURN_RATE_DPS,
        );
        v.within(
            "detection.threshold",
            self.detection.threshold,
            MIN_THRESHOLD,
            MAX_THRESHOLD,
        );
        v.within(
            "detection.response_time_s",
            self.detection.response_time_s,
            0.0,
            60.0,
        );
        let f = &self.flow;
        v.within("flow.filter_tau_s", f.filter_tau_s, 0.0, MAX_DURATION_S);
        // Younger than one flow period, every estimate is stale before
        // the next measurement comes.
        let flow_hz = self.rates.flow_hz;
        let flow_period_s = if flow_hz.is_finite() && (MIN_RATE_HZ..=MAX_RATE_HZ).contains(&flow_hz)
        {
            1.0 / flow_hz
        } else {
            1.0 / MAX_RATE_HZ
        };
        v.within_because(
            "flow.max_age_s",
            f.max_age_s,
            flow_period_s,
            MAX_DURATION_S,
            " (at least one period of rates.flow_hz)",
        );
        v.within("flow.min_speed_mps", f.min_speed_mps, 0.0, 5.0);
        v.within(
            "safety.safe_speed_mps",
            self.safety.safe_speed_mps,
            s.min_speed_mps,
            s.max_speed_mps,
        );
    }

    fn check_behaviors(&self, v: &mut Checks) {
        let f = &self.find;
        v.open_interval("find.upflow_offset_deg", f.upflow_offset_deg, 90.0, 180.0);
        v.open_interval("find.downflow_offset_deg", f.downflow_offset_deg, 0.0, 90.0);
        v.within(
            "find.boundary_margin_m",
            f.boundary_margin_m,
            0.0,
            MAX_FRAME_M,
        );
        let a = &self.oparea;
        let narrow = (a.x_max_m - a.x_min_m).min(a.y_max_m - a.y_min_m);
        if narrow.is_finite() && f.boundary_margin_m.is_finite() {
            v.require(
                2.0 * f.boundary_margin_m < narrow,
                "find.boundary_margin_m",
                Num(f.boundary_margin_m),
                format!(
                    "must be less than half the OpArea's narrow side ({} m)",
                    Num(narrow)
                ),
            );
        }

        let t = &self.track;
        // Shorter than one planner tick, Track-Out ends before its first
        // command.
        let sample_hz = self.rates.sample_hz;
        let tick_s = if sample_hz.is_finite() && (MIN_RATE_HZ..=MAX_RATE_HZ).contains(&sample_hz) {
            1.0 / sample_hz
        } else {
            1.0 / MAX_RATE_HZ
        };
        v.within_because(
            "track.lambda_s",
            t.lambda_s,
            tick_s,
            MAX_DURATION_S,
            " (at least one period of rates.sample_hz)",
        );
        v.within("track.beta_start_deg", t.beta_start_deg, 0.0, 90.0);
        v.within("track.beta_end_deg", t.beta_end_deg, 0.0, 90.0);

        let r = &self.reacquire;
        v.within(
            "reacquire.d_leaf_m",
            r.d_leaf_m,
            MIN_DISTANCE_M,
            MAX_DISTANCE_M,
        );
        // Only for a speed and turn rate in range (a turn radius of 1e300 m
        // is the turn rate's error, already reported).
        let radius = self.vehicle.turn_radius_m();
        let vehicle_ok = (MIN_SPEED_MPS..=MAX_SPEED_MPS).contains(&self.vehicle.speed_mps)
            && (MIN_TURN_RATE_DPS..=MAX_TURN_RATE_DPS).contains(&self.vehicle.max_turn_rate_dps);
        if vehicle_ok && r.d_leaf_m.is_finite() {
            v.require(
                r.d_leaf_m >= 2.0 * radius,
                "reacquire.d_leaf_m",
                Num(r.d_leaf_m),
                format!(
                    "must be >= twice the turn radius ({:.1} m at vehicle.speed_mps {} and vehicle.max_turn_rate_dps {}) for the leaves to be flyable",
                    2.0 * radius,
                    Num(self.vehicle.speed_mps),
                    Num(self.vehicle.max_turn_rate_dps)
                ),
            );
        }
        v.require(
            (1..=1000).contains(&r.n_re),
            "reacquire.n_re",
            r.n_re,
            "must be in [1, 1000]",
        );
        v.within(
            "reacquire.transect_half_m",
            r.transect_half_m,
            MIN_DISTANCE_M,
            MAX_DISTANCE_M,
        );
        v.within(
            "reacquire.capture_radius_m",
            r.capture_radius_m,
            MIN_DISTANCE_M,
            MAX_DISTANCE_M,
        );

        let d = &self.declaration;
        v.within(
            "declaration.along_flow_spread_m",
            d.along_flow_spread_m,
            MIN_DISTANCE_M,
            MAX_DISTANCE_M,
        );
        v.require(
            (2..=DECLARATION_LIST_CAPACITY as u32).contains(&d.points_compared),
            "declaration.points_compared",
            d.points_compared,
            format!("must be in [2, {DECLARATION_LIST_CAPACITY}]"),
        );

        if let Some(tol) = d.max_heading_off_upflow_deg {
            v.in_closed_open(
                "declaration.max_heading_off_upflow_deg",
                tol,
                MIN_HEADING_TOLERANCE_DEG,
                180.0,
            );
        }
        if let Some(g) = d.point_after_loss_s {
            v.within("declaration.point_after_loss_s", g, 0.0, MAX_DURATION_S);
        }

        if let Some(t) = d.at_time_s {
            v.within("declaration.at_time_s", t, 0.0, MAX_MISSION_S);
        }
        v.require(
            d.max_outliers as usize + d.points_compared as usize <= DECLARATION_LIST_CAPACITY,
            "declaration.max_outliers",
            d.max_outliers,
            format!(
                "plus declaration.points_compared ({}) must be at most the list's capacity {DECLARATION_LIST_CAPACITY}",
                d.points_compared
            ),
        );
        v.require(
            (1..=crate::MAX_SOURCES as u32).contains(&d.max_sources),
            "declaration.max_sources",
            d.max_sources,
            format!("must be in [1, {}]", crate::MAX_SOURCES),
        );
        if let Some(t) = d.search_after_last_s {
            v.within("declaration.search_after_last_s", t, 0.0, MAX_MISSION_S);
        }
        v.require(
            d.max_sources <= 1 || d.rule == DeclarationRule::Map,
            "declaration.max_sources",
            d.max_sources,
            "above 1 needs declaration.rule = \"map\" (the list rules have no model to tell one source's readings from another's)",
        );
        v.require(
            d.rule != DeclarationRule::Map || self.map.is_some(),
            "declaration.rule",
            "map",
            "needs a [map] section",
        );
        if let Some(m) = &self.map {
            self.check_map(m, v);
        }
        if let Some(vf) = &self.verify {
            v.require(
                self.map.is_some(),
                "verify",
                "[verify]",
                "needs a [map] section (it starts from the map's region)",
            );
            v.within("verify.min_altitude_m", vf.min_altitude_m, 0.1, 1000.0);
            v.within("verify.altitude_m", vf.altitude_m, 0.1, 1000.0);
            v.require(
                vf.altitude_m >= vf.min_altitude_m || vf.altitude_m.is_nan(),
                "verify.altitude_m",
                Num(vf.altitude_m),
                format!(
                    "must be at least verify.min_altitude_m ({})",
                    Num(vf.min_altitude_m)
                ),
            );
            v.within("verify.region_m2", vf.region_m2, MIN_VERIFY_REGION_M2, 1e9);
        }

        if let Some(fb) = &self.flyby {
            v.within("flyby.offset_m", fb.offset_m, 0.0, MAX_DISTANCE_M);
            v.within(
                "flyby.leg_length_m",
                fb.leg_length_m,
                MIN_DISTANCE_M,
                MAX_DISTANCE_M,
            );
            if let Some(w) = fb.swath_half_width_m {
                v.within(
                    "flyby.swath_half_width_m",
                    w,
                    MIN_DISTANCE_M,
                    MAX_DISTANCE_M,
                );
                if w.is_finite() && fb.offset_m.is_finite() {
                    v.require(
                        fb.offset_m <= w,
                        "flyby.offset_m",
                        Num(fb.offset_m),
                        format!("must be at most flyby.swath_half_width_m ({}) for the passes' swaths to meet over the declared source", Num(w)),
                    );
                }
            }
        }
    }

    fn check_map(&self, m: &SourceMap, v: &mut Checks) {
        v.within("map.cell_m", m.cell_m, 0.1, 1000.0);
        v.within("map.margin_m", m.margin_m, 0.0, 1000.0);
        v.within(
            "map.update_period_s",
            m.update_period_s,
            0.01,
            MAX_DURATION_S,
        );
        v.within("map.max_range_m", m.max_range_m, 1.0, MAX_DISTANCE_M);
        v.within(
            "map.cross_spread_m2_per_m",
            m.cross_spread_m2_per_m,
            0.0,
            1000.0,
        );
        v.within("map.near_width_m", m.near_width_m, MIN_DISTANCE_M, 1000.0);
        v.within("map.direction_sigma_deg", m.direction_sigma_deg, 0.0, 60.0);
        if let Some(s) = m.history_segment_m {
            v.within("map.history_segment_m", s, 0.5, 1000.0);
        }
        v.within("map.rise_length_m", m.rise_length_m, 0.0, MAX_DISTANCE_M);
        v.within("map.rise_length_spread", m.rise_length_spread, 1.0, 10.0);
        v.within("map.reference_speed_mps", m.reference_speed_mps, 1e-4, 5.0);
        v.within("map.rise_speed_exponent", m.rise_speed_exponent, -3.0, 3.0);
        v.within(
            "map.reference_altitude_m",
            m.reference_altitude_m,
            0.1,
            100.0,
        );
        v.within(
            "map.rise_altitude_exponent",
            m.rise_altitude_exponent,
            0.0,
            4.0,
        );
        v.open_interval("map.p_detect", m.p_detect, 0.0, 1.0);
        v.within(
            "map.p_detect_speed_exponent",
            m.p_detect_speed_exponent,
            -3.0,
            3.0,
        );
        v.open_interval("map.p_false", m.p_false, 0.0, 1.0);
        if m.p_detect.is_finite() && m.p_false.is_finite() {
            v.require(
                m.p_false < m.p_detect,
                "map.p_false",
                Num(m.p_false),
                format!("must be less than map.p_detect ({})", Num(m.p_detect)),
            );
        }
        v.within("map.detection_weight", m.detection_weight, 0.0, 1.0);
        v.within("map.non_detection_weight", m.non_detection_weight, 0.0, 1.0);
        v.within(
            "map.region_tempering",
            m.region_tempering,
            MIN_REGION_TEMPERING,
            4.0,
        );
        if m.cell_m.is_finite() && m.cell_m > 0.0 {
            v.within(
                "map.navigation_sigma_m",
                m.navigation_sigma_m,
                0.0,
                MAX_NAV_SIGMA_CELLS * m.cell_m,
            );
        }
        v.within("map.declare_region_m2", m.declare_region_m2, 0.0, 1.0e7);
        v.within("map.stable_m", m.stable_m, 0.0, MAX_DISTANCE_M);
        v.within("map.stable_s", m.stable_s, 0.0, MAX_DURATION_S);
        if let Some(r) = m.wide_region_m2 {
            v.within("map.wide_region_m2", r, m.declare_region_m2, 1.0e7);
            v.within(
                "map.wide_stable_s",
                m.wide_stable_s,
                m.stable_s,
                MAX_DURATION_S,
            );
        }
        v.within("map.reacquire_region_m2", m.reacquire_region_m2, 0.0, 1.0e7);
        v.within(
            "map.source_separation_m",
            m.source_separation_m,
            0.0,
            MAX_DISTANCE_M,
        );
        v.within(
            "map.explain_direction_sigma_deg",
            m.explain_direction_sigma_deg,
            0.0,
            90.0,
        );
        v.within(
            "map.extra_source_evidence_nats",
            m.extra_source_evidence_nats,
            0.0,
            1.0e6,
        );
        v.require(
            m.min_detections <= 1_000_000,
            "map.min_detections",
            m.min_detections,
            "must be at most 1000000",
        );
        let a = &self.oparea;
        let w = (a.x_max_m - a.x_min_m + 2.0 * m.margin_m) / m.cell_m;
        let h = (a.y_max_m - a.y_min_m + 2.0 * m.margin_m) / m.cell_m;
        if w.is_finite() && h.is_finite() && m.cell_m > 0.0 {
            v.require(
                (w.ceil() * h.ceil()) <= MAX_MAP_CELLS as f64,
                "map.cell_m",
                Num(m.cell_m),
                format!(
                    "gives {} cells over the OpArea plus map.margin_m; at most {MAX_MAP_CELLS}",
                    Num(w.ceil() * h.ceil())
                ),
            );
        }
    }

    fn check_log(&self, v: &mut Checks) {
        v.within(
            "log.rotate_mb",
            self.log.rotate_mb,
            MIN_ROTATE_MB,
            MAX_ROTATE_MB,
        );
        v.within(
            "log.rotate_s",
            self.log.rotate_s,
            MIN_ROTATE_S,
            MAX_MISSION_S,
        );
    }

    fn check_rates(&self, v: &mut Checks) {
        v.require(
            self.sensors.stale_after_periods.is_finite()
                && (1.0..=MAX_PERIODS).contains(&self.sensors.stale_after_periods),
            "sensors.stale_after_periods",
            Num(self.sensors.stale_after_periods),
            format!("must be in [1, {MAX_PERIODS}] (a reading is at least one period old before the next arrives)"),
        );
        let w = &self.watchdog;
        v.require(
            w.nav_timeout_periods.is_finite() && (2.0..=MAX_PERIODS).contains(&w.nav_timeout_periods),
            "watchdog.nav_timeout_periods",
            Num(w.nav_timeout_periods),
            format!("must be in [2, {MAX_PERIODS}] (one late fix must not abort; a larger budget is no watchdog)"),
        );
        v.require(
            w.command_timeout_periods.is_finite() && (2.0..=MAX_PERIODS).contains(&w.command_timeout_periods),
            "watchdog.command_timeout_periods",
            Num(w.command_timeout_periods),
            format!("must be in [2, {MAX_PERIODS}] (one late command must not abort; a larger budget is no watchdog)"),
        );
        v.within("watchdog.startup_grace_s", w.startup_grace_s, 0.0, 600.0);
        v.require(
            w.sample_timeout_periods.is_finite() && (2.0..=MAX_PERIODS).contains(&w.sample_timeout_periods),
            "watchdog.sample_timeout_periods",
            Num(w.sample_timeout_periods),
            format!("must be in [2, {MAX_PERIODS}] (one late sample must not count; a larger budget is no watchdog)"),
        );
        v.within(
            "watchdog.instrument_timeout_s",
            w.instrument_timeout_s,
            1.0,
            600.0,
        );
        v.require(
            w.miss_budget_per_window <= MAX_MISSES_PER_WINDOW,
            "watchdog.miss_budget_per_window",
            w.miss_budget_per_window,
            format!("must be in [0, {MAX_MISSES_PER_WINDOW}]"),
        );
        if let Some(a) = w.abort_misses_per_window {
            v.require(
                a <= MAX_MISSES_PER_WINDOW,
                "watchdog.abort_misses_per_window",
                a,
                format!("must be in [1, {MAX_MISSES_PER_WINDOW}]"),
            );
            v.require(
                a > w.miss_budget_per_window,
                "watchdog.abort_misses_per_window",
                a,
                format!(
                    "must be > watchdog.miss_budget_per_window ({})",
                    w.miss_budget_per_window
                ),
            );
        }
        let r = &self.rates;
        for (field, hz) in [
            ("rates.sample_hz", r.sample_hz),
            ("rates.nav_hz", r.nav_hz),
            ("rates.heading_hz", r.heading_hz),
            ("rates.fluorometer_hz", r.fluorometer_hz),
            ("rates.flow_hz", r.flow_hz),
        ] {
            v.within(field, hz, MIN_RATE_HZ, MAX_RATE_HZ);
        }
    }
}

/// Collects violations, in the order checked; each helper also rejects
/// non-finite numbers. Shared by every file format that validates this way
/// (the mission file here, the simulator's scenario files).
///
/// Every number a violation prints goes through [`Num`]: the value through
/// [`Shown`] (which a bare `f64` does not implement), the bounds of the
/// range helpers by construction. `format!("{}", 1e-300)` is 300 digits.
///
/// In recording mode ([`Checks::recording`]) it also keeps every
/// requirement it checks, met or not, as a [`Rule`]: validating a file in
/// that mode lists the ranges the code enforces (the mission file
/// reference is generated from it). The violations found are the same in
/// either mode.
#[derive(Default)]
pub struct Checks {
    pub out: Vec<Violation>,
    /// `Some` in recording mode: every requirement checked, in order.
    pub rules: Option<Vec<Rule>>,
}

/// One requirement a validation checks, as recorded in recording mode.
#[derive(Clone, Debug, PartialEq)]
pub struct Rule {
    /// The key (`map.max_range_m`), or the table (`start`) for a
    /// requirement on several keys.
    pub field: String,
    pub requirement: Requirement,
}

/// What a [`Rule`] requires.
#[derive(Clone, Debug, PartialEq)]
pub enum Requirement {
    /// A finite number from `lo` to `hi`; an open end excludes its bound.
    /// `why` says where a bound derived from another key comes from.
    Range {
        lo: f64,
        hi: f64,
        lo_open: bool,
        hi_open: bool,
        why: String,
    },
    /// Any other requirement, in the words of its refusal.
    Text(String),
}

impl fmt::Display for Requirement {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Requirement::Range {
                lo,
                hi,
                lo_open,
                hi_open,
                why,
            } => {
                let open = if *lo_open { '(' } else { '[' };
                let close = if *hi_open { ')' } else { ']' };
                let hi = if hi.is_infinite() {
                    "inf".to_string()
                } else {
                    Num(*hi).to_string()
                };
                write!(f, "{open}{}, {hi}{close}{why}", Num(*lo))
            }
            Requirement::Text(t) => f.write_str(t),
        }
    }
}

/// A value a violation may show: text, integers and [`Num`], never a bare
/// float (wrap it in [`Num`], so that 1e-300 prints as `1e-300`).
pub trait Shown: fmt::Display {}

impl Shown for Num {}
impl Shown for str {}
impl Shown for String {}
impl Shown for u8 {}
impl Shown for u16 {}
impl Shown for u32 {}
impl Shown for u64 {}
impl Shown for usize {}
impl<T: Shown + ?Sized> Shown for &T {}

impl Checks {
    /// A collector in recording mode: it keeps every rule it checks.
    pub fn recording() -> Checks {
        Checks {
            out: Vec::new(),
            rules: Some(Vec::new()),
        }
    }

    fn record(&mut self, field: &str, requirement: Requirement) {
        if let Some(rules) = &mut self.rules {
            rules.push(Rule {
                field: field.to_string(),
                requirement,
            });
        }
    }

    fn record_range(&mut self, field: &str, lo: f64, hi: f64, open: (bool, bool), why: &str) {
        self.record(
            field,
            Requirement::Range {
                lo,
                hi,
                lo_open: open.0,
                hi_open: open.1,
                why: why.to_string(),
            },
        );
    }

    /// Records `requirement` (recording mode) and reports a violation
    /// unless `ok`.
    pub fn require(
        &mut self,
        ok: bool,
        field: &str,
        value: impl Shown,
        requirement: impl Into<String>,
    ) {
        let requirement = requirement.into();
        self.record(field, Requirement::Text(requirement.clone()));
        self.fail_unless(ok, field, value, requirement);
    }

    /// A violation unless `ok`, recorded by the caller (or not at all).
    fn fail_unless(&mut self, ok: bool, field: &str, value: impl Shown, requirement: String) {
        if !ok {
            self.out.push(Violation {
                field: field.to_string(),
                value: value.to_string(),
                requirement,
            });
        }
    }

    /// Every number must be finite: not recorded as a rule of its own
    /// (the reference says it once for all keys).
    pub fn finite(&mut self, field: &str, x: f64) -> bool {
        self.fail_unless(
            x.is_finite(),
            field,
            Num(x),
            "must be a finite number".to_string(),
        );
        x.is_finite()
    }

    pub fn positive(&mut self, field: &str, x: f64) {
        self.record_range(field, 0.0, f64::INFINITY, (true, true), "");
        if self.finite(field, x) {
            self.fail_unless(x > 0.0, field, Num(x), "must be > 0".to_string());
        }
    }

    pub fn at_least(&mut self, field: &str, x: f64, lo: f64) {
        self.record_range(field, lo, f64::INFINITY, (false, true), "");
        if self.finite(field, x) {
            self.fail_unless(x >= lo, field, Num(x), format!("must be >= {}", Num(lo)));
        }
    }

    /// `x` in `[lo, hi]`.
    pub fn within(&mut self, field: &str, x: f64, lo: f64, hi: f64) {
        self.within_because(field, x, lo, hi, "");
    }

    /// `x` in `[lo, hi]`, the requirement followed by `why` (a bound
    /// derived from another key says which: `" (one period of
    /// rates.flow_hz)"`).
    pub fn within_because(&mut self, field: &str, x: f64, lo: f64, hi: f64, why: &str) {
        self.record_range(field, lo, hi, (false, false), why);
        if self.finite(field, x) && lo <= hi {
            self.fail_unless(
                (lo..=hi).contains(&x),
                field,
                Num(x),
                format!("must be in [{}, {}]{why}", Num(lo), Num(hi)),
            );
        }
    }

    /// `x` in `(lo, hi]`.
    pub fn in_open_closed(&mut self, field: &str, x: f64, lo: f64, hi: f64) {
        self.record_range(field, lo, hi, (true, false), "");
        if self.finite(field, x) {
            self.fail_unless(
                x > lo && x <= hi,
                field,
                Num(x),
                format!("must be in ({}, {}]", Num(lo), Num(hi)),
            );
        }
    }

    /// `x` in `[lo, hi)`.
    pub fn in_closed_open(&mut self, field: &str, x: f64, lo: f64, hi: f64) {
        self.record_range(field, lo, hi, (false, true), "");
        if self.finite(field, x) {
            self.fail_unless(
                x >= lo && x < hi,
                field,
                Num(x),
                format!("must be in [{}, {})", Num(lo), Num(hi)),
            );
        }
    }

    /// A compass direction or heading: `[0, 360)`, one spelling per
    /// direction (360 is 0), and never a number so large that reducing it
    /// modulo 360 would leave nothing of it (1e308 degrees).
    pub fn compass_deg(&mut self, field: &str, x: f64) {
        self.in_closed_open(field, x, 0.0, FULL_TURN_DEG);
    }

    /// `x` in `(lo, hi)`.
    pub fn open_interval(&mut self, field: &str, x: f64, lo: f64, hi: f64) {
        self.record_range(field, lo, hi, (true, true), "");
        if self.finite(field, x) {
            self.fail_unless(
                x > lo && x < hi,
                field,
                Num(x),
                format!("must be in ({}, {})", Num(lo), Num(hi)),
            );
        }
    }

    pub fn less(&mut self, field: &str, x: f64, other: &str, y: f64) {
        self.record(field, Requirement::Text(format!("must be < {other}")));
        let fx = self.finite(field, x);
        let fy = self.finite(other, y);
        if fx && fy {
            self.fail_unless(
                x < y,
                field,
                Num(x),
                format!("must be < {other} ({})", Num(y)),
            );
        }
    }
}

/// A number as a violation shows it: plainly, or in exponent form when it
/// is huge or tiny (`1e308`, not three hundred digits).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Num(pub f64);

impl fmt::Display for Num {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let x = self.0;
        if x.is_finite() && x != 0.0 && !(1e-6..1e15).contains(&x.abs()) {
            write!(f, "{x:e}")
        } else {
            write!(f, "{x}")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) const MINIMAL: &str = cpt_testkit::MINIMAL_MISSION;

    fn parse(text: &str) -> Result<MissionConfig, ConfigError> {
        MissionConfig::from_toml_str(text, Path::new("test.toml"))
    }

    fn violations(text: &str) -> Vec<String> {
        match parse(text) {
            Err(ConfigError::Invalid { violations, .. }) => {
                violations.iter().map(|v| v.to_string()).collect()
            }
            other => panic!("expected violations, got {other:?}"),
        }
    }

    #[test]
    fn recording_mode_lists_every_range_checked_and_finds_the_same_violations() {
        let mut cfg = parse(MINIMAL).unwrap();
        let rules = cfg.checked_rules();
        assert!(rules.contains(&Rule {
            field: "mission.time_limit_s".into(),
            requirement: Requirement::Range {
                lo: MIN_MISSION_S,
                hi: MAX_MISSION_S,
                lo_open: false,
                hi_open: false,
                why: String::new(),
            },
        }));
        assert!(
            rules.iter().any(|r| r.field == "reacquire.n_re"
                && r.requirement == Requirement::Text("must be in [1, 1000]".into())),
            "a met requirement is recorded too"
        );
        cfg.mission.time_limit_s = 1.0;
        cfg.reacquire.n_re = 0;
        let mut recording = Checks::recording();
        cfg.check_all(&mut recording);
        assert_eq!(recording.out, cfg.validate());
        assert_eq!(recording.out.len(), 2);
        assert!(
            Checks::default().rules.is_none(),
            "validation records nothing"
        );
    }

    #[test]
    fn minimal_file_takes_the_paper_defaults() {
        let cfg = parse(MINIMAL).unwrap();
        assert_eq!(cfg.find.upflow_offset_deg, 125.0);
        assert_eq!(cfg.find.downflow_offset_deg, 60.0);
        assert_eq!(cfg.declaration.along_flow_spread_m, 4.0);
        assert_eq!(cfg.declaration.points_compared, 3);
        assert_eq!(cfg.cage.abort_outside_m, 30.0);
        assert!(cfg.flyby.is_none(), "an absent [flyby] disables Fly-By");
    }

    #[test]
    fn validator_names_field_value_and_requirement() {
        let cases: &[(&str, &str, &str)] = &[
            (
                "x_min_m = -150.0",
                "x_min_m = 200.0",
                "oparea.x_min_m (200) must be < oparea.x_max_m (150)",
            ),
            (
                "threshold = 1.0",
                "threshold = -2.0",
                "detection.threshold (-2) must be in [0.000001, 1000000000000]",
            ),
            (
                "threshold = 1.0",
                "threshold = nan",
                "detection.threshold (NaN) must be a finite number",
            ),
            (
                "[start]\nx_m = 120.0",
                "[start]\nx_m = 400.0",
                "start (400, -30) must lie inside the OpArea (the search starts there)",
            ),
            (
                "lat_deg = 32.98083",
                "lat_deg = 91.0",
                "origin.lat_deg (91) must be in [-85, 85]",
            ),
            (
                "x_max_m = 150.0",
                "x_max_m = 1e308",
                "oparea.x_max_m (1e308) must be in [-100000, 100000]",
            ),
            (
                "y_m = -60.0",
                "y_m = -90.0",
                "home (0, -90) is 40.0 m outside the OpArea: must be within cage.abort_outside_m (30) or the return home aborts",
            ),
        ];
        cpt_testkit::assert_each_edit_is_refused(MINIMAL, cases, violations);
    }

    /// The longest run of digits in `s`: a number printed in full (1e-300
    /// as 0.000…) is hundreds long, one through [`Num`] at most 17.
    fn longest_digit_run(s: &str) -> usize {
        s.split(|c: char| !c.is_ascii_digit())
            .map(str::len)
            .max()
            .unwrap_or(0)
    }

    /// Each key outside its physical range is refused, the message naming
    /// the key, the value (short) and the range. Sections the fixture does
    /// not have are appended; keys it has are edited in place.
    #[test]
    fn every_key_outside_its_physical_range_is_refused_with_the_range() {
        let appended: &[(&str, &str)] = &[
            (
                "[mission]\ntime_limit_s = 1e-300",
                "mission.time_limit_s (1e-300) must be in [60, 864000]",
            ),
            (
                "[mission]\ntime_limit_s = 59.0",
                "mission.time_limit_s (59) must be in [60, 864000]",
            ),
            (
                "[mission]\ntime_limit_s = 864001.0",
                "mission.time_limit_s (864001) must be in [60, 864000]",
            ),
            (
                "[vehicle]\nspeed_mps = 1e-300",
                "vehicle.speed_mps (1e-300) must be in [0.1, 5]",
            ),
            (
                "[vehicle]\nspeed_mps = 6.0\nmax_speed_mps = 7.0",
                "vehicle.speed_mps (6) must be in [0.1, 5]",
            ),
            (
                "[vehicle]\nspeed_mps = 2.0\nmax_speed_mps = 1.8",
                "vehicle.speed_mps (2) must be in [vehicle.min_speed_mps, vehicle.max_speed_mps] ([0, 1.8]): every command is checked against them",
            ),
            (
                "[vehicle]\nmax_speed_mps = 1e-300",
                "vehicle.max_speed_mps (1e-300) must be in [0.1, 5]",
            ),
            (
                "[vehicle]\nmax_speed_mps = 5.5",
                "vehicle.max_speed_mps (5.5) must be in [0.1, 5]",
            ),
            (
                "[vehicle]\nmin_speed_mps = -1e-300",
                "vehicle.min_speed_mps (-1e-300) must be in [0, 5]",
            ),
            (
                "[vehicle]\nmax_turn_rate_dps = 1e-300",
                "vehicle.max_turn_rate_dps (1e-300) must be in [0.5, 45]",
            ),
            (
                "[vehicle]\nmax_turn_rate_dps = 90.0",
                "vehicle.max_turn_rate_dps (90) must be in [0.5, 45]",
            ),
            (
                "[flow]\nmax_age_s = 1e-300",
                "flow.max_age_s (1e-300) must be in [1, 3600] (at least one period of rates.flow_hz)",
            ),
            (
                "[track]\nlambda_s = 1e-300",
                "track.lambda_s (1e-300) must be in [0.1, 3600] (at least one period of rates.sample_hz)",
            ),
            (
                "[reacquire]\ncapture_radius_m = 1e-300",
                "reacquire.capture_radius_m (1e-300) must be in [0.1, 10000]",
            ),
            (
                "[reacquire]\nd_leaf_m = 1e-300",
                "reacquire.d_leaf_m (1e-300) must be in [0.1, 10000]",
            ),
            (
                "[declaration]\nalong_flow_spread_m = 1e-300",
                "declaration.along_flow_spread_m (1e-300) must be in [0.1, 10000]",
            ),
            (
                "[declaration]\nmax_heading_off_upflow_deg = 0.5",
                "declaration.max_heading_off_upflow_deg (0.5) must be in [1, 180)",
            ),
            (
                "[declaration]\nmax_heading_off_upflow_deg = 180.0",
                "declaration.max_heading_off_upflow_deg (180) must be in [1, 180)",
            ),
            (
                "[cage]\nabort_outside_m = 1e-300",
                "cage.abort_outside_m (1e-300) must be in [0.1, 10000]",
            ),
            (
                "[flyby]\noffset_m = 0.0\nleg_length_m = 1e-300\npattern = \"along\"",
                "flyby.leg_length_m (1e-300) must be in [0.1, 10000]",
            ),
            (
                "[flyby]\noffset_m = 0.0\nleg_length_m = 60.0\npattern = \"along\"\nswath_half_width_m = 1e-300",
                "flyby.swath_half_width_m (1e-300) must be in [0.1, 10000]",
            ),
            (
                "[map]\ncell_m = 1e-300",
                "map.cell_m (1e-300) must be in [0.1, 1000]",
            ),
            (
                "[map]\nnear_width_m = 0.05",
                "map.near_width_m (0.05) must be in [0.1, 1000]",
            ),
            (
                "[map]\nregion_tempering = 1e-300",
                "map.region_tempering (1e-300) must be in [0.1, 4]",
            ),
            (
                "[map]\n[verify]\naltitude_m = 1.0\nmin_altitude_m = 0.8\nregion_m2 = 1e-300",
                "verify.region_m2 (1e-300) must be in [1, 1000000000]",
            ),
            (
                "[watchdog]\nmiss_budget_per_window = 10001",
                "watchdog.miss_budget_per_window (10001) must be in [0, 10000]",
            ),
            (
                "[watchdog]\nabort_misses_per_window = 10001",
                "watchdog.abort_misses_per_window (10001) must be in [1, 10000]",
            ),
        ];
        // A cell of 1e-150 m gives 1e304 cells: the count is short too.
        let got = violations(&format!("{MINIMAL}\n[map]\ncell_m = 1e-150\n"));
        assert!(
            got.iter().all(|g| longest_digit_run(g) <= 17) && got.len() == 2,
            "{got:?}"
        );
        for &(section, want) in appended {
            let got = violations(&format!("{MINIMAL}\n{section}\n"));
            assert!(
                got.iter().any(|g| g == want),
                "{section:?}: want {want:?}, got {got:?}"
            );
            for g in &got {
                assert!(
                    longest_digit_run(g) <= 17,
                    "{section:?}: long number in {g:?}"
                );
            }
        }
        let edited: &[(&str, &str, &str)] = &[
            (
                "lat_deg = 32.98083",
                "lat_deg = 90.0",
                "origin.lat_deg (90) must be in [-85, 85]",
            ),
            (
                "lat_deg = 32.98083",
                "lat_deg = -85.5",
                "origin.lat_deg (-85.5) must be in [-85, 85]",
            ),
            (
                "threshold = 1.0",
                "threshold = 1e-300",
                "detection.threshold (1e-300) must be in [0.000001, 1000000000000]",
            ),
            (
                "x_min_m = -150.0",
                "x_min_m = 145.0",
                "oparea.x_max_m (150) must be at least 10 m more than oparea.x_min_m (145): no search pattern fits a narrower OpArea",
            ),
            (
                "y_max_m = 50.0",
                "y_max_m = -49.9999",
                "oparea.y_max_m (-49.9999) must be at least 10 m more than oparea.y_min_m (-50): no search pattern fits a narrower OpArea",
            ),
            (
                "flow_hz = 1.0",
                "flow_hz = 0.02",
                "flow.max_age_s (30) must be in [50, 3600] (at least one period of rates.flow_hz)",
            ),
        ];
        cpt_testkit::assert_each_edit_is_refused(MINIMAL, edited, violations);
    }

    /// The ends of every range above are themselves accepted.
    #[test]
    fn the_ends_of_every_physical_range_are_accepted() {
        let appended = [
            "[mission]\ntime_limit_s = 60.0",
            "[mission]\ntime_limit_s = 864000.0",
            "[vehicle]\nspeed_mps = 0.1",
            "[vehicle]\nspeed_mps = 5.0\nmax_speed_mps = 5.0\nmax_turn_rate_dps = 45.0",
            "[vehicle]\nspeed_mps = 0.1\nmin_speed_mps = 0.0\nmax_speed_mps = 0.1000001",
            "[vehicle]\nspeed_mps = 0.1\nmax_turn_rate_dps = 0.5\n[reacquire]\nd_leaf_m = 23.0",
            "[flow]\nmax_age_s = 1.0",
            "[flow]\nmax_age_s = 3600.0",
            "[track]\nlambda_s = 0.1",
            "[reacquire]\ncapture_radius_m = 0.1",
            "[declaration]\nalong_flow_spread_m = 0.1\nmax_heading_off_upflow_deg = 1.0",
            "[declaration]\nmax_heading_off_upflow_deg = 179.999",
            "[flyby]\noffset_m = 0.0\nleg_length_m = 0.1\npattern = \"along\"\nswath_half_width_m = 0.1",
            "[map]\nnear_width_m = 0.1\nregion_tempering = 0.1",
            "[map]\nregion_tempering = 4.0",
            "[map]\n[verify]\naltitude_m = 1.0\nmin_altitude_m = 0.8\nregion_m2 = 1.0",
            "[watchdog]\nmiss_budget_per_window = 9999\nabort_misses_per_window = 10000",
        ];
        for section in appended {
            let text = format!("{MINIMAL}\n{section}\n");
            if let Err(e) = parse(&text) {
                panic!("{section:?}: {e}");
            }
        }
        let edits: &[&[(&str, &str)]] = &[
            &[("lat_deg = 32.98083", "lat_deg = 85.0")],
            &[("lat_deg = 32.98083", "lat_deg = -85.0")],
            &[("threshold = 1.0", "threshold = 0.000001")],
            &[("threshold = 1.0", "threshold = 1e12")],
            &[("flow_hz = 1.0", "flow_hz = 0.04")],
            &[("sample_hz = 10.0", "sample_hz = 0.1")],
            // The cage 0.1 m outside, home on the OpArea's edge.
            &[("y_m = -60.0", "y_m = -50.0")],
            // A 10 m x 10 m OpArea around the start, home on its edge.
            &[
                ("x_min_m = -150.0", "x_min_m = 110.0"),
                ("x_max_m = 150.0", "x_max_m = 120.0"),
                ("y_min_m = -50.0", "y_min_m = -35.0"),
                ("y_max_m = 50.0", "y_max_m = -25.0"),
                ("x_m = 0.0\ny_m = -60.0", "x_m = 115.0\ny_m = -35.0"),
            ],
        ];
        let tails = [
            "",
            "[cage]\nabort_outside_m = 0.1\n",
            "[find]\nboundary_margin_m = 0.0\n",
        ];
        for (i, edit) in edits.iter().enumerate() {
            let mut text = MINIMAL.to_string();
            for (from, to) in *edit {
                assert!(text.contains(from), "fixture lacks {from:?}");
                text = text.replacen(from, to, 1);
            }
            let tail = match i {
                6 => tails[1],
                7 => tails[2],
                _ => tails[0],
            };
            if let Err(e) = parse(&format!("{text}\n{tail}")) {
                panic!("{edit:?}: {e}");
            }
        }
    }

    /// An error about a tiny or huge value prints it short, however the
    /// requirement is checked (a range, a cell count, a bound derived from
    /// another key).
    #[test]
    fn an_error_for_a_tiny_cell_prints_it_short() {
        let err = parse(&format!("{MINIMAL}\n[map]\ncell_m = 1e-300\n"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("map.cell_m (1e-300)"), "{err}");
        assert!(longest_digit_run(&err) <= 17, "{err}");
        assert_eq!(Num(1e-300).to_string(), "1e-300");
        assert_eq!(Num(1e308).to_string(), "1e308");
        assert_eq!(Num(0.1).to_string(), "0.1");
        assert_eq!(Num(-2.0).to_string(), "-2");
    }

    /// Every shipped mission file (config/*.toml) validates.
    #[test]
    fn every_shipped_mission_file_validates() {
        let dir = cpt_testkit::config_dir();
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                MissionConfig::load(&path).unwrap_or_else(|e| panic!("{e}"));
                n += 1;
            }
        }
        assert!(n >= 4, "only {n} mission files in {}", dir.display());
    }

    /// `[interface]`: a scale factor that rounds every reading to nothing
    /// is refused with its range (the shipped vehicle file, edited).
    #[test]
    fn a_tiny_fluorometer_scale_factor_is_refused_with_its_range() {
        let path = cpt_testkit::config_dir().join("vehicle.toml");
        let text = read_config_text(&path, FileKind::Mission).unwrap();
        let cases: &[(&str, &str, &str)] = &[
            (
                "scale_factor = 0.001",
                "scale_factor = 1e-300",
                "interface.fluorometer.scale_factor (1e-300) must be in [-1000000, -0.000001] or [0.000001, 1000000] (units per count, from the calibration sheet; 0 would make every reading 0)",
            ),
            (
                "scale_factor = 0.001",
                "scale_factor = 0.0",
                "interface.fluorometer.scale_factor (0) must be in [-1000000, -0.000001] or [0.000001, 1000000] (units per count, from the calibration sheet; 0 would make every reading 0)",
            ),
        ];
        cpt_testkit::assert_each_edit_is_refused(&text, cases, violations);
        assert!(parse(&text.replace("scale_factor = 0.001", "scale_factor = -1e6")).is_ok());
        assert!(parse(&text.replace("scale_factor = 0.001", "scale_factor = 1e-6")).is_ok());
    }

    #[test]
    fn every_violation_is_reported_at_once() {
        let text = format!(
            "{MINIMAL}\n[track]\nlambda_s = 0.0\nbeta_end_deg = 120.0\n[reacquire]\nd_leaf_m = 10.0\nn_re = 0\n"
        );
        let got = violations(&text);
        let fields: Vec<&str> = got.iter().map(|s| s.split(' ').next().unwrap()).collect();
        for f in [
            "track.lambda_s",
            "track.beta_end_deg",
            "reacquire.d_leaf_m",
            "reacquire.n_re",
        ] {
            assert!(fields.contains(&f), "{f} missing from {got:?}");
        }
    }

    #[test]
    fn reacquire_s_pattern_and_transects_are_checked_by_name() {
        let text =
            format!("{MINIMAL}\n[reacquire]\npattern = \"information\"\ntransect_half_m = 0.0\n");
        let got = violations(&text);
        assert!(
            got.iter()
                .any(|v| v.starts_with("reacquire.transect_half_m (0) must be in")),
            "{got:?}"
        );
        let text = format!("{MINIMAL}\n[reacquire]\npattern = \"spiral\"\n");
        match parse(&text) {
            Err(e) => {
                let e = e.to_string();
                assert!(e.contains("spiral") && e.contains("information"), "{e}");
            }
            Ok(_) => panic!("an unknown pattern parsed"),
        }
    }

    #[test]
    fn a_verification_needs_a_map_and_an_altitude_above_its_floor() {
        let verify = "[verify]\naltitude_m = 0.5\nmin_altitude_m = 0.8\n";
        let got = violations(&format!("{MINIMAL}\n{verify}"));
        assert!(
            got.iter()
                .any(|g| g.starts_with("verify ([verify]) needs a [map] section")),
            "{got:?}"
        );
        assert!(
            got.iter().any(
                |g| g == "verify.altitude_m (0.5) must be at least verify.min_altitude_m (0.8)"
            ),
            "{got:?}"
        );
        let ok = parse(&format!(
            "{MINIMAL}\n[map]\n[verify]\naltitude_m = 1.0\nmin_altitude_m = 0.8\n"
        ))
        .unwrap();
        assert_eq!(ok.verify.map(|v| v.region_m2), Some(2000.0));
    }

    #[test]
    fn leaf_smaller_than_the_turn_circle_is_rejected_as_unflyable() {
        let got = violations(&format!("{MINIMAL}\n[reacquire]\nd_leaf_m = 20.0\n"));
        assert!(
            got.iter().any(|g| g
                .starts_with("reacquire.d_leaf_m (20) must be >= twice the turn radius (34.4 m")),
            "{got:?}"
        );
    }

    #[test]
    fn a_negative_point_after_loss_is_rejected_by_name() {
        let got = violations(&format!(
            "{MINIMAL}\n[declaration]\npoint_after_loss_s = -1.0\n"
        ));
        assert!(
            got.iter()
                .any(|g| g == "declaration.point_after_loss_s (-1) must be in [0, 3600]"),
            "{got:?}"
        );
    }

    #[test]
    fn unknown_keys_are_rejected_with_line_and_column() {
        let err = parse(&format!("{MINIMAL}\n[find]\nupflow_offset = 125.0\n")).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("unknown field `upflow_offset`"), "{msg}");
        // The fixture, a blank line, the [find] header, then the key.
        let line = MINIMAL.lines().count() + 3;
        assert!(msg.contains(&format!("line {line}")), "{msg}");
        assert!(msg.contains("column 1"), "{msg}");
    }

    #[test]
    fn syntax_errors_carry_line_and_column() {
        let err = parse("[origin]\nlat_deg = = 3\n").unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, ConfigError::Syntax { .. }));
        assert!(msg.contains("line 2") && msg.contains("column"), "{msg}");
    }

    #[test]
    fn missing_required_section_is_named() {
        let err = parse(&MINIMAL.replace("[detection]\nthreshold = 1.0\n", "")).unwrap_err();
        assert!(err.to_string().contains("detection"), "{err}");
    }

    #[test]
    fn empty_text_is_an_error_not_a_panic() {
        assert!(parse("").is_err());
        assert!(parse("\u{0}\u{1}\u{2}").is_err());
    }

    #[test]
    fn flyby_pattern_is_a_closed_set() {
        let ok = format!("{MINIMAL}\n[flyby]\noffset_m = 10.0\nleg_length_m = 60.0\npattern = \"along_and_across\"\n");
        assert_eq!(
            parse(&ok).unwrap().flyby.unwrap().pattern,
            FlyByPattern::AlongAndAcross
        );
        let bad = ok.replace("along_and_across", "zigzag");
        let msg = parse(&bad).unwrap_err().to_string();
        assert!(msg.contains("zigzag") && msg.contains("along"), "{msg}");
    }

    #[test]
    fn distance_outside_is_zero_inside_and_euclidean_at_corners() {
        let a = OpArea {
            x_min_m: 0.0,
            x_max_m: 10.0,
            y_min_m: 0.0,
            y_max_m: 10.0,
        };
        assert_eq!(a.distance_outside_m(5.0, 5.0), 0.0);
        assert_eq!(a.distance_outside_m(-3.0, 5.0), 3.0);
        assert_eq!(a.distance_outside_m(13.0, 14.0), 5.0);
    }
}
