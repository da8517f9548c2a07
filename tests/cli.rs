//! Bad input: every case gives a message naming the file, the field and the reason, exit code 2,
//! and no run directory.

use std::path::{Path, PathBuf};
use std::process::Command;

const MUV: &str = env!("CARGO_BIN_EXE_muv");

fn topology() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("topology")
}

/// Writes a variant of helix.toml (with `edit` applied) next to a copy of the vehicle file.
fn variant(dir: &Path, edit: impl FnOnce(String) -> String) -> PathBuf {
    let text = std::fs::read_to_string(topology().join("helix.toml")).unwrap();
    std::fs::copy(topology().join("odin.toml"), dir.join("odin.toml")).unwrap();
    let path = dir.join("bad.toml");
    let edited = edit(text.clone());
    assert_ne!(edited, text, "the edit changed nothing");
    std::fs::write(&path, edited).unwrap();
    path
}

/// Runs `muv sim` on the variant; asserts exit code 2, no output, and each of `expect` in stderr.
fn rejects(edit: impl FnOnce(String) -> String, extra: &[&str], expect: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let path = variant(dir.path(), edit);
    let out_dir = dir.path().join("run");
    let out =
        Command::new(MUV).arg("sim").arg(&path).arg("--out").arg(&out_dir).arg("--quiet").args(extra).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {stderr}");
    for e in expect {
        assert!(stderr.contains(e), "expected `{e}` in: {stderr}");
    }
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!out_dir.exists(), "a rejected scenario must not leave a run directory");
}

#[test]
fn unknown_field() {
    rejects(
        |s| s.replace("kappa = 0.1", "kappa = 0.1\nkapa = 0.2"),
        &[],
        &["bad.toml", "controller", "unknown field `kapa`"],
    );
}

#[test]
fn missing_field() {
    rejects(|s| s.replace("mu2 = 0.2\n", ""), &[], &["bad.toml", "controller", "missing field `mu2`"]);
}

#[test]
fn wrong_vector_length() {
    rejects(
        |s| s.replace("eta0 = [1.0, 6.0, 4.0, 0.1, 0.1, 0.1]", "eta0 = [1.0, 6.0, 4.0, 0.1, 0.1]"),
        &[],
        &["bad.toml", "follower[0].eta0", "invalid length 5"],
    );
}

#[test]
fn wrong_gain_length() {
    rejects(|s| s.replace("k12 = 10.0", "k12 = [10.0, 10.0]"), &[], &["bad.toml", "controller.k12", "6 numbers"]);
}

#[test]
fn neighbour_that_does_not_exist() {
    rejects(
        |s| s.replace("{ id = 3, offset = [-2.0, -2.0, 2.0", "{ id = 9, offset = [-2.0, -2.0, 2.0"),
        &[],
        &["bad.toml", "follower[3].neighbours[1].id", "no vehicle with id 9"],
    );
}

#[test]
fn follower_without_a_path_to_the_leader() {
    // F3 reads F4 and F4 reads F3: a cycle that never reaches the leader.
    rejects(
        |s| {
            s.replace(
                "neighbours = [{ id = 0, offset = [-2.0, -2.0, 2.0, 0.0, 0.0, 0.0] }]",
                "neighbours = [{ id = 4, offset = [2.0, 2.0, -2.0, 0.0, 0.0, 0.0] }]",
            )
            .replace("{ id = 0, offset = [-4.0, -4.0, 4.0, 0.0, 0.0, 0.0] },\n", "")
        },
        &[],
        &["bad.toml", "follower[2].neighbours", "no path to the leader"],
    );
}

#[test]
fn duplicate_id() {
    rejects(|s| s.replacen("id = 2\n", "id = 1\n", 1), &[], &["bad.toml", "follower[1].id", "used twice"]);
}

#[test]
fn non_positive_dt() {
    rejects(|s| s.replace("dt = 0.01", "dt = 0.0"), &[], &["bad.toml", "scenario.dt", "must be > 0"]);
    rejects(|s| s.replace("dt = 0.01", "dt = -0.01"), &[], &["bad.toml", "scenario.dt", "must be > 0"]);
}

#[test]
fn non_finite_number() {
    rejects(
        |s| s.replace("lambda0 = 35.0", "lambda0 = nan"),
        &[],
        &["bad.toml", "observer.lambda0", "not a finite number"],
    );
    rejects(|s| s.replace("radius = 5.0", "radius = inf"), &[], &["bad.toml", "leader.radius", "not a finite number"]);
}

#[test]
fn syntax_error_names_the_line() {
    rejects(|s| s.replace("[observer]", "[observer"), &[], &["bad.toml", "line"]);
}

