//! The CNN on CPU backends as a Burn backend extension ([`HostConv`]): one convolution, or the
//! whole CNN as one operation, computed on the host
//! by [`super::host`] (the SIMD kernels of [`super::direct`], or im2col + `gemm`), with the
//! backward written by hand (Burn 0.22's `#[backend_extension]`; the autodiff steps follow
//! Burn's own `backend_extension_runtime` test).
//!
//! Why: on flex, `Conv2d` on the CNN's shapes runs at a fraction of the host kernels' speed, and
//! its input gradient (a `conv_transpose2d`) costs 3x the forward pass (`cargo run --release
//! --example convprobe`); on ndarray that gradient is a naive loop. As one operation, the CNN's
//! intermediate tensors (2.9 MB at batch 32 after the first layer) never leave the per-thread
//! buffers, and none of its work runs on one thread through Burn's ops (README, Speed).
//!
//! [`cnn_q`] and [`conv2d`] (with [`conv2d_relu`]) are the entry points: on ndarray and flex they run
//! this extension, elsewhere (wgpu) Burn's own `Conv2d`, `relu` and `Linear`. Only valid
//! (unpadded) square-kernel convolutions with equal strides are handled.

#![allow(deprecated)] // NdArray is deprecated in Burn 0.22 (flex replaces it); every test runs on it

use burn::backend::autodiff::{
    Autodiff,
    checkpoint::{base::Checkpointer, strategy::CheckpointStrategy},
    grads::Gradients,
    ops::{Backward, Ops, OpsKind},
};
use burn::backend::{Backend, Dispatch, TensorMetadata, backend_extension, tensor::FloatTensor};
use burn::nn::conv::Conv2d;
use burn::prelude::*;

use super::host::{backward, cnn_backward, cnn_forward, forward, pool, pool_backward};
use super::im2col::Geometry;

#[cfg(feature = "flex")]
use burn::backend::Flex;
#[cfg(feature = "ndarray")]
use burn::backend::NdArray;

/// The convolution as a backend operation, with a handwritten backward on `Autodiff`.
#[backend_extension(NdArray: cfg(feature = "ndarray"), Flex: cfg(feature = "flex"), Autodiff)]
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

    /// The whole CNN as one operation: the input averaged over `pool` x `pool` blocks (1: as
    /// it is), the trunk, flattened, then the dense layer `wf [d_in, d_out]`, `bf [d_out]` ->
    /// `[n, d_out]`. Its backward pass keeps the trunk's output.
    #[allow(clippy::too_many_arguments)]
    fn host_cnn(
        x: FloatTensor<Self>,
        w1: FloatTensor<Self>,
        b1: FloatTensor<Self>,
        w2: FloatTensor<Self>,
        b2: FloatTensor<Self>,
        wf: FloatTensor<Self>,
        bf: FloatTensor<Self>,
        stride: usize,
        pool: usize,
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
    let (weight, bias) = weight_and_bias(layer, &x.device());
    Tensor::from_dispatch(<Dispatch as HostConv>::host_conv(
        x.into_dispatch(),
        weight.into_dispatch(),
        bias.into_dispatch(),
        stride,
        relu,
    ))
}

/// The CNN's Q-values: `fc(flatten(relu(conv2(relu(conv1(avg_pool(x)))))))`, `[n, c, h, w]` ->
/// `[n, d_out]`, both convolutions with `stride`, the input first averaged over `pool` x `pool`
/// blocks of pixels (1: as it is): one host operation on the CPU backends, Burn's `avg_pool2d`,
/// `Conv2d`, `relu` and `Linear` elsewhere.
pub fn cnn_q(
    conv1: &Conv2d,
    conv2: &Conv2d,
    fc: &burn::nn::Linear,
    x: Tensor<4>,
    stride: usize,
    pool: usize,
) -> Tensor<2> {
    if !runs_on(&x.device()) {
        use burn::tensor::{module::avg_pool2d, ops::AvgPoolOptions};
        let x = match pool {
            1 => x,
            p => avg_pool2d(x, AvgPoolOptions::new([p, p]).with_stride([p, p])),
        };
        let trunk = conv2d_relu(conv2, conv2d_relu(conv1, x, stride), stride);
        let hidden: Tensor<2> = trunk.flatten(1, 3);
        return fc.forward(hidden);
    }
    let device = x.device();
    let (w1, b1) = weight_and_bias(conv1, &device);
    let (w2, b2) = weight_and_bias(conv2, &device);
    let wf = fc.weight.val();
    let bf = bias_or_zeros(&fc.bias, wf.dims()[1], &device);
    Tensor::from_dispatch(<Dispatch as HostConv>::host_cnn(
        x.into_dispatch(),
        w1.into_dispatch(),
        b1.into_dispatch(),
        w2.into_dispatch(),
        b2.into_dispatch(),
        wf.into_dispatch(),
        bf.into_dispatch(),
        stride,
        pool,
    ))
}

