//! The CNN's convolutions on CPU backends as a Burn backend extension ([`HostConv`]): the host
//! im2col + `gemm` convolution of [`super::im2col`], with its backward written by hand (Burn
//! 0.22's `#[backend_extension]`; the autodiff step follows Burn's own `backend_extension_runtime`
//! test).
//!
//! Why: on flex, `Conv2d` on the CNN's shapes runs at a fraction of the `gemm` crate's speed, and
//! its input gradient (a `conv_transpose2d`) costs 3x the forward pass (`cargo run --release
//! --example convprobe`); on ndarray that gradient is a naive loop. A strided valid convolution
//! is one matrix product per sample of its im2col patches, and so are both its gradients
//! (`cargo run --release --example convprobe` times both paths).
//!
//! [`conv2d`] is the entry point: on ndarray and flex it runs this extension, elsewhere (wgpu) Burn's
//! own `Conv2d`. Only valid (unpadded) square-kernel convolutions with equal strides are handled.

#![allow(deprecated)] // NdArray is deprecated in Burn 0.22 (flex replaces it); every test runs on it

use burn::backend::autodiff::{
    Autodiff,
    checkpoint::{base::Checkpointer, strategy::CheckpointStrategy},
    grads::Gradients,
    ops::{Backward, Ops, OpsKind},
};
use burn::backend::{
    Backend, Dispatch, NdArray, TensorMetadata, backend_extension, tensor::FloatTensor,
};
use burn::nn::conv::Conv2d;
use burn::prelude::*;

use super::im2col::{Geometry, backward, forward};

#[cfg(feature = "flex")]
use burn::backend::Flex;

/// The convolution as a backend operation, with a handwritten backward on `Autodiff`.
#[backend_extension(NdArray, Flex: cfg(feature = "flex"), Autodiff)]
pub trait HostConv: burn::backend::Backend {
    /// `x [n, c, h, w]`, `weight [f, c, k, k]`, `bias [f]` -> `[n, f, o, o]`,
    /// `o = (h - k) / stride + 1`, through a ReLU when `relu` (fused: no separate pass over the
    /// output, forward or backward).
    fn host_conv(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        stride: usize,
        relu: bool,
    ) -> FloatTensor<Self>;
}

/// `layer` applied to `x [n, c, h, w]` -> `[n, f, o, o]`: this module's host convolution on the
/// CPU backends, Burn's `Conv2d` on the others.
pub fn conv2d(layer: &Conv2d, x: Tensor<4>, stride: usize) -> Tensor<4> {
    host_or_burn(layer, x, stride, false)
}

/// `relu(layer(x))`, `[n, c, h, w]` -> `[n, f, o, o]`, with the ReLU fused into the host
/// convolution on the CPU backends.
pub fn conv2d_relu(layer: &Conv2d, x: Tensor<4>, stride: usize) -> Tensor<4> {
    host_or_burn(layer, x, stride, true)
}

fn host_or_burn(layer: &Conv2d, x: Tensor<4>, stride: usize, relu: bool) -> Tensor<4> {
    if !runs_on(&x.device()) {
        let y = layer.forward(x);
        return if relu {
            burn::tensor::activation::relu(y)
        } else {
            y
        };
    }
    let weight = layer.weight.val();
    let bias = match &layer.bias {
        Some(b) => b.val(),
        None => Tensor::zeros([weight.dims()[0]], &x.device()),
    };
    Tensor::from_dispatch(<Dispatch as HostConv>::host_conv(
        x.into_dispatch(),
        weight.into_dispatch(),
        bias.into_dispatch(),
        stride,
        relu,
    ))
}

/// Whether [`HostConv`] runs on `device` (ndarray and flex, with or without autodiff).
pub fn runs_on(device: &Device) -> bool {
    use burn::backend::DispatchDevice;
    match device.clone().inner().as_dispatch() {
        DispatchDevice::NdArray(_) => true,
        #[cfg(feature = "flex")]
        DispatchDevice::Flex(_) => true,
        _ => false,
    }
}

/// A CPU backend's float tensor as contiguous f32 values on the host.
trait HostValues: Backend {
    /// The values, without a copy where the backend allows it.
    type Values: std::ops::Deref<Target = [f32]>;
    /// `t`'s values and shape.
    fn host_values(t: FloatTensor<Self>) -> (Self::Values, Vec<usize>);
}

/// A CPU backend's tensor read into a new vector. Their reads are ready at once; anything else
/// is a bug.
fn host_copy<B: Backend>(t: FloatTensor<B>) -> (Vec<f32>, Vec<usize>) {
    use std::future::Future;
    use std::task::{Context, Poll, Waker};
    let mut read = std::pin::pin!(B::float_into_data(t));
    let Poll::Ready(data) = read.as_mut().poll(&mut Context::from_waker(Waker::noop())) else {
        panic!("host_conv: a CPU backend's read was not ready");
    };
    let data = data.expect("host_conv: reading a CPU tensor");
    let shape = data.shape().to_vec();
    let values = data
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("host_conv: f32 data");
    (values, shape)
}

