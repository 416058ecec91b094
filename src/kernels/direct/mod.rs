//! The convolution and its gradients as SIMD kernels that read the input's phase planes
//! directly (the layout of [`super::im2col`]): no patch matrix, no packing, no `gemm` call; and
//! the CNN's two convolutions, and optionally its dense layer, fused into one pass per sample
//! ([`trunk_forward`]).
//!
//! Why: with im2col + `gemm`, a CNN train step spent more time building, packing and scattering
//! patch matrices (im2col, `gemm`'s packing, col2im, memmove: about 30% of the step) than the
//! 40% it spent multiplying (`perf record target/release/examples/trainstep flex 6 cnn`). Every
//! patch row is a contiguous run of a phase plane, so each kernel loads its operands straight
//! from the planes:
//! - forward: `wide[f][p] = sum_tap w[f][tap] * planes[at(tap) + p]`, a tile of filters x pixels
//!   of accumulators in registers, one broadcast weight and a row of loads per tile of FMAs;
//! - weight gradient: `dw[tap][f] = sum_samples sum_p planes[at(tap) + p] * dy[p][f]`, vectors
//!   over the filters (`dy` transposed first), so the sum over pixels and samples stays in
//!   registers and needs no horizontal reduction (pixel lanes summed at the end took 15% more
//!   of an AVX-512 train step: `perf record`);
//! - input gradient: `dplanes[at(tap) + p] += sum_f w[f][tap] * dy[f][p]`, a tile of taps x
//!   pixels, added into the planes' gradient tap by tap (the adjoint of the forward's reads).
//!
//! The trunk keeps the first layer's output (92 KB a sample for the CNN) in a per-thread buffer
//! instead of a 2.9 MB batch tensor that the second layer then reads back from memory, and its
//! backward pass recomputes that output (the first layer is 14% of the forward's multiply-adds)
//! instead of keeping it.
//!
//! This module is the plan, written once; the kernels are per instruction set ([`Kernels`]),
//! and their multiplies are written once too ([`portable`]), over a vector type and tiled for
//! each set's registers: AVX-512F (16 lanes, 32 registers: [`avx512`], which has layout code of
//! its own: masks, gathers, shuffles), AVX2 + FMA (8 lanes, 16 registers), NEON (aarch64: 4
//! lanes, 32 registers), and plain `f32` (one lane: what tests the portable code on any CPU;
//! never chosen to run). Used where the SIMD level ([`crate::platform::simd`]) has kernels and a
//! layer has 16 or 32 filters (the CNN's); elsewhere [`super::im2col`] runs its `gemm` path.
//! `cargo run --release --example convprobe` times both.

#[cfg(target_arch = "x86_64")]
mod avx512;
mod portable;

use rayon::prelude::*;

use super::host::{dense_row, transpose};
use super::im2col::{GROUP, Geometry, add, each_sample, for_each_tap, parallel};
use crate::platform::simd::Level;

/// The kernels of one instruction set, in the layouts [`Plan`] describes.
///
/// # Safety
/// Each function needs its instruction set: call it only where [`Kernels::here`] is true. Each
/// asserts the bounds of what it reads and writes.
trait Kernels {
    /// Pixels per forward and input-gradient tile (the wide grid is rounded up to whole tiles).
    const TILE: usize;

    /// Whether this CPU runs them.
    fn here() -> bool;

    /// `planes` = the input's phase planes ([`super::im2col::split_phases`]), and zeros in the
    /// room past them.
    unsafe fn split(x: &[f32], g: &Geometry, planes: &mut [f32]);

    /// `wide [f][pw] = weight [f, taps] x patches`, patch row `tap` being
    /// `planes[at[tap]..][..pw]`.
    unsafe fn forward_wide(
        planes: &[f32],
        at: &[usize],
        weight: &[f32],
        f: usize,
        pw: usize,
        wide: &mut [f32],
    );

    /// `y [f, oh, ow]` = the wide rows (`row_len` apart) cut to the output's width, plus `bias`,
    /// through a ReLU when `relu` ([`super::im2col::narrow`]).
    unsafe fn narrow(
        wide: &[f32],
        row_len: usize,
        g: &Geometry,
        y: &mut [f32],
        bias: &[f32],
        relu: bool,
    );

