//! `muv sweep` through the library: a 2×2 grid of 10 s helix runs agrees, point by point, with
//! single `muv sim` runs of the same `--set` values; its CSV and figure are written; the
//! numbers do not depend on the number of threads; a bad grid key is a usage error.

use std::path::Path;

use muv::fleet::scenario::Override;
use muv::output::report::{FollowerReport, Report};
use muv::paper::control::ControllerKind;
use muv::sim::SimConfig;
use muv::sweep::{self, GridAxis, SweepConfig, SweepPoint};

use crate::common::{MUV, scenario};

fn config(out: &Path, grid: &[&str], jobs: usize) -> SweepConfig {
    SweepConfig {
        scenario: scenario("helix"),
        grid: grid.iter().map(|g| g.parse::<GridAxis>().unwrap()).collect(),
        overrides: vec!["scenario.duration=10".parse::<Override>().unwrap()],
        controller: ControllerKind::AfxdoEt,
        out: out.to_path_buf(),
        jobs,
        quiet: true,
        faults: Default::default(),
    }
}

const GRID: [&str; 2] = ["controller.mu1=5,40", "controller.mu2=0.05,1"];

/// The numbers of a point, without its wall time.
fn numbers(p: &SweepPoint) -> (usize, Vec<FollowerReport>, u64, Option<String>) {
    (p.index, p.followers.clone(), p.steps, p.error.clone())
}

#[test]
fn four_points_match_single_sim_runs() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config(&dir.path().join("sweep"), &GRID, 0);
    let outcome = sweep::run(&cfg, &Default::default()).unwrap();
    assert_eq!(outcome.points.len(), 4);
    assert_eq!(outcome.follower_ids, vec![1, 2, 3, 4]);

    // Every point: the same events, savings and settling as `muv sim --set …`.
    let mut events_seen = Vec::new();
    for (i, p) in outcome.points.iter().enumerate() {
        assert_eq!(p.index, i);
        assert!(p.error.is_none(), "{:?}", p.error);
        assert_eq!(p.steps, 1000);
        let sim_dir = dir.path().join(format!("sim-{i}"));
        let sim = SimConfig {
            overrides: p.overrides(&cfg.overrides),
            controller: cfg.controller,
            out: Some(sim_dir.clone()),
            quiet: true,
            ..SimConfig::new(scenario("helix"))
        };
        let single = muv::sim::run(&sim, &Default::default()).unwrap();
        // report.json reads back as the report written, floats to the bit (serde_json's
        // float_roundtrip), and its followers are the sweep point's.
        let report: Report =
            serde_json::from_str(&std::fs::read_to_string(sim_dir.join("report.json")).unwrap()).unwrap();
        assert_eq!(report, single.report, "point {i}: report.json read back");
        assert_eq!(report.followers, p.followers, "point {i} ({})", p.label());
        // The in-memory report: every metric to the bit.
        for (s, f) in single.report.followers.iter().zip(&p.followers) {
            assert_eq!(s.events, f.events);
            assert_eq!(s.savings_pct.to_bits(), f.savings_pct.to_bits());
            assert_eq!(s.settling_time_s, f.settling_time_s);
            assert_eq!(s.rms_formation_error_after_20s, f.rms_formation_error_after_20s);
        }
        events_seen.push(p.followers.iter().map(|f| f.events).collect::<Vec<_>>());
    }
    // The thresholds matter: a larger μ1 and μ2 trigger less.
    assert!(events_seen[0].iter().sum::<u64>() > events_seen[3].iter().sum::<u64>(), "{events_seen:?}");

    // The CSV: a header and four rows, the grid keys first, the events of every follower.
    let text = std::fs::read_to_string(&outcome.csv).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 5, "{text}");
    let header: Vec<&str> = lines[0].split(',').collect();
    assert_eq!(&header[..4], ["controller.mu1", "controller.mu2", "point", "controller"]);
    for col in ["events_1", "savings_pct_4", "rms_after_20s_2", "settling_s_3", "events_mean", "settling_mean"] {
        assert!(header.contains(&col), "{col} missing from {header:?}");
    }
    for (row, p) in lines[1..].iter().zip(&outcome.points) {
        let cells: Vec<&str> = row.split(',').collect();
        assert_eq!(cells.len(), header.len(), "{row}");
        let get = |name: &str| cells[header.iter().position(|h| *h == name).unwrap()];
        assert_eq!(get("point"), p.index.to_string());
        assert_eq!(get("controller"), "afxdo-et");
        for f in &p.followers {
            assert_eq!(get(&format!("events_{}", f.id)), f.events.to_string());
        }
        // 10 s runs have no RMS error after 20 s: the cells are empty.
        assert_eq!(get("rms_mean"), "");
    }
    assert_eq!(lines[1].split(',').take(2).collect::<Vec<_>>(), ["5", "0.05"]);
    assert_eq!(lines[4].split(',').take(2).collect::<Vec<_>>(), ["40", "1"]);

    // The figure, PNG and SVG.
    let png = std::fs::read(&outcome.png).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let svg = std::fs::read_to_string(&outcome.svg).unwrap();
    assert!(svg.contains("<svg"), "not an SVG");
    assert!(svg.contains("savings"), "the x axis is not labelled");

    // One thread or several: the same numbers, in the same order.
    let serial = sweep::run(&config(&dir.path().join("serial"), &GRID, 1), &Default::default()).unwrap();
    let a: Vec<_> = outcome.points.iter().map(numbers).collect();
    let b: Vec<_> = serial.points.iter().map(numbers).collect();
    assert_eq!(a, b);
    assert_eq!(std::fs::read_to_string(&serial.csv).unwrap(), text);
}

