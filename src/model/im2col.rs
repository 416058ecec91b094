//! A valid (unpadded) strided convolution and its gradients on host slices, one sample at a time:
//! the sample's im2col patches `[taps, pixels]` (in L2: 460 KB for the CNN's conv2), then one
//! `gemm` call each for the output, the weight gradient and the patch gradient, samples spread over
//! the cores with rayon. The output comes out in NCHW order with no transpose.
//!
//! Measured on the CNN's conv2 at batch 32 (`cargo run --release --example convprobe`): one big
//! `[n * pixels, taps]` patch matrix (15 MB) spent more time faulting in and copying its pages
//! than multiplying; per-sample patches stay in cache.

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

    /// Output pixels per sample.
    pub fn pixels(&self) -> usize {
        self.oh * self.ow
    }

    /// Taps per output pixel: `c * k * k`.
    pub fn taps(&self) -> usize {
        self.c * self.k * self.k
    }

    fn input_len(&self) -> usize {
        self.c * self.h * self.w
    }

    fn output_len(&self) -> usize {
        self.f * self.pixels()
    }

    /// Columns of one phase row: `ceil(w / stride)`.
    fn phase_w(&self) -> usize {
        self.w.div_ceil(self.stride)
    }

    /// One sample's scratch: its patches, then its input split by phase.
    fn scratch_len(&self) -> usize {
        self.taps() * self.pixels() + self.stride * self.c * self.h * self.phase_w()
    }
}

/// One sample's patches: `cols [taps, pixels]`, tap `(ch, ky, kx)` (the weight's order) by output
/// pixel (row-major). The input is first split by column phase ([`split_phases`]), so that every
/// patch row is a contiguous copy: strided reads straight from the input took a quarter of a CNN
/// train step (`perf record target/release/examples/trainstep flex 8 cnn`).
fn im2col(x: &[f32], g: &Geometry, cols: &mut [f32], phases: &mut [f32]) {
    split_phases(x, g, phases);
    for_each_tap_row(g, |tap, oy, at| {
        cols[tap * g.pixels() + oy * g.ow..][..g.ow].copy_from_slice(&phases[at..][..g.ow]);
    });
}

/// The adjoint of [`im2col`]: adds each patch entry into its input pixel (through the phases).
fn col2im(cols: &[f32], g: &Geometry, x: &mut [f32], phases: &mut [f32]) {
    phases.fill(0.0);
    for_each_tap_row(g, |tap, oy, at| {
        let src = &cols[tap * g.pixels() + oy * g.ow..][..g.ow];
        for (p, v) in phases[at..][..g.ow].iter_mut().zip(src) {
            *p += v;
        }
    });
    for_each_phase_row(g, |xrow, phase, prow| {
        for (d, v) in x[xrow..][..g.w - phase]
            .iter_mut()
            .step_by(g.stride)
            .zip(&phases[prow..])
        {
            *d += v;
        }
    });
}

/// `phases [stride, c, h, phase_w]`: `phases[p][ch][y][j] = x[ch][y][p + stride * j]` (zero past
/// the row's end), so that the pixels under a tap's row of outputs are consecutive.
fn split_phases(x: &[f32], g: &Geometry, phases: &mut [f32]) {
    for_each_phase_row(g, |xrow, phase, prow| {
        let (row, out) = (
            &x[xrow..][..g.w - phase],
            &mut phases[prow..][..g.phase_w()],
        );
        let mut taken = 0;
        for (o, v) in out.iter_mut().zip(row.iter().step_by(g.stride)) {
            *o = *v;
            taken += 1;
        }
        out[taken..].fill(0.0);
    });
}

/// `visit(at, phase, phase_row)` for every input row and column phase: `at` is the offset of the
/// row's first pixel of that phase in `x`, `phase_row` the offset of its phase row.
#[inline(always)]
fn for_each_phase_row(g: &Geometry, mut visit: impl FnMut(usize, usize, usize)) {
    for phase in 0..g.stride {
        for row in 0..g.c * g.h {
            visit(
                row * g.w + phase,
                phase,
                (phase * g.c * g.h + row) * g.phase_w(),
            );
        }
    }
}

