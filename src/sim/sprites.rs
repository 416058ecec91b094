//! Sprite shapes: the bird's three alpha masks (physics.md, appendix B) and the pipe's.

/// Bird sprite width and height, px.
pub const BIRD_W: usize = 34;
/// The bird sprite's height, px.
pub const BIRD_H: usize = 24;

/// One row of a bird mask: bit `j` set = column `j` opaque.
pub type MaskRow = u64;

/// The three bird masks (upflap, midflap, downflap), parsed at compile time from the ASCII art.
pub static BIRD_MASKS: [[MaskRow; BIRD_H]; 3] = parse_masks(include_bytes!("bird_masks.txt"));

const fn parse_masks(text: &[u8]) -> [[MaskRow; BIRD_H]; 3] {
    let mut masks = [[0u64; BIRD_H]; 3];
    let (mut frame, mut row, mut col, mut i) = (0, 0, 0, 0);
    while i < text.len() {
        match text[i] {
            b'#' => {
                masks[frame][row] |= 1 << col;
                col += 1;
            }
            b'.' => col += 1,
            b'\n' => {
                assert!(col == BIRD_W, "bird mask row is not 34 wide");
                col = 0;
                row += 1;
                if row == BIRD_H {
                    row = 0;
                    frame += 1;
                }
            }
            _ => panic!("unexpected byte in bird masks"),
        }
        i += 1;
    }
    assert!(frame == 3 && row == 0, "expected three 24-row bird masks");
    masks
}

/// Is column `j` of row `i` of bird mask `frame` opaque?
#[inline]
pub fn bird_opaque(frame: usize, i: usize, j: usize) -> bool {
    BIRD_MASKS[frame][i] >> j & 1 == 1
}

/// Pipe image rows that form the cap (fully opaque, 52 wide); the body below is opaque in
/// columns 2..50 only (physics.md section 1).
pub const PIPE_CAP_ROWS: i32 = 24;
/// First and one-past-last opaque body column.
pub const PIPE_BODY_COLS: (i32, i32) = (2, 50);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn masks_have_the_documented_opaque_counts() {
        // physics.md: 584-600 of the 816 pixels are opaque.
        for (f, mask) in BIRD_MASKS.iter().enumerate() {
            let n: u32 = mask.iter().map(|r| r.count_ones()).sum();
            assert!((584..=600).contains(&n), "frame {f}: {n} opaque");
        }
        // Corners transparent, centre opaque.
        assert!(!bird_opaque(1, 0, 0) && !bird_opaque(1, 23, 33) && bird_opaque(1, 12, 17));
    }
}
