//! The CNN's convolutions on host slices, whichever way this CPU runs them fastest: the direct
//! kernels of [`super::direct`] where the SIMD level ([`crate::platform::simd`]) has them and the layer
//! suits them, else im2col + `gemm` ([`super::im2col`]). Every function here gives the same
//! results either way, up to rounding (`the_direct_kernels_equal_the_gemm_convolution`).

use super::direct::{self, Isa};
use super::im2col::{Geometry, backward_gemm, forward_gemm};

/// The direct kernels that run `g` here, if any.
fn kernels_for(g: &Geometry) -> Option<Isa> {
    Isa::of(crate::platform::simd::level()).filter(|isa| isa.supports(g))
}

/// The direct kernels that run both `g1` and `g2` here, if any.
fn kernels_for_both(g1: &Geometry, g2: &Geometry) -> Option<Isa> {
    kernels_for(g1).filter(|_| kernels_for(g2).is_some())
}

/// The output `[n, f, oh, ow]` of `x [n, c, h, w]`, `weight [f, c, k, k]`, `bias [f]`, through a
/// ReLU when `relu`.
pub fn forward(x: &[f32], weight: &[f32], bias: &[f32], g: &Geometry, relu: bool) -> Vec<f32> {
    if let Some(isa) = kernels_for(g) {
        return direct::forward(isa, x, weight, bias, g, relu);
    }
    forward_gemm(x, weight, bias, g, relu)
}

/// The gradients given `dy [n, f, oh, ow]`: (input, weight, bias), the input's only when asked
/// for. With `y` (the layer's ReLU output), `dy` first passes back through the ReLU.
pub fn backward(
    x: &[f32],
    weight: &[f32],
    dy: &[f32],
    y: Option<&[f32]>,
    g: &Geometry,
    input_grad: bool,
) -> (Option<Vec<f32>>, Vec<f32>, Vec<f32>) {
    if let Some(isa) = kernels_for(g) {
        return direct::backward(isa, x, weight, dy, y, g, input_grad);
    }
    backward_gemm(x, weight, dy, y, g, input_grad)
}

/// Two convolutions, each through a ReLU: `relu(relu(x * w1 + b1) * w2 + b2)`, `[n, f2, oh2,
/// ow2]`; `g2`'s input is `g1`'s output. Fused per sample where the direct kernels run.
pub fn trunk_forward(
    x: &[f32],
    layer1: (&[f32], &[f32]),
    layer2: (&[f32], &[f32]),
    g1: &Geometry,
    g2: &Geometry,
) -> Vec<f32> {
    if let Some(isa) = kernels_for_both(g1, g2) {
        return direct::trunk_forward(isa, x, layer1, layer2, g1, g2, None, true).0;
    }
    let y1 = forward(x, layer1.0, layer1.1, g1, true);
    forward(&y1, layer2.0, layer2.1, g2, true)
}

/// [`trunk_forward`]'s gradients given its output `y2` and `dy2`: the input's (when asked for),
/// and `[w1, b1, w2, b2]`'s. The first layer's output is recomputed.
#[allow(clippy::too_many_arguments)]
pub fn trunk_backward(
    x: &[f32],
    layer1: (&[f32], &[f32]),
    w2: &[f32],
    y2: &[f32],
    dy2: &[f32],
    g1: &Geometry,
    g2: &Geometry,
    input_grad: bool,
) -> (Option<Vec<f32>>, [Vec<f32>; 4]) {
    if let Some(isa) = kernels_for_both(g1, g2) {
        return direct::trunk_backward(isa, x, layer1, w2, y2, dy2, g1, g2, input_grad);
    }
    let y1 = forward(x, layer1.0, layer1.1, g1, true);
    let (dy1, dw2, db2) = backward(&y1, w2, dy2, Some(y2), g2, true);
    let dy1 = dy1.expect("asked for");
    let (dx, dw1, db1) = backward(x, layer1.0, &dy1, Some(&y1), g1, input_grad);
    (dx, [dw1, db1, dw2, db2])
}

