//! Which GEMM a workspace runs: f32 (our AVX-512 or AVX2 kernel, whichever the CPU has, else
//! matrixmultiply) or bf16 (inputs rounded to bf16, f32 sums: on AMX several times faster, on
//! AVX512-BF16 up to twice).

use std::any::TypeId;
use std::sync::atomic::{AtomicBool, Ordering};

use serde::{Deserialize, Serialize};

use crate::Scalar;
use crate::{amx, avx2, avx512, avx512bf16};

/// The arithmetic of a net's matrix products.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Matmul {
    /// f32 products and sums (our AVX-512 kernel where the CPU has AVX-512F, our AVX2 kernel
    /// where it has AVX2 + FMA, matrixmultiply elsewhere and for small products): what the
    /// gradient checks verify.
    #[default]
    F32,
    /// bf16 products, f32 sums, on Intel AMX or else AVX512-BF16 (Zen 4 and 5, Cooper Lake);
    /// f32 where the CPU has neither (see [`Matmul::effective`]) and for products too small to
    /// pay for packing.
    Bf16,
}

impl Matmul {
    /// What actually runs on this machine: `Bf16` only where AMX-BF16 or AVX512-BF16 is usable.
    pub fn effective(self) -> Matmul {
        match self {
            Matmul::Bf16 if Bf16Kernel::now().is_some() => Matmul::Bf16,
            _ => Matmul::F32,
        }
    }
}

/// The kernel that runs bf16 products: AMX's tiles where the CPU has them, else AVX512-BF16's
/// dot products.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Bf16Kernel {
    Amx,
    Avx512Bf16,
}

impl Bf16Kernel {
    fn now() -> Option<Bf16Kernel> {
        if amx::available() {
            Some(Bf16Kernel::Amx)
        } else if avx512bf16::available() {
            Some(Bf16Kernel::Avx512Bf16)
        } else {
            None
        }
    }
}

/// Which kernel bf16 products run on here, if any.
pub fn bf16_kernel() -> Option<&'static str> {
    Bf16Kernel::now().map(|k| match k {
        Bf16Kernel::Amx => "AMX",
        Bf16Kernel::Avx512Bf16 => "AVX512-BF16",
    })
}

/// Whether workspaces made from now on may run f32 products on our own kernels (the default); off,
/// they use matrixmultiply everywhere. For benchmarks that time both side by side.
pub fn set_own_f32_kernel(on: bool) {
    OWN_F32.store(on, Ordering::Relaxed);
}

static OWN_F32: AtomicBool = AtomicBool::new(true);

/// The kernel that runs f32 products of worthwhile size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum F32Kernel {
    Avx512,
    Avx2,
    Matrixmultiply,
}

impl F32Kernel {
    /// The widest of ours this CPU runs, unless [`set_own_f32_kernel`] turned them off.
    fn now() -> F32Kernel {
        if !OWN_F32.load(Ordering::Relaxed) {
            F32Kernel::Matrixmultiply
        } else if avx512::available() {
            F32Kernel::Avx512
        } else if avx2::available() {
            F32Kernel::Avx2
        } else {
            F32Kernel::Matrixmultiply
        }
    }
}

/// Which kernel f32 products of worthwhile size run on, in workspaces made now.
pub fn f32_kernel() -> &'static str {
    match F32Kernel::now() {
        F32Kernel::Avx512 => "AVX-512",
        F32Kernel::Avx2 => "AVX2",
        F32Kernel::Matrixmultiply => "matrixmultiply",
    }
}

/// A GEMM dispatcher with its packing buffers (one per workspace, so shards never share them).
#[derive(Debug, Clone)]
pub(crate) struct Gemm {
    kind: Matmul,
    /// `Some` exactly when `kind` is `Bf16`.
    bf16_kernel: Option<Bf16Kernel>,
    f32_kernel: F32Kernel,
    packs: amx::Packs,
    f32_packs: crate::blocked::Packs,
}

impl Default for Gemm {
    fn default() -> Self {
        Gemm::new(Matmul::F32)
    }
}

impl Gemm {
    pub(crate) fn new(kind: Matmul) -> Self {
        let kind = kind.effective();
        Gemm {
            kind,
            bf16_kernel: (kind == Matmul::Bf16).then(Bf16Kernel::now).flatten(),
            f32_kernel: F32Kernel::now(),
            packs: amx::Packs::default(),
            f32_packs: crate::blocked::Packs::default(),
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
        if TypeId::of::<T>() == TypeId::of::<f32>() {
            let bf16 = match self.bf16_kernel {
                Some(Bf16Kernel::Amx) if amx::worth_it(m, k, n) => {
                    Some(amx::gemm_bf16 as amx::Bf16Gemm)
                }
                Some(Bf16Kernel::Avx512Bf16) if avx512bf16::worth_it(m, k, n) => {
                    Some(avx512bf16::gemm_bf16 as amx::Bf16Gemm)
                }
                _ => None,
            };
            if let Some(gemm) = bf16 {
                // SAFETY: T is f32 (checked above), so the casts are identities; `bf16_kernel`
                // names a kernel only when the CPU has its instructions (and AMX's permission);
                // the rest is the caller's contract.
                unsafe {
                    gemm(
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
        }
        #[cfg(target_arch = "x86_64")]
        if TypeId::of::<T>() == TypeId::of::<f32>() {
            let own = match self.f32_kernel {
                F32Kernel::Avx512 if avx512::worth_it(k, n) => {
                    Some(avx512::gemm_f32 as crate::F32Gemm)
                }
                F32Kernel::Avx2 if avx2::worth_it(k, n) => Some(avx2::gemm_f32 as crate::F32Gemm),
                _ => None,
            };
            if let Some(gemm) = own {
                // SAFETY: T is f32 (checked above), so the casts are identities; `f32_kernel`
                // names a kernel only when the CPU has its instructions; the rest is the
                // caller's contract.
                unsafe {
                    gemm(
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
        }
        // SAFETY: the caller's contract.
        unsafe { T::gemm(m, k, n, alpha, a, rsa, csa, b, rsb, csb, beta, c, rsc, csc) }
    }
}
