//! The convolution and its gradients as AVX-512 kernels that read the input's phase planes
//! directly (the layout of [`super::im2col`]): no patch matrix, no packing, no `gemm` call; and
//! the CNN's two convolutions, and optionally its dense layer, fused into one pass per sample
//! ([`trunk_forward`]).
//!
//! Why: with im2col + `gemm`, a CNN train step spent more time building, packing and scattering
//! patch matrices (im2col, `gemm`'s packing, col2im, memmove: about 30% of the step) than the
//! 40% it spent multiplying (`perf record target/release/examples/trainstep flex 6 cnn`). Every
//! patch row is a contiguous run of a phase plane, so each kernel loads its operands straight
//! from the planes:
//! - forward: `wide[f][p] = sum_tap w[f][tap] * planes[at(tap) + p]`, 8 filters x 48 pixels of
//!   accumulators (24 of the 32 registers), one broadcast weight and 3 loads per 24 FMAs;
//! - weight gradient: `dw[tap][f] = sum_samples sum_p planes[at(tap) + p] * dy[p][f]`, vectors
//!   over the filters (`dy` transposed by gathers), so the sum over pixels and samples stays in
//!   registers and needs no horizontal reduction (16-pixel lanes summed at the end, the gathers'
//!   alternative, took 15% more of a train step: `perf record`);
//! - input gradient: `dplanes[at(tap) + p] += sum_f w[f][tap] * dy[f][p]`, 8 taps x 48 pixels,
//!   added into the planes' gradient tap by tap (the adjoint of the forward's reads).
//!
//! The trunk keeps the first layer's output (92 KB a sample for the CNN) in a per-thread buffer
//! instead of a 2.9 MB batch tensor that the second layer then reads back from memory, and its
//! backward pass recomputes that output (the first layer is 14% of the forward's multiply-adds)
//! instead of keeping it.
//!
//! Used where the CPU has AVX-512F and a layer has 16 or 32 filters (the CNN's); elsewhere
//! [`super::im2col`] runs its `gemm` path. `cargo run --release --example convprobe`
//! times both.

#![cfg(target_arch = "x86_64")]

use std::arch::x86_64::*;

use rayon::prelude::*;

use super::host::{dense_row, transpose};

use super::im2col::{
    GROUP, Geometry, add, each_sample, for_each_tap, parallel, split_phases, unsplit_phases,
};

/// Pixels per forward and input-gradient tile: 3 vectors of 16.
const TILE: usize = 48;
/// Filters per forward tile.
const FILTERS: usize = 8;
/// Taps per input-gradient tile.
const DX_TAPS: usize = 8;

/// Whether the kernels run here for `g`: AVX-512F, and 16 or 32 filters (one or two vectors).
pub fn supports(g: &Geometry) -> bool {
    (g.f == 16 || g.f == 32) && std::arch::is_x86_feature_detected!("avx512f")
}

/// Which per-thread buffer: a layer's (planes, wide rows), or the trunk's (the first layer's
/// outputs), held while layers use theirs.
#[derive(Clone, Copy)]
enum Slot {
    Layer = 0,
    Trunk = 1,
}

/// A per-thread scratch buffer of `len` floats (contents unspecified).
fn with_scratch<R>(slot: Slot, len: usize, f: impl FnOnce(&mut [f32]) -> R) -> R {
    type Buffers = [std::cell::RefCell<Vec<f32>>; 2];
    thread_local! {
        static SCRATCH: Buffers = const {
            [std::cell::RefCell::new(Vec::new()), std::cell::RefCell::new(Vec::new())]
        };
    }
    SCRATCH.with(|s| {
        let mut v = s[slot as usize].borrow_mut();
        v.resize(len, 0.0);
        f(&mut v[..len])
    })
}

/// One layer: its geometry, weight, and where its kernels read and write.
struct Plan<'a> {
    g: Geometry,
    weight: &'a [f32],
    /// The phase-plane offset of every tap, in the weight's tap order.
    at: Vec<usize>,
    /// The wide grid rounded up to whole tiles: each filter's row of outputs and gradients.
    pw: usize,
    /// One sample's phase planes, with room for the last tile's reads past the wide grid.
    pl: usize,
}

impl<'a> Plan<'a> {
    fn new(g: Geometry, weight: &'a [f32]) -> Self {
        assert!(supports(&g), "direct convolution: unsupported {g:?}");
        assert_eq!(
            weight.len(),
            g.f * g.taps(),
            "direct convolution: weight of {g:?}"
        );
        let mut at = vec![0; g.taps()];
        for_each_tap(&g, |tap, offset| at[tap] = offset);
        let pw = g.wide().div_ceil(TILE) * TILE;
        Plan {
            g,
            weight,
            at,
            pw,
            pl: g.planes_len() + pw - g.wide(),
        }
    }

