//! The Q-network agents on the features (linear, FFNN): their policy for acting and evaluating,
//! their learner, and the training loop of the three learning modes (paper, dqn, ebu).
//!
//! One env, checkpoints at episode boundaries (so a resume is exact on a CPU backend). Batched
//! acting over a `VecEnv` is the next step (issue 4, item 5).

use std::io::IsTerminal;
use std::path::Path;
use std::sync::atomic::Ordering;
use std::time::Instant;

use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use crate::agent::Agent;
use crate::baseline::epsilon_greedy;
use crate::checkpoint::{self, Kind};
use crate::config::{AgentKind, LearnMode, TrainConfig};
use crate::error::{Error, Result};
use crate::eval::{EVAL_SEED_BASE, EvalReport, evaluate_run};
use crate::learner::{Batch, Learner, LearnerConfig, LearnerRecord};
use crate::metrics::EpisodeRow;
use crate::model::{Ffnn, LinearQ, normalize_features};
use crate::replay::{EpisodeMemory, Order, ReplayMemory, Transition};
use crate::run::RunDir;
use crate::sim::{Action, Course, Env, Game, VecEnv};
use crate::train::{EpisodeLog, STOP, TrainOutcome, install_stop_handler};

/// The normalized features of one observation.
pub type Obs = [f32; 3];

/// An online network, without autodiff, for acting.
#[derive(Clone, Debug)]
pub enum NetModel {
    Linear(LinearQ),
    Ffnn(Ffnn),
}

/// What a network agent needs to act: its online network and the device it lives on.
#[derive(Clone, Debug)]
pub struct NetPolicy {
    pub model: NetModel,
    pub device: Device,
}

impl NetPolicy {
    /// Q-values of `n` observations (`[n, 3]` flat): `[n, 2]` flat.
    pub fn q_values(&self, obs: &[f32], n: usize) -> Vec<f32> {
        let x = Tensor::<2>::from_data(TensorData::new(obs.to_vec(), [n, 3]), &self.device);
        let q = match &self.model {
            NetModel::Linear(m) => m.forward(x),
            NetModel::Ffnn(m) => m.forward(x),
        };
        q.into_data().try_to_vec::<f32>().expect("f32 Q-values")
    }

    /// The epsilon-greedy action in the game's current state.
    pub fn act(&self, game: &Game, epsilon: f64, flap_prob: f64, rng: &mut impl Rng) -> Action {
        let q = self.q_values(&normalize_features(game.features()), 1);
        epsilon_greedy([q[0] as f64, q[1] as f64], epsilon, flap_prob, rng)
    }
}

/// The learner of either network.
pub enum NetLearner {
    Linear(Learner<LinearQ>),
    Ffnn(Learner<Ffnn>),
}

macro_rules! each {
    ($self:expr, $l:ident => $e:expr) => {
        match $self {
            NetLearner::Linear($l) => $e,
            NetLearner::Ffnn($l) => $e,
        }
    };
}

impl NetLearner {
    pub fn new(config: &TrainConfig) -> Result<NetLearner> {
        let lc = LearnerConfig {
            lr: config.net_lr,
            gamma: config.gamma as f32,
            huber: !config.mse,
            grad_clip: (config.grad_clip > 0.0).then_some(config.grad_clip),
            double: config.double_dqn,
        };
        let seed = config.seed ^ 0x0e7_5eed;
        Ok(match config.agent {
            AgentKind::Linear => {
                NetLearner::Linear(Learner::new(LinearQ::new, config.backend, lc, seed)?)
            }
            AgentKind::Ffnn => NetLearner::Ffnn(Learner::new(Ffnn::new, config.backend, lc, seed)?),
            other => {
                return Err(Error::invalid(format!(
                    "{} is not a network agent",
                    other.name()
                )));
            }
        })
    }

