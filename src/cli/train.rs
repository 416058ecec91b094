//! `flapai train`: its raw flags, and their resolution into a run config (a preset or the
//! agent's defaults, then every flag given on the command line). A flag that only one family of
//! agents has is refused for the other.

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::Args;

use flapai::agents::net::{LearnMode, NetConfig, PolicyNet};
use flapai::agents::tabular::{Discretization, TabularConfig, TabularFeatures};
use flapai::agents::{AgentKind, FeatureScale};
use flapai::config::{AgentConfig, EVAL_MAX_SCORE, Finalists, Preset, RunConfig};
use flapai::model::BackendKind;
use flapai::replay::Order;
use flapai::sim::Physics;

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Run folder to create (default: checkpoints/<agent>-<unix time>); must not exist.
    #[arg(long)]
    run_dir: Option<PathBuf>,
    /// Continue the run in this folder; --episodes and --total-steps are then the totals to
    /// reach (and the run's length in its config.json from then on).
    #[arg(long, conflicts_with_all = ["run_dir", "preset"])]
    resume: Option<PathBuf>,
    /// A named recipe: paper (the defaults), solved (tabular), ffnn or cnn (the shipped
    /// networks'); flags given on the command line win.
    #[arg(long, value_enum)]
    preset: Option<Preset>,
    /// No progress bar or progress lines.
    #[arg(long)]
    quiet: bool,

    /// Agent: random (baseline), sarsa, qlearning (tabular; default), linear or ffnn
    /// (Q-networks on the features), cnn (Q-network on 80 x 80 frames).
    #[arg(long, value_enum)]
    agent: Option<AgentKind>,
    /// Physics preset: ple (PyGame-Learning-Environment, the paper's game; default) or classic.
    #[arg(long, value_enum)]
    physics: Option<Physics>,
    /// Training episodes (default 8000; with --resume: the total to reach).
    #[arg(long)]
    episodes: Option<u64>,
    /// End the run at the first episode end where its finished episodes have played this many
    /// env steps in all, if that comes before --episodes (with --resume: the total to reach).
    #[arg(long)]
    total_steps: Option<u64>,
    /// Seed of the training course, of exploration and of the networks' weights (default 0).
    #[arg(long)]
    seed: Option<u64>,
    /// Probability of flapping for random actions and for breaking exact ties (default 0.1).
    #[arg(long)]
    flap_prob: Option<f64>,
    /// Discount factor gamma (tabular: 1, the paper's; networks: 0.99).
    #[arg(long)]
    gamma: Option<f64>,
    /// Exploration: probability of a random action (tabular; default 0), or the final epsilon
    /// of the networks' linear decay (default 0).
    #[arg(long)]
    epsilon: Option<f64>,
    /// Order of the updates over an episode (tabular, and networks in --mode paper): forward or
    /// backward (default).
    #[arg(long, value_enum)]
    order: Option<Order>,
    /// Reward for each frame survived (default 0.5).
    #[arg(long, allow_negative_numbers = true)]
    reward_alive: Option<f32>,
    /// Reward of a frame that passes a pipe (replaces the alive reward, as in the paper's code;
    /// default 5).
    #[arg(long, allow_negative_numbers = true)]
    reward_pipe: Option<f32>,
    /// Reward of the frame in which the bird dies (default -1000).
    #[arg(long, allow_negative_numbers = true)]
    reward_death: Option<f32>,
    /// Truncate a training episode at this score (a time limit: it is still bootstrapped;
    /// default 10000).
    #[arg(long)]
    train_max_score: Option<u32>,
    /// Write a checkpoint every this many episodes (and at the end, and on Ctrl-C; default 500).
    #[arg(long)]
    checkpoint_every: Option<u64>,
    /// Also checkpoint at the first episode end after this many minutes (0: only every
    /// --checkpoint-every episodes; default 10).
    #[arg(long)]
    checkpoint_minutes: Option<f64>,
    /// Evaluate every this many episodes during training (default 0: only at the end).
    #[arg(long)]
    eval_every: Option<u64>,
    /// Evaluation episodes (fixed seeds, disjoint from training; default 100).
    #[arg(long)]
    eval_episodes: Option<u32>,
    /// Evaluation score cap: an episode that reaches it counts as capped (default 10000).
    #[arg(long)]
    eval_max_score: Option<u32>,
    /// Keep the policies of the best K periodic evaluations, and when the run ends validate
    /// them again on the same courses capped at --finalist-max-score: the best is the run's
    /// chosen model (0: none, `best.ckpt` is; default 0, `--preset ffnn` 5).
    #[arg(long, value_name = "K")]
    finalists: Option<u32>,
    /// Score cap of the finalists' second validation (default 10000, the protocol's).
    #[arg(long)]
    finalist_max_score: Option<u32>,
    /// Courses of the finalists' second validation, from the first of the periodic evaluations'
    /// (default: as many as --eval-episodes).
    #[arg(long, value_name = "N")]
    finalist_episodes: Option<u32>,

    /// Tabular: grid size r of d(n, r) = r * floor(n / r) for x_diff and y_diff, or `none`
    /// (default 10).
    #[arg(long, value_parser = parse_discretization)]
    discretization: Option<Discretization>,
    /// Tabular: state features, paper (x_diff, y_diff, y_vel; default) or lookahead (+ next gap).
    #[arg(long, value_enum)]
    features: Option<TabularFeatures>,
    /// Tabular: decay epsilon as epsilon / (episode + 1).
    #[arg(long)]
    epsilon_decay: bool,
    /// Tabular: learning rate eta (default 0.95, the best of a sweep).
    #[arg(long)]
    lr: Option<f64>,
    /// Tabular: decay the learning rate as lr / (episode + 1).
    #[arg(long)]
    lr_decay: bool,

    /// Networks: how they learn: paper, dqn, or ebu (episodic backward update; default).
    #[arg(long, value_enum)]
    mode: Option<LearnMode>,
    /// Networks: Burn backend (ndarray, flex (default), or wgpu if compiled in).
    #[arg(long, value_enum)]
    backend: Option<BackendKind>,
    /// Networks: Adam's learning rate (at the start, with --net-lr-final; default 5e-4).
    #[arg(long)]
    net_lr: Option<f64>,
    /// Networks: Adam's learning rate after --net-lr-steps env steps, reached linearly from
    /// --net-lr (unset: --net-lr throughout).
    #[arg(long)]
    net_lr_final: Option<f64>,
    /// Networks: env steps of the linear learning-rate decay (default 1000000).
    #[arg(long)]
    net_lr_steps: Option<u64>,
    /// Networks: minibatch size (default 32).
    #[arg(long)]
    batch_size: Option<usize>,
    /// Networks: transitions the replay memory holds (oldest whole episodes go first; default
    /// 100000).
    #[arg(long)]
    replay_capacity: Option<usize>,
    /// Networks: env steps before the first update (default 1000).
    #[arg(long)]
    learning_starts: Option<u64>,
    /// Networks: env steps per gradient update (dqn and ebu; default 4).
    #[arg(long)]
    train_every: Option<u64>,
    /// Networks: gradient updates between target-network syncs (hard updates; default 500).
    #[arg(long)]
    target_every: Option<u64>,
    /// Networks: soft target updates, target += tau (online - target) after every update
    /// (default 0: hard copies every --target-every updates).
    #[arg(long)]
    target_tau: Option<f64>,
    /// Networks: epsilon at the start, decayed linearly to --epsilon over --epsilon-steps
    /// (default 1).
    #[arg(long)]
    epsilon_start: Option<f64>,
    /// Networks: env steps of the linear epsilon decay (default 50000).
    #[arg(long)]
    epsilon_steps: Option<u64>,
    /// Networks (ebu): diffusion factor beta of the backward targets (default 0.5).
    #[arg(long)]
    ebu_beta: Option<f64>,
    /// Networks (ebu): advantage learning, each target lowered by ALPHA times the target
    /// network's action gap at its state (Bellemare et al. 2016; 0 to 1, default 0: off).
    #[arg(long)]
    advantage_alpha: Option<f64>,
    /// Networks (dqn): double-DQN targets.
    #[arg(long)]
    double_dqn: bool,
    /// Networks: squared-error loss instead of Huber.
    #[arg(long)]
    mse: bool,
    /// Networks: clip the gradient norm at this (0: no clipping; default 10).
    #[arg(long)]
    grad_clip: Option<f32>,
    /// Networks: which network is the policy (plays evaluations, is kept as best.ckpt and
    /// exported): online (default), or target (best with --target-tau).
    #[arg(long, value_enum)]
    policy_net: Option<PolicyNet>,
    /// Networks: games played side by side, one batched forward pass per step (1 to 4096;
    /// default 1).
    #[arg(long)]
    envs: Option<usize>,
    /// CNN: frames per input, the k most recent (1 is the paper's input; default 2).
    #[arg(long)]
    frames: Option<usize>,
    /// Linear and FFNN: the units of the features, over the screen's size (default), over the
    /// pipe gap (5 times finer in y), or over the screen's size with x_diff clipped at 165 px
    /// (an episode's start then reads as the moments after any pipe).
    #[arg(long, value_enum)]
    feature_scale: Option<FeatureScale>,
    /// Networks: leave the replay memory out of checkpoints (small files; a resume starts with
    /// an empty memory, so it is no longer exact).
    #[arg(long)]
    no_checkpoint_replay: bool,
}

