//! Source declaration (paper III.H).
//!
//! Each time a tracking episode ends (see `TrackPlume` for why an episode
//! and not each sub-threshold sample), its last detection point joins a list kept
//! sorted by distance along the flow, most upflow first. While the vehicle
//! makes progress up the plume the first points are widely spaced; once the
//! first `points_compared` of them lie within `along_flow_spread_m` of each
//! other along the flow, the most upflow point is declared the source. Note:
//! the *flow-sorted* list, not the most recent points.
//!
//! The list has a fixed capacity; when full, the most downflow point (the
//! least likely ever to be among the first few) is dropped.

use super::geometry::{FlowFrame, V2};
use cpt_protocol::config::DECLARATION_LIST_CAPACITY;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DeclarationPoint {
    pub at: V2,
    /// Along-flow coordinate (downflow positive) at the last sort.
    pub along_m: f64,
}

#[derive(Clone, Debug)]
pub struct DeclarationList {
    points: [DeclarationPoint; DECLARATION_LIST_CAPACITY],
    len: usize,
    compared: usize,
    spread_m: f64,
    /// The list rule declares (paper or robust); under the map rule the
    /// list is kept (it is logged and is the fallback estimate) but never
    /// declares.
    declares: bool,
    /// Leading points that may be skipped as outliers (0: the paper).
    outliers: usize,
}

impl DeclarationList {
    pub fn new(points_compared: usize, spread_m: f64, declares: bool) -> Self {
        Self::with_outliers(points_compared, spread_m, declares, 0)
    }

    /// A list whose rule may leave out up to `outliers` of its most upflow
    /// points (the robust rule).
    pub fn with_outliers(
        points_compared: usize,
        spread_m: f64,
        declares: bool,
        outliers: usize,
    ) -> Self {
        DeclarationList {
            points: [DeclarationPoint {
                at: V2::zeros(),
                along_m: 0.0,
            }; DECLARATION_LIST_CAPACITY],
            len: 0,
            compared: points_compared.clamp(2, DECLARATION_LIST_CAPACITY),
            spread_m,
            declares,
            outliers,
        }
    }

