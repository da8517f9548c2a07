//! `muv report --runtime`: each line's numbers against the run's report.json, the medians of a
//! label's runs against the medians of their reports, the Markdown form against the text form,
//! `--baseline`, and the agents' lines.

use std::collections::BTreeMap;
use std::ffi::OsString;
use std::path::{Path, PathBuf};

use crate::common::{muv, muv_into_ok, muv_ok, report, scenario};

/// The text table's lines, each cell by its column's header.
fn text_rows(table: &str) -> Vec<BTreeMap<String, String>> {
    let mut lines = table.lines().take_while(|l| !l.is_empty());
    let head: Vec<String> = lines.next().unwrap().split_whitespace().map(String::from).collect();
    lines
        .map(|l| {
            let cells: Vec<&str> = l.split_whitespace().collect();
            assert_eq!(cells.len(), head.len(), "a line that does not split into its cells: {l}");
            head.iter().cloned().zip(cells.into_iter().map(String::from)).collect()
        })
        .collect()
}

/// The Markdown table's lines (the first table of `table`), as their cells.
fn markdown_rows(table: &str) -> Vec<Vec<String>> {
    let rows = table.lines().take_while(|l| l.starts_with('|')).skip(2);
    rows.map(|l| l.trim_matches('|').split('|').map(|c| c.trim().to_string()).collect()).collect()
}

/// `muv report --runtime ARGS… DIRS…`, which must succeed: its standard output.
fn runtime(args: &[&str], dirs: &[PathBuf]) -> String {
    let mut all: Vec<OsString> = vec!["report".into(), "--runtime".into()];
    all.extend(args.iter().map(OsString::from));
    all.extend(dirs.iter().map(|d| d.clone().into_os_string()));
    String::from_utf8(muv_ok(all).stdout).unwrap()
}

fn num(row: &BTreeMap<String, String>, column: &str) -> f64 {
    row[column].parse().unwrap_or_else(|_| panic!("{column}: {:?} is no number", row[column]))
}

fn close(cell: f64, exact: f64, half_ulp_of_print: f64, what: &str) {
    assert!(
        (cell - exact).abs() <= half_ulp_of_print + 1e-9 * exact.abs(),
        "{what}: printed {cell}, report says {exact}"
    );
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}

fn us_per_sample(r: &serde_json::Value) -> f64 {
    r["wall_s"].as_f64().unwrap() / r["steps"].as_f64().unwrap() * 1e6
}

/// A line of a run against its report.json: every number the table prints of it.
fn check_run_line(row: &BTreeMap<String, String>, r: &serde_json::Value) {
    let name = &row["run"];
    assert_eq!(row["median_of"], "-");
    assert_eq!(row["scenario"], r["scenario"].as_str().unwrap());
    assert_eq!(row["controller"], r["controller"].as_str().unwrap());
    assert_eq!(row["mode"], r["mode"].as_str().unwrap());
    assert_eq!(num(row, "followers"), r["followers"].as_array().unwrap().len() as f64);
    assert_eq!(num(row, "steps"), r["steps"].as_f64().unwrap());
    close(num(row, "wall_s"), r["wall_s"].as_f64().unwrap(), 5e-5, &format!("{name} wall_s"));
    close(num(row, "us_per_sample"), us_per_sample(r), 5e-3, &format!("{name} µs per sample"));
    close(num(row, "x_realtime"), r["realtime_factor"].as_f64().unwrap(), 0.05, &format!("{name} × real time"));
    let rt = &r["runtime"];
    if rt.is_null() {
        for c in ["launcher_s", "rt_p50_us", "rt_p99_us", "rt_max_us", "sequence_gaps", "detection_ms"] {
            assert_eq!(row[c], "-", "{name} {c}: a muv sim has no runtime");
        }
    } else {
        close(num(row, "launcher_s"), rt["launcher_wall_s"].as_f64().unwrap(), 5e-4, &format!("{name} launcher"));
        for (i, c) in ["rt_p50_us", "rt_p99_us", "rt_max_us"].iter().enumerate() {
            close(num(row, c), rt["round_trip_us"][i].as_f64().unwrap(), 0.05, &format!("{name} {c}"));
        }
        assert_eq!(num(row, "sequence_gaps"), rt["sequence_gaps"].as_f64().unwrap());
        let detections: Vec<f64> = rt["detection_ms"].as_array().unwrap().iter().map(|d| d.as_f64().unwrap()).collect();
        match detections.as_slice() {
            [] => assert_eq!(row["detection_ms"], "-"),
            ds => {
                let cells: Vec<f64> = row["detection_ms"].split(',').map(|d| d.parse().unwrap()).collect();
                assert_eq!(cells.len(), ds.len(), "{name}: detections");
                cells.iter().zip(ds).for_each(|(c, d)| close(*c, *d, 0.05, &format!("{name} detection")));
            }
        }
    }
    if r["mode"] == "realtime" {
        assert_eq!(num(row, "deadline_misses"), r["deadline_misses"].as_f64().unwrap());
        assert_eq!(num(row, "late_commands"), rt["late_commands"].as_f64().unwrap());
        for (i, c) in ["jitter_p50_us", "jitter_p99_us", "jitter_max_us"].iter().enumerate() {
            close(num(row, c), rt["jitter_us"][i].as_f64().unwrap(), 0.05, &format!("{name} {c}"));
        }
    } else {
        for c in ["jitter_p50_us", "jitter_p99_us", "jitter_max_us", "deadline_misses", "late_commands"] {
            assert_eq!(row[c], "-", "{name} {c}: only real time has it");
        }
    }
}