    /// One sample: `y [f, oh, ow] = x [c, h, w] * weight + bias`, through a ReLU when `relu`.
    fn sample_forward(&self, x: &[f32], bias: &[f32], relu: bool, y: &mut [f32]) {
        with_scratch(Slot::Layer, self.pl + self.g.f * self.pw, |buf| {
            let (planes, wide) = buf.split_at_mut(self.pl);
            // Safety: `Plan::new` checked AVX-512F; the kernels assert their bounds.
            unsafe {
                split(x, &self.g, planes);
                forward_wide(planes, &self.at, self.weight, self.g.f, self.pw, wide);
                narrow_avx512(wide, self.pw, &self.g, y, bias, relu);
            }
        })
    }

    /// One group of samples backward (inputs `xs`, output gradients `dys`, ReLU outputs
    /// `masks`): the weight and bias gradients, and each input's gradient written into `dxs`
    /// where given.
    fn group_backward(
        &self,
        xs: &[&[f32]],
        dys: &[&[f32]],
        masks: Option<&[&[f32]]>,
        dxs: Option<&mut [&mut [f32]]>,
    ) -> (Vec<f32>, Vec<f32>) {
        let (g, pl, pw) = (&self.g, self.pl, self.pw);
        // Per sample: planes, dy [f][pw], dy transposed [oh * ow][f].
        let per = pl + g.f * pw + g.pixels() * g.f;
        with_scratch(Slot::Layer, xs.len() * per + pl, |buf| {
            let (samples, dplanes) = buf.split_at_mut(xs.len() * per);
            let mut db = vec![0f32; g.f];
            for (i, s) in samples.chunks_mut(per).enumerate() {
                let (planes, rest) = s.split_at_mut(pl);
                let (dyw, dyt) = rest.split_at_mut(g.f * pw);
                // Safety: `Plan::new` checked AVX-512F.
                unsafe {
                    split(xs[i], g, planes);
                    widen(dys[i], masks.map(|m| m[i]), g, pw, dyw, &mut db);
                    transpose_grad(dyw, g, pw, dyt);
                }
            }
            let mut dwt = vec![0f32; g.taps() * g.f];
            // Safety: as above; the kernels assert their bounds.
            unsafe { weight_grad(samples, per, self, &mut dwt) };
            let dyws: Vec<&[f32]> = samples.chunks(per).map(|s| &s[pl..][..g.f * pw]).collect();
            for (dyw, dx) in dyws.iter().zip(dxs.into_iter().flatten()) {
                dplanes.fill(0.0);
                unsafe {
                    input_grad_planes(dyw, self.weight, &self.at, g.f, pw, dplanes);
                    unsplit(dplanes, g, dx);
                }
            }
            (transpose(&dwt, g.f), db)
        })
    }
}

/// `partial(first, dx)` for each group of [`GROUP`] samples from `first` (`dx`: the group's
/// input gradients, when `input_grad`), on rayon's threads when `g` is [`parallel`]; returns
/// the element-wise sums of the groups' gradient vectors, added in group order, so the sums are
/// the same whatever rayon's scheduling and runs repeat bit for bit.
fn over_groups(
    g: &Geometry,
    dx: &mut [f32],
    input_grad: bool,
    partial: impl Fn(usize, Option<&mut [f32]>) -> Vec<Vec<f32>> + Sync,
) -> Vec<Vec<f32>> {
    let groups = g.n.div_ceil(GROUP);
    let work: Vec<(usize, Option<&mut [f32]>)> = if input_grad {
        dx.chunks_mut(GROUP * g.input_len())
            .map(Some)
            .enumerate()
            .collect()
    } else {
        (0..groups).map(|i| (i, None)).collect()
    };
    let run = |(i, dx): (usize, Option<&mut [f32]>)| partial(i * GROUP, dx);
    let partials: Vec<Vec<Vec<f32>>> = if parallel(g) {
        work.into_par_iter().map(run).collect()
    } else {
        work.into_iter().map(run).collect()
    };
    partials
        .into_iter()
        .reduce(|a, b| a.into_iter().zip(b).map(|(a, b)| add(a, b)).collect())
        .expect("a batch of at least one")
}

/// Sample `i`'s chunk of `len` floats.
fn nth(v: &[f32], i: usize, len: usize) -> &[f32] {
    &v[i * len..][..len]
}

/// The output `[n, f, oh, ow]` of `x [n, c, h, w]`, `weight [f, c, k, k]`, `bias [f]`, through a
/// ReLU when `relu`.
pub fn forward(x: &[f32], weight: &[f32], bias: &[f32], g: &Geometry, relu: bool) -> Vec<f32> {
    let plan = Plan::new(*g, weight);
    let mut out = vec![0f32; g.n * g.output_len()];
    each_sample(g, &mut out, g.output_len(), x, |y, x| {
        plan.sample_forward(x, bias, relu, y)
    });
    out
}

