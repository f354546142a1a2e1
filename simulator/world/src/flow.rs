//! Flow field after Farrell et al. (2002): a 2-D grid of velocities advanced
//! by advection–diffusion, driven from the four corners by coloured noise.
//!
//! Contract:
//! * The grid covers the OpArea plus `flow.grid_margin_m` at spacing Δ;
//!   [`FlowField::velocity_at`] interpolates bilinearly and clamps outside.
//! * Corner boundary values are the mean flow plus eight independent
//!   second-order coloured-noise channels integrated Euler–Maruyama (noise
//!   scaled by sqrt(h)), each with stationary std `G·sqrt(ω/(4ζ))` = the
//!   configured corner std, independent of the step. Edges are linear
//!   between corners.
//! * Interior nodes follow
//!   `du/dt = -(u du/dx + v du/dy) + 0.5 K (d2u/dx2 + d2u/dy2)` (same for v),
//!   first-order upwind advection and central diffusion, explicit, with the
//!   number of substeps per step chosen at construction so the scheme stays
//!   stable (see `scenario::flow_substeps`).
//! * Uses only its own random stream; never reads the vehicle.
//! * No allocation after construction.

use cpt_protocol::angle::unit_of_compass_deg;
use cpt_protocol::config::OpArea;

use crate::isa::Isa;
use crate::rng::{Rng, Stream};
use crate::scenario::{flow_substeps, Domain, FlowSpec};

/// Noise sub-step bound: ω·h stays below this inside the shaping filter so
/// its stationary std is within a fraction of a percent of the analytic one
/// at any flow step.
const NOISE_OMEGA_H_MAX: f64 = 0.02;

/// A velocity in the local frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Velocity {
    pub east_mps: f64,
    pub north_mps: f64,
}

impl Velocity {
    pub fn speed_mps(&self) -> f64 {
        self.east_mps.hypot(self.north_mps)
    }

    /// Compass direction the velocity points toward.
    pub fn direction_deg(&self) -> f64 {
        cpt_protocol::angle::compass_deg_of(self.east_mps, self.north_mps)
    }
}

/// Second-order shaping filter for the eight corner channels:
/// `dx0 = x1 dt; dx1 = -(ω² x0 + 2ζω x1) dt + G ω² dW`.
#[derive(Clone, Debug)]
pub struct CornerNoise {
    omega: f64,
    zeta: f64,
    gain: f64,
    /// (x0, x1) per channel: corners (x0,y0), (x1,y0), (x0,y1), (x1,y1),
    /// each with an east and a north channel.
    state: [[f64; 2]; 8],
}

impl CornerNoise {
    /// Filter with stationary std `std_mps`, natural period `period_s` and
    /// damping `zeta`; states drawn from the stationary distribution.
    pub fn new(std_mps: f64, period_s: f64, zeta: f64, rng: &mut Rng) -> CornerNoise {
        let omega = std::f64::consts::TAU / period_s;
        let gain = std_mps / (omega / (4.0 * zeta)).sqrt();
        let mut state = [[0.0; 2]; 8];
        for s in &mut state {
            s[0] = std_mps * rng.normal();
            s[1] = omega * std_mps * rng.normal();
        }
        CornerNoise {
            omega,
            zeta,
            gain,
            state,
        }
    }

    /// Stationary std `G·sqrt(ω/(4ζ))`.
    pub fn stationary_std(&self) -> f64 {
        self.gain * (self.omega / (4.0 * self.zeta)).sqrt()
    }

    /// Advance every channel by `h` seconds (internally sub-stepped).
    pub fn advance(&mut self, h: f64, rng: &mut Rng) {
        let n = ((self.omega * h / NOISE_OMEGA_H_MAX).ceil() as usize).max(1);
        let hs = h / n as f64;
        let w2 = self.omega * self.omega;
        let damp = 2.0 * self.zeta * self.omega;
        let kick = self.gain * w2 * hs.sqrt();
        for _ in 0..n {
            for s in &mut self.state {
                // Semi-implicit Euler–Maruyama: velocity first, then position
                // with the new velocity (stable for undamped oscillation too).
                s[1] += -(w2 * s[0] + damp * s[1]) * hs + kick * rng.normal();
                s[0] += s[1] * hs;
            }
        }
    }