#[test]
fn figure_draws_labelled_points_after_20s() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(&dir.path().join("sweep"), &["observer.boundary_layer=0,1"], 2);
    cfg.overrides = vec!["scenario.duration=25".parse().unwrap()];
    let outcome = sweep::run(&cfg, &Default::default()).unwrap();
    for p in &outcome.points {
        assert!(p.rms_mean().is_some_and(|r| r.is_finite() && r > 0.0), "{p:?}");
        assert!(p.savings_pct_mean().is_some_and(|s| (0.0..100.0).contains(&s)));
    }
    let svg = std::fs::read_to_string(&outcome.svg).unwrap();
    assert!(svg.contains("boundary_layer=1"), "the points are not labelled");
    assert!(svg.contains("RMS"), "the y axis is not labelled");
}

#[test]
fn bad_grid_key_is_a_usage_error_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sweep");
    let e =
        sweep::run(&config(&out, &["controller.mu1=5,10", "controller.mu3=1,2"], 0), &Default::default()).unwrap_err();
    assert_eq!(e.exit_code(), 2);
    assert!(e.to_string().contains("controller.mu3"), "{e}");
    assert!(!out.exists(), "a rejected sweep must not write anything");

    // A bad value of a good key, too.
    let e = sweep::run(&config(&out, &["controller.mu1=5,oops"], 0), &Default::default()).unwrap_err();
    assert_eq!(e.exit_code(), 2);
    assert!(e.to_string().contains("controller.mu1"), "{e}");
    assert!(!out.exists());

    // The grid syntax itself.
    let e = "x".parse::<GridAxis>().unwrap_err();
    assert!(e.contains("expected key=v1,v2,…"), "{e}");
}

#[test]
fn faults_apply_to_every_point_as_in_muv_sim() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(&dir.path().join("sweep"), &["controller.k12=10,20"], 0);
    cfg.faults = muv::fleet::fault::FaultPlan {
        kills: vec!["2@3".parse().unwrap()],
        restarts: vec!["2@6".parse().unwrap()],
        on_death: muv::fleet::fault::DeathPolicy::Hold,
        thrusters: Vec::new(),
    };
    let outcome = sweep::run(&cfg, &Default::default()).unwrap();
    for p in &outcome.points {
        let sim = SimConfig {
            overrides: p.overrides(&cfg.overrides),
            controller: cfg.controller,
            out: Some(dir.path().join(format!("sim-{}", p.index))),
            quiet: true,
            faults: cfg.faults.clone(),
            ..SimConfig::new(scenario("helix"))
        };
        let single = muv::sim::run(&sim, &Default::default()).unwrap();
        assert_eq!(single.report.followers, p.followers, "point {}", p.label());
        let f2 = &p.followers[1];
        assert_eq!((f2.died_at_s, f2.restarted_at_s, f2.steps_run), (Some(3.0), Some(6.0), 700));
    }
}

