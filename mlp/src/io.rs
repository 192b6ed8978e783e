//! Saving and loading parameters in safetensors with PyTorch `nn.Sequential` names: the Linear
//! layers of `Sequential(Linear, act, Linear, act, Linear)` are modules 0, 2, 4, so layer `l` is
//! stored as `{prefix}{2l}.weight` (`[out, in]`) and `{prefix}{2l}.bias` (`[out]`).

use std::collections::HashMap;

use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};

use crate::{Mlp, Scalar};

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IoError {
    #[error("tensor {0} is missing")]
    Missing(String),
    #[error(
        "tensor {name} has shape {found:?} and dtype {dtype:?}; expected {expected:?} of {want:?}"
    )]
    Shape {
        name: String,
        found: Vec<usize>,
        expected: Vec<usize>,
        dtype: Dtype,
        want: Dtype,
    },
    #[error("safetensors: {0}")]
    Format(#[from] safetensors::SafeTensorError),
}

/// Name, shape and little-endian bytes of a tensor to write.
pub struct Tensor {
    pub name: String,
    pub shape: Vec<usize>,
    pub dtype: Dtype,
    pub bytes: Vec<u8>,
}

impl Tensor {
    pub fn from_slice<T: Scalar + ToLeBytes>(
        name: impl Into<String>,
        shape: Vec<usize>,
        data: &[T],
    ) -> Self {
        assert_eq!(
            shape.iter().product::<usize>(),
            data.len(),
            "shape does not match data"
        );
        let mut bytes = Vec::with_capacity(std::mem::size_of_val(data));
        for x in data {
            x.extend_le(&mut bytes);
        }
        Tensor {
            name: name.into(),
            shape,
            dtype: T::DTYPE,
            bytes,
        }
    }
}

/// Little-endian encoding of the engine's scalars.
pub trait ToLeBytes: Sized {
    fn extend_le(&self, out: &mut Vec<u8>);
    fn from_le(bytes: &[u8]) -> Self;
}
impl ToLeBytes for f32 {
    fn extend_le(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_le_bytes())
    }
    fn from_le(b: &[u8]) -> Self {
        f32::from_le_bytes([b[0], b[1], b[2], b[3]])
    }
}
impl ToLeBytes for f64 {
    fn extend_le(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_le_bytes())
    }
    fn from_le(b: &[u8]) -> Self {
        let mut a = [0u8; 8];
        a.copy_from_slice(&b[..8]);
        f64::from_le_bytes(a)
    }
}

/// Tensors for `net`'s parameters (or any buffer in the same layout, such as Adam moments).
pub fn mlp_tensors<T: Scalar + ToLeBytes>(net: &Mlp<T>, values: &[T], prefix: &str) -> Vec<Tensor> {
    assert_eq!(
        values.len(),
        net.num_params(),
        "buffer is not in this net's layout"
    );
    let mut out = Vec::new();
    for (l, layer) in net.layers().iter().enumerate() {
        let w = &values[layer.weight..layer.bias];
        let b = &values[layer.bias..layer.bias + layer.fan_out];
        out.push(Tensor::from_slice(
            format!("{prefix}{}.weight", 2 * l),
            vec![layer.fan_out, layer.fan_in],
            w,
        ));
        out.push(Tensor::from_slice(
            format!("{prefix}{}.bias", 2 * l),
            vec![layer.fan_out],
            b,
        ));
    }
    out
}

/// Serialises tensors (plus string metadata) to safetensors bytes.
pub fn to_bytes(
    tensors: &[Tensor],
    metadata: Option<HashMap<String, String>>,
) -> Result<Vec<u8>, IoError> {
    let views: Vec<(String, TensorView<'_>)> = tensors
        .iter()
        .map(|t| {
            Ok((
                t.name.clone(),
                TensorView::new(t.dtype, t.shape.clone(), &t.bytes)?,
            ))
        })
        .collect::<Result<_, safetensors::SafeTensorError>>()?;
    Ok(safetensors::serialize(views, metadata)?)
}

/// Reads tensor `name` as a flat vector, checking shape and dtype.
pub fn read_tensor<T: Scalar + ToLeBytes>(
    st: &SafeTensors<'_>,
    name: &str,
    shape: &[usize],
) -> Result<Vec<T>, IoError> {
    let view = st
        .tensor(name)
        .map_err(|_| IoError::Missing(name.to_owned()))?;
    if view.shape() != shape || view.dtype() != T::DTYPE {
        return Err(IoError::Shape {
            name: name.to_owned(),
            found: view.shape().to_vec(),
            expected: shape.to_vec(),
            dtype: view.dtype(),
            want: T::DTYPE,
        });
    }
    let size = std::mem::size_of::<T>();
    Ok(view.data().chunks_exact(size).map(T::from_le).collect())
}

/// Fills `values` (in `net`'s layout) from the tensors written by [`mlp_tensors`] with `prefix`.
pub fn read_mlp<T: Scalar + ToLeBytes>(
    st: &SafeTensors<'_>,
    net: &Mlp<T>,
    prefix: &str,
    values: &mut [T],
) -> Result<(), IoError> {
    assert_eq!(
        values.len(),
        net.num_params(),
        "buffer is not in this net's layout"
    );
    for (l, layer) in net.layers().iter().enumerate() {
        let w = read_tensor::<T>(
            st,
            &format!("{prefix}{}.weight", 2 * l),
            &[layer.fan_out, layer.fan_in],
        )?;
        let b = read_tensor::<T>(st, &format!("{prefix}{}.bias", 2 * l), &[layer.fan_out])?;
        values[layer.weight..layer.bias].copy_from_slice(&w);
        values[layer.bias..layer.bias + layer.fan_out].copy_from_slice(&b);
    }
    Ok(())
}
