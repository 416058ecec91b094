//! `flapai train`: a new run from its flags (a preset or the agent's defaults, then every flag
//! given on the command line; `flags.rs`), or the continuation of a run with `--resume`.

mod flags;

use std::path::PathBuf;

use anyhow::Result;

use flapai::config::RunConfig;
use flapai::named::Named;

pub use flags::TrainArgs;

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

/// `flapai train`.
pub fn run(args: TrainArgs) -> Result<()> {
    let flags = &args.flags;
    let show = !flags.quiet;
    let outcome = if let Some(dir) = &flags.resume {
        args.check_resume()?;
        let length = flapai::train::Length {
            episodes: flags.length.episodes,
            total_steps: flags.length.total_steps,
        };
        flapai::train::train_resume(dir, length, show)?
    } else {
        let config = args.resolve()?;
        let dir = match &flags.run_dir {
            Some(d) => d.clone(),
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
            outcome.episodes, outcome.env_steps, outcome.wall_s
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

#[cfg(test)]
mod tests {
    use super::*;
    use flapai::agents::tabular::TabularFeatures;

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
        let pooled = cnn.replace(
            "--finalist-max-score 10000",
            "--finalist-max-score 1000 --frame-pool 2",
        );
        for (preset, flags) in [("ffnn", ffnn), ("cnn-full", cnn), ("cnn", &pooled)] {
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

    /// `--preset cnn` is `--preset cnn-full` on pooled frames with its finalists at cap 1000,
    /// the flags it was judged with (`docs/results.md`, "Today's `--preset cnn`").
    #[test]
    fn the_cnn_preset_is_the_judged_variant_of_cnn_full() {
        let judged = [
            "--preset",
            "cnn-full",
            "--frame-pool",
            "2",
            "--finalist-max-score",
            "1000",
        ];
        let cnn = resolve(&["--preset", "cnn"]).unwrap();
        assert_eq!(cnn, resolve(&judged).unwrap());
        assert_eq!(cnn.net().unwrap().frame_pool, 2);
        assert_eq!(
            resolve(&["--preset", "cnn-full"])
                .unwrap()
                .net()
                .unwrap()
                .frame_pool,
            1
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

    /// Every flag of one family is refused for the other, found from the groups that declare
    /// them (a flag added to a group is covered without a list to keep).
    #[test]
    fn every_flag_of_a_family_is_refused_for_the_other() {
        use clap::Args;
        let command = TrainArgs::augment_args(clap::Command::new("flapai"));
        for (group, agent) in [("tabular", "ffnn"), ("network", "qlearning")] {
            let group = command.get_groups().find(|g| g.get_id() == group).unwrap();
            let ids: Vec<_> = group.get_args().collect();
            assert!(ids.len() >= 5, "{ids:?}");
            for id in ids {
                let arg = command.get_arguments().find(|a| a.get_id() == id).unwrap();
                let flag = format!("--{}", arg.get_long().unwrap());
                let mut argv = vec!["--agent", agent, &flag];
                let takes_value = arg.get_action().takes_values();
                let value = arg
                    .get_possible_values()
                    .first()
                    .map_or("1".to_owned(), |v| v.get_name().to_owned());
                if takes_value {
                    argv.push(&value);
                }
                let e = resolve(&argv).unwrap_err().to_string();
                assert!(
                    e.contains(&format!("{flag} does not apply to a {agent} agent")),
                    "{flag}: {e}"
                );
            }
        }
    }

    /// `flapai train --help` gives each hyperparameter's default.
    #[test]
    fn every_hyperparameter_says_its_default() {
        use clap::Args;
        let command = TrainArgs::augment_args(clap::Command::new("flapai"));
        let mut seen = 0;
        for group in command.get_groups() {
            for id in group.get_args() {
                let arg = command.get_arguments().find(|a| a.get_id() == id).unwrap();
                let help = arg.get_help().unwrap().to_string();
                assert!(help.contains("default"), "--{}: {help}", id);
                seen += 1;
            }
        }
        assert!(seen >= 40, "{seen} flags in groups");
    }
}
