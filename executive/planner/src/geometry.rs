//! Plain 2-D geometry under the behaviors: the flow-aligned frame, the
//! OpArea as a rectangle, and a waypoint follower. No state beyond what each
//! struct holds, no allocation.

use cpt_protocol::angle::compass_deg_of;
use cpt_protocol::config::OpArea;
use nalgebra::Vector2;

pub type V2 = Vector2<f64>;

/// Compass heading of a direction vector (x east, y north).
pub fn compass_of(v: V2) -> f64 {
    compass_deg_of(v.x, v.y)
}

/// Rotate `v` counter-clockwise (x east toward y north) by `rad`.
pub fn rotate(v: V2, rad: f64) -> V2 {
    let (s, c) = rad.sin_cos();
    V2::new(c * v.x - s * v.y, s * v.x + c * v.y)
}

/// The frame of the paper's Table 1: x along the flow (downflow), y across
/// it (the downflow axis turned 90 degrees counter-clockwise).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlowFrame {
    /// Unit vector pointing downflow.
    pub down: V2,
    /// Unit vector pointing across the flow (down turned +90 degrees).
    pub cross: V2,
}

impl FlowFrame {
    /// Frame of a (non-zero, finite) flow vector; `None` otherwise.
    pub fn from_flow(flow: V2) -> Option<FlowFrame> {
        let n = flow.norm();
        if !(n.is_finite() && n > 0.0) {
            return None;
        }
        let down = flow / n;
        Some(FlowFrame {
            down,
            cross: V2::new(-down.y, down.x),
        })
    }

    pub fn up(&self) -> V2 {
        -self.down
    }

    /// Along-flow (downflow positive) and cross-flow coordinates of `p`.
    pub fn coords(&self, p: V2) -> (f64, f64) {
        (p.dot(&self.down), p.dot(&self.cross))
    }

    /// Unit vector at `offset_rad` from downflow, toward `+cross` when
    /// `side` is +1 and toward `-cross` when -1 (Table 1's psi = eta * dtheta).
    pub fn at_offset_from_down(&self, offset_rad: f64, side: f64) -> V2 {
        let (s, c) = offset_rad.sin_cos();
        self.down * c + self.cross * (side * s)
    }

    /// Unit vector at `beta_rad` from upflow, toward `+cross` when `side`
    /// is +1 (Table 3's psi = flow_dir + 180 +/- beta).
    pub fn at_offset_from_up(&self, beta_rad: f64, side: f64) -> V2 {
        let (s, c) = beta_rad.sin_cos();
        self.up() * c + self.cross * (side * s)
    }
}

/// An axis-aligned rectangle in the local frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rect {
    pub min: V2,
    pub max: V2,
}

impl Rect {
    pub fn of(a: &OpArea) -> Rect {
        Rect {
            min: V2::new(a.x_min_m, a.y_min_m),
            max: V2::new(a.x_max_m, a.y_max_m),
        }
    }

    /// The rectangle shrunk by `m` on every side (never past its centre).
    pub fn shrunk(&self, m: f64) -> Rect {
        let c = (self.min + self.max) * 0.5;
        Rect {
            min: V2::new((self.min.x + m).min(c.x), (self.min.y + m).min(c.y)),
            max: V2::new((self.max.x - m).max(c.x), (self.max.y - m).max(c.y)),
        }
    }

    pub fn center(&self) -> V2 {
        (self.min + self.max) * 0.5
    }

    /// The Cage's steering direction at `p` outside, flying `heading`
    /// (unit) with turn radius `turn_radius_m`: the inward normal, which
    /// the autopilot reaches by turning the short way, unless the other
    /// turn keeps the vehicle nearer the rectangle (its turning circle's
    /// centre lies less far outside); then 90 degrees off the current
    /// heading on that side, until the heading is within 90 degrees of
    /// the normal. The short way can lead outward: near a corner it can
    /// sweep a full turn diameter (34 m for a REMUS at 1.5 m/s) beyond
    /// the other edge, past the 30 m abort distance.
    pub fn cage_direction(&self, p: V2, heading: V2, turn_radius_m: f64) -> Option<V2> {
        let n = self.inward_normal(p)?;
        Some(self.turn_toward(p, heading, n, turn_radius_m))
    }

