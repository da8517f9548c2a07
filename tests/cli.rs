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

/// `muv clean` says what it removes and when it exits non-zero; a dry run removes nothing.
#[test]
fn clean_has_help_and_a_dry_run_removes_nothing() {
    let help = Command::new(MUV).args(["clean", "--help"]).output().unwrap();
    assert!(help.status.success());
    let text = String::from_utf8_lossy(&help.stdout);
    for needle in ["/dev/shm", "/tmp/iceoryx2", "alive", "Exit codes", "--dry-run"] {
        assert!(text.contains(needle), "`muv clean --help` lacks `{needle}`: {text}");
    }
    let out = Command::new(MUV).args(["clean", "--dry-run"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        assert!(line.starts_with("would remove muv") || line.starts_with("kept muv"), "{line}");
    }
}
