//! Filament plume (Farrell et al. 2002) with a bottom source in 3-D.
//!
//! Contract:
//! * Filaments are released at the source as a Poisson process (own stream),
//!   move as `p += v_flow(p)·dt + σ_v·sqrt(dt)·N(0, I)` horizontally (own
//!   stream), so the centre-relative spread grows as `σ² = σ_v²·t` per axis
//!   (effective diffusivity `K = σ_v²/2`, independent of the step); the
//!   height above the bed follows `z += σ_z·sqrt(dt)·N(0, 1)` reflected at
//!   the bed; the radius grows as `R² = R0² + γ·age`.
//! * Concentration at `(x, y, h)` is the sum over filaments of
//!   `Q/((2π)^(3/2) R³)·[exp(-|d|²/(2R²)) + exp(-|d'|²/(2R²))]`, where `d'`
//!   goes to the filament's image below the bed (the bed reflects dye, so
//!   mass is conserved), skipping filaments beyond 5R.
//! * Filaments leaving the domain (OpArea plus grid margin) are removed.
//!   The population never exceeds the capacity fixed at construction;
//!   filaments not released because of it are counted in [`PlumeCounts::capped`].
//! * The plume reads only the flow field, never the vehicle: the same seed
//!   gives the same plume whatever the vehicle does.
//! * The filaments are kept sorted by bucket (a uniform grid of cells), so
//!   a query reads the 3x3 cells around the point as three contiguous runs,
//!   plus the few filaments released since the last sort. Re-sorting costs
//!   as much as moving, so it happens only every few steps: between sorts a
//!   filament may stray from the cell it is filed under by at most the
//!   drift the steps have accumulated (an exact bound, the sum of each
//!   step's largest displacement), and the cells are at least
//!   `5·R_max + drift` wide, so the 3x3 cells still hold every filament
//!   within 5R of the point. A filament that leaves the domain between
//!   sorts is parked (its x is NaN, which no query can match) and dropped
//!   at the next sort. No allocation after construction.

use std::f64::consts::TAU;

use cpt_protocol::config::OpArea;

use crate::flow::FlowField;
use crate::isa::Isa;
use crate::normals::NormalLanes;
use crate::rng::{Rng, Stream};
use crate::scenario::{Domain, FlowSpec, PlumeSpec};

mod advect;
use advect::Move;

/// Filaments beyond this many radii are skipped (exp(-12.5) ≈ 4e-6 of peak).
pub const CUTOFF_RADII: f64 = 5.0;
/// Upper bound on bucket cells (sets the smallest cell size).
const MAX_CELLS: f64 = 16_384.0;
/// Largest number of steps between two re-sorts.
pub const MAX_STEPS_UNSORTED: u32 = 4;
/// Drift allowance (m) added to the cells at a sort; a re-sort comes early
/// once the accumulated drift bound exceeds it.
pub const DRIFT_ALLOWANCE_M: f64 = 4.0;
/// Entries beyond the capacity for filaments parked until the next sort.
const PARKING: usize = 1024;

/// Read-only view of the filaments, for plotting and statistics.
#[derive(Clone, Copy, Debug)]
pub struct Filaments<'a> {
    x_m: &'a [f64],
    y_m: &'a [f64],
    z_m: &'a [f64],
    birth_s: &'a [f64],
}

/// One live filament.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Filament {
    pub x_m: f64,
    pub y_m: f64,
    /// Height above the bed.
    pub z_m: f64,
    /// Release time (mission time, s; negative during spin-up).
    pub birth_s: f64,
}

impl<'a> Filaments<'a> {
    /// The live filaments, in storage order (parked ones skipped).
    pub fn iter(&self) -> impl Iterator<Item = Filament> + 'a {
        let Filaments {
            x_m,
            y_m,
            z_m,
            birth_s,
        } = *self;
        (0..x_m.len())
            .filter(|&i| !x_m[i].is_nan())
            .map(move |i| Filament {
                x_m: x_m[i],
                y_m: y_m[i],
                z_m: z_m[i],
                birth_s: birth_s[i],
            })
    }
}

/// Running totals of the plume.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PlumeCounts {
    pub live: usize,
    pub capacity: usize,
    pub released: u64,
    pub removed: u64,
    /// Filaments the release process produced but the capacity refused.
    pub capped: u64,
}

