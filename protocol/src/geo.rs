//! Local frame and geodesy.
//!
//! The local frame is the east-north tangent plane at a configured geodetic
//! origin on the WGS-84 ellipsoid: x east, y north, metres. Conversions go
//! through Earth-centred Earth-fixed coordinates, so they are exact up to the
//! tangent-plane approximation itself (the plane departs from the ellipsoid
//! by d²/2R, about 8 m at 10 km, which moves a position horizontally by about
//! 1 cm there): well inside the 0.5 m over 10 km this frame promises.
//!
//! The paper reports positions in degrees and decimal minutes with the
//! hemisphere between them, `32N58.859 118W32.247` (Table 4);
//! [`format_dm`] and [`parse_dm`] read and write that form.

use std::fmt;

/// WGS-84 semi-major axis, metres.
pub const WGS84_A_M: f64 = 6_378_137.0;
/// WGS-84 flattening.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;

const E2: f64 = WGS84_F * (2.0 - WGS84_F);

/// A geodetic position in decimal degrees (north and east positive).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LatLon {
    pub lat_deg: f64,
    pub lon_deg: f64,
}

/// The local tangent-plane frame anchored at a geodetic origin.
#[derive(Clone, Copy, Debug)]
pub struct LocalFrame {
    origin: LatLon,
    origin_ecef: [f64; 3],
    // Rows of the ECEF -> ENU rotation (the up row is not needed: the frame
    // is horizontal).
    east: [f64; 3],
    north: [f64; 3],
}

fn geodetic_to_ecef(lat_deg: f64, lon_deg: f64, h_m: f64) -> [f64; 3] {
    let (sl, cl) = lat_deg.to_radians().sin_cos();
    let (so, co) = lon_deg.to_radians().sin_cos();
    let n = WGS84_A_M / (1.0 - E2 * sl * sl).sqrt();
    [
        (n + h_m) * cl * co,
        (n + h_m) * cl * so,
        (n * (1.0 - E2) + h_m) * sl,
    ]
}

/// ECEF to geodetic latitude/longitude (degrees); height is dropped.
/// Fixed-point iteration on latitude, converged to far below a millimetre
/// for points near the surface.
fn ecef_to_geodetic(p: [f64; 3]) -> LatLon {
    let [x, y, z] = p;
    let lon = y.atan2(x);
    let r = (x * x + y * y).sqrt();
    let mut lat = z.atan2(r * (1.0 - E2));
    for _ in 0..8 {
        let s = lat.sin();
        let n = WGS84_A_M / (1.0 - E2 * s * s).sqrt();
        let next = (z + E2 * n * s).atan2(r);
        if (next - lat).abs() < 1e-15 {
            lat = next;
            break;
        }
        lat = next;
    }
    LatLon {
        lat_deg: lat.to_degrees(),
        lon_deg: lon.to_degrees(),
    }
}

impl LocalFrame {
    pub fn new(origin: LatLon) -> LocalFrame {
        let (sl, cl) = origin.lat_deg.to_radians().sin_cos();
        let (so, co) = origin.lon_deg.to_radians().sin_cos();
        LocalFrame {
            origin,
            origin_ecef: geodetic_to_ecef(origin.lat_deg, origin.lon_deg, 0.0),
            east: [-so, co, 0.0],
            north: [-sl * co, -sl * so, cl],
        }
    }

    pub fn origin(&self) -> LatLon {
        self.origin
    }

    /// Local (x east, y north) metres of a geodetic position on the ellipsoid.
    pub fn to_local(&self, p: LatLon) -> (f64, f64) {
        let e = geodetic_to_ecef(p.lat_deg, p.lon_deg, 0.0);
        let d = [
            e[0] - self.origin_ecef[0],
            e[1] - self.origin_ecef[1],
            e[2] - self.origin_ecef[2],
        ];
        (dot(self.east, d), dot(self.north, d))
    }

