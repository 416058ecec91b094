//! The convolution and its gradients as AVX-512 kernels that read the input's phase planes
//! directly (the layout of [`super::im2col`]): no patch matrix, no packing, no `gemm` call.
//!
//! Why: with im2col + `gemm`, a CNN train step spent more time building, packing and scattering
//! patch matrices (im2col, `gemm`'s packing, col2im, memmove: about 30% of the step) than the
//! 40% it spent multiplying, and `gemm`'s AVX2 microkernel ran at half of what the core can do
//! (`perf record target/release/examples/trainstep flex 6 cnn`). Every patch row is a contiguous
//! run of a phase plane, so each kernel loads its operands straight from the planes:
//! - forward: `wide[f][p] = sum_tap w[f][tap] * planes[at(tap) + p]`, 8 filters x 48 pixels of
//!   accumulators (24 of the 32 registers), one broadcast weight and 3 loads per 24 FMAs;
//! - weight gradient: `dw[tap][f] = sum_samples sum_p planes[at(tap) + p] * dy[p][f]`, vectors
//!   over the filters (`dy` transposed), so the sum over pixels and samples stays in registers
//!   and needs no horizontal reduction;
//! - input gradient: `dplanes[at(tap) + p] += sum_f w[f][tap] * dy[f][p]`, 8 taps x 48 pixels,
//!   added into the planes' gradient tap by tap (the adjoint of the forward's reads).
//!
//! Used where the CPU has AVX-512F and the filters come in multiples of 16 (the CNN's 16 and 32);
//! elsewhere [`super::im2col`] runs its `gemm` path. `cargo run --release --example convprobe`
//! times both.

#![cfg(target_arch = "x86_64")]

use std::arch::x86_64::*;

use rayon::prelude::*;

use super::im2col::{
    GROUP, Geometry, add, for_each_tap, narrow, parallel, split_phases, unsplit_phases,
};

/// Pixels per tile: 3 vectors of 16.
const TILE: usize = 48;
/// Filters per forward tile.
const FILTERS: usize = 8;
/// Taps per input-gradient tile.
const DX_TAPS: usize = 8;

/// Whether the kernels run here for `g`: AVX-512F, and filters in whole vectors.
pub fn supports(g: &Geometry) -> bool {
    g.f % 16 == 0 && g.f <= 32 && std::arch::is_x86_feature_detected!("avx512f")
}

/// The wide grid rounded up to whole tiles: each filter's row of outputs and gradients.
fn padded(g: &Geometry) -> usize {
    g.wide().div_ceil(TILE) * TILE
}

/// One sample's phase planes with room for the last tile's reads past the wide grid.
fn planes_len(g: &Geometry) -> usize {
    g.planes_len() + padded(g) - g.wide()
}

/// The phase-plane offset of every tap, in the weight's tap order.
fn offsets(g: &Geometry) -> Vec<usize> {
    let mut at = vec![0; g.taps()];
    for_each_tap(g, |tap, offset| at[tap] = offset);
    at
}

/// A per-thread scratch buffer of `len` floats (contents unspecified).
fn with_scratch<R>(len: usize, f: impl FnOnce(&mut [f32]) -> R) -> R {
    thread_local! {
        static SCRATCH: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
    }
    SCRATCH.with_borrow_mut(|v| {
        v.resize(len, 0.0);
        f(&mut v[..len])
    })
}