    pub fn policy(&self) -> NetPolicy {
        match self {
            NetLearner::Linear(l) => {
                let (m, device) = l.online();
                NetPolicy {
                    model: NetModel::Linear(m),
                    device,
                }
            }
            NetLearner::Ffnn(l) => {
                let (m, device) = l.online();
                NetPolicy {
                    model: NetModel::Ffnn(m),
                    device,
                }
            }
        }
    }

    fn q_values(&self, obs: &[f32], n: usize) -> Vec<f32> {
        each!(self, l => l.q_values(obs, n))
    }
    fn target_q_values(&self, obs: &[f32], n: usize) -> Vec<f32> {
        each!(self, l => l.target_q_values(obs, n))
    }
    fn train_dqn(&mut self, b: &Batch) -> f32 {
        each!(self, l => l.train_dqn(b))
    }
    fn train_on_targets(&mut self, obs: &[f32], actions: &[i64], y: &[f32]) -> f32 {
        each!(self, l => l.train_on_targets(obs, actions, y))
    }
    fn sync_target(&mut self) {
        each!(self, l => l.sync_target())
    }
    fn to_record(&self) -> Result<LearnerRecord> {
        each!(self, l => l.to_record())
    }
    fn load_record(&mut self, r: &LearnerRecord) -> Result<()> {
        each!(self, l => l.load_record(r))
    }
}

/// Episodic backward update (Lee et al., NeurIPS 2019, algorithm 2): the targets of a whole
/// sampled episode, computed from its end with the target network and diffusion factor beta,
/// then consumed one minibatch per update from the end backward.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EbuCursor {
    obs: Vec<f32>,
    actions: Vec<i64>,
    targets: Vec<f32>,
    /// Transitions of this episode not yet trained on (they are the first `left`).
    left: usize,
}

/// The backward targets of one episode.
///
/// With Q~ = Q_target(s_{k+1}, .) for every transition k: y_T = r_T (+ gamma max Q~_T if the
/// episode was truncated), and going back, Q~_k[a_{k+1}] = beta y_{k+1} + (1 - beta) Q~_k[a_{k+1}],
/// y_k = r_k + gamma max Q~_k. beta = 1 is a pure Monte-Carlo-like backward sweep, beta = 0 the
/// one-step DQN target.
pub fn ebu_targets(
    episode: &[&Transition<Obs>],
    next_q: &[f32],
    gamma: f32,
    beta: f32,
) -> Vec<f32> {
    let t = episode.len();
    let mut y = vec![0.0f32; t];
    for k in (0..t).rev() {
        let tr = episode[k];
        y[k] = if tr.terminal {
            tr.reward
        } else {
            let mut q = [next_q[2 * k], next_q[2 * k + 1]];
            if k + 1 < t {
                let a = episode[k + 1].action as usize;
                q[a] = beta * y[k + 1] + (1.0 - beta) * q[a];
            }
            tr.reward + gamma * q[0].max(q[1])
        };
    }
    y
}

impl EbuCursor {
    /// The next minibatch of targets, sampling (and computing) a new episode when the current
    /// one is used up. `None` while the memory has no finished episode.
    fn next_batch(
        &mut self,
        replay: &ReplayMemory<Obs>,
        learner: &NetLearner,
        config: &TrainConfig,
        rng: &mut impl Rng,
    ) -> Option<(usize, usize)> {
        if self.left == 0 {
            let ep = replay.sample_episode(rng)?;
            let next: Vec<f32> = ep.iter().flat_map(|t| t.next_state).collect();
            let next_q = learner.target_q_values(&next, ep.len());
            self.targets = ebu_targets(&ep, &next_q, config.gamma as f32, config.ebu_beta as f32);
            self.obs = ep.iter().flat_map(|t| t.state).collect();
            self.actions = ep.iter().map(|t| t.action as i64).collect();
            self.left = ep.len();
        }
        let end = self.left;
        let start = end.saturating_sub(config.batch_size);
        self.left = start;
        Some((start, end))
    }
}