    /// Steering toward `want` (unit) from `heading` (unit) with turn radius
    /// `turn_radius_m`: `want` itself, which the autopilot reaches by
    /// turning the short way, unless `want` lies more than 90 degrees off
    /// and the other turn keeps the vehicle nearer the rectangle (its
    /// turning circle's centre lies less far outside); then 90 degrees off
    /// the current heading on that side, until `want` is within 90
    /// degrees. Near an edge, the short way round can sweep a full turn
    /// diameter (34 m for a REMUS at 1.5 m/s) outside.
    pub fn turn_toward(&self, p: V2, heading: V2, want: V2, turn_radius_m: f64) -> V2 {
        if heading.dot(&want) >= 0.0 {
            return want;
        }
        let left = V2::new(-heading.y, heading.x);
        let cross = heading.x * want.y - heading.y * want.x;
        // The short way to `want`: left (counter-clockwise) when it lies
        // to the left of the heading; straight behind counts as left.
        let short_is_left = cross >= 0.0;
        let out_left = self.distance_outside(p + left * turn_radius_m);
        let out_right = self.distance_outside(p - left * turn_radius_m);
        let (short_out, other_out) = if short_is_left {
            (out_left, out_right)
        } else {
            (out_right, out_left)
        };
        if short_out <= other_out {
            return want;
        }
        if short_is_left {
            -left
        } else {
            left
        }
    }

    pub fn contains(&self, p: V2) -> bool {
        p.x >= self.min.x && p.x <= self.max.x && p.y >= self.min.y && p.y <= self.max.y
    }

    /// Nearest point of the rectangle to `p` (`p` itself when inside).
    pub fn clamp(&self, p: V2) -> V2 {
        V2::new(
            p.x.clamp(self.min.x, self.max.x),
            p.y.clamp(self.min.y, self.max.y),
        )
    }

    /// How far outside `p` is (0 inside): [`OpArea::distance_outside_m`],
    /// the definition the watchdog uses too.
    pub fn distance_outside(&self, p: V2) -> f64 {
        self.as_oparea().distance_outside_m(p.x, p.y)
    }

    /// The same rectangle as an [`OpArea`].
    pub fn as_oparea(&self) -> OpArea {
        OpArea {
            x_min_m: self.min.x,
            x_max_m: self.max.x,
            y_min_m: self.min.y,
            y_max_m: self.max.y,
        }
    }

    /// Cage heading (paper III.F): the inward normal of the nearest edge.
    /// Beyond a corner both edges are equally near and the direction points
    /// at the corner. `None` inside.
    pub fn inward_normal(&self, p: V2) -> Option<V2> {
        let d = self.clamp(p) - p;
        let n = d.norm();
        (n > 0.0).then(|| d / n)
    }

    /// The interval `[t0, t1]` of the line `p + t * dir` (unit `dir`) that
    /// lies inside the rectangle, relative to `p`. When the line misses the
    /// rectangle, the interval of the rectangle's shadow on the line (its
    /// corners projected). This is Table 1's `[X_min, X_max]` (or
    /// `[Y_min, Y_max]`) measured from the vehicle: for a rectangle aligned
    /// with the flow it reduces to the paper's bounds.
    pub fn chord(&self, p: V2, dir: V2) -> (f64, f64) {
        let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
        let mut hit = true;
        for axis in 0..2 {
            let (o, d, a, b) = (p[axis], dir[axis], self.min[axis], self.max[axis]);
            if d.abs() < 1e-12 {
                if o < a || o > b {
                    hit = false;
                }
            } else {
                let (t1, t2) = ((a - o) / d, (b - o) / d);
                lo = lo.max(t1.min(t2));
                hi = hi.min(t1.max(t2));
            }
        }
        if hit && lo <= hi {
            return (lo, hi);
        }
        self.shadow(p, dir)
    }

    /// The interval `[t0, t1]` of the rectangle's shadow on the line
    /// `p + t * dir` (unit `dir`): its corners projected, relative to `p`.
    /// The whole area's extent along `dir`, wherever `p` is.
    pub fn shadow(&self, p: V2, dir: V2) -> (f64, f64) {
        let corners = [
            self.min,
            self.max,
            V2::new(self.min.x, self.max.y),
            V2::new(self.max.x, self.min.y),
        ];
        let mut lo = f64::INFINITY;
        let mut hi = f64::NEG_INFINITY;
        for c in corners {
            let t = (c - p).dot(&dir);
            lo = lo.min(t);
            hi = hi.max(t);
        }
        (lo, hi)
    }
}

/// Follows a fixed sequence of waypoints. A waypoint counts as reached when
/// the vehicle is within the capture radius or has passed the line through
/// the waypoint perpendicular to the leg (so an overshoot in a turn never
/// leaves the vehicle circling a point it cannot hit).
#[derive(Clone, Copy, Debug)]
pub struct Route<const N: usize> {
    points: [V2; N],
    len: usize,
    next: usize,
    leg_from: V2,
}

