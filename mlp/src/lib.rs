//! A small MLP training engine for the learner and actors: dense layers on our AVX-512 or AVX2 f32
//! kernels (matrixmultiply where the CPU has neither), bf16 on AMX or AVX512-BF16 where asked and
//! available, manual backprop, Adam, Polyak averaging, batch-split threads, and safetensors I/O
//! with PyTorch names. Generic over f32 (training) and f64 (reference checks).
//!
//! Why our own: at batch 256 and width 256 per-op overhead dominates in general frameworks; a plain
//! GEMM-based MLP matches PyTorch on one thread and has an allocation-free batch-1 path for actors.

mod activation;
pub mod amx;
pub mod avx2;
pub mod avx512;
pub mod avx512bf16;
mod blocked;
pub mod gaussian;
pub mod io;
mod matmul;
mod net;
pub mod optim;
pub mod parallel;
mod product;
mod scalar;
pub mod skinny;

pub use activation::Activation;
pub use blocked::F32Gemm;
pub use matmul::{bf16_kernel, f32_kernel, F32Kernels, Matmul};
pub use net::{Layer, Mlp, MlpSpec, Workspace};
pub use optim::{clip_grad_norm, polyak_update, Adam, AdamConfig};
pub use parallel::Threads;
pub use product::{MatMut, MatRef, Product};
pub use scalar::Scalar;

/// Allocation-free inference for actors: the same forward as training (so outputs are
/// bit-identical to a training forward of the same rows), over a small private workspace.
#[derive(Debug, Clone)]
pub struct Inference<T: Scalar = f32> {
    ws: Workspace<T>,
}

impl<T: Scalar> Inference<T> {
    /// A workspace for up to `max_batch` rows (1 for a single observation).
    pub fn new(net: &Mlp<T>, max_batch: usize) -> Self {
        Inference {
            ws: Workspace::new(net, max_batch),
        }
    }

    /// Runs `rows` inputs through `net`; the output stays valid until the next call.
    pub fn run<'a>(&'a mut self, net: &Mlp<T>, x: &[T], rows: usize) -> &'a [T] {
        net.forward(x, rows, &mut self.ws)
    }
}