/// `n` transitions drawn uniformly from the replay memory, as a batch.
fn sample_batch(replay: &ReplayMemory<Obs>, n: usize, rng: &mut impl Rng) -> Batch {
    let mut b = Batch::default();
    for t in replay.sample(n, rng) {
        b.obs.extend(t.state);
        b.actions.push(t.action as i64);
        b.rewards.push(t.reward);
        b.next_obs.extend(t.next_state);
        b.not_done.push(if t.terminal { 0.0 } else { 1.0 });
    }
    b
}

/// Everything a network run needs to continue exactly where it stopped.
#[derive(Serialize, Deserialize)]
struct NetCheckpoint {
    agent: AgentKind,
    mode: LearnMode,
    episode: u64,
    total_steps: u64,
    updates: u64,
    wall_s: f64,
    learner: LearnerRecord,
    rng: Pcg64Mcg,
    course: Course,
    replay: ReplayMemory<Obs>,
    ebu: EbuCursor,
}

struct State {
    learner: NetLearner,
    episode: u64,
    total_steps: u64,
    updates: u64,
    wall_s: f64,
    rng: Pcg64Mcg,
    course: Course,
    replay: ReplayMemory<Obs>,
    ebu: EbuCursor,
}

impl State {
    fn fresh(config: &TrainConfig) -> Result<State> {
        let env = config.train_env();
        Ok(State {
            learner: NetLearner::new(config)?,
            episode: 0,
            total_steps: 0,
            updates: 0,
            wall_s: 0.0,
            rng: Pcg64Mcg::seed_from_u64(config.seed ^ 0xa11c_e5ee_d000_0001),
            course: Course::new(env.physics, &env.course, config.seed),
            replay: ReplayMemory::new(config.replay_capacity),
            ebu: EbuCursor::default(),
        })
    }

    /// Writes the checkpoint of this episode (and prunes old ones), or with `best` the run's
    /// best model so far (`checkpoints/best.ckpt`, kept beside the latest).
    fn save(&self, run: &RunDir, config: &TrainConfig, best: bool) -> Result<()> {
        let ck = NetCheckpoint {
            agent: config.agent,
            mode: config.mode,
            episode: self.episode,
            total_steps: self.total_steps,
            updates: self.updates,
            wall_s: self.wall_s,
            learner: self.learner.to_record()?,
            rng: self.rng.clone(),
            course: self.course.clone(),
            replay: self.replay.clone(),
            ebu: self.ebu.clone(),
        };
        run.save_checkpoint(Kind::Network, &ck, self.episode, best)
    }

    fn load(path: &Path, config: &TrainConfig) -> Result<State> {
        let ck: NetCheckpoint = checkpoint::load(path, Kind::Network)?;
        if ck.agent != config.agent || ck.mode != config.mode {
            return Err(Error::invalid(format!(
                "{}: the checkpoint holds a {} agent in {:?} mode, but the run's config asks for {} in {:?} mode",
                path.display(),
                ck.agent.name(),
                ck.mode,
                config.agent.name(),
                config.mode
            )));
        }
        let mut learner = NetLearner::new(config)?;
        learner
            .load_record(&ck.learner)
            .map_err(|e| Error::invalid(format!("{}: {e}", path.display())))?;
        Ok(State {
            learner,
            episode: ck.episode,
            total_steps: ck.total_steps,
            updates: ck.updates,
            wall_s: ck.wall_s,
            rng: ck.rng,
            course: ck.course,
            replay: ck.replay,
            ebu: ck.ebu,
        })
    }
}

/// The policy stored in a network checkpoint.
pub fn load_policy(path: &Path, config: &TrainConfig) -> Result<(NetPolicy, u64)> {
    let state = State::load(path, config)?;
    Ok((state.learner.policy(), state.episode))
}