/// The gradients given `dy [n, f, oh, ow]`: (input, weight, bias), the input's only when asked
/// for. With `y` (this layer's ReLU output), `dy` first passes back through the ReLU.
pub fn backward(
    x: &[f32],
    weight: &[f32],
    dy: &[f32],
    y: Option<&[f32]>,
    g: &Geometry,
    input_grad: bool,
) -> (Option<Vec<f32>>, Vec<f32>, Vec<f32>) {
    let plan = Plan::new(*g, weight);
    let (out_len, in_len) = (g.output_len(), g.input_len());
    let mut dx = vec![0f32; if input_grad { g.n * in_len } else { 0 }];
    let sums = over_groups(g, &mut dx, input_grad, |first, dx| {
        let group = first..(first + GROUP).min(g.n);
        let xs: Vec<&[f32]> = group.clone().map(|i| nth(x, i, in_len)).collect();
        let dys: Vec<&[f32]> = group.clone().map(|i| nth(dy, i, out_len)).collect();
        let masks: Option<Vec<&[f32]>> = y.map(|y| group.map(|i| nth(y, i, out_len)).collect());
        let mut dxs: Option<Vec<&mut [f32]>> = dx.map(|d| d.chunks_mut(in_len).collect());
        let (dw, db) = plan.group_backward(&xs, &dys, masks.as_deref(), dxs.as_deref_mut());
        vec![dw, db]
    });
    let [dw, db] = <[Vec<f32>; 2]>::try_from(sums).expect("two sums");
    (input_grad.then_some(dx), dw, db)
}

/// Two convolutions, each through a ReLU, in one pass per sample: `relu(relu(x * w1 + b1) * w2
/// + b2)`, `[n, f2, oh2, ow2]`, with `g2` = `g1.then(..)`; and, with a `head` (a dense layer's
/// weight columns `[d_out][d_in]` and bias), its outputs `[n, d_out]` from each sample's output
/// while it is still in cache. Returns (the trunk's outputs if `keep`, else nothing; the head's).
pub fn trunk_forward(
    x: &[f32],
    (w1, b1): (&[f32], &[f32]),
    (w2, b2): (&[f32], &[f32]),
    g1: &Geometry,
    g2: &Geometry,
    head: Option<(&[f32], &[f32])>,
    keep: bool,
) -> (Vec<f32>, Vec<f32>) {
    let (p1, p2) = (Plan::new(*g1, w1), Plan::new(*g2, w2));
    let (n, mid_len, out_len) = (g1.n, g1.output_len(), g2.output_len());
    let d_out = head.map_or(0, |(_, bias)| bias.len());
    let mut trunk = vec![0f32; if keep { n * out_len } else { 0 }];
    let mut q = vec![0f32; n * d_out];
    let (ys, qs) = (slots(&mut trunk, out_len, n), slots(&mut q, d_out, n));
    let work: Vec<_> = ys
        .into_iter()
        .zip(qs)
        .zip(x.chunks(g1.input_len()))
        .collect();
    let run = |((y, q), x): (SampleOutputs, &[f32])| {
        let own = if y.is_none() { out_len } else { 0 };
        with_scratch(Slot::Trunk, mid_len + own, |buf| {
            let (y1, rest) = buf.split_at_mut(mid_len);
            p1.sample_forward(x, b1, true, y1);
            let y = y.unwrap_or(rest);
            p2.sample_forward(y1, b2, true, y);
            if let (Some(q), Some((columns, bias))) = (q, head) {
                dense_row(y, columns, bias, q);
            }
        })
    };
    if parallel(g1) {
        work.into_par_iter().for_each(run);
    } else {
        work.into_iter().for_each(run);
    }
    (trunk, q)
}

/// A sample's places for its trunk output and its head's outputs, where kept.
type SampleOutputs<'a> = (Option<&'a mut [f32]>, Option<&'a mut [f32]>);

/// `v`'s `n` chunks of `len` floats, or `n` times nothing when `v` is empty.
fn slots(v: &mut [f32], len: usize, n: usize) -> Vec<Option<&mut [f32]>> {
    if v.is_empty() {
        (0..n).map(|_| None).collect()
    } else {
        v.chunks_mut(len).map(Some).collect()
    }
}

