//! The subcommands for reproducing and measuring: `experiment` (paper, seeds), `trace`, `bench`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};

use flapai::config::{Preset, RunConfig};
use flapai::sim::{EnvConfig, Physics};

#[derive(Args, Debug)]
pub struct ExperimentArgs {
    #[command(subcommand)]
    which: Experiment,
}

#[derive(Subcommand, Debug)]
enum Experiment {
    /// Every row of the paper's Table 1 (tabular agents and the baseline).
    Paper(PaperArgs),
    /// One preset trained on many seeds (independent processes, resumable), each run's chosen
    /// model evaluated on the protocol, and a report across seeds: mean, median and IQM with
    /// 95% bootstrap intervals.
    Seeds(SeedsArgs),
    /// One report across several `seeds` experiments of one recipe (e.g. seeds 0-4 and 5-9):
    /// every seed's result and the mean, median and IQM over all of them, printed (Markdown, or
    /// JSON with --json); nothing is trained or written.
    Pool(PoolArgs),
}

#[derive(Args, Debug)]
struct PoolArgs {
    /// The experiments' folders (each with its report.json and models/).
    #[arg(required = true, num_args = 2..)]
    dirs: Vec<PathBuf>,
    /// Print the report as JSON instead.
    #[arg(long)]
    json: bool,
}

#[derive(Args, Debug)]
struct PaperArgs {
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
    #[arg(long, default_value_t = 0.95)]
    lr: f64,
}

#[derive(Args, Debug)]
struct SeedsArgs {
    /// The recipe every run trains.
    #[arg(long, value_enum)]
    preset: Preset,
    /// How many seeds.
    #[arg(long, default_value_t = 5)]
    seeds: u64,
    /// The first seed (the runs train seeds F, F + 1, ...).
    #[arg(long, default_value_t = 0)]
    first_seed: u64,
    /// Runs at once (default: one per core, one for the CNN, which uses every core).
    #[arg(long)]
    jobs: Option<usize>,
    /// Training episodes of each run (default: the preset's).
    #[arg(long)]
    episodes: Option<u64>,
    /// Env steps of each run's finished episodes (default: the preset's; see `flapai train
    /// --total-steps`).
    #[arg(long)]
    total_steps: Option<u64>,
    /// Continue an earlier experiment's runs (finished or not) to a longer --episodes or
    /// --total-steps: each run resumes from its newest checkpoint, as if it had been asked for
    /// the longer run.
    #[arg(long)]
    extend: bool,
    /// Output folder (default checkpoints/experiment-seeds-PRESET); the same command again
    /// resumes it.
    #[arg(long)]
    out: Option<PathBuf>,
    /// More `flapai train` flags for every run, after `--`: a variant of the preset, e.g.
    /// `-- --target-tau 0.005 --policy-net target`.
    #[arg(last = true, allow_hyphen_values = true)]
    flags: Vec<String>,
}

pub fn experiment(args: ExperimentArgs) -> Result<()> {
    match args.which {
        Experiment::Paper(args) => paper(args),
        Experiment::Seeds(args) => seeds(args),
        Experiment::Pool(args) => pool(args),
    }
}

fn pool(args: PoolArgs) -> Result<()> {
    let report = flapai::experiment::seeds::pool(&args.dirs)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("{}", flapai::experiment::seeds::markdown(&report));
    }
    Ok(())
}

fn paper(args: PaperArgs) -> Result<()> {
    let mut base = RunConfig::default();
    base.schedule.episodes = args.episodes;
    base.seed = args.seed;
    base.evaluation.episodes = args.eval_episodes;
    base.tabular_mut().expect("a tabular default").lr = args.lr;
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
    Ok(())
}

