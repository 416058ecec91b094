//! The Q-networks, listed once: one Burn module (Burn derives `Module` for enums), so the
//! learner, the policy and checkpoints are written once for all of them.

use std::sync::Mutex;

use burn::prelude::*;
use burn::store::ModuleRecord;
use burn::tensor::Bytes;

use super::{Cnn, Ffnn, LinearQ};
use crate::sim::{FRAME_LEN, FRAME_SIDE};

/// Any of flapai's Q-networks.
#[derive(Module, Debug)]
pub enum QNetwork {
    /// The paper's linear regression on the three features.
    Linear(LinearQ),
    /// The paper's FFNN 3-50-20-2 on the three features.
    Ffnn(Ffnn),
    /// The paper's CNN on stacks of 80 x 80 frames.
    Cnn(Cnn),
}

impl QNetwork {
    /// `[n, input_len]` flat input rows -> `[n, 2]` Q-values. A CNN's rows are stacks of `k`
    /// frames, row-major: its `[n, k, 80, 80]` input.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        match self {
            QNetwork::Linear(m) => m.forward(x),
            QNetwork::Ffnn(m) => m.forward(x),
            QNetwork::Cnn(m) => {
                let [n, len] = x.dims();
                m.forward(x.reshape([n, len / FRAME_LEN, FRAME_SIDE, FRAME_SIDE]))
            }
        }
    }

    /// The network's weights as bytes (Burn's record of the network itself, without the enum's
    /// variant in the parameter paths: the records of older checkpoints are the same bytes).
    pub fn to_bytes(&self) -> Result<Vec<u8>, String> {
        let bytes = match self {
            QNetwork::Linear(m) => m.clone().into_record().into_bytes(),
            QNetwork::Ffnn(m) => m.clone().into_record().into_bytes(),
            QNetwork::Cnn(m) => m.clone().into_record().into_bytes(),
        };
        bytes.map(|b| b.to_vec()).map_err(|e| format!("{e:?}"))
    }

    /// This network with the weights of [`QNetwork::to_bytes`]'s record (same shapes).
    pub fn with_bytes(&self, bytes: &[u8]) -> Result<QNetwork, String> {
        let bytes = Bytes::from_bytes_vec(bytes.to_vec());
        let record = without_panics(|| ModuleRecord::from_bytes(bytes))
            .and_then(|r| r.map_err(|e| format!("{e:?}")))
            .map_err(|e| format!("is unreadable: {e}"))?;
        let fit = |e: String| format!("does not fit this network: {e}");
        without_panics(|| {
            let e = |e| format!("{e:?}");
            Ok(match self {
                QNetwork::Linear(m) => {
                    QNetwork::Linear(m.clone().try_load_record(record).map_err(e)?)
                }
                QNetwork::Ffnn(m) => QNetwork::Ffnn(m.clone().try_load_record(record).map_err(e)?),
                QNetwork::Cnn(m) => QNetwork::Cnn(m.clone().try_load_record(record).map_err(e)?),
            })
        })
        .and_then(|r| r)
        .map_err(fit)
    }
}

/// Runs `f`, turning a panic into an error: Burn 0.22's record decoders panic on some
/// malformed records (the optimizer's: `expect` on a missing parameter id) instead of returning
/// an error.
/// The panic message is not printed (the caller reports the error).
pub(crate) fn without_panics<T>(f: impl FnOnce() -> T) -> std::result::Result<T, String> {
    static HOOK: Mutex<()> = Mutex::new(());
    let _guard = HOOK.lock().unwrap_or_else(|p| p.into_inner());
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    std::panic::set_hook(hook);
    result.map_err(|p| {
        p.downcast_ref::<String>()
            .cloned()
            .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_else(|| "a malformed record".into())
    })
}
