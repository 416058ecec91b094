//! The simulator against a line-by-line transcription of the original Python step functions
//! (PLE's `FlappyBird.step` / `BirdPlayer.update` / `Pipe.update`, and flappy-bird-gymnasium
//! 0.4's `FlappyBirdEnv.step`), written independently of `src/sim` with every pipe tested as
//! the Python loops do. Long random rollouts must agree at every step, bit for bit.

use flapai::bench::random_actions;
use flapai::sim::physics::Game;
use flapai::sim::{CourseSpec, Env, EnvConfig, Physics};

/// pygame 2.6 sets a rect's centre by rounding half away from zero.
fn pg_round(v: f64) -> i64 {
    v.round() as i64
}

struct PlePython {
    pos_y: f64,
    vel: f64,
    flapped: bool,
    thrust_time: f64,
    pipes: Vec<(f64, f64)>, // (x, gap_start)
    score: f64,
    lives: i32,
}

impl PlePython {
    fn new(gaps: &mut impl Iterator<Item = u32>) -> Self {
        let offsets = [0.0, 144.0, 288.0];
        PlePython {
            pos_y: 256.0,
            vel: 0.0, // flapai's deliberate deviation: no velocity carried over
            flapped: true,
            thrust_time: 0.0,
            pipes: offsets
                .iter()
                .map(|o| (288.0 + 52.0 + o, gaps.next().unwrap() as f64))
                .collect(),
            score: 0.0,
            lives: 1,
        }
    }

    fn step(&mut self, flap: bool, gaps: &mut impl Iterator<Item = u32>) {
        const PIPE_RECT_CENTRE_Y: i64 = 256;
        const PIPE_RECT_HALF_H: i64 = 512 / 2;
        let dt = (1000.0 / 30.0) / 1000.0;
        if flap && self.pos_y > -2.0 * 24.0 {
            self.vel = 0.0;
            self.flapped = true;
        }
        // player rect: 34 x 24 centred at (57, pos_y); pipe rect: 52 x 512 centred at (x, 256).
        let (pl, pt) = (57 - 17, pg_round(self.pos_y) - 12);
        for k in 0..self.pipes.len() {
            let hit: Vec<(f64, f64)> = self
                .pipes
                .iter()
                .copied()
                .filter(|&(hx, _)| {
                    // The pipe rect's top: its centre's y minus half its height.
                    let (hl, ht) = (pg_round(hx) - 26, PIPE_RECT_CENTRE_Y - PIPE_RECT_HALF_H);
                    pl < hl + 52 && hl < pl + 34 && pt < ht + 512 && ht < pt + 24
                })
                .collect();
            let (px, _) = self.pipes[k];
            let is_in_pipe = (px - 52.0 / 2.0 - 20.0) <= 57.0 && 57.0 < (px + 52.0 / 2.0);
            for (_, gap) in hit {
                if (self.pos_y - 24.0 / 2.0 + 12.0) <= gap && is_in_pipe {
                    self.lives -= 1;
                }
                if (self.pos_y + 24.0) > gap + 100.0 && is_in_pipe {
                    self.lives -= 1;
                }
            }
            if (px - 52.0 / 2.0) <= 57.0 && 57.0 < (px - 52.0 / 2.0 + 4.0) {
                self.score += 1.0;
            }
            if px < -52.0 {
                self.pipes[k] = (288.0 + 52.0 + 288.0 * 0.2, gaps.next().unwrap() as f64);
            }
        }
        if self.pos_y >= 0.79 * 512.0 - 24.0 {
            self.lives -= 1;
        }
        if self.pos_y <= 0.0 {
            self.lives -= 1;
        }
        if self.vel < 10.0 && self.thrust_time == 0.0 {
            self.vel += 1.0;
        }
        if self.thrust_time + dt <= (1.0 / 30.0) && self.flapped {
            self.thrust_time += dt;
            self.vel += -9.0;
        } else {
            self.thrust_time = 0.0;
            self.flapped = false;
        }
        self.pos_y += self.vel;
        for p in &mut self.pipes {
            p.0 -= 4.0;
        }
    }
}

struct FbgPython {
    y: f64,
    vel: f64,
    flapped: bool,
    pipes: Vec<(f64, f64)>,
    score: u32,
}

impl FbgPython {
    fn new(gaps: &mut impl Iterator<Item = u32>) -> Self {
        FbgPython {
            y: 244.0,
            vel: -9.0,
            flapped: false,
            pipes: [288.0, 432.0, 576.0]
                .iter()
                .map(|&x| (x, gaps.next().unwrap() as f64))
                .collect(),
            score: 0,
        }
    }