/// The run config that `flapai train ARGS` would train (`argv[0]` is the program's name).
pub fn resolve_flags(argv: &[String]) -> Result<RunConfig> {
    #[derive(clap::Parser)]
    struct Wrap {
        #[command(flatten)]
        args: TrainArgs,
    }
    use clap::Parser;
    Wrap::try_parse_from(argv)?.args.resolve()
}

fn parse_discretization(s: &str) -> Result<Discretization, String> {
    s.parse()
}

/// `flapai train`.
pub fn run(args: TrainArgs) -> Result<()> {
    let show = !args.quiet;
    let outcome = if let Some(dir) = &args.resume {
        let given = args.given();
        if let Some(flag) = given
            .iter()
            .find(|f| !["episodes", "total_steps"].contains(f))
        {
            bail!(
                "--resume continues a run with its saved config; only --episodes and \
                 --total-steps may be given (found --{})",
                flag.replace('_', "-")
            );
        }
        let length = flapai::train::Length {
            episodes: args.episodes,
            total_steps: args.total_steps,
        };
        flapai::train::train_resume(dir, length, show)?
    } else {
        let config = args.resolve()?;
        let dir = match args.run_dir {
            Some(d) => d,
            None => default_run_dir(&config),
        };
        println!("training {} into {}", config.describe(), dir.display());
        flapai::train::train_new(&config, &dir, show)?
    };
    if outcome.interrupted {
        println!(
            "stopped at episode {} after {:.1} s; the checkpoint is saved: continue with --resume",
            outcome.episodes, outcome.wall_s
        );
    } else if let Some(report) = outcome.eval {
        println!(
            "trained {} episodes ({} env steps) in {:.1} s",
            outcome.episodes, outcome.total_steps, outcome.wall_s
        );
        println!("{}", report.table());
    }
    Ok(())
}

