//! The Q-network agent: `--envs` games played side by side, one batched forward pass per step,
//! each step into the replay memory, and the updates of its learning mode (paper, dqn, ebu) as
//! they fall due. Checkpoints hold the games in progress, so a resume on a CPU backend is exact.

use crate::timing::{Part, time};
use std::path::Path;

use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use super::checkpoint::{self, NetCheckpoint, NetCheckpointRef};
use super::ebu::{EbuCursor, Sweep, batch_of};
use super::learner::Learner;
use super::replay::Replay;
use super::{LearnMode, NetConfig, NetPolicy};
use crate::agents::{
    Agent, AgentKind, AnyPolicy, Contents, Counters, Ended, Input, epsilon_greedy,
};
use crate::checkpoint::Kind;
use crate::error::{Error, Result};
use crate::metrics::EpisodeRow;
use crate::named::Named;
use crate::replay::Order;
use crate::sim::{Course, Env, EnvConfig};

/// One env of the agent and the episode it is playing (stored in checkpoints: the fields keep
/// their order).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Player {
    env: Env,
    /// The episode's id in the replay memory.
    episode: u64,
    steps: u64,
    ret: f64,
    loss_sum: f64,
    loss_n: u64,
    epsilon: f64,
    /// Training seconds when the episode began.
    wall_start: f64,
}

impl Player {
    /// Env `i` of a run: env 0 plays the run's own course (seeded with the run's seed), env
    /// `i` the course of seed + i.
    fn new(spec: &EnvConfig, seed: u64, i: usize, replay: &mut Replay, wall_s: f64) -> Player {
        let course = Course::new(spec.physics, &spec.course, seed.wrapping_add(i as u64));
        Player::on_course(Env::from_course(spec.clone(), course), replay, wall_s)
    }

    /// The episode's id in the replay memory.
    pub(super) fn episode(&self) -> u64 {
        self.episode
    }

    /// The env it plays, as it stands.
    pub(super) fn env(&self) -> &Env {
        &self.env
    }

    fn on_course(env: Env, replay: &mut Replay, wall_s: f64) -> Player {
        let episode = replay.begin(env.game());
        Player {
            env,
            episode,
            steps: 0,
            ret: 0.0,
            loss_sum: 0.0,
            loss_n: 0,
            epsilon: 0.0,
            wall_start: wall_s,
        }
    }
}

/// A Q-network agent.
pub struct NetAgent {
    agent: AgentKind,
    config: NetConfig,
    flap_prob: f64,
    learner: Learner,
    input: Input,
    rng: Pcg64Mcg,
    replay: Replay,
    ebu: EbuCursor,
    players: Vec<Player>,
    /// The mean loss of the episode that ended last (for the progress line).
    last_loss: Option<f64>,
    /// Reused buffer of the acting forward pass's inputs.
    inputs: Vec<f32>,
}

impl NetAgent {
    /// A fresh agent: networks initialized from `seed`, `config.envs` games on the courses of
    /// `seed`, `seed + 1`, ...
    pub fn new(
        agent: AgentKind,
        config: &NetConfig,
        env: &EnvConfig,
        seed: u64,
        flap_prob: f64,
    ) -> Result<NetAgent> {
        let input = config.input(agent);
        let mut replay = Replay::new(input, config.replay_capacity);
        let players = (0..config.envs)
            .map(|i| Player::new(env, seed, i, &mut replay, 0.0))
            .collect();
        Ok(NetAgent {
            agent,
            config: config.clone(),
            flap_prob,
            learner: config.learner(agent, seed)?,
            input,
            // Exploration has its own stream, apart from the courses'.
            rng: Pcg64Mcg::seed_from_u64(seed ^ 0xa11c_e5ee_d000_0001),
            replay,
            ebu: EbuCursor::default(),
            players,
            last_loss: None,
            inputs: Vec::new(),
        })
    }

    /// The agent stored in the checkpoint at `path`, checked against the run's config, with the
    /// run's counters and the rows of episodes that ended past its target.
    pub fn load(
        path: &Path,
        agent: AgentKind,
        config: &NetConfig,
        env: &EnvConfig,
        seed: u64,
        flap_prob: f64,
    ) -> Result<(NetAgent, Counters, Vec<Ended>)> {
        let ck = checkpoint::load(path)?;
        NetAgent::from_checkpoint(ck, path, agent, config, env, seed, flap_prob)
    }

