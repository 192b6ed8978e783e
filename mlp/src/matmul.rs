//! Which GEMM a workspace runs: matrixmultiply's f32 (the reference) or AMX bf16 (inputs rounded
//! to bf16, f32 sums; several times faster on CPUs that have it).

use std::any::TypeId;

use serde::{Deserialize, Serialize};

use crate::amx;
use crate::Scalar;

/// The arithmetic of a net's matrix products.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Matmul {
    /// f32 products and sums (matrixmultiply): what the gradient checks verify.
    #[default]
    F32,
    /// bf16 products, f32 sums, on Intel AMX; f32 where the CPU has no AMX (see
    /// [`Matmul::effective`]) and for products too small to pay for packing.
    Bf16,
}

impl Matmul {
    /// What actually runs on this machine: `Bf16` only where AMX-BF16 is usable.
    pub fn effective(self) -> Matmul {
        match self {
            Matmul::Bf16 if amx::available() => Matmul::Bf16,
            _ => Matmul::F32,
        }
    }
}

/// A GEMM dispatcher with its packing buffers (one per workspace, so shards never share them).
#[derive(Debug, Clone, Default)]
pub(crate) struct Gemm {
    kind: Matmul,
    packs: amx::Packs,
}

impl Gemm {
    pub(crate) fn new(kind: Matmul) -> Self {
        Gemm {
            kind: kind.effective(),
            packs: amx::Packs::default(),
        }
    }

    pub(crate) fn kind(&self) -> Matmul {
        self.kind
    }

    /// C = alpha·A·B + beta·C, as [`Scalar::gemm`].
    ///
    /// # Safety
    /// As [`Scalar::gemm`].
    #[allow(clippy::too_many_arguments)]
    #[inline]
    pub(crate) unsafe fn run<T: Scalar>(
        &mut self,
        m: usize,
        k: usize,
        n: usize,
        alpha: T,
        a: *const T,
        rsa: isize,
        csa: isize,
        b: *const T,
        rsb: isize,
        csb: isize,
        beta: T,
        c: *mut T,
        rsc: isize,
        csc: isize,
    ) {
        #[cfg(target_arch = "x86_64")]
        if self.kind == Matmul::Bf16
            && TypeId::of::<T>() == TypeId::of::<f32>()
            && amx::worth_it(m, k, n)
        {
            // SAFETY: T is f32 (checked above), so the casts are identities; `kind` is Bf16 only
            // when AMX is available; the rest is the caller's contract.
            unsafe {
                amx::gemm_bf16(
                    &mut self.packs,
                    m,
                    k,
                    n,
                    alpha.to_f64() as f32,
                    a.cast(),
                    rsa,
                    csa,
                    b.cast(),
                    rsb,
                    csb,
                    beta.to_f64() as f32,
                    c.cast(),
                    rsc,
                    csc,
                )
            };
            return;
        }
        // SAFETY: the caller's contract.
        unsafe { T::gemm(m, k, n, alpha, a, rsa, csa, b, rsb, csb, beta, c, rsc, csc) }
    }
}