impl<const N: usize> Route<N> {
    pub fn new() -> Self {
        Route {
            points: [V2::zeros(); N],
            len: 0,
            next: 0,
            leg_from: V2::zeros(),
        }
    }

    /// Replace the route; `from` is where the first leg starts. Points past
    /// the capacity are ignored (capacities are sized for their patterns).
    pub fn set(&mut self, from: V2, points: &[V2]) {
        let n = points.len().min(N);
        self.points[..n].copy_from_slice(&points[..n]);
        self.len = n;
        self.next = 0;
        self.leg_from = from;
    }

    /// Keep the remaining waypoints; the current leg now starts at `from`.
    pub fn restart_leg_from(&mut self, from: V2) {
        self.leg_from = from;
    }

    pub fn is_done(&self) -> bool {
        self.next >= self.len
    }

    /// Index of the waypoint being flown to.
    pub fn next_index(&self) -> usize {
        self.next
    }

    pub fn target(&self) -> Option<V2> {
        (!self.is_done()).then(|| self.points[self.next])
    }

    /// Advance past every waypoint already reached from `p`; then the
    /// direction to fly, or `None` when the route is finished.
    pub fn steer(&mut self, p: V2, capture_radius: f64) -> Option<V2> {
        while let Some(wp) = self.target() {
            let leg = wp - self.leg_from;
            let to_wp = wp - p;
            let passed = leg.norm() > 0.0 && to_wp.dot(&leg) < 0.0;
            if to_wp.norm() <= capture_radius || passed {
                self.leg_from = wp;
                self.next += 1;
                continue;
            }
            return Some(to_wp / to_wp.norm());
        }
        None
    }
}

