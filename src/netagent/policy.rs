//! A trained network's policy: its online network without autodiff, what it sees, and the
//! evaluation protocol played with batched forward passes.

use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

use super::input::{Input, Stacks};
use crate::baseline::epsilon_greedy;
use crate::config::TrainConfig;
use crate::eval::EvalReport;
use crate::learner::QNet;
use crate::model::{Cnn, Ffnn, LinearQ};
use crate::sim::{Action, Env, Game};

/// An online network, without autodiff, for acting.
#[derive(Clone, Debug)]
pub enum NetModel {
    Linear(LinearQ),
    Ffnn(Ffnn),
    Cnn(Cnn),
}

/// What a network agent needs to act: its online network, the device it lives on, and what
/// it sees.
#[derive(Clone, Debug)]
pub struct NetPolicy {
    pub model: NetModel,
    pub device: Device,
    pub input: Input,
}

impl NetPolicy {
    /// Q-values of `n` input rows (`[n, input_len]` flat): `[n, 2]` flat.
    pub fn q_values(&self, inputs: &[f32], n: usize) -> Vec<f32> {
        fn run<M: QNet>(m: &M, inputs: &[f32], n: usize, len: usize, d: &Device) -> Tensor<2> {
            m.q(Tensor::from_data(M::rows(inputs, n, len), d), n)
        }
        let (len, d) = (self.input.input_len(), &self.device);
        let q = match &self.model {
            NetModel::Linear(m) => run(m, inputs, n, len, d),
            NetModel::Ffnn(m) => run(m, inputs, n, len, d),
            NetModel::Cnn(m) => run(m, inputs, n, len, d),
        };
        q.into_data().try_to_vec::<f32>().expect("f32 Q-values")
    }

    /// The epsilon-greedy action for one input row.
    pub fn act_on(&self, row: &[f32], epsilon: f64, flap_prob: f64, rng: &mut impl Rng) -> Action {
        let q = self.q_values(row, 1);
        epsilon_greedy([q[0] as f64, q[1] as f64], epsilon, flap_prob, rng)
    }

    /// The epsilon-greedy action in a game seen without history: its current observation fills
    /// the whole stack (exact for features and single frames; players of whole episodes keep a
    /// [`Stacks`] instead).
    pub fn act(&self, game: &Game, epsilon: f64, flap_prob: f64, rng: &mut impl Rng) -> Action {
        let mut stack = Stacks::new(self.input, 1);
        stack.reset(0, game);
        self.act_on(stack.row(0), epsilon, flap_prob, rng)
    }
}

/// The evaluation protocol for a network: every course played at once, one batched forward
/// pass per step over the games still running; each course's first episode counts.
pub fn evaluate(
    policy: &NetPolicy,
    config: &TrainConfig,
    first_course: u64,
    episodes: u32,
    max_score: u32,
) -> EvalReport {
    let n = episodes as usize;
    let env_config = config.eval_env(max_score);
    let mut envs: Vec<Env> = (0..n as u64)
        .map(|k| Env::new(env_config.clone(), first_course + k))
        .collect();
    let mut stacks = Stacks::new(policy.input, n);
    for (i, env) in envs.iter().enumerate() {
        stacks.reset(i, env.game());
    }
    let mut scores = vec![0u32; n];
    let mut live: Vec<usize> = (0..n).collect();
    let mut rng = Pcg64Mcg::seed_from_u64(first_course ^ 0x5eed_7135);
    let mut batch = Vec::new();
    while !live.is_empty() {
        batch.clear();
        for &i in &live {
            batch.extend_from_slice(stacks.row(i));
        }
        let q = policy.q_values(&batch, live.len());
        let mut row = 0;
        live.retain(|&i| {
            let q = [q[2 * row] as f64, q[2 * row + 1] as f64];
            row += 1;
            let s = envs[i].step(epsilon_greedy(q, 0.0, config.flap_prob, &mut rng));
            stacks.push(i, envs[i].game());
            scores[i] = s.score;
            !(s.terminated || s.truncated)
        });
    }
    EvalReport::from_scores(scores, max_score, config.physics.name(), first_course)
}
