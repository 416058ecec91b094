//! The training loop of the tabular family (random, SARSA, Q-learning): play an episode,
//! remember it, learn from it, record it; checkpoint every N episodes, at the end and on Ctrl-C.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Once;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;

use crate::agent::{Agent, TabularCheckpoint};
use crate::checkpoint::{self, Kind};
use crate::config::{PolicyNet, TrainConfig};
use crate::error::{Error, Result};
use crate::eval::{EvalReport, evaluate_run};
use crate::metrics::{CsvLog, EpisodeRow, EvalRow, Recent, read_rows, rewrite_rows};
use crate::replay::{EpisodeMemory, Transition};
use crate::run::RunDir;
use crate::sim::{Course, Env};

/// Set by the first Ctrl-C / SIGTERM: finish the episode, checkpoint, exit.
pub(crate) static STOP: AtomicBool = AtomicBool::new(false);

/// Installs the Ctrl-C handler once per process. A second Ctrl-C exits at once (the last
/// checkpoint on disk stays good: checkpoints are replaced atomically).
pub fn install_stop_handler() {
    static ONCE: Once = Once::new();
    static HITS: AtomicU32 = AtomicU32::new(0);
    ONCE.call_once(|| {
        let _ = ctrlc::set_handler(|| {
            if HITS.fetch_add(1, Ordering::SeqCst) > 0 {
                std::process::exit(130);
            }
            STOP.store(true, Ordering::SeqCst);
        });
    });
}

/// How a call to [`train`] ended.
#[derive(Debug)]
pub struct TrainOutcome {
    /// Episodes completed in total.
    pub episodes: u64,
    /// Stopped by Ctrl-C before reaching the target.
    pub interrupted: bool,
    /// The final evaluation (None when interrupted).
    pub eval: Option<EvalReport>,
    /// Training seconds in total.
    pub wall_s: f64,
    /// Frames played in all training episodes.
    pub total_steps: u64,
}

/// What both training loops (tabular here, networks in `netagent`) do around their episodes:
/// the metrics and evaluation files, the recent scores, and when to evaluate and checkpoint.
pub(crate) struct EpisodeLog {
    metrics: CsvLog,
    evals: CsvLog,
    eval_path: std::path::PathBuf,
    pub(crate) recent: Recent,
    /// The best periodic evaluation's mean so far (its model is `checkpoints/best.ckpt`).
    best_mean: Option<f64>,
    /// When the last checkpoint of this session was written (for `--checkpoint-minutes`).
    last_save: Instant,
}

impl EpisodeLog {
    pub(crate) fn open(run: &RunDir) -> Result<EpisodeLog> {
        // A resumed run's recent figures go on from the episodes already recorded.
        let mut recent = Recent::new(100);
        let rows: Vec<EpisodeRow> = read_rows(&run.metrics_path())?;
        for r in rows.iter().rev().take(100).rev() {
            recent.push(r.score);
        }
        Ok(EpisodeLog {
            metrics: CsvLog::append(&run.metrics_path())?,
            evals: CsvLog::append(&run.eval_path())?,
            eval_path: run.eval_path(),
            recent,
            best_mean: read_rows::<EvalRow>(&run.eval_path())?
                .iter()
                .map(|r| r.mean)
                .reduce(f64::max),
            last_save: Instant::now(),
        })
    }

    /// Records a finished episode, then evaluates (every `--eval-every`, not at the end: the
    /// final evaluation is [`EpisodeLog::finish`]'s) and checkpoints (every
    /// `--checkpoint-every`, at the first episode end `--checkpoint-minutes` after the last
    /// checkpoint, and at the end) when due; the metrics reach the disk before the
    /// checkpoint that covers them.
    pub(crate) fn episode(
        &mut self,
        row: &EpisodeRow,
        config: &TrainConfig,
        evaluate: impl FnOnce() -> EvalReport,
        save: impl Fn(bool) -> Result<()>,
    ) -> Result<()> {
        self.record(row)?;
        self.after(row.episode - 1, row.episode, config, evaluate, save)
    }

    /// Writes a finished episode's row.
    pub(crate) fn record(&mut self, row: &EpisodeRow) -> Result<()> {
        self.metrics.write(row)?;
        self.recent.push(row.score);
        Ok(())
    }

