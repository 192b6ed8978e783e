//! Dense multilayer perceptrons: parameters in one flat buffer (PyTorch layout per layer: weight
//! `[out, in]` row-major, then bias `[out]`), forward with fused bias + activation, and backward
//! giving weight, bias and input gradients.

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::matmul::Gemm;
use crate::{Activation, F32Kernels, MatMut, MatRef, Matmul, Product, Scalar};

/// Shape of an MLP: layer widths from input to output and the activations.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct MlpSpec {
    /// `[input, hidden..., output]`; at least two entries.
    pub sizes: Vec<usize>,
    /// Activation after every hidden layer.
    pub hidden: Activation,
    /// Activation of the output layer.
    pub output: Activation,
}

impl MlpSpec {
    /// `input → hidden × depth → output` with ReLU hidden layers.
    pub fn relu(input: usize, hidden: &[usize], output: usize, output_act: Activation) -> Self {
        let mut sizes = vec![input];
        sizes.extend_from_slice(hidden);
        sizes.push(output);
        MlpSpec {
            sizes,
            hidden: Activation::Relu,
            output: output_act,
        }
    }

    /// Matmul FLOPs of one forward pass over `batch` rows (as [`Mlp::forward_flops`]).
    pub fn forward_flops(&self, batch: usize) -> u64 {
        self.sizes
            .windows(2)
            .map(|w| 2 * (w[0] * w[1] * batch) as u64)
            .sum()
    }
}

/// Where one layer lives in the flat parameter buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layer {
    pub fan_in: usize,
    pub fan_out: usize,
    /// Offset of the `[fan_out, fan_in]` weight.
    pub weight: usize,
    /// Offset of the `[fan_out]` bias.
    pub bias: usize,
    pub act: Activation,
}

/// An MLP's parameters. Gradients and optimiser moments use the same flat layout.
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp<T: Scalar = f32> {
    spec: MlpSpec,
    layers: Vec<Layer>,
    params: Vec<T>,
}

impl<T: Scalar> Mlp<T> {
    /// PyTorch's `nn.Linear` default initialisation: weight and bias ~ U(±1/√fan_in).
    pub fn new(spec: MlpSpec, rng: &mut impl Rng) -> Self {
        let mut net = Self::zeros(spec);
        for l in net.layers.clone() {
            let bound = 1.0 / (l.fan_in as f64).sqrt();
            for p in &mut net.params[l.weight..l.bias + l.fan_out] {
                *p = T::from_f64(rng.gen_range(-bound..bound));
            }
        }
        net
    }

    /// All parameters zero (for gradient buffers and loading).
    ///
    /// # Panics
    /// When the spec has fewer than two sizes or a zero width: a programming error.
    pub fn zeros(spec: MlpSpec) -> Self {
        assert!(
            spec.sizes.len() >= 2,
            "an MLP needs an input and an output size"
        );
        assert!(
            spec.sizes.iter().all(|&s| s > 0),
            "layer widths must be positive"
        );
        let n = spec.sizes.len() - 1;
        let mut layers = Vec::with_capacity(n);
        let mut offset = 0;
        for (i, w) in spec.sizes.windows(2).enumerate() {
            let (fan_in, fan_out) = (w[0], w[1]);
            let act = if i + 1 == n { spec.output } else { spec.hidden };
            layers.push(Layer {
                fan_in,
                fan_out,
                weight: offset,
                bias: offset + fan_in * fan_out,
                act,
            });
            offset += fan_in * fan_out + fan_out;
        }
        Mlp {
            spec,
            layers,
            params: vec![T::ZERO; offset],
        }
    }

    pub fn spec(&self) -> &MlpSpec {
        &self.spec
    }
    pub fn layers(&self) -> &[Layer] {
        &self.layers
    }
    pub fn params(&self) -> &[T] {
        &self.params
    }
    pub fn params_mut(&mut self) -> &mut [T] {
        &mut self.params
    }
    pub fn num_params(&self) -> usize {
        self.params.len()
    }
    pub fn input_dim(&self) -> usize {
        self.spec.sizes[0]
    }
    pub fn output_dim(&self) -> usize {
        *self
            .spec
            .sizes
            .last()
            .expect("sizes has at least two entries")
    }
    /// Widest layer output, which sizes the backward scratch.
    fn max_width(&self) -> usize {
        self.spec.sizes.iter().copied().max().unwrap_or(0)
    }

    /// Matmul FLOPs (2·in·out per sample per layer) of one forward pass over `batch` rows.
    pub fn forward_flops(&self, batch: usize) -> u64 {
        self.layers
            .iter()
            .map(|l| 2 * (l.fan_in * l.fan_out * batch) as u64)
            .sum()
    }

