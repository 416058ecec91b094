//! The full 288 x 512 RGB picture, for people: drawn procedurally, no asset files.
//!
//! Draw order as in the games (physics.md section 7): background, pipes, ground, score, bird.
//! Geometry is the preset's own: pipes at their drawn left edge, the bird sprite with its
//! top-left at (57, drawn y) and its shape from the alpha masks.

use image::{Rgb, RgbImage};

use super::physics::{BASE_ROW, BIRD_X, Game, SCREEN_HEIGHT, SCREEN_WIDTH};
use super::sprites::{BIRD_H, BIRD_W, PIPE_BODY_COLS, PIPE_CAP_ROWS, bird_opaque};

/// The sky.
pub const SKY: Rgb<u8> = Rgb([112, 197, 206]);
/// A pipe's lit side.
pub const PIPE_LIGHT: Rgb<u8> = Rgb([115, 191, 46]);
/// A pipe's shaded side.
pub const PIPE_DARK: Rgb<u8> = Rgb([84, 128, 41]);
/// The ground.
pub const GROUND: Rgb<u8> = Rgb([222, 216, 149]);
/// The ground's stripes.
pub const GROUND_STRIPE: Rgb<u8> = Rgb([208, 196, 128]);
/// The grass on the ground.
pub const GRASS: Rgb<u8> = Rgb([93, 178, 56]);
/// The bird's body.
pub const BIRD_BODY: Rgb<u8> = Rgb([250, 200, 40]);
/// The bird's eye.
pub const BIRD_EYE: Rgb<u8> = Rgb([255, 255, 255]);
/// The bird's pupil.
pub const BIRD_PUPIL: Rgb<u8> = Rgb([20, 20, 20]);
/// The bird's beak.
pub const BIRD_BEAK: Rgb<u8> = Rgb([240, 100, 40]);
const SCORE_FILL: Rgb<u8> = Rgb([255, 255, 255]);
const SCORE_EDGE: Rgb<u8> = Rgb([30, 30, 30]);

/// What to draw besides the game itself.
#[derive(Clone, Copy, Debug)]
pub struct PictureOptions {
    /// Draw the score at the top, as the game does in human mode.
    pub score: bool,
}

impl Default for PictureOptions {
    fn default() -> Self {
        PictureOptions { score: true }
    }
}

/// Draws the game into a new 288 x 512 picture.
pub fn render_picture(game: &Game, options: PictureOptions) -> RgbImage {
    let mut img = RgbImage::from_pixel(SCREEN_WIDTH, SCREEN_HEIGHT, SKY);
    for p in &game.pipes {
        draw_pipe(&mut img, game.physics.pipe_left_px(p.x), p.gap as i32);
    }
    draw_ground(&mut img, game.base_offset());
    if options.score {
        draw_number(&mut img, game.score);
    }
    draw_bird(&mut img, game);
    img
}

fn put(img: &mut RgbImage, x: i32, y: i32, c: Rgb<u8>) {
    if (0..SCREEN_WIDTH as i32).contains(&x) && (0..SCREEN_HEIGHT as i32).contains(&y) {
        img.put_pixel(x as u32, y as u32, c);
    }
}

/// One pipe pair: the upper pipe's image (320 rows) ends at `gap`, the lower starts at
/// `gap + 100`; each is a 24-row cap 52 wide and a body 48 wide, shaded darker at its edges.
fn draw_pipe(img: &mut RgbImage, left: i32, gap: i32) {
    let pipes = [(gap - 320, false), (gap + 100, true)];
    for (top, is_lower) in pipes {
        for r in 0..320 {
            let y = top + r;
            if y >= BASE_ROW as i32 {
                break;
            }
            let in_cap = if is_lower {
                r < PIPE_CAP_ROWS
            } else {
                r >= 320 - PIPE_CAP_ROWS
            };
            let (a, b) = if in_cap { (0, 52) } else { PIPE_BODY_COLS };
            for j in a..b {
                let edge = j < a + 3 || j >= b - 3;
                put(img, left + j, y, if edge { PIPE_DARK } else { PIPE_LIGHT });
            }
        }
    }
}

fn draw_ground(img: &mut RgbImage, offset: i32) {
    for y in BASE_ROW as i32..SCREEN_HEIGHT as i32 {
        for x in 0..SCREEN_WIDTH as i32 {
            let c = if y < BASE_ROW as i32 + 4 {
                GRASS
            } else if (x - offset + (y - BASE_ROW as i32)).rem_euclid(24) < 12 && y < 420 {
                GROUND_STRIPE
            } else {
                GROUND
            };
            put(img, x, y, c);
        }
    }
}

fn draw_bird(img: &mut RgbImage, game: &Game) {
    let frame = game.bird_frame();
    let top = game.physics.bird_top_px(game.y);
    let left = BIRD_X as i32;
    for i in 0..BIRD_H {
        for j in (0..BIRD_W).filter(|&j| bird_opaque(frame, i, j)) {
            let c = match (i, j) {
                (6..=8, 25..=26) => BIRD_PUPIL,
                (4..=9, 22..=27) => BIRD_EYE,
                (14..=19, 26..) => BIRD_BEAK,
                _ => BIRD_BODY,
            };
            put(img, left + j as i32, top + i as i32, c);
        }
    }
}

/// 3 x 5 digit glyphs, one bit per cell, rows top to bottom.
const DIGITS: [[u8; 5]; 10] = [
    [7, 5, 5, 5, 7],
    [2, 6, 2, 2, 7],
    [7, 1, 7, 4, 7],
    [7, 1, 7, 1, 7],
    [5, 5, 7, 1, 1],
    [7, 4, 7, 1, 7],
    [7, 4, 7, 5, 7],
    [7, 1, 1, 1, 1],
    [7, 5, 7, 5, 7],
    [7, 5, 7, 1, 7],
];

fn draw_number(img: &mut RgbImage, n: u32) {
    const SCALE: i32 = 6;
    let text = n.to_string();
    let width = text.len() as i32 * 4 * SCALE - SCALE;
    let x0 = (SCREEN_WIDTH as i32 - width) / 2;
    let y0 = 40;
    for (k, ch) in text.bytes().enumerate() {
        let glyph = DIGITS[(ch - b'0') as usize];
        let gx = x0 + k as i32 * 4 * SCALE;
        for (r, bits) in glyph.iter().enumerate() {
            for c in 0..3 {
                if bits >> (2 - c) & 1 == 1 {
                    let (x, y) = (gx + c * SCALE, y0 + r as i32 * SCALE);
                    for dy in -1..=SCALE {
                        for dx in -1..=SCALE {
                            let inner = (0..SCALE).contains(&dx) && (0..SCALE).contains(&dy);
                            if inner {
                                put(img, x + dx, y + dy, SCORE_FILL);
                            } else if img.get_pixel_checked((x + dx) as u32, (y + dy) as u32)
                                != Some(&SCORE_FILL)
                            {
                                put(img, x + dx, y + dy, SCORE_EDGE);
                            }
                        }
                    }
                }
            }
        }
    }
}
