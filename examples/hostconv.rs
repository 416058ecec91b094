//! Time the gemm convolution (`model::conv`) against `Conv2d` on the CNN's layers.
//! `cargo run --release --example hostconv [flex|ndarray] [batch]`
#![allow(deprecated)]
use std::time::Instant;

use burn::nn::conv::Conv2dConfig;
use burn::prelude::*;
use burn::tensor::Distribution;
use flapai::model::conv::conv2d;

fn time(label: &str, mut f: impl FnMut()) {
    f();
    let t = Instant::now();
    let mut n = 0;
    while t.elapsed().as_secs_f64() < 1.0 {
        f();
        n += 1;
    }
    println!(
        "{label:<44} {:>8.3} ms",
        t.elapsed().as_secs_f64() * 1e3 / n as f64
    );
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let dev = match args.get(1).map(String::as_str) {
        Some("ndarray") => Device::ndarray(),
        _ => Device::flex(),
    };
    let b: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(32);
    let only_gemm = args.iter().any(|a| a == "only-gemm");
    let ad = dev.clone().autodiff();
    for (name, cin, side, cout, input_grad) in [
        ("conv1 2->16 80", 2, 80, 16, false),
        ("conv2 16->32 38", 16, 38, 32, true),
    ] {
        let conv = Conv2dConfig::new([cin, cout], [5, 5])
            .with_stride([2, 2])
            .init(&dev);
        let x = Tensor::<4>::random([b, cin, side, side], Distribution::Default, &dev);
        if !only_gemm {
            time(&format!("{name} Conv2d fwd"), || {
                let _ = conv.forward(x.clone()).into_data();
            });
        }
        time(&format!("{name} gemm fwd"), || {
            let _ = conv2d(&conv, x.clone(), 2).into_data();
        });
        let conv = Conv2dConfig::new([cin, cout], [5, 5])
            .with_stride([2, 2])
            .init(&ad);
        let mut xa = Tensor::<4>::random([b, cin, side, side], Distribution::Default, &ad);
        if input_grad {
            xa = xa.require_grad();
        }
        if !only_gemm {
            time(&format!("{name} Conv2d fwd+bwd"), || {
                let g = conv.forward(xa.clone()).sum().backward();
                let _ = conv.weight.val().grad(&g).map(|t| t.into_data());
            });
        }
        time(&format!("{name} gemm fwd+bwd"), || {
            let g = conv2d(&conv, xa.clone(), 2).sum().backward();
            let _ = conv.weight.val().grad(&g).map(|t| t.into_data());
        });
    }
}
