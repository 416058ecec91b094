//! The command line: clap's structs (the raw flags) and each subcommand's body, which turns the
//! flags into the library's calls (after ripgrep's `flags/`).

pub mod play;
pub mod tools;
pub mod train;

use clap::{Parser, Subcommand};

/// flapai: reinforcement learning for Flappy Bird, after the FlapAI Bird paper.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Train an agent (no arguments: the paper's best agent) and evaluate it.
    Train(Box<train::TrainArgs>),
    /// Evaluate a run's newest checkpoint: greedy play on fixed evaluation courses.
    Eval(play::EvalArgs),
    /// Draw one greedy episode of a trained agent as an animated GIF or PNG frames.
    Watch(play::WatchArgs),
    /// Draw a run's training curves as PNG.
    Plot(play::PlotArgs),
    /// Copy a run's config and one checkpoint (without a network's replay memory) to a new folder.
    Export(play::ExportArgs),
    /// Copy a run folder (or an experiment's) to carry it to another machine: each run's newest
    /// checkpoint packed to a few MB (its replay memory's frames are played again on unpacking),
    /// its older checkpoints left out.
    Pack(play::PackArgs),
    /// Give back a folder that `flapai pack` wrote, its checkpoints whole (checked byte for byte
    /// against the originals), ready to resume.
    Unpack(play::PackArgs),
    /// Rerun an experiment: paper (every row of the paper's Table 1) or seeds (a preset on many
    /// seeds, with statistics across them).
    Experiment(tools::ExperimentArgs),
    /// Play one game with a hand-written controller and optionally save it as a GIF.
    Demo(play::DemoArgs),
    /// Play an action sequence on a course and print one JSON object per step.
    Trace(tools::TraceArgs),
    /// Measure the simulator's throughput on this machine and print one JSON object.
    Bench(tools::BenchArgs),
    /// Serve the web page (built by web/build.sh) on this machine: play, watch the agents, train.
    Serve(tools::ServeArgs),
}
