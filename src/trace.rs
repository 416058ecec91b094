//! `flapai trace`: play an action sequence on a course and print one JSON object per step, so
//! the simulator can be compared with another implementation step by step.

use std::io::Write;

use serde::Serialize;

use crate::error::{Error, Result};
use crate::sim::physics::{BASE_ROW, PIPE_GAP};
use crate::sim::{Action, CourseSpec, Env, EnvConfig, Physics};

/// The largest gap top accepted: the lower pipe's top must not be below the ground.
pub const MAX_GAP: u32 = BASE_ROW - PIPE_GAP as u32;

/// One line of a trace. `y` is the bird's y in the preset's own convention (PLE: centre;
/// classic: top edge), after the step; `x_diff` and `y_diff` are the paper's features.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TraceLine {
    /// The step's number, from 1.
    pub t: u64,
    /// The action: 1 = flap, 0 = idle.
    pub action: u8,
    /// The bird's height after the step, px.
    pub y: f64,
    /// Its vertical velocity, px per frame.
    pub vel: f64,
    /// Pipes passed.
    pub score: u32,
    /// Whether the bird died.
    pub terminated: bool,
    /// The feature x_diff.
    pub x_diff: f64,
    /// The feature y_diff.
    pub y_diff: f64,
    /// The step's reward.
    pub reward: f32,
}

/// Splits a list written with commas and/or whitespace into non-negative integers. `what`
/// names an element in errors ("gap", "action").
pub fn parse_list(text: &str, what: &str) -> Result<Vec<u32>> {
    text.split(|c: char| c == ',' || c.is_whitespace())
        .filter(|t| !t.is_empty())
        .enumerate()
        .map(|(i, tok)| {
            tok.parse::<u32>().map_err(|_| {
                Error::invalid(format!(
                    "{what} {} is `{tok}`: expected a non-negative integer",
                    i + 1
                ))
            })
        })
        .collect()
}

/// Parses actions: 1 = flap, 0 = idle.
pub fn parse_actions(text: &str) -> Result<Vec<Action>> {
    parse_list(text, "action")?
        .into_iter()
        .enumerate()
        .map(|(i, a)| match a {
            1 => Ok(Action::Flap),
            0 => Ok(Action::Idle),
            _ => Err(Error::invalid(format!(
                "action {} is {a}: expected 1 (flap) or 0 (idle)",
                i + 1
            ))),
        })
        .collect()
}

/// Parses gap tops and checks each lies in `0..=MAX_GAP`.
pub fn parse_gaps(text: &str) -> Result<Vec<u32>> {
    let gaps = parse_list(text, "gap")?;
    check_gaps(&gaps)?;
    Ok(gaps)
}

/// Checks that each gap top lies in `0..=MAX_GAP` (the message names the first that does not).
pub fn check_gaps(gaps: &[u32]) -> Result<()> {
    match gaps.iter().enumerate().find(|&(_, &g)| g > MAX_GAP) {
        Some((i, g)) => Err(Error::invalid(format!(
            "gap {} is {g}: a gap top must be at most {MAX_GAP} (the lower pipe would start below the ground)",
            i + 1
        ))),
        None => Ok(()),
    }
}

/// Plays `actions` on the course (the given gaps, or a random course from `seed`) and writes one
/// JSON line per step to `out`, stopping after the terminating step or the last action.
pub fn run(
    physics: Physics,
    gaps: Option<Vec<u32>>,
    seed: u64,
    actions: &[Action],
    out: &mut impl Write,
) -> Result<()> {
    let n_gaps = gaps.as_ref().map(Vec::len);
    let course = gaps.map_or(CourseSpec::Random, CourseSpec::List);
    let config = EnvConfig {
        physics,
        course,
        ..EnvConfig::default()
    };
    let mut env = Env::new(config, seed);
    let ran_out = |t: u64| {
        let n = n_gaps.unwrap_or(0);
        Error::invalid(format!(
            "the course ran out of gaps at step {t}: it has {n} gap(s) and the game needed gap {} \
             (3 for the initial pipes, then one per recycled pipe)",
            n + 1
        ))
    };
    if env.course_exhausted() {
        return Err(ran_out(0));
    }
    for (i, &action) in actions.iter().enumerate() {
        let t = i as u64 + 1;
        let step = env.step(action);
        if env.course_exhausted() {
            return Err(ran_out(t));
        }
        let s = env.game().state();
        let line = TraceLine {
            t,
            action: u8::from(action == Action::Flap),
            y: s.player_y,
            vel: s.player_vel,
            score: step.score,
            terminated: step.terminated,
            x_diff: s.next_pipe_dist_to_player,
            y_diff: s.next_pipe_bottom_y - s.player_y,
            reward: step.reward,
        };
        let text = serde_json::to_string(&line).expect("a trace line always serializes");
        writeln!(out, "{text}").map_err(|e| Error::io("<stdout>".as_ref(), e))?;
        if step.terminated {
            break;
        }
    }
    Ok(())
}