/// The trunk's gradients given its output `y2` and `dy2`: (input, w1, b1, w2, b2), the input's
/// only when asked for. The first layer's outputs are recomputed from `x`, `w1` and `b1`.
#[allow(clippy::too_many_arguments)]
pub fn trunk_backward(
    x: &[f32],
    (w1, b1): (&[f32], &[f32]),
    w2: &[f32],
    y2: &[f32],
    dy2: &[f32],
    g1: &Geometry,
    g2: &Geometry,
    input_grad: bool,
) -> (Option<Vec<f32>>, [Vec<f32>; 4]) {
    let (p1, p2) = (Plan::new(*g1, w1), Plan::new(*g2, w2));
    let (in_len, mid_len, out_len) = (g1.input_len(), g1.output_len(), g2.output_len());
    let mut dx = vec![0f32; if input_grad { g1.n * in_len } else { 0 }];
    let sums = over_groups(g1, &mut dx, input_grad, |first, dx| {
        let group = first..(first + GROUP).min(g1.n);
        let count = group.len();
        let xs: Vec<&[f32]> = group.clone().map(|i| nth(x, i, in_len)).collect();
        let dy2s: Vec<&[f32]> = group.clone().map(|i| nth(dy2, i, out_len)).collect();
        let y2s: Vec<&[f32]> = group.map(|i| nth(y2, i, out_len)).collect();
        with_scratch(Slot::Trunk, 2 * count * mid_len, |buf| {
            let (y1, dy1) = buf.split_at_mut(count * mid_len);
            for (y1, x) in y1.chunks_mut(mid_len).zip(&xs) {
                p1.sample_forward(x, b1, true, y1);
            }
            let mut dy1s: Vec<&mut [f32]> = dy1.chunks_mut(mid_len).collect();
            let y1s: Vec<&[f32]> = y1.chunks(mid_len).collect();
            let (dw2, db2) = p2.group_backward(&y1s, &dy2s, Some(&y2s), Some(&mut dy1s));
            let dy1s: Vec<&[f32]> = dy1s.into_iter().map(|d| &*d).collect();
            let mut dxs: Option<Vec<&mut [f32]>> = dx.map(|d| d.chunks_mut(in_len).collect());
            let (dw1, db1) = p1.group_backward(&xs, &dy1s, Some(&y1s), dxs.as_deref_mut());
            vec![dw1, db1, dw2, db2]
        })
    });
    let grads = <[Vec<f32>; 4]>::try_from(sums).expect("four sums");
    (input_grad.then_some(dx), grads)
}

/// One sample's `dy [f, oh, ow]`, masked by the ReLU output `mask` where given, on the wide grid,
/// `dyw [f][pw]`, zero in the extra columns; its sums per filter are added to `db`.
///
/// # Safety
/// The CPU must have AVX-512F.
#[target_feature(enable = "avx512f")]
unsafe fn widen(
    dy: &[f32],
    mask: Option<&[f32]>,
    g: &Geometry,
    pw: usize,
    dyw: &mut [f32],
    db: &mut [f32],
) {
    let (phw, ow, oh) = (g.phase_w(), g.ow, g.oh);
    assert!(dy.len() == g.output_len() && mask.is_none_or(|m| m.len() == dy.len()));
    assert!(dyw.len() == g.f * pw && oh * phw <= pw && db.len() == g.f && phw >= ow);
    // Each output row as whole vectors, then one masked vector that also writes the zeros of the
    // extra columns (`phw - ow` of them).
    let full = ow / 16;
    let (valid, store) = (
        first_lanes(ow - 16 * full),
        first_lanes((phw - 16 * full).min(16)),
    );
    let wide_tail = phw - 16 * full > 16;
    let zero = _mm512_setzero_ps();
    for fi in 0..g.f {
        let mut sum = zero;
        let row = &mut dyw[fi * pw..][..pw];
        row[oh * phw..].fill(0.0);
        for oy in 0..oh {
            let at = (fi * oh + oy) * ow;
            // Safety: `ow` floats of `dy` (and of `mask`) from `at`, `phw` of `row` from
            // `oy * phw`, all inside, as asserted above.
            unsafe {
                let (src, dst) = (dy.as_ptr().add(at), row.as_mut_ptr().add(oy * phw));
                let m = mask.map(|m| m.as_ptr().add(at));
                let load = |v: usize, lanes: __mmask16| {
                    let d = _mm512_maskz_loadu_ps(lanes, src.add(16 * v));
                    match m {
                        Some(m) => {
                            let y = _mm512_maskz_loadu_ps(lanes, m.add(16 * v));
                            _mm512_maskz_mov_ps(_mm512_cmp_ps_mask::<_CMP_GT_OQ>(y, zero), d)
                        }
                        None => d,
                    }
                };
                for v in 0..full {
                    let d = load(v, u16::MAX);
                    sum = _mm512_add_ps(sum, d);
                    _mm512_storeu_ps(dst.add(16 * v), d);
                }
                let d = load(full, valid);
                sum = _mm512_add_ps(sum, d);
                _mm512_mask_storeu_ps(dst.add(16 * full), store, d);
            }
            if wide_tail {
                row[oy * phw + 16 * (full + 1)..(oy + 1) * phw].fill(0.0);
            }
        }
        db[fi] += _mm512_reduce_add_ps(sum);
    }
}