    /// After the rows of episodes `from + 1 ..= to` were recorded: evaluates and checkpoints
    /// when an interval was crossed (or at the end, or on time).
    pub(crate) fn after(
        &mut self,
        from: u64,
        to: u64,
        config: &TrainConfig,
        evaluate: impl FnOnce() -> EvalReport,
        save: impl Fn(bool) -> Result<()>,
    ) -> Result<()> {
        let crossed = |every: u64| to / every > from / every;
        let done = to == config.episodes;
        if config.eval_every > 0 && crossed(config.eval_every) && !done {
            let report = evaluate();
            self.evals.write(&report.row(to))?;
            self.evals.sync()?;
            if self.best_mean.is_none_or(|b| report.mean > b) {
                self.best_mean = Some(report.mean);
                self.metrics.sync()?;
                save(true)?;
            }
        }
        let minutes = config.checkpoint_minutes;
        let timed = minutes > 0.0 && self.last_save.elapsed().as_secs_f64() >= 60.0 * minutes;
        if crossed(config.checkpoint_every) || done || timed {
            self.metrics.sync()?;
            save(false)?;
            self.last_save = Instant::now();
        }
        Ok(())
    }

    /// Ends a session: on an interrupt, checkpoints; otherwise evaluates and records the final
    /// evaluation (once: a resume of a finished run evaluates again without a second row).
    pub(crate) fn finish(
        mut self,
        progress: (u64, f64, u64),
        interrupted: bool,
        evaluate: impl FnOnce() -> EvalReport,
        save: impl FnOnce() -> Result<()>,
    ) -> Result<TrainOutcome> {
        let (episodes, wall_s, total_steps) = progress;
        self.metrics.sync()?;
        let eval = if interrupted {
            save()?;
            None
        } else {
            let report = evaluate();
            let recorded: Vec<EvalRow> = read_rows(&self.eval_path)?;
            if recorded.last().is_none_or(|r| r.episode != episodes) {
                self.evals.write(&report.row(episodes))?;
                self.evals.sync()?;
            }
            Some(report)
        };
        Ok(TrainOutcome {
            episodes,
            interrupted,
            eval,
            wall_s,
            total_steps,
        })
    }
}

/// What the loop carries between episodes (and what a checkpoint stores).
struct State {
    agent: Agent,
    episode: u64,
    total_steps: u64,
    wall_s: f64,
    rng: Pcg64Mcg,
    course: Course,
}

impl State {
    fn fresh(config: &TrainConfig) -> State {
        let env = config.train_env();
        State {
            agent: Agent::new(config),
            episode: 0,
            total_steps: 0,
            wall_s: 0.0,
            // Exploration has its own stream, apart from the course's.
            rng: Pcg64Mcg::seed_from_u64(config.seed ^ 0xa11c_e5ee_d000_0001),
            course: Course::new(env.physics, &env.course, config.seed),
        }
    }

    fn load(run: &RunDir, config: &TrainConfig) -> Result<State> {
        let Some((_, path)) = run.latest_checkpoint()? else {
            return Ok(State::fresh(config));
        };
        let ck: TabularCheckpoint = checkpoint::load(&path, Kind::Tabular)?;
        let agent = ck
            .agent_for(config)
            .map_err(|e| Error::invalid(format!("{}: {e}", path.display())))?;
        Ok(State {
            agent,
            episode: ck.episode,
            total_steps: ck.total_steps,
            wall_s: ck.wall_s,
            rng: ck.rng,
            course: ck.course,
        })
    }

    /// Writes the checkpoint of this episode (and prunes old ones), or with `best` the run's
    /// best model so far (`checkpoints/best.ckpt`, kept beside the latest).
    fn save(&self, run: &RunDir, config: &TrainConfig, best: bool) -> Result<()> {
        let table = match &self.agent {
            Agent::Random | Agent::Net(_) => Vec::new(),
            Agent::Tabular(t) => {
                if let Some((k, q)) = t.table.first_non_finite() {
                    return Err(Error::invalid(format!(
                        "Q-value of state {k:#x} is {q:?}: not finite; stopping without \
                         writing it (the last good checkpoint is kept)"
                    )));
                }
                t.table.to_sorted_vec()
            }
        };
        let ck = TabularCheckpoint {
            agent: config.agent,
            coder: config.coder(),
            episode: self.episode,
            total_steps: self.total_steps,
            wall_s: self.wall_s,
            table,
            rng: self.rng.clone(),
            course: self.course.clone(),
        };
        run.save_checkpoint(Kind::Tabular, &ck, self.episode, best)
    }
}

/// Starts a new run in `dir` (refused if it exists and is not empty).
pub fn train_new(config: &TrainConfig, dir: &Path, show_progress: bool) -> Result<TrainOutcome> {
    config.validate()?;
    let run = RunDir::create(dir, config)?;
    if config.agent.is_network() {
        return crate::netagent::run(&run, config, None, show_progress);
    }
    run_loop(&run, config, State::fresh(config), show_progress)
}

