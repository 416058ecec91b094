//! The `flapai` command: parse, dispatch, map errors to exit codes.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::parser::ValueSource;
use clap::{ArgMatches, Args, CommandFactory, FromArgMatches, Parser, Subcommand};

use flapai::config::{Preset, TrainConfig};
use flapai::sim::{EnvConfig, Physics};

/// flapai: reinforcement learning for Flappy Bird, after the FlapAI Bird paper.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Train an agent (no arguments: the paper's best agent) and evaluate it.
    Train(TrainArgs),
    /// Evaluate a run's newest checkpoint: greedy play on fixed evaluation courses.
    Eval(EvalArgs),
    /// Draw one greedy episode of a trained agent as an animated GIF or PNG frames.
    Watch(WatchArgs),
    /// Draw a run's training curves as PNG.
    Plot(PlotArgs),
    /// Copy a run's config and one checkpoint (without a network's replay memory) to a new folder.
    Export(ExportArgs),
    /// Rerun a published experiment (paper: every row of the paper's Table 1).
    Experiment(ExperimentArgs),
    /// Play one game with a hand-written controller and optionally save it as a GIF.
    Demo(DemoArgs),
    /// Play an action sequence on a course and print one JSON object per step.
    Trace(TraceArgs),
    /// Measure the simulator's throughput on this machine and print one JSON object.
    Bench(BenchArgs),
}

#[derive(Args, Debug)]
struct TrainArgs {
    #[command(flatten)]
    config: TrainConfig,
    /// Run folder to create (default: checkpoints/<agent>-<unix time>); must not exist.
    #[arg(long)]
    run_dir: Option<PathBuf>,
    /// Continue the run in this folder; --episodes is then the total to reach.
    #[arg(long, conflicts_with_all = ["run_dir", "preset"])]
    resume: Option<PathBuf>,
    /// A named recipe: paper (the defaults) or solved; flags given on the command line win.
    #[arg(long, value_enum)]
    preset: Option<Preset>,
    /// No progress bar or progress lines.
    #[arg(long)]
    quiet: bool,
}

