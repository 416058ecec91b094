//! The subcommands for reproducing and measuring: `experiment` (paper, seeds), `trace`, `bench`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};

use flapai::config::{Preset, RunConfig};
use flapai::named::Named;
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
    /// Variants of one preset (named sets of `flapai train` flags: --variant, --grid,
    /// --variants) trained over the same seeds, and one report comparing them: per variant the
    /// mean, median and IQM with 95% bootstrap intervals, and its difference from the baseline
    /// (the preset as it is) paired per seed.
    Sweep(SweepArgs),
    /// One report across several `seeds` experiments of one recipe (e.g. seeds 0-4 and 5-9):
    /// every seed's result and the mean, median and IQM over all of them, printed (Markdown, or
    /// JSON with --json); nothing is trained or written.
    Pool(PoolArgs),
    /// The small part of a finished seeds experiment to keep (in a repository, say): its
    /// report, each seed's chosen model and each seed's config, evaluations, finalists and time
    /// table, into a new folder that `pool` reads; no checkpoints.
    Export(ExportArgs),
    /// One run of an experiment, the unit of work every executor runs: task K trains (or
    /// resumes) the run of the plan's K-th seed, evaluates its chosen model on the protocol, and
    /// writes the report if it was the last; a finished run's task ends at once. Run it by hand,
    /// or from a Slurm array, a Kubernetes Indexed Job or GNU parallel (docs/cluster.md).
    Run(RunArgs),
    /// Where each run of an experiment stands: pending, running, stopped, finished or failed,
    /// with its episode, env steps, newest validation and the Slurm job or process holding it.
    Status(StatusArgs),
    /// The report of an experiment now, from its finished runs (the others listed with where
    /// they stand): report.md, report.json and the plots, printed too. Trains nothing.
    Report(StatusArgs),
}

#[derive(Args, Debug)]
struct ExportArgs {
    /// The experiment's folder (made by `flapai experiment seeds`).
    out: PathBuf,
    /// The new folder to write.
    #[arg(long)]
    to: PathBuf,
}

#[derive(Args, Debug)]
struct RunArgs {
    /// The experiment's folder (made by `flapai experiment seeds`).
    out: PathBuf,
    /// Which run: its index in the plan's seeds, from 0 (a Slurm array's $SLURM_ARRAY_TASK_ID).
    #[arg(long)]
    task: usize,
}

#[derive(Args, Debug)]
struct StatusArgs {
    /// The experiment's folder.
    out: PathBuf,
    /// Print it as JSON instead.
    #[arg(long)]
    json: bool,
}

/// Where an experiment's runs train.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum Executor {
    /// Processes on this machine, --jobs at once.
    Local,
    /// One Slurm job array (sbatch), one array task per run.
    Slurm,
    /// None: only write the plan, for another engine to run its tasks (`experiment run`).
    None,
}

/// The scheduler's options, for `--executor slurm`.
#[derive(Args, Debug)]
struct SlurmArgs {
    /// Where the runs train.
    #[arg(long, value_enum, default_value_t = Executor::Local)]
    executor: Executor,
    /// Slurm partition (default: the cluster's).
    #[arg(long)]
    partition: Option<String>,
    /// Each task's time limit, in Slurm's forms ("90" minutes, "2:00:00", "1-00:00:00");
    /// default: the partition's. A task checkpoints and requeues itself before it.
    #[arg(long)]
    time: Option<String>,
    /// CPUs of each task (its threads).
    #[arg(long, default_value_t = 1)]
    cpus_per_task: usize,
    /// Memory of each task, as sbatch's --mem ("4G"; default: the cluster's).
    #[arg(long)]
    mem: Option<String>,
    /// Seconds before the time limit at which a task is signalled to checkpoint and requeue.
    #[arg(long, default_value_t = 300)]
    signal_seconds: u32,
    /// One more sbatch option for every task (repeatable), e.g. --sbatch-arg=--account=lab.
    #[arg(long, allow_hyphen_values = true)]
    sbatch_arg: Vec<String>,
    /// With Slurm: wait for the array to end, then write the report (otherwise the command
    /// returns once submitted, and the last task writes it).
    #[arg(long)]
    wait: bool,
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

/// What every experiment of runs over seeds asks for: the preset, the seeds, their length,
/// where, and how they run.
#[derive(Args, Debug)]
struct PlanArgs {
    /// The recipe every run trains.
    #[arg(long, value_enum)]
    preset: Preset,
    /// How many seeds.
    #[arg(long, default_value_t = 5)]
    seeds: u64,
    /// The first seed (the runs train seeds F, F + 1, ...).
    #[arg(long, default_value_t = 0)]
    first_seed: u64,
    /// Runs at once (default: one per core, one for the CNN, which uses every core), each on
    /// cores / jobs threads: a run left alone at the end goes on with the cores the others
    /// freed (with --executor slurm: the array's limit of running tasks, default none).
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
    /// Output folder (default checkpoints/experiment-seeds-PRESET, or -sweep-PRESET); the same
    /// command again resumes it.
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    slurm: SlurmArgs,
}

/// A plan's checked parts.
struct Plan {
    seeds: Vec<u64>,
    length: flapai::train::Length,
    rerun: flapai::experiment::seeds::Rerun,
    /// Seeds as the README names them: "seed 2", "seeds 0-4".
    named: String,
}

impl PlanArgs {
    fn check(&self) -> Result<Plan> {
        use flapai::experiment::seeds::Rerun;
        if self.seeds == 0
            || self.jobs == Some(0)
            || self.episodes == Some(0)
            || self.total_steps == Some(0)
        {
            bail!("--seeds, --jobs, --episodes and --total-steps must be positive");
        }
        if self.extend && self.episodes.is_none() && self.total_steps.is_none() {
            bail!("--extend needs the new length: --episodes or --total-steps");
        }
        let Some(last) = self.first_seed.checked_add(self.seeds) else {
            bail!(
                "--first-seed {} + --seeds {} overflows",
                self.first_seed,
                self.seeds
            );
        };
        Ok(Plan {
            seeds: (self.first_seed..last).collect(),
            length: flapai::train::Length {
                episodes: self.episodes,
                total_steps: self.total_steps,
            },
            rerun: if self.extend {
                Rerun::Extend
            } else {
                Rerun::Same
            },
            named: match self.seeds {
                1 => format!("seed {}", self.first_seed),
                _ => format!("seeds {}-{}", self.first_seed, last - 1),
            },
        })
    }

