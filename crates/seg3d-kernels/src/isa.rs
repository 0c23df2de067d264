//! The instruction set the kernels run with, picked at run time.
//!
//! Every kernel is written once, generic over [`pulp::Simd`], and instantiated for each set
//! below; [`Isa::from_env`] picks the best one this CPU has, unless `SEG3D_CPU_ISA` asks for a
//! lower one. The `gemm` crate (which Burn's flex backend and this crate's benchmark use) picks
//! its own kernels with `std::arch::is_x86_feature_detected!` on first use and offers no
//! override, so the variable reaches only this crate's code.

use pulp::Simd;
use pulp::x86::{V3, V3_512b, V4};

use crate::microkernel::Kernel;

/// An instruction set, with the register tile its GEMM micro-kernel uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Isa {
    /// AVX-512 (F, BW, CD, DQ, VL): 16 lanes, a 14 x 32 register tile.
    Avx512,
    /// AVX2 + FMA: 8 lanes, a 6 x 16 register tile.
    Avx2,
    /// AVX2 + FMA running the AVX-512 code shape (16 lanes as register pairs, 14 x 32 tile):
    /// slower than [`Isa::Avx2`]; it exists so that the AVX-512 packing and tiling are tested on
    /// machines without AVX-512.
    Avx2Lanes16,
    /// Portable code, one lane (4 x 2 tile): any CPU.
    Scalar,
}

/// `SEG3D_CPU_ISA`: `avx512`, `avx2` or `scalar` forces that set; unset picks the best.
pub const ISA_ENV_VAR: &str = "SEG3D_CPU_ISA";

impl Isa {
    /// Every set, best first.
    pub const ALL: [Isa; 4] = [Isa::Avx512, Isa::Avx2, Isa::Avx2Lanes16, Isa::Scalar];

    /// The best set this CPU has.
    pub fn detect() -> Isa {
        if Isa::Avx512.is_available() {
            Isa::Avx512
        } else if Isa::Avx2.is_available() {
            Isa::Avx2
        } else {
            Isa::Scalar
        }
    }

    /// Parses `avx512`, `avx2`, `avx2-lanes16` or `scalar` (ASCII case ignored).
    pub fn parse(name: &str) -> Option<Isa> {
        match name.trim().to_ascii_lowercase().as_str() {
            "avx512" => Some(Isa::Avx512),
            "avx2" => Some(Isa::Avx2),
            "avx2-lanes16" => Some(Isa::Avx2Lanes16),
            "scalar" => Some(Isa::Scalar),
            _ => None,
        }
    }

    /// Whether this CPU runs the set.
    pub fn is_available(self) -> bool {
        Machine::new(self).is_some()
    }

    /// The sets this CPU runs, best first.
    pub fn available() -> Vec<Isa> {
        Isa::ALL.into_iter().filter(|isa| isa.is_available()).collect()
    }

    /// `f32` lanes of one vector.
    pub fn lanes(self) -> usize {
        match self {
            Isa::Avx512 | Isa::Avx2Lanes16 => 16,
            Isa::Avx2 => 8,
            Isa::Scalar => 1,
        }
    }

    /// Rows of the micro-kernel's register tile (its [`Kernel::MR`]).
    pub(crate) fn tile_rows(self) -> usize {
        match self {
            Isa::Avx512 | Isa::Avx2Lanes16 => 14,
            Isa::Avx2 => 6,
            Isa::Scalar => 4,
        }
    }

    /// Columns of the micro-kernel's register tile: two vectors.
    pub(crate) fn tile_cols(self) -> usize {
        2 * self.lanes()
    }
}

/// A checked instruction set: holding one proves the CPU runs it.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Machine {
    V4(V4),
    V3(V3),
    V3Wide(V3_512b),
    Scalar,
}

/// Work generic over the [`Kernel`] it runs with.
pub(crate) trait KernelOp {
    type Output;
    fn run<K: Kernel>(self, kernel: K) -> Self::Output;
}

/// Runs `op` with the kernel `kernel` inside the `#[target_feature]` context pulp enters for
/// the base instruction set (V3_512b is V3 with 16-lane types, entered through V3).
struct Enter<K, Op> {
    kernel: K,
    op: Op,
}

impl<K: Kernel, Op: KernelOp> pulp::WithSimd for Enter<K, Op> {
    type Output = Op::Output;

    #[inline(always)]
    fn with_simd<S: Simd>(self, _: S) -> Op::Output {
        self.op.run(self.kernel)
    }
}

impl Machine {
    pub(crate) fn new(isa: Isa) -> Option<Machine> {
        match isa {
            Isa::Avx512 => V4::try_new().map(Machine::V4),
            Isa::Avx2 => V3::try_new().map(Machine::V3),
            Isa::Avx2Lanes16 => V3::try_new().map(|s| Machine::V3Wide(V3_512b(s))),
            Isa::Scalar => Some(Machine::Scalar),
        }
    }

    /// Runs `op` with this set's kernel, inside its `#[target_feature]` context.
    #[inline(always)]
    pub(crate) fn run<Op: KernelOp>(self, op: Op) -> Op::Output {
        match self {
            Machine::V4(s) => Simd::vectorize(s, Enter { kernel: s, op }),
            Machine::V3(s) => Simd::vectorize(s, Enter { kernel: s, op }),
            Machine::V3Wide(s) => Simd::vectorize(s.0, Enter { kernel: s, op }),
            Machine::Scalar => Simd::vectorize(pulp::Scalar::new(), Enter { kernel: pulp::Scalar::new(), op }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lanes_and_rows_match_the_kernels() {
        // The packing and blocking use `Isa::lanes` and `Isa::tile_rows`, the kernels
        // `K::F32_LANES` and `K::MR`: they must agree.
        struct Shape;
        impl KernelOp for Shape {
            type Output = (usize, usize);
            fn run<K: Kernel>(self, _: K) -> (usize, usize) {
                (K::F32_LANES, K::MR)
            }
        }
        for isa in Isa::available() {
            let machine = Machine::new(isa).expect("available");
            assert_eq!(machine.run(Shape), (isa.lanes(), isa.tile_rows()), "{isa:?}");
        }
    }

    #[test]
    fn names_parse_and_scalar_is_always_there() {
        assert_eq!(Isa::parse(" AVX2 "), Some(Isa::Avx2));
        assert_eq!(Isa::parse("avx512"), Some(Isa::Avx512));
        assert_eq!(Isa::parse("sse9"), None);
        assert!(Isa::available().contains(&Isa::Scalar));
        assert!(Isa::available().contains(&Isa::detect()));
    }
}
