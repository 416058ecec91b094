//! The kernels of [`super::Plan`] written once over a vector of `f32` lanes ([`Vector`]), and
//! tiled for each instruction set's registers (accumulators + operand loads + one broadcast):
//!
//! | set         | lanes | registers | forward tile      | input-gradient tile | weight-gradient tile |
//! |-------------|-------|-----------|-------------------|---------------------|----------------------|
//! | AVX-512F    | 16    | 32        | 8 filters x 48 px | 8 taps x 48 px      | 24 x 16, 12 x 32     |
//! | AVX2 + FMA  | 8     | 16        | 4 filters x 16 px | 4 taps x 16 px      | 6 taps x 16 filters  |
//! | NEON        | 4     | 32        | 8 filters x 12 px | 8 taps x 12 px      | 5 taps x 16 filters  |
//! | plain `f32` | 1     | -         | 4 x 4             | 4 x 4               | 4 x 4                |
//!
//! (AVX-512's kernels are [`super::avx512`]'s: these multiplies, with layout code of its own.)
//!
//! The AVX2 forward tile is 4 x 16, not the 4 x 24 that 16 registers seem to allow: with 4 x 24
//! the compiler kept two broadcasts live and spilled an accumulator, a store and reload in the
//! inner loop (`objdump -d`), and the forward ran 2.5-3x slower (`examples/convprobe.rs`); 2 x 48
//! (12 accumulators too) ran the whole CNN's forward 1.6x slower than 4 x 16.
//!
//! Each kernel is `#[inline(always)]` and generic; each set's entry points carry its
//! `#[target_feature]`, so the whole kernel is compiled for that set (the vector operations are
//! inlined into it). The layout work around the multiplies (phase planes, the output's and the
//! gradient's row cuts, the gradient's transpose) is plain Rust, vectorized by the compiler for
//! the same set. The `f32` kernels are never chosen to run: they test this code on any CPU.

use super::{Kernels, Plan};
use crate::kernels::im2col::{Geometry, narrow, split_phases, unsplit_phases};

/// A vector of `f32` lanes.
///
/// # Safety
/// Every function needs the vector's instruction set; `load` and `store` touch `LANES` floats.
pub trait Vector: Copy {
    const LANES: usize;
    unsafe fn zero() -> Self;
    unsafe fn splat(x: f32) -> Self;
    unsafe fn load(p: *const f32) -> Self;
    unsafe fn store(self, p: *mut f32);
    /// `self * b + acc`.
    unsafe fn mul_add(self, b: Self, acc: Self) -> Self;
    unsafe fn add(self, b: Self) -> Self;
}

