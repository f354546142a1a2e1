//! Batched standard normals for the plume's dispersion kicks: eight
//! interleaved xoshiro256++ lanes feeding a 256-layer ziggurat, written so
//! that the compiler turns the fast path into vector code.
//!
//! Contract:
//! * [`NormalLanes`] is fully determined by `(seed, Stream)`. The values
//!   written by [`NormalLanes::fill`] depend only on that and on the
//!   sequence of lengths asked for, never on the CPU: the vector variants
//!   (chosen at run time from the CPU's features) and the portable one
//!   perform the same IEEE operations in the same order and give the same
//!   bits, which a test checks.
//! * Draws come in blocks of [`BLOCK`]: lane `l`'s 64-bit output gives the
//!   block's entries `l` (low half) and `LANES + l` (high half). Each half
//!   is an 8-bit layer and a 24-bit odd abscissa symmetric about 0; the
//!   about 1.2 % of candidates outside their layer's inner rectangle are
//!   finished by the ziggurat's exact rejection branch, which draws from a
//!   separate scalar stream, in block order. A request that is not a
//!   multiple of [`BLOCK`] uses part of its last block and drops the rest.
//! * No allocation; the ziggurat tables are shared with [`crate::rng`].

use crate::isa::Isa;
use crate::rng::{splitmix64, ziggurat, Rng, Stream, Ziggurat};

/// Independent xoshiro256++ lanes (eight u64: one AVX-512 register, two
/// AVX2 registers).
pub const LANES: usize = 8;
/// Normals per block: two per lane.
pub const BLOCK: usize = 2 * LANES;

/// Eight xoshiro256++ states, word-major (`s[w][lane]`).
#[derive(Clone, Debug)]
pub struct NormalLanes {
    s: [[u64; LANES]; 4],
    /// Stream of the rejection branch.
    slow: Rng,
    zig: &'static Ziggurat,
    isa: Isa,
}

impl NormalLanes {
    /// The lanes of stream `stream` of world seed `seed`, using the best
    /// variant of this CPU.
    pub fn new(seed: u64, stream: Stream) -> NormalLanes {
        NormalLanes::with_isa(seed, stream, Isa::detect())
    }

    /// As [`NormalLanes::new`] with a given variant; one the CPU lacks
    /// falls back to [`Isa::Portable`].
    pub fn with_isa(seed: u64, stream: Stream, isa: Isa) -> NormalLanes {
        NormalLanes::for_source(seed, stream, 0, isa)
    }

    /// The lanes of stream `stream` of source `source` (see
    /// [`Rng::for_source`]; source 0 gives [`NormalLanes::with_isa`]'s).
    pub fn for_source(seed: u64, stream: Stream, source: usize, isa: Isa) -> NormalLanes {
        let mut base = Rng::for_source(seed, stream, source);
        let mut lanes = [[0u64; 4]; LANES];
        for words in &mut lanes {
            let mut st = base.next_u64();
            for w in words.iter_mut() {
                *w = splitmix64(&mut st);
            }
            if *words == [0; 4] {
                words[0] = 1; // the all-zero state is xoshiro's fixed point
            }
        }
        // Word-major for the vector code.
        let s: [[u64; LANES]; 4] = std::array::from_fn(|w| std::array::from_fn(|l| lanes[l][w]));
        let isa = isa.or_portable();
        NormalLanes {
            s,
            slow: base,
            zig: ziggurat(),
            isa,
        }
    }

    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// Switch to variant `isa` (or [`Isa::Portable`] when the CPU lacks
    /// it); the stream continues unchanged.
    pub fn use_isa(&mut self, isa: Isa) {
        self.isa = isa.or_portable();
    }

