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

/// Every run's metrics of the seeds experiment in `out` (seeds 0 to `seeds` - 1), less the
/// wall-clock columns, and the protocol figures of its report: what two executors of one plan
/// must agree on.
pub fn figures(out: &std::path::Path, seeds: u64) -> (Vec<Vec<String>>, Vec<serde_json::Value>) {
    let rows = (0..seeds)
        .map(|k| {
            let path = out.join(format!("seed-{k}")).join("metrics.csv");
            rows_less_wall_clock(&std::fs::read_to_string(path).unwrap())
        })
        .collect();
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let protocol = report["results"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["protocol"].clone())
        .collect();
    (rows, protocol)
}