    /// Current value of channel `c` (0..8).
    pub fn value(&self, c: usize) -> f64 {
        self.state[c][0]
    }
}

/// The gridded flow field.
#[derive(Clone, Debug)]
pub struct FlowField {
    nx: usize,
    ny: usize,
    x0: f64,
    y0: f64,
    spacing: f64,
    inv_spacing: f64,
    /// Node velocities (east, north), row-major (j * nx + i).
    uv: Vec<[f64; 2]>,
    scratch: Vec<[f64; 2]>,
    mean_speed_mps: f64,
    direction0_deg: f64,
    tide_dps: f64,
    half_k: f64,
    step_s: f64,
    substeps: usize,
    noise: Option<CornerNoise>,
    /// Steps taken; time = t_start_s + k * step_s.
    k: i64,
    t_start_s: f64,
    rng: Rng,
    isa: Isa,
}

impl FlowField {
    /// A field over `oparea` plus the margin, at time `t_start_s` (mission
    /// time, negative during spin-up), advanced in steps of `step_s`.
    /// The spec must have passed validation.
    pub fn new(oparea: &OpArea, spec: &FlowSpec, step_s: f64, t_start_s: f64, seed: u64) -> Self {
        let d = Domain::new(oparea, spec);
        let (nx, ny) = d.node_counts().unwrap_or((2, 2));
        let mut rng = Rng::new(seed, Stream::FlowNoise);
        let noise = spec.meander.as_ref().map(|m| {
            CornerNoise::new(
                m.corner_std_for(spec.mean_speed_mps),
                m.period_s,
                m.damping,
                &mut rng,
            )
        });
        let mut f = FlowField {
            nx,
            ny,
            x0: d.x0,
            y0: d.y0,
            spacing: spec.grid_spacing_m,
            inv_spacing: 1.0 / spec.grid_spacing_m,
            uv: vec![[0.0; 2]; nx * ny],
            scratch: vec![[0.0; 2]; nx * ny],
            mean_speed_mps: spec.mean_speed_mps,
            direction0_deg: spec.direction_deg,
            tide_dps: spec.tide_rotation_dph.unwrap_or(0.0) / 3600.0,
            half_k: 0.5 * spec.diffusivity_m2ps,
            step_s,
            substeps: flow_substeps(spec, step_s).unwrap_or(1).max(1),
            noise,
            k: 0,
            t_start_s,
            rng,
            isa: Isa::detect(),
        };
        // Start from the bilinear blend of the corners everywhere.
        let c = f.corners(t_start_s);
        for j in 0..ny {
            let ty = j as f64 / (ny - 1) as f64;
            for i in 0..nx {
                let tx = i as f64 / (nx - 1) as f64;
                let mut v = [0.0; 2];
                for (comp, out) in v.iter_mut().enumerate() {
                    let bottom = lerp(c[0][comp], c[1][comp], tx);
                    let top = lerp(c[2][comp], c[3][comp], tx);
                    *out = lerp(bottom, top, ty);
                }
                f.uv[j * nx + i] = v;
            }
        }
        f
    }

    /// Current time, s (mission time).
    pub fn time_s(&self) -> f64 {
        self.t_start_s + self.k as f64 * self.step_s
    }

    pub fn step_s(&self) -> f64 {
        self.step_s
    }

    pub fn substeps(&self) -> usize {
        self.substeps
    }

    /// Grid extent: (x0, y0, x1, y1) of the nodes.
    pub fn extent(&self) -> (f64, f64, f64, f64) {
        (
            self.x0,
            self.y0,
            self.x0 + (self.nx - 1) as f64 * self.spacing,
            self.y0 + (self.ny - 1) as f64 * self.spacing,
        )
    }

    pub fn grid_size(&self) -> (usize, usize) {
        (self.nx, self.ny)
    }

    /// Mean-flow direction (compass, toward) at time `t_s`.
    pub fn mean_direction_deg_at(&self, t_s: f64) -> f64 {
        cpt_protocol::angle::wrap_deg_360(self.direction0_deg + self.tide_dps * t_s)
    }

    /// Mean flow at time `t_s`.
    pub fn mean_velocity_at(&self, t_s: f64) -> Velocity {
        let (e, n) = unit_of_compass_deg(self.mean_direction_deg_at(t_s));
        Velocity {
            east_mps: self.mean_speed_mps * e,
            north_mps: self.mean_speed_mps * n,
        }
    }

