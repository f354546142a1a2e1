//! Per-seed geometry: a scenario's `[campaign]` ranges, drawn once per
//! mission seed into a concrete scenario.
//!
//! Contract:
//! * [`Scenario::for_seed`] is a pure function of the scenario and the
//!   seed: the draws come from their own random stream
//!   ([`Stream::Campaign`]), so they never shift the plume, the flow noise
//!   or an instrument, and `cpt sim --seed N` flies mission N of a
//!   `cpt bench` campaign exactly.
//! * The result has no `[campaign]` left: drawing again returns it
//!   unchanged, so every consumer (the world, the evaluator, the logs) may
//!   call it without caring whether someone already did.
//! * A range is `[min, max]` with `min <= max` (equal bounds fix the
//!   value); the draw is uniform on it. Validation (in [`crate::scenario`])
//!   keeps every draw valid: sources inside the simulated domain, starts
//!   inside the OpArea.
//! * [`Geometry`] is what was drawn (or fixed), for `runs.csv`.

use serde::{Deserialize, Serialize};

use cpt_protocol::angle::wrap_deg_360;
use cpt_protocol::config::{Checks, MissionConfig, Num, OpArea, FULL_TURN_DEG};

use crate::rng::{Rng, Stream};
use crate::scenario::{
    Scenario, SourceSpec, StartSpec, MAX_ALTITUDE_M, MAX_FLOW_SPEED_MPS, MAX_RELEASE_RATIO,
    MIN_FLOW_SPEED_MPS, MIN_RELEASE_RATIO,
};

/// `[min, max]`.
pub type Range = [f64; 2];

/// The `[campaign]` section: which quantities vary from seed to seed.
/// Absent keys keep the scenario's value.
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct CampaignSpec {
    /// Mean flow speed, m/s.
    pub flow_speed_mps: Option<Range>,
    /// Compass intervals the mean flow goes toward; one is chosen with
    /// probability proportional to its width, then a direction uniformly
    /// in it (so `[[129, 150], [320, 340]]` is "south-east or north-west").
    pub flow_direction_deg: Option<Vec<Range>>,
    /// The source's east coordinate, `[min, max]`; every draw inside the simulated domain.
    pub source_x_m: Option<Range>,
    /// The source's north coordinate, `[min, max]`; every draw inside the simulated domain.
    pub source_y_m: Option<Range>,
    /// Only geometries whose plume runs at least this far inside the
    /// OpArea, from the source along the mean flow to the OpArea's edge:
    /// the direction and the source are drawn again (up to
    /// `MAX_GEOMETRY_DRAWS` times, keeping the longest) until it does.
    /// Absent = any.
    pub min_plume_in_oparea_m: Option<f64>,
    /// The start's east coordinate, `[min, max]`; every draw inside the OpArea.
    pub start_x_m: Option<Range>,
    /// The start's north coordinate, `[min, max]`; every draw inside the OpArea.
    pub start_y_m: Option<Range>,
    /// Compass degrees.
    pub start_heading_deg: Option<Range>,
    /// The vehicle's altitude above the bed (the fluorometer's height).
    pub altitude_m: Option<Range>,
    /// Probability that a mission flies over the sloping bottom of
    /// `[vehicle.altitude_bias]` (which must then be given); the others fly
    /// over a flat bottom.
    pub altitude_bias_probability: Option<f64>,
    /// Scale the turbulence with the drawn flow speed, as the shipped
    /// scenario set does (K = U × length): σ_v² and σ_z² and the flow
    /// diffusivity in proportion to U, the release rate too (a constant
    /// number of filaments per metre of plume), so the plume's shape in
    /// metres stays that of the scenario's own `flow.mean_speed_mps`.
    #[serde(default = "yes")]
    pub scale_with_flow: bool,
    /// How many sources the OpArea holds, `[min, max]` (whole numbers,
    /// inclusive, 1 to `cpt_protocol::MAX_SOURCES`), drawn uniformly. The
    /// first is the source above (its draw unchanged); each further one is
    /// drawn from `source_x_m` and `source_y_m` (which must be given) until
    /// its plume, too, runs `min_plume_in_oparea_m` inside the OpArea and
    /// it lies `min_source_separation_m` from every other (up to
    /// `MAX_GEOMETRY_DRAWS` times, keeping the draw that came closest).
    /// Plumes may overlap: a source may lie upflow of another. Absent = the
    /// scenario's own sources (`plume.more_sources`).
    pub source_count: Option<[u32; 2]>,
    /// The least distance between any two sources, m. Absent = any.
    pub min_source_separation_m: Option<f64>,
    /// Each source's release relative to the scenario's
    /// (`plume.q_per_filament`), `[lo, hi]` in [0.01, 100], drawn
    /// log-uniformly, the first source's too (its ratio scales
    /// `q_per_filament`, the further ones' `plume.more_sources.release_ratio`
    /// are relative to it). Absent = 1.
    pub release_rate_ratio: Option<Range>,
}

