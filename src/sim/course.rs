//! Courses: where the pipe gaps come from.
//!
//! A course is either a seeded generator owned by the env (one seed, no global RNG) or an
//! explicit list of gap tops: a fixed evaluation course, or the replay of a recorded game. The
//! first three gaps are the three initial pipes, in x order; then one gap per recycled pipe.

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use super::physics::{Game, Physics};

/// Where the gap tops come from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum CourseSpec {
    /// Gaps drawn uniformly from the preset's own range by a PCG-64 (MCG) generator seeded with
    /// the env's seed.
    Random,
    /// This list of gap tops, replayed from its start at every reset. When it runs out the
    /// episode is truncated (see [`Course::exhausted`]).
    List(Vec<u32>),
}

/// A course being played: the generator state or the position in the list.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Course {
    physics: Physics,
    source: Source,
    exhausted: bool,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
enum Source {
    Random(Pcg64Mcg),
    List { gaps: Vec<u32>, next: usize },
}

impl Course {
    /// A course of the given kind. A random course starts from `seed`.
    pub fn new(physics: Physics, spec: &CourseSpec, seed: u64) -> Course {
        let source = match spec {
            CourseSpec::Random => Source::Random(Pcg64Mcg::seed_from_u64(seed)),
            CourseSpec::List(gaps) => Source::List {
                gaps: gaps.clone(),
                next: 0,
            },
        };
        Course {
            physics,
            source,
            exhausted: false,
        }
    }

    /// Starts again: a random course is reseeded when `seed` is given (and otherwise goes on with
    /// its stream); a list course always restarts from its first gap.
    pub fn restart(&mut self, seed: Option<u64>) {
        match &mut self.source {
            Source::Random(rng) => {
                if let Some(seed) = seed {
                    *rng = Pcg64Mcg::seed_from_u64(seed);
                }
            }
            Source::List { next, .. } => *next = 0,
        }
        self.exhausted = false;
    }

    /// The next gap top. A list course that has run out repeats its last gap (or 0 if empty)
    /// and marks itself exhausted.
    #[inline]
    pub fn next_gap(&mut self) -> u32 {
        match &mut self.source {
            Source::Random(rng) => {
                // One call per physics: the count, and so the rejection threshold, are then
                // constants (no division a draw).
                let i = match self.physics {
                    Physics::Ple => uniform_below(rng, Physics::Ple.gap_choices()),
                    Physics::Classic => uniform_below(rng, Physics::Classic.gap_choices()),
                };
                self.physics.gap_from_index(i)
            }
            Source::List { gaps, next } => match gaps.get(*next) {
                Some(&g) => {
                    *next += 1;
                    g
                }
                None => {
                    self.exhausted = true;
                    gaps.last().copied().unwrap_or(0)
                }
            },
        }
    }

    /// The course as it stood `draws` generator draws earlier (a list course: `draws` gaps
    /// earlier; `None` before its first). A gap is one draw but for the rare rejected draw
    /// ([`uniform_below`]), so the draws between two states are counted, not derived from gaps.
    pub fn rewound(&self, draws: u64) -> Option<Course> {
        let source = match &self.source {
            Source::Random(rng) => {
                // The generator's state is multiplied by an odd constant at each draw: advancing
                // by -draws (mod 2^128, a multiple of its period) undoes them.
                let mut rng = rng.clone();
                rng.advance((draws as u128).wrapping_neg());
                Source::Random(rng)
            }
            Source::List { gaps, next } => Source::List {
                gaps: gaps.clone(),
                next: next.checked_sub(usize::try_from(draws).ok()?)?,
            },
        };
        Some(Course {
            physics: self.physics,
            source,
            exhausted: false,
        })
    }

    /// A new game on this course: its next three gaps are the three initial pipes.
    pub fn start_game(&mut self) -> Game {
        let gaps = [self.next_gap(), self.next_gap(), self.next_gap()];
        Game::new(self.physics, gaps)
    }

    /// A list course needed more gaps than it has since the last restart.
    pub fn exhausted(&self) -> bool {
        self.exhausted
    }

    /// How many gaps a list course holds (`None` for a random course).
    pub fn list_len(&self) -> Option<usize> {
        match &self.source {
            Source::Random(_) => None,
            Source::List { gaps, .. } => Some(gaps.len()),
        }
    }
}

