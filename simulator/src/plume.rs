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
//!   filaments not released because of it are counted in [`Plume::capped`].
//! * The plume reads only the flow field, never the vehicle: the same seed
//!   gives the same plume whatever the vehicle does.
//! * After every step the filaments are stored sorted by bucket (a uniform
//!   grid of cells at least 5·R_max wide), so a query reads the 3x3 cells
//!   around the point as three contiguous runs. No allocation after
//!   construction.

use std::f64::consts::TAU;

use cpt_protocol::config::OpArea;

use crate::flow::{trunc_i32, FlowField, InsideLookup};
use crate::rng::{Rng, Stream};
use crate::scenario::{Domain, FlowSpec, PlumeSpec};

/// Filaments beyond this many radii are skipped (exp(-12.5) ≈ 4e-6 of peak).
pub const CUTOFF_RADII: f64 = 5.0;
/// Upper bound on bucket cells (sets the smallest cell size).
const MAX_CELLS: f64 = 16_384.0;
const DEAD: u32 = u32::MAX;

/// Read-only view of the live filaments, for plotting.
#[derive(Clone, Copy, Debug)]
pub struct Filaments<'a> {
    pub x_m: &'a [f64],
    pub y_m: &'a [f64],
    /// Height above the bed.
    pub z_m: &'a [f64],
    /// Release time (mission time, s; negative during spin-up).
    pub birth_s: &'a [f64],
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

/// Copy of the bucket geometry for the hot loop.
#[derive(Clone, Copy)]
struct Buckets {
    x0: f64,
    y0: f64,
    inv_cell: f64,
    /// Domain extent in cell units: inside means 0 <= f < w_cells.
    w_cells: f64,
    h_cells: f64,
    ncx: usize,
    ncy: usize,
}

impl Buckets {
    /// Cell of a point, or None when it lies outside the domain. Since
    /// `w_cells <= ncx`, a point inside truncates to a valid column.
    #[inline(always)]
    fn cell_if_inside(&self, x: f64, y: f64) -> Option<u32> {
        let fx = (x - self.x0) * self.inv_cell;
        let fy = (y - self.y0) * self.inv_cell;
        if fx >= 0.0 && fx < self.w_cells && fy >= 0.0 && fy < self.h_cells {
            Some(trunc_i32(fy) as u32 * self.ncx as u32 + trunc_i32(fx) as u32)
        } else {
            None
        }
    }

    /// Cell of a point inside the domain.
    #[inline(always)]
    fn cell_of(&self, x: f64, y: f64) -> u32 {
        // f64 -> u32 converts with one instruction; -> usize needs two.
        let i = (((x - self.x0) * self.inv_cell) as u32).min(self.ncx as u32 - 1);
        let j = (((y - self.y0) * self.inv_cell) as u32).min(self.ncy as u32 - 1);
        j * self.ncx as u32 + i
    }
}

/// Parameters of one advection pass.
#[derive(Clone, Copy)]
struct Move {
    dt: f64,
    sd: f64,
    szd: f64,
    grid: Buckets,
}

impl Move {
    /// Move every filament by flow + kicks (`PER` = 2 horizontal, 3 with
    /// the vertical walk), mark the ones that left as DEAD, count the rest
    /// per cell into `starts[c + 1]`. Returns the number alive.
    #[inline(always)]
    fn advect<const PER: usize>(
        &self,
        flow: InsideLookup<'_>,
        soa: &mut Soa,
        cells: &mut [u32],
        kicks: &[f64],
        starts: &mut [u32],
    ) -> usize {
        let n = cells.len();
        let xs = &mut soa.x[..n];
        let ys = &mut soa.y[..n];
        let zs = &mut soa.z[..n];
        let kicks = &kicks[..PER * n];
        let (dt, sd, szd, grid) = (self.dt, self.sd, self.szd, self.grid);
        let mut alive = 0usize;
        for (i, k) in kicks.chunks_exact(PER).enumerate() {
            let (x, y) = (xs[i], ys[i]);
            let [u, v] = flow.uv(x, y);
            let nx = x + u * dt + sd * k[0];
            let ny = y + v * dt + sd * k[1];
            xs[i] = nx;
            ys[i] = ny;
            if PER == 3 {
                zs[i] = (zs[i] + szd * k[PER - 1]).abs();
            }
            match grid.cell_if_inside(nx, ny) {
                Some(c) => {
                    cells[i] = c;
                    starts[c as usize + 1] += 1;
                    alive += 1;
                }
                None => cells[i] = DEAD,
            }
        }
        alive
    }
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
    capacity: usize,
    n: usize,
    cur: Soa,
    next: Soa,
    cell: Vec<u32>,
    /// Dispersion kicks of one step (3 per filament).
    kicks: Vec<f64>,
    /// Bucket grid of the current arrangement.
    cell_size: f64,
    inv_cell: f64,
    ncx: usize,
    ncy: usize,
    min_cell: f64,
    /// starts[c]..starts[c+1] are the filaments of cell c.
    starts: Vec<u32>,
    fill: Vec<u32>,
    oldest_birth_s: f64,
    k: i64,
    t_start_s: f64,
    released: u64,
    removed: u64,
    capped: u64,
    release_rng: Rng,
    dispersion_rng: Rng,
}