#[test]
fn bad_override_is_rejected_before_running() {
    rejects(|s| s + "\n", &["--set", "observer.boundry_layer=0.2"], &["--set", "observer.boundry_layer", "no field"]);
    rejects(|s| s + "\n", &["--set", "scenario.dt=-1"], &["scenario.dt", "must be > 0"]);
}

#[test]
fn missing_scenario_file() {
    let out = Command::new(MUV).args(["sim", "/nonexistent/x.toml", "--quiet"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/x.toml"));
}

#[test]
fn override_changes_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let status = Command::new(MUV)
        .arg("sim")
        .arg(topology().join("helix.toml"))
        .args(["--quiet", "--no-plot", "--set", "scenario.duration=1", "--set", "observer.boundary_layer=0.2", "--out"])
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let resolved = std::fs::read_to_string(out.join("scenario.toml")).unwrap();
    assert!(resolved.contains("boundary_layer = 0.2"), "{resolved}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["steps"], 100);
    // The resolved scenario runs as it is.
    let again = dir.path().join("again");
    let status = Command::new(MUV)
        .arg("sim")
        .arg(out.join("scenario.toml"))
        .arg("--quiet")
        .arg("--out")
        .arg(&again)
        .status()
        .unwrap();
    assert!(status.success());
    assert_eq!(std::fs::read(out.join("states.csv")).unwrap(), std::fs::read(again.join("states.csv")).unwrap());
}

#[test]
fn report_has_the_contract_keys() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let status = Command::new(MUV)
        .arg("sim")
        .arg(topology().join("helix.toml"))
        .args(["--quiet", "--no-plot", "--set", "scenario.duration=2", "--out"])
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    for key in [
        "schema",
        "scenario",
        "controller",
        "mode",
        "dt",
        "steps",
        "duration_s",
        "wall_s",
        "realtime_factor",
        "followers",
        "messages",
        "faults",
    ] {
        assert!(r.get(key).is_some(), "report.json lacks `{key}`");
    }
    assert_eq!(r["schema"], "muv-report/1");
    let f = &r["followers"][0];
    for key in [
        "id",
        "events",
        "savings_pct",
        "inter_event_s",
        "rms_formation_error_after_20s",
        "final_formation_error",
        "settling_time_s",
        "max_thrust_n",
        "saturated_steps",
        "alive_at_end",
        "died_at_s",
        "restarted_at_s",
        "messages_sent",
        "bytes_sent",
    ] {
        assert!(f.get(key).is_some(), "follower report lacks `{key}`");
    }
    for file in
        ["scenario.toml", "vehicle.toml", "states.csv", "follower-1.csv", "follower-4.csv", "events.csv", "states.bin"]
    {
        assert!(out.join(file).exists(), "{file} missing");
    }
}

#[test]
fn gen_writes_a_scenario_that_runs() {
    let dir = tempfile::tempdir().unwrap();
    let out =
        Command::new(MUV).args(["gen", "--followers", "7", "--graph", "random-dag", "--seed", "3"]).output().unwrap();
    assert!(out.status.success());
    let path = dir.path().join("fleet.toml");
    std::fs::write(&path, &out.stdout).unwrap();
    let run = dir.path().join("run");
    let status = Command::new(MUV)
        .arg("sim")
        .arg(&path)
        .args(["--quiet", "--no-plot", "--set", "scenario.duration=1", "--out"])
        .arg(&run)
        .status()
        .unwrap();
    assert!(status.success());
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("report.json")).unwrap()).unwrap();
    assert_eq!(r["followers"].as_array().unwrap().len(), 7);
}

#[test]
fn gen_rejects_bad_requests() {
    let out = Command::new(MUV).args(["gen", "--followers", "0"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("at least one follower"));
    let out = Command::new(MUV).args(["gen", "--followers", "4", "--graph", "ring"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("ring") && err.contains("chain"), "{err}");
}

#[test]
fn followers_shortcut_runs_a_generated_fleet() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let status = Command::new(MUV)
        .args(["sim", "--followers", "5", "--quiet", "--no-plot", "--set", "scenario.duration=1", "--out"])
        .arg(&run)
        .status()
        .unwrap();
    assert!(status.success());
    assert!(run.join("follower-5.csv").exists());
}

/// Every Markdown file the source names is part of the repository: a clone has no dead
/// reference (issue 10).
#[test]
fn every_markdown_file_named_in_the_source_exists() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut named = std::collections::BTreeSet::new();
    let mut stack = vec![root.join("src"), root.join("bin")];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap().flatten() {
            let path = entry.path();
            if path.is_dir() {
                stack.push(path);
                continue;
            }
            let text = std::fs::read_to_string(&path).unwrap();
            for (at, _) in text.match_indices(".md") {
                let start =
                    text[..at].rfind(|c: char| !(c.is_alphanumeric() || "_-./".contains(c))).map_or(0, |i| i + 1);
                let name = &text[start..at + 3];
                let after = text[at + 3..].chars().next();
                if name.len() > 3 && after.is_none_or(|c| !c.is_alphanumeric()) {
                    named.insert((name.to_string(), path.display().to_string()));
                }
            }
        }
    }
    assert!(named.iter().any(|(n, _)| n == "docs/model.md"), "the numerics cite docs/model.md");
    for (name, file) in &named {
        assert!(root.join(name).exists(), "{file} names {name}, which is not in the repository");
    }
}