/// A convolution's weight, and its bias or zeros.
fn weight_and_bias(layer: &Conv2d, device: &Device) -> (Tensor<4>, Tensor<1>) {
    let weight = layer.weight.val();
    let bias = bias_or_zeros(&layer.bias, weight.dims()[0], device);
    (weight, bias)
}

/// A layer's bias, or `len` zeros for a layer without one.
fn bias_or_zeros(
    bias: &Option<burn::module::Param<Tensor<1>>>,
    len: usize,
    device: &Device,
) -> Tensor<1> {
    match bias {
        Some(b) => b.val(),
        None => Tensor::zeros([len], device),
    }
}

/// Whether [`HostConv`] runs on `device` (ndarray and flex, with or without autodiff).
pub fn runs_on(device: &Device) -> bool {
    use burn::backend::DispatchDevice;
    match device.clone().inner().as_dispatch() {
        #[cfg(feature = "ndarray")]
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

#[cfg(feature = "ndarray")]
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

/// The geometries of the trunk's two layers.
fn trunk_geometry(x: &[usize], w1: &[usize], w2: &[usize], stride: usize) -> (Geometry, Geometry) {
    let g1 = Geometry::new(dims4(x), dims4(w1), stride);
    let g2 = g1.then(dims4(w2), stride);
    (g1, g2)
}

/// `x`'s values and shape on the host, averaged over `p` x `p` blocks of pixels.
fn pooled<B: HostValues>(x: FloatTensor<B>, p: usize) -> (Pooled<B::Values>, Vec<usize>) {
    let (x, xs) = B::host_values(x);
    if p == 1 {
        return (Pooled::Whole(x), xs);
    }
    let (x, shape) = pool(&x, dims4(&xs), p);
    (Pooled::Averaged(x), shape.to_vec())
}

/// An input as the trunk reads it: the backend's own values, or averaged into a new buffer.
enum Pooled<V> {
    Whole(V),
    Averaged(Vec<f32>),
}

impl<V: std::ops::Deref<Target = [f32]>> std::ops::Deref for Pooled<V> {
    type Target = [f32];

    fn deref(&self) -> &[f32] {
        match self {
            Pooled::Whole(v) => v,
            Pooled::Averaged(v) => v,
        }
    }
}

/// What the backward pass keeps of a forward pass: the trunk's output, and the pooled input where
/// there is a pool.
type Kept = (Vec<f32>, Option<Vec<f32>>);

/// [`HostConv::host_cnn`] for any CPU backend: the Q-values, and if `keep` what the backward
/// pass needs ([`Kept`]).
fn host_cnn_on<B: HostValues>(
    x: FloatTensor<B>,
    [w1, b1, w2, b2, wf, bf]: [FloatTensor<B>; 6],
    stride: usize,
    pool: usize,
    keep: bool,
) -> (FloatTensor<B>, Option<Kept>) {
    let device = x.device();
    let (x, xs) = pooled::<B>(x, pool);
    let (w1, w1s) = B::host_values(w1);
    let (b1, _) = B::host_values(b1);
    let (w2, w2s) = B::host_values(w2);
    let (b2, _) = B::host_values(b2);
    let (wf, _) = B::host_values(wf);
    let (bf, _) = B::host_values(bf);
    let (g1, g2) = trunk_geometry(&xs, &w1s, &w2s, stride);
    let (q, hidden) = cnn_forward(&x, (&w1, &b1), (&w2, &b2), (&wf, &bf), &g1, &g2, keep);
    let kept = hidden.map(|hidden| match x {
        Pooled::Averaged(x) => (hidden, Some(x)),
        Pooled::Whole(_) => (hidden, None),
    });
    (to_backend::<B>(q, vec![g2.n, bf.len()], &device), kept)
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

            fn host_cnn(
                x: FloatTensor<Self>,
                w1: FloatTensor<Self>,
                b1: FloatTensor<Self>,
                w2: FloatTensor<Self>,
                b2: FloatTensor<Self>,
                wf: FloatTensor<Self>,
                bf: FloatTensor<Self>,
                stride: usize,
                pool: usize,
            ) -> FloatTensor<Self> {
                host_cnn_on::<Self>(x, [w1, b1, w2, b2, wf, bf], stride, pool, false).0
            }
        }
    )*};
}