    /// Runs at once on this machine: --jobs, or one per core (one for a network that sees
    /// frames, which uses every core); no more than `runs`.
    fn local_jobs(&self, frames: bool, runs: usize) -> usize {
        let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
        self.jobs
            .unwrap_or(if frames { 1 } else { cores })
            .min(runs)
    }

    fn out(&self, kind: &str) -> PathBuf {
        self.out.clone().unwrap_or_else(|| {
            PathBuf::from(format!(
                "checkpoints/experiment-{kind}-{}",
                self.preset.name()
            ))
        })
    }

    fn slurm_options(&self) -> flapai::experiment::seeds::slurm::SlurmOptions {
        let a = &self.slurm;
        flapai::experiment::seeds::slurm::SlurmOptions {
            partition: a.partition.clone(),
            time: a.time.clone(),
            cpus_per_task: a.cpus_per_task,
            mem: a.mem.clone(),
            max_running: self.jobs,
            signal_seconds: a.signal_seconds,
            sbatch_args: a.sbatch_arg.clone(),
        }
    }
}

/// Checks a variant's flags before anything starts: none that the experiment sets itself, and
/// the config of `flapai train` with them resolves. Returns that config (of any seed).
fn check_variant(plan: &flapai::experiment::seeds::SeedsPlan) -> Result<RunConfig> {
    use flapai::train::Length;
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
    super::train::resolve_flags(&plan.train_argv(None))
}

#[derive(Args, Debug)]
struct SeedsArgs {
    #[command(flatten)]
    plan: PlanArgs,
    /// More `flapai train` flags for every run, after `--`: a variant of the preset, e.g.
    /// `-- --target-tau 0.005 --policy-net target`.
    #[arg(last = true, allow_hyphen_values = true)]
    flags: Vec<String>,
}

#[derive(Args, Debug)]
struct SweepArgs {
    #[command(flatten)]
    plan: PlanArgs,
    /// A variant, NAME=FLAGS (repeatable): `--variant 'slow-lr=--lr 0.0001'`.
    #[arg(long, allow_hyphen_values = true)]
    variant: Vec<String>,
    /// A grid of variants, one per value of each flag given (repeatable; combined):
    /// `--grid=--lr=0.001,0.0003 --grid=--batch-size=32,64` makes four variants.
    #[arg(long, allow_hyphen_values = true)]
    grid: Vec<String>,
    /// Variants from a JSON file: {"variants": [{"name": "slow-lr", "flags": "--lr 0.0001"}]}.
    #[arg(long)]
    variants: Option<PathBuf>,
}

pub fn experiment(args: ExperimentArgs) -> Result<()> {
    match args.which {
        Experiment::Paper(args) => paper(args),
        Experiment::Seeds(args) => seeds(args),
        Experiment::Sweep(args) => sweep(args),
        Experiment::Pool(args) => pool(args),
        Experiment::Export(args) => {
            let written = flapai::experiment::seeds::export(&args.out, &args.to)?;
            println!("wrote {} files to {}", written.len(), args.to.display());
            Ok(())
        }
        Experiment::Run(args) => run_task(args),
        Experiment::Status(args) => status(args),
        Experiment::Report(args) => report(args),
    }
}

fn run_task(args: RunArgs) -> Result<()> {
    use flapai::experiment::seeds::{TaskOutcome, slurm};
    let resolve = |argv: &[String]| {
        super::train::resolve_flags(argv).map_err(|e| flapai::Error::invalid(format!("{e:#}")))
    };
    flapai::platform::signal::install_time_limit_handler();
    match flapai::experiment::run_task(&args.out, args.task, &resolve)? {
        TaskOutcome::Finished { result, report } => {
            let mean = result.protocol.as_ref().map_or(f64::NAN, |p| p.mean);
            println!(
                "task {}: seed {} finished: {mean:.2} on the protocol",
                args.task, result.seed
            );
            if let Some(report) = report {
                println!("its experiment's last run: wrote {}", report.display());
            }
        }
        TaskOutcome::Stopped { episode } => {
            println!(
                "task {}: stopped at episode {episode}, its checkpoint saved",
                args.task
            );
            let time_up =
                flapai::platform::signal::TIME_UP.load(std::sync::atomic::Ordering::Relaxed);
            if time_up && std::env::var_os("SLURM_JOB_ID").is_some() {
                // Said first: Slurm ends this process as it requeues the job.
                println!("task {}: requeued before its time limit", args.task);
                slurm::requeue_self()?;
            }
        }
    }
    Ok(())
}

fn status(args: StatusArgs) -> Result<()> {
    let runs = flapai::experiment::status(&args.out)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&runs)?);
    } else {
        println!("{}", flapai::experiment::seeds::status_table(&runs));
    }
    Ok(())
}

