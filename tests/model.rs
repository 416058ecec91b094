//! The Q-networks: shapes on every forward, and every compiled backend agreeing with ndarray.

#![allow(deprecated)] // Device::ndarray()

use burn::prelude::*;
use flapai::model::{BackendKind, Cnn, CnnConfig, Ffnn, LinearQ, device, im2col};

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
        let config = CnnConfig { frames, side: 80 };
        assert_eq!(config.flat(), 17 * 17 * 32);
        let q = Cnn::new(config, &dev).forward(input([2, frames, 80, 80], &dev));
        assert_eq!(q.dims(), [2, 2]);
    }
}

#[test]
fn the_cnn_on_im2col_patches_equals_the_cnn_on_frames() {
    let dev = Device::ndarray();
    for frames in [1, 2] {
        let cnn = Cnn::new(CnnConfig { frames, side: 80 }, &dev);
        let x = input([3, frames, 80, 80], &dev);
        let pixels = x.clone().into_data().try_to_vec::<f32>().unwrap();
        let patches = im2col(&pixels, 3, frames, 80);
        assert_eq!(patches.len(), 3 * 38 * 38 * frames * 25);
        let patches = Tensor::from_data(TensorData::new(patches, [3 * 38 * 38, frames * 25]), &dev);
        let want = cnn.forward(x).into_data().try_to_vec::<f32>().unwrap();
        let got = cnn
            .forward_patches(patches, 3)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert_eq!(got.len(), 6);
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() <= 1e-5 * (1.0 + w.abs()), "{g} vs {w}");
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