/// `wide [f][pw] = weight [f, taps] x patches`, patch row `tap` being `planes[at[tap]..][..pw]`.
///
/// # Safety
/// The CPU must have AVX-512F.
#[target_feature(enable = "avx512f")]
unsafe fn forward_wide(
    planes: &[f32],
    at: &[usize],
    weight: &[f32],
    f: usize,
    pw: usize,
    wide: &mut [f32],
) {
    let taps = at.len();
    assert!(f.is_multiple_of(FILTERS) && pw.is_multiple_of(TILE) && weight.len() == f * taps);
    assert!(wide.len() == f * pw && at.iter().all(|&a| a + pw <= planes.len()));
    let (x, w, out) = (planes.as_ptr(), weight.as_ptr(), wide.as_mut_ptr());
    for p0 in (0..pw).step_by(TILE) {
        for f0 in (0..f).step_by(FILTERS) {
            let mut acc = [[_mm512_setzero_ps(); 3]; FILTERS];
            for (tap, &a) in at.iter().enumerate() {
                // Safety (all pointer reads and writes here): bounded by the asserts above.
                unsafe {
                    let src = x.add(a + p0);
                    let v = [
                        _mm512_loadu_ps(src),
                        _mm512_loadu_ps(src.add(16)),
                        _mm512_loadu_ps(src.add(32)),
                    ];
                    for (i, acc) in acc.iter_mut().enumerate() {
                        let wi = _mm512_set1_ps(*w.add((f0 + i) * taps + tap));
                        for j in 0..3 {
                            acc[j] = _mm512_fmadd_ps(wi, v[j], acc[j]);
                        }
                    }
                }
            }
            for (i, acc) in acc.iter().enumerate() {
                for (j, a) in acc.iter().enumerate() {
                    unsafe { _mm512_storeu_ps(out.add((f0 + i) * pw + p0 + 16 * j), *a) };
                }
            }
        }
    }
}

/// `dplanes[at[tap]..][..pw] += sum_f weight[f][tap] * dyw[f][..pw]` for every tap.
///
/// # Safety
/// The CPU must have AVX-512F.
#[target_feature(enable = "avx512f")]
unsafe fn input_grad_planes(
    dyw: &[f32],
    weight: &[f32],
    at: &[usize],
    f: usize,
    pw: usize,
    dplanes: &mut [f32],
) {
    let taps = at.len();
    assert!(pw.is_multiple_of(TILE) && weight.len() == f * taps && dyw.len() == f * pw);
    assert!(at.iter().all(|&a| a + pw <= dplanes.len()));
    let (d, w, out) = (dyw.as_ptr(), weight.as_ptr(), dplanes.as_mut_ptr());
    for p0 in (0..pw).step_by(TILE) {
        let mut t0 = 0;
        while t0 < taps {
            let block = DX_TAPS.min(taps - t0);
            let mut acc = [[_mm512_setzero_ps(); 3]; DX_TAPS];
            for fi in 0..f {
                // Safety (all pointer reads and writes here): bounded by the asserts above.
                unsafe {
                    let src = d.add(fi * pw + p0);
                    let v = [
                        _mm512_loadu_ps(src),
                        _mm512_loadu_ps(src.add(16)),
                        _mm512_loadu_ps(src.add(32)),
                    ];
                    if block == DX_TAPS {
                        for (i, acc) in acc.iter_mut().enumerate() {
                            let wi = _mm512_set1_ps(*w.add(fi * taps + t0 + i));
                            for j in 0..3 {
                                acc[j] = _mm512_fmadd_ps(wi, v[j], acc[j]);
                            }
                        }
                    } else {
                        for (i, acc) in acc.iter_mut().enumerate().take(block) {
                            let wi = _mm512_set1_ps(*w.add(fi * taps + t0 + i));
                            for j in 0..3 {
                                acc[j] = _mm512_fmadd_ps(wi, v[j], acc[j]);
                            }
                        }
                    }
                }
            }
            // Taps overlap in the planes: each one's sums are added in turn.
            for (i, acc) in acc.iter().enumerate().take(block) {
                unsafe {
                    let dst = out.add(at[t0 + i] + p0);
                    for (j, a) in acc.iter().enumerate() {
                        let p = dst.add(16 * j);
                        _mm512_storeu_ps(p, _mm512_add_ps(_mm512_loadu_ps(p), *a));
                    }
                }
            }
            t0 += block;
        }
    }
}

/// `dyt [oh * ow][f]`: the output pixels' gradients of `dyw [f][pw]`, filters contiguous
/// (gathered 16 filters at a time).
///
/// # Safety
/// The CPU must have AVX-512F.
#[target_feature(enable = "avx512f")]
unsafe fn transpose_grad(dyw: &[f32], g: &Geometry, pw: usize, dyt: &mut [f32]) {
    assert!(g.f.is_multiple_of(16) && dyw.len() == g.f * pw && dyt.len() == g.pixels() * g.f);
    assert!((g.oh - 1) * g.phase_w() + g.ow <= pw);
    let stride = i32::try_from(pw).expect("a row that fits an i32");
    let rows = _mm512_mullo_epi32(
        _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15),
        _mm512_set1_epi32(stride),
    );
    for oy in 0..g.oh {
        for ox in 0..g.ow {
            let (p, q) = (oy * g.phase_w() + ox, (oy * g.ow + ox) * g.f);
            for v in 0..g.f / 16 {
                // Safety: rows `16 v..16 v + 16` of `dyw` at column `p < pw`; `dyt[q + 16 v..]`
                // holds 16 floats, as asserted above.
                unsafe {
                    let d = _mm512_i32gather_ps::<4>(rows, dyw.as_ptr().add(16 * v * pw + p));
                    _mm512_storeu_ps(dyt.as_mut_ptr().add(q + 16 * v), d);
                }
            }
        }
    }
}