/// `x [n, c, h, w]` averaged over `p` x `p` blocks of pixels: `[n, c, h / p, w / p]` (`h` and
/// `w` multiples of `p`). Each block row is first summed down its `p` rows (a pass the compiler
/// vectorizes), then across.
pub fn pool(x: &[f32], [n, c, h, w]: [usize; 4], p: usize) -> (Vec<f32>, [usize; 4]) {
    assert!(h % p == 0 && w % p == 0, "pool: {h} x {w} by {p}");
    let (oh, ow) = (h / p, w / p);
    let scale = 1.0 / (p * p) as f32;
    let mut out = vec![0f32; n * c * oh * ow];
    let mut column = vec![0f32; w];
    for (rows, out) in x.chunks_exact(p * w).zip(out.chunks_exact_mut(ow)) {
        column.copy_from_slice(&rows[..w]);
        for row in rows.chunks_exact(w).skip(1) {
            column.iter_mut().zip(row).for_each(|(s, v)| *s += v);
        }
        if p == 2 {
            for (o, pair) in out.iter_mut().zip(column.chunks_exact(2)) {
                *o = (pair[0] + pair[1]) * scale;
            }
        } else {
            for (o, block) in out.iter_mut().zip(column.chunks_exact(p)) {
                *o = block.iter().sum::<f32>() * scale;
            }
        }
    }
    (out, [n, c, oh, ow])
}

/// [`pool`]'s input gradient: each pixel's is its block's, divided by the block's `p * p` pixels.
pub fn pool_backward(dy: &[f32], [n, c, h, w]: [usize; 4], p: usize) -> Vec<f32> {
    let (oh, ow) = (h / p, w / p);
    let scale = 1.0 / (p * p) as f32;
    let mut dx = vec![0f32; n * c * h * w];
    for (plane, dy) in dx.chunks_exact_mut(h * w).zip(dy.chunks_exact(oh * ow)) {
        for (r, row) in plane.chunks_exact_mut(w).enumerate() {
            let dy = &dy[(r / p) * ow..][..ow];
            for (block, d) in row.chunks_exact_mut(p).zip(dy) {
                block.fill(d * scale);
            }
        }
    }
    dx
}

/// A dense layer's `weight [d_in, d_out]` (Burn's `Linear` layout) and `bias [d_out]`.
pub type Dense<'a> = (&'a [f32], &'a [f32]);

/// The whole CNN: [`trunk_forward`] then `dense` on each sample's flattened output. Returns the
/// outputs `[n, d_out]`, and the trunk's output (what the backward pass needs) if `keep`.
pub fn cnn_forward(
    x: &[f32],
    layer1: (&[f32], &[f32]),
    layer2: (&[f32], &[f32]),
    dense: Dense,
    g1: &Geometry,
    g2: &Geometry,
    keep: bool,
) -> (Vec<f32>, Option<Vec<f32>>) {
    use rayon::prelude::*;
    let (weight, bias) = dense;
    let (d_in, d_out) = (g2.output_len(), bias.len());
    assert_eq!(weight.len(), d_in * d_out, "cnn: the dense layer's weight");
    let columns = transpose(weight, d_out);
    if let Some(isa) = kernels_for_both(g1, g2) {
        let head = Some((&columns[..], bias));
        let (hidden, q) = direct::trunk_forward(isa, x, layer1, layer2, g1, g2, head, keep);
        return (q, keep.then_some(hidden));
    }
    let hidden = trunk_forward(x, layer1, layer2, g1, g2);
    let mut out = vec![0f32; g2.n * d_out];
    out.par_chunks_mut(d_out)
        .zip(hidden.par_chunks(d_in))
        .for_each(|(q, h)| dense_row(h, &columns, bias, q));
    (out, keep.then_some(hidden))
}

/// `q = bias + columns x h`: one sample's dense layer, given its weight as columns `[d_out][d_in]`.
pub(super) fn dense_row(h: &[f32], columns: &[f32], bias: &[f32], q: &mut [f32]) {
    for ((q, b), w) in q.iter_mut().zip(bias).zip(columns.chunks_exact(h.len())) {
        *q = b + dot(h, w);
    }
}

/// `m [rows, cols]` (row-major) transposed: `[cols, rows]`.
pub(super) fn transpose(m: &[f32], cols: usize) -> Vec<f32> {
    let rows = m.len() / cols;
    let mut t = vec![0f32; m.len()];
    for (r, row) in m.chunks_exact(cols).enumerate() {
        for (c, v) in row.iter().enumerate() {
            t[c * rows + r] = *v;
        }
    }
    t
}

/// `a . b`, summed in 16 lanes (which the compiler vectorizes: each lane is its own sum).
#[inline]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut lanes = [0f32; 16];
    let (a16, b16) = (a.chunks_exact(16), b.chunks_exact(16));
    let tail: f32 = a16
        .remainder()
        .iter()
        .zip(b16.remainder())
        .map(|(a, b)| a * b)
        .sum();
    for (a, b) in a16.zip(b16) {
        for ((l, a), b) in lanes.iter_mut().zip(a).zip(b) {
            *l += a * b;
        }
    }
    lanes.iter().sum::<f32>() + tail
}

