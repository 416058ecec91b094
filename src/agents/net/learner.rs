//! The learner of the Q-network agents: the online network, its target copy and the optimizer,
//! and one gradient step on a minibatch. Acting, memories and schedules live elsewhere.
//!
//! Targets are detached (the paper's code let gradients flow through them): they are computed
//! on the plain device with the target network and enter the loss as constants.

use std::sync::Mutex;

use burn::module::{ModuleMapper, ModuleVisitor, Param};
use burn::nn::loss::{HuberLossConfig, MseLoss, Reduction};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use burn::tensor::Bytes;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::model::{BackendKind, QNetwork, device, without_panics};

/// How a gradient step is taken.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LearnerConfig {
    /// Adam's learning rate.
    pub lr: f64,
    /// Discount of the TD target.
    pub gamma: f32,
    /// Huber loss (delta 1) instead of the squared error.
    pub huber: bool,
    /// Clip the gradient's L2 norm at this.
    pub grad_clip: Option<f32>,
    /// Double DQN: the online network picks the next action, the target network values it.
    pub double: bool,
}

impl LearnerConfig {
    /// The step `../shared/reference/ffnn_step.py` and `cnn_step.py` time: Adam at 1e-4, gamma
    /// 0.99, Huber, no clipping, plain DQN targets (the benchmarks' configuration).
    pub const REFERENCE: LearnerConfig = LearnerConfig {
        lr: 1e-4,
        gamma: 0.99,
        huber: true,
        grad_clip: None,
        double: false,
    };
}

/// A minibatch of transitions, flat and row-major, ready to become tensors.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Batch {
    /// `[n, input_len]` inputs of s.
    pub obs: Vec<f32>,
    /// Actions taken (0 = flap, 1 = idle).
    pub actions: Vec<i64>,
    /// The reward of each transition.
    pub rewards: Vec<f32>,
    /// `[n, input_len]` inputs of s'.
    pub next_obs: Vec<f32>,
    /// 0 where s' ended the episode by death (no bootstrap), 1 otherwise (truncation included).
    pub not_done: Vec<f32>,
}

impl Batch {
    /// Transitions in the batch.
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// Whether the batch holds no transition.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }
}

/// Burn seeds its backends globally: weight initialization holds this lock between seeding and
/// drawing, so concurrent learners (tests run in parallel threads) still start from their seeds.
static INIT: Mutex<()> = Mutex::new(());

/// Online network, target network, optimizer.
pub struct Learner {
    online: QNetwork,
    target: QNetwork,
    optim: ModuleOptimizer,
    config: LearnerConfig,
    /// Elements of one input row.
    input_len: usize,
    /// The backend's plain device (targets, acting) and its autodiff twin (training).
    plain: Device,
    ad: Device,
}

impl Learner {
    /// A learner whose networks `init` builds, on `backend`, from `seed`, for inputs of
    /// `input_len` elements.
    pub fn new(
        init: impl Fn(&Device) -> QNetwork,
        input_len: usize,
        backend: BackendKind,
        config: LearnerConfig,
        seed: u64,
    ) -> Result<Self> {
        let plain = device(backend)?;
        let ad = plain.clone().autodiff();
        let online = {
            let _guard = INIT.lock().unwrap_or_else(|p| p.into_inner());
            ad.seed(seed);
            let m = init(&ad);
            // Burn initializes parameters lazily, on first use: use them now, under the lock.
            let zeros = TensorData::new(vec![0.0f32; input_len], [1, input_len]);
            let _ = m.forward(Tensor::from_data(zeros, &ad)).into_data();
            m
        };
        let target = online.valid();
        Ok(Learner {
            online,
            target,
            optim: Self::optimizer(&config),
            config,
            input_len,
            plain,
            ad,
        })
    }

    fn optimizer(config: &LearnerConfig) -> ModuleOptimizer {
        let adam = AdamConfig::new().with_epsilon(1e-8);
        let adam = match config.grad_clip {
            Some(c) => {
                adam.with_grad_clipping(Some(burn::grad_clipping::GradientClippingConfig::Norm(c)))
            }
            None => adam,
        };
        adam.init()
    }

