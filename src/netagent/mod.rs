//! The Q-network agents: linear and FFNN on the paper's features, the paper's CNN on 80 x 80
//! frames. What they see ([`input`]), their policy and its evaluation ([`policy`]), their
//! learner and batches ([`learn`]), checkpoints ([`checkpoint`]), and the training loop of the
//! three learning modes (paper, dqn, ebu) below.
//!
//! One env, checkpoints at episode boundaries (so a resume is exact on a CPU backend).

use std::io::IsTerminal;
use std::path::Path;
use std::sync::atomic::Ordering;
use std::time::Instant;

use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;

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

struct State {
    learner: NetLearner,
    input: Input,
    episode: u64,
    total_steps: u64,
    updates: u64,
    wall_s: f64,
    rng: Pcg64Mcg,
    course: Course,
    replay: Replay,
    ebu: EbuCursor,
}

impl State {
    fn fresh(config: &TrainConfig) -> Result<State> {
        let env = config.train_env();
        let input = Input::of(config);
        Ok(State {
            learner: NetLearner::new(config)?,
            input,
            episode: 0,
            total_steps: 0,
            updates: 0,
            wall_s: 0.0,
            rng: Pcg64Mcg::seed_from_u64(config.seed ^ 0xa11c_e5ee_d000_0001),
            course: Course::new(env.physics, &env.course, config.seed),
            replay: Replay::new(input, config.replay_capacity),
            ebu: EbuCursor::default(),
        })
    }

    /// Writes the checkpoint of this episode (and prunes old ones), or with `best` the run's
    /// best model so far (`checkpoints/best.ckpt`, kept beside the latest).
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
            course: &self.course,
            replay,
            ebu,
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
        Ok(State {
            learner,
            input,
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

    /// One gradient step of the learning mode, when one is due after this env step; its loss.
    fn learn_step(&mut self, config: &TrainConfig) -> Option<f32> {
        let due = self.total_steps >= config.learning_starts
            && self.total_steps % config.train_every == 0;
        if !due {
            return None;
        }
        let loss = match config.mode {
            LearnMode::Paper => None,
            LearnMode::Dqn => {
                let slots = self.replay.sample(config.batch_size, &mut self.rng);
                (!slots.is_empty())
                    .then(|| self.learner.train_dqn(&batch_of(&self.replay, &slots)))
            }
            LearnMode::Ebu => self
                .ebu
                .next_batch(&self.replay, &self.learner, config, &mut self.rng)
                .map(|b| self.learner.train_on_targets(&b.obs, &b.actions, &b.targets)),
        }?;
        self.after_update(config);
        Some(loss)
    }

    fn after_update(&mut self, config: &TrainConfig) {
        self.updates += 1;
        self.learner
            .update_target(self.updates, config.target_tau, config.target_every);
    }

    /// The paper's method after an episode: one gradient step per transition of it, in
    /// `--order`, with detached targets. The losses.
    fn learn_paper(&mut self, config: &TrainConfig) -> Vec<f32> {
        let Some(ep) = self.replay.last_episode() else {
            return Vec::new();
        };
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
}

/// The policy stored in a network checkpoint.
pub fn load_policy(path: &Path, config: &TrainConfig) -> Result<(NetPolicy, u64)> {
    let state = State::load(path, config)?;
    Ok((state.learner.policy(state.input), state.episode))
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
    let (session_start, wall_before) = (Instant::now(), state.wall_s);
    let mut last_line = Instant::now();
    let bar = crate::train::progress_bar(config, state.episode, show_progress);
    let plain = show_progress && !std::io::stderr().is_terminal();
    let (mut last_report, mut reported) = (Instant::now(), (state.total_steps, state.updates));
    let mut interrupted = false;
    let mut input = Vec::with_capacity(state.input.input_len());

    while state.episode < config.episodes {
        if STOP.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        let started = Instant::now();
        let (mut steps, mut ret, mut loss_sum, mut loss_n) = (0u64, 0.0f64, 0.0f64, 0u64);
        let mut epsilon;
        state.replay.begin(env.game());
        let last = loop {
            epsilon = config.net_epsilon_at(state.total_steps);
            input.clear();
            state.replay.write_latest_input(&mut input);
            let q = state.learner.q_values(&input, 1);
            let q = [q[0] as f64, q[1] as f64];
            let a = epsilon_greedy(q, epsilon, config.flap_prob, &mut state.rng);
            let step = env.step(a);
            let end = step.terminated || step.truncated;
            state
                .replay
                .push(env.game(), a, step.reward, step.terminated, end);
            (steps, state.total_steps) = (steps + 1, state.total_steps + 1);
            ret += step.reward as f64;
            if let Some(l) = state.learn_step(config) {
                (loss_sum, loss_n) = (loss_sum + l as f64, loss_n + 1);
            }
            if end {
                break step;
            }
        };
        if config.mode == LearnMode::Paper && state.total_steps >= config.learning_starts {
            for l in state.learn_paper(config) {
                (loss_sum, loss_n) = (loss_sum + l as f64, loss_n + 1);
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
            steps,
            score: last.score,
            ret,
            epsilon,
            lr: config.net_lr,
            table_states: 0,
            truncated: last.truncated,
            loss: mean_loss,
            updates: state.updates,
            wall_s: state.wall_s,
            sps: steps as f64 / started.elapsed().as_secs_f64().max(1e-9),
        };
        state.course = env.course().clone();
        log.episode(
            &row,
            config,
            || evaluate_run(&Agent::Net(state.learner.policy(state.input)), config),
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
        || evaluate_run(&Agent::Net(state.learner.policy(state.input)), config),
        || state.save(run, config, false),
    )
}

/// Rewrites the network checkpoint `src` as `dst` without its replay memory: a few KB that
/// evaluate, watch and resume (with an empty memory) like the original.
pub fn write_without_replay(src: &Path, dst: &Path) -> Result<()> {
    let ck = checkpoint::load(src)?;
    let (replay, ebu) = (ck.replay.emptied(), EbuCursor::default());
    let small = NetCheckpointRef {
        agent: ck.agent,
        mode: ck.mode,
        input: ck.input,
        episode: ck.episode,
        total_steps: ck.total_steps,
        updates: ck.updates,
        wall_s: ck.wall_s,
        learner: ck.learner,
        rng: &ck.rng,
        course: &ck.course,
        replay: &replay,
        ebu: &ebu,
    };
    crate::checkpoint::save(dst, Kind::Network, &small)
}