/// The output `[n, f, oh, ow]` of `x [n, c, h, w]`, `weight [f, c, k, k]`, `bias [f]`, through a
/// ReLU when `relu`.
pub fn forward(x: &[f32], weight: &[f32], bias: &[f32], g: &Geometry, relu: bool) -> Vec<f32> {
    assert!(supports(g), "direct convolution: unsupported {g:?}");
    let (at, pw, pl) = (offsets(g), padded(g), planes_len(g));
    let mut out = vec![0f32; g.n * g.output_len()];
    let sample = |(y, x): (&mut [f32], &[f32])| {
        with_scratch(pl + g.f * pw, |buf| {
            let (planes, wide) = buf.split_at_mut(pl);
            // Safety: `supports` checked AVX-512F; the asserts in the kernels bound every access.
            unsafe {
                split(x, g, planes);
                forward_wide(planes, &at, weight, g.f, pw, wide);
                narrow_avx512(wide, pw, g, y, bias, relu);
            }
        })
    };
    if parallel(g) {
        out.par_chunks_mut(g.output_len())
            .zip(x.par_chunks(g.input_len()))
            .for_each(sample);
    } else {
        out.chunks_mut(g.output_len())
            .zip(x.chunks(g.input_len()))
            .for_each(sample);
    }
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
    assert!(supports(g), "direct convolution: unsupported {g:?}");
    let (at, pw, pl, taps) = (offsets(g), padded(g), planes_len(g), g.taps());
    let (out_len, in_len) = (g.output_len(), g.input_len());
    let mut dx = vec![0f32; if input_grad { g.n * in_len } else { 0 }];
    // One group of samples: their weight (transposed, [taps, f]) and bias gradients, and their
    // input gradients into `dx`.
    let partial = |first: usize, dx: Option<&mut [f32]>| {
        let count = GROUP.min(g.n - first);
        // Per sample: planes, dy [f][pw], dy transposed [pixels][f].
        let per = pl + g.f * pw + g.pixels() * g.f;
        with_scratch(count * per + pl, |buf| {
            let (samples, dplanes) = buf.split_at_mut(count * per);
            let mut db = vec![0f32; g.f];
            for (i, s) in samples.chunks_mut(per).enumerate() {
                let n = first + i;
                let (planes, rest) = s.split_at_mut(pl);
                let (dyw, dyt) = rest.split_at_mut(g.f * pw);
                let mask = y.map(|y| &y[n * out_len..][..out_len]);
                // Safety: `supports` checked AVX-512F.
                unsafe {
                    split(&x[n * in_len..][..in_len], g, planes);
                    widen(
                        &dy[n * out_len..][..out_len],
                        mask,
                        g,
                        pw,
                        dyw,
                        dyt,
                        &mut db,
                    );
                }
            }
            let mut dwt = vec![0f32; taps * g.f];
            // Safety: `supports` checked AVX-512F; the asserts in the kernels bound every access.
            unsafe { weight_grad(samples, per, pl, &at, g, pw, &mut dwt) };
            if let Some(dx) = dx {
                for (i, s) in samples.chunks(per).enumerate() {
                    let dyw = &s[pl..][..g.f * pw];
                    dplanes.fill(0.0);
                    unsafe {
                        input_grad_planes(dyw, weight, &at, g.f, pw, dplanes);
                        unsplit(dplanes, g, &mut dx[i * in_len..][..in_len]);
                    }
                }
            }
            (dwt, db)
        })
    };
    // Weight gradients are summed per fixed group of samples, then the groups in order: the same
    // sums whatever rayon's scheduling, so runs repeat bit for bit.
    let groups = g.n.div_ceil(GROUP);
    let work: Vec<(usize, Option<&mut [f32]>)> = if input_grad {
        dx.chunks_mut(GROUP * in_len)
            .map(Some)
            .enumerate()
            .collect()
    } else {
        (0..groups).map(|i| (i, None)).collect()
    };
    let partials: Vec<(Vec<f32>, Vec<f32>)> = if parallel(g) {
        work.into_par_iter()
            .map(|(i, dx)| partial(i * GROUP, dx))
            .collect()
    } else {
        work.into_iter()
            .map(|(i, dx)| partial(i * GROUP, dx))
            .collect()
    };
    let (dwt, db) = partials
        .into_iter()
        .reduce(|(a, b), (c, d)| (add(a, c), add(b, d)))
        .expect("a batch of at least one");
    // dw [f, taps] from its transpose.
    let mut dw = vec![0f32; g.f * taps];
    for (tap, row) in dwt.chunks(g.f).enumerate() {
        for (fi, v) in row.iter().enumerate() {
            dw[fi * taps + tap] = *v;
        }
    }
    (input_grad.then_some(dx), dw, db)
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
    for i in i..pairs {
        even[i] = row[2 * i];
        odd[i] = row[2 * i + 1];
    }
    if row.len() % 2 == 1 {
        even[pairs] = row[2 * pairs];
    }
}

/// The adjoint of [`split`] into a zeroed `x`: each input pixel is written from its one phase
/// pixel (stride 2), or added ([`unsplit_phases`], any stride).
///
/// # Safety
/// The CPU must have AVX-512F.
#[target_feature(enable = "avx512f")]
unsafe fn unsplit(planes: &[f32], g: &Geometry, x: &mut [f32]) {
    if g.stride != 2 || g.w < 2 {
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
            for i in i..pairs {
                row[2 * i] = even[i];
                row[2 * i + 1] = odd[i];
            }
            if w % 2 == 1 {
                row[w - 1] = even[pairs];
            }
        }
    }
}

/// [`narrow`] compiled for AVX-512.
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
    narrow(wide, row_len, g, y, bias, relu);
}

