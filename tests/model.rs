//! The Q-networks: shapes on every forward, and every compiled backend agreeing with ndarray.

#![allow(deprecated)] // Device::ndarray()

use burn::module::Param;
use burn::nn::conv::Conv2dConfig;
use burn::prelude::*;
use flapai::Named;
use flapai::kernels::conv;
use flapai::model::{BackendKind, Cnn, CnnConfig, Ffnn, LinearQ, device};

fn input<const D: usize>(shape: [usize; D], dev: &Device) -> Tensor<D> {
    let n: usize = shape.iter().product();
    let data: Vec<f32> = (0..n)
        .map(|i| ((i * 7919) % 1000) as f32 / 1000.0)
        .collect();
    Tensor::from_data(TensorData::new(data, shape), dev)
}

#[test]
fn every_network_maps_a_batch_to_two_q_values() {
    let dev = Device::ndarray();
    assert_eq!(
        LinearQ::new(&dev).forward(input([4, 3], &dev)).dims(),
        [4, 2]
    );
    assert_eq!(Ffnn::new(&dev).forward(input([5, 3], &dev)).dims(), [5, 2]);
    for frames in [1, 4] {
        let config = CnnConfig {
            frames,
            side: 80,
            pool: 1,
        };
        assert_eq!(config.flat(), 17 * 17 * 32);
        let q = Cnn::new(config, &dev).forward(input([2, frames, 80, 80], &dev));
        assert_eq!(q.dims(), [2, 2]);
    }
    for (pool, side) in [(2, 7), (4, 2)] {
        let config = CnnConfig {
            frames: 2,
            side: 80,
            pool,
        };
        assert_eq!(config.flat(), side * side * 32, "pool {pool}");
        let q = Cnn::new(config, &dev).forward(input([3, 2, 80, 80], &dev));
        assert_eq!(q.dims(), [3, 2]);
    }
}

/// A frame pool of 2 is the CNN of 40 x 40 frames, each pixel the mean of a 2 x 2 block: the
/// pooled network on 80 x 80 frames gives the Q-values of the same weights on frames pooled by
/// hand, on every compiled CPU backend.
#[test]
fn a_frame_pool_averages_each_block_of_pixels_before_the_first_convolution() {
    let nd = Device::ndarray();
    let (n, frames) = (3, 2);
    let x = input([n, frames, 80, 80], &nd);
    let pixels = values(x.clone());
    let mut pooled = vec![0f32; n * frames * 40 * 40];
    for (plane, out) in pooled.chunks_exact_mut(40 * 40).enumerate() {
        let at = |r: usize, c: usize| pixels[plane * 6400 + r * 80 + c];
        for (i, p) in out.iter_mut().enumerate() {
            let (r, c) = (2 * (i / 40), 2 * (i % 40));
            *p = (at(r, c) + at(r, c + 1) + at(r + 1, c) + at(r + 1, c + 1)) / 4.0;
        }
    }
    let pooled = Tensor::<4>::from_data(TensorData::new(pooled, [n, frames, 40, 40]), &nd);
    let shape = |side, pool| CnnConfig { frames, side, pool };
    assert_eq!(shape(80, 2).flat(), shape(40, 1).flat());
    assert!(shape(80, 2).forward_macs() * 5 < shape(80, 1).forward_macs());
    let on_pooled_frames = Cnn::new(shape(40, 1), &nd);
    let want = values(on_pooled_frames.forward(pooled));
    let pooling = flapai::model::QNetwork::Cnn(Cnn::new(shape(80, 2), &nd))
        .with_bytes(
            &flapai::model::QNetwork::Cnn(on_pooled_frames)
                .to_bytes()
                .unwrap(),
        )
        .unwrap();
    for kind in BackendKind::compiled() {
        if kind == BackendKind::Wgpu {
            continue;
        }
        let dev = device(kind).unwrap();
        let flapai::model::QNetwork::Cnn(cnn) = pooling.clone().to_device(&dev) else {
            unreachable!("a CNN")
        };
        let got = values(cnn.forward(x.clone().to_device(&dev)));
        assert_close(&got, &want, kind.name());
    }
}

/// Weights in [-0.5, 0.5), in a pattern unlike [`input`]'s.
fn weights<const D: usize>(shape: [usize; D], dev: &Device) -> Tensor<D> {
    let n: usize = shape.iter().product();
    let data: Vec<f32> = (0..n)
        .map(|i| ((i * 104_729 + 17) % 997) as f32 / 997.0 - 0.5)
        .collect();
    Tensor::from_data(TensorData::new(data, shape), dev)
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

fn assert_close(got: &[f32], want: &[f32], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    let scale = want.iter().fold(0f32, |m, w| m.max(w.abs()));
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= 1e-5 * (1.0 + scale),
            "{what}[{i}]: {g} vs {w} (scale {scale})"
        );
    }
}

