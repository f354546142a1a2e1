//! Angle conventions.
//!
//! At the edges (config, commands, logs, display) headings and flow
//! directions are **compass degrees**, clockwise from north, in `[0, 360)`;
//! a flow direction is where the water flows *toward*. Inside the planner
//! geometry is done with unit vectors in the local frame (x east, y north).
//! These helpers are the only place the two meet.

/// Wrap any finite angle in degrees into `[0, 360)`.
pub fn wrap_deg_360(deg: f64) -> f64 {
    let w = deg.rem_euclid(360.0);
    // rem_euclid can return 360.0 for tiny negative inputs due to rounding.
    if w >= 360.0 {
        0.0
    } else {
        w
    }
}

/// Wrap any finite angle in degrees into `(-180, 180]`.
pub fn wrap_deg_180(deg: f64) -> f64 {
    let w = wrap_deg_360(deg);
    if w > 180.0 {
        w - 360.0
    } else {
        w
    }
}

/// Compass heading (degrees clockwise from north) of the vector `(east, north)`.
/// The zero vector maps to 0.
pub fn compass_deg_of(east: f64, north: f64) -> f64 {
    if east == 0.0 && north == 0.0 {
        return 0.0;
    }
    wrap_deg_360(east.atan2(north).to_degrees())
}

/// Unit vector `(east, north)` of a compass heading in degrees.
pub fn unit_of_compass_deg(deg: f64) -> (f64, f64) {
    let r = deg.to_radians();
    (r.sin(), r.cos())
}

/// Signed smallest difference `a - b` in degrees, in `(-180, 180]`.
pub fn diff_deg(a: f64, b: f64) -> f64 {
    wrap_deg_180(a - b)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn wrap_handles_both_sides_of_zero() {
        let cases = [
            (0.0, 0.0),
            (360.0, 0.0),
            (-1.0, 359.0),
            (721.0, 1.0),
            (-360.0, 0.0),
            (-1e-17, 0.0),
            (359.999, 359.999),
        ];
        for (input, want) in cases {
            let got = wrap_deg_360(input);
            assert!(
                close(got, want),
                "wrap_deg_360({input}) = {got}, want {want}"
            );
            assert!((0.0..360.0).contains(&got));
        }
        let cases180 = [
            (180.0, 180.0),
            (-180.0, 180.0),
            (190.0, -170.0),
            (-190.0, 170.0),
        ];
        for (input, want) in cases180 {
            assert!(close(wrap_deg_180(input), want), "wrap_deg_180({input})");
        }
    }

    #[test]
    fn compass_and_unit_vectors_agree() {
        let cases = [
            ((0.0, 1.0), 0.0),
            ((1.0, 0.0), 90.0),
            ((0.0, -1.0), 180.0),
            ((-1.0, 0.0), 270.0),
            ((1.0, -1.0), 135.0),
            ((-1.0, 1.0), 315.0),
        ];
        for ((e, n), want) in cases {
            assert!(close(compass_deg_of(e, n), want), "compass of ({e},{n})");
            let (ue, un) = unit_of_compass_deg(want);
            let norm = (e * e + n * n).sqrt();
            assert!(close(ue, e / norm) && close(un, n / norm), "unit of {want}");
        }
    }

    #[test]
    fn difference_takes_the_short_way_round() {
        assert!(close(diff_deg(10.0, 350.0), 20.0));
        assert!(close(diff_deg(350.0, 10.0), -20.0));
        assert!(close(diff_deg(180.0, 0.0), 180.0));
    }
}