/// A uniform integer in `0..n` from one or more 32-bit draws (Lemire's multiply with rejection).
/// Written out rather than taken from `rand`'s distributions so that a seed gives the same
/// course whatever version of `rand` a build resolves.
///
/// A draw is rejected with probability below n / 2^32, so a sound generator never needs more than
/// a few; after 64 rejections the generator is stuck (a damaged checkpoint's all-zero state), and
/// the last draw is taken as it is rather than looping for ever.
#[inline(always)]
fn uniform_below(rng: &mut impl Rng, n: u32) -> u32 {
    debug_assert!(n > 0);
    let threshold = n.wrapping_neg() % n;
    let mut m = 0;
    for _ in 0..64 {
        m = rng.next_u32() as u64 * n as u64;
        if (m as u32) >= threshold {
            break;
        }
    }
    (m >> 32) as u32
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A generator stuck at zero (what a damaged checkpoint can hold) gives a gap, not a hang.
    #[test]
    fn a_stuck_generator_still_gives_a_gap() {
        struct Zeros;
        impl rand::TryRng for Zeros {
            type Error = std::convert::Infallible;
            fn try_next_u32(&mut self) -> Result<u32, Self::Error> {
                Ok(0)
            }
            fn try_next_u64(&mut self) -> Result<u64, Self::Error> {
                Ok(0)
            }
            fn try_fill_bytes(&mut self, dst: &mut [u8]) -> Result<(), Self::Error> {
                dst.fill(0);
                Ok(())
            }
        }
        assert_eq!(uniform_below(&mut Zeros, 168), 0);
    }

    #[test]
    fn random_gaps_stay_in_the_presets_range_and_cover_it() {
        for physics in [Physics::Ple, Physics::Classic] {
            let (lo, hi) = physics.gap_range();
            let mut course = Course::new(physics, &CourseSpec::Random, 7);
            let mut seen = std::collections::BTreeSet::new();
            for _ in 0..20_000 {
                let g = course.next_gap();
                assert!((lo..=hi).contains(&g), "{physics:?} gap {g}");
                seen.insert(g);
            }
            assert_eq!(seen.len() as u32, physics.gap_choices());
        }
    }

    #[test]
    fn same_seed_same_gaps_and_reseeding_restarts_the_stream() {
        let mut a = Course::new(Physics::Ple, &CourseSpec::Random, 3);
        let first: Vec<u32> = (0..50).map(|_| a.next_gap()).collect();
        a.restart(Some(3));
        let again: Vec<u32> = (0..50).map(|_| a.next_gap()).collect();
        assert_eq!(first, again);
        let mut b = Course::new(Physics::Ple, &CourseSpec::Random, 4);
        let other: Vec<u32> = (0..50).map(|_| b.next_gap()).collect();
        assert_ne!(first, other);
    }

    /// The streams themselves are pinned: every evaluation course, checkpoint and published
    /// figure depends on them (the values of the code that produced those figures).
    #[test]
    fn a_seed_gives_the_same_gaps_as_it_always_has() {
        let first = |physics, seed| {
            let mut c = Course::new(physics, &CourseSpec::Random, seed);
            (0..12).map(|_| c.next_gap()).collect::<Vec<u32>>()
        };
        let got = [
            first(Physics::Ple, 0),
            first(Physics::Ple, 2_000_000_000),
            first(Physics::Classic, 0),
        ];
        assert_eq!(
            got,
            [
                [67, 178, 97, 40, 166, 31, 63, 103, 118, 138, 92, 153],
                [78, 111, 136, 192, 137, 192, 170, 104, 132, 157, 88, 154],
                [120, 170, 130, 100, 160, 100, 110, 130, 140, 150, 130, 160],
            ]
        );
    }

    #[test]
    fn list_course_replays_then_reports_exhaustion() {
        let mut c = Course::new(Physics::Ple, &CourseSpec::List(vec![30, 40]), 0);
        assert_eq!((c.next_gap(), c.next_gap()), (30, 40));
        assert!(!c.exhausted());
        assert_eq!(c.next_gap(), 40);
        assert!(c.exhausted());
        c.restart(None);
        assert!(!c.exhausted());
        assert_eq!(c.next_gap(), 30);
    }

    /// A course rewound by the draws made since gives back the same gaps, for both sources.
    #[test]
    fn a_rewound_course_draws_its_gaps_again() {
        for spec in [
            CourseSpec::Random,
            CourseSpec::List(vec![10, 20, 30, 40, 50]),
        ] {
            let mut c = Course::new(Physics::Ple, &spec, 7);
            c.next_gap();
            let before = c.clone();
            let gaps: Vec<u32> = (0..3).map(|_| c.next_gap()).collect();
            let mut again = c.rewound(3).unwrap();
            assert_eq!(again, before);
            assert_eq!((0..3).map(|_| again.next_gap()).collect::<Vec<_>>(), gaps);
            assert_eq!(again, c);
        }
        let list = Course::new(Physics::Ple, &CourseSpec::List(vec![1, 2]), 0);
        assert!(
            list.rewound(1).is_none(),
            "a list course before its first gap"
        );
    }
}