/// `visit(tap, oy, at)` for every tap and output row: `at` is the offset in the phases of the
/// `ow` pixels under that tap along output row `oy`.
#[inline(always)]
fn for_each_tap_row(g: &Geometry, mut visit: impl FnMut(usize, usize, usize)) {
    for ch in 0..g.c {
        for ky in 0..g.k {
            for kx in 0..g.k {
                let tap = (ch * g.k + ky) * g.k + kx;
                let (phase, j) = (kx % g.stride, kx / g.stride);
                for oy in 0..g.oh {
                    let row = ch * g.h + g.stride * oy + ky;
                    visit(tap, oy, (phase * g.c * g.h + row) * g.phase_w() + j);
                }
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
    // Safety: the asserts above keep every element the strides reach inside its slice, and `out`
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

/// One sample's scratch (patches, phases), reused by each rayon thread.
fn with_scratch<R>(g: &Geometry, f: impl FnOnce(&mut [f32], &mut [f32]) -> R) -> R {
    thread_local! {
        static SCRATCH: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
    }
    SCRATCH.with_borrow_mut(|v| {
        v.resize(g.scratch_len(), 0.0);
        let (cols, phases) = v.split_at_mut(g.taps() * g.pixels());
        f(cols, phases)
    })
}

/// Whether samples go to rayon's threads: not for a batch of one (acting), where handing work
/// to a pool thread and waking it costs more than the whole convolution on this thread.
fn parallel(g: &Geometry) -> bool {
    g.n > 1
}

/// The output `[n, f, oh, ow]` of `x [n, c, h, w]`, `weight [f, c, k, k]`, `bias [f]`.
pub fn forward(x: &[f32], weight: &[f32], bias: &[f32], g: &Geometry) -> Vec<f32> {
    let (p, taps) = (g.pixels(), g.taps());
    let mut out = vec![0f32; g.n * g.output_len()];
    let sample = |(y, x): (&mut [f32], &[f32])| {
        with_scratch(g, |cols, phases| {
            im2col(x, g, cols, phases);
            // y [f, P] = weight [f, taps] x cols [taps, P]
            gemm(
                g.f,
                taps,
                p,
                Mat::rows(weight, taps),
                Mat::rows(cols, p),
                y,
                false,
            );
        });
        for (row, b) in y.chunks_mut(p).zip(bias) {
            row.iter_mut().for_each(|v| *v += b);
        }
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

/// The gradients given `dy [n, f, oh, ow]`: (input, weight, bias); the input's only when asked for.
pub fn backward(
    x: &[f32],
    weight: &[f32],
    dy: &[f32],
    g: &Geometry,
    input_grad: bool,
) -> (Option<Vec<f32>>, Vec<f32>, Vec<f32>) {
    let (p, taps) = (g.pixels(), g.taps());
    let mut dx = vec![0f32; if input_grad { g.n * g.input_len() } else { 0 }];
    let per_sample = |dy: &[f32], x: &[f32], dx: Option<&mut [f32]>, dw: &mut Vec<f32>| {
        with_scratch(g, |cols, phases| {
            im2col(x, g, cols, phases);
            // dW [f, taps] += dy [f, P] x cols^T [P, taps]
            let (d, c) = (Mat::rows(dy, p), Mat::transposed(cols, p));
            gemm(g.f, p, taps, d, c, dw, true);
            if let Some(dx) = dx {
                // dcols [taps, P] = weight^T [taps, f] x dy [f, P], added back into the pixels
                let (w, d) = (Mat::transposed(weight, taps), Mat::rows(dy, p));
                gemm(taps, g.f, p, w, d, cols, false);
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

/// Samples per weight-gradient partial sum.
const GROUP: usize = 4;

fn add(mut a: Vec<f32>, b: Vec<f32>) -> Vec<f32> {
    a.iter_mut().zip(&b).for_each(|(a, b)| *a += b);
    a
}

#[cfg(test)]
mod tests {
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

    fn values(len: usize, seed: usize) -> Vec<f32> {
        (0..len)
            .map(|i| (((i + seed) * 7919) % 1000) as f32 / 1000.0 - 0.5)
            .collect()
    }

    #[test]
    fn the_gemm_convolution_equals_the_direct_one() {
        for (n, c, h, w, f, k, stride) in [
            (1, 2, 80, 80, 16, 5, 2),
            (3, 16, 38, 38, 32, 5, 2),
            (2, 3, 9, 7, 4, 3, 1),
        ] {
            let g = Geometry::new([n, c, h, w], [f, c, k, k], stride);
            let (x, wt, b) = (
                values(n * c * h * w, 1),
                values(f * c * k * k, 2),
                values(f, 3),
            );
            let want = direct(&x, &wt, &b, &g);
            let got = forward(&x, &wt, &b, &g);
            assert_eq!(got.len(), want.len());
            for (a, b) in got.iter().zip(&want) {
                assert!((a - b).abs() < 1e-4, "{a} vs {b} in {g:?}");
            }
        }
    }
}