    /// [`NetAgent::load`] of a checkpoint already read (`path` names it in errors).
    pub fn from_checkpoint(
        ck: NetCheckpoint,
        path: &Path,
        agent: AgentKind,
        config: &NetConfig,
        env: &EnvConfig,
        seed: u64,
        flap_prob: f64,
    ) -> Result<(NetAgent, Counters, Vec<Ended>)> {
        let input = config.input(agent);
        if ck.agent != agent || ck.mode != config.mode || ck.input != input {
            return Err(Error::invalid(format!(
                "{}: the checkpoint holds a {} agent on {:?} in {:?} mode, but the run's config asks for {} on {:?} in {:?} mode",
                path.display(),
                ck.agent.name(),
                ck.input,
                ck.mode,
                agent.name(),
                input,
                config.mode
            )));
        }
        let mut learner = config.learner(agent, seed)?;
        learner
            .load_record(&ck.learner)
            .map_err(|e| Error::invalid(format!("{}: {e}", path.display())))?;
        let mut replay = ck.replay;
        // Games in progress go on if the memory holds their episodes; otherwise (a checkpoint
        // without its replay memory, or of an older format) each env starts a new episode.
        let mut players: Vec<Player> = ck
            .players
            .into_iter()
            .map(|mut p| {
                p.env.set_frame_skip(env.frame_skip);
                if replay.index_of(p.episode).is_some() {
                    p
                } else {
                    let mut env = p.env;
                    env.reset(None);
                    Player::on_course(env, &mut replay, ck.wall_s)
                }
            })
            .collect();
        if players.is_empty() {
            // An older format: one env, which goes on with the checkpoint's course.
            players = (0..config.envs)
                .map(|i| match (i, &ck.legacy_course) {
                    (0, Some(c)) => {
                        let env = Env::from_course(env.clone(), c.clone());
                        Player::on_course(env, &mut replay, ck.wall_s)
                    }
                    _ => Player::new(env, seed, i, &mut replay, ck.wall_s),
                })
                .collect();
        }
        if players.len() != config.envs {
            return Err(Error::invalid(format!(
                "{}: the checkpoint holds {} envs, but the run's config asks for {}",
                path.display(),
                players.len(),
                config.envs
            )));
        }
        let counters = Counters {
            episode: ck.episode,
            env_steps: ck.total_steps,
            updates: ck.updates,
            wall_s: ck.wall_s,
        };
        let agent = NetAgent {
            agent,
            config: config.clone(),
            flap_prob,
            learner,
            input,
            rng: ck.rng,
            replay,
            ebu: ck.ebu,
            players,
            last_loss: None,
            inputs: Vec::new(),
        };
        Ok((agent, counters, ck.pending))
    }

    /// The learner (online and target networks, optimizer).
    pub fn learner(&self) -> &Learner {
        &self.learner
    }

    /// One gradient step of the learning mode, when one is due after this env step; its loss.
    fn learn_step(&mut self, counters: &mut Counters) -> Option<f32> {
        let c = &self.config;
        let due = counters.env_steps >= c.learning_starts
            && counters.env_steps.is_multiple_of(c.train_every);
        if !due {
            return None;
        }
        self.learner.set_lr(c.lr_at(counters.env_steps));
        let loss = match c.mode {
            LearnMode::Paper => None,
            LearnMode::Dqn => {
                let batch = time(Part::Memory, || {
                    let slots = self.replay.sample(c.batch_size, &mut self.rng);
                    (!slots.is_empty()).then(|| batch_of(&self.replay, &slots))
                });
                batch.map(|b| time(Part::Update, || self.learner.train_dqn(&b)))
            }
            LearnMode::Ebu => {
                let sweep = Sweep {
                    batch_size: c.batch_size,
                    gamma: c.gamma as f32,
                    beta: c.ebu_beta as f32,
                    advantage_alpha: c.advantage_alpha as f32,
                    shift: c.augment_shift,
                    draw: counters.updates,
                };
                let batch = time(Part::Targets, || {
                    self.ebu
                        .next_batch(&self.replay, &self.learner, sweep, &mut self.rng)
                });
                batch.map(|b| {
                    time(Part::Update, || {
                        self.learner
                            .train_on_targets(&b.obs, &b.actions, &b.targets)
                    })
                })
            }
        }?;
        time(Part::Update, || self.after_update(counters));
        Some(loss)
    }

    fn after_update(&mut self, counters: &mut Counters) {
        counters.updates += 1;
        let c = &self.config;
        self.learner
            .update_target(counters.updates, c.target_tau, c.target_every);
    }

    /// The paper's method after an episode (`id` in the replay memory): one gradient step per
    /// transition of it, in `order`, with detached targets. The losses.
    fn learn_paper(&mut self, counters: &mut Counters, id: u64) -> Vec<f32> {
        let Some(ep) = self.replay.index_of(id) else {
            return Vec::new();
        };
        self.learner.set_lr(self.config.lr_at(counters.env_steps));
        let steps: Vec<usize> = match self.config.order {
            Order::Forward => (0..self.replay.steps(ep)).collect(),
            Order::Backward => (0..self.replay.steps(ep)).rev().collect(),
        };
        steps
            .into_iter()
            .map(|t| {
                let batch = time(Part::Memory, || batch_of(&self.replay, &[(ep, t)]));
                time(Part::Update, || {
                    let loss = self.learner.train_dqn(&batch);
                    self.after_update(counters);
                    loss
                })
            })
            .collect()
    }
}