#[derive(Clone, Debug)]
struct Soa {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
    b: Vec<f64>,
}

impl Soa {
    fn with_len(n: usize) -> Soa {
        Soa {
            x: vec![0.0; n],
            y: vec![0.0; n],
            z: vec![0.0; n],
            b: vec![0.0; n],
        }
    }
}

/// Bucket geometry of the current arrangement.
#[derive(Clone, Copy)]
struct Buckets {
    x0: f64,
    y0: f64,
    inv_cell: f64,
    ncx: usize,
    ncy: usize,
}

impl Buckets {
    /// Cell of a point inside the domain.
    #[inline(always)]
    fn cell_of(&self, x: f64, y: f64) -> u32 {
        // f64 -> u32 converts with one instruction; -> usize needs two.
        let i = (((x - self.x0) * self.inv_cell) as u32).min(self.ncx as u32 - 1);
        let j = (((y - self.y0) * self.inv_cell) as u32).min(self.ncy as u32 - 1);
        j * self.ncx as u32 + i
    }
}

/// Cell index of a parked entry.
const PARKED: u32 = u32::MAX;

/// The oldest live filament's release time (infinite when none).
/// Branch-free, so that the compiler vectorises it.
#[inline(always)]
fn oldest_live(xs: &[f64], bs: &[f64]) -> f64 {
    let bs = &bs[..xs.len()];
    let mut oldest = f64::INFINITY;
    for (x, &b) in xs.iter().zip(bs) {
        oldest = oldest.min(if x.is_nan() { f64::INFINITY } else { b });
    }
    oldest
}

/// The cell of every entry (parked: [`PARKED`]). Branch-free, so that the
/// compiler vectorises it.
#[inline(always)]
fn file_cells(grid: Buckets, xs: &[f64], ys: &[f64], cells: &mut [u32]) {
    let n = xs.len();
    let (ys, cells) = (&ys[..n], &mut cells[..n]);
    for i in 0..n {
        // A NaN converts to cell 0 here and is replaced.
        let c = grid.cell_of(xs[i], ys[i]);
        cells[i] = if xs[i].is_nan() { PARKED } else { c };
    }
}

/// Standard-normal kicks of one step, one array per axis.
#[derive(Clone, Debug)]
struct Kicks {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
}

/// The filament plume.
#[derive(Clone, Debug)]
pub struct Plume {
    source: [f64; 3],
    q_norm: f64,
    sigma_v: f64,
    sigma_z: f64,
    r0_sq: f64,
    gamma: f64,
    release_rate_hz: f64,
    step_s: f64,
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
    /// [`Domain::upper_margin`].
    upper_margin: f64,
    /// The flow grid this plume was built for (nodes x, y), checked at
    /// every step.
    flow_nodes: (usize, usize),
    capacity: usize,
    /// Live filaments.
    live: usize,
    /// Entries in use: `sorted` filed by bucket, then the filaments released
    /// since the last sort; parked entries among them.
    entries: usize,
    sorted: usize,
    cur: Soa,
    next: Soa,
    cell: Vec<u32>,
    kicks: Kicks,
    /// Bucket grid of the current arrangement.
    cell_size: f64,
    inv_cell: f64,
    ncx: usize,
    ncy: usize,
    min_cell: f64,
    /// starts[c]..starts[c+1] are the filaments of cell c.
    starts: Vec<u32>,
    fill: Vec<u32>,
    /// Bound on any filament's distance (per axis) from where it was filed.
    drift_m: f64,
    steps_unsorted: u32,
    oldest_birth_s: f64,
    k: i64,
    t_start_s: f64,
    released: u64,
    removed: u64,
    capped: u64,
    sorts: u64,
    release_rng: Rng,
    dispersion_rng: NormalLanes,
    isa: Isa,
}

impl Plume {
    /// An empty plume of the scenario's own (first) source at mission
    /// time `t_start_s`. The specs must have passed validation.
    pub fn new(
        oparea: &OpArea,
        flow: &FlowSpec,
        spec: &PlumeSpec,
        step_s: f64,
        t_start_s: f64,
        seed: u64,
    ) -> Plume {
        Plume::of_source(oparea, flow, spec, 0, step_s, t_start_s, seed)
    }