fn report(args: StatusArgs) -> Result<()> {
    use flapai::experiment::Report;
    match flapai::experiment::report_now(&args.out)? {
        Report::Seeds(r) if args.json => println!("{}", serde_json::to_string_pretty(&r)?),
        Report::Sweep(r) if args.json => println!("{}", serde_json::to_string_pretty(&r)?),
        Report::Seeds(r) => print_report(&r, &args.out),
        Report::Sweep(r) => print_sweep(&r, &args.out),
    }
    Ok(())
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
    use flapai::experiment::seeds::{SeedsOutcome, SeedsPlan, run_seeds, write_plan};
    let name = args.plan.preset.name();
    let p = args.plan.check()?;
    let plan = SeedsPlan {
        preset: args.plan.preset,
        seeds: p.seeds,
        length: p.length,
        flags: args.flags,
    };
    // Every run's config is checked before any starts, as `flapai train` will resolve it.
    let check = check_variant(&plan)?;
    let out = args.plan.out("seeds");
    match args.plan.slurm.executor {
        Executor::Slurm => {
            eprintln!(
                "--preset {name} on {}, through Slurm, into {}",
                p.named,
                out.display()
            );
            let options = args.plan.slurm_options();
            let exe = std::env::current_exe()?;
            let s = flapai::experiment::seeds::slurm::submit(&plan, &out, p.rerun, &exe, &options)?;
            say_submitted(&s, &out);
            if args.plan.slurm.wait {
                let every = std::time::Duration::from_secs(30);
                match flapai::experiment::seeds::slurm::wait_seeds(&plan, &out, every)? {
                    Some(report) => print_report(&report, &out),
                    None => print_status(&out)?,
                }
            }
        }
        Executor::None => {
            write_plan(&plan, &out, p.rerun)?;
            say_plan(plan.seeds.len(), &out);
        }
        Executor::Local => {
            let jobs = args
                .plan
                .local_jobs(check.agent.sees_frames(), plan.seeds.len());
            eprintln!(
                "--preset {name} on {}, {jobs} at a time, into {}",
                p.named,
                out.display()
            );
            match run_seeds(&plan, &out, jobs, p.rerun, &this_binary()?)? {
                SeedsOutcome::Interrupted => say_stopped(),
                SeedsOutcome::Done(report) => print_report(&report, &out),
            }
        }
    }
    Ok(())
}