/// The host convolution (`kernels::conv`), alone and with its fused ReLU, against Burn's own
/// `Conv2d` (and `relu`): the output and the gradients of the input, the weight and the bias, on
/// the CNN's two layers and on odd shapes (the direct kernels where the CPU has AVX-512F, the
/// gemm path for 4 filters).
#[test]
fn the_host_convolution_equals_burns_conv2d_forward_and_backward() {
    for kind in [BackendKind::Ndarray, BackendKind::Flex] {
        let Ok(dev) = device(kind) else { continue };
        assert!(conv::runs_on(&dev) && conv::runs_on(&dev.clone().autodiff()));
        let ad = dev.clone().autodiff();
        for (n, c, h, w, f, k, stride) in [
            (3, 2, 80, 80, 16, 5, 2),
            (2, 16, 38, 38, 32, 5, 2),
            (2, 3, 9, 7, 4, 3, 1),
            (2, 3, 9, 7, 16, 3, 2),
        ] {
            for relu in [false, true] {
                let mut layer = Conv2dConfig::new([c, f], [k, k])
                    .with_stride([stride, stride])
                    .init(&ad);
                // Fixed weights, not the global RNG's (which parallel tests share): with a ReLU,
                // an output within rounding of 0 could pass its gradient in one implementation
                // and not in the other; none is (checked below).
                let scale = 1.0 / ((c * k * k) as f32).sqrt();
                layer.weight = Param::from_tensor(weights([f, c, k, k], &ad) * scale);
                layer.bias = Some(Param::from_tensor(weights([f], &ad) * scale));
                if relu {
                    let pre = values(layer.forward(input([n, c, h, w], &ad)));
                    let kink = pre.iter().fold(f32::INFINITY, |m, v| m.min(v.abs()));
                    assert!(
                        kink > 1e-6,
                        "{kind:?}: an output {kink} from the ReLU's kink"
                    );
                }
                let what = format!("{kind:?} [{n},{c},{h},{w}] -> {f} k{k} s{stride} relu {relu}");
                let x = input([n, c, h, w], &ad).require_grad();
                let o = [(h - k) / stride + 1, (w - k) / stride + 1];
                // A weighted sum, so that every output's gradient differs.
                let r = input([n, f, o[0], o[1]], &ad) - 0.5;
                let (want, got) = if relu {
                    (
                        burn::tensor::activation::relu(layer.forward(x.clone())),
                        conv::conv2d_relu(&layer, x.clone(), stride),
                    )
                } else {
                    (
                        layer.forward(x.clone()),
                        conv::conv2d(&layer, x.clone(), stride),
                    )
                };
                assert_eq!(got.dims(), [n, f, o[0], o[1]], "{what}");
                assert_close(
                    &values(got.clone()),
                    &values(want.clone()),
                    &format!("{what} output"),
                );
                let gw = (want * r.clone()).sum().backward();
                let gg = (got * r).sum().backward();
                let grads = |g: &burn::tensor::Gradients| {
                    (
                        values(x.grad(g).unwrap()),
                        values(layer.weight.val().grad(g).unwrap()),
                        values(layer.bias.as_ref().unwrap().val().grad(g).unwrap()),
                    )
                };
                let (wx, ww, wb) = grads(&gw);
                let (gx, gwt, gb) = grads(&gg);
                assert_close(&gx, &wx, &format!("{what} input gradient"));
                assert_close(&gwt, &ww, &format!("{what} weight gradient"));
                assert_close(&gb, &wb, &format!("{what} bias gradient"));
            }
        }
    }
}

/// A convolution layer of `[c, f]` channels, kernel `k`, stride 2, with fixed weights (not the
/// global RNG's, which parallel tests share).
fn fixed_layer(c: usize, f: usize, k: usize, dev: &Device) -> burn::nn::conv::Conv2d {
    let mut layer = Conv2dConfig::new([c, f], [k, k])
        .with_stride([2, 2])
        .init(dev);
    let scale = 1.0 / ((c * k * k) as f32).sqrt();
    layer.weight = Param::from_tensor(weights([f, c, k, k], dev) * scale);
    layer.bias = Some(Param::from_tensor(weights([f], dev) * scale));
    layer
}

