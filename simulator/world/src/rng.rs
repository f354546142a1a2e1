//! Deterministic random streams: xoshiro256++ with a 256-layer ziggurat
//! normal sampler and an exact Poisson sampler.
//!
//! Contract:
//! * A [`Rng`] is fully determined by `(seed, Stream)`; streams of the same
//!   seed are statistically independent, so the flow noise, the release
//!   process, the dispersion and each instrument draw from their own stream
//!   and a change in how often one of them is used never shifts another.
//! * No allocation, no global state except the ziggurat tables, which are
//!   computed once on first use and never change.

use std::sync::OnceLock;

/// The independent random streams of one simulated world.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u64)]
pub enum Stream {
    FlowNoise = 1,
    Release = 2,
    Dispersion = 3,
    Nav = 4,
    Heading = 5,
    Fluorometer = 6,
    FlowSensor = 7,
    /// Per-seed campaign geometry ([`crate::campaign`]).
    Campaign = 8,
    /// The altitude the navigation fix carries (its own stream, so the
    /// position fixes are those of a vehicle without an altimeter).
    Altimeter = 9,
}

/// Where a source's index enters a stream id (above every [`Stream`]).
const SOURCE_SHIFT: u32 = 8;

/// xoshiro256++ (Blackman & Vigna), seeded through splitmix64.
#[derive(Clone, Debug)]
pub struct Rng {
    s: [u64; 4],
    zig: &'static Ziggurat,
}

pub(crate) fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[inline(always)]
fn xoshiro_next(s: &mut [u64; 4]) -> u64 {
    let result = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
    let t = s[1] << 17;
    s[2] ^= s[0];
    s[3] ^= s[1];
    s[1] ^= s[2];
    s[0] ^= s[3];
    s[2] ^= t;
    s[3] = s[3].rotate_left(45);
    result
}

const TWO_POW_M53: f64 = 1.0 / (1u64 << 53) as f64;

impl Rng {
    /// The stream `stream` of world seed `seed`.
    pub fn new(seed: u64, stream: Stream) -> Rng {
        Rng::for_source(seed, stream, 0)
    }

    /// The stream `stream` of source `source` (0 = the scenario's own,
    /// whose streams are those of [`Rng::new`]) of world seed `seed`: each
    /// source of a plume releases and disperses from its own streams, so
    /// one more source never changes another's filaments.
    pub fn for_source(seed: u64, stream: Stream, source: usize) -> Rng {
        // Mix the stream id through splitmix first so that neighbouring
        // seeds and neighbouring streams land far apart in state space.
        // The source index sits above the stream ids (all below 256).
        let mut st = seed;
        let a = splitmix64(&mut st);
        let id = (stream as u64) | ((source as u64) << SOURCE_SHIFT);
        let mut st = a ^ id.wrapping_mul(0xD1B5_4A32_D192_ED03);
        let mut s = [0u64; 4];
        for w in &mut s {
            *w = splitmix64(&mut st);
        }
        if s == [0; 4] {
            s[0] = 1; // the all-zero state is the one fixed point
        }
        Rng { s, zig: ziggurat() }
    }

    #[inline(always)]
    pub fn next_u64(&mut self) -> u64 {
        xoshiro_next(&mut self.s)
    }

    /// Uniform in `[0, 1)` with 53 random bits.
    #[inline(always)]
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * TWO_POW_M53
    }

    /// Standard normal N(0, 1) (ziggurat, about 99 % of draws take the fast
    /// path: one 64-bit draw, one multiply, one compare).
    #[inline(always)]
    pub fn normal(&mut self) -> f64 {
        let bits = self.next_u64();
        let i = (bits & 0xff) as usize;
        let u = (bits >> 11) as f64 * (2.0 * TWO_POW_M53) - 1.0;
        let z = u * self.zig.x[i];
        if z.abs() < self.zig.x[i + 1] {
            return z;
        }
        self.normal_slow(i, z)
    }

    /// The ziggurat's rejection branch for layer `i` and candidate `z`
    /// (already outside the layer's inner rectangle): continues with fresh
    /// draws from this stream until it accepts.
    #[cold]
    pub(crate) fn normal_slow(&mut self, mut i: usize, mut z: f64) -> f64 {
        loop {
            if i == 0 {
                // Tail beyond R (Marsaglia 1964).
                let r = ZIG_R;
                loop {
                    let a = -(1.0 - self.uniform()).ln() / r;
                    let b = -(1.0 - self.uniform()).ln();
                    if 2.0 * b > a * a {
                        return if z < 0.0 { -(r + a) } else { r + a };
                    }
                }
            }
            let t = self.zig;
            let y = t.f[i] + self.uniform() * (t.f[i + 1] - t.f[i]);
            if y < (-0.5 * z * z).exp() {
                return z;
            }
            let bits = self.next_u64();
            i = (bits & 0xff) as usize;
            let u = (bits >> 11) as f64 * (2.0 * TWO_POW_M53) - 1.0;
            z = u * t.x[i];
            if z.abs() < t.x[i + 1] {
                return z;
            }
        }
    }

    /// Poisson-distributed count with mean `mean` (exact: Knuth's product
    /// method on chunks of mean <= 16, summed). Non-finite or non-positive
    /// means give 0.
    pub fn poisson(&mut self, mean: f64) -> u64 {
        if mean.is_nan() || mean <= 0.0 || !mean.is_finite() {
            return 0;
        }
        const CHUNK: f64 = 16.0;
        let mut left = mean;
        let mut n = 0u64;
        while left > 0.0 {
            let m = left.min(CHUNK);
            left -= m;
            let limit = (-m).exp();
            let mut p = self.uniform();
            while p > limit {
                n += 1;
                p *= self.uniform();
            }
        }
        n
    }
}