/// `dwt [taps][f] = sum over the samples and their output pixels (oy, ox) of
/// planes[at[tap] + oy * phase_w + ox] * dyt[oy * ow + ox][f]`; each of `samples`' chunks of `per`
/// floats holds a sample's planes, `dyw` and `dyt`, as [`Plan::group_backward`] lays them out.
///
/// # Safety
/// The CPU must have AVX-512F.
#[target_feature(enable = "avx512f")]
unsafe fn weight_grad(samples: &[f32], per: usize, plan: &Plan, dwt: &mut [f32]) {
    let (g, taps) = (&plan.g, plan.at.len());
    assert!(samples.len().is_multiple_of(per) && dwt.len() == taps * g.f);
    assert!(per == plan.pl + g.f * plan.pw + g.pixels() * g.f);
    assert!(plan.at.iter().all(|&a| a + g.wide() <= plan.pl));
    let mut t0 = 0;
    while t0 < taps {
        // Safety: the asserts above bound every access.
        t0 += unsafe {
            match g.f {
                16 if taps - t0 >= 24 => weight_tile::<1, 24>(samples, per, plan, t0, dwt),
                16 => weight_tile::<1, 1>(samples, per, plan, t0, dwt),
                32 if taps - t0 >= 12 => weight_tile::<2, 12>(samples, per, plan, t0, dwt),
                32 => weight_tile::<2, 1>(samples, per, plan, t0, dwt),
                f => unreachable!("direct convolution: {f} filters"),
            }
        };
    }
}

/// [`weight_grad`] for taps `t0..t0 + T`, with `V` vectors of 16 filters; returns `T`.
#[target_feature(enable = "avx512f")]
unsafe fn weight_tile<const V: usize, const T: usize>(
    samples: &[f32],
    per: usize,
    plan: &Plan,
    t0: usize,
    dwt: &mut [f32],
) -> usize {
    let (g, f) = (&plan.g, plan.g.f);
    let mut tap_at = [0usize; T];
    tap_at.copy_from_slice(&plan.at[t0..t0 + T]);
    let mut acc = [[_mm512_setzero_ps(); V]; T];
    for s in samples.chunks_exact(per) {
        let x = s.as_ptr();
        // Safety: `dyt` is the sample's last `pixels * f` floats; the reads of `x` at `at + p`,
        // `p < wide`, stay inside its planes, as `weight_grad` asserted.
        unsafe {
            let dyt = x.add(plan.pl + f * plan.pw);
            for oy in 0..g.oh {
                for ox in 0..g.ow {
                    let (p, q) = (oy * g.phase_w() + ox, (oy * g.ow + ox) * f);
                    let mut d = [_mm512_setzero_ps(); V];
                    for (j, d) in d.iter_mut().enumerate() {
                        *d = _mm512_loadu_ps(dyt.add(q + 16 * j));
                    }
                    for (acc, a) in acc.iter_mut().zip(&tap_at) {
                        let xi = _mm512_set1_ps(*x.add(a + p));
                        for (acc, d) in acc.iter_mut().zip(&d) {
                            *acc = _mm512_fmadd_ps(xi, *d, *acc);
                        }
                    }
                }
            }
        }
    }
    for (i, acc) in acc.iter().enumerate() {
        for (j, a) in acc.iter().enumerate() {
            // Safety: row `t0 + i < taps` of `dwt [taps][f]`.
            unsafe { _mm512_storeu_ps(dwt.as_mut_ptr().add((t0 + i) * f + 16 * j), *a) };
        }
    }
    T
}

/// [`split_phases`], with each stride-2 input row split into its two column phases by AVX-512
/// shuffles, and only the planes' padding zeroed (the generic one is a fifth of a train step).
///
/// # Safety
/// The CPU must have AVX-512F.
#[target_feature(enable = "avx512f")]
unsafe fn split(x: &[f32], g: &Geometry, planes: &mut [f32]) {
    if g.stride != 2 || g.w < 2 {
        split_phases(x, g, planes);
        return;
    }
    assert!(x.len() == g.input_len() && planes.len() >= g.planes_len());
    let (pw, w) = (g.phase_w(), g.w);
    for ch in 0..g.c {
        for y in 0..g.h {
            let row = &x[(ch * g.h + y) * w..][..w];
            let (even, odd) = (g.plane(y % 2, 0, ch), g.plane(y % 2, 1, ch));
            let (lo, hi) = planes.split_at_mut(odd);
            let even = &mut lo[even + y / 2 * pw..][..pw];
            let odd = &mut hi[y / 2 * pw..][..pw];
            deinterleave(row, even, odd);
        }
    }
    // Zeros: the rows below the input's, the odd phase's last column when `w` is odd, the tail.
    for py in 0..2 {
        let rows = (g.h - py).div_ceil(2);
        for px in 0..2 {
            for ch in 0..g.c {
                let plane = &mut planes[g.plane(py, px, ch)..][..g.plane_len()];
                plane[rows * pw..].fill(0.0);
                if px == 1 && w % 2 == 1 {
                    plane
                        .iter_mut()
                        .skip(pw - 1)
                        .step_by(pw)
                        .for_each(|v| *v = 0.0);
                }
            }
        }
    }
    planes[g.planes_len()..].fill(0.0);
}