/// The CNN's dense layer `d_in` -> 2 with fixed weights (9248 on 80 x 80 frames).
fn fixed_dense(d_in: usize, dev: &Device) -> burn::nn::Linear {
    let mut fc = burn::nn::LinearConfig::new(d_in, 2).init(dev);
    fc.weight = Param::from_tensor(weights([d_in, 2], dev) * 0.02);
    fc.bias = Some(Param::from_tensor(weights([2], dev)));
    fc
}

/// The whole CNN as one host operation (`conv::cnn_q`) against Burn's `Conv2d`, `relu`, flatten
/// and `Linear` (after Burn's `avg_pool2d` with a frame pool): the Q-values and the gradients of
/// the input and of all six parameters.
#[test]
fn the_fused_cnn_equals_burns_layers_forward_and_backward() {
    use burn::tensor::activation::relu;
    use burn::tensor::{module::avg_pool2d, ops::AvgPoolOptions};
    for kind in [BackendKind::Ndarray, BackendKind::Flex] {
        let Ok(dev) = device(kind) else { continue };
        let ad = dev.clone().autodiff();
        for (n, c, pool, flat) in [(3, 1, 1, 9248), (2, 2, 1, 9248), (2, 2, 2, 1568)] {
            let what = format!("{kind:?} cnn [{n},{c},80,80] pool {pool}");
            let (conv1, conv2) = (fixed_layer(c, 16, 5, &ad), fixed_layer(16, 32, 5, &ad));
            let fc = fixed_dense(flat, &ad);
            let x = input([n, c, 80, 80], &ad).require_grad();
            let seen = match pool {
                1 => x.clone(),
                p => avg_pool2d(x.clone(), AvgPoolOptions::new([p, p]).with_stride([p, p])),
            };
            let hidden: Tensor<2> = relu(conv2.forward(relu(conv1.forward(seen)))).flatten(1, 3);
            let want = fc.forward(hidden);
            let got = conv::cnn_q(&conv1, &conv2, &fc, x.clone(), 2, pool);
            assert_eq!(got.dims(), [n, 2], "{what}");
            assert_close(
                &values(got.clone()),
                &values(want.clone()),
                &format!("{what} Q-values"),
            );
            // Without autodiff (acting, the target network), and one sample at a time.
            let (c1, c2, f) = (conv1.valid(), conv2.valid(), fc.valid());
            let plain = input([n, c, 80, 80], &dev);
            assert_close(
                &values(conv::cnn_q(&c1, &c2, &f, plain.clone(), 2, pool)),
                &values(want.clone()),
                &format!("{what} Q-values without autodiff"),
            );
            let first = plain.slice(s![0..1, .., .., ..]);
            assert_close(
                &values(conv::cnn_q(&c1, &c2, &f, first, 2, pool)),
                &values(want.clone().slice(s![0..1, ..])),
                &format!("{what} Q-values of the first sample alone"),
            );
            let r = input([n, 2], &ad) - 0.5;
            let gw = (want * r.clone()).sum().backward();
            let gg = (got * r).sum().backward();
            let grads = |g: &burn::tensor::Gradients| {
                [
                    values(x.grad(g).unwrap()),
                    values(conv1.weight.val().grad(g).unwrap()),
                    values(conv1.bias.as_ref().unwrap().val().grad(g).unwrap()),
                    values(conv2.weight.val().grad(g).unwrap()),
                    values(conv2.bias.as_ref().unwrap().val().grad(g).unwrap()),
                    values(fc.weight.val().grad(g).unwrap()),
                    values(fc.bias.as_ref().unwrap().val().grad(g).unwrap()),
                ]
            };
            let names = ["input", "w1", "b1", "w2", "b2", "fc weight", "fc bias"];
            for ((name, got), want) in names.iter().zip(grads(&gg)).zip(grads(&gw)) {
                assert_close(&got, &want, &format!("{what} {name} gradient"));
            }
        }
    }
}

#[test]
fn compiled_backends_agree_with_ndarray() {
    let nd = Device::ndarray();
    let ffnn = Ffnn::new(&nd);
    let cnn = Cnn::new(
        CnnConfig {
            frames: 1,
            side: 80,
            pool: 1,
        },
        &nd,
    );
    let want_f = ffnn
        .forward(input([8, 3], &nd))
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    let want_c = cnn
        .forward(input([2, 1, 80, 80], &nd))
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    for kind in BackendKind::compiled() {
        let dev = device(kind).unwrap();
        let got_f = ffnn.clone().to_device(&dev).forward(input([8, 3], &dev));
        let got_c = cnn
            .clone()
            .to_device(&dev)
            .forward(input([2, 1, 80, 80], &dev));
        for (got, want) in [(got_f, &want_f), (got_c, &want_c)] {
            let got = got.into_data().try_to_vec::<f32>().unwrap();
            for (g, w) in got.iter().zip(want.iter()) {
                assert!(
                    (g - w).abs() <= 1e-4 * (1.0 + w.abs()),
                    "{kind:?}: {g} vs {w}"
                );
            }
        }
    }
}

