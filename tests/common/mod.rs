//! Helpers shared by the integration tests.

// Each test binary that includes this module uses some of its helpers, not all.
#![allow(dead_code)]

/// A run's `metrics.csv` text as rows (its header first), less the wall-clock (`time/`)
/// columns: what two runs of the same training must agree on.
pub fn rows_less_wall_clock(metrics: &str) -> Vec<String> {
    let header: Vec<&str> = metrics.lines().next().unwrap_or("").split(',').collect();
    metrics
        .lines()
        .map(|line| {
            line.split(',')
                .zip(&header)
                .filter(|(_, h)| !h.starts_with("time/"))
                .map(|(v, _)| v)
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect()
}

/// A command's stdout, after asserting that it succeeded (its output shown if not).
pub fn ok(out: &std::process::Output) -> String {
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    text
}
