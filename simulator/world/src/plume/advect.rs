//! One advection pass over the filaments: move by the flow (bilinear in
//! the flow grid's cell) plus the dispersion kicks, park the filaments that
//! leave the domain, and bound the largest displacement. A portable loop and
//! AVX2 / AVX-512 variants that perform the same IEEE operations lane by
//! lane, so every variant gives the same bits (`tests/plume_physics.rs`
//! compares them).

use crate::flow::InsideLookup;
use crate::isa::Isa;

use super::{Kicks, Soa};

/// Parameters of one advection pass.
#[derive(Clone, Copy)]
pub(super) struct Move {
    pub(super) dt: f64,
    pub(super) sd: f64,
    pub(super) szd: f64,
    /// The domain, its upper edges pulled in by a millionth of a flow cell
    /// so that a point inside always indexes a valid flow cell.
    pub(super) x0: f64,
    pub(super) x1: f64,
    pub(super) y0: f64,
    pub(super) y1: f64,
}

/// What one advection pass did.
pub(super) struct Moved {
    /// Filaments that left the domain (now parked).
    pub(super) left: usize,
    /// Largest |displacement| along either axis.
    pub(super) max_step_m: f64,
}

impl Moved {
    const NONE: Moved = Moved {
        left: 0,
        max_step_m: 0.0,
    };

    /// Both passes together.
    fn and(self, other: Moved) -> Moved {
        Moved {
            left: self.left + other.left,
            max_step_m: larger(other.max_step_m, self.max_step_m),
        }
    }
}

/// `a > b ? a : b`: the compare every variant uses for the largest step
/// (x86's maxsd/maxpd with the new value first).
#[inline(always)]
fn larger(a: f64, b: f64) -> f64 {
    if a > b {
        a
    } else {
        b
    }
}

/// What the vector variants rely on for their raw loads, stores and
/// gathers over entries `..m`.
#[cfg(target_arch = "x86_64")]
fn check_vector_bounds(flow: &InsideLookup<'_>, soa: &Soa, m: usize, kicks: &Kicks) {
    assert!(
        soa.x.len() >= m && soa.y.len() >= m && soa.z.len() >= m,
        "filament arrays shorter than the entries"
    );
    assert!(kicks.x.len() >= m && kicks.y.len() >= m && kicks.z.len() >= m);
    assert!(
        flow.uv.len() * 2 < i32::MAX as usize,
        "flow grid too large to gather"
    );
    assert!(
        flow.cells_x >= 1
            && flow.cells_y >= 1
            && flow.cells_x < flow.nx
            && (flow.cells_y + 1) * flow.nx <= flow.uv.len(),
        "flow grid of at least 2 x 2 nodes"
    );
}

