//! The kernels of [`super::Plan`] in AVX-512 (x86_64 with AVX-512F): 16 lanes, 32 registers.
//! The multiply kernels are the portable ones ([`super::portable::multiply_kernels`]), tiled for
//! 32 registers: the forward's 8 filters x 48 pixels (24 accumulators, one broadcast weight and
//! 3 loads per 24 FMAs), the input gradient's 8 taps x 48 pixels, and the weight gradient's 24
//! taps x 16 filters or 12 taps x 32 filters. The layout work is AVX-512's own: `dy`
//! transposed by gathers, input rows split into their column phases by shuffles, the rows'
//! tails by masked loads and stores.

use std::arch::x86_64::*;

use super::Kernels;
use super::portable::multiply_kernels;
use super::portable::{split_by_rows, unsplit_by_rows};
use crate::kernels::im2col::Geometry;

/// The AVX-512 kernels.
pub struct Avx512;

impl Kernels for Avx512 {
    multiply_kernels!(
        __m512, [target_feature(enable = "avx512f")]
        forward: 8 x 3, input_grad: 8 x 3, weight_grad: 16 => 24 x 1, 32 => 12 x 2
    );

    fn here() -> bool {
        std::arch::is_x86_feature_detected!("avx512f")
    }

    unsafe fn split(x: &[f32], g: &Geometry, planes: &mut [f32]) {
        // SAFETY: this function's contract (the CPU has the set; the bounds hold) is the callee's.
        unsafe { split(x, g, planes) }
    }

    unsafe fn narrow(
        wide: &[f32],
        row_len: usize,
        g: &Geometry,
        y: &mut [f32],
        bias: &[f32],
        relu: bool,
    ) {
        // SAFETY: this function's contract (the CPU has the set; the bounds hold) is the callee's.
        unsafe { narrow_avx512(wide, row_len, g, y, bias, relu) }
    }

    unsafe fn widen(
        dy: &[f32],
        mask: Option<&[f32]>,
        g: &Geometry,
        pw: usize,
        dyw: &mut [f32],
        db: &mut [f32],
    ) {
        // SAFETY: this function's contract (the CPU has the set; the bounds hold) is the callee's.
        unsafe { widen(dy, mask, g, pw, dyw, db) }
    }

    unsafe fn transpose_grad(dyw: &[f32], g: &Geometry, pw: usize, dyt: &mut [f32]) {
        // SAFETY: this function's contract (the CPU has the set; the bounds hold) is the callee's.
        unsafe { transpose_grad(dyw, g, pw, dyt) }
    }

    unsafe fn unsplit(planes: &[f32], g: &Geometry, x: &mut [f32]) {
        // SAFETY: this function's contract (the CPU has the set; the bounds hold) is the callee's.
        unsafe { unsplit(planes, g, x) }
    }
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
            // SAFETY: `ow` floats of `dy` (and of `mask`) from `at`, `phw` of `row` from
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
                // SAFETY: rows `16 v..16 v + 16` of `dyw` at column `p < pw`; `dyt[q + 16 v..]`
                // holds 16 floats, as asserted above.
                unsafe {
                    let d = _mm512_i32gather_ps::<4>(rows, dyw.as_ptr().add(16 * v * pw + p));
                    _mm512_storeu_ps(dyt.as_mut_ptr().add(q + 16 * v), d);
                }
            }
        }
    }
}

/// [`super::portable::split_by_rows`] with each stride-2 input row split into its two column
/// phases by AVX-512 shuffles.
///
/// # Safety
/// The CPU must have AVX-512F.
#[target_feature(enable = "avx512f")]
unsafe fn split(x: &[f32], g: &Geometry, planes: &mut [f32]) {
    split_by_rows(x, g, planes, |row, even, odd| deinterleave(row, even, odd));
}

/// `even[i] = row[2 i]`, `odd[i] = row[2 i + 1]`.
#[target_feature(enable = "avx512f")]
fn deinterleave(row: &[f32], even: &mut [f32], odd: &mut [f32]) {
    let pairs = row.len() / 2;
    let evens = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
    let odds = _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31);
    let mut i = 0;
    while i + 16 <= pairs {
        // SAFETY: 32 floats from `row[2 i]` and 16 into `even[i]`, `odd[i]`, all in bounds.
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
        // SAFETY: the masks touch `row[2 i..2 pairs]`, `even[i..pairs]` and `odd[i..pairs]` (a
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

/// [`super::portable::unsplit_by_rows`] with each stride-2 input row woven from its two column
/// phases by AVX-512 shuffles.
///
/// # Safety
/// The CPU must have AVX-512F.
#[target_feature(enable = "avx512f")]
unsafe fn unsplit(planes: &[f32], g: &Geometry, x: &mut [f32]) {
    unsplit_by_rows(planes, g, x, |even, odd, row| interleave(even, odd, row));
}

/// `row[2 i] = even[i]`, `row[2 i + 1] = odd[i]` (and the last pixel of an odd-length row from
/// `even`).
#[target_feature(enable = "avx512f")]
fn interleave(even: &[f32], odd: &[f32], row: &mut [f32]) {
    let lows = _mm512_setr_epi32(0, 16, 1, 17, 2, 18, 3, 19, 4, 20, 5, 21, 6, 22, 7, 23);
    let highs = _mm512_setr_epi32(8, 24, 9, 25, 10, 26, 11, 27, 12, 28, 13, 29, 14, 30, 15, 31);
    let w = row.len();
    let pairs = w / 2;
    assert!(even.len() >= w.div_ceil(2) && odd.len() >= pairs);
    let mut i = 0;
    while i + 16 <= pairs {
        // SAFETY: 16 floats from `even[i]`, `odd[i]` and 32 into `row[2 i]`, in bounds.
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
        // SAFETY: the masks touch `even[i..pairs]`, `odd[i..pairs]`, `row[2 i..2 pairs]` (a
        // masked-off access touches nothing; its address may lie past `row`).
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

/// [`crate::kernels::im2col::narrow`] in AVX-512, each output row as whole vectors and one masked one (the compiled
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
            // SAFETY: the row's `ow` floats lie inside `wide` and `y`, as asserted above.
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