// ---------------------------------------------------------------------------------------------
// Divergence is a result, stated (issue 11): each reproducer of the issue stops where it
// diverges, says so, writes a report of the samples before, and exits with code 3.

/// Runs `muv sim` on the helix with `args` (no figures) and checks what a diverged run must
/// leave: exit code 3, `message` on stderr, `"diverged"` in report.json with the vehicle and the
/// time of the message, metrics of the samples before only, and no NaN, ∞ or null standing in
/// for one. Returns the report.
fn diverges(args: &[&str], message: &str, follower: u64, at_s: f64) -> serde_json::Value {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("run");
    let out = Command::new(MUV)
        .arg("sim")
        .arg(topology().join("helix.toml"))
        .args(args)
        .args(["--no-plot", "--quiet", "--out"])
        .arg(&out_dir)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{args:?}: stderr: {stderr}");
    assert!(stderr.contains(message), "{args:?}: expected `{message}` in: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let text = std::fs::read_to_string(out_dir.join("report.json")).unwrap();
    for bad in ["NaN", "nan", "Infinity", "inf"] {
        assert!(!text.contains(bad), "{args:?}: report.json holds `{bad}`");
    }
    let r: serde_json::Value = serde_json::from_str(&text).unwrap();
    let d = &r["diverged"];
    assert_eq!(d["follower"], follower, "{args:?}: {d}");
    let dt = r["dt"].as_f64().unwrap();
    assert!((d["at_s"].as_f64().unwrap() - at_s).abs() < 1e-9, "{args:?}: {d}");
    assert!(!d["what"].as_str().unwrap().is_empty());
    // The report covers the samples before the divergence, and none after.
    let step = d["step"].as_u64().unwrap();
    assert_eq!(r["steps"], step, "{args:?}");
    assert!((step as f64 * dt - at_s).abs() < 1e-9);
    for f in r["followers"].as_array().unwrap() {
        let ran = f["steps_run"].as_u64().unwrap();
        assert!(ran <= step, "{args:?}: follower {} ran {ran} samples of {step}", f["id"]);
        assert!(f["savings_pct"].as_f64().unwrap().is_finite());
        if ran > 0 {
            // A number, not the null a NaN used to become.
            assert!(f["final_formation_error"].as_f64().is_some_and(f64::is_finite), "{args:?}: {f}");
        }
        // Settled before the end of what ran, or never: not where the NaN started.
        if let Some(t) = f["settling_time_s"].as_f64() {
            assert!(t < at_s, "{args:?}: settling at {t} s of a run that diverged at {at_s} s");
        }
        assert!(f["rms_formation_error_after_20s"].is_null() || f["rms_formation_error_after_20s"].is_f64());
    }
    r
}

#[test]
fn a_coarse_sample_period_diverges() {
    diverges(&["--set", "scenario.dt=0.1"], "follower 4: f̂ not finite at t = 4.7 s", 4, 4.7);
    diverges(&["--set", "scenario.dt=0.05"], "follower 4: f̂ not finite at t = 11.7 s", 4, 11.7);
}

#[test]
fn extreme_gains_diverge() {
    diverges(&["--set", "observer.lambda0=1e9"], "follower 1: f̂ not finite at t = 0.23 s", 1, 0.23);
    diverges(&["--set", "observer.beta0=50"], "follower 4: f̂ not finite at t = 0.51 s", 4, 0.51);
    diverges(&["--set", "controller.kappa=1e-9"], "follower 1: τ̄ not finite at t = 0.09 s", 1, 0.09);
    diverges(&["--set", "controller.k11=1e308"], "follower 1: τ̄ not finite at t = 0 s", 1, 0.0);
    diverges(
        &["--controller", "ndo-dsc", "--set", "ndo_dsc.tf=1e-9"],
        "follower 1: τ̄ not finite at t = 0.44 s",
        1,
        0.44,
    );
}

#[test]
fn a_huge_disturbance_diverges() {
    diverges(&["--set", "disturbance.scale=1e6"], "follower 1: pitch θ crossed ±π/2", 1, 0.01);
}

#[test]
fn leaving_the_envelope_diverges() {
    // 738 m/s at t = 0: beyond scenario.max_speed_mps (100 m/s by default), before any NaN.
    let r = diverges(
        &["--set", "follower.1.nu0=[738,0,0,0,0,0]"],
        "follower 1: speed 738 m/s, beyond scenario.max_speed_mps = 100 m/s at t = 0 s",
        1,
        0.0,
    );
    assert_eq!(r["steps"], 0);
    // The bound is a field of the scenario: a tighter one stops a normal run where it is crossed
    // (F4, the deepest, passes 20 m from the origin as the helix descends).
    diverges(
        &["--set", "scenario.max_distance_m=20"],
        "follower 4: position 20.0007 m from the origin, beyond scenario.max_distance_m = 20 m at t = 33.02 s",
        4,
        33.02,
    );
}

/// Issue 11, item 7: the pitch through ±π/2 between two samples was never seen (the check was
/// |cos θ| < 1e-6 at the samples only, and NaN passed it).
#[test]
fn pitch_through_the_singularity_diverges() {
    diverges(
        &["--set", "follower.1.eta0=[1,6,4,0.1,1.5,0.1]", "--set", "follower.1.nu0=[0,0,0,0,20,0]"],
        "follower 1: pitch θ crossed ±π/2 (from 1.5 to 1.671 rad) at t = 0.01 s",
        1,
        0.01,
    );
}

/// `muv report` names a diverged run under its table, and a normal run's report has no
/// `diverged` key at all.
#[test]
fn report_says_a_run_diverged() {
    let dir = tempfile::tempdir().unwrap();
    let (bad, good) = (dir.path().join("bad"), dir.path().join("good"));
    for (out, set) in [(&bad, "scenario.dt=0.1"), (&good, "scenario.duration=2")] {
        Command::new(MUV)
            .arg("sim")
            .arg(topology().join("helix.toml"))
            .args(["--set", set, "--no-plot", "--quiet", "--out"])
            .arg(out)
            .output()
            .unwrap();
    }
    let out = Command::new(MUV).arg("report").arg(&bad).arg(&good).output().unwrap();
    assert!(out.status.success());
    let table = String::from_utf8(out.stdout).unwrap();
    assert!(table.contains("**Diverged:** helix afxdo-et (sim): follower 4: f̂ not finite at t = 4.7 s"), "{table}");
    assert_eq!(table.matches("Diverged").count(), 1, "{table}");
    let text = std::fs::read_to_string(good.join("report.json")).unwrap();
    assert!(!text.contains("diverged"), "a run that did not diverge says nothing of it");
}

#[test]
fn envelope_bounds_must_be_positive() {
    rejects(|s| s + "\n", &["--set", "scenario.max_speed_mps=0"], &["scenario.max_speed_mps", "must be > 0"]);
    rejects(|s| s + "\n", &["--set", "scenario.max_distance_m=-1"], &["scenario.max_distance_m", "must be > 0"]);
}

/// The envelope's defaults are far beyond any valid run: with bounds at 1e300 instead, every
/// recording of both scenarios and all three laws is the same, byte for byte.
#[test]
fn the_default_envelope_changes_no_valid_run() {
    let dir = tempfile::tempdir().unwrap();
    for scenario in ["helix", "dubins"] {
        for controller in ["afxdo-et", "afxdo-tt", "ndo-dsc"] {
            let run = |name: &str, extra: &[&str]| {
                let out = dir.path().join(format!("{scenario}-{controller}-{name}"));
                let o = Command::new(MUV)
                    .arg("sim")
                    .arg(topology().join(format!("{scenario}.toml")))
                    .args(["--controller", controller, "--no-plot", "--quiet", "--out"])
                    .arg(&out)
                    .args(extra)
                    .output()
                    .unwrap();
                assert!(o.status.success(), "{scenario} {controller}: {}", String::from_utf8_lossy(&o.stderr));
                out
            };
            let a = run("default", &[]);
            let b = run("wide", &["--set", "scenario.max_distance_m=1e300", "--set", "scenario.max_speed_mps=1e300"]);
            for f in
                ["states.csv", "events.csv", "follower-1.csv", "follower-2.csv", "follower-3.csv", "follower-4.csv"]
            {
                assert!(
                    std::fs::read(a.join(f)).unwrap() == std::fs::read(b.join(f)).unwrap(),
                    "{scenario} {controller}: {f}"
                );
            }
        }
    }
}