/// `even[i] = row[2 i]`, `odd[i] = row[2 i + 1]`.
#[target_feature(enable = "avx512f")]
fn deinterleave(row: &[f32], even: &mut [f32], odd: &mut [f32]) {
    let pairs = row.len() / 2;
    let evens = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
    let odds = _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31);
    let mut i = 0;
    while i + 16 <= pairs {
        // Safety: 32 floats from `row[2 i]` and 16 into `even[i]`, `odd[i]`, all in bounds.
        unsafe {
            let a = _mm512_loadu_ps(row.as_ptr().add(2 * i));
            let b = _mm512_loadu_ps(row.as_ptr().add(2 * i + 16));
            _mm512_storeu_ps(
                even.as_mut_ptr().add(i),
                _mm512_permutex2var_ps(a, evens, b),
            );
            _mm512_storeu_ps(odd.as_mut_ptr().add(i), _mm512_permutex2var_ps(a, odds, b));
        }
        i += 16;
    }
    let rest = pairs - i;
    if rest > 0 {
        assert!(even.len() >= pairs && odd.len() >= pairs);
        let (lo, hi) = (
            first_lanes((2 * rest).min(16)),
            first_lanes((2 * rest).saturating_sub(16)),
        );
        // Safety: the masks touch `row[2 i..2 pairs]`, `even[i..pairs]` and `odd[i..pairs]` (a
        // masked-off access touches nothing; its address may lie past `row`).
        unsafe {
            let a = _mm512_maskz_loadu_ps(lo, row.as_ptr().add(2 * i));
            let b = _mm512_maskz_loadu_ps(hi, row.as_ptr().wrapping_add(2 * i + 16));
            let keep = first_lanes(rest);
            let e = _mm512_permutex2var_ps(a, evens, b);
            _mm512_mask_storeu_ps(even.as_mut_ptr().add(i), keep, e);
            let o = _mm512_permutex2var_ps(a, odds, b);
            _mm512_mask_storeu_ps(odd.as_mut_ptr().add(i), keep, o);
        }
    }
    if row.len() % 2 == 1 {
        even[pairs] = row[2 * pairs];
    }
}

/// The adjoint of [`split`], overwriting `x`: each input pixel is its one phase pixel (stride
/// 2), or the sum of its phase pixels ([`unsplit_phases`], any stride).
///
/// # Safety
/// The CPU must have AVX-512F.
#[target_feature(enable = "avx512f")]
unsafe fn unsplit(planes: &[f32], g: &Geometry, x: &mut [f32]) {
    if g.stride != 2 || g.w < 2 {
        x.fill(0.0);
        unsplit_phases(planes, g, x);
        return;
    }
    assert!(x.len() == g.input_len() && planes.len() >= g.planes_len());
    let (pw, w) = (g.phase_w(), g.w);
    let lows = _mm512_setr_epi32(0, 16, 1, 17, 2, 18, 3, 19, 4, 20, 5, 21, 6, 22, 7, 23);
    let highs = _mm512_setr_epi32(8, 24, 9, 25, 10, 26, 11, 27, 12, 28, 13, 29, 14, 30, 15, 31);
    for ch in 0..g.c {
        for y in 0..g.h {
            let row = &mut x[(ch * g.h + y) * w..][..w];
            let even = &planes[g.plane(y % 2, 0, ch) + y / 2 * pw..][..pw];
            let odd = &planes[g.plane(y % 2, 1, ch) + y / 2 * pw..][..pw];
            let pairs = w / 2;
            let mut i = 0;
            while i + 16 <= pairs {
                // Safety: 16 floats from `even[i]`, `odd[i]` and 32 into `row[2 i]`, in bounds.
                unsafe {
                    let e = _mm512_loadu_ps(even.as_ptr().add(i));
                    let o = _mm512_loadu_ps(odd.as_ptr().add(i));
                    let out = row.as_mut_ptr().add(2 * i);
                    _mm512_storeu_ps(out, _mm512_permutex2var_ps(e, lows, o));
                    _mm512_storeu_ps(out.add(16), _mm512_permutex2var_ps(e, highs, o));
                }
                i += 16;
            }
            let rest = pairs - i;
            if rest > 0 {
                let lo = first_lanes((2 * rest).min(16));
                let hi = first_lanes((2 * rest).saturating_sub(16));
                // Safety: the masks touch `even[i..pairs]`, `odd[i..pairs]`, `row[2 i..2 pairs]`
                // (a masked-off access touches nothing; its address may lie past `row`).
                unsafe {
                    let keep = first_lanes(rest);
                    let e = _mm512_maskz_loadu_ps(keep, even.as_ptr().add(i));
                    let o = _mm512_maskz_loadu_ps(keep, odd.as_ptr().add(i));
                    let out = row.as_mut_ptr().add(2 * i);
                    _mm512_mask_storeu_ps(out, lo, _mm512_permutex2var_ps(e, lows, o));
                    _mm512_mask_storeu_ps(
                        out.wrapping_add(16),
                        hi,
                        _mm512_permutex2var_ps(e, highs, o),
                    );
                }
            }
            if w % 2 == 1 {
                row[w - 1] = even[pairs];
            }
        }
    }
}