    /// Returns whether the bird crashed.
    fn step(&mut self, flap: bool, gaps: &mut impl Iterator<Item = u32>) -> bool {
        if flap && self.y > -2.0 * 24.0 {
            self.vel = -9.0;
            self.flapped = true;
        }
        let player_mid = 57.0 + 34.0 / 2.0;
        for &(x, _) in &self.pipes {
            let pipe_mid = x + 52.0 / 2.0;
            if pipe_mid <= player_mid && player_mid < pipe_mid + 4.0 {
                self.score += 1;
            }
        }
        if self.vel < 10.0 && !self.flapped {
            self.vel += 1.0;
        }
        if self.flapped {
            self.flapped = false;
        }
        let base_y = 512.0 * 0.79;
        self.y += self.vel.min(base_y - self.y - 24.0);
        for p in &mut self.pipes {
            p.0 -= 4.0;
            if p.0 < -52.0 {
                *p = (397.6, gaps.next().unwrap() as f64);
            }
        }
        if self.y + 24.0 >= base_y - 1.0 {
            return true;
        }
        let rect = |x: f64, y: f64, w: i64, h: i64| (x as i64, y as i64, w, h);
        let collide = |a: (i64, i64, i64, i64), b: (i64, i64, i64, i64)| {
            a.0 < b.0 + b.2 && a.1 < b.1 + b.3 && a.0 + a.2 > b.0 && a.1 + a.3 > b.1
        };
        let bird = rect(57.0, self.y, 34, 24);
        self.pipes.iter().any(|&(x, gap)| {
            collide(bird, rect(x, gap - 320.0, 52, 320))
                || collide(bird, rect(x, gap + 100.0, 52, 320))
        })
    }
}

fn course(physics: Physics, n: usize, seed: u64) -> Vec<u32> {
    let mut env = Env::new(
        EnvConfig {
            physics,
            ..EnvConfig::default()
        },
        seed,
    );
    // Draw a course from flapai's own generator, then replay it through both implementations.
    let mut gaps = Vec::with_capacity(n);
    while gaps.len() < n {
        let g = env.game().pipes.map(|p| p.gap as u32);
        gaps.extend(g);
        env.reset(None);
    }
    gaps
}

/// A policy that survives for a while: the demo controller most of the time, random otherwise.
fn policy(game: &Game, k: usize, noise: &[flapai::sim::Action]) -> bool {
    if k.is_multiple_of(29) {
        noise[k % noise.len()] == flapai::sim::Action::Flap
    } else {
        flapai::demo::heuristic(game.features(), 30.0) == flapai::sim::Action::Flap
    }
}

#[test]
fn ple_matches_the_python_step_bit_for_bit() {
    let noise = random_actions(21);
    let mut steps = 0;
    for seed in 0..100 {
        let gaps = course(Physics::Ple, 4000, seed);
        let mut py_gaps = gaps.iter().copied();
        let mut py = PlePython::new(&mut py_gaps);
        let mut env = Env::new(
            EnvConfig {
                course: CourseSpec::List(gaps.clone()),
                ..EnvConfig::default()
            },
            0,
        );
        for k in 0..20_000 {
            let flap = policy(env.game(), k, &noise[..]);
            let s = env.step(if flap {
                flapai::sim::Action::Flap
            } else {
                flapai::sim::Action::Idle
            });
            py.step(flap, &mut py_gaps);
            steps += 1;
            let g = env.game();
            assert_eq!(
                (g.y.to_bits(), g.vel.to_bits()),
                (py.pos_y.to_bits(), py.vel.to_bits()),
                "seed {seed} step {k}"
            );
            assert_eq!(g.score as f64, py.score, "seed {seed} step {k}");
            for (p, q) in g.pipes.iter().zip(&py.pipes) {
                assert_eq!(
                    (p.x.to_bits(), p.gap),
                    (q.0.to_bits(), q.1),
                    "seed {seed} step {k}"
                );
            }
            assert_eq!(s.terminated, py.lives <= 0, "seed {seed} step {k}");
            if s.terminated {
                break;
            }
        }
    }
    assert!(steps > 40_000, "only {steps} steps compared");
}

#[test]
fn classic_matches_the_python_step_bit_for_bit() {
    let noise = random_actions(22);
    let mut steps = 0;
    for seed in 0..100 {
        let gaps = course(Physics::Classic, 4000, seed);
        let mut py_gaps = gaps.iter().copied();
        let mut py = FbgPython::new(&mut py_gaps);
        let mut env = Env::new(
            EnvConfig {
                physics: Physics::Classic,
                course: CourseSpec::List(gaps.clone()),
                ..EnvConfig::default()
            },
            0,
        );
        for k in 0..20_000 {
            let flap = policy(env.game(), k, &noise[..]);
            let s = env.step(if flap {
                flapai::sim::Action::Flap
            } else {
                flapai::sim::Action::Idle
            });
            let crashed = py.step(flap, &mut py_gaps);
            steps += 1;
            let g = env.game();
            assert_eq!(
                (g.y.to_bits(), g.vel.to_bits()),
                (py.y.to_bits(), py.vel.to_bits()),
                "seed {seed} step {k}"
            );
            assert_eq!(g.score, py.score, "seed {seed} step {k}");
            for (p, q) in g.pipes.iter().zip(&py.pipes) {
                assert_eq!(
                    (p.x.to_bits(), p.gap),
                    (q.0.to_bits(), q.1),
                    "seed {seed} step {k}"
                );
            }
            assert_eq!(s.terminated, crashed, "seed {seed} step {k}");
            if s.terminated {
                break;
            }
        }
    }
    assert!(steps > 40_000, "only {steps} steps compared");
}