impl Agent for NetAgent {
    /// One step of every env: one batched forward pass, each env's epsilon-greedy action, its
    /// step into the replay memory and the updates due after it.
    fn play(&mut self, counters: &mut Counters) -> Result<Vec<Ended>> {
        let q = time(Part::Act, || {
            self.inputs.clear();
            for p in &self.players {
                self.replay.write_latest_input(p.episode, &mut self.inputs);
            }
            self.learner.q_values(&self.inputs, self.players.len())
        });
        let mut ended = Vec::new();
        for i in 0..self.players.len() {
            let epsilon = self.config.epsilon_at(counters.env_steps);
            let qi = [q[2 * i] as f64, q[2 * i + 1] as f64];
            let a = epsilon_greedy(qi, epsilon, self.flap_prob, &mut self.rng);
            let p = &mut self.players[i];
            let step = time(Part::Game, || p.env.step(a));
            let end = step.terminated || step.truncated;
            time(Part::Memory, || {
                self.replay.push(
                    p.episode,
                    p.env.game(),
                    (a, step.reward),
                    step.terminated,
                    end,
                )
            });
            (p.steps, p.ret, p.epsilon) = (p.steps + 1, p.ret + step.reward as f64, epsilon);
            counters.env_steps += 1;
            if let Some(l) = self.learn_step(counters) {
                let p = &mut self.players[i];
                (p.loss_sum, p.loss_n) = (p.loss_sum + l as f64, p.loss_n + 1);
            }
            if !end {
                continue;
            }
            if self.config.mode == LearnMode::Paper
                && counters.env_steps >= self.config.learning_starts
            {
                let id = self.players[i].episode;
                for l in self.learn_paper(counters, id) {
                    let p = &mut self.players[i];
                    (p.loss_sum, p.loss_n) = (p.loss_sum + l as f64, p.loss_n + 1);
                }
            }
            let p = &self.players[i];
            let mean_loss = (p.loss_n > 0).then(|| p.loss_sum / p.loss_n as f64);
            if let Some(l) = mean_loss.filter(|l| !l.is_finite()) {
                return Err(Error::invalid(format!(
                    "the loss became {l} in an episode after {}: stopping; the last good checkpoint is kept",
                    counters.episode
                )));
            }
            self.last_loss = mean_loss.or(self.last_loss);
            let row = EpisodeRow {
                episode: 0,
                steps: p.steps,
                score: step.score,
                ret: p.ret,
                epsilon: p.epsilon,
                lr: self.config.lr_at(counters.env_steps),
                table_states: 0,
                truncated: step.truncated,
                loss: mean_loss,
                updates: counters.updates,
                wall_s: 0.0,
                sps: 0.0,
            };
            ended.push(Ended {
                row,
                wall_start: p.wall_start,
            });
            let mut env = p.env.clone();
            env.reset(None);
            self.players[i] = Player::on_course(env, &mut self.replay, counters.wall_s);
        }
        Ok(ended)
    }

    fn policy(&self) -> AnyPolicy {
        AnyPolicy::Net(Box::new(NetPolicy::of(
            &self.learner,
            self.input,
            self.config.policy_net,
            self.flap_prob,
        )))
    }

    fn status(&self, counters: &Counters) -> String {
        format!(
            "eps {:.3} | loss {}",
            self.config.epsilon_at(counters.env_steps),
            self.last_loss.map_or("-".into(), |l| format!("{l:.4}"))
        )
    }

    /// The replay memory is left out of a policy's checkpoint, and of every one without
    /// `checkpoint_replay`.
    fn save(
        &self,
        path: &Path,
        counters: &Counters,
        pending: &[Ended],
        contents: Contents,
    ) -> Result<()> {
        let (empty, no_cursor);
        let (replay, ebu) = if !self.config.checkpoint_replay || contents == Contents::Policy {
            (empty, no_cursor) = (self.replay.emptied(), EbuCursor::default());
            (&empty, &no_cursor)
        } else {
            (&self.replay, &self.ebu)
        };
        let ck = NetCheckpointRef {
            agent: self.agent,
            mode: self.config.mode,
            input: self.input,
            episode: counters.episode,
            total_steps: counters.env_steps,
            updates: counters.updates,
            wall_s: counters.wall_s,
            learner: self.learner.to_record()?,
            rng: &self.rng,
            replay,
            ebu,
            players: &self.players,
            pending,
        };
        crate::checkpoint::save(path, Kind::Network, &ck)
    }
}
