//! 80 x 80 frames: pipes and bird land where the full picture's geometry puts them.

use flapai::bench::random_actions;
use flapai::sim::frame::{CELL_H, CELL_W, FRAME_SIDE};
use flapai::sim::physics::{BASE_ROW, Game, Pipe};
use flapai::sim::picture::{BIRD_BEAK, BIRD_BODY, BIRD_EYE, BIRD_PUPIL, PIPE_DARK, PIPE_LIGHT};
use flapai::sim::{
    Env, EnvConfig, FRAME_LEN, Physics, PictureOptions, render_frame, render_picture,
};

/// The frame computed the slow way: classify every play-area pixel of the full picture as pipe
/// or bird, and area-average each class over the frame cell (3.6 x 5.05 px) it falls in.
fn frame_from_picture(game: &Game) -> Vec<f64> {
    let img = render_picture(game, PictureOptions { score: false });
    let mut pipe = vec![0.0f64; FRAME_LEN];
    let mut bird = vec![0.0f64; FRAME_LEN];
    let (cw, ch) = (CELL_W as f64, CELL_H as f64);
    for y in 0..BASE_ROW {
        for x in 0..img.width() {
            let px = *img.get_pixel(x, y);
            let is_pipe = px == PIPE_LIGHT || px == PIPE_DARK;
            let is_bird = [BIRD_BODY, BIRD_EYE, BIRD_PUPIL, BIRD_BEAK].contains(&px);
            if !(is_pipe || is_bird) {
                continue;
            }
            // The pixel [x, x+1) x [y, y+1) may straddle two cells in each direction.
            for c in 0..FRAME_SIDE {
                let wx = ((x as f64 + 1.0).min((c + 1) as f64 * cw)
                    - (x as f64).max(c as f64 * cw))
                .max(0.0);
                if wx == 0.0 {
                    continue;
                }
                for r in 0..FRAME_SIDE {
                    let wy = ((y as f64 + 1.0).min((r + 1) as f64 * ch)
                        - (y as f64).max(r as f64 * ch))
                    .max(0.0);
                    let w = wx * wy / (cw * ch);
                    if is_pipe {
                        pipe[r * FRAME_SIDE + c] += w;
                    } else {
                        bird[r * FRAME_SIDE + c] += w;
                    }
                }
            }
        }
    }
    pipe.iter()
        .zip(&bird)
        .map(|(p, b)| (p * 160.0).max(b * 255.0))
        .collect()
}

/// The bird's sprite box and a pipe's boxes overlap (the picture then hides pipe pixels).
fn bird_overlaps_pipe(game: &Game) -> bool {
    let top = game.physics.bird_top_px(game.y);
    game.pipes.iter().any(|p| {
        let left = game.physics.pipe_left_px(p.x);
        let gap = p.gap as i32;
        let x_overlap = left < 57 + 34 && left + 52 > 57;
        x_overlap && (top < gap || top + 24 > gap + 100)
    })
}

fn assert_frame_matches_picture(game: &Game) {
    let mut frame = vec![0u8; FRAME_LEN];
    render_frame(game, &mut frame);
    let expected = frame_from_picture(game);
    for (i, (&got, &want)) in frame.iter().zip(&expected).enumerate() {
        assert!(
            (got as f64 - want).abs() <= 1.0,
            "cell (row {}, col {}): frame {got}, picture says {want:.2} ({game:?})",
            i / FRAME_SIDE,
            i % FRAME_SIDE
        );
    }
}

#[test]
fn frames_are_the_area_average_of_the_picture() {
    for physics in [Physics::Ple, Physics::Classic] {
        let config = EnvConfig {
            physics,
            ..EnvConfig::default()
        };
        let mut env = Env::new(config, 3);
        let actions = random_actions(5);
        let mut checked = 0;
        for (k, &action) in actions.iter().enumerate().take(3000) {
            let s = env.step(action);
            if s.terminated || s.truncated {
                env.reset(None);
            }
            if k % 37 == 0 && !bird_overlaps_pipe(env.game()) {
                assert_frame_matches_picture(env.game());
                checked += 1;
            }
        }
        assert!(checked > 40, "{physics:?}: {checked} frames checked");
    }
}

#[test]
fn a_pipe_lands_in_the_columns_and_rows_its_geometry_says() {
    // PLE pipe centre 70 -> left edge 44 (cols 44..96 -> frame cols 12..26), gap 150:
    // upper pipe rows 0..150 (frame rows 0..29.7), lower from 250 (row 49.5) to the ground.
    let mut g = Game::new(Physics::Ple, [150, 150, 150]);
    g.pipes = [
        Pipe {
            x: 70.0,
            gap: 150.0,
        },
        Pipe {
            x: 600.0,
            gap: 150.0,
        },
        Pipe {
            x: 700.0,
            gap: 150.0,
        },
    ];
    g.y = 1000.0; // bird off screen
    let mut frame = vec![0u8; FRAME_LEN];
    render_frame(&g, &mut frame);
    let at = |r: usize, c: usize| frame[r * FRAME_SIDE + c];
    for r in [0, 10, 28, 50, 79] {
        assert_eq!(at(r, 11), 0, "left of the pipe, row {r}");
        assert_eq!(at(r, 13), 160, "inside the pipe, row {r}");
        assert_eq!(at(r, 27), 0, "right of the pipe, row {r}");
    }
    for r in 30..49 {
        assert!(
            (0..FRAME_SIDE).all(|c| at(r, c) == 0),
            "row {r} is in the gap"
        );
    }
    // Row 29 covers y 146.45..151.5: 3.55 px of it are pipe cap.
    let want = (3.55 / 5.05 * 160.0f64).round() as u8;
    assert!(
        (at(29, 15) as i32 - want as i32).abs() <= 1,
        "{} vs {want}",
        at(29, 15)
    );
}

#[test]
fn the_bird_is_drawn_at_its_sprite_position() {
    // PLE draws the sprite's top-left at (57, y): y 200 -> rows 200..224 -> frame rows 39..44,
    // columns 57..91 -> frame columns 15..25.
    let mut g = Game::new(Physics::Ple, [150, 150, 150]);
    for p in &mut g.pipes {
        p.x = 1000.0;
    }
    g.y = 200.0;
    let mut frame = vec![0u8; FRAME_LEN];
    render_frame(&g, &mut frame);
    let lit: Vec<(usize, usize)> = (0..FRAME_LEN)
        .filter(|&i| frame[i] > 0)
        .map(|i| (i / FRAME_SIDE, i % FRAME_SIDE))
        .collect();
    let rows = lit.iter().map(|p| p.0);
    let cols = lit.iter().map(|p| p.1);
    assert_eq!((rows.clone().min(), rows.max()), (Some(39), Some(44)));
    assert_eq!((cols.clone().min(), cols.max()), (Some(15), Some(25)));
    assert_eq!(
        frame[41 * FRAME_SIDE + 20],
        255,
        "the bird's middle is fully covered"
    );
}