fn yes() -> bool {
    true
}

/// The geometry one mission flew (drawn or fixed).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct Geometry {
    pub flow_speed_mps: f64,
    pub flow_direction_deg: f64,
    pub source_x_m: f64,
    pub source_y_m: f64,
    pub start_x_m: f64,
    pub start_y_m: f64,
    pub start_heading_deg: f64,
    pub altitude_m: f64,
    pub altitude_bias: bool,
    /// The number of sources (`source_x_m`, `source_y_m` are the first's).
    #[serde(default = "one")]
    pub source_count: usize,
}

fn one() -> usize {
    1
}

impl Geometry {
    /// The geometry of a concrete scenario flown with `mission`.
    pub fn of(s: &Scenario, mission: &MissionConfig) -> Geometry {
        let (sx, sy, sh) = match &s.start {
            Some(st) => (st.x_m, st.y_m, st.heading_deg.unwrap_or(0.0)),
            None => (mission.start.x_m, mission.start.y_m, 0.0),
        };
        Geometry {
            flow_speed_mps: s.flow.mean_speed_mps,
            flow_direction_deg: s.flow.direction_deg,
            source_x_m: s.plume.source_x_m,
            source_y_m: s.plume.source_y_m,
            start_x_m: sx,
            start_y_m: sy,
            start_heading_deg: sh,
            altitude_m: s.vehicle.altitude_m,
            altitude_bias: s.vehicle.altitude_bias.is_some(),
            source_count: s.plume.source_count(),
        }
    }
}

fn draw(rng: &mut Rng, r: Range) -> f64 {
    r[0] + (r[1] - r[0]) * rng.uniform()
}

/// Most draws of direction and source for `min_plume_in_oparea_m`.
pub const MAX_GEOMETRY_DRAWS: usize = 1000;

/// A direction from a set of compass intervals: an interval with
/// probability proportional to its width (uniformly when all are points),
/// then uniformly in it.
fn draw_direction(rng: &mut Rng, set: &[Range], fallback: f64) -> f64 {
    let total: f64 = set.iter().map(|r| r[1] - r[0]).sum();
    let u = rng.uniform();
    if set.is_empty() {
        return fallback;
    }
    if total <= 0.0 {
        let i = ((u * set.len() as f64) as usize).min(set.len() - 1);
        return wrap_deg_360(set[i][0]);
    }
    let mut pick = u * total;
    for r in set {
        let w = r[1] - r[0];
        if pick <= w {
            return wrap_deg_360(r[0] + pick);
        }
        pick -= w;
    }
    wrap_deg_360(set[set.len() - 1][1])
}

/// Distance from `(x, y)` along the compass direction `dir_deg` to the
/// edge of `area` (0 when outside).
pub fn plume_inside_m(area: &OpArea, x: f64, y: f64, dir_deg: f64) -> f64 {
    if !area.contains(x, y) {
        return 0.0;
    }
    let u = (dir_deg.to_radians().sin(), dir_deg.to_radians().cos());
    distance_to_edge(
        (x, y),
        u,
        [area.x_min_m, area.x_max_m],
        [area.y_min_m, area.y_max_m],
    )
}

/// Distance from `p` along the unit vector `u` (east, north) to the edge
/// of the box `x × y` (infinite along an axis `u` does not move on).
pub(crate) fn distance_to_edge(p: (f64, f64), u: (f64, f64), x: Range, y: Range) -> f64 {
    let along = |s: f64, u: f64, lo: f64, hi: f64| {
        if u > 1e-12 {
            (hi - s) / u
        } else if u < -1e-12 {
            (lo - s) / u
        } else {
            f64::INFINITY
        }
    };
    along(p.0, u.0, x[0], x[1]).min(along(p.1, u.1, y[0], y[1]))
}