    /// Runs `x` (`batch × input_dim`, row-major) through the net; returns the output
    /// (`batch × output_dim`), stored in `ws` with every layer's output for `backward`.
    ///
    /// # Panics
    /// When `x` has the wrong length or `batch` exceeds the workspace: a caller bug.
    pub fn forward<'w>(&self, x: &[T], batch: usize, ws: &'w mut Workspace<T>) -> &'w [T] {
        assert_eq!(
            x.len(),
            batch * self.input_dim(),
            "input length must be batch × input_dim"
        );
        assert!(
            batch <= ws.max_batch,
            "batch {batch} exceeds the workspace's {}",
            ws.max_batch
        );
        assert_eq!(
            ws.outputs.len(),
            self.layers.len(),
            "workspace built for another net"
        );
        let Workspace { outputs, gemm, .. } = ws;
        for (i, l) in self.layers.iter().enumerate() {
            let (before, rest) = outputs.split_at_mut(i);
            let input: &[T] = if i == 0 {
                x
            } else {
                &before[i - 1][..batch * l.fan_in]
            };
            let out = &mut rest[0][..batch * l.fan_out];
            let w = &self.params[l.weight..l.bias];
            let b = &self.params[l.bias..l.bias + l.fan_out];
            // out = input · Wᵀ: input is batch × in, Wᵀ is read from W (out × in) transposed.
            let product = Product::new(
                T::ONE,
                MatRef::row_major(input, batch, l.fan_in, l.fan_in),
                MatRef::row_major(w, l.fan_out, l.fan_in, l.fan_in).t(),
                T::ZERO,
                MatMut::row_major(out, batch, l.fan_out),
            );
            // SAFETY: the views lie inside their slices (checked as made); out is a distinct
            // buffer from input and w.
            unsafe { gemm.run(&product) };
            add_bias_and_activate(out, b, l.act);
        }
        let last = self.layers.len() - 1;
        &ws.outputs[last][..batch * self.output_dim()]
    }

    /// Backpropagates `d_out` (dL/d output, `batch × output_dim`) through the activations stored by
    /// the last `forward(x, batch, ws)`.
    ///
    /// - `grads`: when given, receives dL/d params (flat layout); added to its contents when
    ///   `accumulate`, else overwritten. Pass `None` to skip weight gradients entirely (the actor's
    ///   loss needs only dQ/da through the critic).
    /// - `d_input`: when given, receives dL/dx (`batch × input_dim`), overwritten.
    #[allow(clippy::too_many_arguments)]
    pub fn backward(
        &self,
        x: &[T],
        batch: usize,
        ws: &mut Workspace<T>,
        d_out: &[T],
        mut grads: Option<&mut [T]>,
        accumulate: bool,
        d_input: Option<&mut [T]>,
    ) {
        assert_eq!(
            x.len(),
            batch * self.input_dim(),
            "input length must be batch × input_dim"
        );
        assert_eq!(
            d_out.len(),
            batch * self.output_dim(),
            "d_out must be batch × output_dim"
        );
        assert!(batch <= ws.max_batch, "batch {batch} exceeds the workspace");
        if let Some(g) = grads.as_deref() {
            assert_eq!(
                g.len(),
                self.params.len(),
                "gradient buffer must match the parameters"
            );
        }
        let n = self.layers.len();
        let Workspace {
            outputs,
            delta,
            delta_next,
            gemm,
            ..
        } = ws;
        // delta = d_out ⊙ act'(output of the last layer)
        let last = &self.layers[n - 1];
        let d = &mut delta[..batch * last.fan_out];
        d.copy_from_slice(d_out);
        scale_by_derivative(d, &outputs[n - 1], last.act);
        let mut d_input = d_input;
        for i in (0..n).rev() {
            let l = &self.layers[i];
            let input: &[T] = if i == 0 {
                x
            } else {
                &outputs[i - 1][..batch * l.fan_in]
            };
            let cur = &delta[..batch * l.fan_out];
            if let Some(g) = grads.as_deref_mut() {
                let (gw, gb) = g[l.weight..l.bias + l.fan_out].split_at_mut(l.fan_in * l.fan_out);
                let beta = if accumulate { T::ONE } else { T::ZERO };
                // dW = curᵀ · input: (out × batch) · (batch × in).
                let product = Product::new(
                    T::ONE,
                    MatRef::row_major(cur, batch, l.fan_out, l.fan_out).t(),
                    MatRef::row_major(input, batch, l.fan_in, l.fan_in),
                    beta,
                    MatMut::row_major(gw, l.fan_out, l.fan_in),
                );
                // SAFETY: the views lie inside their slices; gw aliases neither cur nor input.
                unsafe { gemm.run(&product) };
                if !accumulate {
                    gb.fill(T::ZERO);
                }
                for row in cur.chunks_exact(l.fan_out) {
                    for (b, &d) in gb.iter_mut().zip(row) {
                        *b += d;
                    }
                }
            }
            let target: Option<&mut [T]> = if i > 0 {
                Some(&mut delta_next[..batch * l.fan_in])
            } else {
                d_input.as_deref_mut()
            };
            if let Some(dx) = target {
                assert_eq!(
                    dx.len(),
                    batch * l.fan_in,
                    "d_input must be batch × input_dim"
                );
                let w = &self.params[l.weight..l.bias];
                // dx = cur · W: (batch × out) · (out × in).
                let product = Product::new(
                    T::ONE,
                    MatRef::row_major(cur, batch, l.fan_out, l.fan_out),
                    MatRef::row_major(w, l.fan_out, l.fan_in, l.fan_in),
                    T::ZERO,
                    MatMut::row_major(dx, batch, l.fan_in),
                );
                // SAFETY: the views lie inside their slices; dx is a separate buffer from cur
                // and w.
                unsafe { gemm.run(&product) };
            }
            if i > 0 {
                let prev = &self.layers[i - 1];
                scale_by_derivative(
                    &mut delta_next[..batch * l.fan_in],
                    &outputs[i - 1],
                    prev.act,
                );
                std::mem::swap(delta, delta_next);
            }
        }
    }
}

