//! The Q-network agents: linear and FFNN on the paper's features, the paper's CNN on 80 x 80
//! frames. What they see ([`input`]), their policy and its evaluation ([`policy`]), their
//! learner and batches ([`learn`]), checkpoints ([`checkpoint`]), and the training loop of the
//! three learning modes (paper, dqn, ebu) below.
//!
//! `--envs` games are played side by side, one batched forward pass per step; checkpoints hold
//! the games in progress, so a resume on a CPU backend is exact.

use std::io::IsTerminal;
use std::path::Path;
use std::sync::atomic::Ordering;
use std::time::Instant;

use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

mod checkpoint;
mod input;
mod learn;
mod policy;

pub use input::{Input, Replay, Stacks};
pub use learn::{EbuCursor, NetLearner, TargetBatch, batch_of, ebu_targets};
pub use policy::{NetModel, NetPolicy, evaluate};

use crate::agent::Agent;
use crate::baseline::epsilon_greedy;
use crate::checkpoint::Kind;
use crate::config::{LearnMode, TrainConfig};
use crate::error::{Error, Result};
use crate::eval::evaluate_run;
use crate::metrics::EpisodeRow;
use crate::replay::Order;
use crate::run::RunDir;
use crate::sim::{Course, Env};
use crate::train::{EpisodeLog, STOP, TrainOutcome, install_stop_handler};
use checkpoint::{NetCheckpoint, NetCheckpointRef};

/// A finished episode's row, numbered and timed when it is recorded.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Ended {
    row: EpisodeRow,
    /// Training seconds when the episode began.
    wall_start: f64,
}