impl Scenario {
    /// The concrete scenario of mission `seed`: every `[campaign]` range
    /// drawn, the section removed. Without a campaign, a copy.
    pub fn for_seed(&self, seed: u64, area: &OpArea) -> Scenario {
        let mut s = self.clone();
        let Some(c) = s.campaign.take() else {
            return s;
        };
        // Fixed order of draws; a key that is absent draws nothing, so
        // adding a range to a scenario changes only what it ranges over
        // and what is drawn after it.
        let mut rng = Rng::new(seed, Stream::Campaign);
        let u0 = s.flow.mean_speed_mps;
        if let Some(r) = c.flow_speed_mps {
            let u = draw(&mut rng, r);
            if c.scale_with_flow && u0 > 0.0 {
                let k = u / u0;
                s.plume.sigma_v_m_per_sqrt_s *= k.sqrt();
                s.plume.sigma_z_m_per_sqrt_s *= k.sqrt();
                s.plume.release_rate_hz *= k;
                s.flow.diffusivity_m2ps *= k;
                if let Some(m) = s.flow.meander.as_mut() {
                    // A fraction of U scales by itself; an absolute std
                    // scales here.
                    if let Some(sd) = m.corner_std_mps.as_mut() {
                        *sd *= k;
                    }
                }
            }
            s.flow.mean_speed_mps = u;
        }
        let base = (s.flow.direction_deg, s.plume.source_x_m, s.plume.source_y_m);
        let mut best: Option<((f64, f64, f64), f64)> = None;
        for _ in 0..MAX_GEOMETRY_DRAWS {
            let dir = match &c.flow_direction_deg {
                Some(set) => draw_direction(&mut rng, set, base.0),
                None => base.0,
            };
            let x = c.source_x_m.map_or(base.1, |r| draw(&mut rng, r));
            let y = c.source_y_m.map_or(base.2, |r| draw(&mut rng, r));
            let inside = plume_inside_m(area, x, y, dir);
            if best.is_none_or(|(_, l)| inside > l) {
                best = Some(((dir, x, y), inside));
            }
            if c.min_plume_in_oparea_m.is_none_or(|min| inside >= min) {
                best = Some(((dir, x, y), inside));
                break;
            }
        }
        if let Some(((dir, x, y), _)) = best {
            s.flow.direction_deg = dir;
            s.plume.source_x_m = x;
            s.plume.source_y_m = y;
        }
        if c.start_x_m.is_some() || c.start_y_m.is_some() || c.start_heading_deg.is_some() {
            let base = s.start.unwrap_or(StartSpec {
                x_m: f64::NAN,
                y_m: f64::NAN,
                heading_deg: None,
            });
            let x = c.start_x_m.map_or(base.x_m, |r| draw(&mut rng, r));
            let y = c.start_y_m.map_or(base.y_m, |r| draw(&mut rng, r));
            let h = c
                .start_heading_deg
                .map(|r| wrap_deg_360(draw(&mut rng, r)))
                .or(base.heading_deg);
            s.start = Some(StartSpec {
                x_m: x,
                y_m: y,
                heading_deg: h,
            });
        }
        if let Some(r) = c.altitude_m {
            s.vehicle.altitude_m = draw(&mut rng, r);
        }
        if let Some(p) = c.altitude_bias_probability {
            if rng.uniform() >= p {
                s.vehicle.altitude_bias = None;
            }
        }
        // Several sources: after every other draw, so a campaign without
        // `source_count` draws what it always drew.
        if let Some([lo, hi]) = c.source_count {
            let span = u64::from(hi.saturating_sub(lo)) + 1;
            let n = u64::from(lo) + ((rng.uniform() * span as f64) as u64).min(span - 1);
            s.plume.more_sources = draw_more_sources(&mut rng, &c, &s, area, n as usize);
            draw_release_ratios(&mut rng, &c, &mut s);
        }
        s
    }
}