    /// Geodetic position of the local point (x east, y north), projected
    /// onto the ellipsoid.
    pub fn to_geodetic(&self, x_m: f64, y_m: f64) -> LatLon {
        let mut p = self.origin_ecef;
        for (i, pi) in p.iter_mut().enumerate() {
            *pi += self.east[i] * x_m + self.north[i] * y_m;
        }
        ecef_to_geodetic(p)
    }
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Degrees-and-decimal-minutes text, the paper's form: `32N58.859 118W32.247`
/// (three decimals of a minute: about 1.9 m of latitude).
pub fn format_dm(p: LatLon) -> String {
    format!("{} {}", DmAxis::lat(p.lat_deg), DmAxis::lon(p.lon_deg))
}

struct DmAxis {
    value_deg: f64,
    positive: char,
    negative: char,
}

impl DmAxis {
    fn lat(v: f64) -> DmAxis {
        DmAxis {
            value_deg: v,
            positive: 'N',
            negative: 'S',
        }
    }
    fn lon(v: f64) -> DmAxis {
        DmAxis {
            value_deg: v,
            positive: 'E',
            negative: 'W',
        }
    }
}

impl fmt::Display for DmAxis {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let hemi = if self.value_deg < 0.0 {
            self.negative
        } else {
            self.positive
        };
        // Round once, in thousandths of a minute, so 58.9996' carries into
        // the next degree instead of printing "60.000".
        let milli_minutes = (self.value_deg.abs() * 60_000.0).round() as u64;
        let deg = milli_minutes / 60_000;
        let rem = milli_minutes % 60_000;
        write!(f, "{deg}{hemi}{:02}.{:03}", rem / 1000, rem % 1000)
    }
}

/// Why a degrees-and-decimal-minutes text was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DmParseError {
    #[error("expected two fields 'DDdMM.mmm DDDdMM.mmm' (d = N/S then E/W), got {0:?}")]
    Shape(String),
    #[error("{field:?}: {why}")]
    Field { field: String, why: &'static str },
}

/// Parse the paper's form, e.g. `32N58.859 118W32.247`. Latitude first with
/// N or S, longitude second with E or W; minutes in `[0, 60)`.
pub fn parse_dm(text: &str) -> Result<LatLon, DmParseError> {
    let mut parts = text.split_whitespace();
    let (Some(a), Some(b), None) = (parts.next(), parts.next(), parts.next()) else {
        return Err(DmParseError::Shape(text.to_string()));
    };
    Ok(LatLon {
        lat_deg: parse_dm_axis(a, ('N', 'S'), 90.0)?,
        lon_deg: parse_dm_axis(b, ('E', 'W'), 180.0)?,
    })
}

fn parse_dm_axis(field: &str, hemis: (char, char), limit_deg: f64) -> Result<f64, DmParseError> {
    let bad = |why| DmParseError::Field {
        field: field.to_string(),
        why,
    };
    let upper = field.to_ascii_uppercase();
    let Some((pos, hemi)) = upper
        .char_indices()
        .find(|(_, c)| *c == hemis.0 || *c == hemis.1)
    else {
        return Err(bad("missing hemisphere letter"));
    };
    let (deg_text, min_text) = (&upper[..pos], &upper[pos + 1..]);
    if deg_text.is_empty() || !deg_text.bytes().all(|b| b.is_ascii_digit()) {
        return Err(bad("degrees must be digits before the hemisphere letter"));
    }
    if min_text.is_empty() || !min_text.bytes().all(|b| b.is_ascii_digit() || b == b'.') {
        return Err(bad(
            "minutes must be a decimal number after the hemisphere letter",
        ));
    }
    let deg: f64 = deg_text
        .parse()
        .map_err(|_| bad("degrees are not a number"))?;
    let min: f64 = min_text
        .parse()
        .map_err(|_| bad("minutes are not a number"))?;
    if !(0.0..60.0).contains(&min) {
        return Err(bad("minutes must be in [0, 60)"));
    }
    let value = deg + min / 60.0;
    if value > limit_deg {
        return Err(bad("beyond the range of the axis"));
    }
    Ok(if hemi == hemis.1 { -value } else { value })
}

#[cfg(test)]
mod tests {
    use super::*;

    const SAN_CLEMENTE: LatLon = LatLon {
        lat_deg: 32.0 + 58.85 / 60.0,
        lon_deg: -(118.0 + 32.26 / 60.0),
    };