impl<const N: usize> Default for Route<N> {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: V2, b: V2) -> bool {
        (a - b).norm() < 1e-9
    }

    const AREA: Rect = Rect {
        min: V2::new(-150.0, -50.0),
        max: V2::new(150.0, 50.0),
    };

    #[test]
    fn flow_frame_axes_for_compass_directions() {
        // (flow toward, expected downflow unit, expected cross unit)
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let cases = [
            (V2::new(0.0, 0.1), V2::new(0.0, 1.0), V2::new(-1.0, 0.0)), // toward north
            (V2::new(0.05, 0.0), V2::new(1.0, 0.0), V2::new(0.0, 1.0)), // toward east
            (V2::new(0.07, -0.07), V2::new(s, -s), V2::new(s, s)),      // toward 135
            (V2::new(-0.03, 0.03), V2::new(-s, s), V2::new(-s, -s)),    // toward 315
        ];
        for (flow, down, cross) in cases {
            let f = FlowFrame::from_flow(flow).unwrap();
            assert!(close(f.down, down) && close(f.cross, cross), "{flow:?}");
            assert!(close(f.up(), -down));
            assert!((compass_of(f.up()) - compass_of(-flow)).abs() < 1e-9);
        }
        assert!(FlowFrame::from_flow(V2::zeros()).is_none());
        assert!(FlowFrame::from_flow(V2::new(f64::NAN, 1.0)).is_none());
    }

    #[test]
    fn offsets_from_down_and_up_flow() {
        let f = FlowFrame::from_flow(V2::new(1.0, 0.0)).unwrap(); // downflow east
        let h = f.at_offset_from_down(125f64.to_radians(), 1.0);
        assert!((compass_of(h) - (90.0 - 125.0 + 360.0)).abs() < 1e-9); // 325: upflow, north side
        let h = f.at_offset_from_down(60f64.to_radians(), -1.0);
        assert!((compass_of(h) - 150.0).abs() < 1e-9); // downflow, south side
        let h = f.at_offset_from_up(30f64.to_radians(), 1.0);
        assert!((compass_of(h) - 300.0).abs() < 1e-9); // upflow (west) turned 30 deg toward north
    }

    #[test]
    fn cage_turns_toward_the_inside_not_the_short_way_through_the_outside() {
        let r = Rect {
            min: V2::new(-150.0, -50.0),
            max: V2::new(150.0, 50.0),
        };
        let unit = |deg: f64| rotate(V2::new(0.0, 1.0), -deg.to_radians());
        // Just out of the north edge near the west corner, heading 339:
        // the short way to south (180) is a left turn through the west,
        // out past the corner. The Cage asks for a right turn instead.
        let radius = 17.2;
        let d = r
            .cage_direction(V2::new(-146.0, 52.0), unit(339.0), radius)
            .unwrap();
        assert!((compass_of(d) - 69.0).abs() < 1e-9, "{}", compass_of(d));
        // Mirror: near the east corner heading 021 turns left.
        let d = r
            .cage_direction(V2::new(146.0, 52.0), unit(21.0), radius)
            .unwrap();
        assert!((compass_of(d) - 291.0).abs() < 1e-9, "{}", compass_of(d));
        // Away from the corners the short way is the inside way: heading
        // 304 out of the north edge turns left, through the west, to 180.
        let d = r
            .cage_direction(V2::new(-112.0, 51.0), unit(304.0), radius)
            .unwrap();
        assert!((compass_of(d) - 180.0).abs() < 1e-9, "{}", compass_of(d));
        // Heading within 90 degrees of inward: the inward normal itself.
        let d = r
            .cage_direction(V2::new(-146.0, 52.0), unit(100.0), radius)
            .unwrap();
        assert!((compass_of(d) - 180.0).abs() < 1e-9);
        // Inside: no steering.
        assert_eq!(r.cage_direction(V2::zeros(), unit(0.0), radius), None);
    }

    #[test]
    fn inward_normal_points_back_across_the_nearest_edge() {
        let cases = [
            (V2::new(160.0, 0.0), Some(V2::new(-1.0, 0.0))),
            (V2::new(-151.0, 10.0), Some(V2::new(1.0, 0.0))),
            (V2::new(0.0, 55.0), Some(V2::new(0.0, -1.0))),
            (V2::new(20.0, -80.0), Some(V2::new(0.0, 1.0))),
            (
                V2::new(160.0, 60.0),
                Some(V2::new(-1.0, -1.0) / 2f64.sqrt()),
            ),
            (V2::new(0.0, 0.0), None),
            (V2::new(150.0, 50.0), None),
        ];
        for (p, want) in cases {
            let got = AREA.inward_normal(p);
            match (got, want) {
                (Some(g), Some(w)) => assert!(close(g, w), "{p:?}: {g:?}"),
                (None, None) => {}
                _ => panic!("{p:?}: got {got:?}, want {want:?}"),
            }
        }
        assert!((AREA.distance_outside(V2::new(153.0, 54.0)) - 5.0).abs() < 1e-12);
    }

    #[test]
    fn chord_reduces_to_the_paper_bounds_when_aligned() {
        let p = V2::new(100.0, 20.0);
        let (lo, hi) = AREA.chord(p, V2::new(1.0, 0.0));
        assert!((lo + 250.0).abs() < 1e-9 && (hi - 50.0).abs() < 1e-9);
        let (lo, hi) = AREA.chord(p, V2::new(0.0, 1.0));
        assert!((lo + 70.0).abs() < 1e-9 && (hi - 30.0).abs() < 1e-9);
        // Beyond the downflow bound: the whole interval lies behind.
        let (lo, hi) = AREA.chord(V2::new(170.0, 0.0), V2::new(1.0, 0.0));
        assert!(hi < 0.0 && lo < hi);
        // A line that misses the area uses the area's shadow.
        let (lo, hi) = AREA.chord(V2::new(0.0, 80.0), V2::new(1.0, 0.0));
        assert!((lo + 150.0).abs() < 1e-9 && (hi - 150.0).abs() < 1e-9);
    }

    #[test]
    fn shrinking_never_inverts_the_rectangle() {
        let r = AREA.shrunk(10.0);
        assert_eq!(r.min, V2::new(-140.0, -40.0));
        let r = AREA.shrunk(80.0);
        assert!(r.min.y <= r.max.y && r.min.x <= r.max.x);
    }

    #[test]
    fn route_counts_a_passed_waypoint_as_reached() {
        let mut r: Route<4> = Route::new();
        r.set(V2::zeros(), &[V2::new(10.0, 0.0), V2::new(10.0, 10.0)]);
        let d = r.steer(V2::new(0.0, 0.0), 1.0).unwrap();
        assert!(close(d, V2::new(1.0, 0.0)));
        // Overshot to the side, beyond the perpendicular through (10, 0).
        let d = r.steer(V2::new(12.0, 3.0), 1.0).unwrap();
        assert_eq!(r.next_index(), 1);
        assert!(d.x < 0.0 && d.y > 0.0);
        assert!(r.steer(V2::new(10.0, 10.5), 1.0).is_none());
        assert!(r.is_done());
    }
}
