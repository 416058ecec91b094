//! The named recipes (`--preset`): each a whole run config; flags given on the command line
//! still win.

use clap::ValueEnum;
use serde::{Deserialize, Serialize};

use super::{EVAL_MAX_SCORE, EnvSettings, Evaluation, Finalists, RunConfig};
use crate::agents::AgentKind;
use crate::agents::net::{LearnMode, PolicyNet};
use crate::agents::tabular::{Discretization, TabularFeatures};

/// Named recipes: a whole config; flags given on the command line still win.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// The paper's best row: Q-learning, r = 10, backward updates, epsilon 0 (the defaults).
    Paper,
    /// A tabular recipe that never dies: Q-learning on the lookahead features, r = 10,
    /// gamma 0.99, 30,000 episodes truncated at score 1000 (`docs/results.md`).
    Solved,
    /// The FFNN's recipe: EBU, rewards scaled to +0.1 / +1 / -1, Adam 2.5e-4, epsilon 1 -> 0.001
    /// over 200,000 steps, hard target copies every 1000 updates, training episodes truncated
    /// at 30 pipes, an evaluation every 250 episodes, 16,000 episodes (`docs/results.md`).
    Ffnn,
    /// The shipped CNN's recipe, under an hour a run on 2 cores: 2 frames averaged over 2 x 2
    /// blocks (the convolutions see 40 x 40), EBU, a 200,000-frame replay, soft target updates
    /// (tau 0.005) and the target network as the policy, Adam 2e-4 -> 2e-5 over a million
    /// steps, training episodes truncated at 30 pipes, 2,000,000 env steps, the best of 5
    /// finalists validated again at cap 1000.
    Cnn,
    /// `cnn` on the whole 80 x 80 frames, its finalists validated again at the protocol's cap
    /// 10,000: the shipped CNN's recipe from commit a620265 to 69f6551, 1 h 25 min to 2 h 15 min
    /// a run on 2 cores.
    CnnFull,
}

impl crate::named::Named for Preset {}

impl Preset {
    /// The whole run config of the recipe.
    pub fn config(self) -> RunConfig {
        let mut c = RunConfig::default();
        // The networks' recipes scale the rewards: the paper's -1000 dwarfs everything else a
        // network must resolve (`docs/results.md`).
        let scaled = EnvSettings {
            reward_alive: 0.1,
            reward_pipe: 1.0,
            reward_death: -1.0,
            ..EnvSettings::default()
        };
        // The networks' choice: the 5 best periodic validations, played again at the
        // protocol's cap when the run ends (`docs/history.md`, "Choosing among finalists").
        let finalists = Some(Finalists {
            count: 5,
            max_score: EVAL_MAX_SCORE,
            episodes: None,
            cut: None,
        });
        match self {
            Preset::Paper => {}
            // Never dies in evaluation (100 of 100 courses reach the 10,000 cap): the lookahead
            // feature lets the bird prepare for a far higher or lower next gap, gamma 0.99 keeps
            // the values bounded (with gamma 1 they grow with the time left, which the state
            // cannot see), and training episodes truncated at 1000 keep the starts varied.
            Preset::Solved => {
                let t = c.tabular_mut().expect("the paper's agent is tabular");
                t.features = TabularFeatures::Lookahead;
                t.discretization = Discretization(Some(10));
                t.gamma = 0.99;
                c.env.train_max_score = 1000;
                c.schedule.episodes = 30_000;
            }
            // Truncating training episodes at 30 pipes keeps episode starts (the first pipe's
            // far x distances, which no later frame shows) in the memory: with long episodes
            // the network forgets them and collapses (`docs/history.md`, "The FFNN over seeds"). 16,000
            // episodes, not 8000: the runs that had not learned by 8000 were the short ones
            // (birds that die early play few steps), and the longer runs catch up (`docs/results.md`).
            Preset::Ffnn => {
                c = RunConfig::new(AgentKind::Ffnn);
                c.env = EnvSettings {
                    train_max_score: 30,
                    ..scaled
                };
                c.schedule.episodes = 16_000;
                // Most good checkpoints cap the validations at 1000: the finalists tell them
                // apart.
                c.evaluation = Evaluation {
                    every: 250,
                    episodes: 20,
                    max_score: 1000,
                    finalists,
                    ..c.evaluation
                };
                let n = c.net_mut().expect("a network");
                (n.mode, n.lr, n.target_every) = (LearnMode::Ebu, 2.5e-4, 1000);
                (n.epsilon_final, n.epsilon_steps) = (0.001, 200_000);
            }
            // Training episodes truncated at 30 pipes, as the FFNN's: at 1000, a good bird's
            // episodes grow to thousands of env steps, so the memory holds few of them (few
            // starts) and a run validates rarely per env step; at 30 every seed of three at the
            // AVX2 level passed 200 where 1000 passed it on two (`docs/history.md`, "CNN
            // variants over seeds").
            Preset::CnnFull => {
                c = RunConfig::new(AgentKind::Cnn);
                c.env = EnvSettings {
                    train_max_score: 30,
                    ..scaled
                };
                // A length in env steps, not episodes: 1500 episodes were 2.0 M env steps for
                // seed 0 and 0.5-0.8 M for the seeds that learned slower (their birds die
                // sooner), which then stopped with a quarter of the experience
                // (`docs/history.md`, "`--preset cnn` in env steps"). Seed 0's 1500 episodes end at 2.0 M.
                (c.schedule.episodes, c.schedule.total_steps) = (1_000_000, Some(2_000_000));
                // Most good checkpoints cap the validations at 200: the finalists tell them
                // apart.
                c.evaluation = Evaluation {
                    every: 50,
                    episodes: 20,
                    max_score: 200,
                    finalists,
                    ..c.evaluation
                };
                c.checkpoints.every = 1000;
                let n = c.net_mut().expect("a network");
                (n.mode, n.frames, n.replay_capacity) = (LearnMode::Ebu, 2, 200_000);
                (n.lr, n.lr_final, n.lr_steps) = (2e-4, Some(2e-5), 1_000_000);
                (n.epsilon_start, n.epsilon_final, n.epsilon_steps) = (1.0, 0.001, 20_000);
                (n.target_tau, n.train_every, n.learning_starts) = (0.005, 4, 1000);
                n.policy_net = PolicyNet::Target;
            }
            // The same 2,000,000 env steps, a forward pass of 0.89 M multiply-adds instead of
            // 4.87 M: on 8 seeds no decision used, 40-60 minutes a run in all, training and
            // evaluations included, and an IQM of 2921 where `cnn-full`'s held-out seeds reached
            // 446 (`docs/results.md`, "Today's `--preset cnn`"). At cap 1000 the finalists, strong
            // birds by then, are told apart in about 2 minutes; at 10,000 they took up to 7.
            Preset::Cnn => {
                c = Preset::CnnFull.config();
                c.net_mut().expect("a network").frame_pool = 2;
                c.evaluation
                    .finalists
                    .as_mut()
                    .expect("finalists")
                    .max_score = 1000;
            }
        }
        c
    }
}