/// A [`Vector`] impl from its intrinsics (each needs the set's `target_feature`, which the
/// kernels' entry points enable).
macro_rules! vector {
    (
        $(#[$doc:meta])* $t:ty: $lanes:literal lanes, zero: $zero:expr, splat: $splat:path,
        load: $load:path, store: $store:path,
        mul_add: |$a:ident, $b:ident, $acc:ident| $fma:expr, add: $add:path
    ) => {
        $(#[$doc])*
        impl Vector for $t {
            const LANES: usize = $lanes;
            #[inline(always)]
            unsafe fn zero() -> Self {
                // SAFETY: the caller holds the trait's contract: the CPU has the set, and `p` (where there
                // is one) points at `LANES` floats it may read or write.
                unsafe { $zero }
            }
            #[inline(always)]
            unsafe fn splat(x: f32) -> Self {
                // SAFETY: the caller holds the trait's contract: the CPU has the set, and `p` (where there
                // is one) points at `LANES` floats it may read or write.
                unsafe { $splat(x) }
            }
            #[inline(always)]
            unsafe fn load(p: *const f32) -> Self {
                // SAFETY: the caller holds the trait's contract: the CPU has the set, and `p` (where there
                // is one) points at `LANES` floats it may read or write.
                unsafe { $load(p) }
            }
            #[inline(always)]
            unsafe fn store(self, p: *mut f32) {
                // SAFETY: the caller holds the trait's contract: the CPU has the set, and `p` (where there
                // is one) points at `LANES` floats it may read or write.
                unsafe { $store(p, self) }
            }
            #[inline(always)]
            unsafe fn mul_add(self, b: Self, acc: Self) -> Self {
                let ($a, $b, $acc) = (self, b, acc);
                // SAFETY: the caller holds the trait's contract: the CPU has the set, and `p` (where there
                // is one) points at `LANES` floats it may read or write.
                unsafe { $fma }
            }
            #[inline(always)]
            unsafe fn add(self, b: Self) -> Self {
                // SAFETY: the caller holds the trait's contract: the CPU has the set, and `p` (where there
                // is one) points at `LANES` floats it may read or write.
                unsafe { $add(self, b) }
            }
        }
    };
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::Vector;
    use std::arch::x86_64::*;

    vector! {
        /// AVX-512F: 16 lanes.
        __m512: 16 lanes, zero: _mm512_setzero_ps(), splat: _mm512_set1_ps,
        load: _mm512_loadu_ps, store: _mm512_storeu_ps,
        mul_add: |a, b, acc| _mm512_fmadd_ps(a, b, acc), add: _mm512_add_ps
    }

    vector! {
        /// AVX2 + FMA: 8 lanes.
        __m256: 8 lanes, zero: _mm256_setzero_ps(), splat: _mm256_set1_ps,
        load: _mm256_loadu_ps, store: _mm256_storeu_ps,
        mul_add: |a, b, acc| _mm256_fmadd_ps(a, b, acc), add: _mm256_add_ps
    }
}

#[cfg(target_arch = "aarch64")]
mod arm {
    use super::Vector;
    use std::arch::aarch64::*;

    vector! {
        /// NEON: 4 lanes.
        float32x4_t: 4 lanes, zero: vdupq_n_f32(0.0), splat: vdupq_n_f32,
        load: vld1q_f32, store: vst1q_f32,
        mul_add: |a, b, acc| vfmaq_f32(acc, a, b), add: vaddq_f32
    }
}

/// One lane: what tests the generic kernels on any CPU.
#[cfg(test)]
impl Vector for f32 {
    const LANES: usize = 1;
    unsafe fn zero() -> Self {
        0.0
    }
    unsafe fn splat(x: f32) -> Self {
        x
    }
    unsafe fn load(p: *const f32) -> Self {
        // SAFETY: the caller holds the trait's contract: `p` points at one float to read or write.
        unsafe { *p }
    }
    unsafe fn store(self, p: *mut f32) {
        // SAFETY: the caller holds the trait's contract: `p` points at one float to read or write.
        unsafe { *p = self }
    }
    unsafe fn mul_add(self, b: Self, acc: Self) -> Self {
        self * b + acc
    }
    unsafe fn add(self, b: Self) -> Self {
        self + b
    }
}

/// The multiply kernels of a [`Kernels`] impl (its `TILE`, `forward_wide`, `input_grad_planes`
/// and `weight_grad`) for a vector type and its tiles: `forward: F x P` (filters x pixel
/// vectors), `input_grad: T x P` (taps x pixel vectors, `P` dividing the forward's), `weight_grad: 16 => T x V,
/// 32 => T x V` (taps x filter vectors, for 16 and for 32 filters); `$feature`, the entry
/// points' `target_feature`.
macro_rules! multiply_kernels {
    (
        $v:ty, $([$feature:meta])?
        forward: $f:literal x $p:literal, input_grad: $dx:literal x $dxp:literal,
        weight_grad: 16 => $t16:literal x $v16:literal, 32 => $t32:literal x $v32:literal
    ) => {
        const TILE: usize = $p * <$v as $crate::kernels::direct::portable::Vector>::LANES;

        unsafe fn forward_wide(
            planes: &[f32],
            at: &[usize],
            weight: &[f32],
            f: usize,
            pw: usize,
            wide: &mut [f32],
        ) {
            $(#[$feature])?
            unsafe fn run(p: &[f32], at: &[usize], w: &[f32], f: usize, pw: usize, o: &mut [f32]) {
                use $crate::kernels::direct::portable::forward_wide;
                // SAFETY: this function's contract (the CPU has the set; the bounds hold) is the callee's.
                unsafe { forward_wide::<$v, $f, $p>(p, at, w, f, pw, o) }
            }
            // SAFETY: this function's contract (the CPU has the set; the bounds hold) is the callee's.
            unsafe { run(planes, at, weight, f, pw, wide) }
        }

        unsafe fn weight_grad(
            samples: &[f32],
            per: usize,
            plan: &$crate::kernels::direct::Plan,
            dwt: &mut [f32],
        ) {
            $(#[$feature])?
            unsafe fn run(s: &[f32], per: usize, plan: &$crate::kernels::direct::Plan, dwt: &mut [f32]) {
                use $crate::kernels::direct::portable::weight_grad;
                // SAFETY: this function's contract (the CPU has the set; the bounds hold) is the callee's.
                unsafe {
                    match plan.g.f {
                        16 => weight_grad::<$v, $t16, $v16>(s, per, plan, dwt),
                        32 => weight_grad::<$v, $t32, $v32>(s, per, plan, dwt),
                        f => unreachable!("direct convolution: {f} filters"),
                    }
                }
            }
            // SAFETY: this function's contract (the CPU has the set; the bounds hold) is the callee's.
            unsafe { run(samples, per, plan, dwt) }
        }

        unsafe fn input_grad_planes(
            dyw: &[f32],
            weight: &[f32],
            at: &[usize],
            f: usize,
            pw: usize,
            dplanes: &mut [f32],
        ) {
            $(#[$feature])?
            unsafe fn run(d: &[f32], w: &[f32], at: &[usize], f: usize, pw: usize, o: &mut [f32]) {
                use $crate::kernels::direct::portable::input_grad_planes;
                // SAFETY: this function's contract (the CPU has the set; the bounds hold) is the callee's.
                unsafe { input_grad_planes::<$v, $dx, $dxp>(d, w, at, f, pw, o) }
            }
            // SAFETY: this function's contract (the CPU has the set; the bounds hold) is the callee's.
            unsafe { run(dyw, weight, at, f, pw, dplanes) }
        }
    };
}
pub(super) use multiply_kernels;

/// A [`Kernels`] type of the multiply kernels ([`multiply_kernels`]) and the portable layout
/// code, for a vector type and its tiles.
macro_rules! kernels {
    (
        $(#[$doc:meta])* $name:ident: $v:ty, here: $here:expr, $([$feature:meta])?
        forward: $($tiles:tt)*
    ) => {
        $(#[$doc])*
        pub struct $name;

        impl Kernels for $name {
            multiply_kernels!($v, $([$feature])? forward: $($tiles)*);

            fn here() -> bool {
                $here
            }

            unsafe fn split(x: &[f32], g: &Geometry, planes: &mut [f32]) {
                $(#[$feature])?
                unsafe fn run(x: &[f32], g: &Geometry, planes: &mut [f32]) {
                    split_by_rows(x, g, planes, deinterleave)
                }
                // SAFETY: this function's contract (the CPU has the set; the bounds hold) is the callee's.
                unsafe { run(x, g, planes) }
            }

            unsafe fn narrow(
                wide: &[f32],
                row_len: usize,
                g: &Geometry,
                y: &mut [f32],
                bias: &[f32],
                relu: bool,
            ) {
                $(#[$feature])?
                unsafe fn run(w: &[f32], r: usize, g: &Geometry, y: &mut [f32], b: &[f32], relu: bool) {
                    narrow(w, r, g, y, b, relu)
                }
                // SAFETY: this function's contract (the CPU has the set; the bounds hold) is the callee's.
                unsafe { run(wide, row_len, g, y, bias, relu) }
            }

            unsafe fn widen(
                dy: &[f32],
                mask: Option<&[f32]>,
                g: &Geometry,
                pw: usize,
                dyw: &mut [f32],
                db: &mut [f32],
            ) {
                $(#[$feature])?
                unsafe fn run(dy: &[f32], m: Option<&[f32]>, g: &Geometry, pw: usize, o: &mut [f32], db: &mut [f32]) {
                    widen(dy, m, g, pw, o, db)
                }
                // SAFETY: this function's contract (the CPU has the set; the bounds hold) is the callee's.
                unsafe { run(dy, mask, g, pw, dyw, db) }
            }

            unsafe fn transpose_grad(dyw: &[f32], g: &Geometry, pw: usize, dyt: &mut [f32]) {
                $(#[$feature])?
                unsafe fn run(dyw: &[f32], g: &Geometry, pw: usize, dyt: &mut [f32]) {
                    transpose_grad(dyw, g, pw, dyt)
                }
                // SAFETY: this function's contract (the CPU has the set; the bounds hold) is the callee's.
                unsafe { run(dyw, g, pw, dyt) }
            }

            unsafe fn unsplit(planes: &[f32], g: &Geometry, x: &mut [f32]) {
                $(#[$feature])?
                unsafe fn run(planes: &[f32], g: &Geometry, x: &mut [f32]) {
                    unsplit_by_rows(planes, g, x, interleave)
                }
                // SAFETY: this function's contract (the CPU has the set; the bounds hold) is the callee's.
                unsafe { run(planes, g, x) }
            }
        }
    };
}

#[cfg(target_arch = "x86_64")]
kernels! {
    /// The AVX2 + FMA kernels.
    Avx2: std::arch::x86_64::__m256,
    here: std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma"),
    [target_feature(enable = "avx2,fma")]
    forward: 4 x 2, input_grad: 4 x 2, weight_grad: 16 => 6 x 2, 32 => 6 x 2
}

#[cfg(target_arch = "aarch64")]
kernels! {
    /// The NEON kernels.
    Neon: std::arch::aarch64::float32x4_t,
    here: std::arch::is_aarch64_feature_detected!("neon"),
    [target_feature(enable = "neon")]
    forward: 8 x 3, input_grad: 8 x 3, weight_grad: 16 => 5 x 4, 32 => 5 x 4
}

#[cfg(test)]
kernels! {
    /// The generic kernels on plain `f32`.
    Scalar: f32,
    here: true,
    forward: 4 x 4, input_grad: 4 x 4, weight_grad: 16 => 4 x 4, 32 => 4 x 4
}

/// [`Kernels::forward_wide`] in tiles of `F` filters x `P` vectors of pixels.
#[inline(always)]
pub(super) unsafe fn forward_wide<V: Vector, const F: usize, const P: usize>(
    planes: &[f32],
    at: &[usize],
    weight: &[f32],
    f: usize,
    pw: usize,
    wide: &mut [f32],
) {
    let (taps, tile) = (at.len(), P * V::LANES);
    assert!(f.is_multiple_of(F) && pw.is_multiple_of(tile) && weight.len() == f * taps);
    assert!(wide.len() == f * pw && at.iter().all(|&a| a + pw <= planes.len()));
    let (x, w, out) = (planes.as_ptr(), weight.as_ptr(), wide.as_mut_ptr());
    for p0 in (0..pw).step_by(tile) {
        for f0 in (0..f).step_by(F) {
            // SAFETY: every pointer read and write here is bounded by the asserts above.
            unsafe {
                let mut acc = [[V::zero(); P]; F];
                for (tap, &a) in at.iter().enumerate() {
                    let src = x.add(a + p0);
                    let v: [V; P] = std::array::from_fn(|j| V::load(src.add(j * V::LANES)));
                    for (i, acc) in acc.iter_mut().enumerate() {
                        let wi = V::splat(*w.add((f0 + i) * taps + tap));
                        for j in 0..P {
                            acc[j] = wi.mul_add(v[j], acc[j]);
                        }
                    }
                }
                for (i, acc) in acc.iter().enumerate() {
                    for (j, a) in acc.iter().enumerate() {
                        a.store(out.add((f0 + i) * pw + p0 + j * V::LANES));
                    }
                }
            }
        }
    }
}

/// [`Kernels::input_grad_planes`] in tiles of `T` taps x `P` vectors of pixels.
#[inline(always)]
pub(super) unsafe fn input_grad_planes<V: Vector, const T: usize, const P: usize>(
    dyw: &[f32],
    weight: &[f32],
    at: &[usize],
    f: usize,
    pw: usize,
    dplanes: &mut [f32],
) {
    let (taps, tile) = (at.len(), P * V::LANES);
    assert!(pw.is_multiple_of(tile) && weight.len() == f * taps && dyw.len() == f * pw);
    assert!(at.iter().all(|&a| a + pw <= dplanes.len()));
    for p0 in (0..pw).step_by(tile) {
        let mut t0 = 0;
        while t0 < taps {
            let block = T.min(taps - t0);
            // SAFETY: bounded by the asserts above. A whole tile is a call of its own, so that
            // its `block` is the constant `T` and its loops have no exits.
            unsafe {
                if block == T {
                    input_grad_tile::<V, T, P>(dyw, weight, at, (f, pw), (t0, p0), T, dplanes)
                } else {
                    input_grad_tile::<V, T, P>(dyw, weight, at, (f, pw), (t0, p0), block, dplanes)
                }
            }
            t0 += block;
        }
    }
}

/// [`input_grad_planes`] for taps `t0..t0 + block` (`block <= T`) and pixels `p0..p0 + P * LANES`.
#[inline(always)]
unsafe fn input_grad_tile<V: Vector, const T: usize, const P: usize>(
    dyw: &[f32],
    weight: &[f32],
    at: &[usize],
    (f, pw): (usize, usize),
    (t0, p0): (usize, usize),
    block: usize,
    dplanes: &mut [f32],
) {
    let taps = at.len();
    let (d, w, out) = (dyw.as_ptr(), weight.as_ptr(), dplanes.as_mut_ptr());
    // SAFETY: `input_grad_planes` asserted the bounds.
    unsafe {
        let mut acc = [[V::zero(); P]; T];
        for fi in 0..f {
            let src = d.add(fi * pw + p0);
            let v: [V; P] = std::array::from_fn(|j| V::load(src.add(j * V::LANES)));
            for (i, acc) in acc.iter_mut().enumerate().take(block) {
                let wi = V::splat(*w.add(fi * taps + t0 + i));
                for j in 0..P {
                    acc[j] = wi.mul_add(v[j], acc[j]);
                }
            }
        }
        // Taps overlap in the planes: each one's sums are added in turn.
        for (i, acc) in acc.iter().enumerate().take(block) {
            let dst = out.add(at[t0 + i] + p0);
            for (j, a) in acc.iter().enumerate() {
                let p = dst.add(j * V::LANES);
                V::load(p).add(*a).store(p);
            }
        }
    }
}

/// [`Kernels::weight_grad`] in tiles of `T` taps x `VF` vectors of filters (the taps that do
/// not fill a tile, one at a time).
#[inline(always)]
pub(super) unsafe fn weight_grad<V: Vector, const T: usize, const VF: usize>(
    samples: &[f32],
    per: usize,
    plan: &Plan,
    dwt: &mut [f32],
) {
    let (g, taps) = (&plan.g, plan.at.len());
    assert!(samples.len().is_multiple_of(per) && dwt.len() == taps * g.f);
    assert!(per == plan.pl + g.f * plan.pw + g.pixels() * g.f);
    assert!(plan.at.iter().all(|&a| a + g.wide() <= plan.pl));
    assert!(g.f.is_multiple_of(VF * V::LANES));
    for f0 in (0..g.f).step_by(VF * V::LANES) {
        let mut t0 = 0;
        while t0 < taps {
            // SAFETY: the asserts above bound every access.
            t0 += unsafe {
                if taps - t0 >= T {
                    weight_tile::<V, T, VF>(samples, per, plan, (t0, f0), dwt)
                } else {
                    weight_tile::<V, 1, VF>(samples, per, plan, (t0, f0), dwt)
                }
            };
        }
    }
}

/// [`weight_grad`] for taps `t0..t0 + T` and filters `f0..f0 + VF * LANES`; returns `T`.
#[inline(always)]
unsafe fn weight_tile<V: Vector, const T: usize, const VF: usize>(
    samples: &[f32],
    per: usize,
    plan: &Plan,
    (t0, f0): (usize, usize),
    dwt: &mut [f32],
) -> usize {
    let (g, f) = (&plan.g, plan.g.f);
    let mut tap_at = [0usize; T];
    tap_at.copy_from_slice(&plan.at[t0..t0 + T]);
    // SAFETY: `dyt` is each sample's last `pixels * f` floats; the reads of `x` at `at + p`,
    // `p < wide`, stay inside its planes, and the filters `f0..` inside `f`, as `weight_grad`
    // asserted.
    unsafe {
        let mut acc = [[V::zero(); VF]; T];
        for s in samples.chunks_exact(per) {
            let x = s.as_ptr();
            let dyt = x.add(plan.pl + f * plan.pw + f0);
            for oy in 0..g.oh {
                for ox in 0..g.ow {
                    let (p, q) = (oy * g.phase_w() + ox, (oy * g.ow + ox) * f);
                    let d: [V; VF] = std::array::from_fn(|j| V::load(dyt.add(q + j * V::LANES)));
                    for (acc, a) in acc.iter_mut().zip(&tap_at) {
                        let xi = V::splat(*x.add(a + p));
                        for (acc, d) in acc.iter_mut().zip(&d) {
                            *acc = xi.mul_add(*d, *acc);
                        }
                    }
                }
            }
        }
        for (i, acc) in acc.iter().enumerate() {
            for (j, a) in acc.iter().enumerate() {
                a.store(dwt.as_mut_ptr().add((t0 + i) * f + f0 + j * V::LANES));
            }
        }
    }
    T
}

/// [`Kernels::widen`].
#[inline(always)]
fn widen(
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
    for (fi, (row, db)) in dyw.chunks_exact_mut(pw).zip(db).enumerate() {
        row.fill(0.0);
        let mut sum = 0.0;
        for oy in 0..oh {
            let at = (fi * oh + oy) * ow;
            let (src, dst) = (&dy[at..][..ow], &mut row[oy * phw..][..ow]);
            match mask {
                Some(m) => {
                    for ((d, s), y) in dst.iter_mut().zip(src).zip(&m[at..][..ow]) {
                        *d = if *y > 0.0 { *s } else { 0.0 };
                    }
                }
                None => dst.copy_from_slice(src),
            }
            sum += dst.iter().sum::<f32>();
        }
        *db += sum;
    }
}

/// [`Kernels::transpose_grad`].
#[inline(always)]
fn transpose_grad(dyw: &[f32], g: &Geometry, pw: usize, dyt: &mut [f32]) {
    assert!(dyw.len() == g.f * pw && dyt.len() == g.pixels() * g.f);
    assert!((g.oh - 1) * g.phase_w() + g.ow <= pw);
    for oy in 0..g.oh {
        for ox in 0..g.ow {
            let (p, q) = (oy * g.phase_w() + ox, (oy * g.ow + ox) * g.f);
            for (fi, d) in dyt[q..][..g.f].iter_mut().enumerate() {
                *d = dyw[fi * pw + p];
            }
        }
    }
}

/// [`split_phases`] (the planes of `x`, zeros elsewhere), stride 2 row by row: each input row
/// split into its two column phases by `deinterleave(row, even, odd)`, and only the planes'
/// padding zeroed (the generic walk, which zeroes everything first and steps through each row,
/// was a fifth of an AVX-512 train step). Other strides take the generic walk.
#[inline(always)]
pub(super) fn split_by_rows(
    x: &[f32],
    g: &Geometry,
    planes: &mut [f32],
    deinterleave: impl Fn(&[f32], &mut [f32], &mut [f32]),
) {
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

/// The adjoint of [`split_by_rows`], overwriting `x`: at stride 2 each input pixel is its one
/// phase pixel, each row woven by `interleave(even, odd, row)`; at other strides, the sum of
/// its phase pixels ([`unsplit_phases`]).
#[inline(always)]
pub(super) fn unsplit_by_rows(
    planes: &[f32],
    g: &Geometry,
    x: &mut [f32],
    interleave: impl Fn(&[f32], &[f32], &mut [f32]),
) {
    if g.stride != 2 || g.w < 2 {
        x.fill(0.0);
        unsplit_phases(planes, g, x);
        return;
    }
    assert!(x.len() == g.input_len() && planes.len() >= g.planes_len());
    let (pw, w) = (g.phase_w(), g.w);
    for ch in 0..g.c {
        for y in 0..g.h {
            let row = &mut x[(ch * g.h + y) * w..][..w];
            let even = &planes[g.plane(y % 2, 0, ch) + y / 2 * pw..][..pw];
            let odd = &planes[g.plane(y % 2, 1, ch) + y / 2 * pw..][..pw];
            interleave(even, odd, row);
        }
    }
}

/// `even[i] = row[2 i]`, `odd[i] = row[2 i + 1]` (and an odd-length row's last pixel into
/// `even`), in a loop the compiler vectorizes with shuffles.
#[inline(always)]
fn deinterleave(row: &[f32], even: &mut [f32], odd: &mut [f32]) {
    let pairs = row.len() / 2;
    for ((pair, e), o) in row
        .chunks_exact(2)
        .zip(&mut even[..pairs])
        .zip(&mut odd[..pairs])
    {
        (*e, *o) = (pair[0], pair[1]);
    }
    if row.len() % 2 == 1 {
        even[pairs] = row[2 * pairs];
    }
}

/// The inverse of [`deinterleave`].
#[inline(always)]
fn interleave(even: &[f32], odd: &[f32], row: &mut [f32]) {
    let pairs = row.len() / 2;
    for ((pair, e), o) in row
        .chunks_exact_mut(2)
        .zip(&even[..pairs])
        .zip(&odd[..pairs])
    {
        (pair[0], pair[1]) = (*e, *o);
    }
    if row.len() % 2 == 1 {
        row[2 * pairs] = even[pairs];
    }
}