    /// The hyperparameters it learns with.
    pub fn config(&self) -> &LearnerConfig {
        &self.config
    }

    /// A copy of the online network without autodiff, for acting, and its device.
    pub fn online(&self) -> (QNetwork, Device) {
        (self.online.valid(), self.plain.clone())
    }

    /// The target network and its device.
    pub fn target(&self) -> (QNetwork, Device) {
        (self.target.clone(), self.plain.clone())
    }

    fn tensor(&self, data: &[f32], rows: usize, cols: usize, dev: &Device) -> Tensor<2> {
        Tensor::from_data(TensorData::new(data.to_vec(), [rows, cols]), dev)
    }

    fn inputs(&self, data: &[f32], n: usize, dev: &Device) -> Tensor<2> {
        self.tensor(data, n, self.input_len, dev)
    }

    /// Q-values of the online network for `n` inputs (`[n, input_len]` flat): `[n, 2]` flat.
    pub fn q_values(&self, obs: &[f32], n: usize) -> Vec<f32> {
        let x = self.inputs(obs, n, &self.plain);
        self.online
            .valid()
            .forward(x)
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32 Q-values")
    }

    /// Q-values of the target network (`[n, 2]` flat), for targets computed on the host (EBU).
    pub fn target_q_values(&self, obs: &[f32], n: usize) -> Vec<f32> {
        let x = self.inputs(obs, n, &self.plain);
        self.target
            .forward(x)
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32 Q-values")
    }

    /// One step on a DQN minibatch: y = r + gamma * not_done * Q_target(s', a*), with a* the
    /// target's (or, double DQN, the online network's) greedy action. Returns the loss.
    pub fn train_dqn(&mut self, b: &Batch) -> f32 {
        let n = b.len();
        let next = self.inputs(&b.next_obs, n, &self.plain);
        let q_next = self.target.forward(next.clone());
        let best = if self.config.double {
            let pick = self.online.valid().forward(next).argmax(1);
            q_next.gather(1, pick)
        } else {
            q_next.max_dim(1)
        };
        let r = self.tensor(&b.rewards, n, 1, &self.plain);
        let nd = self.tensor(&b.not_done, n, 1, &self.plain);
        let y = r + best * nd * self.config.gamma;
        self.step(&b.obs, &b.actions, y)
    }

    /// One step towards given targets `y` (one per row), e.g. episodic backward targets.
    pub fn train_on_targets(&mut self, obs: &[f32], actions: &[i64], y: &[f32]) -> f32 {
        let y = self.tensor(y, y.len(), 1, &self.plain);
        self.step(obs, actions, y)
    }

    fn step(&mut self, obs: &[f32], actions: &[i64], y: Tensor<2>) -> f32 {
        let n = actions.len();
        let s = self.inputs(obs, n, &self.ad);
        let a = Tensor::<2, Int>::from_data(TensorData::new(actions.to_vec(), [n, 1]), &self.ad);
        let q_sa = self.online.forward(s).gather(1, a);
        let y = y.autodiff(); // a constant of the graph: no gradient flows into the target
        let loss = if self.config.huber {
            HuberLossConfig::new(1.0)
                .init()
                .forward(q_sa, y, Reduction::Mean)
        } else {
            MseLoss::new().forward(q_sa, y, Reduction::Mean)
        };
        let grads = loss.backward();
        let value: f32 = loss.into_scalar();
        let grads = GradientsParams::from_grads(grads, &self.online);
        self.online = self.optim.step(self.config.lr, self.online.clone(), grads);
        value
    }

    /// Sets Adam's learning rate for the next steps (a schedule's value).
    pub fn set_lr(&mut self, lr: f64) {
        self.config.lr = lr;
    }

    /// Copies the online network into the target network (a hard update).
    pub fn sync_target(&mut self) {
        self.target = self.online.valid();
    }