    /// An empty plume of source `source` of `spec` (0 = `source_x_m`,
    /// `source_y_m`; k = `more_sources[k - 1]`), with that source's own
    /// release and dispersion streams ([`Rng::for_source`]) and its dye
    /// per filament scaled by its release ratio. Source 0's plume is
    /// [`Plume::new`]'s, bit for bit.
    ///
    /// # Panics
    /// When `spec` has no source `source` (a caller's bug: the world
    /// builds one plume per listed source).
    pub fn of_source(
        oparea: &OpArea,
        flow: &FlowSpec,
        spec: &PlumeSpec,
        source: usize,
        step_s: f64,
        t_start_s: f64,
        seed: u64,
    ) -> Plume {
        let src = spec
            .sources()
            .nth(source)
            .expect("the plume's source is one the spec lists");
        let d = Domain::new(oparea, flow);
        let (w, h) = (d.x1 - d.x0, d.y1 - d.y0);
        let capacity = spec.capacity(w.hypot(h), flow.mean_speed_mps);
        let min_cell = (CUTOFF_RADII * spec.r0_sq_m2.sqrt()).max((w * h / MAX_CELLS).sqrt());
        let max_cells = ((w / min_cell).ceil() as usize + 1) * ((h / min_cell).ceil() as usize + 1);
        let slots = capacity + PARKING;
        let mut p = Plume {
            source: [src.x_m, src.y_m, src.altitude_m],
            q_norm: spec.q_per_filament * src.release_ratio / TAU.powf(1.5),
            sigma_v: spec.sigma_v_m_per_sqrt_s,
            sigma_z: spec.sigma_z_m_per_sqrt_s,
            r0_sq: spec.r0_sq_m2,
            gamma: spec.gamma_m2ps,
            release_rate_hz: spec.release_rate_hz,
            step_s,
            x0: d.x0,
            x1: d.x1,
            y0: d.y0,
            y1: d.y1,
            upper_margin: d.upper_margin(),
            flow_nodes: d.node_counts().unwrap_or((2, 2)),
            capacity,
            live: 0,
            entries: 0,
            sorted: 0,
            cur: Soa::with_len(slots),
            next: Soa::with_len(slots),
            cell: vec![0; slots],
            kicks: Kicks {
                x: vec![0.0; slots],
                y: vec![0.0; slots],
                z: vec![0.0; slots],
            },
            cell_size: min_cell,
            inv_cell: 1.0 / min_cell,
            ncx: 1,
            ncy: 1,
            min_cell,
            starts: vec![0; max_cells + 1],
            fill: vec![0; max_cells],
            drift_m: 0.0,
            steps_unsorted: 0,
            oldest_birth_s: t_start_s,
            k: 0,
            t_start_s,
            released: 0,
            removed: 0,
            capped: 0,
            sorts: 0,
            release_rng: Rng::for_source(seed, Stream::Release, source),
            dispersion_rng: NormalLanes::for_source(
                seed,
                Stream::Dispersion,
                source,
                Isa::detect(),
            ),
            isa: Isa::detect(),
        };
        p.set_cells(min_cell);
        p
    }

    /// Current plume time, s (mission time).
    pub fn time_s(&self) -> f64 {
        self.t_start_s + self.k as f64 * self.step_s
    }

    pub fn step_s(&self) -> f64 {
        self.step_s
    }

    pub fn source(&self) -> [f64; 3] {
        self.source
    }

    pub fn live(&self) -> usize {
        self.live
    }

    pub fn counts(&self) -> PlumeCounts {
        PlumeCounts {
            live: self.live,
            capacity: self.capacity,
            released: self.released,
            removed: self.removed,
            capped: self.capped,
        }
    }

    /// Run the vector kernels' variant `isa` (falls back to
    /// [`Isa::Portable`] when the CPU lacks it). Results never depend on
    /// it; tests compare the variants.
    pub fn use_isa(&mut self, isa: Isa) {
        let isa = isa.or_portable();
        self.isa = isa;
        self.dispersion_rng.use_isa(isa);
    }

    /// The vector kernels' variant in use.
    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// Storage entries in use: the live filaments plus those parked since
    /// the last sort.
    pub fn entries(&self) -> usize {
        self.entries
    }

    /// Bucket re-sorts so far (for benchmarks and tests).
    pub fn sorts(&self) -> u64 {
        self.sorts
    }

