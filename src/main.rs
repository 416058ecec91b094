//! The `flapai` command: parse, dispatch, map errors to exit codes.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};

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
    /// Play one game with a hand-written controller and optionally save it as a GIF.
    Demo(DemoArgs),
    /// Play an action sequence on a course and print one JSON object per step.
    Trace(TraceArgs),
    /// Measure the simulator's throughput on this machine and print one JSON object.
    Bench(BenchArgs),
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
    let config = EnvConfig {
        physics: args.physics,
        ..EnvConfig::default()
    };
    let result = flapai::bench::run(&config, args.seconds);
    println!("{}", serde_json::to_string(&result)?);
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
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
