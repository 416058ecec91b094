//! `flapai train`'s flags, each declared once, in the group of the config part it sets: the run's
//! own flags ([`TrainArgs`]), its length ([`LengthFlags`], the only ones `--resume` takes), the
//! flags every agent has ([`CommonFlags`]), and those of one family ([`TabularFlags`],
//! [`NetworkFlags`]). Each group applies itself to its part; which flags were given, and so
//! which one is refused for the other family or with `--resume`, is read from clap's groups.

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::{ArgMatches, Args, FromArgMatches};

use flapai::agents::net::{LearnMode, NetConfig, PolicyNet};
use flapai::agents::tabular::{Discretization, TabularConfig, TabularFeatures};
use flapai::agents::{AgentKind, FeatureScale};
use flapai::config::{AgentConfig, EVAL_MAX_SCORE, Finalists, Preset, RunConfig};
use flapai::model::BackendKind;
use flapai::named::Named;
use flapai::replay::Order;
use flapai::sim::Physics;

/// `flapai train`'s flags, with the names of those given on the command line.
#[derive(Debug)]
pub struct TrainArgs {
    pub flags: TrainFlags,
    given: Given,
}

#[derive(Args, Debug)]
pub struct TrainFlags {
    /// Run folder to create (default: checkpoints/<agent>-<unix time>); must not exist.
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Continue the run in this folder; --episodes and --total-steps are then the totals to
    /// reach (and the run's length in its config.json from then on).
    #[arg(long, conflicts_with_all = ["run_dir", "preset"])]
    pub resume: Option<PathBuf>,
    /// A named recipe: paper (the defaults), solved (tabular), ffnn or cnn (the shipped
    /// networks'); flags given on the command line win.
    #[arg(long, value_enum)]
    pub preset: Option<Preset>,
    /// No progress bar or progress lines.
    #[arg(long)]
    pub quiet: bool,
    #[command(flatten)]
    pub length: LengthFlags,
    #[command(flatten)]
    pub common: CommonFlags,
    #[command(flatten)]
    pub tabular: TabularFlags,
    #[command(flatten)]
    pub network: NetworkFlags,
}

/// How long the run is: the schedule, and the totals to reach with `--resume`.
#[derive(Args, Debug)]
#[group(id = "length")]
pub struct LengthFlags {
    /// Training episodes (default 8000; with --resume: the total to reach).
    #[arg(long)]
    pub episodes: Option<u64>,
    /// End the run at the first episode end where its finished episodes have played this many
    /// env steps in all, if that comes before --episodes (default: no such end; with --resume:
    /// the total to reach).
    #[arg(long)]
    pub total_steps: Option<u64>,
}

