//! The paper's CNN (section 5.4.3): conv 16 @ 5x5 stride 2, ReLU, conv 32 @ 5x5 stride 2, ReLU,
//! flatten, linear to 2. On 80 x 80 frames: 80 -> 38 -> 17, and 17 * 17 * 32 = 9248.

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
}

impl CnnConfig {
    /// The flattened size after the two convolutions (9248 for 80 x 80), computed, not assumed.
    pub fn flat(&self) -> usize {
        let s = conv_out(conv_out(self.side, 5, STRIDE), 5, STRIDE);
        32 * s * s
    }
}

/// The paper's CNN.
#[derive(Module, Debug)]
pub struct Cnn {
    conv1: Conv2d,
    conv2: Conv2d,
    fc: Linear,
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
        }
    }

    /// `[batch, frames, 80, 80]` pixels in [0, 1] -> `[batch, 16, 38, 38]` ->
    /// `[batch, 32, 17, 17]` -> flatten `[batch, 9248]` -> `[batch, 2]`.
    /// On the CPU backends the whole network runs as one host operation with a handwritten
    /// backward ([`super::conv::cnn_q`]); elsewhere as Burn's `Conv2d`, `relu` and `Linear`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        cnn_q(&self.conv1, &self.conv2, &self.fc, x, STRIDE)
    }
}