impl HostValues for NdArray {
    type Values = Vec<f32>;
    fn host_values(t: FloatTensor<Self>) -> (Vec<f32>, Vec<usize>) {
        host_copy::<Self>(t)
    }
}

/// A flex tensor known to be contiguous f32, read in place: flex's `into_data` copies a shared
/// tensor twice (once out of its `Arc`, once to align), and these reads were a twentieth of a
/// CNN train step (`perf record --call-graph dwarf` on a training run).
#[cfg(feature = "flex")]
struct FlexValues(burn::backend::flex::FlexTensor);

#[cfg(feature = "flex")]
impl std::ops::Deref for FlexValues {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        self.0
            .as_slice::<f32>()
            .expect("FlexValues holds contiguous f32 by construction")
    }
}

#[cfg(feature = "flex")]
impl HostValues for Flex {
    type Values = FlexValues;
    fn host_values(t: FloatTensor<Self>) -> (FlexValues, Vec<usize>) {
        let shape = t.shape().to_vec();
        let t = if t.as_slice::<f32>().is_some() {
            t
        } else {
            let (values, shape) = host_copy::<Self>(t);
            burn::backend::flex::FlexTensor::from_data(TensorData::new(values, shape))
        };
        (FlexValues(t), shape)
    }
}

fn dims4(shape: &[usize]) -> [usize; 4] {
    shape
        .try_into()
        .unwrap_or_else(|_| panic!("host_conv: a 4-D tensor, got {shape:?}"))
}

fn to_backend<B: Backend>(
    values: Vec<f32>,
    shape: Vec<usize>,
    device: &B::Device,
) -> FloatTensor<B> {
    B::float_from_data(TensorData::new(values, shape), device)
}

/// [`HostConv::host_conv`] for any CPU backend.
fn host_conv_on<B: HostValues>(
    x: FloatTensor<B>,
    weight: FloatTensor<B>,
    bias: FloatTensor<B>,
    stride: usize,
    relu: bool,
) -> FloatTensor<B> {
    let device = x.device();
    let (x, xs) = B::host_values(x);
    let (w, ws) = B::host_values(weight);
    let (b, _) = B::host_values(bias);
    let g = Geometry::new(dims4(&xs), dims4(&ws), stride);
    let y = forward(&x, &w, &b, &g, relu);
    to_backend::<B>(y, vec![g.n, g.f, g.oh, g.ow], &device)
}

/// The CPU backends run [`host_conv_on`].
macro_rules! host_conv_on_the_host {
    ($($backend:ty),*) => {$(
        impl HostConv for $backend {
            fn host_conv(
                x: FloatTensor<Self>,
                weight: FloatTensor<Self>,
                bias: FloatTensor<Self>,
                stride: usize,
                relu: bool,
            ) -> FloatTensor<Self> {
                host_conv_on::<Self>(x, weight, bias, stride, relu)
            }
        }
    )*};
}

host_conv_on_the_host!(NdArray);
#[cfg(feature = "flex")]
host_conv_on_the_host!(Flex);

/// The backward step's state: the saved input and weight (the patches are read again from the
/// input, which keeps a step's saved state at the input's size), the stride, and the output where
/// a ReLU was fused (its zeros stop the gradient).
#[derive(Debug)]
struct HostConvBackward;

impl<B: HostValues> Backward<B, 3> for HostConvBackward {
    type State = (
        FloatTensor<B>,
        FloatTensor<B>,
        usize,
        Option<FloatTensor<B>>,
    );

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_x, node_w, node_b] = ops.parents;
        let dy = grads.consume::<B>(&ops.node);
        let (x, weight, stride, y) = ops.state;
        let device = x.device();
        let (x, xs) = B::host_values(x);
        let (w, ws) = B::host_values(weight);
        let (dy, _) = B::host_values(dy);
        let y = y.map(|y| B::host_values(y).0);
        let g = Geometry::new(dims4(&xs), dims4(&ws), stride);
        let (dx, dw, db) = backward(&x, &w, &dy, y.as_deref(), &g, node_x.is_some());
        if let (Some(node), Some(dx)) = (node_x, dx) {
            grads.register::<B>(node.id, to_backend::<B>(dx, xs, &device));
        }
        if let Some(node) = node_w {
            grads.register::<B>(node.id, to_backend::<B>(dw, ws, &device));
        }
        if let Some(node) = node_b {
            grads.register::<B>(node.id, to_backend::<B>(db, vec![g.f], &device));
        }
    }
}

impl<B: HostConv + HostValues, C: CheckpointStrategy> HostConv for Autodiff<B, C> {
    fn host_conv(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        stride: usize,
        relu: bool,
    ) -> FloatTensor<Self> {
        match HostConvBackward
            .prepare::<C>([x.node(), weight.node(), bias.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let (x, w) = (x.primitive().clone(), weight.primitive().clone());
                let y = B::host_conv(x.clone(), w.clone(), bias.into_primitive(), stride, relu);
                prep.finish((x, w, stride, relu.then(|| y.clone())), y)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::host_conv(
                x.into_primitive(),
                weight.into_primitive(),
                bias.into_primitive(),
                stride,
                relu,
            )),
        }
    }
}