    /// Moves the target network towards the online one: target += tau (online - target).
    pub fn soft_update_target(&mut self, tau: f32) {
        let mut online = Flatten(Vec::new());
        self.online.valid().visit(&mut online);
        let mut blend = Blend {
            online: online.0.into_iter(),
            tau,
        };
        self.target = self.target.clone().map(&mut blend);
    }

    /// The online network, target network and optimizer state as bytes (Burn's records).
    pub fn to_record(&self) -> Result<LearnerRecord> {
        let bytes = |net: &QNetwork, what: &str| {
            net.to_bytes()
                .map_err(|e| Error::invalid(format!("cannot encode the {what}: {e}")))
        };
        Ok(LearnerRecord {
            online: bytes(&self.online, "online network")?,
            target: bytes(&self.target, "target network")?,
            optim: self
                .optim
                .into_bytes()
                .map(|b| b.to_vec())
                .map_err(|e| Error::invalid(format!("cannot encode the optimizer state: {e:?}")))?,
        })
    }

    /// Restores a record written by [`Learner::to_record`] over this learner's networks (which
    /// must have the same shapes).
    pub fn load_record(&mut self, record: &LearnerRecord) -> Result<()> {
        let apply = |net: &QNetwork, bytes: &[u8], what: &str| {
            net.with_bytes(bytes)
                .map_err(|e| Error::invalid(format!("the {what} record {e}")))
        };
        self.online = apply(&self.online, &record.online, "online network")?;
        // A record without a target network or optimizer state (an exported policy) starts
        // them afresh: the target as a copy of the online network, Adam with no moments.
        self.target = if record.target.is_empty() {
            self.online.valid()
        } else {
            apply(&self.target, &record.target, "target network")?
        };
        let optim = Self::optimizer(&self.config);
        self.optim = if record.optim.is_empty() {
            optim
        } else {
            let bytes = Bytes::from_bytes_vec(record.optim.clone());
            without_panics(|| optim.from_bytes(bytes))
                .and_then(|r| r.map_err(|e| format!("{e:?}")))
                .map_err(|e| Error::invalid(format!("the optimizer record is unreadable: {e}")))?
        };
        Ok(())
    }

    /// After each update: a soft update with `tau > 0`, else a hard copy every `every` updates.
    pub fn update_target(&mut self, updates: u64, tau: f64, every: u64) {
        if tau > 0.0 {
            self.soft_update_target(tau as f32)
        } else if updates.is_multiple_of(every) {
            self.sync_target()
        }
    }
}

/// Every float parameter of a module, flattened, in visiting order.
struct Flatten(Vec<Tensor<1>>);

impl ModuleVisitor for Flatten {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let t = param.val();
        let n = t.shape().num_elements();
        self.0.push(t.reshape([n]));
    }
}

/// Blends each float parameter of the module it maps with the same parameter of another.
struct Blend {
    online: std::vec::IntoIter<Tensor<1>>,
    tau: f32,
}

impl ModuleMapper for Blend {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let online = self.online.next().expect("the same module shapes");
        let tau = self.tau;
        param.map(|t| {
            let dims: [usize; D] = t.dims();
            t * (1.0 - tau) + online.reshape(dims) * tau
        })
    }
}

/// A learner's state, for checkpoints. An exported policy leaves `target` and `optim` empty.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LearnerRecord {
    /// The online network's record bytes.
    pub online: Vec<u8>,
    /// The target network's record bytes.
    pub target: Vec<u8>,
    /// Adam's state, as record bytes.
    pub optim: Vec<u8>,
}

impl LearnerRecord {
    /// The online network alone (what evaluating and playing need).
    pub fn policy_only(self) -> LearnerRecord {
        LearnerRecord {
            online: self.online,
            target: Vec::new(),
            optim: Vec::new(),
        }
    }

    /// The target network alone, as the policy (`None` if the record has none: an exported one).
    pub fn target_as_policy(self) -> Option<LearnerRecord> {
        (!self.target.is_empty()).then(|| LearnerRecord {
            online: self.target,
            target: Vec::new(),
            optim: Vec::new(),
        })
    }
}