/// The further sources of one mission (`n` in all with the first, which
/// `s` already holds): each position drawn until it satisfies
/// `min_plume_in_oparea_m` along the drawn flow and lies
/// `min_source_separation_m` from every source before it, keeping the
/// draw that came closest when none does; then its release ratio.
fn draw_more_sources(
    rng: &mut Rng,
    c: &CampaignSpec,
    s: &Scenario,
    area: &OpArea,
    n: usize,
) -> Vec<SourceSpec> {
    let dir = s.flow.direction_deg;
    let mut at: Vec<(f64, f64)> = vec![(s.plume.source_x_m, s.plume.source_y_m)];
    let mut out = Vec::with_capacity(n.saturating_sub(1));
    let base = (s.plume.source_x_m, s.plume.source_y_m);
    for _ in 1..n {
        // How far a draw falls short of the requirements, as the worse of
        // the two fractions met (1 = both met).
        let score = |x: f64, y: f64, at: &[(f64, f64)]| {
            let inside = plume_inside_m(area, x, y, dir);
            let gap = at
                .iter()
                .map(|&(ax, ay)| (x - ax).hypot(y - ay))
                .fold(f64::INFINITY, f64::min);
            let f_in = c
                .min_plume_in_oparea_m
                .filter(|&m| m > 0.0)
                .map_or(1.0, |m| (inside / m).min(1.0));
            let f_gap = c
                .min_source_separation_m
                .filter(|&m| m > 0.0)
                .map_or(1.0, |m| (gap / m).min(1.0));
            f_in.min(f_gap)
        };
        let mut best: Option<((f64, f64), f64)> = None;
        for _ in 0..MAX_GEOMETRY_DRAWS {
            let x = c.source_x_m.map_or(base.0, |r| draw(rng, r));
            let y = c.source_y_m.map_or(base.1, |r| draw(rng, r));
            let k = score(x, y, &at);
            if best.is_none_or(|(_, b)| k > b) {
                best = Some(((x, y), k));
            }
            if k >= 1.0 {
                break;
            }
        }
        let (x, y) = best.map_or(base, |(p, _)| p);
        at.push((x, y));
        out.push(SourceSpec {
            x_m: x,
            y_m: y,
            altitude_m: None,
            release_ratio: None,
        });
    }
    out
}

/// `release_rate_ratio`: each source's release relative to the scenario's,
/// drawn log-uniformly (as likely half as strong as twice as strong), the
/// first's too. The first source's is folded into `q_per_filament`, so
/// the further ones' ratios are relative to it.
fn draw_release_ratios(rng: &mut Rng, c: &CampaignSpec, s: &mut Scenario) {
    let Some([lo, hi]) = c.release_rate_ratio else {
        return;
    };
    let mut ratio = || (lo.ln() + (hi.ln() - lo.ln()) * rng.uniform()).exp();
    let first = ratio();
    s.plume.q_per_filament *= first;
    for m in &mut s.plume.more_sources {
        m.release_ratio = Some(ratio() / first);
    }
}