/// [`cnn_forward`]'s gradients given its trunk output `hidden` and `dq [n, d_out]`: the input's
/// (when asked for), and `[w1, b1, w2, b2, dense weight, dense bias]`'s.
#[allow(clippy::too_many_arguments)]
pub fn cnn_backward(
    x: &[f32],
    layer1: (&[f32], &[f32]),
    w2: &[f32],
    dense_weight: &[f32],
    hidden: &[f32],
    dq: &[f32],
    g1: &Geometry,
    g2: &Geometry,
    input_grad: bool,
) -> (Option<Vec<f32>>, [Vec<f32>; 6]) {
    use rayon::prelude::*;
    let (n, d_in) = (g2.n, g2.output_len());
    let d_out = dq.len() / n;
    let columns = transpose(dense_weight, d_out);
    // The trunk output's gradient, sample by sample: dy2[i] = sum_a weight[i][a] dq[a].
    let mut dy2 = vec![0f32; n * d_in];
    dy2.par_chunks_mut(d_in)
        .zip(dq.par_chunks(d_out))
        .for_each(|(d, dq)| {
            for (w, g) in columns.chunks_exact(d_in).zip(dq) {
                d.iter_mut().zip(w).for_each(|(d, w)| *d += w * g);
            }
        });
    // The dense weight's, per output column: dw[a][i] = sum over the samples, in order, of
    // hidden[s][i] dq[s][a].
    let mut dw_columns = vec![0f32; d_in * d_out];
    dw_columns
        .par_chunks_mut(d_in)
        .enumerate()
        .for_each(|(a, dw)| {
            for (h, dq) in hidden.chunks_exact(d_in).zip(dq.chunks(d_out)) {
                dw.iter_mut().zip(h).for_each(|(w, h)| *w += h * dq[a]);
            }
        });
    let dw = transpose(&dw_columns, d_in);
    let db: Vec<f32> = (0..d_out)
        .map(|a| dq.chunks(d_out).map(|q| q[a]).sum())
        .collect();
    let (dx, [dw1, db1, dw2, db2]) =
        trunk_backward(x, layer1, w2, hidden, &dy2, g1, g2, input_grad);
    (dx, [dw1, db1, dw2, db2, dw, db])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::im2col::test_data::{close, values};

    /// The fused trunk (direct kernels at this CPU's SIMD level) against its two layers run
    /// one after the other through im2col + `gemm`: the output and all five gradients.
    #[test]
    fn the_trunk_equals_its_two_layers_through_gemm() {
        for (n, c, side, f1, f2, k) in [
            (5, 1, 80, 16, 32, 5),
            (2, 2, 21, 16, 32, 3),
            (3, 1, 13, 8, 16, 3),
        ] {
            let g1 = Geometry::new([n, c, side, side], [f1, c, k, k], 2);
            let g2 = g1.then([f2, f1, k, k], 2);
            let x = values(n * c * side * side, 1);
            let (w1, b1) = (values(f1 * c * k * k, 2), values(f1, 3));
            let (w2, b2) = (values(f2 * f1 * k * k, 4), values(f2, 5));
            let dy2 = values(n * g2.output_len(), 6);
            let y1 = forward_gemm(&x, &w1, &b1, &g1, true);
            let want = forward_gemm(&y1, &w2, &b2, &g2, true);
            let got = trunk_forward(&x, (&w1, &b1), (&w2, &b2), &g1, &g2);
            close(&got, &want, "output");
            let (dy1, dw2, db2) = backward_gemm(&y1, &w2, &dy2, Some(&want), &g2, true);
            let (dx, dw1, db1) = backward_gemm(&x, &w1, &dy1.unwrap(), Some(&y1), &g1, true);
            let (got_dx, got) = trunk_backward(&x, (&w1, &b1), &w2, &want, &dy2, &g1, &g2, true);
            close(&got_dx.unwrap(), &dx.unwrap(), "input gradient");
            for (what, got, want) in [("w1", &got[0], dw1), ("b1", &got[1], db1)] {
                close(got, &want, what);
            }
            for (what, got, want) in [("w2", &got[2], dw2), ("b2", &got[3], db2)] {
                close(got, &want, what);
            }
            let (none, again) = trunk_backward(&x, (&w1, &b1), &w2, &want, &dy2, &g1, &g2, false);
            assert!(
                none.is_none() && again == got,
                "the gradients depend on input_grad"
            );
        }
    }
}
