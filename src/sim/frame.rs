//! 80 x 80 grayscale frames of the play area, rendered directly at 80 x 80.
//!
//! The frame shows the play area of the full picture (x 0..288, y 0..404: the ground cropped),
//! with no background: only the pipes and the bird, with exactly the pixel geometry of
//! [`super::picture`] (pipes at their drawn left edge, the bird sprite at its drawn top-left).
//! Each frame pixel is the area average of the 3.6 x 5.05 screen pixels it covers, so sub-pixel
//! positions survive the downscale: pipes are drawn at [`PIPE_LEVEL`] times their coverage and
//! the bird at [`BIRD_LEVEL`] times its (the brighter one wins where both are present).
//! Rendering is separable (a row coverage times a column coverage per rectangle), so a frame
//! costs a clear plus a few thousand multiply-adds, never a 288 x 404 picture.

use std::sync::OnceLock;

use super::physics::{BASE_ROW, BIRD_X, Game, SCREEN_WIDTH};
use super::sprites::{BIRD_H, BIRD_W, PIPE_BODY_COLS, PIPE_CAP_ROWS, bird_opaque};

/// Frame side, px.
pub const FRAME_SIDE: usize = 80;
/// Bytes in one frame (row-major, `[row][col]`).
pub const FRAME_LEN: usize = FRAME_SIDE * FRAME_SIDE;
/// Screen pixels per frame column (288 / 80).
pub const CELL_W: f32 = SCREEN_WIDTH as f32 / FRAME_SIDE as f32;
/// Screen pixels per frame row (404 / 80).
pub const CELL_H: f32 = BASE_ROW as f32 / FRAME_SIDE as f32;
/// Gray level of a fully covered pipe pixel.
pub const PIPE_LEVEL: f32 = 160.0;
/// Gray level of a fully covered bird pixel.
pub const BIRD_LEVEL: f32 = 255.0;

/// Fraction of frame cell `i` (of width `cell`) covered by the screen span `[a, b)`.
#[inline]
fn cell_overlap(a: f32, b: f32, i: usize, cell: f32) -> f32 {
    let lo = i as f32 * cell;
    let hi = lo + cell;
    (b.min(hi) - a.max(lo)).max(0.0) / cell
}

/// The frame cells touched by the screen span `[a, b)`, clipped to the frame.
#[inline]
fn cell_range(a: f32, b: f32, cell: f32) -> std::ops::Range<usize> {
    let lo = (a / cell).floor().max(0.0) as usize;
    let hi = ((b / cell).ceil().max(0.0) as usize).min(FRAME_SIDE);
    lo.min(hi)..hi
}

/// Adds the row coverage of the screen rows `[a, b)` (clipped to the play area) into `rows`.
#[inline]
fn add_rows(rows: &mut [f32; FRAME_SIDE], a: i32, b: i32) {
    let (a, b) = (a.max(0) as f32, b.min(BASE_ROW as i32) as f32);
    if a >= b {
        return;
    }
    for r in cell_range(a, b, CELL_H) {
        rows[r] += cell_overlap(a, b, r, CELL_H);
    }
}

/// Column coverage of the bird sprite: for each mask frame and sprite row, the share of each
/// frame column (relative to `BIRD_COL0`) that the row's opaque pixels cover. The bird's x never
/// changes, so this is computed once.
struct BirdColumns {
    cols: [[[f32; BIRD_COLS]; BIRD_H]; 3],
}

const BIRD_COL0: usize = (BIRD_X as f32 / CELL_W) as usize;
const BIRD_COLS: usize = 11;

fn bird_columns() -> &'static BirdColumns {
    static TABLE: OnceLock<BirdColumns> = OnceLock::new();
    TABLE.get_or_init(|| {
        let mut cols = [[[0.0; BIRD_COLS]; BIRD_H]; 3];
        for (f, frame) in cols.iter_mut().enumerate() {
            for (i, row) in frame.iter_mut().enumerate() {
                for j in (0..BIRD_W).filter(|&j| bird_opaque(f, i, j)) {
                    let x = BIRD_X as f32 + j as f32;
                    for c in cell_range(x, x + 1.0, CELL_W) {
                        row[c - BIRD_COL0] += cell_overlap(x, x + 1.0, c, CELL_W);
                    }
                }
            }
        }
        BirdColumns { cols }
    })
}

/// Renders the game's play area into `out` (`FRAME_LEN` bytes, row-major).
///
/// # Panics
/// If `out` is not `FRAME_LEN` long.
pub fn render_frame(game: &Game, out: &mut [u8]) {
    assert_eq!(out.len(), FRAME_LEN, "a frame is {FRAME_LEN} bytes");
    out.fill(0);
    for p in &game.pipes {
        draw_pipe(game, p.x, p.gap, out);
    }
    draw_bird(game, out);
}