    pub fn noise(&self) -> Option<&CornerNoise> {
        self.noise.as_ref()
    }

    /// Corner velocities at time `t_s`: mean + noise.
    fn corners(&self, t_s: f64) -> [[f64; 2]; 4] {
        let m = self.mean_velocity_at(t_s);
        let mut c = [[m.east_mps, m.north_mps]; 4];
        if let Some(n) = &self.noise {
            for (k, corner) in c.iter_mut().enumerate() {
                corner[0] += n.value(2 * k);
                corner[1] += n.value(2 * k + 1);
            }
        }
        c
    }

    fn set_boundary(&mut self, t_s: f64) {
        let c = self.corners(t_s);
        let (nx, ny) = (self.nx, self.ny);
        let blend = |a: [f64; 2], b: [f64; 2], t: f64| [lerp(a[0], b[0], t), lerp(a[1], b[1], t)];
        for i in 0..nx {
            let tx = i as f64 / (nx - 1) as f64;
            self.uv[i] = blend(c[0], c[1], tx);
            self.uv[(ny - 1) * nx + i] = blend(c[2], c[3], tx);
        }
        for j in 0..ny {
            let ty = j as f64 / (ny - 1) as f64;
            self.uv[j * nx] = blend(c[0], c[2], ty);
            self.uv[j * nx + nx - 1] = blend(c[1], c[3], ty);
        }
    }

    /// Compile the grid updates for variant `isa` (or [`Isa::Portable`]
    /// when the CPU lacks it); results never depend on it.
    pub fn use_isa(&mut self, isa: Isa) {
        self.isa = isa.or_portable();
    }

    /// Advance the field by one step.
    pub fn advance(&mut self) {
        // The stencil in source order, compiled for
        // the CPU's vector unit (the same results: see `isa`).
        let isa = self.isa;
        isa.run(
            #[inline(always)]
            || self.advance_inner(),
        );
    }

    #[inline(always)]
    fn advance_inner(&mut self) {
        let h = self.step_s / self.substeps as f64;
        let t0 = self.time_s();
        for s in 0..self.substeps {
            self.interior_update(h);
            if let Some(n) = &mut self.noise {
                n.advance(h, &mut self.rng);
            }
            self.set_boundary(t0 + (s + 1) as f64 * h);
        }
        self.k += 1;
    }

    /// Lookup view for the plume's hot loop (copied into registers).
    #[inline(always)]
    pub(crate) fn inside_lookup(&self) -> InsideLookup<'_> {
        InsideLookup {
            x0: self.x0,
            y0: self.y0,
            inv_spacing: self.inv_spacing,
            nx: self.nx,
            cells_x: self.nx - 1,
            cells_y: self.ny - 1,
            uv: &self.uv,
        }
    }

    #[inline(always)]
    fn interior_update(&mut self, h: f64) {
        let (nx, ny) = (self.nx, self.ny);
        let inv = self.inv_spacing;
        let diff = self.half_k * inv * inv;
        self.scratch.copy_from_slice(&self.uv);
        let (hi, hd) = (h * inv, h * diff);
        for j in 1..ny.saturating_sub(1) {
            // Row slices, so the inner loop has no index arithmetic and
            // vectorises; both upwind differences are computed and one is
            // selected (the same values as a branch).
            let (s_row, c_row, n_row) = (
                &self.uv[(j - 1) * nx..j * nx],
                &self.uv[j * nx..(j + 1) * nx],
                &self.uv[(j + 1) * nx..(j + 2) * nx],
            );
            let out_row = &mut self.scratch[j * nx + 1..(j + 1) * nx - 1];
            for (i, out) in out_row.iter_mut().enumerate() {
                let (w, here, e) = (c_row[i], c_row[i + 1], c_row[i + 2]);
                let (s, n) = (s_row[i + 1], n_row[i + 1]);
                let (u, v) = (here[0], here[1]);
                for k in 0..2 {
                    let back_x = here[k] - w[k];
                    let fwd_x = e[k] - here[k];
                    let ddx = if u > 0.0 { back_x } else { fwd_x };
                    let back_y = here[k] - s[k];
                    let fwd_y = n[k] - here[k];
                    let ddy = if v > 0.0 { back_y } else { fwd_y };
                    let lap = w[k] + e[k] + s[k] + n[k] - 4.0 * here[k];
                    out[k] = here[k] - hi * (u * ddx + v * ddy) + hd * lap;
                }
            }
        }
        std::mem::swap(&mut self.uv, &mut self.scratch);
    }

    /// Velocity at `(x, y)` by bilinear interpolation; positions outside the
    /// grid take the value at the nearest edge.
    #[inline(always)]
    pub fn velocity_at(&self, x: f64, y: f64) -> Velocity {
        let [e, n] = self.uv_at(x, y);
        Velocity {
            east_mps: e,
            north_mps: n,
        }
    }

    #[inline(always)]
    pub(crate) fn uv_at(&self, x: f64, y: f64) -> [f64; 2] {
        let fx = ((x - self.x0) * self.inv_spacing).clamp(0.0, (self.nx - 1) as f64);
        let fy = ((y - self.y0) * self.inv_spacing).clamp(0.0, (self.ny - 1) as f64);
        // f64 -> u32 converts with one instruction; -> usize needs two.
        let i = (fx as u32 as usize).min(self.nx - 2);
        let j = (fy as u32 as usize).min(self.ny - 2);
        let tx = fx - i as f64;
        let ty = fy - j as f64;
        bilinear(&self.uv, self.nx, j * self.nx + i, tx, ty)
    }
}