impl Plume {
    /// An empty plume at mission time `t_start_s`. The specs must have
    /// passed validation.
    pub fn new(
        oparea: &OpArea,
        flow: &FlowSpec,
        spec: &PlumeSpec,
        step_s: f64,
        t_start_s: f64,
        seed: u64,
    ) -> Plume {
        let d = Domain::new(oparea, flow);
        let (w, h) = (d.x1 - d.x0, d.y1 - d.y0);
        let capacity = spec.capacity(w.hypot(h), flow.mean_speed_mps);
        let min_cell = (CUTOFF_RADII * spec.r0_sq_m2.sqrt()).max((w * h / MAX_CELLS).sqrt());
        let max_cells = ((w / min_cell).ceil() as usize + 1) * ((h / min_cell).ceil() as usize + 1);
        let mut p = Plume {
            source: [spec.source_x_m, spec.source_y_m, spec.source_altitude_m],
            q_norm: spec.q_per_filament / TAU.powf(1.5),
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
            capacity,
            n: 0,
            cur: Soa::with_len(capacity),
            next: Soa::with_len(capacity),
            cell: vec![DEAD; capacity],
            kicks: vec![0.0; 3 * capacity],
            cell_size: min_cell,
            inv_cell: 1.0 / min_cell,
            ncx: 1,
            ncy: 1,
            min_cell,
            starts: vec![0; max_cells + 1],
            fill: vec![0; max_cells],
            oldest_birth_s: t_start_s,
            k: 0,
            t_start_s,
            released: 0,
            removed: 0,
            capped: 0,
            release_rng: Rng::new(seed, Stream::Release),
            dispersion_rng: Rng::new(seed, Stream::Dispersion),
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
        self.n
    }

    pub fn counts(&self) -> PlumeCounts {
        PlumeCounts {
            live: self.n,
            capacity: self.capacity,
            released: self.released,
            removed: self.removed,
            capped: self.capped,
        }
    }

    /// Live filaments (positions, heights, release times).
    pub fn filaments(&self) -> Filaments<'_> {
        let n = self.n;
        Filaments {
            x_m: &self.cur.x[..n],
            y_m: &self.cur.y[..n],
            z_m: &self.cur.z[..n],
            birth_s: &self.cur.b[..n],
        }
    }

    /// Filament radius squared at age `age_s`.
    pub fn radius_sq_m2(&self, age_s: f64) -> f64 {
        self.r0_sq + self.gamma * age_s
    }

    /// Current bucket cell size, m (>= 5·R_max).
    pub fn cell_size_m(&self) -> f64 {
        self.cell_size
    }

    fn set_cells(&mut self, size: f64) {
        let size = size.max(self.min_cell);
        self.cell_size = size;
        self.inv_cell = 1.0 / size;
        self.ncx = (((self.x1 - self.x0) * self.inv_cell).ceil() as usize).max(1);
        self.ncy = (((self.y1 - self.y0) * self.inv_cell).ceil() as usize).max(1);
    }

