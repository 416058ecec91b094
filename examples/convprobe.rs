//! Where the CNN's time goes on a CPU backend: each layer's forward, and forward + backward, as
//! Burn's `Conv2d`, as flapai's host convolution (the direct kernels at the SIMD level, see
//! `FLAPAI_SIMD`, else im2col + gemm), and as the variants tried and rejected; then the whole CNN as flapai's
//! one fused operation (`conv::cnn_q`) against Burn's layers.
//! `cargo run --release --example convprobe [flex|ndarray] [batch]`
#![allow(deprecated)]
use std::time::Instant;

use burn::nn::conv::Conv2dConfig;
use burn::prelude::*;
use burn::tensor::Distribution;
use flapai::kernels::conv::conv2d;

fn time(label: &str, mut f: impl FnMut()) {
    f();
    let t = Instant::now();
    let mut n = 0;
    while t.elapsed().as_secs_f64() < 1.0 {
        f();
        n += 1;
    }
    println!(
        "{label:<40} {:>8.2} ms",
        t.elapsed().as_secs_f64() * 1e3 / n as f64
    );
}

/// A 5x5 stride-2 valid convolution as im2col (25 strided slices) and one batched matmul.
fn conv5s2(x: Tensor<4>, w: Tensor<4>, b: Tensor<1>) -> Tensor<4> {
    let [n, c, h, _] = x.dims();
    let o = (h - 5) / 2 + 1;
    let mut cols = Vec::with_capacity(25);
    for ky in 0..5 {
        for kx in 0..5 {
            cols.push(
                x.clone()
                    .slice(s![.., .., ky..ky + 2 * o - 1;2, kx..kx + 2 * o - 1;2]),
            );
        }
    }
    let p: Tensor<5> = Tensor::stack(cols, 2);
    let p = p.reshape([n, c * 25, o * o]);
    let f = w.dims()[0];
    let y = w.reshape([1, f, c * 25]).matmul(p);
    y.reshape([n, f, o, o]) + b.reshape([1, f, 1, 1])
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let dev = match args.get(1).map(String::as_str) {
        Some("ndarray") => Device::ndarray(),
        _ => Device::flex(),
    };
    let b: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(32);
    let ad = dev.clone().autodiff();
    for (name, cin, side, cout) in [
        ("conv1 2->16 80", 2, 80, 16),
        ("conv2 16->32 38", 16, 38, 32),
    ] {
        let conv = Conv2dConfig::new([cin, cout], [5, 5])
            .with_stride([2, 2])
            .init(&dev);
        let x = Tensor::<4>::random([b, cin, side, side], Distribution::Default, &dev);
        time(&format!("{name} fwd"), || {
            let _ = conv.forward(x.clone()).into_data();
        });
        let conv = Conv2dConfig::new([cin, cout], [5, 5])
            .with_stride([2, 2])
            .init(&ad);
        let xa =
            Tensor::<4>::random([b, cin, side, side], Distribution::Default, &ad).require_grad();
        time(&format!("{name} fwd+bwd (input grad too)"), || {
            let y = conv.forward(xa.clone()).sum();
            let g = y.backward();
            let _ = xa.grad(&g).map(|t| t.into_data());
        });
        let xc = Tensor::<4>::random([b, cin, side, side], Distribution::Default, &ad);
        time(&format!("{name} fwd+bwd (weights only)"), || {
            let y = conv.forward(xc.clone()).sum();
            let _g = y.backward();
        });
        // One layer through flapai's host convolution (`kernels::conv`).
        let plain = conv.valid();
        time(&format!("{name} host conv fwd"), || {
            let _ = conv2d(&plain, x.clone(), 2).into_data();
        });
        let input = if cin == 2 { xc.clone() } else { xa.clone() };
        time(&format!("{name} host conv fwd+bwd"), || {
            let g = conv2d(&conv, input.clone(), 2).sum().backward();
            let _ = conv.weight.val().grad(&g).map(|t| t.into_data());
        });
    }
    {
        // conv2 as a stride-1 3x3 convolution of the space-to-depth input (64 channels, 19 x 19).
        let name = "s2d conv2 64->32 3x3 s1 19";
        let conv = Conv2dConfig::new([64, 32], [3, 3]).init(&dev);
        let x = Tensor::<4>::random([b, 64, 19, 19], Distribution::Default, &dev);
        time(&format!("{name} fwd"), || {
            let _ = conv.forward(x.clone()).into_data();
        });
        let conv = Conv2dConfig::new([64, 32], [3, 3]).init(&ad);
        let xa = Tensor::<4>::random([b, 64, 19, 19], Distribution::Default, &ad).require_grad();
        time(&format!("{name} fwd+bwd (input grad too)"), || {
            let y = conv.forward(xa.clone()).sum();
            let g = y.backward();
            let _ = xa.grad(&g).map(|t| t.into_data());
        });
        let x16 = Tensor::<4>::random([b, 16, 38, 38], Distribution::Default, &ad).require_grad();
        time("s2d permute of [b,16,38,38] fwd+bwd", || {
            let y = x16
                .clone()
                .reshape([b, 16, 19, 2, 19, 2])
                .permute([0, 1, 3, 5, 2, 4])
                .reshape([b, 64, 19, 19]);
            let g = (y * 1.0).sum().backward();
            let _ = x16.grad(&g).map(|t| t.into_data());
        });
    }
    for (name, cin, side, cout) in [("im2col conv1", 2, 80, 16), ("im2col conv2", 16, 38, 32)] {
        let conv = Conv2dConfig::new([cin, cout], [5, 5])
            .with_stride([2, 2])
            .init(&dev);
        let x = Tensor::<4>::random([b, cin, side, side], Distribution::Default, &dev);
        let w = conv.weight.val();
        let bias = conv.bias.as_ref().unwrap().val();
        let want = conv.forward(x.clone());
        let got = conv5s2(x.clone(), w.clone(), bias.clone());
        let err: f32 = (want - got.clone()).abs().max().into_scalar();
        println!("{name}: max |diff| vs Conv2d {err:e}");
        time(&format!("{name} fwd"), || {
            let _ = conv5s2(x.clone(), w.clone(), bias.clone()).into_data();
        });
        let wa = Tensor::<4>::random([cout, cin, 5, 5], Distribution::Default, &ad).require_grad();
        let ba = Tensor::<1>::random([cout], Distribution::Default, &ad).require_grad();
        let xa =
            Tensor::<4>::random([b, cin, side, side], Distribution::Default, &ad).require_grad();
        time(&format!("{name} fwd+bwd (input grad too)"), || {
            let y = conv5s2(xa.clone(), wa.clone(), ba.clone()).sum();
            let g = y.backward();
            let _ = xa.grad(&g).map(|t| t.into_data());
        });
        let xc = Tensor::<4>::random([b, cin, side, side], Distribution::Default, &ad);
        time(&format!("{name} fwd+bwd (weights only)"), || {
            let y = conv5s2(xc.clone(), wa.clone(), ba.clone()).sum();
            let g = y.backward();
            let _ = wa.grad(&g).map(|t| t.into_data());
        });
    }
    let x = Tensor::<2>::random([b, 9248], Distribution::Default, &dev);
    let w = Tensor::<2>::random([9248, 2], Distribution::Default, &dev);
    time("fc 9248->2 fwd", || {
        let _ = x.clone().matmul(w.clone()).into_data();
    });
    // The whole CNN on 2 frames: what flapai runs (one operation) against Burn's layers.
    use burn::nn::LinearConfig;
    use burn::tensor::activation::relu;
    let conv = |c, f| {
        Conv2dConfig::new([c, f], [5, 5])
            .with_stride([2, 2])
            .init(&ad)
    };
    let (conv1, conv2, fc) = (
        conv(2, 16),
        conv(16, 32),
        LinearConfig::new(9248, 2).init(&ad),
    );
    let burn_cnn = |x: Tensor<4>| {
        let h: Tensor<2> = relu(conv2.forward(relu(conv1.forward(x)))).flatten(1, 3);
        fc.forward(h)
    };
    let frames = Tensor::<4>::random([b, 2, 80, 80], Distribution::Default, &ad);
    let (c1, c2, f) = (conv1.valid(), conv2.valid(), fc.valid());
    let plain = Tensor::<4>::random([b, 2, 80, 80], Distribution::Default, &dev);
    time("whole CNN, fused (flapai) fwd", || {
        let _ = flapai::kernels::conv::cnn_q(&c1, &c2, &f, plain.clone(), 2, 1).into_data();
    });
    time("whole CNN, fused (flapai) fwd+bwd", || {
        let g = flapai::kernels::conv::cnn_q(&conv1, &conv2, &fc, frames.clone(), 2, 1)
            .sum()
            .backward();
        let _ = conv1.weight.val().grad(&g).map(|t| t.into_data());
    });
    time("whole CNN, Burn's layers fwd+bwd", || {
        let g = burn_cnn(frames.clone()).sum().backward();
        let _ = conv1.weight.val().grad(&g).map(|t| t.into_data());
    });
}