#[derive(Args, Debug)]
struct EvalArgs {
    /// The run folder (its newest checkpoint) or one checkpoint file in it.
    run: PathBuf,
    /// Evaluation courses (the protocol's N; the run's own periodic evaluations use its
    /// --eval-episodes).
    #[arg(long, default_value_t = flapai::eval::EVAL_EPISODES)]
    episodes: u32,
    /// Score cap per course (the run's own evaluations use its --eval-max-score).
    #[arg(long, default_value_t = flapai::eval::EVAL_MAX_SCORE)]
    max_score: u32,
    /// Seed of the first course (the protocol's by default; 2000000000 starts a validation
    /// block, for choosing among checkpoints without choosing on the reported courses).
    #[arg(long, default_value_t = flapai::eval::EVAL_SEED_BASE)]
    first_course: u64,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Networks: play the online or the target network (default: the run's --policy-net).
    #[arg(long, value_enum)]
    network: Option<flapai::config::PolicyNet>,
}

#[derive(Args, Debug)]
struct WatchArgs {
    /// The run folder (its newest checkpoint) or one checkpoint file in it.
    run: PathBuf,
    /// Output: a path ending in .gif writes an animated GIF, any other a folder of PNG frames.
    #[arg(long)]
    gif: PathBuf,
    /// Networks: play the online or the target network (default: the run's --policy-net).
    #[arg(long, value_enum)]
    network: Option<flapai::config::PolicyNet>,
    /// Seed of the course (default: the first evaluation course).
    #[arg(long, default_value_t = flapai::eval::EVAL_SEED_BASE)]
    seed: u64,
    /// Stop the episode at this score (a GIF of a long game is large: ~38 frames per pipe).
    #[arg(long, default_value_t = 30)]
    max_score: u32,
}

#[derive(Args, Debug)]
struct PlotArgs {
    /// The run folder.
    run: PathBuf,
    /// Output PNG (default: RUN/training.png).
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(Args, Debug)]
struct ExportArgs {
    /// The run folder (its newest checkpoint) or one checkpoint file in it.
    run: PathBuf,
    /// The new run folder (must not exist).
    #[arg(long)]
    out: PathBuf,
    /// Networks: export the online or the target network as the policy (default: the run's
    /// --policy-net).
    #[arg(long, value_enum)]
    network: Option<flapai::config::PolicyNet>,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
enum Experiment {
    /// Every row of the paper's Table 1 (tabular agents and the baseline).
    Paper,
}

#[derive(Args, Debug)]
struct ExperimentArgs {
    /// Which experiment.
    #[arg(value_enum)]
    which: Experiment,
    /// Output folder (must not exist or be empty).
    #[arg(long, default_value_os_t = flapai::experiment::default_out())]
    out: PathBuf,
    /// Training episodes per row.
    #[arg(long, default_value_t = 8000)]
    episodes: u64,
    /// Seed of every row.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Evaluation episodes per row.
    #[arg(long, default_value_t = 100)]
    eval_episodes: u32,
    /// Learning rate of every row (the paper does not state its eta).
    #[arg(long, default_value_t = TrainConfig::default().lr)]
    lr: f64,
}

#[derive(Args, Debug)]
struct DemoArgs {
    /// Physics preset: ple (PyGame-Learning-Environment) or classic (flappy-bird-gymnasium 0.4).
    #[arg(long, value_enum, default_value_t = Physics::Ple)]
    physics: Physics,
    /// Seed of the random course.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Stop the game at this score (a time limit, not a death).
    #[arg(long, default_value_t = 50)]
    max_score: u32,
    /// Save the game: a path ending in .gif writes an animated GIF, any other a folder of PNGs.
    #[arg(long)]
    gif: Option<PathBuf>,
}

#[derive(Args, Debug)]
struct TraceArgs {
    /// Physics preset: ple (PyGame-Learning-Environment) or classic (flappy-bird-gymnasium 0.4).
    #[arg(long, value_enum, default_value_t = Physics::Ple)]
    physics: Physics,
    /// Gap tops of the course, comma or whitespace separated: the three initial pipes in x
    /// order, then one per recycled pipe. Without gaps, a random course from --seed.
    #[arg(long, conflicts_with = "gaps_file")]
    gaps: Option<String>,
    /// File holding the gap tops (comma or whitespace separated).
    #[arg(long)]
    gaps_file: Option<PathBuf>,
    /// Seed of the random course (used when no gaps are given).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Actions, comma or whitespace separated: 1 = flap, 0 = idle.
    #[arg(
        long,
        conflicts_with = "actions_file",
        required_unless_present = "actions_file"
    )]
    actions: Option<String>,
    /// File holding the actions (1 = flap, 0 = idle; comma or whitespace separated).
    #[arg(long)]
    actions_file: Option<PathBuf>,
}

#[derive(Args, Debug)]
struct BenchArgs {
    /// Physics preset to measure.
    #[arg(long, value_enum, default_value_t = Physics::Ple)]
    physics: Physics,
    /// Seconds of work per case (at least).
    #[arg(long, default_value_t = 1.0, value_parser = positive_f64)]
    seconds: f64,
    /// Instead: the tabular trainer's frames per second (default training for N episodes).
    #[arg(long, value_name = "EPISODES", conflicts_with = "nets")]
    tabular: Option<u64>,
    /// Instead: the FFNN's DQN train step (batch 32) and batch-1 acting on each CPU backend.
    #[arg(long)]
    nets: bool,
}

fn positive_f64(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v > 0.0 && v.is_finite() => Ok(v),
        Ok(v) => Err(format!("{v} is not a positive number of seconds")),
        Err(e) => Err(e.to_string()),
    }
}

fn read_text(inline: Option<String>, file: Option<PathBuf>) -> Result<Option<String>> {
    match (inline, file) {
        (Some(s), _) => Ok(Some(s)),
        (None, Some(path)) => std::fs::read_to_string(&path)
            .with_context(|| format!("cannot read {}", path.display()))
            .map(Some),
        (None, None) => Ok(None),
    }
}