    /// One sample's `dy [f, oh, ow]`, masked by the ReLU output `mask` where given, on the wide
    /// grid, `dyw [f][pw]`, zero in the extra columns; its sums per filter are added to `db`.
    unsafe fn widen(
        dy: &[f32],
        mask: Option<&[f32]>,
        g: &Geometry,
        pw: usize,
        dyw: &mut [f32],
        db: &mut [f32],
    );

    /// `dyt [oh * ow][f]`: the output pixels' gradients of `dyw [f][pw]`, filters contiguous.
    unsafe fn transpose_grad(dyw: &[f32], g: &Geometry, pw: usize, dyt: &mut [f32]);

    /// `dwt [taps][f] = sum over the samples and their output pixels (oy, ox) of
    /// planes[at[tap] + oy * phase_w + ox] * dyt[oy * ow + ox][f]`; each of `samples`' chunks of
    /// `per` floats holds a sample's planes, `dyw` and `dyt`, as [`Plan::group_backward`] lays
    /// them out.
    unsafe fn weight_grad(samples: &[f32], per: usize, plan: &Plan, dwt: &mut [f32]);

    /// `dplanes[at[tap]..][..pw] += sum_f weight[f][tap] * dyw[f][..pw]` for every tap.
    unsafe fn input_grad_planes(
        dyw: &[f32],
        weight: &[f32],
        at: &[usize],
        f: usize,
        pw: usize,
        dplanes: &mut [f32],
    );

    /// The adjoint of [`Kernels::split`], overwriting `x`: each input pixel is the sum of its
    /// phase pixels ([`super::im2col::unsplit_phases`]).
    unsafe fn unsplit(planes: &[f32], g: &Geometry, x: &mut [f32]);
}

/// The instruction sets with kernels here, each a [`Kernels`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    #[cfg(target_arch = "x86_64")]
    Avx512,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(target_arch = "aarch64")]
    Neon,
    /// The portable kernels on plain `f32`: for tests, never chosen by [`Isa::of`].
    #[cfg(test)]
    Scalar,
}

impl Isa {
    /// The kernels of a SIMD level, if it has any.
    pub fn of(level: Level) -> Option<Isa> {
        match level {
            #[cfg(target_arch = "x86_64")]
            Level::Avx512 => Some(Isa::Avx512),
            #[cfg(target_arch = "x86_64")]
            Level::Avx2 => Some(Isa::Avx2),
            #[cfg(target_arch = "aarch64")]
            Level::Neon => Some(Isa::Neon),
            _ => None,
        }
    }

    /// Whether the kernels run here for `g`: this CPU has the instruction set, and `g` has 16 or
    /// 32 filters.
    pub fn supports(self, g: &Geometry) -> bool {
        (g.f == 16 || g.f == 32) && self.here()
    }

    fn here(self) -> bool {
        match self {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => avx512::Avx512::here(),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => portable::Avx2::here(),
            #[cfg(target_arch = "aarch64")]
            Isa::Neon => portable::Neon::here(),
            #[cfg(test)]
            Isa::Scalar => true,
        }
    }
}