/// Three `muv sim` and two `muv run` of the 2 s helix, given interleaved, and a real-time run
/// with a kill: a line each, equal to its report.json, and a median line per label of several
/// runs (odd and even counts), equal to the medians of their reports; the Markdown table says
/// the same; `--baseline sim` divides by the sims' median.
#[test]
fn runtime_lines_and_medians_equal_the_reports() {
    let tmp = tempfile::tempdir().unwrap();
    let helix = scenario("helix");
    let helix = helix.to_str().unwrap();
    let short = ["--set", "scenario.duration=2"];
    let dir = |n: &str| tmp.path().join(n);
    for n in ["sim-1", "sim-2", "sim-3"] {
        muv_into_ok([&["sim", helix][..], &short].concat(), &dir(n));
    }
    for n in ["run-1", "run-2"] {
        muv_into_ok([&["run", helix][..], &short].concat(), &dir(n));
    }
    muv_into_ok([&["run", helix, "--realtime", "4", "--kill", "2@1"][..], &short].concat(), &dir("rt"));
    let given: Vec<PathBuf> = ["sim-1", "run-1", "sim-2", "rt", "run-2", "sim-3"].iter().map(|n| dir(n)).collect();

    let table = runtime(&[], &given);
    let rows = text_rows(&table);
    let order: Vec<&str> = rows.iter().map(|r| r["run"].as_str()).collect();
    assert_eq!(order, ["sim-1", "sim-2", "sim-3", "sim", "run-1", "run-2", "run", "rt"], "{table}");
    for row in rows.iter().filter(|r| r["median_of"] == "-") {
        check_run_line(row, &report(&dir(&row["run"])));
    }
    let reports = |names: &[&str]| names.iter().map(|n| report(&dir(n))).collect::<Vec<_>>();
    let sims = reports(&["sim-1", "sim-2", "sim-3"]);
    let runs = reports(&["run-1", "run-2"]);
    let sim = rows.iter().find(|r| r["run"] == "sim").unwrap();
    assert_eq!(sim["median_of"], "3");
    let sim_us = median(sims.iter().map(us_per_sample).collect());
    close(num(sim, "us_per_sample"), sim_us, 5e-3, "the sims' median µs per sample");
    let walls = |rs: &[serde_json::Value]| rs.iter().map(|r| r["wall_s"].as_f64().unwrap()).collect::<Vec<_>>();
    close(num(sim, "wall_s"), median(walls(&sims)), 5e-5, "the sims' median wall_s");
    let run = rows.iter().find(|r| r["run"] == "run").unwrap();
    assert_eq!(run["median_of"], "2");
    close(num(run, "us_per_sample"), median(runs.iter().map(us_per_sample).collect()), 5e-3, "the runs' median");
    for (i, c) in ["rt_p50_us", "rt_p99_us", "rt_max_us"].iter().enumerate() {
        let exact = median(runs.iter().map(|r| r["runtime"]["round_trip_us"][i].as_f64().unwrap()).collect());
        close(num(run, c), exact, 0.05, &format!("the runs' median {c}"));
    }
    let launcher = median(runs.iter().map(|r| r["runtime"]["launcher_wall_s"].as_f64().unwrap()).collect());
    close(num(run, "launcher_s"), launcher, 5e-4, "the runs' median launcher s");

    // The Markdown table: the same lines, in the same order, with the same cells.
    let markdown = markdown_rows(&runtime(&["--markdown"], &given));
    assert_eq!(markdown.len(), rows.len());
    for (md, text) in markdown.iter().zip(&rows) {
        let text: Vec<String> = text_cells(&table, text);
        let md: Vec<String> = md.iter().map(|c| c.trim_matches('*').replace('–', "-")).collect();
        assert_eq!(md, text);
    }

    // --baseline sim: each line's µs per sample over the sims' median.
    let rows = text_rows(&runtime(&["--baseline", "sim"], &given));
    for row in &rows {
        close(num(row, "x_sim"), num(row, "us_per_sample") / sim_us, 0.005 + 5e-3 / sim_us, &row["run"]);
    }
}

/// The cells of `row` in the column order of `table`'s header.
fn text_cells(table: &str, row: &BTreeMap<String, String>) -> Vec<String> {
    table.lines().next().unwrap().split_whitespace().map(|h| row[h].clone()).collect()
}