/// Continues the run in `dir` up to `episodes` in total (or its config's target).
pub fn train_resume(
    dir: &Path,
    episodes: Option<u64>,
    show_progress: bool,
) -> Result<TrainOutcome> {
    let (run, mut config) = RunDir::open(dir)?;
    if let Some(n) = episodes {
        config.episodes = n;
        config.validate()?;
    }
    run.remove_interrupted_writes()?;
    let latest = run.latest_checkpoint()?;
    let (episode, state) = if config.agent.is_network() {
        (latest.as_ref().map_or(0, |c| c.0), None)
    } else {
        let s = State::load(&run, &config)?;
        (s.episode, Some(s))
    };
    // Metrics written after the checkpoint belong to episodes that will be played again.
    let keep = |p: &Path, n: u64| -> Result<()> {
        let rows: Vec<EpisodeRow> = read_rows(p)?;
        // Metrics reach the disk before the checkpoint that covers them: fewer is damage.
        let before = rows.iter().filter(|r| r.episode <= n).count() as u64;
        if before < n {
            return Err(Error::invalid(format!(
                "{}: {before} rows for the {n} episodes of the newest checkpoint: the metrics \
                 file was deleted, truncated or replaced; restore it, or start a new run",
                p.display()
            )));
        }
        if rows.iter().any(|r| r.episode > n) || rows.len() as u64 != n {
            let kept: Vec<EpisodeRow> = rows.into_iter().filter(|r| r.episode <= n).collect();
            rewrite_rows(p, &kept)?;
        }
        Ok(())
    };
    keep(&run.metrics_path(), episode)?;
    let evals: Vec<EvalRow> = read_rows(&run.eval_path())?;
    if evals.iter().any(|r| r.episode > episode) {
        let kept: Vec<EvalRow> = evals.into_iter().filter(|r| r.episode <= episode).collect();
        rewrite_rows(&run.eval_path(), &kept)?;
    }
    match state {
        Some(state) => run_loop(&run, &config, state, show_progress),
        None => crate::netagent::run(
            &run,
            &config,
            latest.as_ref().map(|c| c.1.as_path()),
            show_progress,
        ),
    }
}

/// The progress bar of a training run (hidden when not shown or stderr is not a terminal).
pub(crate) fn progress_bar(config: &TrainConfig, start: u64, show: bool) -> ProgressBar {
    if !show || !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(config.episodes);
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} episodes ({per_sec}) {msg}",
        )
        .expect("a valid template")
        .progress_chars("=> "),
    );
    bar.set_position(start);
    bar
}

fn run_loop(
    run: &RunDir,
    config: &TrainConfig,
    mut state: State,
    show_progress: bool,
) -> Result<TrainOutcome> {
    install_stop_handler();
    let mut env = Env::from_course(config.train_env(), state.course.clone());
    let mut memory: EpisodeMemory<u64> = EpisodeMemory::new();
    let mut log = EpisodeLog::open(run)?;
    let bar = progress_bar(config, state.episode, show_progress);
    let plain = show_progress && !std::io::stderr().is_terminal();
    let session_start = Instant::now();
    let wall_before = state.wall_s;
    let (mut last_report, mut last_line, mut frames_since) = (Instant::now(), Instant::now(), 0u64);
    let mut interrupted = false;

    while state.episode < config.episodes {
        if STOP.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        let i = state.episode;
        let (epsilon, lr) = (config.epsilon_at(i), config.lr_at(i));
        let started = Instant::now();

        // Play one episode, remembering (s, a, r, s', a').
        memory.clear();
        let mut ret = 0.0f64;
        let (mut s, mut a) = state
            .agent
            .act(env.game(), epsilon, config.flap_prob, &mut state.rng);
        let last = loop {
            let step = env.step(a);
            ret += step.reward as f64;
            let (s2, a2) = state
                .agent
                .act(env.game(), epsilon, config.flap_prob, &mut state.rng);
            memory.push(Transition {
                state: s,
                action: a.index() as u8,
                reward: step.reward,
                next_state: s2,
                next_action: a2.index() as u8,
                terminal: step.terminated,
            });
            if step.terminated || step.truncated {
                break step;
            }
            (s, a) = (s2, a2);
        };

        // Learn from it.
        if let Agent::Tabular(t) = &mut state.agent {
            t.learn(&memory, config.order, lr, config.gamma);
        }

        // Record it.
        state.episode += 1;
        let steps = memory.len() as u64;
        state.total_steps += steps;
        state.wall_s = wall_before + session_start.elapsed().as_secs_f64();
        let dt = started.elapsed().as_secs_f64();
        let row = EpisodeRow {
            episode: state.episode,
            steps,
            score: last.score,
            ret,
            epsilon,
            lr,
            table_states: state.agent.table_states() as u64,
            truncated: last.truncated,
            loss: None,
            updates: 0,
            wall_s: state.wall_s,
            sps: steps as f64 / dt.max(1e-9),
        };
        frames_since += steps;
        // The course as it stands before the next episode's pipes: what a checkpoint stores.
        state.course = env.course().clone();
        let done = state.episode == config.episodes;
        log.episode(
            &row,
            config,
            || evaluate_run(&state.agent, config),
            |best| state.save(run, config, best),
        )?;
        env.reset(None);

        if last_report.elapsed() > Duration::from_millis(250) || done {
            let secs = last_report.elapsed().as_secs_f64();
            let msg = format!(
                "{:.2}M frames/s | last-100 mean {:.1} max {} | states {}",
                frames_since as f64 / secs / 1e6,
                log.recent.mean(),
                log.recent.max(),
                state.agent.table_states()
            );
            bar.set_position(state.episode);
            bar.set_message(msg.clone());
            if plain && (last_line.elapsed() > Duration::from_secs(10) || done) {
                eprintln!("episode {}/{}: {msg}", state.episode, config.episodes);
                last_line = Instant::now();
            }
            (last_report, frames_since) = (Instant::now(), 0);
        }
    }
    bar.finish_and_clear();
    log.finish(
        (state.episode, state.wall_s, state.total_steps),
        interrupted,
        || evaluate_run(&state.agent, config),
        || state.save(run, config, false),
    )
}