    /// Fill `out` with independent standard normals.
    pub fn fill(&mut self, out: &mut [f64]) {
        match self.isa {
            Isa::Portable => fill_portable(&mut self.s, &mut self.slow, self.zig, out),
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `with_isa`/`use_isa` keep a variant only when the CPU
            // reports the features it was compiled for.
            Isa::Avx2 => unsafe { fill_avx2(&mut self.s, &mut self.slow, self.zig, out) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above.
            Isa::Avx512 => unsafe { fill_avx512(&mut self.s, &mut self.slow, self.zig, out) },
        }
    }
}

/// One xoshiro256++ step of every lane.
#[inline(always)]
fn next_lanes(s: &mut [[u64; LANES]; 4]) -> [u64; LANES] {
    let [s0, s1, s2, s3] = s;
    // A plain loop: `array::from_fn` was left as a call per block.
    let mut out = [0u64; LANES];
    for (l, o) in out.iter_mut().enumerate() {
        *o = s0[l]
            .wrapping_add(s3[l])
            .rotate_left(23)
            .wrapping_add(s0[l]);
        let t = s1[l] << 17;
        s2[l] ^= s0[l];
        s3[l] ^= s1[l];
        s1[l] ^= s2[l];
        s0[l] ^= s3[l];
        s2[l] ^= t;
        s3[l] = s3[l].rotate_left(45);
    }
    out
}

/// Layer and 24-bit odd signed abscissa of one 32-bit half.
#[inline(always)]
fn layer_and_abscissa(word: u32) -> (usize, i32) {
    // u = ((word >> 8) + 0.5)·2^-23 - 1 = s·2^-24 with the odd integer
    // s = 2·(word >> 8) + 1 - 2^24, and z = u·x[i] = s·(x[i]·2^-24).
    ((word & 0xff) as usize, ((word >> 7) | 1) as i32 - (1 << 24))
}

/// The normals of one block from the lanes' outputs `bits`.
#[inline(always)]
fn block(bits: &[u64; LANES], slow: &mut Rng, t: &Ziggurat, z: &mut [f64]) {
    let z: &mut [f64; BLOCK] = z.try_into().expect("a block is BLOCK long");
    let mut reject = 0u32;
    for (k, zk) in z.iter_mut().enumerate() {
        let (h, l) = (k / LANES, k % LANES);
        let (i, s_odd) = layer_and_abscissa((bits[l] >> (32 * h)) as u32);
        let v = f64::from(s_odd) * t.x_half_ulp[i];
        *zk = v;
        reject |= u32::from(v.abs() >= t.x_next[i]) << k;
    }
    if reject != 0 {
        finish_rejected(bits, reject, slow, t, z);
    }
}

/// The portable variant (the reference the vector ones must match): the
/// block's entries in order, each rejected one finished as it comes (the
/// same order as [`finish_rejected`]).
fn fill_portable(s: &mut [[u64; LANES]; 4], slow: &mut Rng, t: &Ziggurat, out: &mut [f64]) {
    let mut blocks = out.chunks_exact_mut(BLOCK);
    for z in &mut blocks {
        let bits = next_lanes(s);
        let (lo, hi) = z.split_at_mut(LANES);
        for (h, half) in [lo, hi].into_iter().enumerate() {
            for (zk, &b) in half.iter_mut().zip(&bits) {
                let (i, s_odd) = layer_and_abscissa((b >> (32 * h)) as u32);
                let v = f64::from(s_odd) * t.x_half_ulp[i];
                *zk = if v.abs() < t.x_next[i] {
                    v
                } else {
                    slow.normal_slow(i, v)
                };
            }
        }
    }
    fill_tail(s, slow, t, blocks.into_remainder());
}

/// A last, partial block: drawn whole, the unused entries dropped.
fn fill_tail(s: &mut [[u64; LANES]; 4], slow: &mut Rng, t: &Ziggurat, out: &mut [f64]) {
    if !out.is_empty() {
        let mut z = [0.0; BLOCK];
        let bits = next_lanes(s);
        block(&bits, slow, t, &mut z);
        out.copy_from_slice(&z[..out.len()]);
    }
}

/// AVX-512 variant: one zmm register per state word; per block two
/// 8-wide gathers per half for the layer tables.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512dq")]
fn fill_avx512(s: &mut [[u64; LANES]; 4], slow: &mut Rng, t: &Ziggurat, out: &mut [f64]) {
    use std::arch::x86_64::*;
    // SAFETY: unaligned loads and stores of 8 u64 / f64 from arrays and
    // chunks that hold exactly that many; gathers index tables of 256 or
    // more entries with indices masked to 0..=255.
    unsafe {
        let load = |w: &[u64; LANES]| _mm512_loadu_si512(w.as_ptr().cast());
        let (mut s0, mut s1, mut s2, mut s3) = (load(&s[0]), load(&s[1]), load(&s[2]), load(&s[3]));
        let layer = _mm512_set1_epi64(0xff);
        let low25 = _mm512_set1_epi64(0x1ff_ffff);
        let one = _mm512_set1_epi64(1);
        let two24 = _mm512_set1_epi64(1 << 24);
        let xh = t.x_half_ulp.as_ptr();
        let xn = t.x_next.as_ptr();
        let mut blocks = out.chunks_exact_mut(BLOCK);
        for z in &mut blocks {
            let res = _mm512_add_epi64(_mm512_rol_epi64::<23>(_mm512_add_epi64(s0, s3)), s0);
            let tt = _mm512_slli_epi64::<17>(s1);
            s2 = _mm512_xor_si512(s2, s0);
            s3 = _mm512_xor_si512(s3, s1);
            s1 = _mm512_xor_si512(s1, s2);
            s0 = _mm512_xor_si512(s0, s3);
            s2 = _mm512_xor_si512(s2, tt);
            s3 = _mm512_rol_epi64::<45>(s3);
            // Low half: layer = bits 0..8, abscissa from bits 7..32; high
            // half: layer = bits 32..40, abscissa from bits 39..64.
            let i_lo = _mm512_and_si512(res, layer);
            let i_hi = _mm512_and_si512(_mm512_srli_epi64::<32>(res), layer);
            let s_lo = _mm512_and_si512(_mm512_srli_epi64::<7>(res), low25);
            let s_lo = _mm512_sub_epi64(_mm512_or_si512(s_lo, one), two24);
            let s_hi = _mm512_or_si512(_mm512_srli_epi64::<39>(res), one);
            let s_hi = _mm512_sub_epi64(s_hi, two24);
            let z_lo = _mm512_mul_pd(_mm512_cvtepi64_pd(s_lo), _mm512_i64gather_pd::<8>(i_lo, xh));
            let z_hi = _mm512_mul_pd(_mm512_cvtepi64_pd(s_hi), _mm512_i64gather_pd::<8>(i_hi, xh));
            let r_lo = _mm512_cmp_pd_mask::<_CMP_GE_OQ>(
                _mm512_abs_pd(z_lo),
                _mm512_i64gather_pd::<8>(i_lo, xn),
            );
            let r_hi = _mm512_cmp_pd_mask::<_CMP_GE_OQ>(
                _mm512_abs_pd(z_hi),
                _mm512_i64gather_pd::<8>(i_hi, xn),
            );
            _mm512_storeu_pd(z.as_mut_ptr(), z_lo);
            _mm512_storeu_pd(z.as_mut_ptr().add(LANES), z_hi);
            let reject = u32::from(r_lo) | (u32::from(r_hi) << LANES);
            if reject != 0 {
                let mut bits = [0u64; LANES];
                _mm512_storeu_si512(bits.as_mut_ptr().cast(), res);
                let z: &mut [f64; BLOCK] = z.try_into().expect("a block is BLOCK long");
                finish_rejected(&bits, reject, slow, t, z);
            }
        }
        let store = |w: &mut [u64; LANES], v| _mm512_storeu_si512(w.as_mut_ptr().cast(), v);
        store(&mut s[0], s0);
        store(&mut s[1], s1);
        store(&mut s[2], s2);
        store(&mut s[3], s3);
        fill_tail(s, slow, t, blocks.into_remainder());
    }
}

/// AVX2 variant: each state word in two ymm registers (lanes 0-3, 4-7);
/// 4-wide gathers; the 25-bit abscissa converted exactly through the
/// 2^52 bias (AVX2 has no 64-bit integer to double conversion).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn fill_avx2(s: &mut [[u64; LANES]; 4], slow: &mut Rng, t: &Ziggurat, out: &mut [f64]) {
    use std::arch::x86_64::*;
    const H: usize = LANES / 2;
    // SAFETY: unaligned loads and stores of 4 u64 / f64 inside arrays and
    // chunks that hold at least that many past the offset; gathers index
    // tables of 256 or more entries with indices masked to 0..=255.
    unsafe {
        let ld = |w: &[u64; LANES], h: usize| _mm256_loadu_si256(w.as_ptr().add(h * H).cast());
        let mut st = [[_mm256_setzero_si256(); 2]; 4];
        for (w, words) in s.iter().enumerate() {
            st[w] = [ld(words, 0), ld(words, 1)];
        }
        let layer = _mm256_set1_epi64x(0xff);
        let low25 = _mm256_set1_epi64x(0x1ff_ffff);
        let one = _mm256_set1_epi64x(1);
        // (2^52 + s) as bits, minus 2^52 + 2^24: s - 2^24 exactly.
        let bias_bits = _mm256_set1_epi64x(0x4330_0000_0000_0000);
        let bias = _mm256_set1_pd(4_503_599_627_370_496.0 + 16_777_216.0);
        let sign = _mm256_set1_pd(-0.0);
        let xh = t.x_half_ulp.as_ptr();
        let xn = t.x_next.as_ptr();
        let mut blocks = out.chunks_exact_mut(BLOCK);
        for z in &mut blocks {
            let mut reject = 0u32;
            let mut res = [_mm256_setzero_si256(); 2];
            for (h, r) in res.iter_mut().enumerate() {
                let [s0, s1, s2, s3] = [st[0][h], st[1][h], st[2][h], st[3][h]];
                let sum = _mm256_add_epi64(s0, s3);
                let rot =
                    _mm256_or_si256(_mm256_slli_epi64::<23>(sum), _mm256_srli_epi64::<41>(sum));
                *r = _mm256_add_epi64(rot, s0);
                let tt = _mm256_slli_epi64::<17>(s1);
                let s2 = _mm256_xor_si256(s2, s0);
                let s3 = _mm256_xor_si256(s3, s1);
                let s1 = _mm256_xor_si256(s1, s2);
                let s0 = _mm256_xor_si256(s0, s3);
                let s2 = _mm256_xor_si256(s2, tt);
                let s3 = _mm256_or_si256(_mm256_slli_epi64::<45>(s3), _mm256_srli_epi64::<19>(s3));
                (st[0][h], st[1][h], st[2][h], st[3][h]) = (s0, s1, s2, s3);
            }
            // Entries: low halves of lanes 0-3, 4-7, then high halves.
            for (q, (h, high)) in [(0, false), (1, false), (0, true), (1, true)]
                .into_iter()
                .enumerate()
            {
                let r = res[h];
                let (i, a) = if high {
                    (
                        _mm256_and_si256(_mm256_srli_epi64::<32>(r), layer),
                        _mm256_or_si256(_mm256_srli_epi64::<39>(r), one),
                    )
                } else {
                    (
                        _mm256_and_si256(r, layer),
                        _mm256_or_si256(_mm256_and_si256(_mm256_srli_epi64::<7>(r), low25), one),
                    )
                };
                let f = _mm256_sub_pd(_mm256_castsi256_pd(_mm256_or_si256(a, bias_bits)), bias);
                let v = _mm256_mul_pd(f, _mm256_i64gather_pd::<8>(xh, i));
                let lim = _mm256_i64gather_pd::<8>(xn, i);
                let r_mask = _mm256_cmp_pd::<_CMP_GE_OQ>(_mm256_andnot_pd(sign, v), lim);
                reject |= (_mm256_movemask_pd(r_mask) as u32) << (q * H);
                _mm256_storeu_pd(z.as_mut_ptr().add(q * H), v);
            }
            if reject != 0 {
                let mut bits = [0u64; LANES];
                _mm256_storeu_si256(bits.as_mut_ptr().cast(), res[0]);
                _mm256_storeu_si256(bits.as_mut_ptr().add(H).cast(), res[1]);
                let z: &mut [f64; BLOCK] = z.try_into().expect("a block is BLOCK long");
                finish_rejected(&bits, reject, slow, t, z);
            }
        }
        for (w, words) in s.iter_mut().enumerate() {
            _mm256_storeu_si256(words.as_mut_ptr().cast(), st[w][0]);
            _mm256_storeu_si256(words.as_mut_ptr().add(H).cast(), st[w][1]);
        }
        fill_tail(s, slow, t, blocks.into_remainder());
    }
}