    /// The list, most upflow first.
    pub fn points(&self) -> &[DeclarationPoint] {
        &self.points[..self.len]
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Add a point and re-sort every point along the current flow estimate
    /// (the flow turns slowly; the order follows it). Returns the point's
    /// along-flow coordinate.
    pub fn add(&mut self, at: V2, flow: &FlowFrame) -> f64 {
        if self.len == DECLARATION_LIST_CAPACITY {
            self.len -= 1; // drop the most downflow point
        }
        self.points[self.len] = DeclarationPoint { at, along_m: 0.0 };
        self.len += 1;
        self.resort(flow);
        at.dot(&flow.down)
    }

    fn resort(&mut self, flow: &FlowFrame) {
        let pts = &mut self.points[..self.len];
        for p in pts.iter_mut() {
            p.along_m = p.at.dot(&flow.down);
        }
        // In place and deterministic for equal keys (insertion sort: the
        // list is short and nearly sorted); no allocation.
        for i in 1..pts.len() {
            let mut j = i;
            while j > 0 && pts[j - 1].along_m > pts[j].along_m {
                pts.swap(j - 1, j);
                j -= 1;
            }
        }
    }

    /// The declared source, if the first `points_compared` points agree
    /// along the flow (re-sorted along `flow` first).
    pub fn check(&mut self, flow: &FlowFrame) -> Option<V2> {
        if !self.declares || self.len < self.compared {
            return None;
        }
        self.resort(flow);
        // The first window that agrees, skipping at most `outliers` of the
        // most upflow points.
        let last_start = self.outliers.min(self.len - self.compared);
        (0..=last_start).find_map(|i| {
            let spread = self.points[i + self.compared - 1].along_m - self.points[i].along_m;
            (spread < self.spread_m).then(|| self.points[i].at)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn east_flow() -> FlowFrame {
        FlowFrame::from_flow(V2::new(0.05, 0.0)).unwrap()
    }

    #[test]
    fn list_is_sorted_most_upflow_first() {
        let f = east_flow();
        let mut l = DeclarationList::new(3, 4.0, true);
        for x in [10.0, -30.0, 5.0, -31.0] {
            l.add(V2::new(x, 0.0), &f);
        }
        let xs: Vec<f64> = l.points().iter().map(|p| p.at.x).collect();
        assert_eq!(xs, vec![-31.0, -30.0, 5.0, 10.0]);
    }

    #[test]
    fn declares_on_the_flow_sorted_list_not_the_most_recent_points() {
        let f = east_flow();
        let mut l = DeclarationList::new(3, 4.0, true);
        // Three recent points close together but downflow of an older,
        // isolated upflow point: no declaration.
        for x in [-40.0, 10.0, 11.0, 12.0] {
            l.add(V2::new(x, 0.0), &f);
        }
        assert_eq!(l.check(&f), None);
        // Two more points near the upflow end complete the cluster there.
        l.add(V2::new(-38.0, 3.0), &f);
        assert_eq!(l.check(&f), None, "only two points near -40");
        l.add(V2::new(-37.5, -2.0), &f);
        assert_eq!(l.check(&f), Some(V2::new(-40.0, 0.0)));
    }

    #[test]
    fn the_robust_rule_leaves_out_an_isolated_head_of_the_list() {
        let f = east_flow();
        // The traced timeout of issue 13: one early point 10.7 m downflow
        // of the source heads the list, the next three agree within 1.4 m.
        let pts = [-10.7, -16.0, -17.0, -17.4];
        let mut paper = DeclarationList::new(3, 4.0, true);
        let mut robust = DeclarationList::with_outliers(3, 4.0, true, 1);
        for x in pts {
            paper.add(V2::new(-x, 0.0), &f);
            robust.add(V2::new(-x, 0.0), &f);
        }
        assert_eq!(paper.check(&f), None, "the paper's rule never fires");
        assert_eq!(robust.check(&f), Some(V2::new(16.0, 0.0)));
        // With no outlier to leave out, both declare the head.
        let mut r = DeclarationList::with_outliers(3, 4.0, true, 1);
        for x in [0.0, 1.0, 2.0] {
            r.add(V2::new(x, 0.0), &f);
        }
        assert_eq!(r.check(&f), Some(V2::new(0.0, 0.0)));
        // A list that does not declare (the map rule) never does.
        let mut quiet = DeclarationList::new(3, 4.0, false);
        for x in [0.0, 1.0, 2.0] {
            quiet.add(V2::new(x, 0.0), &f);
        }
        assert_eq!(quiet.check(&f), None);
    }

    #[test]
    fn spread_at_the_limit_does_not_declare() {
        let f = east_flow();
        let mut l = DeclarationList::new(3, 4.0, true);
        for x in [0.0, 2.0, 4.0] {
            l.add(V2::new(x, 0.0), &f);
        }
        assert_eq!(l.check(&f), None, "4.0 m is not less than 4 m");
        l.add(V2::new(3.9, 0.0), &f);
        assert_eq!(l.check(&f), Some(V2::new(0.0, 0.0)));
    }

    #[test]
    fn a_full_list_drops_its_most_downflow_point() {
        let f = east_flow();
        let mut l = DeclarationList::new(3, 0.5, true);
        for i in 0..DECLARATION_LIST_CAPACITY + 5 {
            l.add(V2::new(-(i as f64) * 10.0, 0.0), &f);
        }
        assert_eq!(l.len(), DECLARATION_LIST_CAPACITY);
        assert_eq!(
            l.points()[0].at.x,
            -((DECLARATION_LIST_CAPACITY + 4) as f64) * 10.0
        );
    }

    #[test]
    fn order_follows_the_flow_direction() {
        let mut l = DeclarationList::new(2, 4.0, true);
        let north = FlowFrame::from_flow(V2::new(0.0, 0.1)).unwrap();
        l.add(V2::new(0.0, 10.0), &north);
        l.add(V2::new(0.0, -10.0), &north);
        assert_eq!(l.points()[0].at, V2::new(0.0, -10.0));
        let south = FlowFrame::from_flow(V2::new(0.0, -0.1)).unwrap();
        l.check(&south);
        assert_eq!(l.points()[0].at, V2::new(0.0, 10.0));
    }
}