fn default_run_dir(config: &RunConfig) -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let base = format!("checkpoints/{}-{secs}", config.agent.name());
    let mut dir = PathBuf::from(&base);
    let mut k = 1;
    while dir.exists() {
        dir = PathBuf::from(format!("{base}-{k}"));
        k += 1;
    }
    dir
}

impl TrainArgs {
    /// The hyperparameter flags given (their long names without dashes).
    fn given(&self) -> Vec<&'static str> {
        let mut v = Vec::new();
        macro_rules! some {
            ($($f:ident),*) => {$( if self.$f.is_some() { v.push(stringify!($f)); } )*};
        }
        macro_rules! set {
            ($($f:ident),*) => {$( if self.$f { v.push(stringify!($f)); } )*};
        }
        some!(
            agent,
            physics,
            episodes,
            total_steps,
            seed,
            flap_prob,
            gamma,
            epsilon,
            order,
            reward_alive,
            reward_pipe,
            reward_death,
            train_max_score,
            checkpoint_every,
            checkpoint_minutes,
            eval_every,
            eval_episodes,
            eval_max_score,
            finalists,
            finalist_max_score,
            finalist_episodes,
            discretization,
            features,
            lr,
            mode,
            backend,
            net_lr,
            net_lr_final,
            net_lr_steps,
            batch_size,
            replay_capacity,
            learning_starts,
            train_every,
            target_every,
            target_tau,
            epsilon_start,
            epsilon_steps,
            ebu_beta,
            advantage_alpha,
            grad_clip,
            policy_net,
            envs,
            frames,
            feature_scale
        );
        set!(
            epsilon_decay,
            lr_decay,
            double_dqn,
            mse,
            no_checkpoint_replay
        );
        v
    }

    /// The run config: the preset (or the agent's defaults), then every flag given.
    pub fn resolve(&self) -> Result<RunConfig> {
        let mut c = match self.preset {
            Some(p) => {
                let mut c = p.config();
                // A tabular recipe fits every tabular agent; a network's is its network's own.
                if let Some(agent) = self.agent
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
                c.agent = self.agent.unwrap_or(c.agent);
                c
            }
            None => RunConfig::new(self.agent.unwrap_or(AgentKind::Qlearning)),
        };
        macro_rules! take {
            ($($flag:ident => $field:expr),* $(,)?) => {$(
                if let Some(v) = self.$flag {
                    $field = v;
                }
            )*};
        }
        take!(
            physics => c.env.physics,
            episodes => c.schedule.episodes,
            seed => c.seed,
            flap_prob => c.flap_prob,
            reward_alive => c.env.reward_alive,
            reward_pipe => c.env.reward_pipe,
            reward_death => c.env.reward_death,
            train_max_score => c.env.train_max_score,
            checkpoint_every => c.checkpoints.every,
            checkpoint_minutes => c.checkpoints.minutes,
            eval_every => c.evaluation.every,
            eval_episodes => c.evaluation.episodes,
            eval_max_score => c.evaluation.max_score,
        );
        if let Some(n) = self.total_steps {
            c.schedule.total_steps = Some(n);
        }
        if let Some(count) = self.finalists {
            let (max_score, episodes) = c
                .evaluation
                .finalists
                .map_or((EVAL_MAX_SCORE, None), |f| (f.max_score, f.episodes));
            c.evaluation.finalists = (count > 0).then_some(Finalists {
                count,
                max_score,
                episodes,
            });
        }
        if let Some(max_score) = self.finalist_max_score {
            match &mut c.evaluation.finalists {
                Some(f) => f.max_score = max_score,
                None => bail!("--finalist-max-score {max_score} needs --finalists K"),
            }
        }
        if let Some(n) = self.finalist_episodes {
            match &mut c.evaluation.finalists {
                Some(f) => f.episodes = Some(n),
                None => bail!("--finalist-episodes {n} needs --finalists K"),
            }
        }
        let agent = c.agent;
        let others = |flags: &[&str]| -> Result<()> {
            let given = self.given();
            match flags.iter().find(|f| given.contains(f)) {
                Some(f) => bail!(
                    "--{} does not apply to a {} agent",
                    f.replace('_', "-"),
                    agent.name()
                ),
                None => Ok(()),
            }
        };
        match &mut c.family {
            AgentConfig::Tabular(t) => {
                others(NET_FLAGS)?;
                self.tabular(t);
            }
            AgentConfig::Network(n) => {
                others(TABULAR_FLAGS)?;
                self.network(n);
            }
        }
        c.validate()?;
        Ok(c)
    }

    fn tabular(&self, t: &mut TabularConfig) {
        macro_rules! take {
            ($($flag:ident => $field:ident),*) => {$(
                if let Some(v) = self.$flag {
                    t.$field = v;
                }
            )*};
        }
        take!(discretization => discretization, features => features, order => order,
            epsilon => epsilon, lr => lr, gamma => gamma);
        t.epsilon_decay |= self.epsilon_decay;
        t.lr_decay |= self.lr_decay;
    }

    fn network(&self, n: &mut NetConfig) {
        macro_rules! take {
            ($($flag:ident => $field:ident),*) => {$(
                if let Some(v) = self.$flag {
                    n.$field = v;
                }
            )*};
        }
        take!(mode => mode, backend => backend, net_lr => lr, net_lr_steps => lr_steps,
            gamma => gamma, batch_size => batch_size, replay_capacity => replay_capacity,
            learning_starts => learning_starts, train_every => train_every,
            target_every => target_every, target_tau => target_tau,
            epsilon_start => epsilon_start, epsilon => epsilon_final,
            epsilon_steps => epsilon_steps, ebu_beta => ebu_beta,
            advantage_alpha => advantage_alpha, grad_clip => grad_clip,
            policy_net => policy_net, envs => envs, frames => frames,
            feature_scale => feature_scale, order => order);
        if self.net_lr_final.is_some() {
            n.lr_final = self.net_lr_final;
        }
        n.double_dqn |= self.double_dqn;
        n.huber &= !self.mse;
        n.checkpoint_replay &= !self.no_checkpoint_replay;
    }
}

