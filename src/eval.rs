//! The evaluation protocol: the greedy policy (epsilon 0) on N fixed courses whose seeds are
//! disjoint from training's, each capped at a score; mean, std, median, max and the share capped.
//! The paper's protocol (1000 greedy games every 250 episodes) is `--eval-every 250
//! --eval-episodes 1000`.

use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;
use serde::Serialize;

use crate::agent::Agent;
use crate::config::TrainConfig;
use crate::metrics::EvalRow;
use crate::sim::Env;

/// Evaluation course k is seeded with `EVAL_SEED_BASE + k`. Training courses use the run's
/// `--seed` (one stream per run), so keep training seeds below this.
pub const EVAL_SEED_BASE: u64 = 1_000_000_000;

/// A second block of courses, for choosing among checkpoints (`flapai eval --first-course`)
/// without choosing on the protocol's courses.
pub const VALIDATION_SEED_BASE: u64 = 2_000_000_000;

/// `flapai eval`'s default number of courses (DESIGN.md's protocol).
pub const EVAL_EPISODES: u32 = 100;

/// `flapai eval`'s default score cap (DESIGN.md's protocol).
pub const EVAL_MAX_SCORE: u32 = 10_000;

/// What `flapai eval --json` prints.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EvalReport {
    pub episodes: u32,
    pub mean: f64,
    pub std: f64,
    pub median: f64,
    pub max: u32,
    /// Share of episodes that reached `max_score`.
    pub capped: f64,
    pub max_score: u32,
    pub physics: &'static str,
    pub seed_first: u64,
    pub seed_last: u64,
    pub scores: Vec<u32>,
}

impl EvalReport {
    pub(crate) fn from_scores(
        scores: Vec<u32>,
        max_score: u32,
        physics: &'static str,
        first_course: u64,
    ) -> EvalReport {
        let n = scores.len() as f64;
        let mean = scores.iter().map(|&s| s as f64).sum::<f64>() / n;
        let var = scores
            .iter()
            .map(|&s| (s as f64 - mean).powi(2))
            .sum::<f64>()
            / n;
        let mut sorted = scores.clone();
        sorted.sort_unstable();
        let m = sorted.len();
        let median = if m % 2 == 1 {
            sorted[m / 2] as f64
        } else {
            (sorted[m / 2 - 1] as f64 + sorted[m / 2] as f64) / 2.0
        };
        EvalReport {
            episodes: m as u32,
            mean,
            std: var.sqrt(),
            median,
            max: sorted[m - 1],
            capped: scores.iter().filter(|&&s| s >= max_score).count() as f64 / n,
            max_score,
            physics,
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
        }
    }

    /// A small table for people.
    pub fn table(&self) -> String {
        format!(
            "evaluation: {} episodes, physics {}, cap {}, seeds {}..={}\n\
             \x20 mean {:.2}   std {:.2}   median {}   max {}   capped {:.0}%",
            self.episodes,
            self.physics,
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

/// The run's own evaluation: `--eval-episodes` courses capped at `--eval-max-score`.
pub fn evaluate_run(agent: &Agent, config: &TrainConfig) -> EvalReport {
    evaluate(agent, config, config.eval_episodes, config.eval_max_score)
}

/// Plays `episodes` greedy episodes, in parallel, one fixed course each: the protocol's courses.
pub fn evaluate(agent: &Agent, config: &TrainConfig, episodes: u32, max_score: u32) -> EvalReport {
    evaluate_courses(agent, config, EVAL_SEED_BASE, episodes, max_score)
}

/// [`evaluate`] on the courses seeded `first_course`, `first_course + 1`, ...: another block of
/// courses (e.g. [`VALIDATION_SEED_BASE`]) lets checkpoints be compared without touching the
/// protocol's.
pub fn evaluate_courses(
    agent: &Agent,
    config: &TrainConfig,
    first_course: u64,
    episodes: u32,
    max_score: u32,
) -> EvalReport {
    if let Agent::Net(policy) = agent {
        return crate::netagent::evaluate(policy, config, first_course, episodes, max_score);
    }
    let env_config = config.eval_env(max_score);
    let scores: Vec<u32> = (0..episodes as u64)
        .into_par_iter()
        .map(|k| {
            let seed = first_course + k;
            let mut env = Env::new(env_config.clone(), seed);
            // Ties are broken at random: from a generator of this episode's own.
            let mut rng = Pcg64Mcg::seed_from_u64(seed ^ 0x5eed_7135);
            loop {
                let (_, a) = agent.act(env.game(), 0.0, config.flap_prob, &mut rng);
                let s = env.step(a);
                if s.terminated || s.truncated {
                    return s.score;
                }
            }
        })
        .collect();
    EvalReport::from_scores(scores, max_score, config.physics.name(), first_course)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_block_of_courses_is_played_and_named_by_its_seeds() {
        let config = TrainConfig::default();
        let protocol = evaluate(&Agent::Random, &config, 30, 10);
        assert_eq!(
            protocol,
            evaluate_courses(&Agent::Random, &config, EVAL_SEED_BASE, 30, 10)
        );
        let other = evaluate_courses(&Agent::Random, &config, VALIDATION_SEED_BASE, 30, 10);
        assert_eq!(
            (other.seed_first, other.seed_last),
            (VALIDATION_SEED_BASE, VALIDATION_SEED_BASE + 29)
        );
        // The random agent's scores are mostly 0; the courses' gaps differ.
        let gaps = |first: u64| {
            (0..30)
                .map(|k| Env::new(config.eval_env(10), first + k).game().pipes[0].gap)
                .collect::<Vec<_>>()
        };
        assert_ne!(gaps(EVAL_SEED_BASE), gaps(VALIDATION_SEED_BASE));
    }
}