/// `$body` with `$k` the [`Kernels`] type of `$isa`.
macro_rules! with_kernels {
    ($isa:expr, $k:ident => $body:expr) => {
        match $isa {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => {
                type $k = avx512::Avx512;
                $body
            }
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => {
                type $k = portable::Avx2;
                $body
            }
            #[cfg(target_arch = "aarch64")]
            Isa::Neon => {
                type $k = portable::Neon;
                $body
            }
            #[cfg(test)]
            Isa::Scalar => {
                type $k = portable::Scalar;
                $body
            }
        }
    };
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
    fn new<K: Kernels>(g: Geometry, weight: &'a [f32]) -> Self {
        assert!(
            (g.f == 16 || g.f == 32) && K::here(),
            "direct convolution: unsupported {g:?}"
        );
        assert_eq!(
            weight.len(),
            g.f * g.taps(),
            "direct convolution: weight of {g:?}"
        );
        let mut at = vec![0; g.taps()];
        for_each_tap(&g, |tap, offset| at[tap] = offset);
        let pw = g.wide().div_ceil(K::TILE) * K::TILE;
        Plan {
            g,
            weight,
            at,
            pw,
            pl: g.planes_len() + pw - g.wide(),
        }
    }

    /// One sample: `y [f, oh, ow] = x [c, h, w] * weight + bias`, through a ReLU when `relu`.
    fn sample_forward<K: Kernels>(&self, x: &[f32], bias: &[f32], relu: bool, y: &mut [f32]) {
        with_scratch(Slot::Layer, self.pl + self.g.f * self.pw, |buf| {
            let (planes, wide) = buf.split_at_mut(self.pl);
            // SAFETY: `Plan::new` checked the instruction set; the kernels assert their bounds.
            unsafe {
                K::split(x, &self.g, planes);
                K::forward_wide(planes, &self.at, self.weight, self.g.f, self.pw, wide);
                K::narrow(wide, self.pw, &self.g, y, bias, relu);
            }
        })
    }

    /// One group of samples backward (inputs `xs`, output gradients `dys`, ReLU outputs
    /// `masks`): the weight and bias gradients, and each input's gradient written into `dxs`
    /// where given.
    fn group_backward<K: Kernels>(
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
                // SAFETY: `Plan::new` checked the instruction set.
                unsafe {
                    K::split(xs[i], g, planes);
                    K::widen(dys[i], masks.map(|m| m[i]), g, pw, dyw, &mut db);
                    K::transpose_grad(dyw, g, pw, dyt);
                }
            }
            let mut dwt = vec![0f32; g.taps() * g.f];
            // SAFETY: as above; the kernels assert their bounds.
            unsafe { K::weight_grad(samples, per, self, &mut dwt) };
            let dyws: Vec<&[f32]> = samples.chunks(per).map(|s| &s[pl..][..g.f * pw]).collect();
            for (dyw, dx) in dyws.iter().zip(dxs.into_iter().flatten()) {
                dplanes.fill(0.0);
                // SAFETY: `Plan::new` checked the instruction set; the kernels assert their bounds.
                unsafe {
                    K::input_grad_planes(dyw, self.weight, &self.at, g.f, pw, dplanes);
                    K::unsplit(dplanes, g, dx);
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
pub fn forward(
    isa: Isa,
    x: &[f32],
    weight: &[f32],
    bias: &[f32],
    g: &Geometry,
    relu: bool,
) -> Vec<f32> {
    with_kernels!(isa, K => {
        let plan = Plan::new::<K>(*g, weight);
        let mut out = vec![0f32; g.n * g.output_len()];
        each_sample(g, &mut out, g.output_len(), x, |y, x| {
            plan.sample_forward::<K>(x, bias, relu, y)
        });
        out
    })
}

/// The gradients given `dy [n, f, oh, ow]`: (input, weight, bias), the input's only when asked
/// for. With `y` (this layer's ReLU output), `dy` first passes back through the ReLU.
pub fn backward(
    isa: Isa,
    x: &[f32],
    weight: &[f32],
    dy: &[f32],
    y: Option<&[f32]>,
    g: &Geometry,
    input_grad: bool,
) -> (Option<Vec<f32>>, Vec<f32>, Vec<f32>) {
    with_kernels!(isa, K => backward_with::<K>(x, weight, dy, y, g, input_grad))
}

fn backward_with<K: Kernels>(
    x: &[f32],
    weight: &[f32],
    dy: &[f32],
    y: Option<&[f32]>,
    g: &Geometry,
    input_grad: bool,
) -> (Option<Vec<f32>>, Vec<f32>, Vec<f32>) {
    let plan = Plan::new::<K>(*g, weight);
    let (out_len, in_len) = (g.output_len(), g.input_len());
    let mut dx = vec![0f32; if input_grad { g.n * in_len } else { 0 }];
    let sums = over_groups(g, &mut dx, input_grad, |first, dx| {
        let group = first..(first + GROUP).min(g.n);
        let xs: Vec<&[f32]> = group.clone().map(|i| nth(x, i, in_len)).collect();
        let dys: Vec<&[f32]> = group.clone().map(|i| nth(dy, i, out_len)).collect();
        let masks: Option<Vec<&[f32]>> = y.map(|y| group.map(|i| nth(y, i, out_len)).collect());
        let mut dxs: Option<Vec<&mut [f32]>> = dx.map(|d| d.chunks_mut(in_len).collect());
        let (dw, db) = plan.group_backward::<K>(&xs, &dys, masks.as_deref(), dxs.as_deref_mut());
        vec![dw, db]
    });
    let [dw, db] = <[Vec<f32>; 2]>::try_from(sums).expect("two sums");
    (input_grad.then_some(dx), dw, db)
}

/// Two convolutions, each through a ReLU, in one pass per sample: `relu(relu(x * w1 + b1) * w2
/// + b2)`, `[n, f2, oh2, ow2]`, with `g2` = `g1.then(..)`; and, with a `head` (a dense layer's
/// weight columns `[d_out][d_in]` and bias), its outputs `[n, d_out]` from each sample's output
/// while it is still in cache. Returns (the trunk's outputs if `keep`, else nothing; the head's).
#[allow(clippy::too_many_arguments)]
pub fn trunk_forward(
    isa: Isa,
    x: &[f32],
    layer1: (&[f32], &[f32]),
    layer2: (&[f32], &[f32]),
    g1: &Geometry,
    g2: &Geometry,
    head: Option<(&[f32], &[f32])>,
    keep: bool,
) -> (Vec<f32>, Vec<f32>) {
    with_kernels!(isa, K => trunk_forward_with::<K>(x, layer1, layer2, g1, g2, head, keep))
}

fn trunk_forward_with<K: Kernels>(
    x: &[f32],
    (w1, b1): (&[f32], &[f32]),
    (w2, b2): (&[f32], &[f32]),
    g1: &Geometry,
    g2: &Geometry,
    head: Option<(&[f32], &[f32])>,
    keep: bool,
) -> (Vec<f32>, Vec<f32>) {
    let (p1, p2) = (Plan::new::<K>(*g1, w1), Plan::new::<K>(*g2, w2));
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
            p1.sample_forward::<K>(x, b1, true, y1);
            let y = y.unwrap_or(rest);
            p2.sample_forward::<K>(y1, b2, true, y);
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
    isa: Isa,
    x: &[f32],
    layer1: (&[f32], &[f32]),
    w2: &[f32],
    y2: &[f32],
    dy2: &[f32],
    g1: &Geometry,
    g2: &Geometry,
    input_grad: bool,
) -> (Option<Vec<f32>>, [Vec<f32>; 4]) {
    with_kernels!(isa, K => trunk_backward_with::<K>(x, layer1, w2, y2, dy2, g1, g2, input_grad))
}

#[allow(clippy::too_many_arguments)]
fn trunk_backward_with<K: Kernels>(
    x: &[f32],
    (w1, b1): (&[f32], &[f32]),
    w2: &[f32],
    y2: &[f32],
    dy2: &[f32],
    g1: &Geometry,
    g2: &Geometry,
    input_grad: bool,
) -> (Option<Vec<f32>>, [Vec<f32>; 4]) {
    let (p1, p2) = (Plan::new::<K>(*g1, w1), Plan::new::<K>(*g2, w2));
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
                p1.sample_forward::<K>(x, b1, true, y1);
            }
            let mut dy1s: Vec<&mut [f32]> = dy1.chunks_mut(mid_len).collect();
            let y1s: Vec<&[f32]> = y1.chunks(mid_len).collect();
            let (dw2, db2) = p2.group_backward::<K>(&y1s, &dy2s, Some(&y2s), Some(&mut dy1s));
            let dy1s: Vec<&[f32]> = dy1s.into_iter().map(|d| &*d).collect();
            let mut dxs: Option<Vec<&mut [f32]>> = dx.map(|d| d.chunks_mut(in_len).collect());
            let (dw1, db1) = p1.group_backward::<K>(&xs, &dy1s, Some(&y1s), dxs.as_deref_mut());
            vec![dw1, db1, dw2, db2]
        })
    });
    let grads = <[Vec<f32>; 4]>::try_from(sums).expect("four sums");
    (input_grad.then_some(dx), grads)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::im2col::test_data::{close, values};
    use crate::kernels::im2col::{backward_gemm, forward_gemm};

    /// The CNN's two layers (1 and 2 frames), odd sides, several groups and a batch of one.
    const CASES: [(usize, usize, usize, usize, usize, usize, usize); 6] = [
        (2, 1, 80, 80, 16, 5, 2),
        (1, 2, 80, 80, 16, 5, 2),
        (6, 16, 38, 38, 32, 5, 2),
        (5, 3, 9, 7, 16, 3, 2),
        (2, 2, 11, 12, 32, 5, 2),
        (3, 2, 10, 9, 16, 3, 1),
    ];

    /// Every instruction set this CPU has, and the portable kernels on plain `f32`.
    fn isas_here() -> Vec<Isa> {
        let all = [
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512,
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2,
            #[cfg(target_arch = "aarch64")]
            Isa::Neon,
            Isa::Scalar,
        ];
        let (here, missing): (Vec<Isa>, Vec<Isa>) = all.into_iter().partition(|i| i.here());
        if !missing.is_empty() {
            eprintln!("not on this CPU, so not tested here: {missing:?}");
        }
        here
    }

    #[test]
    fn the_direct_kernels_equal_the_gemm_convolution() {
        for isa in isas_here() {
            for (n, c, h, w, f, k, stride) in CASES {
                let g = Geometry::new([n, c, h, w], [f, c, k, k], stride);
                assert!(isa.supports(&g));
                let x = values(n * c * h * w, 1);
                let wt = values(f * c * k * k, 2);
                let b = values(f, 3);
                let dy = values(n * g.output_len(), 4);
                let what = |part: &str| format!("{isa:?}: {part} in {g:?}");
                for relu in [false, true] {
                    let want = forward_gemm(&x, &wt, &b, &g, relu);
                    let got = forward(isa, &x, &wt, &b, &g, relu);
                    close(&got, &want, &what("output"));
                    let mask = relu.then_some(&want[..]);
                    let (dx, dw, db) = backward(isa, &x, &wt, &dy, mask, &g, true);
                    let (dx_want, dw_want, db_want) = backward_gemm(&x, &wt, &dy, mask, &g, true);
                    close(&dx.unwrap(), &dx_want.unwrap(), &what("input gradient"));
                    close(&dw, &dw_want, &what("weight gradient"));
                    close(&db, &db_want, &what("bias gradient"));
                    let (none, dw2, _) = backward(isa, &x, &wt, &dy, mask, &g, false);
                    assert!(none.is_none());
                    assert_eq!(
                        dw2, dw,
                        "{isa:?}: the weight gradient depends on input_grad"
                    );
                }
            }
        }
    }

    #[test]
    fn the_fused_trunk_equals_its_two_layers_at_every_instruction_set() {
        // The CNN's trunk on 1 frame, a small batch, and a dense head of 2 outputs.
        let (n, c) = (3, 1);
        let g1 = Geometry::new([n, c, 80, 80], [16, c, 5, 5], 2);
        let g2 = g1.then([32, 16, 5, 5], 2);
        let (w1, b1) = (values(16 * c * 25, 5), values(16, 6));
        let (w2, b2) = (values(32 * 16 * 25, 7), values(32, 8));
        let x = values(n * g1.input_len(), 9);
        let d_in = g2.output_len();
        let columns = values(2 * d_in, 10);
        let bias = [0.25, -0.5];
        let dy2 = values(n * d_in, 11);
        for isa in isas_here() {
            let what = |part: &str| format!("{isa:?}: {part}");
            let y1 = forward_gemm(&x, &w1, &b1, &g1, true);
            let y2 = forward_gemm(&y1, &w2, &b2, &g2, true);
            let head = Some((&columns[..], &bias[..]));
            let (trunk, q) = trunk_forward(isa, &x, (&w1, &b1), (&w2, &b2), &g1, &g2, head, true);
            close(&trunk, &y2, &what("trunk output"));
            let want_q: Vec<f32> = y2
                .chunks(d_in)
                .flat_map(|h| {
                    columns
                        .chunks(d_in)
                        .zip(bias)
                        .map(|(w, b)| b + h.iter().zip(w).map(|(h, w)| h * w).sum::<f32>())
                        .collect::<Vec<_>>()
                })
                .collect();
            close(&q, &want_q, &what("head output"));
            let (dy1, dw2, db2) = backward_gemm(&y1, &w2, &dy2, Some(&y2), &g2, true);
            let (dx, dw1, db1) = backward_gemm(&x, &w1, &dy1.unwrap(), Some(&y1), &g1, true);
            let (got_dx, grads) =
                trunk_backward(isa, &x, (&w1, &b1), &w2, &y2, &dy2, &g1, &g2, true);
            close(&got_dx.unwrap(), &dx.unwrap(), &what("input gradient"));
            for (got, want, part) in [
                (&grads[0], &dw1, "w1"),
                (&grads[1], &db1, "b1"),
                (&grads[2], &dw2, "w2"),
                (&grads[3], &db2, "b2"),
            ] {
                close(got, want, &what(part));
            }
        }
    }
}