fn seeds(args: SeedsArgs) -> Result<()> {
    use flapai::experiment::seeds::{Rerun, SeedsOutcome, SeedsPlan, run_seeds};
    use flapai::train::Length;
    let name = args.preset.name();
    if args.seeds == 0
        || args.jobs == Some(0)
        || args.episodes == Some(0)
        || args.total_steps == Some(0)
    {
        bail!("--seeds, --jobs, --episodes and --total-steps must be positive");
    }
    if args.extend && args.episodes.is_none() && args.total_steps.is_none() {
        bail!("--extend needs the new length: --episodes or --total-steps");
    }
    let Some(last) = args.first_seed.checked_add(args.seeds) else {
        bail!(
            "--first-seed {} + --seeds {} overflows",
            args.first_seed,
            args.seeds
        );
    };
    // Every run's config is checked before any starts, as `flapai train` will resolve it.
    let plan = SeedsPlan {
        preset: args.preset,
        seeds: (args.first_seed..last).collect(),
        length: Length {
            episodes: args.episodes,
            total_steps: args.total_steps,
        },
        flags: args.flags,
    };
    let mut argv = vec!["flapai".to_owned(), "--preset".into(), name.into()];
    argv.extend(plan.length.flags());
    argv.extend(plan.flags.iter().cloned());
    // The experiment sets each run's seed, folder and length.
    let experiments = [
        ["--seed", "--run-dir", "--resume"].as_slice(),
        &Length::FLAGS,
    ]
    .concat();
    if let Some(f) = plan.flags.iter().find(|f| {
        let name = f.split_once('=').map_or(f.as_str(), |(name, _)| name);
        experiments.contains(&name)
    }) {
        bail!("{f} is the experiment's to set, not a variant's");
    }
    let check = super::train::resolve_flags(&argv)?;
    let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
    // No more runs at once than seeds: the cores left over go to the runs' threads.
    let jobs = args
        .jobs
        .unwrap_or(if check.agent.sees_frames() { 1 } else { cores })
        .min(plan.seeds.len());
    let out = args
        .out
        .unwrap_or_else(|| PathBuf::from(format!("checkpoints/experiment-seeds-{name}")));
    // Seeds as the README names them: "seed 2", "seeds 0-4".
    let seeds = match args.seeds {
        1 => format!("seed {}", args.first_seed),
        _ => format!("seeds {}-{}", args.first_seed, last - 1),
    };
    eprintln!(
        "--preset {name} on {seeds}, {jobs} at a time, into {}",
        out.display()
    );
    // Every run of the experiment trains with this binary, even if a rebuild replaces its file
    // while the experiment runs (Linux's /proc/self/exe is the running binary, not a path).
    let running = Path::new("/proc/self/exe");
    let exe = if cfg!(target_os = "linux") && running.exists() {
        running.to_path_buf()
    } else {
        std::env::current_exe()?
    };
    let rerun = if args.extend {
        Rerun::Extend
    } else {
        Rerun::Same
    };
    match run_seeds(&plan, &out, jobs, rerun, &exe)? {
        SeedsOutcome::Interrupted => println!(
            "stopped: the same command resumes the experiment, each run from its newest checkpoint"
        ),
        SeedsOutcome::Done(report) => {
            println!("{}", flapai::experiment::seeds::markdown(&report));
            println!(
                "wrote report.md, report.json and curves.png to {}",
                out.display()
            );
        }
    }
    Ok(())
}

#[derive(Args, Debug)]
pub struct TraceArgs {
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

fn read_text(inline: Option<String>, file: Option<PathBuf>) -> Result<Option<String>> {
    match (inline, file) {
        (Some(s), _) => Ok(Some(s)),
        (None, Some(path)) => std::fs::read_to_string(&path)
            .with_context(|| format!("cannot read {}", path.display()))
            .map(Some),
        (None, None) => Ok(None),
    }
}

pub fn trace(args: TraceArgs) -> Result<()> {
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

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Physics preset to measure.
    #[arg(long, value_enum, default_value_t = Physics::Ple)]
    physics: Physics,
    /// Seconds of work per case (at least).
    #[arg(long, default_value_t = 1.0, value_parser = positive_f64)]
    seconds: f64,
    /// Instead: the tabular trainer's frames per second (default training for N episodes).
    #[arg(long, value_name = "EPISODES", conflicts_with = "nets")]
    tabular: Option<u64>,
    /// Instead: the FFNN's and the CNN's DQN train step (batch 32) and acting on each CPU
    /// backend.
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

pub fn bench(args: BenchArgs) -> Result<()> {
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