/// `--grid controller.k11=1.5,1e308` once ranked the NaN point best (it "saved" 99.9 % of
/// the transmissions). A diverged point is marked in the CSV and the table, has no fleet means
/// and is left out of the trade-off figure.
#[test]
fn a_diverged_point_is_marked_and_never_ranked() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(&dir.path().join("sweep"), &["controller.k11=1.5,1e308"], 0);
    cfg.overrides = vec!["scenario.duration=25".parse().unwrap()];
    let outcome = sweep::run(&cfg, &Default::default()).unwrap();
    let (good, bad) = (&outcome.points[0], &outcome.points[1]);
    assert!(good.diverged.is_none(), "{:?}", good.diverged);
    assert!(good.savings_pct_mean().is_some() && good.rms_mean().is_some());
    let d = bad.diverged.as_ref().expect("the point with K11 = 1e308 diverges");
    assert_eq!(d.to_string(), "follower 1: τ̄ not finite at t = 0 s");
    assert_eq!(bad.error, None, "a divergence is a result, not a failure");
    for mean in [bad.events_mean(), bad.savings_pct_mean(), bad.rms_mean(), bad.settling_mean()] {
        assert_eq!(mean, None, "a diverged point has no fleet means: it cannot be ranked");
    }

    let text = std::fs::read_to_string(&outcome.csv).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let header: Vec<&str> = lines[0].split(',').collect();
    let cell = |row: usize, name: &str| {
        let i = header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no column {name}"));
        lines[row].split(',').nth(i).unwrap_or("").to_string()
    };
    assert_eq!(cell(1, "diverged"), "");
    assert_eq!(cell(2, "diverged"), d.to_string());
    assert_ne!(cell(1, "savings_pct_mean"), "");
    assert_eq!(cell(2, "savings_pct_mean"), "");

    let table = sweep::summary_table(&outcome);
    let row = |i: usize| table.lines().find(|l| l.trim_start().starts_with(&format!("{i} "))).unwrap().to_string();
    assert!(row(1).contains("yes") && row(1).contains("(diverged: follower 1: τ̄ not finite at t = 0 s)"), "{table}");
    assert!(!row(0).contains("diverged"), "{table}");

    // `--markdown`: the table of docs/results.md; the diverged point marked, its means empty.
    let md = sweep::markdown_table(&outcome);
    let rows: Vec<&str> = md.lines().collect();
    assert_eq!(
        rows[0],
        "| `controller.k11` | events (mean) | savings % (mean) | RMS ‖η̃‖ after 20 s (mean) | settling s (mean) |"
    );
    assert_eq!(rows[1], "| ---: | ---: | ---: | ---: | ---: |");
    let means = format!(
        "| 1.5 | {:.1} | {:.1} | {:.4} | ",
        good.events_mean().unwrap(),
        good.savings_pct_mean().unwrap(),
        good.rms_mean().unwrap()
    );
    assert!(rows[2].starts_with(&means) && !rows[2].contains("diverged"), "{md}");
    assert!(rows[3].ends_with(" | – | – | – | – (diverged) |"), "{md}");
    assert_eq!(rows.len(), 4, "{md}");

    let svg = std::fs::read_to_string(&outcome.svg).unwrap();
    assert!(svg.contains("k11=1.5"), "the point that did not diverge is drawn");
    assert!(!svg.contains("k11=1000"), "the diverged point is drawn");
    assert!(svg.contains("1 diverged points"), "the figure does not say a point is left out");
}

/// Ctrl-C (SIGINT) of a long `muv sweep`: no further point starts, the points done are in the
/// CSV (with one thread, exactly the first ones of the grid) and the trade-off figure, and it
/// exits 130 saying how many ran. The signal's moment is the machine's: a sweep stopped before
/// its first point or after its last is tried again with another delay.
#[test]
fn ctrl_c_keeps_the_points_done() {
    let mu1: Vec<String> = (5..25).map(|v| v.to_string()).collect();
    let mu2: Vec<String> = (1..=15).map(|v| format!("{}", v as f64 * 0.05)).collect();
    let (mu1, mu2) = (format!("controller.mu1={}", mu1.join(",")), format!("controller.mu2={}", mu2.join(",")));
    for delay_ms in [1000, 300, 3000] {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("sweep");
        let mut child = std::process::Command::new(MUV)
            .arg("sweep")
            .arg(scenario("helix"))
            .args(["--grid", &mu1, "--grid", &mu2, "--set", "scenario.duration=20", "--jobs", "1", "--quiet", "--out"])
            .arg(&out)
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(delay_ms));
        // SAFETY: a signal to the child this test started and has not reaped.
        unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
        let status = child.wait().unwrap();
        let mut stderr = String::new();
        std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut stderr).unwrap();
        if status.success() {
            continue;
        }
        assert_eq!(status.code(), Some(130), "{stderr}");
        let done: usize = stderr
            .split("interrupted after ")
            .nth(1)
            .and_then(|s| s.split(' ').next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("{stderr}"));
        assert!(stderr.contains(&format!("interrupted after {done} of 300 points")), "{stderr}");
        if done == 0 {
            continue;
        }
        let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
        let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
        let at = header.iter().position(|c| *c == "point").unwrap();
        let points: Vec<usize> = csv.lines().skip(1).map(|l| l.split(',').nth(at).unwrap().parse().unwrap()).collect();
        assert_eq!(points, (0..done).collect::<Vec<_>>(), "the points done, in grid order");
        assert!(out.join("tradeoff.png").is_file());
        return;
    }
    panic!("no delay stopped the sweep between its first and its last point");
}