/// Bilinear interpolation in the cell whose lower-left node is `c` of a
/// row-major grid `nx` nodes wide, at fractions `(tx, ty)`; the one
/// formula of both lookups (and, lane by lane, of the plume's vector
/// kernels), so all give the same bits.
#[inline(always)]
fn bilinear(uv: &[[f64; 2]], nx: usize, c: usize, tx: f64, ty: f64) -> [f64; 2] {
    let (a, b) = (uv[c], uv[c + 1]);
    let (d, e) = (uv[c + nx], uv[c + nx + 1]);
    let mut out = [0.0; 2];
    for k in 0..2 {
        let lo = a[k] + tx * (b[k] - a[k]);
        let hi = d[k] + tx * (e[k] - d[k]);
        out[k] = lo + ty * (hi - lo);
    }
    out
}

/// [`FlowField::velocity_at`] for points known to lie inside the grid (the
/// plume's hot loop): no clamping; the same operations in the same order,
/// so both give bit-identical values.
#[derive(Clone, Copy)]
pub(crate) struct InsideLookup<'a> {
    pub(crate) x0: f64,
    pub(crate) y0: f64,
    pub(crate) inv_spacing: f64,
    /// Nodes per row.
    pub(crate) nx: usize,
    /// Cells per row and per column (nodes - 1; the x86 kernels' bounds).
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    pub(crate) cells_x: usize,
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    pub(crate) cells_y: usize,
    /// Node velocities (east, north), row-major.
    pub(crate) uv: &'a [[f64; 2]],
}

impl InsideLookup<'_> {
    /// Velocity at `(x, y)`, which must lie inside the grid (a point
    /// outside gives a finite value from the wrong cell, or panics on the
    /// bounds check; never undefined behaviour).
    #[inline(always)]
    pub(crate) fn uv(&self, x: f64, y: f64) -> [f64; 2] {
        let fx = (x - self.x0) * self.inv_spacing;
        let fy = (y - self.y0) * self.inv_spacing;
        let i = trunc_i32(fx);
        let j = trunc_i32(fy);
        let tx = fx - f64::from(i);
        let ty = fy - f64::from(j);
        let c = j as u32 as usize * self.nx + i as u32 as usize;
        bilinear(self.uv, self.nx, c, tx, ty)
    }
}

/// `f` truncated toward zero, for an index: one `cvttsd2si` instead of the
/// saturating `as` sequence. A value outside the i32 range (or NaN) gives
/// `i32::MIN`, which as an index every bounds check rejects.
#[inline(always)]
pub(crate) fn trunc_i32(f: f64) -> i32 {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_cvttsd_si32, _mm_set_sd};
        // SAFETY: SSE2 is part of the x86_64 baseline; the instruction is
        // defined for every input.
        unsafe { _mm_cvttsd_si32(_mm_set_sd(f)) }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        f as i32
    }
}

fn lerp(a: f64, b: f64, t: f64) -> f64 {
    a + (b - a) * t
}
