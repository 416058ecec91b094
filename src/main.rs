//! The `flapai` command: parse, dispatch, map errors to exit codes. The flags and each
//! subcommand's body live in `cli/`.

mod cli;

use std::process::ExitCode;

use clap::Parser;

use cli::{Cli, Command, play, tools, train};

fn main() -> ExitCode {
    flapai::platform::malloc::keep_freed_memory();
    flapai::platform::signal::watch_pauses();
    let cli = Cli::parse();
    if let Err(e) = flapai::platform::simd::check() {
        eprintln!("error: {e}");
        return ExitCode::FAILURE;
    }
    let result = match cli.command {
        Command::Train(a) => train::run(*a),
        Command::Eval(a) => play::eval(a),
        Command::Watch(a) => play::watch(a),
        Command::Plot(a) => play::plot(a),
        Command::Export(a) => play::export(a),
        Command::Pack(a) => play::pack(a),
        Command::Unpack(a) => play::unpack(a),
        Command::Experiment(a) => tools::experiment(a),
        Command::Demo(a) => play::demo(a),
        Command::Trace(a) => tools::trace(a),
        Command::Bench(a) => tools::bench(a),
        Command::Serve(a) => tools::serve(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