/// The flags of every agent: the game, the rewards, the seed, evaluations and checkpoints, and
/// the three hyperparameters both families have (each family keeps its own value).
#[derive(Args, Debug)]
#[group(id = "common")]
pub struct CommonFlags {
    /// Agent: random (baseline), sarsa, qlearning (tabular; default), linear or ffnn
    /// (Q-networks on the features), cnn (Q-network on 80 x 80 frames).
    #[arg(long, value_enum)]
    pub agent: Option<AgentKind>,
    /// Physics preset: ple (PyGame-Learning-Environment, the paper's game; default) or classic.
    #[arg(long, value_enum)]
    pub physics: Option<Physics>,
    /// Seed of the training course, of exploration and of the networks' weights (default 0).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Probability of flapping for random actions and for breaking exact ties (default 0.1).
    #[arg(long)]
    pub flap_prob: Option<f64>,
    /// Discount factor gamma (default: tabular 1, the paper's; networks 0.99).
    #[arg(long)]
    pub gamma: Option<f64>,
    /// Exploration: probability of a random action (tabular; default 0), or the final epsilon
    /// of the networks' linear decay (default 0).
    #[arg(long)]
    pub epsilon: Option<f64>,
    /// Order of the updates over an episode (tabular, and networks in --mode paper): forward or
    /// backward (default).
    #[arg(long, value_enum)]
    pub order: Option<Order>,
    /// Reward for each frame survived (default 0.5).
    #[arg(long, allow_negative_numbers = true)]
    pub reward_alive: Option<f32>,
    /// Reward of a frame that passes a pipe (replaces the alive reward, as in the paper's code;
    /// default 5).
    #[arg(long, allow_negative_numbers = true)]
    pub reward_pipe: Option<f32>,
    /// Reward of the frame in which the bird dies (default -1000).
    #[arg(long, allow_negative_numbers = true)]
    pub reward_death: Option<f32>,
    /// Truncate a training episode at this score (a time limit: it is still bootstrapped;
    /// default 10000).
    #[arg(long)]
    pub train_max_score: Option<u32>,
    /// Frames each step plays with its action, as PLE's frame_skip: the agent decides every
    /// this many frames, and the step's reward is their rewards' sum (default 1: every frame,
    /// the paper's game). Evaluations play the run's frame skip.
    #[arg(long)]
    pub frame_skip: Option<u32>,
    /// Write a checkpoint every this many episodes (and at the end, and on Ctrl-C; default 500).
    #[arg(long)]
    pub checkpoint_every: Option<u64>,
    /// Also checkpoint at the first episode end after this many minutes (0: only every
    /// --checkpoint-every episodes; default 10).
    #[arg(long)]
    pub checkpoint_minutes: Option<f64>,
    /// Evaluate every this many episodes during training (default 0: only at the end).
    #[arg(long)]
    pub eval_every: Option<u64>,
    /// Evaluation episodes (fixed seeds, disjoint from training; default 100).
    #[arg(long)]
    pub eval_episodes: Option<u32>,
    /// Evaluation score cap: an episode that reaches it counts as capped (default 10000).
    #[arg(long)]
    pub eval_max_score: Option<u32>,
    /// Keep the policies of the best K periodic evaluations, and when the run ends validate
    /// them again on the same courses capped at --finalist-max-score: the best is the run's
    /// chosen model (0: none, `best.ckpt` is; default 0, `--preset ffnn` 5).
    #[arg(long, value_name = "K")]
    pub finalists: Option<u32>,
    /// Score cap of the finalists' second validation (default 10000, the protocol's).
    #[arg(long)]
    pub finalist_max_score: Option<u32>,
    /// Courses of the finalists' second validation, from the first of the periodic evaluations'
    /// (default: as many as --eval-episodes).
    #[arg(long, value_name = "N")]
    pub finalist_episodes: Option<u32>,
    /// Validate the finalists again in two rounds: all of them on as many courses as
    /// --eval-episodes, then only the best K of those on all --finalist-episodes (default: one
    /// round, every finalist on all of them).
    #[arg(long, value_name = "K")]
    pub finalist_cut: Option<u32>,
}

/// The tabular agents' own flags (random, sarsa, qlearning).
#[derive(Args, Debug)]
#[group(id = "tabular")]
#[command(next_help_heading = "Tabular agents")]
pub struct TabularFlags {
    /// Grid size r of d(n, r) = r * floor(n / r) for x_diff and y_diff, or `none` (default 10).
    #[arg(long, value_parser = parse_discretization)]
    pub discretization: Option<Discretization>,
    /// State features: paper (x_diff, y_diff, y_vel; default) or lookahead (+ next gap).
    #[arg(long, value_enum)]
    pub features: Option<TabularFeatures>,
    /// Decay epsilon as epsilon / (episode + 1) (default: off).
    #[arg(long)]
    pub epsilon_decay: bool,
    /// Learning rate eta (default 0.95, the best of a sweep).
    #[arg(long)]
    pub lr: Option<f64>,
    /// Decay the learning rate as lr / (episode + 1) (default: off).
    #[arg(long)]
    pub lr_decay: bool,
}