/// `y = act(y + b)` row by row; the activation is matched once so each loop vectorises.
fn add_bias_and_activate<T: Scalar>(out: &mut [T], b: &[T], act: Activation) {
    let rows = out.chunks_exact_mut(b.len());
    match act {
        Activation::Identity => rows.for_each(|r| r.iter_mut().zip(b).for_each(|(y, &b)| *y += b)),
        Activation::Relu => rows.for_each(|r| {
            r.iter_mut().zip(b).for_each(|(y, &b)| {
                let v = *y + b;
                *y = if v > T::ZERO { v } else { T::ZERO };
            })
        }),
        Activation::Tanh => {
            rows.for_each(|r| r.iter_mut().zip(b).for_each(|(y, &b)| *y = (*y + b).tanh()))
        }
    }
}

/// `d *= act'(y)` elementwise, from the stored outputs `y`.
fn scale_by_derivative<T: Scalar>(d: &mut [T], y: &[T], act: Activation) {
    match act {
        Activation::Identity => {}
        // A select, not a conditional store, so the loop vectorises.
        Activation::Relu => d
            .iter_mut()
            .zip(y)
            .for_each(|(d, &y)| *d = if y > T::ZERO { *d } else { T::ZERO }),
        Activation::Tanh => d.iter_mut().zip(y).for_each(|(d, &y)| *d *= T::ONE - y * y),
    }
}

/// Preallocated buffers for forward and backward over up to `max_batch` rows, so a training step
/// allocates nothing.
#[derive(Debug, Clone)]
pub struct Workspace<T: Scalar = f32> {
    max_batch: usize,
    /// Output of every layer (after activation), `max_batch × fan_out` each.
    outputs: Vec<Vec<T>>,
    /// Backward scratch: the gradient at the current layer and the next one down.
    delta: Vec<T>,
    delta_next: Vec<T>,
    /// The GEMM this workspace's passes run, with its packing buffers.
    gemm: Gemm,
}

impl<T: Scalar> Workspace<T> {
    pub fn new(net: &Mlp<T>, max_batch: usize) -> Self {
        let width = net.max_width();
        Workspace {
            max_batch,
            outputs: net
                .layers
                .iter()
                .map(|l| vec![T::ZERO; max_batch * l.fan_out])
                .collect(),
            delta: vec![T::ZERO; max_batch * width],
            delta_next: vec![T::ZERO; max_batch * width],
            gemm: Gemm::default(),
        }
    }

    /// The same workspace running its products as `matmul` (falling back to f32 where the CPU
    /// cannot; [`Workspace::matmul`] says what runs), its f32 ones on the default kernels.
    pub fn with_matmul(self, matmul: Matmul) -> Self {
        self.with_kernels(matmul, F32Kernels::Auto)
    }

    /// As [`Workspace::with_matmul`], its f32 products on `f32_kernels` (benchmarks time both).
    pub fn with_kernels(mut self, matmul: Matmul, f32_kernels: F32Kernels) -> Self {
        self.gemm = Gemm::new(matmul, f32_kernels);
        self
    }

    /// The arithmetic that actually runs.
    pub fn matmul(&self) -> Matmul {
        self.gemm.kind()
    }
    pub fn max_batch(&self) -> usize {
        self.max_batch
    }
    /// The last forward's output for `batch` rows.
    pub fn output(&self, batch: usize) -> &[T] {
        let last = self.outputs.last().expect("at least one layer");
        &last[..batch * (last.len() / self.max_batch)]
    }
}
