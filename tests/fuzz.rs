//! Property tests (proptest) of the loaders: whatever bytes a checkpoint or a config.json holds,
//! loading gives a value or an error naming the file, never a panic. Damage is tried both as it
//! comes (the checksum catches it) and with the header's length and checksum recomputed, so the
//! payload decoder itself sees the garbage.
//!
//! The inputs are drawn from a fixed seed, so a run is the same every time: `PROPTEST_CASES=N`
//! sets the inputs per property (default 256) and `PROPTEST_RNG_SEED=S` another seed (default
//! 0), for a longer or different search by hand.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use proptest::prelude::*;
use proptest::test_runner::RngSeed;

/// A run folder trained once per agent, reused by every case: (folder, its newest checkpoint).
fn trained(agent: &str) -> (PathBuf, PathBuf) {
    static DIRS: OnceLock<tempfile::TempDir> = OnceLock::new();
    let root = DIRS.get_or_init(|| tempfile::tempdir().unwrap()).path();
    let dir = root.join(agent);
    if !dir.exists() {
        let mut args = vec![
            "train",
            "--quiet",
            "--episodes",
            "6",
            "--checkpoint-every",
            "3",
        ];
        args.extend([
            "--eval-episodes",
            "1",
            "--eval-max-score",
            "1",
            "--agent",
            agent,
        ]);
        if agent == "ffnn" {
            args.extend(["--backend", "ndarray", "--learning-starts", "50"]);
        }
        let out = std::process::Command::new(assert_cmd::cargo::cargo_bin("flapai"))
            .args(&args)
            .arg("--run-dir")
            .arg(&dir)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let ck = dir.join("checkpoints/episode-00000006.ckpt");
    (dir, ck)
}

/// A copy of the run whose checkpoint holds `bytes`; loading it must not panic, and an error
/// must name the checkpoint.
fn load_copy(agent: &str, bytes: &[u8]) -> Result<(), TestCaseError> {
    let (dir, _) = trained(agent);
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    std::fs::create_dir_all(run.join("checkpoints")).unwrap();
    std::fs::copy(dir.join("config.json"), run.join("config.json")).unwrap();
    std::fs::write(run.join("checkpoints/episode-00000006.ckpt"), bytes).unwrap();
    match flapai::run::load_policy(&run, None) {
        Ok(_) => Ok(()),
        Err(e) => {
            let msg = e.to_string();
            prop_assert!(msg.contains("episode-00000006.ckpt"), "{}", msg);
            Ok(())
        }
    }
}

/// The header's length and CRC-32 recomputed for the (damaged) payload after byte 28.
fn reseal(mut bytes: Vec<u8>) -> Vec<u8> {
    if bytes.len() >= 28 {
        let len = (bytes.len() - 28) as u64;
        let crc = crc32fast::hash(&bytes[28..]);
        bytes[16..24].copy_from_slice(&len.to_le_bytes());
        bytes[24..28].copy_from_slice(&crc.to_le_bytes());
    }
    bytes
}

/// Damage: overwrite bytes, cut the file, and insert bytes.
fn damage(good: Vec<u8>) -> impl Strategy<Value = Vec<u8>> {
    let n = good.len();
    (
        prop::collection::vec((0..n, any::<u8>()), 0..8),
        prop::option::of(0..n),
        prop::collection::vec((0..n, any::<u8>()), 0..3),
    )
        .prop_map(move |(edits, cut, inserts)| {
            let mut b = good.clone();
            for (i, v) in edits {
                b[i] = v;
            }
            for (i, v) in inserts {
                let at = i.min(b.len());
                b.insert(at, v);
            }
            if let Some(c) = cut {
                b.truncate(c.max(1));
            }
            b
        })
}

fn read(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap()
}

/// Deterministic: a fixed seed, no regression files.
fn config() -> ProptestConfig {
    fn var<T: std::str::FromStr>(k: &str) -> Option<T> {
        std::env::var(k).ok().and_then(|s| s.parse().ok())
    }
    ProptestConfig {
        cases: var("PROPTEST_CASES").unwrap_or(256),
        rng_seed: RngSeed::Fixed(var("PROPTEST_RNG_SEED").unwrap_or(0)),
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn random_bytes_never_panic_the_checkpoint_loader(bytes in prop::collection::vec(any::<u8>(), 0..4096)) {
        load_copy("qlearning", &bytes)?;
        load_copy("ffnn", &bytes)?;
    }

    #[test]
    fn a_damaged_tabular_checkpoint_never_panics(b in damage(read(&trained("qlearning").1))) {
        load_copy("qlearning", &b)?;
        load_copy("qlearning", &reseal(b))?;
    }

    #[test]
    fn a_damaged_network_checkpoint_never_panics(b in damage(read(&trained("ffnn").1))) {
        load_copy("ffnn", &b)?;
        load_copy("ffnn", &reseal(b))?;
    }

    #[test]
    fn a_damaged_config_never_panics(b in damage(read(&trained("qlearning").0.join("config.json")))) {
        let tmp = tempfile::tempdir().unwrap();
        std::fs::write(tmp.path().join("config.json"), &b).unwrap();
        if let Err(e) = flapai::run::RunDir::open(tmp.path()) {
            let msg = e.to_string();
            prop_assert!(msg.contains("config.json"), "{}", msg);
        }
    }
}
