//! Which GEMM a workspace runs: f32 (our AVX-512 or AVX2 kernel where it beats matrixmultiply on
//! this kind of CPU, else matrixmultiply) or bf16 (inputs rounded to bf16, f32 sums: on AMX several
//! times faster, on AVX512-BF16 up to twice).

use std::any::TypeId;

use serde::{Deserialize, Serialize};

use crate::{amx, avx2, avx512, avx512bf16};
use crate::{Product, Scalar};

/// The arithmetic of a net's matrix products.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Matmul {
    /// f32 products and sums (our AVX-512 kernel on Intel's AVX-512 CPUs, our AVX2 kernel where
    /// the CPU has AVX2 + FMA and not that, matrixmultiply elsewhere and for small products):
    /// what the gradient checks verify.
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

/// Which f32 kernels a workspace may run: a choice each workspace is made with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum F32Kernels {
    /// Ours where they beat matrixmultiply on this kind of CPU (the default; see [`F32Kernel::now`]).
    #[default]
    Auto,
    /// Ours wherever the CPU has their instructions: for benchmarks that time both.
    Own,
    /// matrixmultiply everywhere: for benchmarks that time both.
    Matrixmultiply,
}

/// The kernel that runs f32 products of worthwhile size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum F32Kernel {
    Avx512,
    Avx2,
    Matrixmultiply,
}

impl F32Kernel {
    /// What `kernels` runs on this CPU.
    fn now(kernels: F32Kernels) -> F32Kernel {
        let own = if avx512::available() {
            Some(F32Kernel::Avx512)
        } else if avx2::available() {
            Some(F32Kernel::Avx2)
        } else {
            None
        };
        F32Kernel::choose(kernels, own, amd_cpu())
    }

    /// The widest of ours the CPU runs (`own`), unless `kernels` rules them out. `Auto` leaves
    /// AMD's AVX-512 CPUs to matrixmultiply: there ours ran 0.61-0.90x its speed side by side
    /// (Zen 4 and Zen 5), where on Intel's (Skylake-SP) it ran 1.1-1.2x
    /// (results/benchmarks/notes/learner-avx512.md). Those AMD figures are of the kernel before it kept
    /// all its sums in registers (2026-12-21 (795f030): 1.3-1.8x faster on a Skylake-SP); until an AMD
    /// host measures it again the rule stands. Our AVX2 kernel stays on AMD's AVX2-only CPUs
    /// (1.1-1.2x on Zen 2 and two Zen 3 hosts, 0.78-0.96x on one: learner-avx2.md). A rule by
    /// CPU rather than a timing at start, so that a run's bits do not depend on the host's load.
    fn choose(kernels: F32Kernels, own: Option<F32Kernel>, amd: bool) -> F32Kernel {
        match (kernels, own) {
            (F32Kernels::Matrixmultiply, _) | (_, None) => F32Kernel::Matrixmultiply,
            (F32Kernels::Auto, Some(F32Kernel::Avx512)) if amd => F32Kernel::Matrixmultiply,
            (_, Some(kernel)) => kernel,
        }
    }
}

/// Whether the CPU is AMD's (its CPUID vendor string is "AuthenticAMD"), read once: CPUID traps
/// to the hypervisor on a VM, and every workspace asks.
fn amd_cpu() -> bool {
    static AMD: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *AMD.get_or_init(|| cpu_vendor().as_ref().is_some_and(|v| v == b"AuthenticAMD"))
}

/// The CPUID vendor string (leaf 0: EBX, EDX, ECX), where there is CPUID.
fn cpu_vendor() -> Option<[u8; 12]> {
    #[cfg(target_arch = "x86_64")]
    {
        // SAFETY: CPUID leaf 0 exists on every x86_64 CPU and only reads registers.
        #[allow(unused_unsafe)]
        let r = unsafe { std::arch::x86_64::__cpuid(0) };
        let mut v = [0u8; 12];
        v[..4].copy_from_slice(&r.ebx.to_le_bytes());
        v[4..8].copy_from_slice(&r.edx.to_le_bytes());
        v[8..].copy_from_slice(&r.ecx.to_le_bytes());
        Some(v)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        None
    }
}

/// Which kernel f32 products of worthwhile size run on in workspaces made with `kernels`.
pub fn f32_kernel(kernels: F32Kernels) -> &'static str {
    match F32Kernel::now(kernels) {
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
    /// Products with a dimension under 8 run on [`crate::skinny`] (AVX2 + FMA, and not ruled
    /// out by [`F32Kernels::Matrixmultiply`]).
    skinny: bool,
    packs: amx::Packs,
    f32_packs: crate::blocked::Packs,
}