impl Move {
    /// Move every unparked filament by flow + kicks (`VERTICAL`: with the
    /// vertical walk) and park the ones that left the domain.
    #[inline(always)]
    pub(super) fn advect<const VERTICAL: bool>(
        &self,
        isa: Isa,
        flow: InsideLookup<'_>,
        soa: &mut Soa,
        m: usize,
        kicks: &Kicks,
    ) -> Moved {
        // The vector variants move whole vectors of entries; the rest goes
        // through the portable loop.
        let (done, head) = match isa {
            Isa::Portable => (0, Moved::NONE),
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `Plume` keeps a variant only when the CPU reports the
            // features it was compiled for.
            Isa::Avx2 => unsafe { self.advect_avx2::<VERTICAL>(flow, soa, m, kicks) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above.
            Isa::Avx512 => unsafe { self.advect_avx512::<VERTICAL>(flow, soa, m, kicks) },
        };
        head.and(self.advect_portable::<VERTICAL>(flow, soa, done, m, kicks))
    }

    /// The portable variant, over entries `from..to`.
    #[inline(always)]
    fn advect_portable<const VERTICAL: bool>(
        &self,
        flow: InsideLookup<'_>,
        soa: &mut Soa,
        from: usize,
        to: usize,
        kicks: &Kicks,
    ) -> Moved {
        let xs = &mut soa.x[from..to];
        let ys = &mut soa.y[from..to];
        let zs = &mut soa.z[from..to];
        let (kx, ky, kz) = (&kicks.x[from..to], &kicks.y[from..to], &kicks.z[from..to]);
        let (dt, sd, szd) = (self.dt, self.sd, self.szd);
        let mut left = 0usize;
        // Two chains of plain compares (maxsd): `f64::max`'s NaN handling
        // in one chain cost more than the rest of the loop.
        let (mut max_dx, mut max_dy) = (0.0f64, 0.0f64);
        for i in 0..xs.len() {
            let (x, y) = (xs[i], ys[i]);
            if x.is_nan() {
                continue; // parked
            }
            let [u, v] = flow.uv(x, y);
            let dx = u * dt + sd * kx[i];
            let dy = v * dt + sd * ky[i];
            let (adx, ady) = (dx.abs(), dy.abs());
            max_dx = larger(adx, max_dx);
            max_dy = larger(ady, max_dy);
            let (nx, ny) = (x + dx, y + dy);
            if VERTICAL {
                zs[i] = (zs[i] + szd * kz[i]).abs();
            }
            if nx >= self.x0 && nx < self.x1 && ny >= self.y0 && ny < self.y1 {
                xs[i] = nx;
                ys[i] = ny;
            } else {
                xs[i] = f64::NAN;
                left += 1;
            }
        }
        Moved {
            left,
            max_step_m: larger(max_dx, max_dy),
        }
    }

    /// AVX2 variant: four filaments per iteration, otherwise as the
    /// AVX-512 one (masks are vectors, not mask registers). Moves the
    /// entries below the returned count (a multiple of 4).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn advect_avx2<const VERTICAL: bool>(
        &self,
        flow: InsideLookup<'_>,
        soa: &mut Soa,
        m: usize,
        kicks: &Kicks,
    ) -> (usize, Moved) {
        use std::arch::x86_64::*;
        const W: usize = 4;
        let full = m - m % W;
        check_vector_bounds(&flow, soa, m, kicks);
        let mut left = 0usize;
        // SAFETY: as in `advect_avx512`.
        let max_step = unsafe {
            let (xs, ys, zs) = (soa.x.as_mut_ptr(), soa.y.as_mut_ptr(), soa.z.as_mut_ptr());
            let (kx, ky, kz) = (kicks.x.as_ptr(), kicks.y.as_ptr(), kicks.z.as_ptr());
            let uv = flow.uv.as_ptr().cast::<f64>();
            let row = 2 * flow.nx; // f64 per node row
            let (cells_x, cells_y) = (
                _mm_set1_epi32(flow.cells_x as i32),
                _mm_set1_epi32(flow.cells_y as i32),
            );
            let minus_one = _mm_set1_epi32(-1);
            let nx = _mm_set1_epi32(flow.nx as i32);
            let (fx0, fy0, finv) = (
                _mm256_set1_pd(flow.x0),
                _mm256_set1_pd(flow.y0),
                _mm256_set1_pd(flow.inv_spacing),
            );
            let (dt, sd, szd) = (
                _mm256_set1_pd(self.dt),
                _mm256_set1_pd(self.sd),
                _mm256_set1_pd(self.szd),
            );
            let (x0, x1) = (_mm256_set1_pd(self.x0), _mm256_set1_pd(self.x1));
            let (y0, y1) = (_mm256_set1_pd(self.y0), _mm256_set1_pd(self.y1));
            let nan = _mm256_set1_pd(f64::NAN);
            let sign = _mm256_set1_pd(-0.0);
            let zero = _mm256_setzero_pd();
            let mut mx = zero;
            let mut my = zero;
            let mut i = 0;
            while i < full {
                let x = _mm256_loadu_pd(xs.add(i));
                let y = _mm256_loadu_pd(ys.add(i));
                let live = _mm256_cmp_pd::<_CMP_ORD_Q>(x, x);
                let fx = _mm256_mul_pd(_mm256_sub_pd(x, fx0), finv);
                let fy = _mm256_mul_pd(_mm256_sub_pd(y, fy0), finv);
                let ix = _mm256_cvttpd_epi32(fx);
                let iy = _mm256_cvttpd_epi32(fy);
                let tx = _mm256_sub_pd(fx, _mm256_cvtepi32_pd(ix));
                let ty = _mm256_sub_pd(fy, _mm256_cvtepi32_pd(iy));
                // 0 <= i < cells (signed compares: the counts are < 2^31).
                let in_x =
                    _mm_and_si128(_mm_cmpgt_epi32(ix, minus_one), _mm_cmplt_epi32(ix, cells_x));
                let in_y =
                    _mm_and_si128(_mm_cmpgt_epi32(iy, minus_one), _mm_cmplt_epi32(iy, cells_y));
                let ok = _mm_and_si128(in_x, in_y);
                let mask = _mm256_and_pd(live, _mm256_castsi256_pd(_mm256_cvtepi32_epi64(ok)));
                let node = _mm_add_epi32(_mm_mullo_epi32(iy, nx), ix);
                let idx = _mm_slli_epi32::<1>(node);
                let g = |k: usize| _mm256_mask_i32gather_pd::<8>(zero, uv.add(k), idx, mask);
                // Corners a (i, j), b (i + 1, j), d (i, j + 1), e (i + 1, j + 1).
                let (a_u, a_v, b_u, b_v) = (g(0), g(1), g(2), g(3));
                let (d_u, d_v, e_u, e_v) = (g(row), g(row + 1), g(row + 2), g(row + 3));
                let (ba_u, ba_v) = (_mm256_sub_pd(b_u, a_u), _mm256_sub_pd(b_v, a_v));
                let (ed_u, ed_v) = (_mm256_sub_pd(e_u, d_u), _mm256_sub_pd(e_v, d_v));
                let lo_u = _mm256_add_pd(a_u, _mm256_mul_pd(tx, ba_u));
                let hi_u = _mm256_add_pd(d_u, _mm256_mul_pd(tx, ed_u));
                let u = _mm256_add_pd(lo_u, _mm256_mul_pd(ty, _mm256_sub_pd(hi_u, lo_u)));
                let lo_v = _mm256_add_pd(a_v, _mm256_mul_pd(tx, ba_v));
                let hi_v = _mm256_add_pd(d_v, _mm256_mul_pd(tx, ed_v));
                let v = _mm256_add_pd(lo_v, _mm256_mul_pd(ty, _mm256_sub_pd(hi_v, lo_v)));
                let dx = _mm256_add_pd(
                    _mm256_mul_pd(u, dt),
                    _mm256_mul_pd(sd, _mm256_loadu_pd(kx.add(i))),
                );
                let dy = _mm256_add_pd(
                    _mm256_mul_pd(v, dt),
                    _mm256_mul_pd(sd, _mm256_loadu_pd(ky.add(i))),
                );
                // New value first: maxpd(a, b) = a > b ? a : b, the portable
                // `if a > max { a } else { max }` (also for a NaN).
                mx = _mm256_max_pd(_mm256_and_pd(live, _mm256_andnot_pd(sign, dx)), mx);
                my = _mm256_max_pd(_mm256_and_pd(live, _mm256_andnot_pd(sign, dy)), my);
                let nx = _mm256_add_pd(x, dx);
                let ny = _mm256_add_pd(y, dy);
                if VERTICAL {
                    let z = _mm256_loadu_pd(zs.add(i));
                    let kzv = _mm256_loadu_pd(kz.add(i));
                    let nz = _mm256_andnot_pd(sign, _mm256_add_pd(z, _mm256_mul_pd(szd, kzv)));
                    _mm256_maskstore_pd(zs.add(i), _mm256_castpd_si256(live), nz);
                }
                let inside = _mm256_and_pd(
                    _mm256_and_pd(
                        _mm256_and_pd(live, _mm256_cmp_pd::<_CMP_GE_OQ>(nx, x0)),
                        _mm256_cmp_pd::<_CMP_LT_OQ>(nx, x1),
                    ),
                    _mm256_and_pd(
                        _mm256_cmp_pd::<_CMP_GE_OQ>(ny, y0),
                        _mm256_cmp_pd::<_CMP_LT_OQ>(ny, y1),
                    ),
                );
                _mm256_storeu_pd(xs.add(i), _mm256_blendv_pd(nan, nx, inside));
                _mm256_maskstore_pd(ys.add(i), _mm256_castpd_si256(inside), ny);
                let (lv, ins) = (_mm256_movemask_pd(live), _mm256_movemask_pd(inside));
                left += (lv & !ins).count_ones() as usize;
                i += W;
            }
            let m = _mm256_max_pd(mx, my);
            let mut lanes = [0.0f64; W];
            _mm256_storeu_pd(lanes.as_mut_ptr(), m);
            lanes.into_iter().fold(0.0, larger)
        };
        (
            full,
            Moved {
                left,
                max_step_m: max_step,
            },
        )
    }