/// [`super::im2col::narrow`] in AVX-512, each output row as whole vectors and one masked one (the compiled
/// `narrow` spent most of its time on the rows' scalar tails: 38 and 17 wide).
///
/// # Safety
/// The CPU must have AVX-512F.
#[target_feature(enable = "avx512f")]
unsafe fn narrow_avx512(
    wide: &[f32],
    row_len: usize,
    g: &Geometry,
    y: &mut [f32],
    bias: &[f32],
    relu: bool,
) {
    let (ow, phw) = (g.ow, g.phase_w());
    assert!(y.len() == g.f * g.oh * ow && bias.len() == g.f);
    assert!(wide.len() >= (g.f - 1) * row_len + (g.oh - 1) * phw + ow);
    let (full, tail) = (ow / 16, first_lanes(ow % 16));
    let zero = _mm512_setzero_ps();
    let finish = |t: __m512| if relu { _mm512_max_ps(t, zero) } else { t };
    for (fi, b) in bias.iter().enumerate() {
        let b = _mm512_set1_ps(*b);
        for oy in 0..g.oh {
            // Safety: the row's `ow` floats lie inside `wide` and `y`, as asserted above.
            unsafe {
                let src = wide.as_ptr().add(fi * row_len + oy * phw);
                let dst = y.as_mut_ptr().add((fi * g.oh + oy) * ow);
                for v in 0..full {
                    let t = _mm512_add_ps(_mm512_loadu_ps(src.add(16 * v)), b);
                    _mm512_storeu_ps(dst.add(16 * v), finish(t));
                }
                if tail != 0 {
                    let t = _mm512_add_ps(_mm512_maskz_loadu_ps(tail, src.add(16 * full)), b);
                    _mm512_mask_storeu_ps(dst.add(16 * full), tail, finish(t));
                }
            }
        }
    }
}

/// The mask of a vector's first `n` lanes (`n <= 16`).
fn first_lanes(n: usize) -> __mmask16 {
    ((1u32 << n) - 1) as __mmask16
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::im2col::test_data::{close, values};
    use crate::model::im2col::{backward_gemm, forward_gemm};

    /// The CNN's two layers (1 and 2 frames), odd sides, several groups and a batch of one.
    const CASES: [(usize, usize, usize, usize, usize, usize, usize); 6] = [
        (2, 1, 80, 80, 16, 5, 2),
        (1, 2, 80, 80, 16, 5, 2),
        (6, 16, 38, 38, 32, 5, 2),
        (5, 3, 9, 7, 16, 3, 2),
        (2, 2, 11, 12, 32, 5, 2),
        (3, 2, 10, 9, 16, 3, 1),
    ];

    #[test]
    fn the_direct_kernels_equal_the_gemm_convolution() {
        for (n, c, h, w, f, k, stride) in CASES {
            let g = Geometry::new([n, c, h, w], [f, c, k, k], stride);
            if !supports(&g) {
                eprintln!("no AVX-512F here: the direct kernels are not used, nor tested");
                return;
            }
            let x = values(n * c * h * w, 1);
            let wt = values(f * c * k * k, 2);
            let b = values(f, 3);
            let dy = values(n * g.output_len(), 4);
            for relu in [false, true] {
                let want = forward_gemm(&x, &wt, &b, &g, relu);
                let got = forward(&x, &wt, &b, &g, relu);
                close(&got, &want, &format!("output in {g:?}"));
                let mask = relu.then_some(&want[..]);
                let (dx, dw, db) = backward(&x, &wt, &dy, mask, &g, true);
                let (dx_want, dw_want, db_want) = backward_gemm(&x, &wt, &dy, mask, &g, true);
                close(
                    &dx.unwrap(),
                    &dx_want.unwrap(),
                    &format!("input gradient in {g:?}"),
                );
                close(&dw, &dw_want, &format!("weight gradient in {g:?}"));
                close(&db, &db_want, &format!("bias gradient in {g:?}"));
                let (none, dw2, _) = backward(&x, &wt, &dy, mask, &g, false);
                assert!(none.is_none());
                assert_eq!(dw2, dw, "the weight gradient depends on input_grad");
            }
        }
    }
}