/// Flags of the tabular family only.
const TABULAR_FLAGS: &[&str] = &[
    "discretization",
    "features",
    "epsilon_decay",
    "lr",
    "lr_decay",
];

/// Flags of the network family only.
const NET_FLAGS: &[&str] = &[
    "mode",
    "backend",
    "net_lr",
    "net_lr_final",
    "net_lr_steps",
    "batch_size",
    "replay_capacity",
    "learning_starts",
    "train_every",
    "target_every",
    "target_tau",
    "epsilon_start",
    "epsilon_steps",
    "ebu_beta",
    "advantage_alpha",
    "double_dqn",
    "mse",
    "grad_clip",
    "policy_net",
    "envs",
    "frames",
    "feature_scale",
    "no_checkpoint_replay",
];

#[cfg(test)]
mod tests {
    use super::*;

    fn resolve(flags: &[&str]) -> Result<RunConfig> {
        let argv: Vec<String> = std::iter::once("flapai")
            .chain(flags.iter().copied())
            .map(String::from)
            .collect();
        resolve_flags(&argv)
    }

    #[test]
    fn presets_keep_flags_the_user_set() {
        let c = resolve(&["--preset", "solved", "--lr", "0.3"]).unwrap();
        let t = c.tabular().unwrap();
        assert_eq!(t.lr, 0.3);
        assert_eq!(t.features, TabularFeatures::Lookahead);
        assert_eq!(c.schedule.episodes, 30_000);
    }