#[cfg(feature = "ndarray")]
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

/// The whole CNN's backward step: its input, `w1`, `b1`, `w2`, `wf`, the stride, the pool, the
/// trunk's output and, with a pool, the pooled input.
#[derive(Debug)]
struct HostCnnBackward;

type CnnState<B> = (
    [FloatTensor<B>; 5],
    usize,
    usize,
    Vec<f32>,
    Option<Vec<f32>>,
);

impl<B: HostValues> Backward<B, 7> for HostCnnBackward {
    type State = CnnState<B>;

    fn backward(self, ops: Ops<Self::State, 7>, grads: &mut Gradients, _: &mut Checkpointer) {
        let dq = grads.consume::<B>(&ops.node);
        let ([x, w1, b1, w2, wf], stride, pool, hidden, pooled_x) = ops.state;
        let device = x.device();
        let whole = x.shape().to_vec();
        let (x, xs) = match pooled_x {
            Some(x) => {
                let [n, c, h, w] = dims4(&whole);
                (Pooled::Averaged(x), vec![n, c, h / pool, w / pool])
            }
            None => pooled::<B>(x, 1),
        };
        let (w1, w1s) = B::host_values(w1);
        let (b1, b1s) = B::host_values(b1);
        let (w2, w2s) = B::host_values(w2);
        let (wf, wfs) = B::host_values(wf);
        let (dq, _) = B::host_values(dq);
        let (g1, g2) = trunk_geometry(&xs, &w1s, &w2s, stride);
        let input_grad = ops.parents[0].is_some();
        let (dx, [dw1, db1, dw2, db2, dwf, dbf]) =
            cnn_backward(&x, (&w1, &b1), &w2, &wf, &hidden, &dq, &g1, &g2, input_grad);
        let dx = dx.map(|dx| match pool {
            1 => dx,
            p => pool_backward(&dx, dims4(&whole), p),
        });
        let shapes = [whole, w1s, b1s, w2s, vec![g2.f], wfs.clone(), vec![wfs[1]]];
        let values = [
            dx,
            Some(dw1),
            Some(db1),
            Some(dw2),
            Some(db2),
            Some(dwf),
            Some(dbf),
        ];
        for ((node, values), shape) in ops.parents.into_iter().zip(values).zip(shapes) {
            if let (Some(node), Some(values)) = (node, values) {
                grads.register::<B>(node.id, to_backend::<B>(values, shape, &device));
            }
        }
    }
}

impl<B: HostConv + HostValues, C: CheckpointStrategy> HostConv for Autodiff<B, C> {
    fn host_cnn(
        x: FloatTensor<Self>,
        w1: FloatTensor<Self>,
        b1: FloatTensor<Self>,
        w2: FloatTensor<Self>,
        b2: FloatTensor<Self>,
        wf: FloatTensor<Self>,
        bf: FloatTensor<Self>,
        stride: usize,
        pool: usize,
    ) -> FloatTensor<Self> {
        let nodes = [&x, &w1, &b1, &w2, &b2, &wf, &bf].map(|t| t.node());
        match HostCnnBackward
            .prepare::<C>(nodes)
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let p = |t: &FloatTensor<Self>| t.primitive().clone();
                let kept = [p(&x), p(&w1), p(&b1), p(&w2), p(&wf)];
                let (q, hidden) = host_cnn_on::<B>(
                    p(&x),
                    [p(&w1), p(&b1), p(&w2), p(&b2), p(&wf), p(&bf)],
                    stride,
                    pool,
                    true,
                );
                let (hidden, pooled_x) = hidden.expect("kept");
                prep.finish((kept, stride, pool, hidden, pooled_x), q)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::host_cnn(
                x.into_primitive(),
                w1.into_primitive(),
                b1.into_primitive(),
                w2.into_primitive(),
                b2.into_primitive(),
                wf.into_primitive(),
                bf.into_primitive(),
                stride,
                pool,
            )),
        }
    }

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
