//! [`Lanes`] in SIMD registers, and the block steps compiled for them.
//!
//! Each vector type is private to its module and only made inside a function compiled for its
//! instruction set (`#[target_feature]`), entered only after the CPU was found to have it: that
//! is what makes the intrinsics in the safe trait methods sound.

/// A vector type `$t` of `$lanes` `f64` over register `$reg`, its mask type `$m` over `$mreg`,
/// [`Lanes`] for it from the set's intrinsics, and `step`: [`Block::step`] compiled for the set.
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
macro_rules! lanes {
    (
        $(#[$doc:meta])* $t:ident($reg:ty), $m:ident($mreg:ty), $lanes:literal lanes, $feature:literal,
        add: $add:path, sub: $sub:path, min: $min:path,
        and: $and:path, or: $or:path, not: |$x:ident| $not:expr,
        splat: $splat:path, load: $load:path, store: $store:path,
        below: $lt:expr, at_most: $le:expr, trunc: $trunc:expr,
        pick: |$mask:ident, $yes:ident, $no:ident| $pick:expr,
        bits: |$bm:ident| $bits:expr, none: $none:expr,
        store_f32: |$sf_to:ident, $sf_v:ident| $store_f32:expr,
        store_u32: |$su_to:ident, $su_v:ident| $store_u32:expr,
        store_rows_f32: |$sr_to:ident, $sr_a:ident, $sr_b:ident, $sr_c:ident| $store_rows:expr
    ) => {
        $(#[$doc])*
        #[derive(Clone, Copy)]
        struct $t($reg);

        /// One flag per lane (all ones or all zeros).
        #[derive(Clone, Copy)]
        struct $m($mreg);

        impl Add for $t {
            type Output = $t;
            #[inline(always)]
            fn add(self, b: $t) -> $t {
                // SAFETY: an intrinsic on registers only; a value of this type exists only where the CPU has
                // the set (the module's doc), which is all the intrinsic needs.
                $t(unsafe { $add(self.0, b.0) })
            }
        }

        impl Sub for $t {
            type Output = $t;
            #[inline(always)]
            fn sub(self, b: $t) -> $t {
                // SAFETY: an intrinsic on registers only; a value of this type exists only where the CPU has
                // the set (the module's doc), which is all the intrinsic needs.
                $t(unsafe { $sub(self.0, b.0) })
            }
        }

        impl BitAnd for $m {
            type Output = $m;
            #[inline(always)]
            fn bitand(self, b: $m) -> $m {
                // SAFETY: an intrinsic on registers only; a value of this type exists only where the CPU has
                // the set (the module's doc), which is all the intrinsic needs.
                $m(unsafe { $and(self.0, b.0) })
            }
        }

        impl BitOr for $m {
            type Output = $m;
            #[inline(always)]
            fn bitor(self, b: $m) -> $m {
                // SAFETY: an intrinsic on registers only; a value of this type exists only where the CPU has
                // the set (the module's doc), which is all the intrinsic needs.
                $m(unsafe { $or(self.0, b.0) })
            }
        }

        impl Not for $m {
            type Output = $m;
            #[inline(always)]
            fn not(self) -> $m {
                let $x = self.0;
                // SAFETY: an intrinsic on registers only; a value of this type exists only where the CPU has
                // the set (the module's doc), which is all the intrinsic needs.
                $m(unsafe { $not })
            }
        }

        // Every method's intrinsic is sound because the values exist only inside `step`, compiled
        // for the set and called after the CPU was found to have it.
        impl Lanes for $t {
            type Mask = $m;
            const LANES: usize = $lanes;

            #[inline(always)]
            fn splat(x: f64) -> $t {
                // SAFETY: an intrinsic on registers only; a value of this type exists only where the CPU has
                // the set (the module's doc), which is all the intrinsic needs.
                $t(unsafe { $splat(x) })
            }
            #[inline(always)]
            fn load(from: &[f64]) -> $t {
                let from = &from[..$lanes];
                // SAFETY: `from` was cut to `$lanes` values just above, so the unaligned load reads
                // in bounds; the set is there (the module's doc).
                $t(unsafe { $load(from.as_ptr()) })
            }
            #[inline(always)]
            fn store(self, to: &mut [f64]) {
                let to = &mut to[..$lanes];
                // SAFETY: `to` was cut to `$lanes` values just above, so the unaligned store writes
                // in bounds; the set is there (the module's doc).
                unsafe { $store(to.as_mut_ptr(), self.0) }
            }
            #[inline(always)]
            fn below(self, b: $t) -> $m {
                // SAFETY: an intrinsic on registers only; a value of this type exists only where the CPU has
                // the set (the module's doc), which is all the intrinsic needs.
                $m(unsafe { $lt(self.0, b.0) })
            }
            #[inline(always)]
            fn at_most(self, b: $t) -> $m {
                // SAFETY: an intrinsic on registers only; a value of this type exists only where the CPU has
                // the set (the module's doc), which is all the intrinsic needs.
                $m(unsafe { $le(self.0, b.0) })
            }
            #[inline(always)]
            fn min(self, b: $t) -> $t {
                // Either operand where one is NaN; a game holds none.
                // SAFETY: an intrinsic on registers only; a value of this type exists only where the CPU has
                // the set (the module's doc), which is all the intrinsic needs.
                $t(unsafe { $min(self.0, b.0) })
            }
            #[inline(always)]
            fn trunc(self) -> $t {
                // SAFETY: an intrinsic on registers only; a value of this type exists only where the CPU has
                // the set (the module's doc), which is all the intrinsic needs.
                $t(unsafe { $trunc(self.0) })
            }
            #[inline(always)]
            fn pick(mask: $m, yes: $t, no: $t) -> $t {
                let ($mask, $yes, $no) = (mask.0, yes.0, no.0);
                // SAFETY: an intrinsic on registers only; a value of this type exists only where the CPU has
                // the set (the module's doc), which is all the intrinsic needs.
                $t(unsafe { $pick })
            }
            #[inline(always)]
            fn bits(mask: $m) -> u32 {
                let $bm = mask.0;
                // SAFETY: an intrinsic on registers only; a value of this type exists only where the CPU has
                // the set (the module's doc), which is all the intrinsic needs.
                unsafe { $bits }
            }
            #[inline(always)]
            fn none() -> $m {
                // SAFETY: an intrinsic on registers only; a value of this type exists only where the CPU has
                // the set (the module's doc), which is all the intrinsic needs.
                $m(unsafe { $none })
            }
            #[inline(always)]
            fn store_f32(self, to: &mut [f32]) {
                let ($sf_to, $sf_v) = (to[..$lanes].as_mut_ptr(), self.0);
                // SAFETY: the pointer is to a slice cut to `$lanes` values just above, all the store
                // writes; the set is there (the module's doc).
                unsafe { $store_f32 }
            }
            #[inline(always)]
            fn store_u32(self, to: &mut [u32]) {
                let ($su_to, $su_v) = (to[..$lanes].as_mut_ptr(), self.0);
                // SAFETY: the pointer is to a slice cut to `$lanes` values just above, all the store
                // writes; the set is there (the module's doc).
                unsafe { $store_u32 }
            }
            #[inline(always)]
            fn store_rows_f32(a: $t, b: $t, c: $t, to: &mut [f32]) {
                let ($sr_to, $sr_a, $sr_b, $sr_c) = (to[..3 * $lanes].as_mut_ptr(), a.0, b.0, c.0);
                // SAFETY: the pointer is to a slice cut to `3 * $lanes` values just above, all the
                // stores write; the set is there (the module's doc).
                unsafe { $store_rows }
            }
        }

        /// [`Block::step`] at this width.
        ///
        /// # Safety
        /// The CPU must have the instruction set.
        #[target_feature(enable = $feature)]
        pub(in super::super) unsafe fn step(
            block: &mut Block,
            actions: &[Action],
            out: &mut Out,
            stack: usize,
            autoreset: Autoreset,
        ) {
            block.step::<$t>(actions, out, stack, autoreset);
        }
    };
}

#[cfg(target_arch = "x86_64")]
pub(super) mod avx2 {
    use std::arch::x86_64::*;
    use std::ops::{Add, BitAnd, BitOr, Not, Sub};

    use super::super::Autoreset;
    use super::super::block::{Block, Out};
    use crate::sim::Action;
    use crate::sim::lanes::Lanes;

    lanes! {
        /// Four `f64` lanes.
        F64x4(__m256d), Mask4(__m256d), 4 lanes, "avx2",
        add: _mm256_add_pd, sub: _mm256_sub_pd, min: _mm256_min_pd,
        and: _mm256_and_pd, or: _mm256_or_pd,
        not: |x| _mm256_xor_pd(x, _mm256_castsi256_pd(_mm256_set1_epi64x(-1))),
        splat: _mm256_set1_pd, load: _mm256_loadu_pd, store: _mm256_storeu_pd,
        below: _mm256_cmp_pd::<_CMP_LT_OQ>, at_most: _mm256_cmp_pd::<_CMP_LE_OQ>,
        trunc: _mm256_round_pd::<{ _MM_FROUND_TO_ZERO | _MM_FROUND_NO_EXC }>,
        pick: |mask, yes, no| _mm256_blendv_pd(no, yes, mask),
        bits: |m| _mm256_movemask_pd(m) as u32, none: _mm256_setzero_pd(),
        store_f32: |to, v| _mm_storeu_ps(to, _mm256_cvtpd_ps(v)),
        store_u32: |to, v| _mm_storeu_si128(to.cast(), _mm256_cvttpd_epi32(v)),
        store_rows_f32: |to, a, b, c| {
            let (a, b, c) = (_mm256_cvtpd_ps(a), _mm256_cvtpd_ps(b), _mm256_cvtpd_ps(c));
            // Rows a0 b0 c0 | a1 b1 c1 | a2 b2 c2 | a3 b3 c3 as three vectors of four.
            let ab = _mm_unpacklo_ps(a, b); // a0 b0 a1 b1
            let ca = _mm_shuffle_ps::<0b01_01_00_00>(c, a); // c0 c0 a1 a1
            let r0 = _mm_shuffle_ps::<0b10_00_01_00>(ab, ca); // a0 b0 c0 a1
            let bc = _mm_shuffle_ps::<0b01_01_01_01>(b, c); // b1 b1 c1 c1
            let ab2 = _mm_shuffle_ps::<0b10_10_10_10>(a, b); // a2 a2 b2 b2
            let r1 = _mm_shuffle_ps::<0b10_00_10_00>(bc, ab2); // b1 c1 a2 b2
            let ca3 = _mm_shuffle_ps::<0b11_11_10_10>(c, a); // c2 c2 a3 a3
            let bc3 = _mm_shuffle_ps::<0b11_11_11_11>(b, c); // b3 b3 c3 c3
            let r2 = _mm_shuffle_ps::<0b10_00_10_00>(ca3, bc3); // c2 a3 b3 c3
            _mm_storeu_ps(to, r0);
            _mm_storeu_ps(to.add(4), r1);
            _mm_storeu_ps(to.add(8), r2);
        }
    }
}

#[cfg(target_arch = "aarch64")]
pub(super) mod neon {
    use std::arch::aarch64::*;
    use std::ops::{Add, BitAnd, BitOr, Not, Sub};

    use super::super::Autoreset;
    use super::super::block::{Block, Out};
    use crate::sim::Action;
    use crate::sim::lanes::Lanes;

    lanes! {
        /// Two `f64` lanes.
        F64x2(float64x2_t), Mask2(uint64x2_t), 2 lanes, "neon",
        add: vaddq_f64, sub: vsubq_f64, min: vminq_f64,
        and: vandq_u64, or: vorrq_u64, not: |x| veorq_u64(x, vdupq_n_u64(u64::MAX)),
        splat: vdupq_n_f64, load: vld1q_f64, store: vst1q_f64,
        below: vcltq_f64, at_most: vcleq_f64, trunc: vrndq_f64,
        pick: |mask, yes, no| vbslq_f64(mask, yes, no),
        bits: |m| ((vgetq_lane_u64::<0>(m) & 1) | (vgetq_lane_u64::<1>(m) & 1) << 1) as u32,
        none: vdupq_n_u64(0),
        store_f32: |to, v| vst1_f32(to, vcvt_f32_f64(v)),
        store_u32: |to, v| vst1_u32(to, vmovn_u64(vcvtq_u64_f64(v))),
        store_rows_f32: |to, a, b, c| {
            vst3_f32(to, float32x2x3_t(vcvt_f32_f64(a), vcvt_f32_f64(b), vcvt_f32_f64(c)))
        }
    }
}
