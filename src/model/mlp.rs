//! The networks on the paper's three features: a linear model and the FFNN 3-50-20-2.

use burn::nn::{Linear, LinearConfig, Relu};
use burn::prelude::*;

use crate::sim::Features;

/// Scales that bring the features to about [-1, 1]: x_diff (0..367 px) / 288, y_diff
/// (-255..292 px) / 512... as px over the screen size, and y_vel (-9..10 px/frame) / 10.
pub const FEATURE_SCALE: [f32; 3] = [1.0 / 288.0, 1.0 / 512.0, 1.0 / 10.0];

/// The network input of one observation: the features times [`FEATURE_SCALE`].
pub fn normalize_features(f: Features) -> [f32; 3] {
    let a = f.to_array();
    [
        a[0] * FEATURE_SCALE[0],
        a[1] * FEATURE_SCALE[1],
        a[2] * FEATURE_SCALE[2],
    ]
}

/// Q(s, .) = W s + b: the paper's linear regression (section 5.4.1), with one output per action
/// instead of the action appended to the input (the same model class per action, and one
/// forward pass gives both values).
#[derive(Module, Debug)]
pub struct LinearQ {
    out: Linear,
}

impl LinearQ {
    pub fn new(device: &Device) -> Self {
        LinearQ {
            out: LinearConfig::new(3, 2).init(device),
        }
    }

    /// `[batch, 3]` normalized features -> `[batch, 2]` Q-values.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.out.forward(x)
    }
}

/// The paper's FFNN: 3 -> 50 -> 20 -> 2, ReLU on the hidden layers only.
#[derive(Module, Debug)]
pub struct Ffnn {
    l1: Linear,
    l2: Linear,
    l3: Linear,
    relu: Relu,
}

impl Ffnn {
    pub fn new(device: &Device) -> Self {
        Ffnn {
            l1: LinearConfig::new(3, 50).init(device),
            l2: LinearConfig::new(50, 20).init(device),
            l3: LinearConfig::new(20, 2).init(device),
            relu: Relu::new(),
        }
    }

    /// `[batch, 3]` normalized features -> `[batch, 50]` -> `[batch, 20]` -> `[batch, 2]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let x = self.relu.forward(self.l1.forward(x));
        let x = self.relu.forward(self.l2.forward(x));
        self.l3.forward(x)
    }
}
