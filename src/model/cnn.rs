//! The paper's CNN (section 5.4.3): conv 16 @ 5x5 stride 2, ReLU, conv 32 @ 5x5 stride 2, ReLU,
//! flatten, linear to 2. On 80 x 80 frames: 80 -> 38 -> 17, and 17 * 17 * 32 = 9248.
//! With a frame pool of 2 (`--frame-pool`), the frames are first averaged over 2 x 2 pixels:
//! 40 -> 18 -> 7, 1568 inputs to the dense layer and 0.89 M multiply-adds a forward pass
//! instead of 4.87 M.

use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;

use crate::kernels::conv::cnn_q;

/// Both convolutions' stride (section 5.4.3).
const STRIDE: usize = 2;

/// Side of a valid (unpadded) convolution's output.
pub const fn conv_out(side: usize, kernel: usize, stride: usize) -> usize {
    (side - kernel) / stride + 1
}

/// The CNN's input: `frames` stacked 80 x 80 frames (1 is the paper's input; 2 or 4 let the
/// network see the velocity).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CnnConfig {
    /// Frames per input (input channels).
    pub frames: usize,
    /// A frame's side, px.
    pub side: usize,
    /// Each frame averaged over `pool` x `pool` pixels before the first convolution (1: as it
    /// is); `side` is a multiple of it.
    pub pool: usize,
}

impl CnnConfig {
    /// The side the first convolution sees: `side / pool`.
    pub fn seen_side(&self) -> usize {
        self.side / self.pool
    }

    /// The flattened size after the two convolutions (9248 for 80 x 80), computed, not assumed.
    pub fn flat(&self) -> usize {
        let s = conv_out(conv_out(self.seen_side(), 5, STRIDE), 5, STRIDE);
        32 * s * s
    }

    /// The multiply-adds of one sample's forward pass.
    pub fn forward_macs(&self) -> usize {
        let s1 = conv_out(self.seen_side(), 5, STRIDE);
        let s2 = conv_out(s1, 5, STRIDE);
        s1 * s1 * 16 * self.frames * 25 + s2 * s2 * 32 * 16 * 25 + self.flat() * 2
    }
}

/// The paper's CNN.
#[derive(Module, Debug)]
pub struct Cnn {
    conv1: Conv2d,
    conv2: Conv2d,
    fc: Linear,
    /// The frame pool, [`CnnConfig::pool`] (no weights).
    #[module(skip)]
    pool: usize,
}

impl Cnn {
    /// A CNN initialized on `device` (from its seed).
    pub fn new(config: CnnConfig, device: &Device) -> Self {
        Cnn {
            conv1: Conv2dConfig::new([config.frames, 16], [5, 5])
                .with_stride([STRIDE, STRIDE])
                .init(device),
            conv2: Conv2dConfig::new([16, 32], [5, 5])
                .with_stride([STRIDE, STRIDE])
                .init(device),
            fc: LinearConfig::new(config.flat(), 2).init(device),
            pool: config.pool,
        }
    }

    /// `[batch, frames, 80, 80]` pixels in [0, 1] -> `[batch, 16, 38, 38]` ->
    /// `[batch, 32, 17, 17]` -> flatten `[batch, 9248]` -> `[batch, 2]` (with a frame pool,
    /// the frames are averaged first: `[batch, frames, 80 / pool, 80 / pool]`).
    /// On the CPU backends the whole network runs as one host operation with a handwritten
    /// backward ([`super::conv::cnn_q`]); elsewhere as Burn's `Conv2d`, `relu` and `Linear`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        cnn_q(&self.conv1, &self.conv2, &self.fc, x, STRIDE, self.pool)
    }
}