/// Number of ziggurat layers.
const ZIG_N: usize = 256;
/// Right edge of the base layer for 256 layers.
const ZIG_R: f64 = 3.654_152_885_361_009;
/// Area of every layer (and of base strip + tail).
const ZIG_V: f64 = 0.004_928_673_233_99;

/// `x[0]` is the virtual width of the base strip `V / f(R)`, `x[1] = R`,
/// `x[i]` decreases to `x[ZIG_N] = 0`; `f[i] = exp(-x[i]^2 / 2)`.
#[derive(Debug)]
pub(crate) struct Ziggurat {
    pub(crate) x: [f64; ZIG_N + 1],
    /// `x[i]·2^-24` (exact), for the 24-bit abscissae of
    /// [`crate::normals`].
    pub(crate) x_half_ulp: [f64; ZIG_N + 1],
    /// `x[i + 1]`, indexed like `x_half_ulp` (one gather index for both).
    pub(crate) x_next: [f64; ZIG_N],
    f: [f64; ZIG_N + 1],
}

pub(crate) fn ziggurat() -> &'static Ziggurat {
    static TABLES: OnceLock<Ziggurat> = OnceLock::new();
    TABLES.get_or_init(|| {
        let pdf = |x: f64| (-0.5 * x * x).exp();
        let mut x = [0.0; ZIG_N + 1];
        let mut f = [0.0; ZIG_N + 1];
        x[0] = ZIG_V / pdf(ZIG_R);
        x[1] = ZIG_R;
        for i in 1..ZIG_N - 1 {
            x[i + 1] = (-2.0 * (ZIG_V / x[i] + pdf(x[i])).ln()).sqrt();
        }
        x[ZIG_N] = 0.0;
        for i in 0..=ZIG_N {
            f[i] = pdf(x[i]);
        }
        f[0] = 0.0; // the base strip starts at y = 0
        let x_half_ulp = x.map(|v| v * (1.0 / (1u64 << 24) as f64));
        let x_next = std::array::from_fn(|i| x[i + 1]);
        Ziggurat {
            x,
            x_half_ulp,
            x_next,
            f,
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ziggurat_layers_close_at_the_top() {
        let t = ziggurat();
        // The recursion must land on (almost exactly) zero at the top layer.
        assert!(
            t.x[ZIG_N - 1] > 0.0 && t.x[ZIG_N - 1] < 0.3,
            "{}",
            t.x[ZIG_N - 1]
        );
        let top_area = t.x[ZIG_N - 1] * (1.0 - t.f[ZIG_N - 1]);
        assert!(
            (top_area - ZIG_V).abs() < 1e-6 * ZIG_V.max(1e-3),
            "{top_area}"
        );
        for i in 1..ZIG_N {
            assert!(t.x[i] > t.x[i + 1]);
        }
    }

    #[test]
    fn normal_moments_and_tails_are_right() {
        let mut r = Rng::new(7, Stream::Dispersion);
        let n = 400_000;
        let (mut s1, mut s2, mut s4, mut tail3) = (0.0, 0.0, 0.0, 0usize);
        for _ in 0..n {
            let z = r.normal();
            s1 += z;
            s2 += z * z;
            s4 += z * z * z * z;
            if z.abs() > 3.0 {
                tail3 += 1;
            }
        }
        let nf = n as f64;
        let mean = s1 / nf;
        let var = s2 / nf - mean * mean;
        assert!(mean.abs() < 0.006, "mean {mean}");
        assert!((var - 1.0).abs() < 0.01, "var {var}");
        assert!((s4 / nf - 3.0).abs() < 0.06, "kurtosis {}", s4 / nf);
        // P(|z| > 3) = 0.0026998
        let p3 = tail3 as f64 / nf;
        assert!((p3 - 0.0027).abs() < 0.0006, "P(|z|>3) = {p3}");
    }

    #[test]
    fn poisson_mean_and_variance_match() {
        let mut r = Rng::new(3, Stream::Release);
        for mean in [0.3, 5.0, 40.0] {
            let n = 40_000;
            let (mut s1, mut s2) = (0.0, 0.0);
            for _ in 0..n {
                let k = r.poisson(mean) as f64;
                s1 += k;
                s2 += k * k;
            }
            let m = s1 / n as f64;
            let v = s2 / n as f64 - m * m;
            assert!(
                (m - mean).abs() < 4.0 * (mean / n as f64).sqrt(),
                "{mean}: {m}"
            );
            assert!((v / mean - 1.0).abs() < 0.05, "{mean}: var {v}");
        }
        assert_eq!(r.poisson(0.0), 0);
        assert_eq!(r.poisson(f64::NAN), 0);
    }

    #[test]
    fn streams_of_one_seed_differ_and_repeat() {
        let mut x = Rng::new(1, Stream::Nav);
        let mut y = Rng::new(1, Stream::Heading);
        let mut z = Rng::new(1, Stream::Nav);
        let xs: Vec<u64> = (0..8).map(|_| x.next_u64()).collect();
        let ys: Vec<u64> = (0..8).map(|_| y.next_u64()).collect();
        let zs: Vec<u64> = (0..8).map(|_| z.next_u64()).collect();
        assert_ne!(xs, ys);
        assert_eq!(xs, zs);
    }
}