impl CampaignSpec {
    /// Requirements of the section on its own and against the scenario.
    pub(crate) fn check(&self, s: &Scenario, c: &mut Checks) {
        let range = |c: &mut Checks, name: &str, r: Option<Range>, lo: f64, hi: f64| {
            if let Some([a, b]) = r {
                c.within(&format!("campaign.{name}[0]"), a, lo, hi);
                c.within(&format!("campaign.{name}[1]"), b, lo, hi);
                c.require(
                    a <= b || !(a.is_finite() && b.is_finite()),
                    &format!("campaign.{name}"),
                    format!("[{}, {}]", Num(a), Num(b)),
                    "must be [min, max] with min <= max",
                );
            }
        };
        // An interval of compass directions: its ends within a turn either
        // side of north (so [350, 370] and [-10, 10] both say "within 10
        // degrees of north"), at most a full turn wide; each draw is
        // reduced into [0, 360).
        let directions = |c: &mut Checks, name: &str, r: Range| {
            range(c, name, Some(r), -FULL_TURN_DEG, FULL_TURN_DEG);
            let [a, b] = r;
            if a.is_finite() && b.is_finite() && a <= b {
                c.require(
                    b - a <= FULL_TURN_DEG,
                    &format!("campaign.{name}"),
                    format!("[{}, {}]", Num(a), Num(b)),
                    format!("must be at most a full turn ({FULL_TURN_DEG} degrees) wide"),
                );
            }
        };
        range(
            c,
            "flow_speed_mps",
            self.flow_speed_mps,
            MIN_FLOW_SPEED_MPS,
            MAX_FLOW_SPEED_MPS,
        );
        if let Some(set) = &self.flow_direction_deg {
            c.require(
                !set.is_empty(),
                "campaign.flow_direction_deg",
                "[]",
                "must list at least one [min, max] interval",
            );
            for (i, r) in set.iter().enumerate() {
                directions(c, &format!("flow_direction_deg[{i}]"), *r);
            }
        }
        let big = 1.0e6;
        range(c, "source_x_m", self.source_x_m, -big, big);
        range(c, "source_y_m", self.source_y_m, -big, big);
        range(c, "start_x_m", self.start_x_m, -big, big);
        range(c, "start_y_m", self.start_y_m, -big, big);
        if let Some(r) = self.start_heading_deg {
            directions(c, "start_heading_deg", r);
        }
        range(c, "altitude_m", self.altitude_m, 0.0, MAX_ALTITUDE_M);
        if let Some(l) = self.min_plume_in_oparea_m {
            c.within("campaign.min_plume_in_oparea_m", l, 0.0, 1.0e5);
        }
        if let Some(p) = self.altitude_bias_probability {
            c.within("campaign.altitude_bias_probability", p, 0.0, 1.0);
            c.require(
                s.vehicle.altitude_bias.is_some(),
                "campaign.altitude_bias_probability",
                Num(p),
                "needs a [vehicle.altitude_bias] section (the sloping bottom it switches on)",
            );
        }
        if let Some([a, b]) = self.start_heading_deg {
            let positioned =
                s.start.is_some() || (self.start_x_m.is_some() && self.start_y_m.is_some());
            c.require(
                positioned,
                "campaign.start_heading_deg",
                format!("[{}, {}]", Num(a), Num(b)),
                "needs campaign.start_x_m and campaign.start_y_m or a [start] section (the drawn start has no position otherwise)",
            );
        }
        self.check_sources(s, c);
        let needs_start =
            (self.start_x_m.is_some() != self.start_y_m.is_some()) && s.start.is_none();
        c.require(
            !needs_start,
            "campaign.start_x_m, campaign.start_y_m",
            "one of the two",
            "give both, or a [start] section for the one not ranged",
        );
    }

    /// The several-sources keys: a count in [1, MAX_SOURCES], positions to
    /// draw the further ones from, and the keys that need a count.
    fn check_sources(&self, s: &Scenario, c: &mut Checks) {
        let max = cpt_protocol::MAX_SOURCES as u32;
        if let Some([lo, hi]) = self.source_count {
            c.require(
                1 <= lo && lo <= hi && hi <= max,
                "campaign.source_count",
                format!("[{lo}, {hi}]"),
                format!(
                    "must be [min, max] with 1 <= min <= max <= {max} (cpt_protocol::MAX_SOURCES)"
                ),
            );
            if hi > 1 {
                c.require(
                    self.source_x_m.is_some() && self.source_y_m.is_some(),
                    "campaign.source_count",
                    format!("[{lo}, {hi}]"),
                    "needs campaign.source_x_m and campaign.source_y_m (the ranges the further sources are drawn from)",
                );
            }
            c.require(
                s.plume.more_sources.is_empty(),
                "campaign.source_count",
                format!("[{lo}, {hi}]"),
                format!(
                    "replaces the scenario's further sources: remove its {} [[plume.more_sources]]",
                    s.plume.more_sources.len()
                ),
            );
        }
        let needs_count = |c: &mut Checks, name: &str, value: String| {
            c.require(
                self.source_count.is_some(),
                &format!("campaign.{name}"),
                value,
                "needs campaign.source_count (the draw of further sources it applies to)",
            );
        };
        if let Some(d) = self.min_source_separation_m {
            c.within("campaign.min_source_separation_m", d, 0.0, 1.0e5);
            needs_count(c, "min_source_separation_m", Num(d).to_string());
        }
        if let Some([a, b]) = self.release_rate_ratio {
            let name = "campaign.release_rate_ratio";
            c.within(
                &format!("{name}[0]"),
                a,
                MIN_RELEASE_RATIO,
                MAX_RELEASE_RATIO,
            );
            c.within(
                &format!("{name}[1]"),
                b,
                MIN_RELEASE_RATIO,
                MAX_RELEASE_RATIO,
            );
            c.require(
                a <= b || !(a.is_finite() && b.is_finite()),
                name,
                format!("[{}, {}]", Num(a), Num(b)),
                "must be [min, max] with min <= max",
            );
            needs_count(c, "release_rate_ratio", format!("[{}, {}]", Num(a), Num(b)));
        }
    }

