//! CPU smoke training of the feature Q-networks on ndarray: the loss on a fixed batch falls, a
//! task with a known answer is learned, a record round trip continues exactly, same seed same
//! network.

use burn::prelude::Device;
use flapai::agents::net::{Batch, Learner, LearnerConfig};
use flapai::model::{BackendKind, Ffnn, LinearQ, QNetwork};

fn ffnn(d: &Device) -> QNetwork {
    QNetwork::Ffnn(Ffnn::new(d))
}

fn linear(d: &Device) -> QNetwork {
    QNetwork::Linear(LinearQ::new(d))
}

fn config() -> LearnerConfig {
    LearnerConfig {
        lr: 1e-2,
        gamma: 0.0,
        huber: true,
        grad_clip: Some(10.0),
        double: false,
    }
}

/// A one-step task: obs (x, 0, 0) with x = +-0.5; action 0 pays 1 when x > 0, action 1 pays 1
/// when x < 0; every transition is terminal.
fn bandit(n: usize) -> Batch {
    let mut b = Batch::default();
    for i in 0..n {
        let x = if i % 2 == 0 { 0.5 } else { -0.5 };
        let a = ((i / 2) % 2) as i64;
        let good = (x > 0.0 && a == 0) || (x < 0.0 && a == 1);
        b.obs.extend([x, 0.1, -0.2]);
        b.actions.push(a);
        b.rewards.push(if good { 1.0 } else { 0.0 });
        b.next_obs.extend([0.0, 0.0, 0.0]);
        b.not_done.push(0.0);
    }
    b
}

fn learns_the_bandit(init: impl Fn(&Device) -> QNetwork) {
    let mut l = Learner::new(init, 3, BackendKind::Ndarray, config(), 7).unwrap();
    let b = bandit(32);
    let first = l.train_dqn(&b);
    let mut last = first;
    for _ in 0..300 {
        last = l.train_dqn(&b);
    }
    assert!(last < first * 0.2, "loss {first} -> {last}");
    let q = l.q_values(&[0.5, 0.1, -0.2, -0.5, 0.1, -0.2], 2);
    assert!(q[0] > q[1], "x > 0: flap is right, got {q:?}");
    assert!(q[3] > q[2], "x < 0: idle is right, got {q:?}");
}

#[test]
fn the_ffnn_learns_a_task_with_a_known_answer() {
    learns_the_bandit(ffnn);
}

#[test]
fn the_linear_model_learns_a_task_with_a_known_answer() {
    learns_the_bandit(linear);
}

#[test]
fn same_seed_same_network_and_a_record_round_trip_continues_exactly() {
    let b = bandit(32);
    let mut a = Learner::new(ffnn, 3, BackendKind::Ndarray, config(), 3).unwrap();
    let mut c = Learner::new(ffnn, 3, BackendKind::Ndarray, config(), 3).unwrap();
    let obs = [0.3, -0.2, 0.5];
    assert_eq!(a.q_values(&obs, 1), c.q_values(&obs, 1));
    let other = Learner::new(ffnn, 3, BackendKind::Ndarray, config(), 4).unwrap();
    assert_ne!(a.q_values(&obs, 1), other.q_values(&obs, 1));
    for _ in 0..20 {
        a.train_dqn(&b);
        c.train_dqn(&b);
    }
    // Save a, restore into a fresh learner, and train both on: identical from here on.
    let record = a.to_record().unwrap();
    let mut restored = Learner::new(ffnn, 3, BackendKind::Ndarray, config(), 99).unwrap();
    restored.load_record(&record).unwrap();
    assert_eq!(restored.q_values(&obs, 1), a.q_values(&obs, 1));
    for _ in 0..20 {
        let (x, y) = (a.train_dqn(&b), restored.train_dqn(&b));
        assert_eq!(x.to_bits(), y.to_bits());
    }
    assert_eq!(restored.q_values(&obs, 1), a.q_values(&obs, 1));
    // The target network moves only when synced.
    let before = a.target_q_values(&obs, 1);
    a.train_dqn(&b);
    assert_eq!(a.target_q_values(&obs, 1), before);
    a.sync_target();
    assert_eq!(a.target_q_values(&obs, 1), a.q_values(&obs, 1));
}

/// The bandit from pixels: a bright bar in the top half of a 2-frame stack pays action 0,
/// in the bottom half action 1.
fn pixel_bandit(n: usize) -> Batch {
    let len = 2 * flapai::sim::FRAME_LEN;
    let mut b = Batch::default();
    for i in 0..n {
        let top = i % 2 == 0;
        let a = ((i / 2) % 2) as i64;
        let mut x = vec![0.0f32; len];
        let rows = if top { 10..20 } else { 60..70 };
        for f in 0..2 {
            for r in rows.clone() {
                for c in 20..60 {
                    x[f * flapai::sim::FRAME_LEN + r * 80 + c] = 1.0;
                }
            }
        }
        let good = (top && a == 0) || (!top && a == 1);
        b.obs.extend(&x);
        b.actions.push(a);
        b.rewards.push(if good { 1.0 } else { 0.0 });
        b.next_obs.extend(vec![0.0; len]);
        b.not_done.push(0.0);
    }
    b
}

#[test]
fn the_cnn_learns_a_task_with_a_known_answer_from_pixels() {
    use flapai::model::{Cnn, CnnConfig};
    let shape = CnnConfig {
        frames: 2,
        side: 80,
        pool: 1,
    };
    let len = 2 * flapai::sim::FRAME_LEN;
    let config = LearnerConfig {
        lr: 1e-3,
        ..config()
    };
    let init = move |d: &Device| QNetwork::Cnn(Cnn::new(shape, d));
    let mut l = Learner::new(init, len, BackendKind::Ndarray, config, 7).unwrap();
    let b = pixel_bandit(8);
    let first = l.train_dqn(&b);
    let mut last = first;
    for _ in 0..40 {
        last = l.train_dqn(&b);
    }
    assert!(last < first * 0.2, "loss {first} -> {last}");
    let q = l.q_values(&b.obs[..2 * len], 2);
    assert!(q[0] > q[1], "bar on top: flap is right, got {q:?}");
    assert!(q[3] > q[2], "bar below: idle is right, got {q:?}");
}

#[test]
fn soft_target_updates_move_the_target_by_tau() {
    let mut l = Learner::new(ffnn, 3, BackendKind::Ndarray, config(), 5).unwrap();
    let obs = [0.3, -0.2, 0.1];
    let before = l.target_q_values(&obs, 1);
    for _ in 0..50 {
        l.train_dqn(&bandit(8));
    }
    let online = l.q_values(&obs, 1);
    assert_eq!(
        l.target_q_values(&obs, 1),
        before,
        "training leaves the target alone"
    );
    l.soft_update_target(0.0);
    assert_eq!(l.target_q_values(&obs, 1), before, "tau 0 changes nothing");
    l.soft_update_target(1.0);
    let after = l.target_q_values(&obs, 1);
    for (a, o) in after.iter().zip(&online) {
        assert!(
            (a - o).abs() < 1e-6,
            "tau 1 copies the online network: {after:?} vs {online:?}"
        );
    }
}
