//! The host convolution's layout ([`Geometry`], the phase planes) and its portable path: a valid
//! (unpadded) strided convolution and its gradients on host slices, one sample at a time:
//! the sample's im2col patches `[taps, oh * phase_w]` (in L2: 517 KB for the CNN's conv2), each
//! patch row one contiguous copy out of the input's phase planes (see "The layout" below), then
//! one `gemm` call each for the output, the weight gradient and the patch gradient, samples spread
//! over the cores with rayon. The output comes out in NCHW order with no transpose.
//!
//! Why per sample: one big `[n * pixels, taps]` patch matrix (15 MB for conv2 at batch 32)
//! spends more time faulting in and copying its pages than multiplying, and per-sample patches
//! stay in cache (`cargo run --release --example convprobe`; `docs/speed.md`). Where the CPU has
//! AVX-512F, AVX2 + FMA or NEON ([`crate::platform::simd`]), [`super::direct`]'s kernels replace the
//! patches and `gemm` calls.

use rayon::prelude::*;

/// The geometry of one convolution: input `[n, c, h, w]`, weight `[f, c, k, k]`, stride.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Geometry {
    pub n: usize,
    pub c: usize,
    pub h: usize,
    pub w: usize,
    pub f: usize,
    pub k: usize,
    pub stride: usize,
    pub oh: usize,
    pub ow: usize,
}

impl Geometry {
    /// The geometry of `x` convolved with `weight`; panics on shapes that do not fit (the callers
    /// are the CNN's own layers).
    pub fn new(x: [usize; 4], weight: [usize; 4], stride: usize) -> Geometry {
        let [n, c, h, w] = x;
        let [f, wc, k, k2] = weight;
        assert!(
            wc == c && k == k2 && h >= k && w >= k && stride > 0,
            "convolution: input {x:?} and weight {weight:?} (stride {stride}) do not fit"
        );
        Geometry {
            n,
            c,
            h,
            w,
            f,
            k,
            stride,
            oh: (h - k) / stride + 1,
            ow: (w - k) / stride + 1,
        }
    }

    /// The geometry of a layer of `weight [f, c, k, k]` and `stride` applied to this one's output.
    pub fn then(&self, weight: [usize; 4], stride: usize) -> Geometry {
        Geometry::new([self.n, self.f, self.oh, self.ow], weight, stride)
    }

    /// Output pixels per sample.
    pub fn pixels(&self) -> usize {
        self.oh * self.ow
    }

    /// Taps per output pixel: `c * k * k`.
    pub fn taps(&self) -> usize {
        self.c * self.k * self.k
    }

    pub(super) fn input_len(&self) -> usize {
        self.c * self.h * self.w
    }

    pub(super) fn output_len(&self) -> usize {
        self.f * self.pixels()
    }

    /// Columns of a phase plane: `ceil(w / stride)`.
    pub(super) fn phase_w(&self) -> usize {
        self.w.div_ceil(self.stride)
    }

    /// Rows of a phase plane: the input's rows of that phase, plus room for the last tap's
    /// contiguous read past them (zeros).
    pub(super) fn phase_h(&self) -> usize {
        self.h
            .div_ceil(self.stride)
            .max((self.k - 1) / self.stride + self.oh + 1)
    }

    /// One phase plane's length.
    pub(super) fn plane_len(&self) -> usize {
        self.phase_h() * self.phase_w()
    }

    /// Output pixels per sample on the wide grid: `oh` rows of `phase_w` (`>= ow`) columns.
    pub(super) fn wide(&self) -> usize {
        self.oh * self.phase_w()
    }

    /// All of one sample's phase planes.
    pub(super) fn planes_len(&self) -> usize {
        self.stride * self.stride * self.c * self.plane_len()
    }

    /// One sample's scratch: its patches `[taps, wide]`, its phase planes, a wide output.
    fn scratch_len(&self) -> usize {
        (self.taps() + self.f) * self.wide() + self.planes_len()
    }

    /// Offset of phase plane `(py, px, ch)`.
    pub(super) fn plane(&self, py: usize, px: usize, ch: usize) -> usize {
        ((py * self.stride + px) * self.c + ch) * self.plane_len()
    }
}

