//! Run folders made by older flapai versions (run format 1: one flat `config.json`, every
//! hyperparameter side by side) still evaluate and resume: a run whose config is rewritten in the
//! old format continues exactly as the same run left alone.
#![recursion_limit = "256"]

use std::path::Path;

use flapai::agents::AgentKind;
use flapai::agents::net::LearnMode;
use flapai::config::{AgentConfig, RunConfig};
use flapai::metrics::deterministic_rows;
use flapai::model::BackendKind;
use flapai::train::{Length, train_new, train_resume};
use serde_json::json;

/// `config` as flapai's format 1 wrote it (the fields of its `TrainConfig`, in its order).
fn format_1(c: &RunConfig) -> serde_json::Value {
    let tabular = match &c.family {
        AgentConfig::Tabular(t) => t.clone(),
        AgentConfig::Network(_) => Default::default(),
    };
    let net = c.net().cloned().unwrap_or_default();
    let epsilon = if c.agent.is_network() {
        net.epsilon_final
    } else {
        tabular.epsilon
    };
    let gamma = if c.agent.is_network() {
        net.gamma
    } else {
        tabular.gamma
    };
    let order = if c.agent.is_network() {
        net.order
    } else {
        tabular.order
    };
    json!({
        "flapai": "0.1.0",
        "format": 1,
        "config": {
            "agent": c.agent,
            "physics": c.env.physics,
            "discretization": tabular.discretization,
            "features": tabular.features,
            "order": order,
            "epsilon": epsilon,
            "epsilon_decay": tabular.epsilon_decay,
            "lr": tabular.lr,
            "lr_decay": tabular.lr_decay,
            "gamma": gamma,
            "flap_prob": c.flap_prob,
            "episodes": c.schedule.episodes,
            "seed": c.seed,
            "reward_alive": c.env.reward_alive,
            "reward_pipe": c.env.reward_pipe,
            "reward_death": c.env.reward_death,
            "train_max_score": c.env.train_max_score,
            "checkpoint_every": c.checkpoints.every,
            "eval_every": c.evaluation.every,
            "eval_episodes": c.evaluation.episodes,
            "eval_max_score": c.evaluation.max_score,
            "mode": net.mode,
            "backend": net.backend,
            "net_lr": net.lr,
            "net_lr_final": net.lr_final,
            "net_lr_steps": net.lr_steps,
            "batch_size": net.batch_size,
            "replay_capacity": net.replay_capacity,
            "learning_starts": net.learning_starts,
            "train_every": net.train_every,
            "target_every": net.target_every,
            "epsilon_start": net.epsilon_start,
            "epsilon_steps": net.epsilon_steps,
            "ebu_beta": net.ebu_beta,
            "double_dqn": net.double_dqn,
            "mse": !net.huber,
            "grad_clip": net.grad_clip,
            "target_tau": net.target_tau,
            "policy_net": net.policy_net,
            "envs": net.envs,
            "frames": net.frames,
            "checkpoint_minutes": c.checkpoints.minutes,
            "no_checkpoint_replay": !net.checkpoint_replay,
        }
    })
}

/// Trains `config` whole, and to `stop` episodes in another folder whose config is then
/// rewritten in format 1; that folder evaluates, resumes and ends with the whole run's rows.
fn an_old_run_resumes_exactly(config: RunConfig, stop: u64) {
    let tmp = tempfile::tempdir().unwrap();
    let (whole, old) = (tmp.path().join("whole"), tmp.path().join("old"));
    train_new(&config, &whole, false).unwrap();
    let mut first = config.clone();
    first.schedule.episodes = stop;
    train_new(&first, &old, false).unwrap();
    let text = serde_json::to_string_pretty(&format_1(&first)).unwrap();
    std::fs::write(old.join("config.json"), text).unwrap();
    let (_, read) = flapai::run::RunDir::open(&old).unwrap();
    // Format 1's periodic evaluations played the protocol's courses, and still do.
    let mut want = first.clone();
    want.evaluation.first_course = flapai::eval::EVAL_SEED_BASE;
    assert_eq!(
        read, want,
        "format 1 reads as the config it was written from"
    );
    flapai::run::load_policy(&old, None).unwrap();
    train_resume(&old, Length::episodes(config.schedule.episodes), false).unwrap();
    let rows = |d: &Path| deterministic_rows(d).unwrap();
    assert_eq!(rows(&old), rows(&whole));
}

#[test]
fn an_old_tabular_run_resumes_exactly() {
    let mut c = RunConfig::new(AgentKind::Sarsa);
    c.schedule.episodes = 300;
    c.checkpoints.every = 50;
    c.evaluation.episodes = 5;
    c.evaluation.max_score = 20;
    c.tabular_mut().unwrap().epsilon = 0.02;
    an_old_run_resumes_exactly(c, 150);
}

#[test]
fn an_old_network_run_resumes_exactly() {
    let mut c = RunConfig::new(AgentKind::Ffnn);
    c.schedule.episodes = 30;
    c.checkpoints.every = 10;
    c.evaluation.episodes = 2;
    c.evaluation.max_score = 5;
    let n = c.net_mut().unwrap();
    (n.backend, n.mode, n.learning_starts, n.lr_final) =
        (BackendKind::Ndarray, LearnMode::Dqn, 100, Some(1e-4));
    an_old_run_resumes_exactly(c, 20);
}

/// Every model committed under `docs/results/` (each experiment's chosen models, exported) still
/// loads and plays: its config and checkpoint are read by this flapai.
#[test]
fn every_committed_result_model_still_loads_and_plays() {
    let results = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/results");
    let mut models = Vec::new();
    for experiment in std::fs::read_dir(&results).unwrap().flatten() {
        if let Ok(dirs) = std::fs::read_dir(experiment.path().join("models")) {
            models.extend(dirs.flatten().map(|d| d.path()));
        }
    }
    assert!(models.len() >= 5, "models under {}", results.display());
    for model in models {
        let out = std::process::Command::new(assert_cmd::cargo::cargo_bin("flapai"))
            .arg("eval")
            .arg(&model)
            .args(["--episodes", "1", "--max-score", "1", "--json"])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}: {}",
            model.display(),
            String::from_utf8_lossy(&out.stderr)
        );
    }
}
