//! The networks on the paper's three features: a linear model and the FFNN 3-50-20-2.

use burn::nn::{Linear, LinearConfig, Relu};
use burn::prelude::*;

/// Q(s, .) = W s + b: the paper's linear regression (section 5.4.1), with one output per action
/// instead of the action appended to the input (the same model class per action, and one
/// forward pass gives both values).
#[derive(Module, Debug)]
pub struct LinearQ {
    out: Linear,
}

impl LinearQ {
    /// A network initialized on `device` (from its seed).
    pub fn new(device: &Device) -> Self {
        LinearQ {
            out: LinearConfig::new(3, 2).init(device),
        }
    }

    /// `[batch, 3]` normalized features (`agents::FEATURE_SCALE`) -> `[batch, 2]` Q-values.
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
    /// A network initialized on `device` (from its seed).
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