/// The hyperparameter flags the user typed on the command line.
fn flags_given(matches: &ArgMatches) -> Vec<String> {
    matches
        .ids()
        // Derive adds an argument group per struct, named after it (`TrainConfig`): not a flag.
        .filter(|id| !id.as_str().starts_with(char::is_uppercase))
        .filter(|id| matches.value_source(id.as_str()) == Some(ValueSource::CommandLine))
        .map(|id| id.as_str().to_owned())
        .collect()
}

fn train(mut args: TrainArgs, matches: &ArgMatches) -> Result<()> {
    let given = flags_given(matches);
    let show = !args.quiet;
    let outcome = if let Some(dir) = &args.resume {
        let fixed: Vec<&String> = given
            .iter()
            .filter(|f| !["resume", "episodes", "quiet"].contains(&f.as_str()))
            .collect();
        if !fixed.is_empty() {
            bail!(
                "--resume continues a run with its saved config; only --episodes may be given \
                 (found --{})",
                fixed[0].replace('_', "-")
            );
        }
        let episodes = given
            .iter()
            .any(|f| f == "episodes")
            .then_some(args.config.episodes);
        flapai::train::train_resume(dir, episodes, show)?
    } else {
        let is_set = |f: &str| given.iter().any(|g| g == f);
        if let Some(p) = args.preset {
            args.config.apply_preset(p, is_set);
        }
        args.config.apply_network_defaults(is_set);
        args.config.validate()?;
        let dir = match args.run_dir {
            Some(d) => d,
            None => default_run_dir(&args.config),
        };
        println!("training {} into {}", args.config.describe(), dir.display());
        flapai::train::train_new(&args.config, &dir, show)?
    };
    if outcome.interrupted {
        println!(
            "stopped at episode {} after {:.1} s; the checkpoint is saved: continue with --resume",
            outcome.episodes, outcome.wall_s
        );
    } else if let Some(report) = outcome.eval {
        println!(
            "trained {} episodes in {:.1} s",
            outcome.episodes, outcome.wall_s
        );
        println!("{}", report.table());
    }
    Ok(())
}

fn default_run_dir(config: &TrainConfig) -> PathBuf {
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

fn eval(args: EvalArgs) -> Result<()> {
    let (agent, config, episode) = flapai::train::load_agent(&args.run, args.network)?;
    let (episodes, cap) = (args.episodes, args.max_score);
    if episodes == 0 || cap == 0 {
        bail!("--episodes and --max-score must be positive");
    }
    if args.first_course.checked_add(u64::from(episodes)).is_none() {
        bail!(
            "--first-course {} + --episodes {episodes} overflows",
            args.first_course
        );
    }
    let report = flapai::eval::evaluate_courses(&agent, &config, args.first_course, episodes, cap);
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!("{} after {episode} training episodes", config.describe());
        println!("{}", report.table());
    }
    Ok(())
}

fn watch(args: WatchArgs) -> Result<()> {
    let (agent, config, episode) = flapai::train::load_agent(&args.run, args.network)?;
    if args.max_score == 0 {
        bail!("--max-score must be positive");
    }
    let (score, pictures) = flapai::watch::record(&agent, &config, args.seed, args.max_score);
    flapai::sim::record::save_episode(&pictures, &args.gif)?;
    println!(
        "{} after {episode} episodes: score {score} on course {}; saved {} pictures to {}",
        config.describe(),
        args.seed,
        pictures.len(),
        args.gif.display()
    );
    Ok(())
}

fn plot(args: PlotArgs) -> Result<()> {
    let (run, config) = flapai::run::RunDir::open(&args.run)?;
    let rows: Vec<flapai::metrics::EpisodeRow> = flapai::metrics::read_rows(&run.metrics_path())?;
    let evals: Vec<flapai::metrics::EvalRow> = flapai::metrics::read_rows(&run.eval_path())?;
    let out = args.out.unwrap_or_else(|| run.path().join("training.png"));
    flapai::plot::training_plot(&rows, &evals, &config.describe(), &out)?;
    println!("wrote {}", out.display());
    Ok(())
}