impl Default for Gemm {
    fn default() -> Self {
        Gemm::new(Matmul::F32, F32Kernels::Auto)
    }
}

impl Gemm {
    pub(crate) fn new(kind: Matmul, kernels: F32Kernels) -> Self {
        let kind = kind.effective();
        Gemm {
            kind,
            bf16_kernel: (kind == Matmul::Bf16).then(Bf16Kernel::now).flatten(),
            f32_kernel: F32Kernel::now(kernels),
            skinny: crate::skinny::available() && kernels != F32Kernels::Matrixmultiply,
            packs: amx::Packs::default(),
            f32_packs: crate::blocked::Packs::default(),
        }
    }

    pub(crate) fn kind(&self) -> Matmul {
        self.kind
    }

    /// `p`'s product on the kernel this workspace chose for its shape.
    ///
    /// # Safety
    /// As [`Scalar::gemm`].
    #[inline]
    pub(crate) unsafe fn run<T: Scalar>(&mut self, p: &Product<T>) {
        #[cfg(target_arch = "x86_64")]
        if TypeId::of::<T>() == TypeId::of::<f32>() {
            // SAFETY: T is f32 (checked above): the same type behind the reference.
            let p32 = unsafe { &*(p as *const Product<T>).cast::<Product<f32>>() };
            let (m, k, n) = p32.dims();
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
                // SAFETY: `bf16_kernel` names a kernel only when the CPU has its instructions
                // (and AMX's permission); the rest is the caller's contract.
                unsafe { gemm(&mut self.packs, p32) };
                return;
            }
            // Skinny shapes never pass the bf16 kernels' `worth_it`, so they reach here.
            let skinny = self.skinny && crate::skinny::shape(p32).is_some();
            let own = match self.f32_kernel {
                _ if skinny => Some(crate::skinny::gemm_f32 as crate::F32Gemm),
                F32Kernel::Avx512 if avx512::worth_it(k, n) => {
                    Some(avx512::gemm_f32 as crate::F32Gemm)
                }
                F32Kernel::Avx2 if avx2::worth_it(k, n) => Some(avx2::gemm_f32 as crate::F32Gemm),
                _ => None,
            };
            if let Some(gemm) = own {
                // SAFETY: `f32_kernel` names a kernel, and `skinny` is set, only when the CPU has
                // its instructions; the rest is the caller's contract.
                unsafe { gemm(&mut self.f32_packs, p32) };
                return;
            }
        }
        // SAFETY: the caller's contract.
        unsafe { T::gemm(p) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auto_leaves_amd_avx512_to_matrixmultiply_and_keeps_ours_elsewhere() {
        use F32Kernel::*;
        let auto = |own, amd| F32Kernel::choose(F32Kernels::Auto, own, amd);
        assert_eq!(auto(Some(Avx512), true), Matrixmultiply);
        assert_eq!(auto(Some(Avx512), false), Avx512);
        assert_eq!(auto(Some(Avx2), true), Avx2);
        assert_eq!(auto(Some(Avx2), false), Avx2);
        assert_eq!(auto(None, false), Matrixmultiply);
        assert_eq!(
            F32Kernel::choose(F32Kernels::Own, Some(Avx512), true),
            Avx512
        );
        assert_eq!(
            F32Kernel::choose(F32Kernels::Own, None, true),
            Matrixmultiply
        );
        let mm = F32Kernel::choose(F32Kernels::Matrixmultiply, Some(Avx2), false);
        assert_eq!(mm, Matrixmultiply);
    }

    /// CPUID's vendor string against the kernel's own account of the CPU.
    #[test]
    #[cfg(all(target_arch = "x86_64", target_os = "linux"))]
    fn cpu_vendor_is_the_one_linux_reports() {
        let info = std::fs::read_to_string("/proc/cpuinfo").expect("reading /proc/cpuinfo");
        let reported = info
            .lines()
            .find_map(|l| l.strip_prefix("vendor_id"))
            .and_then(|rest| rest.split(':').nth(1))
            .map(str::trim)
            .expect("a vendor_id line in /proc/cpuinfo");
        let vendor = cpu_vendor().expect("CPUID on x86_64");
        assert_eq!(std::str::from_utf8(&vendor).ok(), Some(reported));
        assert_eq!(amd_cpu(), reported == "AuthenticAMD");
    }
}
