//! Greedy play and the evaluation protocol. [`rollout`] is the one loop of greedy play (what
//! evaluation, `watch`, `demo` and the deaths example call): any [`Policy`] on fixed courses,
//! one batched decision per step over the games still running. [`evaluate`] is the protocol:
//! the greedy policy (epsilon 0) on N fixed courses whose seeds are disjoint from training's,
//! each capped at a score; mean, std, median, max and the share capped. The paper's protocol
//! (1000 greedy games every 250 episodes) is `--eval-every 250 --eval-episodes 1000`.

use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;
use serde::Serialize;

use crate::agents::{Observer, Policy, epsilon_greedy};
use crate::metrics::EvalRow;
use crate::named::Named;
use crate::sim::{Action, Env, EnvConfig, Game, Step};
use crate::stats;

pub use crate::config::{EVAL_EPISODES, EVAL_MAX_SCORE, EVAL_SEED_BASE, VALIDATION_SEED_BASE};

/// What `flapai eval --json` prints.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EvalReport {
    /// Courses played.
    pub episodes: u32,
    /// The mean score.
    pub mean: f64,
    /// The scores' standard deviation (over n).
    pub std: f64,
    /// The median score.
    pub median: f64,
    /// The best score.
    pub max: u32,
    /// Share of episodes that reached `max_score`.
    pub capped: f64,
    /// Each course's score cap.
    pub max_score: u32,
    /// The physics played.
    pub physics: &'static str,
    /// Frames each decision played (PLE's `frame_skip`; 1 is every frame).
    pub frame_skip: u32,
    /// The first course's seed.
    pub seed_first: u64,
    /// The last course's seed.
    pub seed_last: u64,
    /// Every course's score, in course order.
    pub scores: Vec<u32>,
}

impl EvalReport {
    pub(crate) fn from_scores(
        scores: Vec<u32>,
        max_score: u32,
        env: &EnvConfig,
        first_course: u64,
    ) -> EvalReport {
        let n = scores.len() as f64;
        let values: Vec<f64> = scores.iter().map(|&s| f64::from(s)).collect();
        let m = scores.len();
        EvalReport {
            episodes: m as u32,
            mean: stats::mean(&values),
            std: stats::std(&values),
            median: stats::median(&values),
            max: scores.iter().copied().max().expect("at least one course"),
            capped: scores.iter().filter(|&&s| s >= max_score).count() as f64 / n,
            max_score,
            physics: env.physics.name(),
            frame_skip: env.frame_skip,
            seed_first: first_course,
            seed_last: first_course + m as u64 - 1,
            scores,
        }
    }

    /// The row for `eval.csv`.
    pub fn row(&self, episode: u64) -> EvalRow {
        EvalRow {
            episode,
            episodes: self.episodes,
            mean: self.mean,
            std: self.std,
            median: self.median,
            max: self.max,
            capped: self.capped,
            cap: self.max_score,
            first_course: Some(self.seed_first),
        }
    }

    /// A small table for people.
    pub fn table(&self) -> String {
        format!(
            "evaluation: {} episodes, physics {}{}, cap {}, seeds {}..={}\n\
             \x20 mean {:.2}   std {:.2}   median {}   max {}   capped {:.0}%",
            self.episodes,
            self.physics,
            match self.frame_skip {
                1 => String::new(),
                k => format!(", a decision every {k} frames"),
            },
            self.max_score,
            self.seed_first,
            self.seed_last,
            self.mean,
            self.std,
            self.median,
            self.max,
            self.capped * 100.0
        )
    }
}

/// How one course of a rollout ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Outcome {
    /// Pipes passed.
    pub score: u32,
    /// Frames played.
    pub steps: u64,
    /// Ended by a death (otherwise by the score cap or the course's end).
    pub terminated: bool,
}

/// The generator that breaks a greedy policy's exact ties on the course of seed `course` (each
/// course its own, so that a course plays the same alone or in any batch).
pub fn tie_generator(course: u64) -> Pcg64Mcg {
    Pcg64Mcg::seed_from_u64(course ^ 0x5eed_7135)
}

/// One course of greedy play, a step at a time: what [`rollout`] plays on each of its courses,
/// and what a caller that shows every step (the web page) plays. Exact ties are broken with the
/// course's own generator ([`tie_generator`]), so a course plays to the same score alone, in any
/// batch, or here.
pub struct GreedyGame {
    env: Env,
    rng: Pcg64Mcg,
    observer: Observer,
    q: [f64; 2],
}

impl GreedyGame {
    /// The course seeded `course` at its start, observed as `policy` sees it.
    pub fn new(policy: &dyn Policy, env: &EnvConfig, course: u64) -> GreedyGame {
        let env = Env::new(env.clone(), course);
        let mut observer = Observer::new(policy.view(), 1);
        observer.reset(0, env.game());
        GreedyGame {
            env,
            rng: tie_generator(course),
            observer,
            q: [0.0; 2],
        }
    }

    /// What the policy reads now: the game's observation row.
    pub fn row(&self) -> &[f32] {
        self.observer.row(0)
    }

    /// Plays the greedy action of `q` (the policy's Q-values of [`GreedyGame::row`]).
    pub fn play(&mut self, q: [f64; 2], flap_prob: f64) -> (Action, Step) {
        self.q = q;
        let action = epsilon_greedy(q, 0.0, flap_prob, &mut self.rng);
        let step = self.env.step(action);
        self.observer.push(0, self.env.game());
        (action, step)
    }

    /// Asks `policy` and plays its greedy action.
    pub fn step(&mut self, policy: &dyn Policy) -> (Action, Step) {
        let q = policy.q_values(self.row(), 1)[0];
        self.play(q, policy.flap_prob())
    }

