//! The communication table of `muv report` (the monitor's counts of real messages) against the
//! numbers computed from the run's own files.

use crate::common::{muv, muv_into_ok, scenario, source};

#[test]
fn savings_table_equals_events_csv() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    muv_into_ok(["run", scenario("dubins").to_str().unwrap(), "--set", "scenario.duration=15"], &dir);
    let out = muv(["report", dir.to_str().unwrap()]);
    assert!(out.status.success());
    let table = String::from_utf8(out.stdout).unwrap();
    let events = std::fs::read_to_string(dir.join("events.csv")).unwrap();
    let mut seen = 0;
    for line in table.lines().filter(|l| l.starts_with("| dubins | afxdo-et | lockstep | F")) {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        let id: u32 = cells[4].trim_start_matches('F').parse().unwrap();
        let messages: u64 = cells[5].parse().unwrap();
        let time_triggered: u64 = cells[6].parse().unwrap();
        let savings: f64 = cells[7].parse().unwrap();
        let in_csv = events.lines().skip(1).filter(|l| l.split(',').nth(1) == Some(id.to_string().as_str())).count();
        let samples =
            std::fs::read_to_string(dir.join(format!("follower-{id}.csv"))).unwrap().lines().count() as u64 - 1;
        assert_eq!(messages, in_csv as u64, "follower {id}: monitor count vs events.csv");
        assert_eq!(time_triggered, samples, "follower {id}: samples run");
        let expected = 100.0 * (1.0 - in_csv as f64 / samples as f64);
        assert!((savings - expected).abs() < 0.005 + 1e-9, "follower {id}: {savings} vs {expected}");
        seen += 1;
    }
    assert_eq!(seen, 4, "{table}");
    assert!(table.contains("vehicle/3/thrust"));
}

#[test]
fn report_of_a_directory_that_is_not_a_run() {
    let tmp = tempfile::tempdir().unwrap();
    let out = muv(["report", tmp.path().to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a run directory"));
}

/// `muv report --markdown` prints the README's table of the paper's scenarios: for the helix
/// under afxdo-et (150 s, one process), the very lines the README publishes.
#[test]
fn markdown_report_prints_the_readme_table() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    muv_into_ok(["sim", scenario("helix").to_str().unwrap()], &dir);
    let out = muv(["report", dir.to_str().unwrap(), "--markdown"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let table = String::from_utf8(out.stdout).unwrap();
    let readme = std::fs::read_to_string(source("README.md")).unwrap();
    let published: Vec<&str> = readme
        .lines()
        .skip_while(|l| !l.starts_with("| scenario | controller | follower | events |"))
        .take_while(|l| l.starts_with('|'))
        .filter(|l| {
            !l.starts_with("| helix | afxdo-tt") && !l.starts_with("| helix | ndo-dsc") && !l.starts_with("| dubins")
        })
        .collect();
    assert_eq!(published.len(), 6, "the README's table is not where the test looks for it");
    assert_eq!(table.lines().collect::<Vec<_>>(), published);
}