/// The ziggurat's exact rejection branch for the candidates flagged in
/// `reject`, in block order, from the scalar stream `slow`.
#[cold]
#[inline(never)]
fn finish_rejected(
    bits: &[u64; LANES],
    mut reject: u32,
    slow: &mut Rng,
    _t: &Ziggurat,
    z: &mut [f64; BLOCK],
) {
    while reject != 0 {
        let k = reject.trailing_zeros() as usize;
        reject &= reject - 1;
        let (h, l) = (k / LANES, k % LANES);
        let (i, _) = layer_and_abscissa((bits[l] >> (32 * h)) as u32);
        z[k] = slow.normal_slow(i, z[k]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_variant_gives_the_same_bits() {
        let lengths = [1usize, 15, 16, 17, 1000, 3 * 10_007];
        let mut reference: Option<Vec<u64>> = None;
        for isa in Isa::under_test() {
            let mut r = NormalLanes::with_isa(42, Stream::Dispersion, isa);
            assert_eq!(r.isa(), isa);
            let mut all = Vec::new();
            for &n in &lengths {
                let mut buf = vec![0.0; n];
                r.fill(&mut buf);
                all.extend(buf.iter().map(|v| v.to_bits()));
            }
            match &reference {
                None => reference = Some(all),
                Some(want) => assert!(*want == all, "{isa:?} differs from Portable"),
            }
        }
    }

    #[test]
    fn normals_have_unit_variance_right_tails_and_no_lane_correlation() {
        let mut r = NormalLanes::new(9, Stream::Dispersion);
        let n = 400_000;
        let mut buf = vec![0.0; n];
        r.fill(&mut buf);
        let nf = n as f64;
        let mean = buf.iter().sum::<f64>() / nf;
        let var = buf.iter().map(|z| z * z).sum::<f64>() / nf - mean * mean;
        let kurt = buf.iter().map(|z| z.powi(4)).sum::<f64>() / nf;
        assert!(mean.abs() < 0.006, "mean {mean}");
        assert!((var - 1.0).abs() < 0.01, "var {var}");
        assert!((kurt - 3.0).abs() < 0.06, "kurtosis {kurt}");
        // P(|z| > 3) = 0.0026998, P(|z| > 3.7) = 2.16e-4 (beyond the base
        // strip: only the tail branch produces these).
        let p3 = buf.iter().filter(|z| z.abs() > 3.0).count() as f64 / nf;
        assert!((p3 - 0.0027).abs() < 0.0006, "P(|z|>3) = {p3}");
        let p37 = buf.iter().filter(|z| z.abs() > 3.7).count() as f64 / nf;
        assert!((p37 - 2.16e-4).abs() < 8e-5, "P(|z|>3.7) = {p37}");
        // Neighbours within a block (different lanes, and the two halves
        // of one lane) and across blocks are uncorrelated.
        for lag in [1usize, LANES, BLOCK] {
            let c = buf.iter().zip(&buf[lag..]).map(|(a, b)| a * b).sum::<f64>() / nf;
            assert!(c.abs() < 0.01, "lag {lag}: correlation {c}");
        }
    }

    #[test]
    fn streams_and_seeds_differ_and_repeat() {
        let draw = |seed, stream| {
            let mut r = NormalLanes::new(seed, stream);
            let mut b = vec![0.0; 64];
            r.fill(&mut b);
            b
        };
        assert_eq!(draw(1, Stream::Dispersion), draw(1, Stream::Dispersion));
        assert_ne!(draw(1, Stream::Dispersion), draw(2, Stream::Dispersion));
        assert_ne!(draw(1, Stream::Dispersion), draw(1, Stream::Release));
    }
}
