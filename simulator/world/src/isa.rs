//! Run-time choice of the vector kernels (dispersion kicks, advection).
//!
//! Contract: every variant of a kernel performs the same IEEE operations
//! in the same order as the portable one (no fused multiply-add, no
//! reassociation), so the choice changes speed, never a result; each
//! kernel's tests compare all variants this CPU runs bit for bit.

/// Which compiled variant of a vector kernel this CPU runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    Portable,
    /// AVX2 (Intel since Haswell, AMD since Excavator/Zen).
    #[cfg(target_arch = "x86_64")]
    Avx2,
    /// AVX-512 F + VL + DQ (Intel Xeon since Skylake-SP, AMD since Zen 4).
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Isa {
    /// Lower-case name (`portable`, `avx2`, `avx512`).
    pub fn name(self) -> &'static str {
        match self {
            Isa::Portable => "portable",
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => "avx2",
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => "avx512",
        }
    }

    /// The variant named `name` if this CPU runs it; otherwise an error
    /// that lists what it does run.
    pub fn by_name(name: &str) -> Result<Isa, String> {
        let have = Isa::available();
        let list = have.iter().map(|i| i.name()).collect::<Vec<_>>().join(", ");
        have.into_iter()
            .find(|i| i.name() == name)
            .ok_or_else(|| format!("kernels {name:?}: not available on this CPU (it runs: {list})"))
    }

    /// This variant if the CPU runs it, else [`Isa::Portable`].
    pub fn or_portable(self) -> Isa {
        if Isa::available().contains(&self) {
            self
        } else {
            Isa::Portable
        }
    }

    /// The best variant this CPU supports.
    pub fn detect() -> Isa {
        #[cfg(target_arch = "x86_64")]
        {
            if has_avx512() {
                return Isa::Avx512;
            }
            if has_avx2() {
                return Isa::Avx2;
            }
        }
        Isa::Portable
    }

    /// Every variant this CPU can run (for tests that compare them).
    pub fn available() -> Vec<Isa> {
        #[cfg_attr(not(target_arch = "x86_64"), allow(unused_mut))]
        let mut v = vec![Isa::Portable];
        #[cfg(target_arch = "x86_64")]
        {
            if has_avx2() {
                v.push(Isa::Avx2);
            }
            if has_avx512() {
                v.push(Isa::Avx512);
            }
        }
        v
    }

    /// The variants a comparison test compares: [`Isa::available`], said
    /// aloud on stderr when that is the portable kernels alone (the test
    /// then compares nothing). `CPT_REQUIRE_ISA=avx2` (or `avx512`, or a
    /// comma-separated list) makes it panic when a named variant is
    /// missing, so a CI machine that has the vector unit cannot pass such
    /// a test empty.
    pub fn under_test() -> Vec<Isa> {
        let have = Isa::available();
        let names: Vec<&str> = have.iter().map(|i| i.name()).collect();
        if let Ok(required) = std::env::var("CPT_REQUIRE_ISA") {
            for want in required.split(',').map(str::trim).filter(|w| !w.is_empty()) {
                assert!(
                    names.contains(&want),
                    "CPT_REQUIRE_ISA names {want:?}, but this CPU runs only {names:?}"
                );
            }
        }
        if have.len() < 2 {
            eprintln!(
                "WARNING: this CPU runs only the portable kernels: the vector variants are NOT compared here"
            );
        }
        have
    }
}

/// AVX2 as the `Avx2` kernels are compiled (`target_feature = "avx2"`).
#[cfg(target_arch = "x86_64")]
fn has_avx2() -> bool {
    std::arch::is_x86_feature_detected!("avx2")
}

/// Every feature the `Avx512` kernels are compiled with, including those
/// `avx512f` implies for the compiler (AVX2, FMA, F16C) and the AVX2
/// instructions the kernels use: a virtual machine may expose AVX-512 and
/// mask one of them.
#[cfg(target_arch = "x86_64")]
fn has_avx512() -> bool {
    use std::arch::is_x86_feature_detected as has;
    has!("avx512f")
        && has!("avx512vl")
        && has!("avx512dq")
        && has!("avx2")
        && has!("fma")
        && has!("f16c")
}

impl Isa {
    /// Run `f` compiled for this variant's features: for loops the
    /// compiler vectorises by itself. Only for code whose results cannot
    /// depend on the instruction set (integer work, exact comparisons,
    /// IEEE operations in source order: Rust never fuses or reassociates
    /// floating-point operations by itself).
    ///
    /// Crate-private: the caller's `Isa` must have been checked against
    /// the CPU (as `detect`, `available` and the kernels' `use_isa` do).
    #[inline(always)]
    pub(crate) fn run<R>(self, f: impl FnOnce() -> R) -> R {
        match self {
            Isa::Portable => f(),
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the caller checked this variant against the CPU.
            Isa::Avx2 => unsafe { run_avx2(f) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above.
            Isa::Avx512 => unsafe { run_avx512(f) },
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn run_avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512dq")]
fn run_avx512<R>(f: impl FnOnce() -> R) -> R {
    f()
}
