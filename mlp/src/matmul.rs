//! Which GEMM a workspace runs: f32 (AVX-512 where the CPU has it, else matrixmultiply) or AMX bf16
//! (inputs rounded to bf16, f32 sums; several times faster on CPUs that have it).

use std::any::TypeId;
use std::sync::atomic::{AtomicBool, Ordering};

use serde::{Deserialize, Serialize};

use crate::Scalar;
use crate::{amx, avx512};

/// The arithmetic of a net's matrix products.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Matmul {
    /// f32 products and sums (our AVX-512 kernel where the CPU has AVX-512F, matrixmultiply
    /// elsewhere and for small products): what the gradient checks verify.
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

/// Whether workspaces made from now on may run f32 products on the AVX-512 kernel (the default);
/// off, they use matrixmultiply everywhere. For benchmarks that time both side by side.
pub fn set_avx512_f32(on: bool) {
    AVX512_F32.store(on, Ordering::Relaxed);
}

static AVX512_F32: AtomicBool = AtomicBool::new(true);

/// Which kernel f32 products of worthwhile size run on, in workspaces made now.
pub fn f32_kernel() -> &'static str {
    if AVX512_F32.load(Ordering::Relaxed) && avx512::available() {
        "AVX-512"
    } else {
        "matrixmultiply"
    }
}

/// A GEMM dispatcher with its packing buffers (one per workspace, so shards never share them).
#[derive(Debug, Clone)]
pub(crate) struct Gemm {
    kind: Matmul,
    avx512: bool,
    packs: amx::Packs,
    f32_packs: avx512::Packs,
}

impl Default for Gemm {
    fn default() -> Self {
        Gemm::new(Matmul::F32)
    }
}

impl Gemm {
    pub(crate) fn new(kind: Matmul) -> Self {
        Gemm {
            kind: kind.effective(),
            avx512: AVX512_F32.load(Ordering::Relaxed) && avx512::available(),
            packs: amx::Packs::default(),
            f32_packs: avx512::Packs::default(),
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
        #[cfg(target_arch = "x86_64")]
        if self.avx512 && TypeId::of::<T>() == TypeId::of::<f32>() && avx512::worth_it(k, n) {
            // SAFETY: T is f32 (checked above), so the casts are identities; `avx512` is set only
            // when the CPU has AVX-512F; the rest is the caller's contract.
            unsafe {
                avx512::gemm_f32(
                    &mut self.f32_packs,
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