/// Copies a run's config and one checkpoint (the newest, or the one given) into a new run folder
/// `out`, without the replay memory of a network checkpoint: a small folder to ship or share,
/// that `eval`, `watch` and `--resume` accept. A network's policy is the one `net` names (default:
/// the run's `--policy-net`), written as the exported checkpoint's only network.
pub fn export(run_or_checkpoint: &Path, out: &Path, net: Option<PolicyNet>) -> Result<PathBuf> {
    let (_, config, episode) = load_agent(run_or_checkpoint, None)?;
    let target_network = net.unwrap_or(config.policy_net) == PolicyNet::Target;
    let src = if run_or_checkpoint.is_file() {
        run_or_checkpoint.to_owned()
    } else {
        RunDir::open(run_or_checkpoint)?.0.checkpoint_path(episode)
    };
    if target_network && !config.agent.is_network() {
        return Err(Error::invalid(format!(
            "{}: a {} agent has no target network",
            src.display(),
            config.agent.name()
        )));
    }
    let dst_run = RunDir::create(out, &config)?;
    let dst = dst_run.checkpoint_path(episode);
    if config.agent.is_network() {
        if let Err(e) = crate::netagent::write_without_replay(&src, &dst, target_network) {
            // The folder was created (or found empty) just above: leave nothing half-made.
            let _ = std::fs::remove_dir_all(out);
            return Err(e);
        }
    } else {
        let bytes = std::fs::read(&src).map_err(|e| Error::io(&src, e))?;
        checkpoint::write_atomic(&dst, &bytes)?;
    }
    Ok(dst)
}

/// Loads the agent of a run folder's newest checkpoint, or of one checkpoint file inside a run
/// folder (`RUN/checkpoints/episode-N.ckpt`), with the run's config and the checkpoint's episode.
/// `net` overrides the run's `--policy-net` (the config returned says which was used).
pub fn load_agent(
    run_or_checkpoint: &Path,
    net: Option<PolicyNet>,
) -> Result<(Agent, TrainConfig, u64)> {
    let (dir, file) = if run_or_checkpoint.is_file() {
        let dir = run_or_checkpoint
            .parent()
            .and_then(Path::parent)
            .ok_or_else(|| {
                Error::invalid(format!(
                    "{}: not inside a run folder",
                    run_or_checkpoint.display()
                ))
            })?;
        (dir.to_owned(), Some(run_or_checkpoint.to_owned()))
    } else {
        (run_or_checkpoint.to_owned(), None)
    };
    let (run, mut config) = RunDir::open(&dir)?;
    if let Some(net) = net {
        config.policy_net = net;
    }
    let path = match file {
        Some(f) => f,
        None => match run.latest_checkpoint()? {
            Some((_, p)) => p,
            None => {
                return Err(Error::invalid(format!(
                    "{}: the run has no checkpoint yet",
                    dir.display()
                )));
            }
        },
    };
    if config.agent.is_network() {
        let (policy, episode) = crate::netagent::load_policy(&path, &config)?;
        return Ok((Agent::Net(policy), config, episode));
    }
    let ck: TabularCheckpoint = checkpoint::load(&path, Kind::Tabular)?;
    let agent = ck
        .agent_for(&config)
        .map_err(|e| Error::invalid(format!("{}: {e}", path.display())))?;
    Ok((agent, config, ck.episode))
}