/// The Q-networks' own flags (linear, ffnn, cnn).
#[derive(Args, Debug)]
#[group(id = "network")]
#[command(next_help_heading = "Q-networks")]
pub struct NetworkFlags {
    /// How they learn: paper, dqn, or ebu (episodic backward update; default).
    #[arg(long, value_enum)]
    pub mode: Option<LearnMode>,
    /// Burn backend (ndarray, flex (default), or wgpu if compiled in).
    #[arg(long, value_enum)]
    pub backend: Option<BackendKind>,
    /// Adam's learning rate (at the start, with --net-lr-final; default 5e-4).
    #[arg(long)]
    pub net_lr: Option<f64>,
    /// Adam's learning rate after --net-lr-steps env steps, reached linearly from --net-lr
    /// (default unset: --net-lr throughout).
    #[arg(long)]
    pub net_lr_final: Option<f64>,
    /// Env steps of the linear learning-rate decay (default 1000000).
    #[arg(long)]
    pub net_lr_steps: Option<u64>,
    /// Minibatch size (default 32).
    #[arg(long)]
    pub batch_size: Option<usize>,
    /// Transitions the replay memory holds (oldest whole episodes go first; default 100000).
    #[arg(long)]
    pub replay_capacity: Option<usize>,
    /// Env steps before the first update (default 1000).
    #[arg(long)]
    pub learning_starts: Option<u64>,
    /// Env steps per gradient update (dqn and ebu; default 4).
    #[arg(long)]
    pub train_every: Option<u64>,
    /// Gradient updates between target-network syncs (hard updates; default 500).
    #[arg(long)]
    pub target_every: Option<u64>,
    /// Soft target updates, target += tau (online - target) after every update (default 0: hard
    /// copies every --target-every updates).
    #[arg(long)]
    pub target_tau: Option<f64>,
    /// Epsilon at the start, decayed linearly to --epsilon over --epsilon-steps (default 1).
    #[arg(long)]
    pub epsilon_start: Option<f64>,
    /// Env steps of the linear epsilon decay (default 50000).
    #[arg(long)]
    pub epsilon_steps: Option<u64>,
    /// Diffusion factor beta of the backward targets (ebu; default 0.5).
    #[arg(long)]
    pub ebu_beta: Option<f64>,
    /// Advantage learning (ebu): each target lowered by ALPHA times the target network's action
    /// gap at its state (Bellemare et al. 2016; 0 to 1, default 0: off).
    #[arg(long)]
    pub advantage_alpha: Option<f64>,
    /// Random-shift augmentation (cnn, ebu): each input's frames moved by up to PIXELS along
    /// each axis, drawn anew for every forward pass that reads it (DrQ, Kostrikov et al. 2020;
    /// 0 to 8, default 0: off).
    #[arg(long, value_name = "PIXELS")]
    pub augment_shift: Option<u32>,
    /// Double-DQN targets (dqn; default: off).
    #[arg(long)]
    pub double_dqn: bool,
    /// Squared-error loss instead of Huber (default: Huber).
    #[arg(long)]
    pub mse: bool,
    /// Clip the gradient norm at this (0: no clipping; default 10).
    #[arg(long)]
    pub grad_clip: Option<f32>,
    /// Which network is the policy (plays evaluations, is kept as best.ckpt and exported):
    /// online (default), or target (best with --target-tau).
    #[arg(long, value_enum)]
    pub policy_net: Option<PolicyNet>,
    /// Games played side by side, one batched forward pass per step (1 to 4096; default 1).
    #[arg(long)]
    pub envs: Option<usize>,
    /// CNN: frames per input, the k most recent (1 is the paper's input; default 2).
    #[arg(long)]
    pub frames: Option<usize>,
    /// CNN: each 80 x 80 frame averaged over FACTOR x FACTOR pixels before the first
    /// convolution (1, 2 or 4; default 1: off). At 2 the network sees 40 x 40 frames for
    /// about a fifth of the multiply-adds.
    #[arg(long, value_name = "FACTOR")]
    pub frame_pool: Option<usize>,
    /// Linear and FFNN: the units of the features, over the screen's size (default), over the
    /// pipe gap (5 times finer in y), or over the screen's size with x_diff clipped at 165 px
    /// (an episode's start then reads as the moments after any pipe).
    #[arg(long, value_enum)]
    pub feature_scale: Option<FeatureScale>,
    /// Leave the replay memory out of checkpoints (small files; a resume starts with an empty
    /// memory, so it is no longer exact; default: kept).
    #[arg(long)]
    pub no_checkpoint_replay: bool,
}

fn parse_discretization(s: &str) -> Result<Discretization, String> {
    s.parse()
}

/// The flags given on the command line, as `--long-name`, by the group that declares them.
#[derive(Debug, Default)]
struct Given {
    common: Vec<String>,
    tabular: Vec<String>,
    network: Vec<String>,
}

impl Given {
    fn of(matches: &ArgMatches) -> Given {
        let command = TrainFlags::augment_args(clap::Command::new("train"));
        // The flags of a group, by the id clap derives for it (its `#[group(id)]`).
        let group = |id: Option<clap::Id>| -> Vec<String> {
            let id = id.expect("a flag group has an id");
            let Ok(Some(ids)) = matches.try_get_many::<clap::Id>(id.as_str()) else {
                return Vec::new();
            };
            ids.filter_map(|id| command.get_arguments().find(|a| a.get_id() == id))
                .filter_map(|a| a.get_long().map(|long| format!("--{long}")))
                .collect()
        };
        Given {
            common: group(CommonFlags::group_id()),
            tabular: group(TabularFlags::group_id()),
            network: group(NetworkFlags::group_id()),
        }
    }
}