#[test]
fn a_backend_not_compiled_in_is_a_clear_error() {
    for kind in [BackendKind::Flex, BackendKind::Wgpu] {
        if !BackendKind::compiled().contains(&kind) {
            let err = device(kind).unwrap_err().to_string();
            assert!(err.contains("not compiled into this build"), "{err}");
        }
    }
}

/// The host convolution's and the whole CNN's gradients repeat bit for bit (weight gradients are summed per fixed
/// group of samples, whatever rayon's scheduling): what lets a resumed CNN run equal an
/// uninterrupted one.
#[test]
fn the_host_convolutions_gradients_repeat_bit_for_bit() {
    for kind in [BackendKind::Ndarray, BackendKind::Flex] {
        let Ok(dev) = device(kind) else { continue };
        let ad = dev.autodiff();
        let layer = Conv2dConfig::new([16, 32], [5, 5])
            .with_stride([2, 2])
            .init(&ad);
        let x = input([32, 16, 38, 38], &ad).require_grad();
        let r = input([32, 32, 17, 17], &ad) - 0.5;
        let run = || {
            let g = (conv::conv2d_relu(&layer, x.clone(), 2) * r.clone())
                .sum()
                .backward();
            let bits = |v: Vec<f32>| v.into_iter().map(f32::to_bits).collect::<Vec<_>>();
            (
                bits(values(x.grad(&g).unwrap())),
                bits(values(layer.weight.val().grad(&g).unwrap())),
            )
        };
        let first = run();
        for _ in 0..5 {
            assert!(run() == first, "{kind:?}: gradients differ between runs");
        }
        let (conv1, conv2) = (fixed_layer(1, 16, 5, &ad), fixed_layer(16, 32, 5, &ad));
        let fc = fixed_dense(9248, &ad);
        let frames = input([32, 1, 80, 80], &ad);
        let q = input([32, 2], &ad) - 0.5;
        let cnn = || {
            let g = (conv::cnn_q(&conv1, &conv2, &fc, frames.clone(), 2, 1) * q.clone())
                .sum()
                .backward();
            let bits = |v: Vec<f32>| v.into_iter().map(f32::to_bits).collect::<Vec<_>>();
            (
                bits(values(conv1.weight.val().grad(&g).unwrap())),
                bits(values(conv2.weight.val().grad(&g).unwrap())),
                bits(values(fc.weight.val().grad(&g).unwrap())),
            )
        };
        let first = cnn();
        for _ in 0..5 {
            assert!(
                cnn() == first,
                "{kind:?}: the CNN's gradients differ between runs"
            );
        }
    }
}

/// Each SIMD level this CPU has (`FLAPAI_SIMD`, read once per process) passes the kernel tests
/// above against Burn's own layers: this test binary runs them again in a process of each level.
#[test]
fn every_simd_level_passes_the_kernel_tests() {
    use flapai::platform::simd::{ENV, Level};
    if std::env::var_os(ENV).is_some() {
        return; // a child of this test: the kernel tests themselves are the check
    }
    let me = std::env::current_exe().unwrap();
    for level in Level::all().filter(|l| l.available()) {
        let out = std::process::Command::new(&me)
            .env(ENV, level.name())
            .args(["--test-threads", "1", "--exact"])
            .args([
                "the_host_convolution_equals_burns_conv2d_forward_and_backward",
                "the_fused_cnn_equals_burns_layers_forward_and_backward",
                "the_host_convolutions_gradients_repeat_bit_for_bit",
            ])
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        let err = String::from_utf8_lossy(&out.stderr);
        // Under qemu-user without binfmt_misc an emulated process cannot start another: the
        // child ends at once with no output (docs/design.md, "Other CPUs").
        let hint = if text.is_empty() && err.is_empty() {
            "the child printed nothing: could it start? (under qemu-user, run the kernel tests \
             with FLAPAI_SIMD set, by hand)"
        } else {
            ""
        };
        assert!(out.status.success(), "{}: {hint}{text}{err}", level.name());
        assert!(text.contains("3 passed"), "{}: {text}", level.name());
    }
}