/// Runs with followers on agents (`runtime.hosts`, written here into copies of one run's
/// report): a line per agent of each run, messages and kB per second of the run's loop, and the
/// median per agent over a label's runs.
#[test]
fn agents_lines_and_medians_equal_the_reports() {
    let tmp = tempfile::tempdir().unwrap();
    let base = tmp.path().join("base");
    muv_into_ok(["run", scenario("helix").to_str().unwrap(), "--set", "scenario.duration=1"], &base);
    let original = report(&base);
    let mut dirs = Vec::new();
    for (rep, (rtt, misses)) in
        [([100.0, 200.0, 300.0], 1), ([110.0, 230.0, 330.0], 4), ([90.0, 260.0, 390.0], 2)].into_iter().enumerate()
    {
        let mut r = original.clone();
        r["mode"] = "realtime".into();
        r["wall_s"] = (2.0 + rep as f64).into();
        r["runtime"]["hosts"] = serde_json::json!([
            { "agent": "b", "host": "hb", "followers": [3, 4], "messages_to": 1000, "bytes_to": 64000,
              "messages_from": 2000 + rep, "bytes_from": 96000, "round_trip_us": rtt, "deadline_misses": misses },
            { "agent": "c", "host": "hc", "followers": [2], "messages_to": 500, "bytes_to": 1000,
              "messages_from": 500, "bytes_from": 1000, "round_trip_us": [1.0, 2.0, 3.0], "deadline_misses": 0 },
        ]);
        let dir = tmp.path().join(format!("placed-{}", rep + 1));
        std::fs::create_dir(&dir).unwrap();
        std::fs::write(dir.join("report.json"), serde_json::to_string(&r).unwrap()).unwrap();
        dirs.push(dir);
    }
    let table = runtime(&[], &dirs);
    let (_, agents) = table.split_once("\nagents (docs/runtime.md §7):\n").expect("an agents' table");
    let rows = text_rows(agents);
    let order: Vec<(&str, &str)> = rows.iter().map(|r| (r["run"].as_str(), r["agent"].as_str())).collect();
    let expected = [
        ("placed-1", "b"),
        ("placed-2", "b"),
        ("placed-3", "b"),
        ("placed", "b"),
        ("placed-1", "c"),
        ("placed-2", "c"),
        ("placed-3", "c"),
        ("placed", "c"),
    ];
    assert_eq!(order, expected, "{agents}");
    let mut per_s = Vec::new();
    for row in rows.iter().filter(|r| r["median_of"] == "-") {
        let r = report(Path::new(&tmp.path().join(&row["run"])));
        let h = r["runtime"]["hosts"].as_array().unwrap().iter().find(|h| h["agent"] == row["agent"].as_str()).unwrap();
        let wall = r["wall_s"].as_f64().unwrap();
        let sum = |a: &str, b: &str| h[a].as_f64().unwrap() + h[b].as_f64().unwrap();
        assert_eq!(row["host"], h["host"].as_str().unwrap());
        let ids: Vec<String> = h["followers"].as_array().unwrap().iter().map(|f| f.to_string()).collect();
        assert_eq!(row["followers"], ids.join(","));
        for (i, c) in ["rt_p50_us", "rt_p99_us", "rt_max_us"].iter().enumerate() {
            close(num(row, c), h["round_trip_us"][i].as_f64().unwrap(), 0.05, c);
        }
        assert_eq!(num(row, "deadline_misses"), h["deadline_misses"].as_f64().unwrap());
        close(num(row, "messages_per_s"), sum("messages_to", "messages_from") / wall, 0.5, "messages/s");
        close(num(row, "kB_per_s"), sum("bytes_to", "bytes_from") / wall / 1e3, 0.05, "kB/s");
        if row["agent"] == "b" {
            per_s.push(sum("messages_to", "messages_from") / wall);
        }
    }
    let b = rows.iter().find(|r| r["run"] == "placed" && r["agent"] == "b").unwrap();
    assert_eq!(b["median_of"], "3");
    assert_eq!([num(b, "rt_p50_us"), num(b, "rt_p99_us"), num(b, "rt_max_us")], [100.0, 230.0, 330.0]);
    assert_eq!(num(b, "deadline_misses"), 2.0);
    close(num(b, "messages_per_s"), median(per_s), 0.5, "the median messages/s");
}

/// `--baseline` of a label no run has is input to fix (exit 2, naming the labels there are);
/// `--baseline` without `--runtime` is refused by the flags.
#[test]
fn a_baseline_no_run_has_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("sim-1");
    muv_into_ok(["sim", scenario("helix").to_str().unwrap(), "--set", "scenario.duration=0.5"], &dir);
    let out = muv(["report", "--runtime", "--baseline", "run", dir.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("--baseline run") && stderr.contains("the labels: sim"), "{stderr}");
    let out = muv(["report", "--baseline", "sim", dir.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
}