impl FromArgMatches for TrainArgs {
    fn from_arg_matches(matches: &ArgMatches) -> Result<Self, clap::Error> {
        Ok(TrainArgs {
            flags: TrainFlags::from_arg_matches(matches)?,
            given: Given::of(matches),
        })
    }

    fn update_from_arg_matches(&mut self, matches: &ArgMatches) -> Result<(), clap::Error> {
        *self = TrainArgs::from_arg_matches(matches)?;
        Ok(())
    }
}

impl Args for TrainArgs {
    fn augment_args(cmd: clap::Command) -> clap::Command {
        TrainFlags::augment_args(cmd)
    }

    fn augment_args_for_update(cmd: clap::Command) -> clap::Command {
        TrainFlags::augment_args_for_update(cmd)
    }
}

impl TrainArgs {
    /// `--resume` takes only the length flags: the rest of the config is the run's own.
    pub fn check_resume(&self) -> Result<()> {
        let given = &self.given;
        let other = given
            .common
            .iter()
            .chain(&given.tabular)
            .chain(&given.network);
        if let Some(flag) = other.into_iter().next() {
            bail!(
                "--resume continues a run with its saved config; only --episodes and \
                 --total-steps may be given (found {flag})"
            );
        }
        Ok(())
    }

    /// The run config: the preset (or the agent's defaults), then every flag given.
    pub fn resolve(&self) -> Result<RunConfig> {
        let f = &self.flags;
        let agent = f.common.agent;
        let mut c = match f.preset {
            Some(p) => {
                let mut c = p.config();
                // A tabular recipe fits every tabular agent; a network's is its network's own.
                if let Some(agent) = agent
                    && agent != c.agent
                    && (agent.is_network() || c.agent.is_network())
                {
                    bail!(
                        "--preset {} is a recipe for a {} agent, not for --agent {}",
                        p.name(),
                        c.agent.name(),
                        agent.name()
                    );
                }
                c.agent = agent.unwrap_or(c.agent);
                c
            }
            None => RunConfig::new(agent.unwrap_or(AgentKind::Qlearning)),
        };
        f.length.apply(&mut c);
        f.common.apply(&mut c)?;
        let refused = |others: &[String]| -> Result<()> {
            match others.first() {
                Some(flag) => bail!("{flag} does not apply to a {} agent", c.agent.name()),
                None => Ok(()),
            }
        };
        match &c.family {
            AgentConfig::Tabular(_) => refused(&self.given.network)?,
            AgentConfig::Network(_) => refused(&self.given.tabular)?,
        }
        let common = &f.common;
        match &mut c.family {
            AgentConfig::Tabular(t) => f.tabular.apply(common, t),
            AgentConfig::Network(n) => f.network.apply(common, n),
        }
        c.validate()?;
        Ok(c)
    }
}

impl LengthFlags {
    fn apply(&self, c: &mut RunConfig) {
        if let Some(n) = self.episodes {
            c.schedule.episodes = n;
        }
        if let Some(n) = self.total_steps {
            c.schedule.total_steps = Some(n);
        }
    }
}