    /// Each network preset is the README's recipe (`docs/results.md`) as flags.
    #[test]
    fn the_network_presets_are_the_documented_recipes() {
        let ffnn = "--agent ffnn --mode ebu --seed 0 --episodes 16000 --epsilon 0.001 \
            --epsilon-steps 200000 --target-every 1000 --net-lr 2.5e-4 --reward-alive 0.1 \
            --reward-pipe 1 --reward-death -1 --train-max-score 30 --eval-every 250 \
            --eval-episodes 20 --eval-max-score 1000 --finalists 5 --finalist-max-score 10000 \
            --checkpoint-every 500";
        let cnn = "--agent cnn --mode ebu --frames 2 --episodes 1000000 --total-steps 2000000 \
            --seed 0 --net-lr 2e-4 \
            --net-lr-final 2e-5 --net-lr-steps 1000000 --epsilon 0.001 --epsilon-start 1 \
            --epsilon-steps 20000 --reward-alive 0.1 --reward-pipe 1 --reward-death -1 \
            --replay-capacity 200000 --target-tau 0.005 --train-every 4 --learning-starts 1000 \
            --eval-every 50 --eval-episodes 20 --eval-max-score 200 --checkpoint-every 1000 \
            --checkpoint-minutes 10 --train-max-score 30 --policy-net target --finalists 5 \
            --finalist-max-score 10000";
        for (preset, flags) in [("ffnn", ffnn), ("cnn", cnn)] {
            let flags: Vec<&str> = flags.split_whitespace().collect();
            let want = resolve(&flags).unwrap();
            assert_eq!(resolve(&["--preset", preset]).unwrap(), want, "{preset}");
            // Flags still win.
            let c = resolve(&["--preset", preset, "--seed", "3", "--net-lr", "1e-3"]).unwrap();
            assert_eq!((c.seed, c.net().unwrap().lr), (3, 1e-3));
        }
        // The finalists' second validation plays the periodic evaluations' courses unless
        // --finalist-episodes says how many.
        let f = resolve(&["--preset", "ffnn"])
            .unwrap()
            .evaluation
            .finalists
            .unwrap();
        assert_eq!((f.episodes, f.courses(20)), (None, 20));
        let c = resolve(&["--preset", "ffnn", "--finalist-episodes", "100"]).unwrap();
        assert_eq!(c.evaluation.finalists.unwrap().courses(20), 100);
        // `--finalists 0`: the preset's runs choose best.ckpt, as the presets did before they chose among finalists.
        let c = resolve(&["--preset", "ffnn", "--finalists", "0"]).unwrap();
        assert_eq!(c.evaluation.finalists, None);
        let e = resolve(&["--preset", "cnn", "--agent", "qlearning"]).unwrap_err();
        assert!(
            e.to_string()
                .contains("--preset cnn is a recipe for a cnn agent"),
            "{e}"
        );
    }

    #[test]
    fn networks_default_to_gamma_0_99_unless_given() {
        assert_eq!(
            resolve(&["--agent", "ffnn"]).unwrap().net().unwrap().gamma,
            0.99
        );
        let c = resolve(&["--agent", "ffnn", "--gamma", "0.9", "--epsilon", "0.05"]).unwrap();
        let n = c.net().unwrap();
        assert_eq!((n.gamma, n.epsilon_final), (0.9, 0.05));
        assert_eq!(resolve(&[]).unwrap().tabular().unwrap().gamma, 1.0);
    }

    #[test]
    fn a_flag_of_the_other_family_is_refused() {
        let e = resolve(&["--agent", "ffnn", "--lr", "0.5"]).unwrap_err();
        assert!(
            e.to_string()
                .contains("--lr does not apply to a ffnn agent"),
            "{e}"
        );
        let e = resolve(&["--batch-size", "8"]).unwrap_err();
        assert!(e.to_string().contains("--batch-size does not apply"), "{e}");
    }
}