    /// The filaments (positions, heights, release times).
    pub fn filaments(&self) -> Filaments<'_> {
        let m = self.entries;
        Filaments {
            x_m: &self.cur.x[..m],
            y_m: &self.cur.y[..m],
            z_m: &self.cur.z[..m],
            birth_s: &self.cur.b[..m],
        }
    }

    /// Filament radius squared at age `age_s`.
    pub fn radius_sq_m2(&self, age_s: f64) -> f64 {
        self.r0_sq + self.gamma * age_s
    }

    /// Current bucket cell size, m (>= 5·R_max + the drift since the last
    /// sort).
    pub fn cell_size_m(&self) -> f64 {
        self.cell_size
    }

    /// Bound on how far (per axis) a filament has strayed from the cell it
    /// is filed under.
    pub fn drift_m(&self) -> f64 {
        self.drift_m
    }

    fn set_cells(&mut self, size: f64) {
        let size = size.max(self.min_cell);
        self.cell_size = size;
        self.inv_cell = 1.0 / size;
        self.ncx = (((self.x1 - self.x0) * self.inv_cell).ceil() as usize).max(1);
        self.ncy = (((self.y1 - self.y0) * self.inv_cell).ceil() as usize).max(1);
    }

    /// Largest filament radius at mission time `t_s` (from the oldest
    /// filament that may still be alive).
    fn r_max_at(&self, t_s: f64) -> f64 {
        let oldest = if self.live > 0 {
            self.oldest_birth_s
        } else {
            t_s
        };
        self.radius_sq_m2(t_s - oldest).sqrt()
    }

    /// Advance every filament by one step in `flow` (sampled at the current
    /// time), release new ones, park those that left, and re-sort when the
    /// bucket invariant would not hold for the next queries.
    pub fn step(&mut self, flow: &FlowField) {
        let (fx0, fy0, _, _) = flow.extent();
        assert!(
            flow.grid_size() == self.flow_nodes && fx0 == self.x0 && fy0 == self.y0,
            "the plume steps in the flow field of its own domain"
        );
        let dt = self.step_s;
        let t_new = self.time_s() + dt;
        let m = self.entries;
        let sd = self.sigma_v * dt.sqrt();
        let szd = self.sigma_z * dt.sqrt();
        let vertical = szd > 0.0;

        // Pass 1: standard-normal kicks, x then y then z, one per entry.
        let kicks = &mut self.kicks;
        self.dispersion_rng.fill(&mut kicks.x[..m]);
        self.dispersion_rng.fill(&mut kicks.y[..m]);
        if vertical {
            self.dispersion_rng.fill(&mut kicks.z[..m]);
        }

        // Pass 2: advection; filaments leaving the domain are parked.
        let margin = self.upper_margin;
        let mv = Move {
            dt,
            sd,
            szd,
            x0: self.x0,
            x1: self.x1 - margin,
            y0: self.y0,
            y1: self.y1 - margin,
        };
        let moved = if vertical {
            mv.advect::<true>(
                self.isa,
                flow.inside_lookup(),
                &mut self.cur,
                m,
                &self.kicks,
            )
        } else {
            mv.advect::<false>(
                self.isa,
                flow.inside_lookup(),
                &mut self.cur,
                m,
                &self.kicks,
            )
        };
        self.live -= moved.left;
        self.removed += moved.left as u64;
        // x + dx rounds to within half an ulp of x + dx: a nanometre covers it.
        self.drift_m += moved.max_step_m + 1e-9;
        self.steps_unsorted += 1;

        let wanted = self.release_rng.poisson(self.release_rate_hz * dt);
        let new = wanted.min((self.capacity - self.live) as u64);
        self.capped += wanted - new;
        self.released += new;
        self.k += 1;
        let new = new as usize;

        // The invariant for the queries until the next step, at t_new.
        let holds = CUTOFF_RADII * self.r_max_at(t_new) + self.drift_m <= self.cell_size;
        if holds && self.steps_unsorted < MAX_STEPS_UNSORTED && m + new <= self.cur.x.len() {
            self.append_new(new, t_new);
        } else {
            self.resort(new, t_new);
        }
        self.live += new;
    }

    /// Release `new` filaments at the source, unsorted after the entries.
    fn append_new(&mut self, new: usize, t_new: f64) {
        let (p0, p1) = (self.entries, self.entries + new);
        let cur = &mut self.cur;
        cur.x[p0..p1].fill(self.source[0]);
        cur.y[p0..p1].fill(self.source[1]);
        cur.z[p0..p1].fill(self.source[2]);
        cur.b[p0..p1].fill(t_new);
        self.entries = p1;
    }

    /// File every live filament and `new` ones released at the source by
    /// bucket, with cells wide enough for `MAX_STEPS_UNSORTED` steps.
    fn resort(&mut self, new: usize, t_new: f64) {
        let m = self.entries;
        let isa = self.isa;
        let (cx, cb) = (&self.cur.x[..m], &self.cur.b[..m]);
        // The oldest live filament first, for the radius bound.
        let oldest = isa.run(
            #[inline(always)]
            || oldest_live(cx, cb),
        );
        self.oldest_birth_s = if oldest.is_finite() { oldest } else { t_new };
        let horizon = t_new + f64::from(MAX_STEPS_UNSORTED) * self.step_s;
        let r_max = self.r_max_at(horizon);
        self.set_cells(CUTOFF_RADII * r_max + DRIFT_ALLOWANCE_M);
        let grid = Buckets {
            x0: self.x0,
            y0: self.y0,
            inv_cell: self.inv_cell,
            ncx: self.ncx,
            ncy: self.ncy,
        };
        let ncells = self.ncx * self.ncy;
        let (cx, cy) = (&self.cur.x[..m], &self.cur.y[..m]);
        let cells = &mut self.cell[..m];
        isa.run(
            #[inline(always)]
            || file_cells(grid, cx, cy, cells),
        );

        // Count per cell into starts[c + 1], a run of equal cells at a
        // time (sorted input is mostly runs; an increment per filament
        // would wait on the previous one's store).
        let starts = &mut self.starts[..=ncells];
        starts.fill(0);
        let (mut run_cell, mut run) = (PARKED, 0u32);
        for &c in self.cell[..m].iter() {
            if c == run_cell {
                run += 1;
            } else if c != PARKED {
                if run_cell != PARKED {
                    starts[run_cell as usize + 1] += run;
                }
                (run_cell, run) = (c, 1);
            }
        }
        if run_cell != PARKED {
            starts[run_cell as usize + 1] += run;
        }
        let src_cell = grid.cell_of(self.source[0], self.source[1]) as usize;
        starts[src_cell + 1] += new as u32;
        // Prefix sums into `starts`, and the write cursors `fill` in the
        // same pass.
        let fill = &mut self.fill[..ncells];
        let mut acc = 0u32;
        for (count, cursor) in starts[1..].iter_mut().zip(fill.iter_mut()) {
            *cursor = acc;
            acc += *count;
            *count = acc;
        }
        let total = acc as usize;
        // Equal-length slices: one bounds check on `p` covers all four.
        let (nx, ny) = (&mut self.next.x[..total], &mut self.next.y[..total]);
        let (nz, nb) = (&mut self.next.z[..total], &mut self.next.b[..total]);
        let cur = &self.cur;
        let (cx, cy, cz, cb) = (&cur.x[..m], &cur.y[..m], &cur.z[..m], &cur.b[..m]);
        // The write cursor of the current run stays in a register.
        let (mut run_cell, mut p) = (PARKED, 0usize);
        for (i, &c) in self.cell[..m].iter().enumerate() {
            // Parked first: the run starts as PARKED, and leading parked
            // entries must not be written (they would index past `total`
            // when the plume empties).
            if c == PARKED {
                continue;
            }
            if c != run_cell {
                if run_cell != PARKED {
                    fill[run_cell as usize] = p as u32;
                }
                (run_cell, p) = (c, fill[c as usize] as usize);
            }
            nx[p] = cx[i];
            ny[p] = cy[i];
            nz[p] = cz[i];
            nb[p] = cb[i];
            p += 1;
        }
        if run_cell != PARKED {
            fill[run_cell as usize] = p as u32;
        }
        let p0 = fill[src_cell] as usize;
        let p1 = p0 + new;
        nx[p0..p1].fill(self.source[0]);
        ny[p0..p1].fill(self.source[1]);
        nz[p0..p1].fill(self.source[2]);
        nb[p0..p1].fill(t_new);
        std::mem::swap(&mut self.cur, &mut self.next);
        self.entries = total;
        self.sorted = total;
        self.drift_m = 0.0;
        self.steps_unsorted = 0;
        self.sorts += 1;
    }

    /// Concentration at `(x, y)` and height `h_m` above the bed, at the
    /// current plume time. Non-finite input gives 0.
    pub fn concentration(&self, x: f64, y: f64, h_m: f64) -> f64 {
        if !(x.is_finite() && y.is_finite() && h_m.is_finite()) || self.live == 0 {
            return 0.0;
        }
        // R² = r2_now - γ·birth
        let r2_now = self.r0_sq + self.gamma * self.time_s();
        let sum_range = |lo: usize, hi: usize| {
            let (xs, ys) = (&self.cur.x[lo..hi], &self.cur.y[lo..hi]);
            let (zs, bs) = (&self.cur.z[lo..hi], &self.cur.b[lo..hi]);
            let mut sum = 0.0;
            for k in 0..xs.len() {
                sum += self.kernel(
                    x - xs[k],
                    y - ys[k],
                    h_m,
                    zs[k],
                    r2_now - self.gamma * bs[k],
                );
            }
            sum
        };
        // The filaments released since the last sort, then the buckets.
        let mut sum = sum_range(self.sorted, self.entries);
        let fi = ((x - self.x0) * self.inv_cell).floor();
        let fj = ((y - self.y0) * self.inv_cell).floor();
        if fi >= -1.0 && fj >= -1.0 && fi <= self.ncx as f64 && fj <= self.ncy as f64 {
            let (fi, fj) = (fi as i64, fj as i64);
            let i0 = (fi - 1).max(0) as usize;
            let i1 = (fi + 1).min(self.ncx as i64 - 1) as usize;
            let j0 = (fj - 1).max(0) as usize;
            let j1 = (fj + 1).min(self.ncy as i64 - 1) as usize;
            if i0 <= i1 {
                for j in j0..=j1 {
                    let lo = self.starts[j * self.ncx + i0] as usize;
                    let hi = self.starts[j * self.ncx + i1 + 1] as usize;
                    sum += sum_range(lo, hi);
                }
            }
        }
        sum * self.q_norm
    }

    /// One filament's contribution (without `q_norm`) at horizontal offset
    /// `(dx, dy)`, height `h_m`, for a filament at height `z` with squared
    /// radius `r2`; 0 beyond the cutoff and for parked filaments (NaN).
    #[inline(always)]
    fn kernel(&self, dx: f64, dy: f64, h_m: f64, z: f64, r2: f64) -> f64 {
        let d2 = dx * dx + dy * dy;
        let dz = h_m - z;
        if d2 + dz * dz < CUTOFF_RADII * CUTOFF_RADII * r2 {
            let inv = 1.0 / r2;
            let zi = h_m + z;
            let e = (-0.5 * (d2 + dz * dz) * inv).exp() + (-0.5 * (d2 + zi * zi) * inv).exp();
            e * inv * inv.sqrt()
        } else {
            0.0
        }
    }

    /// The same sum over every filament without the bucket grid, with or
    /// without the 5R cutoff (for tests of the grid and of the cutoff).
    pub fn concentration_brute_force(&self, x: f64, y: f64, h_m: f64, cutoff: bool) -> f64 {
        let r2_now = self.r0_sq + self.gamma * self.time_s();
        let cut2 = if cutoff {
            CUTOFF_RADII * CUTOFF_RADII
        } else {
            f64::INFINITY
        };
        let mut sum = 0.0;
        for k in 0..self.entries {
            let dx = x - self.cur.x[k];
            let dy = y - self.cur.y[k];
            let dz = h_m - self.cur.z[k];
            let zi = h_m + self.cur.z[k];
            let d2 = dx * dx + dy * dy;
            let r2 = r2_now - self.gamma * self.cur.b[k];
            if d2 + dz * dz < cut2 * r2 {
                let inv = 1.0 / r2;
                let e = (-0.5 * (d2 + dz * dz) * inv).exp() + (-0.5 * (d2 + zi * zi) * inv).exp();
                sum += e * inv * inv.sqrt();
            }
        }
        sum * self.q_norm
    }
}