// The layout. The input is split into `stride^2` phase planes per channel,
// `plane(py, px, ch)[yy][xx] = x[ch][py + stride * yy][px + stride * xx]`, each `phase_w` wide.
// Tap `(ch, ky, kx)` over output pixel `(oy, ox)` then reads plane `(ky % s, kx % s, ch)` at
// `(ky / s + oy, kx / s + ox)`: for all `oy` at once, `oh * phase_w` consecutive floats from
// `(ky / s) * phase_w + kx / s`. So each patch row is one contiguous copy (conv2: 323 floats),
// not `oh` copies of `ow` (17), which cost a memcpy call each: im2col and its memcpy calls were
// a fifth of a CNN train step (`perf record target/release/examples/trainstep flex 8 cnn`).
// The price: outputs are computed on a wide grid of `phase_w >= ow` columns (conv2: 19 for 17,
// 12% more multiply-adds), whose extra columns are dropped; in the backward pass they carry zero
// gradients, so the patch gradient adds nothing through them.

/// One sample's patches `cols [taps, wide]`, tap `(ch, ky, kx)` (the weight's order) by wide
/// output pixel.
fn im2col(x: &[f32], g: &Geometry, cols: &mut [f32], phases: &mut [f32]) {
    split_phases(x, g, phases);
    let wide = g.wide();
    for_each_tap(g, |tap, at| {
        cols[tap * wide..][..wide].copy_from_slice(&phases[at..][..wide]);
    });
}

/// The adjoint of [`im2col`]: adds each patch entry into its input pixel (through the phases).
fn col2im(cols: &[f32], g: &Geometry, x: &mut [f32], phases: &mut [f32]) {
    phases.fill(0.0);
    let wide = g.wide();
    for_each_tap(g, |tap, at| {
        for (p, v) in phases[at..][..wide]
            .iter_mut()
            .zip(&cols[tap * wide..][..wide])
        {
            *p += v;
        }
    });
    unsplit_phases(phases, g, x);
}

/// The adjoint of [`split_phases`]: adds each phase-plane pixel into its input pixel.
pub(super) fn unsplit_phases(phases: &[f32], g: &Geometry, x: &mut [f32]) {
    for_each_phase_row(g, |row, at| {
        for (d, v) in x[row].iter_mut().step_by(g.stride).zip(&phases[at..]) {
            *d += v;
        }
    });
}

/// Fills the phase planes from `x` (zeros wherever no input pixel falls).
pub(super) fn split_phases(x: &[f32], g: &Geometry, phases: &mut [f32]) {
    phases.fill(0.0);
    for_each_phase_row(g, |row, at| {
        for (o, v) in phases[at..].iter_mut().zip(x[row].iter().step_by(g.stride)) {
            *o = *v;
        }
    });
}

/// `visit(row, at)` for every input row of every phase plane: the pixels of `x[row]` stepped by
/// the stride (`row` starts at the column phase and ends with the input row) are the plane row
/// at `phases[at..]`.
#[inline(always)]
fn for_each_phase_row(g: &Geometry, mut visit: impl FnMut(std::ops::Range<usize>, usize)) {
    for py in 0..g.stride {
        for px in 0..g.stride.min(g.w) {
            for ch in 0..g.c {
                for (yy, y) in (py..g.h).step_by(g.stride).enumerate() {
                    let row = (ch * g.h + y) * g.w;
                    visit(row + px..row + g.w, g.plane(py, px, ch) + yy * g.phase_w());
                }
            }
        }
    }
}

/// `visit(tap, at)` for every tap: `at` is the offset in the phases of its `wide` pixels.
#[inline(always)]
pub(super) fn for_each_tap(g: &Geometry, mut visit: impl FnMut(usize, usize)) {
    let s = g.stride;
    for ch in 0..g.c {
        for ky in 0..g.k {
            for kx in 0..g.k {
                let tap = (ch * g.k + ky) * g.k + kx;
                visit(
                    tap,
                    g.plane(ky % s, kx % s, ch) + (ky / s) * g.phase_w() + kx / s,
                );
            }
        }
    }
}

