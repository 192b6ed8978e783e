//! The element type of the engine: f32 for training and inference, f64 for reference checks.

/// A float the engine can run on; dispatches GEMM to matrixmultiply's sgemm or dgemm.
pub trait Scalar:
    Copy
    + Default
    + PartialOrd
    + Send
    + Sync
    + std::fmt::Debug
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Div<Output = Self>
    + std::ops::AddAssign
    + std::ops::SubAssign
    + std::ops::MulAssign
    + std::ops::Neg<Output = Self>
    + 'static
{
    const ZERO: Self;
    const ONE: Self;
    fn from_f64(x: f64) -> Self;
    fn to_f64(self) -> f64;
    fn tanh(self) -> Self;
    fn exp(self) -> Self;
    fn ln(self) -> Self;
    fn sqrt(self) -> Self;
    fn max(self, other: Self) -> Self;
    fn min(self, other: Self) -> Self;
    /// Name of the safetensors dtype.
    const DTYPE: safetensors::Dtype;

    /// `p`'s product on matrixmultiply.
    ///
    /// # Safety
    /// `p`'s views must describe matrices inside live allocations, and C must not alias A or B.
    unsafe fn gemm(p: &crate::Product<Self>);
}

macro_rules! impl_scalar {
    ($t:ty, $gemm:path, $dtype:expr) => {
        impl Scalar for $t {
            const ZERO: Self = 0.0;
            const ONE: Self = 1.0;
            const DTYPE: safetensors::Dtype = $dtype;
            #[inline]
            fn from_f64(x: f64) -> Self {
                x as $t
            }
            #[inline]
            fn to_f64(self) -> f64 {
                self as f64
            }
            #[inline]
            fn tanh(self) -> Self {
                <$t>::tanh(self)
            }
            #[inline]
            fn exp(self) -> Self {
                <$t>::exp(self)
            }
            #[inline]
            fn ln(self) -> Self {
                <$t>::ln(self)
            }
            #[inline]
            fn sqrt(self) -> Self {
                <$t>::sqrt(self)
            }
            #[inline]
            fn max(self, o: Self) -> Self {
                <$t>::max(self, o)
            }
            #[inline]
            fn min(self, o: Self) -> Self {
                <$t>::min(self, o)
            }
            #[inline]
            unsafe fn gemm(p: &crate::Product<Self>) {
                let (m, k, n) = p.dims();
                let (a, b, c) = (p.a, p.b, p.c);
                // SAFETY: forwarded from the caller's contract.
                unsafe {
                    $gemm(
                        m, k, n, p.alpha, a.ptr, a.rs, a.cs, b.ptr, b.rs, b.cs, p.beta, c.ptr,
                        c.rs, c.cs,
                    )
                }
            }
        }
    };
}

impl_scalar!(f32, matrixmultiply::sgemm, safetensors::Dtype::F32);
impl_scalar!(f64, matrixmultiply::dgemm, safetensors::Dtype::F64);