fn export(args: ExportArgs) -> Result<()> {
    let dst = flapai::train::export(&args.run, &args.out, args.network)?;
    let size = std::fs::metadata(&dst).map(|m| m.len()).unwrap_or(0);
    println!("wrote {} ({size} bytes) and its config", dst.display());
    Ok(())
}

fn experiment(args: ExperimentArgs) -> Result<()> {
    match args.which {
        Experiment::Paper => {
            let base = TrainConfig {
                episodes: args.episodes,
                seed: args.seed,
                eval_episodes: args.eval_episodes,
                lr: args.lr,
                ..TrainConfig::default()
            };
            base.validate()?;
            eprintln!(
                "training the 13 rows of Table 1 ({} episodes each) on {} threads into {}",
                args.episodes,
                rayon::current_num_threads(),
                args.out.display()
            );
            let table = flapai::experiment::run_paper(&base, &args.out)?;
            println!("{}", flapai::experiment::markdown(&table, &base));
            println!(
                "wrote paper-table.md, paper-table.csv and curves.png to {}",
                args.out.display()
            );
        }
    }
    Ok(())
}

fn demo(args: DemoArgs) -> Result<()> {
    let config = EnvConfig {
        physics: args.physics,
        max_score: Some(args.max_score),
        ..EnvConfig::default()
    };
    let run = flapai::demo::play(config, args.seed, args.gif.is_some());
    let end = if run.terminated {
        "died"
    } else {
        "reached the score limit"
    };
    println!(
        "physics {}, seed {}: score {} in {} frames ({end})",
        args.physics.name(),
        args.seed,
        run.score,
        run.steps
    );
    if let Some(path) = args.gif {
        flapai::sim::record::save_episode(&run.pictures, &path)?;
        println!(
            "saved {} pictures to {}",
            run.pictures.len(),
            path.display()
        );
    }
    Ok(())
}

fn trace(args: TraceArgs) -> Result<()> {
    let gaps = read_text(args.gaps, args.gaps_file)?
        .map(|t| flapai::trace::parse_gaps(&t))
        .transpose()?;
    let actions = read_text(args.actions, args.actions_file)?.unwrap_or_default();
    let actions = flapai::trace::parse_actions(&actions)?;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    flapai::trace::run(args.physics, gaps, args.seed, &actions, &mut out)?;
    Ok(())
}

fn bench(args: BenchArgs) -> Result<()> {
    if args.nets {
        for case in flapai::bench::nets(args.seconds)? {
            println!("{}", serde_json::to_string(&case)?);
        }
        return Ok(());
    }
    if let Some(episodes) = args.tabular {
        let result = flapai::bench::tabular(episodes)?;
        println!("{}", serde_json::to_string(&result)?);
        return Ok(());
    }
    let config = EnvConfig {
        physics: args.physics,
        ..EnvConfig::default()
    };
    let result = flapai::bench::run(&config, args.seconds);
    println!("{}", serde_json::to_string(&result)?);
    Ok(())
}

fn main() -> ExitCode {
    flapai::malloc::keep_freed_memory();
    let matches = Cli::command().get_matches();
    let cli = match Cli::from_arg_matches(&matches) {
        Ok(c) => c,
        Err(e) => e.exit(),
    };
    let sub = matches
        .subcommand()
        .map(|(_, m)| m.clone())
        .unwrap_or_default();
    let result = match cli.command {
        Command::Train(a) => train(a, &sub),
        Command::Eval(a) => eval(a),
        Command::Watch(a) => watch(a),
        Command::Plot(a) => plot(a),
        Command::Experiment(a) => experiment(a),
        Command::Export(a) => export(a),
        Command::Demo(a) => demo(a),
        Command::Trace(a) => trace(a),
        Command::Bench(a) => bench(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