    /// The corners of the box every drawn source lies in, and of the box
    /// every drawn start lies in (the scenario's fixed value where a key
    /// is not ranged), for the checks against the mission.
    pub(crate) fn extremes(&self, s: &Scenario, mission: &MissionConfig) -> (Box2, Box2) {
        let p = &s.plume;
        let src = Box2 {
            x: self.source_x_m.unwrap_or([p.source_x_m; 2]),
            y: self.source_y_m.unwrap_or([p.source_y_m; 2]),
        };
        let (sx, sy) = s
            .start
            .map_or((mission.start.x_m, mission.start.y_m), |st| {
                (st.x_m, st.y_m)
            });
        let start = Box2 {
            x: self.start_x_m.unwrap_or([sx; 2]),
            y: self.start_y_m.unwrap_or([sy; 2]),
        };
        (src, start)
    }
}

/// An axis-aligned box `[x0, x1] × [y0, y1]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Box2 {
    pub x: Range,
    pub y: Range,
}

impl Box2 {
    pub fn corners(&self) -> [(f64, f64); 4] {
        [
            (self.x[0], self.y[0]),
            (self.x[0], self.y[1]),
            (self.x[1], self.y[0]),
            (self.x[1], self.y[1]),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn area() -> OpArea {
        OpArea {
            x_min_m: -150.0,
            x_max_m: 150.0,
            y_min_m: -50.0,
            y_max_m: 50.0,
        }
    }

    fn scenario(campaign: &str) -> Scenario {
        let text = format!(
            "[flow]\nmean_speed_mps = 0.05\ndirection_deg = 135.0\n\
             [plume]\nsource_x_m = -90.0\nsource_y_m = 30.0\nrelease_rate_hz = 0.25\n\
             q_per_filament = 14.0\nsigma_v_m_per_sqrt_s = 0.21\nsigma_z_m_per_sqrt_s = 0.05\n\
             [vehicle.altitude_bias]\noffshore_dir_deg = 240.0\nbottom_slope = 0.05\nlag_s = 20.0\n\
             [campaign]\n{campaign}"
        );
        Scenario::from_toml_str(&text, std::path::Path::new("test.toml"))
            .unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn draws_stay_in_their_ranges_and_repeat_for_a_seed() {
        let s = scenario(
            "flow_speed_mps = [0.03, 0.12]\nflow_direction_deg = [[129.0, 150.0], [320.0, 340.0]]\n\
             source_x_m = [-100.0, 100.0]\nsource_y_m = [-40.0, 40.0]\nstart_x_m = [-140.0, 140.0]\n\
             start_y_m = [-45.0, 45.0]\nstart_heading_deg = [0.0, 360.0]\naltitude_m = [1.5, 2.0]\n\
             altitude_bias_probability = 0.5\nmin_plume_in_oparea_m = 50.0\n",
        );
        let mut biased = 0;
        let mut se = 0;
        for seed in 1..=400 {
            let d = s.for_seed(seed, &area());
            assert!(d.campaign.is_none());
            assert_eq!(
                d,
                d.for_seed(seed + 1, &area()),
                "a concrete scenario draws nothing"
            );
            assert_eq!(
                d,
                s.for_seed(seed, &area()),
                "seed {seed} drew differently twice"
            );
            let f = &d.flow;
            assert!((0.03..=0.12).contains(&f.mean_speed_mps));
            let dir = f.direction_deg;
            assert!(
                (129.0..=150.0).contains(&dir) || (320.0..=340.0).contains(&dir),
                "{dir}"
            );
            se += usize::from(dir < 200.0);
            assert!((-100.0..=100.0).contains(&d.plume.source_x_m));
            let inside = plume_inside_m(&area(), d.plume.source_x_m, d.plume.source_y_m, dir);
            assert!(inside >= 50.0, "seed {seed}: {inside} m of plume inside");
            let st = d.start.unwrap();
            assert!((-45.0..=45.0).contains(&st.y_m));
            assert!((1.5..=2.0).contains(&d.vehicle.altitude_m));
            biased += usize::from(d.vehicle.altitude_bias.is_some());
            // Turbulence scaled with the flow: sigma_v^2 / U constant.
            let k = d.plume.sigma_v_m_per_sqrt_s.powi(2) / f.mean_speed_mps;
            assert!((k - 0.21f64.powi(2) / 0.05).abs() < 1e-9, "{k}");
        }
        // 21 of 41 degrees of width lie south-east; half the missions biased.
        assert!(
            (170..=240).contains(&se),
            "{se} of 400 toward the south-east"
        );
        assert!(
            (160..=240).contains(&biased),
            "{biased} of 400 with the bias"
        );
        assert_ne!(s.for_seed(1, &area()), s.for_seed(2, &area()));
    }

    #[test]
    fn several_sources_are_drawn_apart_in_their_ranges_and_repeat_for_a_seed() {
        let ranges = "flow_speed_mps = [0.03, 0.12]\nflow_direction_deg = [[129.0, 150.0]]\n\
             source_x_m = [-100.0, 100.0]\nsource_y_m = [-40.0, 40.0]\nmin_plume_in_oparea_m = 50.0\n";
        let one = scenario(ranges);
        let s = scenario(&format!(
            "{ranges}source_count = [1, 3]\nmin_source_separation_m = 40.0\n\
             release_rate_ratio = [0.5, 2.0]\n"
        ));
        let mut counts = [0usize; 4];
        for seed in 1..=300 {
            let d = s.for_seed(seed, &area());
            assert_eq!(
                d,
                s.for_seed(seed, &area()),
                "seed {seed} drew differently twice"
            );
            let o = one.for_seed(seed, &area());
            // The further sources are drawn after everything else.
            assert_eq!(d.flow, o.flow, "seed {seed}");
            assert_eq!(
                (d.plume.source_x_m, d.plume.source_y_m),
                (o.plume.source_x_m, o.plume.source_y_m),
                "seed {seed}"
            );
            let n = d.plume.source_count();
            assert!((1..=3).contains(&n), "seed {seed}: {n} sources");
            counts[n] += 1;
            let first = d.plume.q_per_filament / o.plume.q_per_filament;
            assert!(
                (0.5..=2.0).contains(&first),
                "seed {seed}: first ratio {first}"
            );
            let all: Vec<_> = d.plume.sources().collect();
            for (i, a) in all.iter().enumerate() {
                let ratio = a.release_ratio * first;
                assert!(
                    (0.5 - 1e-12..=2.0 + 1e-12).contains(&ratio),
                    "seed {seed}: ratio {ratio}"
                );
                let inside = plume_inside_m(&area(), a.x_m, a.y_m, d.flow.direction_deg);
                assert!(inside >= 50.0, "seed {seed} source {i}: {inside} m inside");
                for b in &all[..i] {
                    let gap = (a.x_m - b.x_m).hypot(a.y_m - b.y_m);
                    assert!(gap >= 40.0, "seed {seed}: sources {gap:.1} m apart");
                }
            }
        }
        for (n, k) in counts.iter().enumerate().skip(1) {
            assert!((70..=130).contains(k), "{k} of 300 draws with {n} sources");
        }
    }

    #[test]
    fn inverted_ranges_and_a_bias_without_a_bottom_are_refused() {
        let text = "[flow]\nmean_speed_mps = 0.05\ndirection_deg = 135.0\n\
             [plume]\nsource_x_m = -90.0\nsource_y_m = 30.0\nrelease_rate_hz = 0.25\n\
             q_per_filament = 14.0\nsigma_v_m_per_sqrt_s = 0.21\n\
             [campaign]\nflow_speed_mps = [0.12, 0.03]\naltitude_bias_probability = 0.5\n";
        let e = Scenario::from_toml_str(text, std::path::Path::new("c.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("campaign.flow_speed_mps") && e.contains("min <= max"),
            "{e}"
        );
        assert!(e.contains("campaign.altitude_bias_probability"), "{e}");
    }
}
