//! How fast a checkpoint writes and reads a replay memory of 80 x 80 frames, the bulk of a CNN
//! run's checkpoint (200,000 frames: 1.28 GB).
//!
//! `cargo bench --bench checkpoint [-- TRANSITIONS]` (default 50,000) fills a memory with frames
//! of real play, then times, in one window, [`flapai::checkpoint::save`] and `load` of it, and
//! the same frames as a `Vec<Vec<u8>>`, which serde writes as sequences, a call per pixel (how
//! checkpoints were written before frames were written as byte strings; postcard gives both the
//! same bytes). Files go to `FLAPAI_BENCH_DIR` (default `target/`); `/dev/shm` leaves the disk
//! out.

use std::path::{Path, PathBuf};
use std::time::Instant;

use flapai::bench::random_actions;
use flapai::checkpoint::{self, Kind};
use flapai::replay::EpisodeReplay;
use flapai::sim::{Env, EnvConfig, FRAME_LEN, render_frame};

fn main() {
    let transitions: usize = std::env::args()
        .skip(1)
        .find(|a| !a.starts_with('-'))
        .map_or(50_000, |a| {
            a.parse().expect("TRANSITIONS is a whole number")
        });
    let dir = std::env::var_os("FLAPAI_BENCH_DIR").map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target"),
        PathBuf::from,
    );
    let (memory, episodes) = play(transitions);
    let bytes = episodes.iter().map(Vec::len).sum::<usize>() as f64;
    println!(
        "{} transitions in {} episodes: {:.0} MB of frames, files in {}",
        memory.len(),
        episodes.len(),
        bytes / 1e6,
        dir.display()
    );

    let now = dir.join("flapai-bench-frames.ckpt");
    let before = dir.join("flapai-bench-per-pixel.ckpt");
    let save = time(|| checkpoint::save(&now, Kind::Network, &memory).unwrap());
    let mut back = None;
    let load = time(|| back = Some(checkpoint::load::<EpisodeReplay<u8>>(&now, Kind::Network)));
    assert!(
        back.unwrap().unwrap() == memory,
        "the memory read back is the one written"
    );
    let (save_ref, load_ref) = (
        time(|| checkpoint::save(&before, Kind::Network, &episodes).unwrap()),
        time(|| {
            let back: Vec<Vec<u8>> = checkpoint::load(&before, Kind::Network).unwrap();
            assert!(back.len() == episodes.len());
        }),
    );
    let size = |p: &Path| std::fs::metadata(p).unwrap().len();
    println!("file {} B (per pixel: {} B)", size(&now), size(&before));
    for (what, s, r) in [("save", save, save_ref), ("load", load, load_ref)] {
        println!(
            "{what}: {s:.3} s ({:.0} MB/s); per pixel {r:.3} s ({:.0} MB/s): {:.1}x",
            bytes / s / 1e6,
            bytes / r / 1e6,
            r / s
        );
    }
    for p in [now, before] {
        std::fs::remove_file(p).unwrap();
    }
}

/// A memory of `transitions` steps of `flapai bench`'s random player, and each of
/// its episodes' frames.
fn play(transitions: usize) -> (EpisodeReplay<u8>, Vec<Vec<u8>>) {
    let mut memory = EpisodeReplay::<u8>::new(transitions, FRAME_LEN, 2);
    let mut env = Env::new(EnvConfig::default(), 0);
    let mut frame = vec![0u8; FRAME_LEN];
    let mut episodes = Vec::new();
    render_frame(env.game(), &mut frame);
    let mut current = frame.clone();
    let mut id = memory.begin(&frame);
    let actions = random_actions(1);
    for k in 0..transitions {
        let action = actions[k % actions.len()];
        let step = env.step(action);
        render_frame(env.game(), &mut frame);
        current.extend_from_slice(&frame);
        let end = step.terminated || step.truncated;
        memory.push(id, action as u8, step.reward, &frame, step.terminated, end);
        if end {
            episodes.push(std::mem::take(&mut current));
            env.reset(None);
            render_frame(env.game(), &mut frame);
            current.extend_from_slice(&frame);
            id = memory.begin(&frame);
        }
    }
    episodes.push(current);
    (memory, episodes)
}

fn time(f: impl FnOnce()) -> f64 {
    let t = Instant::now();
    f();
    t.elapsed().as_secs_f64()
}
