//! The subcommands that use a trained agent or a run folder: `eval`, `watch`, `export`, `plot`,
//! and `demo` (a hand-written controller).

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::Args;

use flapai::agents::net::PolicyNet;
use flapai::eval::{EVAL_EPISODES, EVAL_MAX_SCORE, EVAL_SEED_BASE};
use flapai::named::Named;
use flapai::sim::{EnvConfig, Physics};

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// The run folder (its chosen model: its best finalist if it has them, else its best.ckpt
    /// if it has one, else its newest checkpoint) or one checkpoint file in it.
    run: PathBuf,
    /// Evaluation courses (the protocol's N; the run's own periodic evaluations use its
    /// --eval-episodes).
    #[arg(long, default_value_t = EVAL_EPISODES)]
    episodes: u32,
    /// Score cap per course (the run's own evaluations use its --eval-max-score).
    #[arg(long, default_value_t = EVAL_MAX_SCORE)]
    max_score: u32,
    /// Seed of the first course (the protocol's by default; 2000000000 starts a validation
    /// block, for choosing among checkpoints without choosing on the reported courses).
    #[arg(long, default_value_t = EVAL_SEED_BASE)]
    first_course: u64,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Networks: play the online or the target network (default: the run's --policy-net).
    #[arg(long, value_enum)]
    network: Option<PolicyNet>,
}

pub fn eval(args: EvalArgs) -> Result<()> {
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
    let loaded = flapai::run::load_chosen(&args.run, args.network)?;
    let env = loaded.config.train_env();
    let report = flapai::eval::evaluate(&loaded.policy, &env, args.first_course, episodes, cap);
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "{} after {} training episodes ({})",
            loaded.config.describe(),
            loaded.episode,
            loaded.choice.describe()
        );
        println!("{}", report.table());
    }
    Ok(())
}

#[derive(Args, Debug)]
pub struct WatchArgs {
    /// The run folder (its best.ckpt if it has one, else its newest checkpoint) or one
    /// checkpoint file in it.
    run: PathBuf,
    /// Output: a path ending in .gif writes an animated GIF, any other a new or empty folder of
    /// PNG frames.
    #[arg(long)]
    gif: PathBuf,
    /// Networks: play the online or the target network (default: the run's --policy-net).
    #[arg(long, value_enum)]
    network: Option<PolicyNet>,
    /// Seed of the course (default: the first evaluation course).
    #[arg(long, default_value_t = EVAL_SEED_BASE)]
    seed: u64,
    /// Stop the episode at this score (a GIF of a long game is large: ~38 frames per pipe).
    #[arg(long, default_value_t = 30)]
    max_score: u32,
}

pub fn watch(args: WatchArgs) -> Result<()> {
    if args.max_score == 0 {
        bail!("--max-score must be positive");
    }
    flapai::sim::record::check_output(&args.gif)?;
    let loaded = flapai::run::load_chosen(&args.run, args.network)?;
    let env = loaded.config.train_env();
    let (score, pictures) = flapai::watch::record(&loaded.policy, &env, args.seed, args.max_score);
    flapai::sim::record::save_episode(&pictures, &args.gif)?;
    println!(
        "{} after {} episodes: score {score} on course {}; saved {} pictures to {}",
        loaded.config.describe(),
        loaded.episode,
        args.seed,
        pictures.len(),
        args.gif.display()
    );
    Ok(())
}

#[derive(Args, Debug)]
pub struct PlotArgs {
    /// The run folder.
    run: PathBuf,
    /// Output PNG (default: RUN/training.png).
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn plot(args: PlotArgs) -> Result<()> {
    let (run, config) = flapai::run::RunDir::open(&args.run)?;
    let rows: Vec<flapai::metrics::EpisodeRow> = flapai::metrics::read_rows(&run.metrics_path())?;
    let evals: Vec<flapai::metrics::EvalRow> = flapai::metrics::read_rows(&run.eval_path())?;
    let out = args.out.unwrap_or_else(|| run.path().join("training.png"));
    flapai::plot::training_plot(&rows, &evals, &config.describe(), &out)?;
    println!("wrote {}", out.display());
    Ok(())
}

#[derive(Args, Debug)]
pub struct ExportArgs {
    /// The run folder (its best.ckpt if it has one, else its newest checkpoint) or one
    /// checkpoint file in it.
    run: PathBuf,
    /// The new run folder (must not exist).
    #[arg(long)]
    out: PathBuf,
    /// Networks: export the online or the target network as the policy (default: the run's
    /// --policy-net).
    #[arg(long, value_enum)]
    network: Option<PolicyNet>,
}

pub fn export(args: ExportArgs) -> Result<()> {
    let dst = flapai::run::export(&args.run, &args.out, args.network)?;
    let size = std::fs::metadata(&dst).map(|m| m.len()).unwrap_or(0);
    println!("wrote {} ({size} bytes) and its config", dst.display());
    Ok(())
}

#[derive(Args, Debug)]
pub struct PackArgs {
    /// The folder: a run, or an experiment's folder of runs.
    folder: PathBuf,
    /// The new folder (must not exist).
    #[arg(long)]
    out: PathBuf,
}

pub fn pack(args: PackArgs) -> Result<()> {
    let carried = flapai::run::pack_folder(&args.folder, &args.out)?;
    report_carried(&carried, "packed");
    println!("wrote {}", args.out.display());
    Ok(())
}

pub fn unpack(args: PackArgs) -> Result<()> {
    let carried = flapai::run::unpack_folder(&args.folder, &args.out)?;
    report_carried(&carried, "unpacked, the same bytes as the original");
    println!("wrote {}: resume it as it was started", args.out.display());
    Ok(())
}

fn report_carried(carried: &[flapai::run::Carried], what: &str) {
    for c in carried {
        let size = std::fs::metadata(&c.path).map_or(0, |m| m.len());
        println!(
            "{}: {what} ({} episodes, {} transitions in its memory; {size} bytes, the whole checkpoint {} bytes)",
            c.path.display(),
            c.summary.episodes,
            c.summary.transitions,
            c.summary.full_bytes
        );
    }
}

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Physics preset: ple (PyGame-Learning-Environment) or classic (flappy-bird-gymnasium 0.4).
    #[arg(long, value_enum, default_value_t = Physics::Ple)]
    physics: Physics,
    /// Seed of the random course.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Stop the game at this score (a time limit, not a death).
    #[arg(long, default_value_t = 50)]
    max_score: u32,
    /// Save the game: a path ending in .gif writes an animated GIF, any other a new or empty
    /// folder of PNG frames.
    #[arg(long)]
    gif: Option<PathBuf>,
}

pub fn demo(args: DemoArgs) -> Result<()> {
    let config = EnvConfig {
        physics: args.physics,
        max_score: Some(args.max_score),
        ..EnvConfig::default()
    };
    if let Some(path) = &args.gif {
        flapai::sim::record::check_output(path)?;
    }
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