impl CommonFlags {
    /// Sets the parts every agent has (the family's own `gamma`, `epsilon` and `order` are set
    /// by its group).
    fn apply(&self, c: &mut RunConfig) -> Result<()> {
        if let Some(v) = self.physics {
            c.env.physics = v;
        }
        if let Some(v) = self.seed {
            c.seed = v;
        }
        if let Some(v) = self.flap_prob {
            c.flap_prob = v;
        }
        if let Some(v) = self.reward_alive {
            c.env.reward_alive = v;
        }
        if let Some(v) = self.reward_pipe {
            c.env.reward_pipe = v;
        }
        if let Some(v) = self.reward_death {
            c.env.reward_death = v;
        }
        if let Some(v) = self.train_max_score {
            c.env.train_max_score = v;
        }
        if let Some(v) = self.frame_skip {
            c.env.frame_skip = v;
        }
        if let Some(v) = self.checkpoint_every {
            c.checkpoints.every = v;
        }
        if let Some(v) = self.checkpoint_minutes {
            c.checkpoints.minutes = v;
        }
        if let Some(v) = self.eval_every {
            c.evaluation.every = v;
        }
        if let Some(v) = self.eval_episodes {
            c.evaluation.episodes = v;
        }
        if let Some(v) = self.eval_max_score {
            c.evaluation.max_score = v;
        }
        let finalists = &mut c.evaluation.finalists;
        if let Some(count) = self.finalists {
            let (max_score, episodes, cut) = finalists.map_or((EVAL_MAX_SCORE, None, None), |f| {
                (f.max_score, f.episodes, f.cut)
            });
            *finalists = (count > 0).then_some(Finalists {
                count,
                max_score,
                episodes,
                cut,
            });
        }
        if let Some(max_score) = self.finalist_max_score {
            match finalists {
                Some(f) => f.max_score = max_score,
                None => bail!("--finalist-max-score {max_score} needs --finalists K"),
            }
        }
        if let Some(n) = self.finalist_episodes {
            match finalists {
                Some(f) => f.episodes = Some(n),
                None => bail!("--finalist-episodes {n} needs --finalists K"),
            }
        }
        if let Some(k) = self.finalist_cut {
            match finalists {
                Some(f) => f.cut = Some(k),
                None => bail!("--finalist-cut {k} needs --finalists K"),
            }
        }
        Ok(())
    }
}

impl TabularFlags {
    fn apply(&self, common: &CommonFlags, t: &mut TabularConfig) {
        if let Some(v) = common.gamma {
            t.gamma = v;
        }
        if let Some(v) = common.epsilon {
            t.epsilon = v;
        }
        if let Some(v) = common.order {
            t.order = v;
        }
        if let Some(v) = self.discretization {
            t.discretization = v;
        }
        if let Some(v) = self.features {
            t.features = v;
        }
        if let Some(v) = self.lr {
            t.lr = v;
        }
        t.epsilon_decay |= self.epsilon_decay;
        t.lr_decay |= self.lr_decay;
    }
}

impl NetworkFlags {
    fn apply(&self, common: &CommonFlags, n: &mut NetConfig) {
        if let Some(v) = common.gamma {
            n.gamma = v;
        }
        if let Some(v) = common.epsilon {
            n.epsilon_final = v;
        }
        if let Some(v) = common.order {
            n.order = v;
        }
        if let Some(v) = self.mode {
            n.mode = v;
        }
        if let Some(v) = self.backend {
            n.backend = v;
        }
        if let Some(v) = self.net_lr {
            n.lr = v;
        }
        if let Some(v) = self.net_lr_final {
            n.lr_final = Some(v);
        }
        if let Some(v) = self.net_lr_steps {
            n.lr_steps = v;
        }
        if let Some(v) = self.batch_size {
            n.batch_size = v;
        }
        if let Some(v) = self.replay_capacity {
            n.replay_capacity = v;
        }
        if let Some(v) = self.learning_starts {
            n.learning_starts = v;
        }
        if let Some(v) = self.train_every {
            n.train_every = v;
        }
        if let Some(v) = self.target_every {
            n.target_every = v;
        }
        if let Some(v) = self.target_tau {
            n.target_tau = v;
        }
        if let Some(v) = self.epsilon_start {
            n.epsilon_start = v;
        }
        if let Some(v) = self.epsilon_steps {
            n.epsilon_steps = v;
        }
        if let Some(v) = self.ebu_beta {
            n.ebu_beta = v;
        }
        if let Some(v) = self.advantage_alpha {
            n.advantage_alpha = v;
        }
        if let Some(v) = self.augment_shift {
            n.augment_shift = v;
        }
        if let Some(v) = self.grad_clip {
            n.grad_clip = v;
        }
        if let Some(v) = self.policy_net {
            n.policy_net = v;
        }
        if let Some(v) = self.envs {
            n.envs = v;
        }
        if let Some(v) = self.frames {
            n.frames = v;
        }
        if let Some(v) = self.frame_pool {
            n.frame_pool = v;
        }
        if let Some(v) = self.feature_scale {
            n.feature_scale = v;
        }
        n.double_dqn |= self.double_dqn;
        n.huber &= !self.mse;
        n.checkpoint_replay &= !self.no_checkpoint_replay;
    }
}
