//! The physics facts of physics.md, checked on the simulator.

use flapai::sim::physics::{Game, Pipe};
use flapai::sim::{Action, CourseSpec, Env, EnvConfig, Physics};

fn ple_env(gaps: Vec<u32>) -> Env {
    let config = EnvConfig {
        course: CourseSpec::List(gaps),
        ..EnvConfig::default()
    };
    Env::new(config, 0)
}

/// A game whose pipes are far away (none can kill or score).
fn open_sky(physics: Physics) -> Game {
    let mut g = Game::new(physics, [150, 150, 150]);
    g.set_pipes([0, 1, 2].map(|i| Pipe {
        x: 1000.0 + 200.0 * i as f64,
        gap: 150.0,
    }));
    g
}

#[test]
fn ple_first_step_flaps_automatically_from_rest() {
    let mut env = ple_env(vec![150; 100]);
    let mut ys = vec![env.game().y];
    let mut vels = vec![];
    for _ in 0..12 {
        env.step(Action::Idle);
        ys.push(env.game().y);
        vels.push(env.game().vel);
    }
    assert_eq!(ys[..3], [256.0, 248.0, 240.0]);
    assert_eq!(
        vels,
        [
            -8.0, -8.0, -7.0, -6.0, -5.0, -4.0, -3.0, -2.0, -1.0, 0.0, 1.0, 2.0
        ]
    );
}

#[test]
fn ple_doing_nothing_dies_on_the_ground_at_step_33() {
    let mut env = ple_env(vec![150; 100]);
    for t in 1..=33 {
        let s = env.step(Action::Idle);
        assert_eq!(s.terminated, t == 33, "step {t}");
        if t == 33 {
            assert_eq!(s.reward, -1000.0);
        }
    }
}

#[test]
fn ple_flapping_every_frame_alternates_minus_8_and_0() {
    let mut env = ple_env(vec![150; 100]);
    let vels: Vec<f64> = (0..8)
        .map(|_| {
            env.step(Action::Flap);
            env.game().vel
        })
        .collect();
    assert_eq!(vels, [-8.0, 0.0, -8.0, 0.0, -8.0, 0.0, -8.0, 0.0]);
}

#[test]
fn ple_flap_rises_44_px_in_9_frames_from_rest() {
    let mut g = open_sky(Physics::Ple);
    g.flapped = false;
    g.vel = 0.0;
    g.advance(false, || 150); // vel 1, falling
    g.vel = 0.0;
    let y0 = g.y;
    g.advance(true, || 150);
    let mut min_y = g.y;
    for _ in 0..12 {
        g.advance(false, || 150);
        min_y = min_y.min(g.y);
    }
    assert_eq!(y0 - min_y, 44.0);
}

#[test]
fn ple_death_zone_and_survival_window() {
    // The bird dies while a pipe's centre is in (31, 100) unless gap < y <= gap + 76.
    let gap = 120.0;
    for x10 in (-600..=1400).step_by(2) {
        let x = x10 as f64 / 10.0;
        for y in 60..=260 {
            let mut g = open_sky(Physics::Ple);
            g.set_pipes([Pipe { x, gap }, g.pipes[1], g.pipes[2]]);
            g.y = y as f64;
            g.vel = 0.0;
            g.flapped = false;
            let out = g.advance(false, || 150);
            let y = y as f64;
            let in_zone = x > 31.0 && x < 99.5;
            let expected = in_zone && !(y > gap && y <= gap + 76.0);
            assert_eq!(out.died, expected, "pipe x {x}, bird y {y}");
        }
    }
}

#[test]
fn ple_ceiling_is_death() {
    for (y, dies) in [(0.0, true), (-5.0, true), (1.0, false)] {
        let mut g = open_sky(Physics::Ple);
        g.y = y;
        g.flapped = false;
        assert_eq!(g.advance(false, || 150).died, dies, "y {y}");
    }
}