/// One sample's `dy [f, oh, ow]`, masked by the ReLU output `mask` where given, twice: on the wide
/// grid, `dyw [f][pw]` (zero in the extra columns), and transposed, `dyt [oh * ow][f]`; its sums
/// per filter are added to `db`.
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
    dyt: &mut [f32],
    db: &mut [f32],
) {
    dyw.fill(0.0);
    let (phw, ow) = (g.phase_w(), g.ow);
    for fi in 0..g.f {
        let mut sum = 0.0;
        for oy in 0..g.oh {
            let src = &dy[(fi * g.oh + oy) * ow..][..ow];
            let dst = &mut dyw[fi * pw + oy * phw..][..ow];
            match mask {
                Some(m) => {
                    let m = &m[(fi * g.oh + oy) * ow..][..ow];
                    for ((d, v), m) in dst.iter_mut().zip(src).zip(m) {
                        *d = if *m > 0.0 { *v } else { 0.0 };
                    }
                }
                None => dst.copy_from_slice(src),
            }
            sum += dst.iter().sum::<f32>();
        }
        db[fi] += sum;
    }
    for oy in 0..g.oh {
        for ox in 0..ow {
            let q = (oy * ow + ox) * g.f;
            let p = oy * phw + ox;
            for (fi, d) in dyt[q..q + g.f].iter_mut().enumerate() {
                *d = dyw[fi * pw + p];
            }
        }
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
    assert!(f % FILTERS == 0 && pw % TILE == 0 && weight.len() == f * taps);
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
    assert!(pw % TILE == 0 && weight.len() == f * taps && dyw.len() == f * pw);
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

/// `dwt [taps][f] = sum over the group's samples and the output pixels (oy, ox) of
/// planes[at[tap] + oy * phase_w + ox] * dyt[oy * ow + ox][f]`; `samples` holds each sample's
/// planes (`pl` floats) then its `dyw` and `dyt`, `per` floats in all.
///
/// # Safety
/// The CPU must have AVX-512F.
#[target_feature(enable = "avx512f")]
unsafe fn weight_grad(
    samples: &[f32],
    per: usize,
    pl: usize,
    at: &[usize],
    g: &Geometry,
    pw: usize,
    dwt: &mut [f32],
) {
    let (taps, wide) = (at.len(), g.wide());
    assert!(samples.len() % per == 0 && dwt.len() == taps * g.f);
    assert!(per == pl + g.f * pw + g.pixels() * g.f && at.iter().all(|&a| a + wide <= pl));
    let mut t0 = 0;
    while t0 < taps {
        t0 += match g.f {
            16 if taps - t0 >= 24 => unsafe {
                weight_tile::<1, 24>(samples, per, pl, at, t0, g, dwt)
            },
            16 => unsafe { weight_tile::<1, 1>(samples, per, pl, at, t0, g, dwt) },
            32 if taps - t0 >= 12 => unsafe {
                weight_tile::<2, 12>(samples, per, pl, at, t0, g, dwt)
            },
            32 => unsafe { weight_tile::<2, 1>(samples, per, pl, at, t0, g, dwt) },
            f => unreachable!("direct convolution: {f} filters"),
        };
    }
}

/// [`weight_grad`] for taps `t0..t0 + T`, with `V` vectors of 16 filters; returns `T`.
#[target_feature(enable = "avx512f")]
unsafe fn weight_tile<const V: usize, const T: usize>(
    samples: &[f32],
    per: usize,
    pl: usize,
    at: &[usize],
    t0: usize,
    g: &Geometry,
    dwt: &mut [f32],
) -> usize {
    let (f, pw) = (g.f, padded(g));
    assert!(f == 16 * V && t0 + T <= at.len());
    let mut tap_at = [0usize; T];
    tap_at.copy_from_slice(&at[t0..t0 + T]);
    let mut acc = [[_mm512_setzero_ps(); V]; T];
    for s in samples.chunks(per) {
        let x = s.as_ptr();
        // Safety: `dyt` is `pixels * f` floats inside `s`; the reads of `x` at `at + p`, with
        // `p < wide`, stay below `pl`, as the caller asserted.
        unsafe {
            let dyt = x.add(pl + f * pw);
            for oy in 0..g.oh {
                for ox in 0..g.ow {
                    let (p, q) = (oy * g.phase_w() + ox, (oy * g.ow + ox) * f);
                    let mut d = [_mm512_setzero_ps(); V];
                    for (j, d) in d.iter_mut().enumerate() {
                        *d = _mm512_loadu_ps(dyt.add(q + 16 * j));
                    }
                    for (i, acc) in acc.iter_mut().enumerate() {
                        let xi = _mm512_set1_ps(*x.add(tap_at[i] + p));
                        for j in 0..V {
                            acc[j] = _mm512_fmadd_ps(xi, d[j], acc[j]);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::im2col::{backward_gemm, forward_gemm};

    fn values(len: usize, seed: usize) -> Vec<f32> {
        (0..len)
            .map(|i| (((i + seed) * 7919) % 1000) as f32 / 1000.0 - 0.5)
            .collect()
    }

    fn close(got: &[f32], want: &[f32], what: &str, g: &Geometry) {
        assert_eq!(got.len(), want.len(), "{what} in {g:?}");
        for (i, (a, b)) in got.iter().zip(want).enumerate() {
            assert!(
                (a - b).abs() <= 1e-4 * (1.0 + b.abs()),
                "{what}[{i}]: {a} vs {b} in {g:?}"
            );
        }
    }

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
                close(&got, &want, "output", &g);
                let mask = relu.then_some(&want[..]);
                let (dx, dw, db) = backward(&x, &wt, &dy, mask, &g, true);
                let (dx_want, dw_want, db_want) = backward_gemm(&x, &wt, &dy, mask, &g, true);
                close(&dx.unwrap(), &dx_want.unwrap(), "input gradient", &g);
                close(&dw, &dw_want, "weight gradient", &g);
                close(&db, &db_want, "bias gradient", &g);
                let (none, dw2, _) = backward(&x, &wt, &dy, mask, &g, false);
                assert!(none.is_none());
                assert_eq!(dw2, dw, "the weight gradient depends on input_grad");
            }
        }
    }
}