    /// The Q-values of the last decision (zeros before the first).
    pub fn q_values(&self) -> [f64; 2] {
        self.q
    }

    /// The game.
    pub fn env(&self) -> &Env {
        &self.env
    }
}

/// Plays the greedy `policy` on the courses seeded `courses` (one [`GreedyGame`] each, all at
/// once: one batched decision per step over the games still running) until each ends, calling
/// `on_step(k, action, step, game)` after every step of course `k` (its index in `courses`).
pub fn rollout(
    policy: &dyn Policy,
    env: &EnvConfig,
    courses: std::ops::Range<u64>,
    mut on_step: impl FnMut(usize, Action, &Step, &Game),
) -> Vec<Outcome> {
    let mut games: Vec<GreedyGame> = courses.map(|c| GreedyGame::new(policy, env, c)).collect();
    let n = games.len();
    let mut outcomes = vec![
        Outcome {
            score: 0,
            steps: 0,
            terminated: false,
        };
        n
    ];
    let mut live: Vec<usize> = (0..n).collect();
    let mut rows = Vec::new();
    while !live.is_empty() {
        rows.clear();
        for &i in &live {
            rows.extend_from_slice(games[i].row());
        }
        let q = policy.q_values(&rows, live.len());
        let mut k = 0;
        live.retain(|&i| {
            let (a, s) = games[i].play(q[k], policy.flap_prob());
            k += 1;
            let env = games[i].env();
            on_step(i, a, &s, env.game());
            outcomes[i] = Outcome {
                score: s.score,
                steps: env.steps(),
                terminated: s.terminated,
            };
            !(s.terminated || s.truncated)
        });
    }
    outcomes
}

/// Plays `episodes` greedy episodes on the courses seeded `first_course`, `first_course + 1`,
/// ..., each capped at `max_score` (`env`'s own cap is replaced): the protocol's courses
/// ([`EVAL_SEED_BASE`]), or another block (e.g. [`VALIDATION_SEED_BASE`]) that lets checkpoints
/// be compared without touching the protocol's. A policy that allows it plays blocks of courses
/// on every core.
pub fn evaluate(
    policy: &dyn Policy,
    env: &EnvConfig,
    first_course: u64,
    episodes: u32,
    max_score: u32,
) -> EvalReport {
    let env = EnvConfig {
        max_score: Some(max_score),
        ..env.clone()
    };
    let end = first_course + u64::from(episodes);
    let scores: Vec<u32> = if policy.parallel() {
        let block = (u64::from(episodes) / (4 * rayon::current_num_threads() as u64)).max(1);
        let blocks: Vec<u64> = (first_course..end).step_by(block as usize).collect();
        blocks
            .into_par_iter()
            .flat_map_iter(|b| rollout(policy, &env, b..(b + block).min(end), |_, _, _, _| ()))
            .map(|o| o.score)
            .collect()
    } else {
        rollout(policy, &env, first_course..end, |_, _, _, _| ())
            .iter()
            .map(|o| o.score)
            .collect()
    };
    EvalReport::from_scores(scores, max_score, &env, first_course)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agents::tabular::{QTable, TabularConfig, TabularPolicy};

    #[test]
    fn a_course_played_step_by_step_scores_as_in_a_batch() {
        // The empty table ties everywhere: every decision is the tie generator's.
        let random = TabularPolicy {
            coder: TabularConfig::default().coder(),
            table: QTable::new(),
            flap_prob: 0.1,
        };
        let env = crate::config::RunConfig::default().env.eval_env(10);
        let batch = rollout(&random, &env, 40..48, |_, _, _, _| ());
        let mut flaps = 0;
        for (k, course) in (40..48).enumerate() {
            let mut game = GreedyGame::new(&random, &env, course);
            let step = loop {
                let (a, s) = game.step(&random);
                flaps += usize::from(a == Action::Flap);
                if s.terminated || s.truncated {
                    break s;
                }
            };
            assert_eq!(
                (step.score, game.env().steps()),
                (batch[k].score, batch[k].steps)
            );
        }
        assert!(flaps > 0, "the ties were never broken to a flap");
    }

    #[test]
    fn a_block_of_courses_is_played_and_named_by_its_seeds() {
        let config = crate::config::RunConfig::default();
        let random = TabularPolicy {
            coder: TabularConfig::default().coder(),
            table: QTable::new(),
            flap_prob: 0.1,
        };
        let env = config.train_env();
        let protocol = evaluate(&random, &env, EVAL_SEED_BASE, 30, 10);
        // The same courses one at a time (a course plays the same in any batch).
        let alone: Vec<u32> = (0..30)
            .map(|k| {
                rollout(
                    &random,
                    &config.env.eval_env(10),
                    EVAL_SEED_BASE + k..EVAL_SEED_BASE + k + 1,
                    |_, _, _, _| (),
                )[0]
                .score
            })
            .collect();
        assert_eq!(protocol.scores, alone);
        let other = evaluate(&random, &env, VALIDATION_SEED_BASE, 30, 10);
        assert_eq!(
            (other.seed_first, other.seed_last),
            (VALIDATION_SEED_BASE, VALIDATION_SEED_BASE + 29)
        );
        // The random agent's scores are mostly 0; the courses' gaps differ.
        let gaps = |first: u64| {
            (0..30)
                .map(|k| Env::new(config.env.eval_env(10), first + k).game().pipes[0].gap)
                .collect::<Vec<_>>()
        };
        assert_ne!(gaps(EVAL_SEED_BASE), gaps(VALIDATION_SEED_BASE));
    }
}