    /// Advance every filament by one step in `flow` (sampled at the current
    /// time), release new ones, drop those that left, and re-bucket.
    pub fn step(&mut self, flow: &FlowField) {
        let dt = self.step_s;
        let t_new = self.time_s() + dt;
        // Cells must be >= 5 R_max after this step; the oldest surviving
        // filament is no older than the oldest before the step.
        let oldest = if self.n > 0 {
            self.oldest_birth_s
        } else {
            t_new
        };
        let r_max = self.radius_sq_m2(t_new - oldest).sqrt();
        self.set_cells(CUTOFF_RADII * r_max);
        let ncells = self.ncx * self.ncy;
        let n = self.n;

        // Hot loop on locals only, so the random state and the slice bounds
        // stay in registers (a field of `self` may alias the arrays).
        let grid = Buckets {
            x0: self.x0,
            y0: self.y0,
            inv_cell: self.inv_cell,
            w_cells: (self.x1 - self.x0) * self.inv_cell,
            h_cells: (self.y1 - self.y0) * self.inv_cell,
            ncx: self.ncx,
            ncy: self.ncy,
        };
        let sd = self.sigma_v * dt.sqrt();
        let szd = self.sigma_z * dt.sqrt();
        let vertical = szd > 0.0;

        // Pass 1: standard-normal kicks, in filament order (x, y[, z]), in
        // a tight loop that keeps the random state in registers.
        let per = if vertical { 3 } else { 2 };
        let kicks = &mut self.kicks[..per * n];
        self.dispersion_rng.fill_normals(kicks);

        // Pass 2: advection, removal and bucket counts.
        let starts = &mut self.starts[..=ncells];
        starts.fill(0);
        let mv = Move { dt, sd, szd, grid };
        let alive = if vertical {
            mv.advect::<3>(
                flow.inside_lookup(),
                &mut self.cur,
                &mut self.cell[..n],
                kicks,
                starts,
            )
        } else {
            mv.advect::<2>(
                flow.inside_lookup(),
                &mut self.cur,
                &mut self.cell[..n],
                kicks,
                starts,
            )
        };
        self.removed += (n - alive) as u64;

        let wanted = self.release_rng.poisson(self.release_rate_hz * dt);
        let room = (self.capacity - alive) as u64;
        let new = wanted.min(room);
        self.capped += wanted - new;
        self.released += new;
        let src_cell = grid.cell_of(self.source[0], self.source[1]) as usize;
        let starts = &mut self.starts[..=ncells];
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
        let total = alive + new as usize;
        // Equal-length slices: one bounds check on `p` covers all four.
        let (nx, ny) = (&mut self.next.x[..total], &mut self.next.y[..total]);
        let (nz, nb) = (&mut self.next.z[..total], &mut self.next.b[..total]);
        let cur = &self.cur;
        let (cx, cy, cz, cb) = (&cur.x[..n], &cur.y[..n], &cur.z[..n], &cur.b[..n]);
        let mut oldest_alive = if new > 0 { t_new } else { f64::INFINITY };
        for (i, &c) in self.cell[..n].iter().enumerate() {
            if c == DEAD {
                continue;
            }
            let p = fill[c as usize] as usize;
            fill[c as usize] += 1;
            if p >= total {
                unreachable!("bucket prefix sums exceed the population");
            }
            let b = cb[i];
            nx[p] = cx[i];
            ny[p] = cy[i];
            nz[p] = cz[i];
            nb[p] = b;
            if b < oldest_alive {
                oldest_alive = b;
            }
        }
        let next = &mut self.next;
        let p0 = fill[src_cell] as usize;
        let p1 = p0 + new as usize;
        next.x[p0..p1].fill(self.source[0]);
        next.y[p0..p1].fill(self.source[1]);
        next.z[p0..p1].fill(self.source[2]);
        next.b[p0..p1].fill(t_new);
        std::mem::swap(&mut self.cur, &mut self.next);
        self.n = total;
        self.oldest_birth_s = if self.n > 0 { oldest_alive } else { t_new };
        self.k += 1;
    }

    /// Concentration at `(x, y)` and height `h_m` above the bed, at the
    /// current plume time. Non-finite input gives 0.
    pub fn concentration(&self, x: f64, y: f64, h_m: f64) -> f64 {
        if !(x.is_finite() && y.is_finite() && h_m.is_finite()) || self.n == 0 {
            return 0.0;
        }
        let fi = ((x - self.x0) * self.inv_cell).floor();
        let fj = ((y - self.y0) * self.inv_cell).floor();
        if fi < -1.0 || fj < -1.0 || fi > self.ncx as f64 || fj > self.ncy as f64 {
            return 0.0;
        }
        let (fi, fj) = (fi as i64, fj as i64);
        let i0 = (fi - 1).max(0) as usize;
        let i1 = (fi + 1).min(self.ncx as i64 - 1) as usize;
        let j0 = (fj - 1).max(0) as usize;
        let j1 = (fj + 1).min(self.ncy as i64 - 1) as usize;
        if i0 > i1 || j0 > j1 {
            return 0.0;
        }
        // R² = r2_now - γ·birth
        let r2_now = self.r0_sq + self.gamma * self.time_s();
        let cut2 = CUTOFF_RADII * CUTOFF_RADII;
        let (xs, ys, zs, bs) = (&self.cur.x, &self.cur.y, &self.cur.z, &self.cur.b);
        let mut sum = 0.0;
        for j in j0..=j1 {
            let lo = self.starts[j * self.ncx + i0] as usize;
            let hi = self.starts[j * self.ncx + i1 + 1] as usize;
            for k in lo..hi {
                let dx = x - xs[k];
                let dy = y - ys[k];
                let dz = h_m - zs[k];
                let d2 = dx * dx + dy * dy;
                let r2 = r2_now - self.gamma * bs[k];
                if d2 + dz * dz < cut2 * r2 {
                    let inv = 1.0 / r2;
                    let zi = h_m + zs[k];
                    let e =
                        (-0.5 * (d2 + dz * dz) * inv).exp() + (-0.5 * (d2 + zi * zi) * inv).exp();
                    sum += e * inv * inv.sqrt();
                }
            }
        }
        sum * self.q_norm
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
        for k in 0..self.n {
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
