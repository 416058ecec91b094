//! The number type the physics is written over: one game's `f64`, or several games' values side
//! by side in a SIMD register (`vec_env`'s structure-of-arrays batches).
//!
//! [`super::physics`] writes each frame once, as straight-line arithmetic on [`Lanes`] values
//! with [`Lanes::pick`] for its branches, so the same code steps a single [`super::Game`] and,
//! monomorphized over a vector type, four games per instruction. Only additions, subtractions,
//! minimums, truncations and comparisons are used, so every lane computes exactly what the
//! scalar code computes (IEEE-754 operations are exact per lane whatever the vector width).

use std::ops::{Add, BitAnd, BitOr, Not, Sub};

/// `LANES` values of `f64`, with comparisons that give a [`Lanes::Mask`] (one flag per lane).
pub trait Lanes: Copy + Add<Output = Self> + Sub<Output = Self> {
    /// One flag per lane.
    type Mask: Copy
        + BitAnd<Output = Self::Mask>
        + BitOr<Output = Self::Mask>
        + Not<Output = Self::Mask>;

    /// Values per vector.
    const LANES: usize;

    /// Every lane `x`.
    fn splat(x: f64) -> Self;
    /// The first `LANES` values of `from`.
    fn load(from: &[f64]) -> Self;
    /// Writes the lanes into the first `LANES` values of `to`.
    fn store(self, to: &mut [f64]);
    /// Per lane `self < b`.
    fn below(self, b: Self) -> Self::Mask;
    /// Per lane `self <= b`.
    fn at_most(self, b: Self) -> Self::Mask;
    /// Per lane the smaller (`f64::min` for numbers).
    fn min(self, b: Self) -> Self;
    /// Per lane rounded toward zero: `x as i32` for the values a game holds (|x| < 2^31).
    fn trunc(self) -> Self;
    /// Per lane `if mask { yes } else { no }`.
    fn pick(mask: Self::Mask, yes: Self, no: Self) -> Self;
    /// The mask's lanes as bits, lane 0 the lowest.
    fn bits(mask: Self::Mask) -> u32;
    /// Every lane false.
    fn none() -> Self::Mask;
    /// Writes the lanes as `f32` into the first `LANES` values of `to`.
    fn store_f32(self, to: &mut [f32]);
    /// Writes the lanes, rounded toward zero, as `u32` into the first `LANES` values of `to`
    /// (each lane in `0..2^31`).
    fn store_u32(self, to: &mut [u32]);
    /// Writes `a`, `b` and `c` as `f32`, interleaved (`a0 b0 c0 a1 b1 c1 ...`), into the first
    /// `3 * LANES` values of `to`: rows of three values, one row per lane.
    fn store_rows_f32(a: Self, b: Self, c: Self, to: &mut [f32]);

    /// Per lane `self > b`.
    #[inline(always)]
    fn above(self, b: Self) -> Self::Mask {
        b.below(self)
    }

    /// Per lane `self >= b`.
    #[inline(always)]
    fn at_least(self, b: Self) -> Self::Mask {
        b.at_most(self)
    }
}

/// One game: the plain `f64` and `bool` the physics was first written in.
impl Lanes for f64 {
    type Mask = bool;
    const LANES: usize = 1;

    #[inline(always)]
    fn splat(x: f64) -> f64 {
        x
    }
    #[inline(always)]
    fn load(from: &[f64]) -> f64 {
        from[0]
    }
    #[inline(always)]
    fn store(self, to: &mut [f64]) {
        to[0] = self;
    }
    #[inline(always)]
    fn below(self, b: f64) -> bool {
        self < b
    }
    #[inline(always)]
    fn at_most(self, b: f64) -> bool {
        self <= b
    }
    #[inline(always)]
    fn min(self, b: f64) -> f64 {
        f64::min(self, b)
    }
    #[inline(always)]
    fn trunc(self) -> f64 {
        // Not `f64::trunc`: without SSE4.1 that is a call into libm.
        f64::from(self as i32)
    }
    #[inline(always)]
    fn pick(mask: bool, yes: f64, no: f64) -> f64 {
        if mask { yes } else { no }
    }
    #[inline(always)]
    fn bits(mask: bool) -> u32 {
        u32::from(mask)
    }
    #[inline(always)]
    fn none() -> bool {
        false
    }
    #[inline(always)]
    fn store_f32(self, to: &mut [f32]) {
        to[0] = self as f32;
    }
    #[inline(always)]
    fn store_u32(self, to: &mut [u32]) {
        to[0] = self as u32;
    }
    #[inline(always)]
    fn store_rows_f32(a: f64, b: f64, c: f64, to: &mut [f32]) {
        to[..3].copy_from_slice(&[a as f32, b as f32, c as f32]);
    }
}