fn sweep(args: SweepArgs) -> Result<()> {
    use flapai::experiment::sweep::{self, SweepPlan, Variant};
    let p = args.plan.check()?;
    let mut variants = Vec::new();
    for spec in &args.variant {
        variants.push(Variant::parse(spec)?);
    }
    variants.extend(Variant::grid(&args.grid)?);
    if let Some(file) = &args.variants {
        variants.extend(Variant::from_file(file)?);
    }
    let plan = SweepPlan::new(args.plan.preset, p.seeds, p.length, variants)?;
    // Every variant's flags are checked before anything starts.
    let mut frames = false;
    for v in &plan.variants {
        let config =
            check_variant(&plan.variant_plan(v)).with_context(|| format!("variant {}", v.name))?;
        frames |= config.agent.sees_frames();
    }
    let out = args.plan.out("sweep");
    let runs = plan.variants.len() * plan.seeds.len();
    let what = format!(
        "--preset {}: {} variants (the baseline and {}) on {}",
        plan.preset.name(),
        plan.variants.len(),
        plan.variants[1..]
            .iter()
            .map(|v| v.name.as_str())
            .collect::<Vec<_>>()
            .join(", "),
        p.named
    );
    match args.plan.slurm.executor {
        Executor::Slurm => {
            eprintln!("{what}, through Slurm, into {}", out.display());
            let exe = std::env::current_exe()?;
            let s = sweep::submit(&plan, &out, p.rerun, &exe, &args.plan.slurm_options())?;
            say_submitted(&s, &out);
            if args.plan.slurm.wait {
                let every = std::time::Duration::from_secs(30);
                match sweep::wait(&plan, &out, every)? {
                    Some(report) => print_sweep(&report, &out),
                    None => print_status(&out)?,
                }
            }
        }
        Executor::None => {
            sweep::open_sweep(&out, &plan, p.rerun)?;
            say_plan(runs, &out);
        }
        Executor::Local => {
            let jobs = args.plan.local_jobs(frames, runs);
            eprintln!("{what}, {jobs} at a time, into {}", out.display());
            match sweep::run_local(&plan, &out, jobs, p.rerun, &this_binary()?)? {
                None => say_stopped(),
                Some(report) => print_sweep(&report, &out),
            }
        }
    }
    Ok(())
}

/// Every run trains with this binary, even if a rebuild replaces its file while the experiment
/// runs (Linux's /proc/self/exe is the running binary, not a path).
fn this_binary() -> Result<PathBuf> {
    let running = Path::new("/proc/self/exe");
    Ok(if cfg!(target_os = "linux") && running.exists() {
        running.to_path_buf()
    } else {
        std::env::current_exe()?
    })
}

fn say_stopped() {
    println!(
        "stopped: the same command resumes the experiment, each run from its newest checkpoint"
    );
}

fn say_plan(runs: usize, out: &Path) {
    println!(
        "wrote the plan of {} to {}: run `flapai experiment run {} --task K` for K in 0..{runs}",
        count(runs, "run"),
        out.display(),
        out.display()
    );
}

fn say_submitted(s: &flapai::experiment::seeds::slurm::Submitted, out: &Path) {
    for run in &s.finished {
        eprintln!("{run}: finished earlier");
    }
    for (run, job) in &s.queued {
        eprintln!("{run}: already queued or running as Slurm job {job}");
    }
    match &s.job {
        Some((job, tasks)) => println!(
            "submitted {} as Slurm job array {job} ({}); follow it with `flapai experiment \
             status {}`",
            count(tasks.len(), "run"),
            out.join("slurm/array.sh").display(),
            out.display()
        ),
        None => println!("nothing to submit: every run is finished or queued"),
    }
}

fn print_status(out: &Path) -> Result<()> {
    let runs = flapai::experiment::status(out)?;
    println!("{}", flapai::experiment::seeds::status_table(&runs));
    Ok(())
}

fn print_sweep(report: &flapai::experiment::sweep::SweepReport, out: &Path) {
    println!("{}", flapai::experiment::sweep::markdown(report));
    println!(
        "wrote report.md, report.json, iqm.png and curves.png to {}",
        out.display()
    );
}

fn print_report(report: &flapai::experiment::seeds::SeedsReport, out: &Path) {
    println!("{}", flapai::experiment::seeds::markdown(report));
    println!(
        "wrote report.md, report.json and curves.png to {}",
        out.display()
    );
}

/// `n` things, in the singular for one.
fn count(n: usize, thing: &str) -> String {
    match n {
        1 => format!("1 {thing}"),
        n => format!("{n} {thing}s"),
    }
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
pub struct ServeArgs {
    /// The page's folder, as web/build.sh writes it.
    #[arg(default_value = "web/dist")]
    dir: PathBuf,
    /// Address and port to listen on (port 0: any free one). Only this machine can reach the
    /// default; 0.0.0.0:PORT opens the page to the network.
    #[arg(long, default_value = "127.0.0.1:8000")]
    addr: String,
}

pub fn serve(args: ServeArgs) -> Result<()> {
    flapai::serve::serve(&args.dir, &args.addr, |addr| {
        // One line, flushed: a script (or a test) reads the address from it.
        println!(
            "serving {} on http://{addr}/ (Ctrl-C stops)",
            args.dir.display()
        );
        let _ = std::io::Write::flush(&mut std::io::stdout());
    })?;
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