#[test]
fn ple_pipes_score_when_their_left_edge_reaches_the_bird_centre() {
    // Score +1 when the pipe centre is in (79, 83]: on the 340 - 4t lattice, x = 80.
    let mut g = open_sky(Physics::Ple);
    g.flapped = false;
    for x in [79.0, 79.5, 80.0, 83.0, 83.5, 84.0] {
        g.set_pipes([Pipe { x, gap: 150.0 }, g.pipes[1], g.pipes[2]]);
        g.y = 200.0;
        g.vel = 0.0;
        let scores = (79.0 < x && x <= 83.0) as u32;
        assert_eq!(g.advance(false, || 150).passed, scores, "x {x}");
    }
    // From reset the first pipe (centre 340) scores at step 66, then every 36, 36, 41 frames.
    let mut g = Game::new(Physics::Ple, [150, 150, 150]);
    let mut scoring = vec![];
    for t in 1..=300 {
        g.y = 200.0; // hold the bird in the gap: only the pipes matter here
        if g.advance(false, || 150).passed > 0 {
            scoring.push(t);
        }
    }
    assert_eq!(scoring, [66, 102, 138, 179, 215, 251, 292]);
}

#[test]
fn ple_recycle_times_give_spacing_144_144_164() {
    let mut g = Game::new(Physics::Ple, [150, 150, 150]);
    let mut recycled = vec![];
    for t in 1..=330 {
        let before: Vec<f64> = g.pipes.iter().map(|p| p.x).collect();
        g.advance(false, || 100);
        for (i, p) in g.pipes.iter().enumerate() {
            if p.x > before[i] {
                recycled.push(t);
                assert_eq!(p.x, 397.6 - 4.0);
                assert_eq!(p.gap, 100.0);
            }
        }
    }
    assert_eq!(recycled, [100, 136, 172, 213, 249, 285, 326]);
    let spacing: Vec<i32> = recycled.windows(2).map(|w| (w[1] - w[0]) * 4).collect();
    assert_eq!(spacing, [144, 144, 164, 144, 144, 164]);
}

#[test]
fn classic_reset_flap_and_ground() {
    let config = EnvConfig {
        physics: Physics::Classic,
        course: CourseSpec::List(vec![150; 100]),
        ..EnvConfig::default()
    };
    let mut env = Env::new(config, 0);
    assert_eq!((env.game().y, env.game().vel), (244.0, -9.0));
    env.step(Action::Idle);
    assert_eq!((env.game().y, env.game().vel), (236.0, -8.0));
    env.step(Action::Flap);
    assert_eq!((env.game().y, env.game().vel), (227.0, -9.0));
    // Falling: the bird stops at 380.48 and dies once y + 24 >= 403.48.
    let mut last = None;
    for _ in 0..100 {
        let s = env.step(Action::Idle);
        if s.terminated {
            last = Some(env.game().y);
            break;
        }
    }
    let y = last.expect("the bird dies on the ground");
    assert!((379.48..=380.48).contains(&y), "y {y}");
}

#[test]
fn classic_rect_window_is_77_top_positions() {
    // While trunc(pipe x) is in (5, 91), the bird's top y must be in [gap, gap + 76].
    let gap = 150.0;
    for x in [6.0, 40.0, 90.0] {
        for y in 100..=260 {
            let mut g = open_sky(Physics::Classic);
            // The crash test runs after the move: place the pipe so it lands on x.
            g.set_pipes([Pipe { x: x + 4.0, gap }, g.pipes[1], g.pipes[2]]);
            g.y = y as f64;
            g.vel = 0.0;
            g.flapped = true; // a pending flap skips gravity: the bird stays at y
            let out = g.advance(false, || 150);
            let top = g.y;
            let survives = top >= gap && top <= gap + 76.0;
            assert_eq!(out.died, !survives, "pipe x {x}, top y {top}");
        }
    }
}
