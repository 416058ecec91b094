//! The paper's CNN (section 5.4.3): conv 16 @ 5x5 stride 2, ReLU, conv 32 @ 5x5 stride 2, ReLU,
//! flatten, linear to 2. On 80 x 80 frames: 80 -> 38 -> 17, and 17 * 17 * 32 = 9248.

use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{Linear, LinearConfig, Relu};
use burn::prelude::*;

/// Side of a valid (unpadded) convolution's output.
pub const fn conv_out(side: usize, kernel: usize, stride: usize) -> usize {
    (side - kernel) / stride + 1
}

/// The CNN's input: `frames` stacked 80 x 80 frames (1 is the paper's input; 2 or 4 let the
/// network see the velocity).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CnnConfig {
    pub frames: usize,
    pub side: usize,
}

impl CnnConfig {
    /// The flattened size after the two convolutions (9248 for 80 x 80), computed, not assumed.
    pub fn flat(&self) -> usize {
        let s = conv_out(conv_out(self.side, 5, 2), 5, 2);
        32 * s * s
    }
}

#[derive(Module, Debug)]
pub struct Cnn {
    conv1: Conv2d,
    conv2: Conv2d,
    fc: Linear,
    relu: Relu,
}

impl Cnn {
    pub fn new(config: CnnConfig, device: &Device) -> Self {
        Cnn {
            conv1: Conv2dConfig::new([config.frames, 16], [5, 5])
                .with_stride([2, 2])
                .init(device),
            conv2: Conv2dConfig::new([16, 32], [5, 5])
                .with_stride([2, 2])
                .init(device),
            fc: LinearConfig::new(config.flat(), 2).init(device),
            relu: Relu::new(),
        }
    }

    /// The same network on the im2col patches of `n` inputs (see [`im2col`]), the fast path
    /// on CPU backends: conv1 becomes one matrix product, and its backward needs no input
    /// gradient. `[n * 38 * 38, frames * 25]` -> conv1 as a matmul `[n * 38 * 38, 16]` ->
    /// `[n, 16, 38, 38]` -> `[n, 32, 17, 17]` -> flatten `[n, 9248]` -> `[n, 2]`.
    pub fn forward_patches(&self, patches: Tensor<2>, n: usize) -> Tensor<2> {
        let [rows, taps] = patches.dims();
        let [filters, ..] = self.conv1.weight.dims();
        let o = ((rows / n) as f64).sqrt().round() as usize;
        assert_eq!(n * o * o, rows, "patches of n square conv1 outputs");
        let w = self.conv1.weight.val().reshape([filters, taps]).transpose();
        let mut x = patches.matmul(w);
        if let Some(b) = &self.conv1.bias {
            x = x + b.val().reshape([1, filters]);
        }
        let x = x.reshape([n, o, o, filters]).permute([0, 3, 1, 2]);
        let x = self.relu.forward(x);
        let x = self.relu.forward(self.conv2.forward(x));
        let x: Tensor<2> = x.flatten(1, 3);
        self.fc.forward(x)
    }

    /// `[batch, frames, 80, 80]` pixels in [0, 1] -> `[batch, 16, 38, 38]` ->
    /// `[batch, 32, 17, 17]` -> flatten `[batch, 9248]` -> `[batch, 2]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        let x = self.relu.forward(self.conv1.forward(x));
        let x = self.relu.forward(self.conv2.forward(x));
        let x: Tensor<2> = x.flatten(1, 3);
        self.fc.forward(x)
    }
}

/// im2col of conv1's input: for each of `n` stacks of `frames` frames of `side` x `side`
/// (row-major, `[n, frames, side, side]`), one row per conv1 output pixel (row-major over the
/// `o x o` outputs, `o = (side - 5) / 2 + 1`) holding its 5 x 5 window of every frame, in the
/// order of conv1's weight `[16, frames, 5, 5]`: `[n * o * o, frames * 25]`.
pub fn im2col(stacks: &[f32], n: usize, frames: usize, side: usize) -> Vec<f32> {
    let o = conv_out(side, 5, 2);
    assert_eq!(
        stacks.len(),
        n * frames * side * side,
        "im2col: [n, frames, side, side] input"
    );
    let mut p = vec![0f32; n * o * o * frames * 25];
    let mut i = 0;
    for s in 0..n {
        for oy in 0..o {
            for ox in 0..o {
                for f in 0..frames {
                    let base = (s * frames + f) * side * side;
                    for ky in 0..5 {
                        let at = base + (2 * oy + ky) * side + 2 * ox;
                        p[i..i + 5].copy_from_slice(&stacks[at..at + 5]);
                        i += 5;
                    }
                }
            }
        }
    }
    p
}