/// One env of the trainer and the episode it is playing.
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
    fn new(config: &TrainConfig, i: usize, replay: &mut Replay, wall_s: f64) -> Player {
        let spec = config.train_env();
        let course = Course::new(
            spec.physics,
            &spec.course,
            config.seed.wrapping_add(i as u64),
        );
        Player::on_course(Env::from_course(spec, course), replay, wall_s)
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

struct State {
    learner: NetLearner,
    input: Input,
    episode: u64,
    total_steps: u64,
    updates: u64,
    wall_s: f64,
    rng: Pcg64Mcg,
    replay: Replay,
    ebu: EbuCursor,
    players: Vec<Player>,
    /// Episodes that ended in the step that reached the run's target, not yet recorded (a
    /// resume to a larger target records them first).
    pending: Vec<Ended>,
}

impl State {
    fn fresh(config: &TrainConfig) -> Result<State> {
        let input = Input::of(config);
        let mut replay = Replay::new(input, config.replay_capacity);
        let players = (0..config.envs)
            .map(|i| Player::new(config, i, &mut replay, 0.0))
            .collect();
        Ok(State {
            learner: NetLearner::new(config)?,
            input,
            episode: 0,
            total_steps: 0,
            updates: 0,
            wall_s: 0.0,
            rng: Pcg64Mcg::seed_from_u64(config.seed ^ 0xa11c_e5ee_d000_0001),
            replay,
            ebu: EbuCursor::default(),
            players,
            pending: Vec::new(),
        })
    }

    /// Writes the checkpoint of this episode (and prunes old ones), or with `best` the run's
    /// best model so far (`checkpoints/best.ckpt`, kept beside the latest, without the replay
    /// memory).
    fn save(&self, run: &RunDir, config: &TrainConfig, best: bool) -> Result<()> {
        let (empty, no_cursor);
        let (replay, ebu) = if config.no_checkpoint_replay || best {
            (empty, no_cursor) = (self.replay.emptied(), EbuCursor::default());
            (&empty, &no_cursor)
        } else {
            (&self.replay, &self.ebu)
        };
        let ck = NetCheckpointRef {
            agent: config.agent,
            mode: config.mode,
            input: self.input,
            episode: self.episode,
            total_steps: self.total_steps,
            updates: self.updates,
            wall_s: self.wall_s,
            learner: self.learner.to_record()?,
            rng: &self.rng,
            replay,
            ebu,
            players: &self.players,
            pending: &self.pending,
        };
        run.save_checkpoint(Kind::Network, &ck, self.episode, best)
    }

    fn load(path: &Path, config: &TrainConfig) -> Result<State> {
        let ck: NetCheckpoint = checkpoint::load(path)?;
        let input = Input::of(config);
        if ck.agent != config.agent || ck.mode != config.mode || ck.input != input {
            return Err(Error::invalid(format!(
                "{}: the checkpoint holds a {} agent on {:?} in {:?} mode, but the run's config asks for {} on {:?} in {:?} mode",
                path.display(),
                ck.agent.name(),
                ck.input,
                ck.mode,
                config.agent.name(),
                input,
                config.mode
            )));
        }
        let mut learner = NetLearner::new(config)?;
        learner
            .load_record(&ck.learner)
            .map_err(|e| Error::invalid(format!("{}: {e}", path.display())))?;
        let mut replay = ck.replay;
        // Games in progress go on if the memory holds their episodes; otherwise (a checkpoint
        // without its replay memory, or of an older format) each env starts a new episode.
        let mut players: Vec<Player> = ck
            .players
            .into_iter()
            .map(|p| {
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
                        let env = Env::from_course(config.train_env(), c.clone());
                        Player::on_course(env, &mut replay, ck.wall_s)
                    }
                    _ => Player::new(config, i, &mut replay, ck.wall_s),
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
        Ok(State {
            learner,
            input,
            episode: ck.episode,
            total_steps: ck.total_steps,
            updates: ck.updates,
            wall_s: ck.wall_s,
            rng: ck.rng,
            replay,
            ebu: ck.ebu,
            players,
            pending: ck.pending,
        })
    }

    /// One gradient step of the learning mode, when one is due after this env step; its loss.
    fn learn_step(&mut self, config: &TrainConfig) -> Option<f32> {
        let due = self.total_steps >= config.learning_starts
            && self.total_steps.is_multiple_of(config.train_every);
        if !due {
            return None;
        }
        self.learner.set_lr(config.net_lr_at(self.total_steps));
        let loss = match config.mode {
            LearnMode::Paper => None,
            LearnMode::Dqn => {
                let slots = self.replay.sample(config.batch_size, &mut self.rng);
                (!slots.is_empty()).then(|| self.learner.train_dqn(&batch_of(&self.replay, &slots)))
            }
            LearnMode::Ebu => self
                .ebu
                .next_batch(&self.replay, &self.learner, config, &mut self.rng)
                .map(|b| {
                    self.learner
                        .train_on_targets(&b.obs, &b.actions, &b.targets)
                }),
        }?;
        self.after_update(config);
        Some(loss)
    }

    fn after_update(&mut self, config: &TrainConfig) {
        self.updates += 1;
        self.learner
            .update_target(self.updates, config.target_tau, config.target_every);
    }

    /// The paper's method after an episode (`id` in the replay memory): one gradient step per
    /// transition of it, in `--order`, with detached targets. The losses.
    fn learn_paper(&mut self, config: &TrainConfig, id: u64) -> Vec<f32> {
        let Some(ep) = self.replay.index_of(id) else {
            return Vec::new();
        };
        self.learner.set_lr(config.net_lr_at(self.total_steps));
        let steps: Vec<usize> = match config.order {
            Order::Forward => (0..self.replay.steps(ep)).collect(),
            Order::Backward => (0..self.replay.steps(ep)).rev().collect(),
        };
        steps
            .into_iter()
            .map(|t| {
                let loss = self.learner.train_dqn(&batch_of(&self.replay, &[(ep, t)]));
                self.after_update(config);
                loss
            })
            .collect()
    }

    /// One step of every env: one batched forward pass, each env's epsilon-greedy action, its
    /// step into the replay memory and the updates due after it. The rows of the episodes that
    /// ended (their envs already started the next).
    fn step_all(&mut self, config: &TrainConfig, inputs: &mut Vec<f32>) -> Result<Vec<Ended>> {
        inputs.clear();
        for p in &self.players {
            self.replay.write_latest_input(p.episode, inputs);
        }
        let q = self.learner.q_values(inputs, self.players.len());
        let mut ended = Vec::new();
        for i in 0..self.players.len() {
            let epsilon = config.net_epsilon_at(self.total_steps);
            let qi = [q[2 * i] as f64, q[2 * i + 1] as f64];
            let a = epsilon_greedy(qi, epsilon, config.flap_prob, &mut self.rng);
            let p = &mut self.players[i];
            let step = p.env.step(a);
            let end = step.terminated || step.truncated;
            let game = p.env.game();
            self.replay
                .push(p.episode, game, (a, step.reward), step.terminated, end);
            (p.steps, p.ret, p.epsilon) = (p.steps + 1, p.ret + step.reward as f64, epsilon);
            self.total_steps += 1;
            if let Some(l) = self.learn_step(config) {
                let p = &mut self.players[i];
                (p.loss_sum, p.loss_n) = (p.loss_sum + l as f64, p.loss_n + 1);
            }
            if !end {
                continue;
            }
            if config.mode == LearnMode::Paper && self.total_steps >= config.learning_starts {
                let id = self.players[i].episode;
                for l in self.learn_paper(config, id) {
                    let p = &mut self.players[i];
                    (p.loss_sum, p.loss_n) = (p.loss_sum + l as f64, p.loss_n + 1);
                }
            }
            let p = &self.players[i];
            let mean_loss = (p.loss_n > 0).then(|| p.loss_sum / p.loss_n as f64);
            if let Some(l) = mean_loss.filter(|l| !l.is_finite()) {
                return Err(Error::invalid(format!(
                    "the loss became {l} in an episode after {}: stopping; the last good checkpoint is kept",
                    self.episode
                )));
            }
            let row = EpisodeRow {
                episode: 0,
                steps: p.steps,
                score: step.score,
                ret: p.ret,
                epsilon: p.epsilon,
                lr: config.net_lr_at(self.total_steps),
                table_states: 0,
                truncated: step.truncated,
                loss: mean_loss,
                updates: self.updates,
                wall_s: 0.0,
                sps: 0.0,
            };
            ended.push(Ended {
                row,
                wall_start: p.wall_start,
            });
            let mut env = p.env.clone();
            env.reset(None);
            self.players[i] = Player::on_course(env, &mut self.replay, self.wall_s);
        }
        Ok(ended)
    }
}

/// The policy stored in a network checkpoint.
pub fn load_policy(path: &Path, config: &TrainConfig) -> Result<(NetPolicy, u64)> {
    let state = State::load(path, config)?;
    Ok((
        state.learner.policy(state.input, config.policy_net),
        state.episode,
    ))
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
    let mut log = EpisodeLog::open(run)?;
    let (session_start, wall_before) = (Instant::now(), state.wall_s);
    let mut last_line = Instant::now();
    let bar = crate::train::progress_bar(config, state.episode, show_progress);
    let plain = show_progress && !std::io::stderr().is_terminal();
    let (mut last_report, mut reported) = (Instant::now(), (state.total_steps, state.updates));
    let mut interrupted = false;
    let mut inputs = Vec::new();
    let mut last_loss = None;

    while state.episode < config.episodes {
        if STOP.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        let mut ended = std::mem::take(&mut state.pending);
        if ended.is_empty() {
            ended = state.step_all(config, &mut inputs)?;
        }
        state.wall_s = wall_before + session_start.elapsed().as_secs_f64();
        let first = state.episode;
        for e in ended {
            if state.episode == config.episodes {
                state.pending.push(e);
                continue;
            }
            state.episode += 1;
            let row = EpisodeRow {
                episode: state.episode,
                wall_s: state.wall_s,
                sps: e.row.steps as f64 / (state.wall_s - e.wall_start).max(1e-9),
                ..e.row
            };
            last_loss = row.loss.or(last_loss);
            log.record(&row)?;
        }
        if state.episode > first {
            log.after(
                first,
                state.episode,
                config,
                || {
                    evaluate_run(
                        &Agent::Net(state.learner.policy(state.input, config.policy_net)),
                        config,
                    )
                },
                |best| state.save(run, config, best),
            )?;
        }
        let since = last_report.elapsed().as_secs_f64();
        if since > 0.25 || state.episode == config.episodes {
            let msg = format!(
                "{:.0} env steps/s | {:.0} updates/s | last-100 mean {:.1} max {} | eps {:.3} | loss {}",
                (state.total_steps - reported.0) as f64 / since,
                (state.updates - reported.1) as f64 / since,
                log.recent.mean(),
                log.recent.max(),
                config.net_epsilon_at(state.total_steps),
                last_loss.map_or("-".into(), |l: f64| format!("{l:.4}"))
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
        || {
            evaluate_run(
                &Agent::Net(state.learner.policy(state.input, config.policy_net)),
                config,
            )
        },
        || state.save(run, config, false),
    )
}

/// Rewrites the network checkpoint `src` as `dst` with its online network only: no replay
/// memory, target network or optimizer state (a few KB for the FFNN, ~130 KB for the CNN).
/// It evaluates and plays like the original; a resume from it starts with an empty memory, the
/// target as a copy of the online network, and fresh Adam moments.
pub fn write_without_replay(src: &Path, dst: &Path, target_network: bool) -> Result<()> {
    let ck = checkpoint::load(src)?;
    let learner = if target_network {
        ck.learner.target_as_policy().ok_or_else(|| {
            Error::invalid(format!(
                "{}: the checkpoint holds no target network",
                src.display()
            ))
        })?
    } else {
        ck.learner.policy_only()
    };
    let (replay, ebu) = (ck.replay.emptied(), EbuCursor::default());
    let small = NetCheckpointRef {
        agent: ck.agent,
        mode: ck.mode,
        input: ck.input,
        episode: ck.episode,
        total_steps: ck.total_steps,
        updates: ck.updates,
        wall_s: ck.wall_s,
        learner,
        rng: &ck.rng,
        replay: &replay,
        ebu: &ebu,
        players: &ck.players,
        pending: &ck.pending,
    };
    crate::checkpoint::save(dst, Kind::Network, &small)
}