    /// Meridian arc length between two latitudes by Simpson's rule on the
    /// meridional radius of curvature: an independent reference.
    fn meridian_arc_m(lat0_deg: f64, lat1_deg: f64) -> f64 {
        let m = |phi: f64| {
            let s = phi.sin();
            WGS84_A_M * (1.0 - E2) / (1.0 - E2 * s * s).powf(1.5)
        };
        let (a, b) = (lat0_deg.to_radians(), lat1_deg.to_radians());
        let n = 1000;
        let h = (b - a) / n as f64;
        let mut sum = m(a) + m(b);
        for i in 1..n {
            let w = if i % 2 == 1 { 4.0 } else { 2.0 };
            sum += w * m(a + i as f64 * h);
        }
        sum * h / 3.0
    }

    #[test]
    fn north_south_distance_matches_the_meridian_arc_over_10_km() {
        let frame = LocalFrame::new(SAN_CLEMENTE);
        for y in [-10_000.0, -1_000.0, 250.0, 10_000.0] {
            let p = frame.to_geodetic(0.0, y);
            let arc = meridian_arc_m(SAN_CLEMENTE.lat_deg, p.lat_deg);
            assert!((arc - y).abs() < 0.5, "y {y}: meridian arc {arc}");
        }
    }

    #[test]
    fn east_west_distance_matches_the_parallel_over_10_km() {
        let frame = LocalFrame::new(SAN_CLEMENTE);
        let phi = SAN_CLEMENTE.lat_deg.to_radians();
        let n = WGS84_A_M / (1.0 - E2 * phi.sin().powi(2)).sqrt();
        for dlon_deg in [-0.1, 0.01, 0.1] {
            let p = LatLon {
                lat_deg: SAN_CLEMENTE.lat_deg,
                lon_deg: SAN_CLEMENTE.lon_deg + dlon_deg,
            };
            let (x, y) = frame.to_local(p);
            let arc = n * phi.cos() * dlon_deg.to_radians();
            // The parallel curves away from the tangent plane's x axis; the
            // planar distance still matches the arc.
            let planar = (x * x + y * y).sqrt() * arc.signum();
            assert!(
                (planar - arc).abs() < 0.5,
                "dlon {dlon_deg}: {planar} vs {arc}"
            );
        }
    }

    #[test]
    fn local_and_geodetic_round_trip_within_a_centimetre_at_10_km() {
        let frame = LocalFrame::new(SAN_CLEMENTE);
        for (x, y) in [
            (0.0, 0.0),
            (150.0, -50.0),
            (10_000.0, 0.0),
            (-7_071.0, 7_071.0),
        ] {
            let (x2, y2) = frame.to_local(frame.to_geodetic(x, y));
            assert!(
                (x - x2).abs() < 0.02 && (y - y2).abs() < 0.02,
                "({x},{y}) -> ({x2},{y2})"
            );
        }
        let (x0, y0) = frame.to_local(SAN_CLEMENTE);
        assert!(x0.abs() < 1e-6 && y0.abs() < 1e-6);
    }

    #[test]
    fn paper_table_4_positions_format_and_parse() {
        let cases = [
            "32N58.859 118W32.247",
            "32N58.847 118W32.249",
            "32N58.858 118W32.278",
            "0N00.000 0E00.000",
            "33S05.500 151E12.250",
        ];
        for text in cases {
            let p = parse_dm(text).unwrap();
            assert_eq!(format_dm(p), text);
        }
        let p = parse_dm("32N58.859 118W32.247").unwrap();
        assert!((p.lat_deg - (32.0 + 58.859 / 60.0)).abs() < 1e-12);
        assert!((p.lon_deg + (118.0 + 32.247 / 60.0)).abs() < 1e-12);
    }

    #[test]
    fn minutes_that_round_to_sixty_carry_into_the_degree() {
        let p = LatLon {
            lat_deg: 32.0 + 59.99996 / 60.0,
            lon_deg: -(118.0 + 59.99996 / 60.0),
        };
        assert_eq!(format_dm(p), "33N00.000 119W00.000");
    }

    #[test]
    fn malformed_dm_text_is_rejected_with_a_reason() {
        for bad in [
            "",
            "32N58.859",
            "32X58.859 118W32.247",
            "32N61.000 118W32.247",
            "N58.859 118W32.247",
            "32N58.859 118N32.247",
            "95N00.000 118W32.247",
            "32N5a.859 118W32.247",
            "32N58.859 118W32.247 extra",
        ] {
            assert!(parse_dm(bad).is_err(), "{bad:?} should be rejected");
        }
    }
}