fn draw_pipe(game: &Game, x: f64, gap: f64, out: &mut [u8]) {
    let left = game.physics.pipe_left_px(x);
    if left >= SCREEN_WIDTH as i32 || left + 52 <= 0 {
        return;
    }
    let gap = gap as i32;
    let mut body_rows = [0.0f32; FRAME_SIDE];
    let mut cap_rows = [0.0f32; FRAME_SIDE];
    add_rows(&mut body_rows, 0, gap - PIPE_CAP_ROWS);
    add_rows(&mut cap_rows, gap - PIPE_CAP_ROWS, gap);
    add_rows(&mut cap_rows, gap + 100, gap + 100 + PIPE_CAP_ROWS);
    add_rows(&mut body_rows, gap + 100 + PIPE_CAP_ROWS, BASE_ROW as i32);

    let (cap_a, cap_b) = (
        left.max(0) as f32,
        (left + 52).min(SCREEN_WIDTH as i32) as f32,
    );
    let span = cell_range(cap_a, cap_b, CELL_W);
    let (body_a, body_b) = (
        (left + PIPE_BODY_COLS.0).max(0) as f32,
        (left + PIPE_BODY_COLS.1).min(SCREEN_WIDTH as i32) as f32,
    );
    let mut cap_cols = [0.0f32; FRAME_SIDE];
    let mut body_cols = [0.0f32; FRAME_SIDE];
    for c in span.clone() {
        cap_cols[c] = cell_overlap(cap_a, cap_b, c, CELL_W) * PIPE_LEVEL;
        body_cols[c] = cell_overlap(body_a, body_b, c, CELL_W) * PIPE_LEVEL;
    }
    // Most rows repeat the one above (the same coverage of body and cap): copy those.
    let mut last: Option<(f32, f32, usize)> = None;
    for r in 0..FRAME_SIDE {
        let (br, cr) = (body_rows[r], cap_rows[r]);
        if br == 0.0 && cr == 0.0 {
            continue;
        }
        if let Some((b, c, from)) = last
            && (b, c) == (br, cr)
        {
            out.copy_within(
                from + span.start..from + span.end,
                r * FRAME_SIDE + span.start,
            );
            continue;
        }
        let row = &mut out[r * FRAME_SIDE..(r + 1) * FRAME_SIDE];
        for c in span.clone() {
            // Pipes are 144+ px apart, so no frame pixel holds two of them.
            row[c] = (br * body_cols[c] + cr * cap_cols[c] + 0.5) as u8;
        }
        last = Some((br, cr, r * FRAME_SIDE));
    }
}

fn draw_bird(game: &Game, out: &mut [u8]) {
    let table = &bird_columns().cols[game.bird_frame()];
    let top = game.physics.bird_top_px(game.y);
    // Accumulate the bird's coverage per frame row it touches (at most 7 rows).
    let mut acc = [[0.0f32; BIRD_COLS]; 8];
    let first_row = ((top.max(0) as f32) / CELL_H) as usize;
    let mut any = false;
    for (i, cols) in table.iter().enumerate() {
        let s = top + i as i32;
        if s < 0 || s >= BASE_ROW as i32 {
            continue;
        }
        any = true;
        let (a, b) = (s as f32, s as f32 + 1.0);
        for r in cell_range(a, b, CELL_H) {
            let w = cell_overlap(a, b, r, CELL_H) * BIRD_LEVEL;
            for (k, v) in acc[r - first_row].iter_mut().enumerate() {
                *v += w * cols[k];
            }
        }
    }
    if !any {
        return;
    }
    for (dr, cols) in acc.iter().enumerate() {
        let r = first_row + dr;
        if r >= FRAME_SIDE {
            break;
        }
        let row = &mut out[r * FRAME_SIDE + BIRD_COL0..r * FRAME_SIDE + BIRD_COL0 + BIRD_COLS];
        for (px, &v) in row.iter_mut().zip(cols) {
            *px = (*px).max((v + 0.5).min(255.0) as u8);
        }
    }
}

/// A new episode's stack of `stack.len() / FRAME_LEN` frames: every slot holds the game's frame.
pub fn fill_stack(game: &Game, stack: &mut [u8]) {
    render_frame(game, &mut stack[..FRAME_LEN]);
    for j in 1..stack.len() / FRAME_LEN {
        stack.copy_within(..FRAME_LEN, j * FRAME_LEN);
    }
}

/// Drops the stack's oldest frame and draws the game's as its newest.
pub fn push_frame(game: &Game, stack: &mut [u8]) {
    stack.copy_within(FRAME_LEN.., 0);
    let newest = stack.len() - FRAME_LEN;
    render_frame(game, &mut stack[newest..]);
}