/// Trains a network agent in `run` from `resume_from` (a checkpoint) or from scratch.
pub fn run(
    run: &RunDir,
    config: &TrainConfig,
    resume_from: Option<&Path>,
    show_progress: bool,
) -> Result<TrainOutcome> {
    install_stop_handler();
    let mut state = match resume_from {
        Some(p) => State::load(p, config)?,
        None => State::fresh(config)?,
    };
    let mut env = Env::from_course(config.train_env(), state.course.clone());
    let mut log = EpisodeLog::open(run)?;
    let mut memory: EpisodeMemory<Obs> = EpisodeMemory::new();
    let (session_start, wall_before) = (Instant::now(), state.wall_s);
    let mut last_line = Instant::now();
    let bar = crate::train::progress_bar(config, state.episode, show_progress);
    let plain = show_progress && !std::io::stderr().is_terminal();
    let (mut last_report, mut reported) = (Instant::now(), (state.total_steps, state.updates));
    let mut interrupted = false;

    while state.episode < config.episodes {
        if STOP.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        let started = Instant::now();
        memory.clear();
        let (mut ret, mut loss_sum, mut loss_n) = (0.0f64, 0.0f64, 0u64);
        let mut epsilon;
        let mut obs = normalize_features(env.features());
        let last = loop {
            epsilon = config.net_epsilon_at(state.total_steps);
            let q = state.learner.q_values(&obs, 1);
            let a = epsilon_greedy(
                [q[0] as f64, q[1] as f64],
                epsilon,
                config.flap_prob,
                &mut state.rng,
            );
            let step = env.step(a);
            state.total_steps += 1;
            ret += step.reward as f64;
            let next = normalize_features(step.observation);
            memory.push(Transition {
                state: obs,
                action: a.index() as u8,
                reward: step.reward,
                next_state: next,
                next_action: 0,
                terminal: step.terminated,
            });
            let due = state.total_steps >= config.learning_starts
                && state.total_steps % config.train_every == 0;
            if due && config.mode != LearnMode::Paper {
                let loss = match config.mode {
                    LearnMode::Dqn if !state.replay.is_empty() => {
                        let b = sample_batch(&state.replay, config.batch_size, &mut state.rng);
                        Some(state.learner.train_dqn(&b))
                    }
                    LearnMode::Ebu => state
                        .ebu
                        .next_batch(&state.replay, &state.learner, config, &mut state.rng)
                        .map(|(s, e)| {
                            let c = &state.ebu;
                            state.learner.train_on_targets(
                                &c.obs[3 * s..3 * e],
                                &c.actions[s..e],
                                &c.targets[s..e],
                            )
                        }),
                    _ => None,
                };
                if let Some(l) = loss {
                    (loss_sum, loss_n) = (loss_sum + l as f64, loss_n + 1);
                    state.updates += 1;
                    if state.updates % config.target_every == 0 {
                        state.learner.sync_target();
                    }
                }
            }
            if step.terminated || step.truncated {
                break step;
            }
            obs = next;
        };
        let n = memory.len();
        for (i, t) in memory.as_slice().iter().enumerate() {
            state.replay.push(*t, i + 1 == n);
        }
        if config.mode == LearnMode::Paper && state.total_steps >= config.learning_starts {
            // The paper's method: one gradient step per transition, detached targets.
            let order: Vec<&Transition<Obs>> = match config.order {
                Order::Forward => memory.as_slice().iter().collect(),
                Order::Backward => memory.as_slice().iter().rev().collect(),
            };
            for t in order {
                let b = Batch {
                    obs: t.state.to_vec(),
                    actions: vec![t.action as i64],
                    rewards: vec![t.reward],
                    next_obs: t.next_state.to_vec(),
                    not_done: vec![if t.terminal { 0.0 } else { 1.0 }],
                };
                let l = state.learner.train_dqn(&b);
                (loss_sum, loss_n) = (loss_sum + l as f64, loss_n + 1);
                state.updates += 1;
                if state.updates % config.target_every == 0 {
                    state.learner.sync_target();
                }
            }
        }
        let mean_loss = (loss_n > 0).then(|| loss_sum / loss_n as f64);
        if let Some(l) = mean_loss.filter(|l| !l.is_finite()) {
            return Err(Error::invalid(format!(
                "the loss became {l} in episode {}: stopping; the last good checkpoint is kept",
                state.episode + 1
            )));
        }

        state.episode += 1;
        state.wall_s = wall_before + session_start.elapsed().as_secs_f64();
        let row = EpisodeRow {
            episode: state.episode,
            steps: n as u64,
            score: last.score,
            ret,
            epsilon,
            lr: config.net_lr,
            table_states: 0,
            truncated: last.truncated,
            loss: mean_loss,
            updates: state.updates,
            wall_s: state.wall_s,
            sps: n as f64 / started.elapsed().as_secs_f64().max(1e-9),
        };
        state.course = env.course().clone();
        log.episode(
            &row,
            config,
            || evaluate_run(&Agent::Net(state.learner.policy()), config),
            |best| state.save(run, config, best),
        )?;
        env.reset(None);
        let since = last_report.elapsed().as_secs_f64();
        if since > 0.25 || state.episode == config.episodes {
            let msg = format!(
                "{:.0} env steps/s | {:.0} updates/s | last-100 mean {:.1} max {} | eps {:.3} | loss {}",
                (state.total_steps - reported.0) as f64 / since,
                (state.updates - reported.1) as f64 / since,
                log.recent.mean(),
                log.recent.max(),
                epsilon,
                mean_loss.map_or("-".into(), |l| format!("{l:.4}"))
            );
            bar.set_position(state.episode);
            bar.set_message(msg.clone());
            if plain && last_line.elapsed().as_secs() >= 10 {
                eprintln!("episode {}/{}: {msg}", state.episode, config.episodes);
                last_line = Instant::now();
            }
            (last_report, reported) = (Instant::now(), (state.total_steps, state.updates));
        }
    }
    bar.finish_and_clear();
    log.finish(
        (state.episode, state.wall_s, state.total_steps),
        interrupted,
        || evaluate_run(&Agent::Net(state.learner.policy()), config),
        || state.save(run, config, false),
    )
}