/// A matrix operand of [`gemm`]: `data` read with these strides.
#[derive(Clone, Copy)]
struct Mat<'a> {
    data: &'a [f32],
    row_stride: usize,
    col_stride: usize,
}

impl<'a> Mat<'a> {
    /// `data` as a row-major matrix of `cols` columns.
    fn rows(data: &'a [f32], cols: usize) -> Self {
        Mat {
            data,
            row_stride: cols,
            col_stride: 1,
        }
    }

    /// The transpose of `data` taken as a row-major matrix of `cols` columns.
    fn transposed(data: &'a [f32], cols: usize) -> Self {
        Mat {
            data,
            row_stride: 1,
            col_stride: cols,
        }
    }
}

/// `out [m, n]` (row-major) `= a [m, k] x b [k, n]`, or `+=` when `accumulate`, on this thread
/// (the `gemm` crate, which flex also uses; the callers spread samples over the cores).
fn gemm(m: usize, k: usize, n: usize, a: Mat, b: Mat, out: &mut [f32], accumulate: bool) {
    let last = |x: Mat, r: usize, c: usize| (r - 1) * x.row_stride + (c - 1) * x.col_stride;
    assert!(
        m > 0 && k > 0 && n > 0 && out.len() == m * n,
        "gemm: empty or mis-sized output"
    );
    assert!(
        last(a, m, k) < a.data.len() && last(b, k, n) < b.data.len(),
        "gemm: an operand is smaller than its shape"
    );
    // SAFETY: the asserts above keep every element the strides reach inside its slice, and `out`
    // is exactly m x n, row-major, borrowed mutably.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            out.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            a.data.as_ptr(),
            a.col_stride as isize,
            a.row_stride as isize,
            b.data.as_ptr(),
            b.col_stride as isize,
            b.row_stride as isize,
            if accumulate { 1.0 } else { 0.0 },
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// One sample's scratch (patches, phases, a wide output), reused by each rayon thread.
fn with_scratch<R>(g: &Geometry, f: impl FnOnce(&mut [f32], &mut [f32], &mut [f32]) -> R) -> R {
    thread_local! {
        static SCRATCH: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
    }
    SCRATCH.with_borrow_mut(|v| {
        v.resize(g.scratch_len(), 0.0);
        let (cols, rest) = v.split_at_mut(g.taps() * g.wide());
        let (wide, phases) = rest.split_at_mut(g.f * g.wide());
        f(cols, phases, wide)
    })
}

/// Whether samples go to rayon's threads: not for a batch of one (acting), where handing work
/// to a pool thread and waking it costs more than the whole convolution on this thread.
pub(super) fn parallel(g: &Geometry) -> bool {
    g.n > 1
}

/// [`super::host::forward`] as im2col + `gemm`.
pub fn forward_gemm(x: &[f32], weight: &[f32], bias: &[f32], g: &Geometry, relu: bool) -> Vec<f32> {
    let taps = g.taps();
    let mut out = vec![0f32; g.n * g.output_len()];
    each_sample(g, &mut out, g.output_len(), x, |y, x| {
        with_scratch(g, |cols, phases, wide| {
            im2col(x, g, cols, phases);
            // wide [f, W] = weight [f, taps] x cols [taps, W]
            let w = g.wide();
            gemm(
                g.f,
                taps,
                w,
                Mat::rows(weight, taps),
                Mat::rows(cols, w),
                wide,
                false,
            );
            narrow(wide, g.wide(), g, y, bias, relu);
        });
    });
    out
}

/// `f(y, x)` for each sample's output chunk (`out_len` floats) and input chunk, on rayon's
/// threads when `g` is [`parallel`].
pub(super) fn each_sample(
    g: &Geometry,
    out: &mut [f32],
    out_len: usize,
    x: &[f32],
    f: impl Fn(&mut [f32], &[f32]) + Sync,
) {
    let pairs = |(y, x): (&mut [f32], &[f32])| f(y, x);
    if parallel(g) {
        out.par_chunks_mut(out_len)
            .zip(x.par_chunks(g.input_len()))
            .for_each(pairs);
    } else {
        out.chunks_mut(out_len)
            .zip(x.chunks(g.input_len()))
            .for_each(pairs);
    }
}

/// [`super::host::backward`] as im2col + `gemm`.
pub fn backward_gemm(
    x: &[f32],
    weight: &[f32],
    dy: &[f32],
    y: Option<&[f32]>,
    g: &Geometry,
    input_grad: bool,
) -> (Option<Vec<f32>>, Vec<f32>, Vec<f32>) {
    let masked: Vec<f32>;
    let dy = match y {
        Some(y) => {
            masked = dy
                .iter()
                .zip(y)
                .map(|(d, y)| if *y > 0.0 { *d } else { 0.0 })
                .collect();
            &masked[..]
        }
        None => dy,
    };
    let (p, taps) = (g.pixels(), g.taps());
    let mut dx = vec![0f32; if input_grad { g.n * g.input_len() } else { 0 }];
    let per_sample = |dy: &[f32], x: &[f32], dx: Option<&mut [f32]>, dw: &mut Vec<f32>| {
        with_scratch(g, |cols, phases, dy_wide| {
            im2col(x, g, cols, phases);
            widen(dy, g, dy_wide);
            // dW [f, taps] += dy [f, W] x cols^T [W, taps]
            let w = g.wide();
            let (d, c) = (Mat::rows(dy_wide, w), Mat::transposed(cols, w));
            gemm(g.f, w, taps, d, c, dw, true);
            if let Some(dx) = dx {
                // dcols [taps, W] = weight^T [taps, f] x dy [f, W], added back into the pixels
                let (wt, d) = (Mat::transposed(weight, taps), Mat::rows(dy_wide, w));
                gemm(taps, g.f, w, wt, d, cols, false);
                col2im(cols, g, dx, phases);
            }
        });
    };
    // Weight gradients are summed per fixed group of samples, then the groups in order: the same
    // sums whatever rayon's scheduling, so runs repeat bit for bit.
    let group = GROUP.min(g.n);
    let partial = |dy: &[f32], x: &[f32], mut dx: Option<&mut [f32]>| {
        let mut dw = vec![0f32; g.f * taps];
        for (i, (dy, x)) in dy
            .chunks(g.output_len())
            .zip(x.chunks(g.input_len()))
            .enumerate()
        {
            let dx = dx
                .as_deref_mut()
                .map(|d| &mut d[i * g.input_len()..(i + 1) * g.input_len()]);
            per_sample(dy, x, dx, &mut dw);
        }
        dw
    };
    let groups = dy
        .par_chunks(group * g.output_len())
        .zip(x.par_chunks(group * g.input_len()));
    let partials: Vec<Vec<f32>> = if !parallel(g) {
        vec![partial(dy, x, input_grad.then_some(&mut dx[..]))]
    } else if input_grad {
        groups
            .zip(dx.par_chunks_mut(group * g.input_len()))
            .map(|((dy, x), dx)| partial(dy, x, Some(dx)))
            .collect()
    } else {
        groups.map(|(dy, x)| partial(dy, x, None)).collect()
    };
    let dweight = partials
        .into_iter()
        .reduce(add)
        .expect("a batch of at least one");
    let dbias = (0..g.f)
        .map(|fi| {
            dy.chunks(g.output_len())
                .map(|s| s[fi * p..(fi + 1) * p].iter().sum::<f32>())
                .sum()
        })
        .collect();
    (input_grad.then_some(dx), dweight, dbias)
}

/// `y [f, oh, ow]` = the first `ow` columns of each output row of `wide` (filter `fi`'s rows
/// start at `fi * row_len`, `phase_w` apart), plus the bias, through a ReLU when `relu`.
#[inline(always)]
pub(super) fn narrow(
    wide: &[f32],
    row_len: usize,
    g: &Geometry,
    y: &mut [f32],
    bias: &[f32],
    relu: bool,
) {
    for (fi, b) in bias.iter().enumerate() {
        for oy in 0..g.oh {
            let src = &wide[fi * row_len + oy * g.phase_w()..][..g.ow];
            let dst = &mut y[(fi * g.oh + oy) * g.ow..][..g.ow];
            if relu {
                dst.iter_mut()
                    .zip(src)
                    .for_each(|(d, v)| *d = (v + b).max(0.0));
            } else {
                dst.iter_mut().zip(src).for_each(|(d, v)| *d = v + b);
            }
        }
    }
}

/// `wide [f, oh, phase_w]` = `dy [f, oh, ow]` with zeros in the extra columns.
fn widen(dy: &[f32], g: &Geometry, wide: &mut [f32]) {
    wide.fill(0.0);
    for fi in 0..g.f {
        for oy in 0..g.oh {
            let src = &dy[(fi * g.oh + oy) * g.ow..][..g.ow];
            let dst = &mut wide[fi * g.wide() + oy * g.phase_w()..][..g.ow];
            dst.iter_mut().zip(src).for_each(|(d, v)| *d = *v);
        }
    }
}

/// Samples per weight-gradient partial sum.
pub(super) const GROUP: usize = 4;

pub(super) fn add(mut a: Vec<f32>, b: Vec<f32>) -> Vec<f32> {
    a.iter_mut().zip(&b).for_each(|(a, b)| *a += b);
    a
}

/// Test data shared by the host convolution's unit tests.
#[cfg(test)]
pub(super) mod test_data {
    /// `len` values in [-0.5, 0.5), a fixed pattern shifted by `seed`.
    pub fn values(len: usize, seed: usize) -> Vec<f32> {
        (0..len)
            .map(|i| (((i + seed) * 7919) % 1000) as f32 / 1000.0 - 0.5)
            .collect()
    }

    /// `got` equals `want` within 1e-4, relative to `want`'s largest magnitude.
    pub fn close(got: &[f32], want: &[f32], what: &str) {
        assert_eq!(got.len(), want.len(), "{what}");
        let scale = want.iter().fold(0f32, |m, w| m.max(w.abs()));
        for (i, (a, b)) in got.iter().zip(want).enumerate() {
            assert!(
                (a - b).abs() <= 1e-4 * (1.0 + scale),
                "{what}[{i}]: {a} vs {b}"
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::test_data::values;
    use super::*;

    /// A direct convolution, the definition.
    fn direct(x: &[f32], weight: &[f32], bias: &[f32], g: &Geometry) -> Vec<f32> {
        let mut y = vec![0f32; g.n * g.output_len()];
        for s in 0..g.n {
            for fi in 0..g.f {
                for oy in 0..g.oh {
                    for ox in 0..g.ow {
                        let mut v = bias[fi];
                        for ch in 0..g.c {
                            for ky in 0..g.k {
                                for kx in 0..g.k {
                                    let xi = ((s * g.c + ch) * g.h + g.stride * oy + ky) * g.w
                                        + g.stride * ox
                                        + kx;
                                    let wi = ((fi * g.c + ch) * g.k + ky) * g.k + kx;
                                    v += x[xi] * weight[wi];
                                }
                            }
                        }
                        y[((s * g.f + fi) * g.oh + oy) * g.ow + ox] = v;
                    }
                }
            }
        }
        y
    }

    #[test]
    fn the_host_convolutions_equal_the_definition() {
        for (n, c, h, w, f, k, stride) in [
            (1, 2, 80, 80, 16, 5, 2),
            (3, 16, 38, 38, 32, 5, 2),
            (2, 3, 9, 7, 4, 3, 1),
            (2, 3, 9, 7, 16, 3, 2),
        ] {
            let g = Geometry::new([n, c, h, w], [f, c, k, k], stride);
            let (x, wt, b) = (
                values(n * c * h * w, 1),
                values(f * c * k * k, 2),
                values(f, 3),
            );
            let want = direct(&x, &wt, &b, &g);
            // What runs here (the direct kernels at this CPU's SIMD level), and the gemm path.
            for got in [
                super::super::host::forward(&x, &wt, &b, &g, false),
                forward_gemm(&x, &wt, &b, &g, false),
            ] {
                assert_eq!(got.len(), want.len());
                for (a, b) in got.iter().zip(&want) {
                    assert!((a - b).abs() < 1e-4, "{a} vs {b} in {g:?}");
                }
            }
        }
    }
}