    /// AVX-512 variant: eight filaments per iteration, the flow cell's
    /// corner velocities by masked gathers (parked lanes read nothing), the same
    /// operations as the portable variant lane by lane. Moves the entries
    /// below the returned count (a multiple of 8); the rest are the
    /// caller's.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512vl,avx512dq")]
    fn advect_avx512<const VERTICAL: bool>(
        &self,
        flow: InsideLookup<'_>,
        soa: &mut Soa,
        m: usize,
        kicks: &Kicks,
    ) -> (usize, Moved) {
        use std::arch::x86_64::*;
        const W: usize = 8;
        let full = m - m % W;
        check_vector_bounds(&flow, soa, m, kicks);
        let mut left = 0usize;
        // SAFETY: loads and stores touch entries below `full <= m`, which
        // the asserts above keep inside every array; the gathers run under
        // the mask of lanes whose flow cell (i, j) was checked against the
        // grid's cell counts, so every corner node read is inside `uv`.
        let max_step = unsafe {
            let (xs, ys, zs) = (soa.x.as_mut_ptr(), soa.y.as_mut_ptr(), soa.z.as_mut_ptr());
            let (kx, ky, kz) = (kicks.x.as_ptr(), kicks.y.as_ptr(), kicks.z.as_ptr());
            let uv = flow.uv.as_ptr().cast::<f64>();
            let row = 2 * flow.nx; // f64 per node row
            let (cells_x, cells_y) = (
                _mm256_set1_epi32(flow.cells_x as i32),
                _mm256_set1_epi32(flow.cells_y as i32),
            );
            let nx = _mm256_set1_epi32(flow.nx as i32);
            let (fx0, fy0, finv) = (
                _mm512_set1_pd(flow.x0),
                _mm512_set1_pd(flow.y0),
                _mm512_set1_pd(flow.inv_spacing),
            );
            let (dt, sd, szd) = (
                _mm512_set1_pd(self.dt),
                _mm512_set1_pd(self.sd),
                _mm512_set1_pd(self.szd),
            );
            let (x0, x1) = (_mm512_set1_pd(self.x0), _mm512_set1_pd(self.x1));
            let (y0, y1) = (_mm512_set1_pd(self.y0), _mm512_set1_pd(self.y1));
            let nan = _mm512_set1_pd(f64::NAN);
            let mut mx = _mm512_setzero_pd();
            let mut my = _mm512_setzero_pd();
            let mut i = 0;
            while i < full {
                let x = _mm512_loadu_pd(xs.add(i));
                let y = _mm512_loadu_pd(ys.add(i));
                let live = _mm512_cmp_pd_mask::<_CMP_ORD_Q>(x, x);
                // flow.uv, lane by lane.
                let fx = _mm512_mul_pd(_mm512_sub_pd(x, fx0), finv);
                let fy = _mm512_mul_pd(_mm512_sub_pd(y, fy0), finv);
                let ix = _mm512_cvttpd_epi32(fx);
                let iy = _mm512_cvttpd_epi32(fy);
                let tx = _mm512_sub_pd(fx, _mm512_cvtepi32_pd(ix));
                let ty = _mm512_sub_pd(fy, _mm512_cvtepi32_pd(iy));
                // Unsigned compares: a negative index fails too.
                let ok =
                    _mm256_cmplt_epu32_mask(ix, cells_x) & _mm256_cmplt_epu32_mask(iy, cells_y);
                let mask = live & ok;
                let node = _mm256_add_epi32(_mm256_mullo_epi32(iy, nx), ix);
                let idx = _mm256_slli_epi32::<1>(node);
                let g = |k: usize| {
                    _mm512_mask_i32gather_pd::<8>(_mm512_setzero_pd(), mask, idx, uv.add(k))
                };
                // Corners a (i, j), b (i + 1, j), d (i, j + 1), e (i + 1, j + 1).
                let (a_u, a_v, b_u, b_v) = (g(0), g(1), g(2), g(3));
                let (d_u, d_v, e_u, e_v) = (g(row), g(row + 1), g(row + 2), g(row + 3));
                let (ba_u, ba_v) = (_mm512_sub_pd(b_u, a_u), _mm512_sub_pd(b_v, a_v));
                let (ed_u, ed_v) = (_mm512_sub_pd(e_u, d_u), _mm512_sub_pd(e_v, d_v));
                let lo_u = _mm512_add_pd(a_u, _mm512_mul_pd(tx, ba_u));
                let hi_u = _mm512_add_pd(d_u, _mm512_mul_pd(tx, ed_u));
                let u = _mm512_add_pd(lo_u, _mm512_mul_pd(ty, _mm512_sub_pd(hi_u, lo_u)));
                let lo_v = _mm512_add_pd(a_v, _mm512_mul_pd(tx, ba_v));
                let hi_v = _mm512_add_pd(d_v, _mm512_mul_pd(tx, ed_v));
                let v = _mm512_add_pd(lo_v, _mm512_mul_pd(ty, _mm512_sub_pd(hi_v, lo_v)));
                let dx = _mm512_add_pd(
                    _mm512_mul_pd(u, dt),
                    _mm512_mul_pd(sd, _mm512_loadu_pd(kx.add(i))),
                );
                let dy = _mm512_add_pd(
                    _mm512_mul_pd(v, dt),
                    _mm512_mul_pd(sd, _mm512_loadu_pd(ky.add(i))),
                );
                // New value first, as in the AVX2 variant.
                mx = _mm512_mask_max_pd(mx, live, _mm512_abs_pd(dx), mx);
                my = _mm512_mask_max_pd(my, live, _mm512_abs_pd(dy), my);
                let nx = _mm512_add_pd(x, dx);
                let ny = _mm512_add_pd(y, dy);
                if VERTICAL {
                    let z = _mm512_loadu_pd(zs.add(i));
                    let kzv = _mm512_loadu_pd(kz.add(i));
                    let nz = _mm512_abs_pd(_mm512_add_pd(z, _mm512_mul_pd(szd, kzv)));
                    _mm512_mask_storeu_pd(zs.add(i), live, nz);
                }
                let inside = live
                    & _mm512_cmp_pd_mask::<_CMP_GE_OQ>(nx, x0)
                    & _mm512_cmp_pd_mask::<_CMP_LT_OQ>(nx, x1)
                    & _mm512_cmp_pd_mask::<_CMP_GE_OQ>(ny, y0)
                    & _mm512_cmp_pd_mask::<_CMP_LT_OQ>(ny, y1);
                // Inside: the new position; leaving: parked (NaN); parked
                // lanes keep their NaN.
                _mm512_storeu_pd(xs.add(i), _mm512_mask_blend_pd(inside, nan, nx));
                _mm512_mask_storeu_pd(ys.add(i), inside, ny);
                left += (live & !inside).count_ones() as usize;
                i += W;
            }
            let m = _mm512_max_pd(mx, my);
            let mut lanes = [0.0f64; W];
            _mm512_storeu_pd(lanes.as_mut_ptr(), m);
            lanes.into_iter().fold(0.0, larger)
        };
        (
            full,
            Moved {
                left,
                max_step_m: max_step,
            },
        )
    }
}