/// The evaluation protocol for a network: all courses played at once, one batched forward pass
/// per step; each env's first episode counts.
pub fn evaluate(
    policy: &NetPolicy,
    config: &TrainConfig,
    episodes: u32,
    max_score: u32,
) -> EvalReport {
    let n = episodes as usize;
    let mut venv = VecEnv::with_threads(&config.eval_env(max_score), n, EVAL_SEED_BASE, false, 1);
    let mut scores: Vec<Option<u32>> = vec![None; n];
    let mut rng = Pcg64Mcg::seed_from_u64(EVAL_SEED_BASE ^ 0x5eed_7135);
    let mut actions = vec![Action::Idle; n];
    let scale = crate::model::FEATURE_SCALE;
    while scores.iter().any(Option::is_none) {
        let obs: Vec<f32> = venv
            .features()
            .chunks(3)
            .flat_map(|f| [f[0] * scale[0], f[1] * scale[1], f[2] * scale[2]])
            .collect();
        let q = policy.q_values(&obs, n);
        for (i, a) in actions.iter_mut().enumerate() {
            *a = epsilon_greedy(
                [q[2 * i] as f64, q[2 * i + 1] as f64],
                0.0,
                config.flap_prob,
                &mut rng,
            );
        }
        venv.step(&actions);
        for e in venv.ended() {
            scores[e.env].get_or_insert(e.score);
        }
    }
    EvalReport::from_scores(
        scores.into_iter().map(Option::unwrap).collect(),
        max_score,
        config.physics.name(),
    )
}

/// Rewrites the network checkpoint `src` as `dst` without its replay memory: a few KB that
/// evaluate, watch and resume (with an empty memory) like the original.
pub fn write_without_replay(src: &Path, dst: &Path) -> Result<()> {
    let mut ck: NetCheckpoint = checkpoint::load(src, Kind::Network)?;
    ck.replay = ReplayMemory::new(ck.replay.capacity());
    ck.ebu = EbuCursor::default();
    checkpoint::save(dst, Kind::Network, &ck)
}
