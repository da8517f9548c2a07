//! Bad input: every case gives a message naming the file, the field and the reason, exit code 2,
//! and no run directory.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common::{MUV, muv, muv_into, muv_into_ok, muv_ok, scenario, source};

/// Writes a variant of helix.toml (with `edit` applied) next to a copy of the vehicle file.
fn variant(dir: &Path, edit: impl FnOnce(String) -> String) -> PathBuf {
    let text = std::fs::read_to_string(scenario("helix")).unwrap();
    std::fs::copy(source("topology/odin.toml"), dir.join("odin.toml")).unwrap();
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
        muv([&["sim", path.to_str().unwrap(), "--out", out_dir.to_str().unwrap(), "--quiet"][..], extra].concat());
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
    let out = muv(["sim", "/nonexistent/x.toml", "--quiet"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/x.toml"));
}

#[test]
fn override_changes_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let helix = scenario("helix");
    muv_into_ok(
        ["sim", helix.to_str().unwrap(), "--set", "scenario.duration=1", "--set", "observer.boundary_layer=0.2"],
        &out,
    );
    let resolved = std::fs::read_to_string(out.join("scenario.toml")).unwrap();
    assert!(resolved.contains("boundary_layer = 0.2"), "{resolved}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["steps"], 100);
    // The resolved scenario runs as it is.
    let again = dir.path().join("again");
    let resolved = out.join("scenario.toml");
    muv_ok(["sim", resolved.to_str().unwrap(), "--quiet", "--out", again.to_str().unwrap()]);
    assert_eq!(std::fs::read(out.join("states.csv")).unwrap(), std::fs::read(again.join("states.csv")).unwrap());
}

#[test]
fn report_has_the_contract_keys() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    muv_into_ok(["sim", scenario("helix").to_str().unwrap(), "--set", "scenario.duration=2"], &out);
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
    assert_eq!(r["schema"], "muv-report/2");
    // The bounds nest by theorem (docs/report.md); the flat keys of muv-report/1 are gone.
    for pointer in [
        "/bounds/gains/k10",
        "/bounds/gains/mass_max_eigenvalue",
        "/bounds/theorem1/t_max_s",
        "/bounds/theorem1/gamma/value",
        "/bounds/theorem1/gamma/note",
        "/bounds/theorem2/j_bar/value",
        "/bounds/theorem2/followers/0/a1",
        "/bounds/theorem2/delta/note",
        "/bounds/inter_event/epsilon/value",
        "/bounds/inter_event/t_star_s",
        "/bounds/t_max_total_s",
    ] {
        assert!(r.pointer(pointer).is_some(), "report.json lacks `{pointer}`");
    }
    for flat in ["a0", "gamma", "j_bar", "epsilon", "min_inter_event_bound_s", "notes"] {
        assert!(r["bounds"].get(flat).is_none(), "report.json still has the flat `bounds.{flat}`");
    }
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
    let out = muv(["gen", "--followers", "7", "--graph", "random-dag", "--seed", "3"]);
    assert!(out.status.success());
    let path = dir.path().join("fleet.toml");
    std::fs::write(&path, &out.stdout).unwrap();
    let run = dir.path().join("run");
    muv_into_ok(["sim", path.to_str().unwrap(), "--set", "scenario.duration=1"], &run);
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("report.json")).unwrap()).unwrap();
    assert_eq!(r["followers"].as_array().unwrap().len(), 7);
}

#[test]
fn gen_rejects_bad_requests() {
    let out = muv(["gen", "--followers", "0"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("at least one follower"));
    let out = muv(["gen", "--followers", "4", "--graph", "ring"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("ring") && err.contains("chain"), "{err}");
}

#[test]
fn followers_shortcut_runs_a_generated_fleet() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    muv_into_ok(["sim", "--followers", "5", "--set", "scenario.duration=1"], &run);
    assert!(run.join("follower-5.csv").exists());
}

/// Every Markdown file the source names is part of the repository: a clone has no dead
/// reference.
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
        // A clone is all a user has: nothing outside it may be cited.
        assert!(!name.starts_with("../"), "{file} names {name}, outside the repository");
        assert!(root.join(name).exists(), "{file} names {name}, which is not in the repository");
    }
}

/// Runs `muv ARGS`, asserts exit code 2, each of `expect` in stderr, no panic, and that
/// `forbidden` (a run directory it was given) was not created.
fn refuses(args: &[&str], expect: &[&str], forbidden: Option<&Path>) {
    let out = muv(args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "muv {args:?}: {stderr}");
    for e in expect {
        assert!(stderr.contains(e), "muv {args:?}: expected `{e}` in: {stderr}");
    }
    assert!(!stderr.contains("panicked"), "{stderr}");
    if let Some(dir) = forbidden {
        assert!(!dir.exists(), "muv {args:?} left {}", dir.display());
    }
}

/// Sizes no machine affords are refused before anything starts,
/// by the same validation in every command (no panic, no abort, no partial run directory).
#[test]
fn sizes_beyond_any_run_are_refused_before_anything_starts() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let helix = scenario("helix");
    let h = helix.to_str().unwrap();
    let o = out.to_str().unwrap();
    for cmd in ["sim", "run"] {
        refuses(
            &[cmd, h, "--set", "scenario.dt=1e-300", "--out", o],
            &["--set", "scenario.dt", "at least"],
            Some(&out),
        );
        refuses(
            &[cmd, h, "--set", "scenario.duration=1e12", "--out", o],
            &["--set", "scenario.duration", "samples: at most"],
            Some(&out),
        );
        // 10⁸ samples pass the sample count but not the disk or the memory of this machine.
        refuses(
            &[cmd, h, "--set", "scenario.duration=1e6", "--out", o],
            &["samples of 5 vehicles need about"],
            Some(&out),
        );
    }
    refuses(&["bounds", h, "--set", "scenario.duration=1e12"], &["scenario.duration"], None);
    let sweep_out = tmp.path().join("sweep");
    refuses(
        &["sweep", h, "--grid", "scenario.dt=0.01,1e-300", "--out", sweep_out.to_str().unwrap()],
        &["--grid", "scenario.dt"],
        Some(&sweep_out),
    );
    refuses(
        &[
            "sweep",
            h,
            "--grid",
            "controller.mu1=10,20",
            "--set",
            "scenario.duration=1e6",
            "--out",
            sweep_out.to_str().unwrap(),
        ],
        &["need about"],
        Some(&sweep_out),
    );
}

/// `muv bounds` on a long run returns at once: the disturbance is searched over one window,
/// whatever the duration (it used to loop over duration / 1 ms).
#[test]
fn bounds_of_a_long_run_are_those_of_a_short_one() {
    let helix = scenario("helix");
    let bounds = |duration: &str| {
        let out = muv_ok(["bounds", helix.to_str().unwrap(), "--set", &format!("scenario.duration={duration}")]);
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        v["gamma"].clone()
    };
    assert_eq!(bounds("150"), bounds("900000"));
}

/// A fleet larger than any run is refused before it is deserialised, and a large valid one
/// validates in linear time (the graph search used to be quadratic).
#[test]
fn fleet_size_is_bounded_and_validation_is_linear() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::copy(source("topology/odin.toml"), tmp.path().join("odin.toml")).unwrap();
    let base = std::fs::read_to_string(scenario("helix")).unwrap();
    let head = &base[..base.find("[[follower]]").unwrap()];
    let fleet = |n: usize| {
        let mut text = head.to_string();
        for i in 1..=n {
            text += &format!(
                "[[follower]]\nid = {i}\neta0 = [{i}.0, 0.0, 0.0, 0.0, 0.0, 0.0]\nnu0 = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n\
                 neighbours = [{{ id = {}, offset = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0] }}]\n",
                i - 1
            );
        }
        let path = tmp.path().join(format!("fleet-{n}.toml"));
        std::fs::write(&path, text).unwrap();
        path
    };
    let big = fleet(20_000);
    refuses(&["bounds", big.to_str().unwrap()], &["follower", "20000 followers: at most 1024"], None);
    // The largest fleet allowed, as a chain (the deepest graph search), validates.
    let most = fleet(1024);
    muv_ok(["bounds", most.to_str().unwrap()]);
}

/// A bad run directory is the user's to fix (exit 2, nothing written); a
/// directory holding files is refused, `--force` replaces a run directory and only that.
#[test]
fn run_directory_problems_are_usage_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let helix = scenario("helix");
    let h = helix.to_str().unwrap();
    let args = |out: &Path| {
        vec![
            "sim".to_string(),
            h.to_string(),
            "--set".into(),
            "scenario.duration=0.5".into(),
            "--quiet".into(),
            "--no-plot".into(),
            "--out".into(),
            out.display().to_string(),
        ]
    };
    let run = |args: &[String]| muv(args);
    let file = tmp.path().join("a-file");
    std::fs::write(&file, "x").unwrap();
    let a = args(&file);
    refuses(&a.iter().map(String::as_str).collect::<Vec<_>>(), &["a-file", "not a directory"], None);
    let proc_dir = Path::new("/proc/muv-cannot-be-here");
    let a = args(proc_dir);
    refuses(&a.iter().map(String::as_str).collect::<Vec<_>>(), &["cannot be created"], Some(proc_dir));
    // A directory with someone's files is never touched, --force or not.
    let theirs = tmp.path().join("theirs");
    std::fs::create_dir(&theirs).unwrap();
    std::fs::write(theirs.join("notes.txt"), "mine").unwrap();
    for force in [false, true] {
        let mut a = args(&theirs);
        if force {
            a.push("--force".into());
        }
        let expect = if force { "replaces only a run directory" } else { "holds 1 files already" };
        refuses(&a.iter().map(String::as_str).collect::<Vec<_>>(), &[expect], None);
        assert_eq!(std::fs::read_to_string(theirs.join("notes.txt")).unwrap(), "mine");
    }
    // A run directory: refused without --force, replaced with it (no file of the old run kept).
    let dir = tmp.path().join("run");
    assert!(run(&args(&dir)).status.success());
    std::fs::write(dir.join("follower-5.csv"), "stale").unwrap();
    let a = args(&dir);
    refuses(&a.iter().map(String::as_str).collect::<Vec<_>>(), &["--force"], None);
    let mut a = args(&dir);
    a.push("--force".into());
    let out = run(&a);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(!dir.join("follower-5.csv").exists(), "a replaced run keeps nothing of the old one");
    assert!(dir.join("report.json").exists());
}

/// An override's error names `--set`, a run name cannot leave `runs/`, and
/// `muv gen` refuses a fleet muv would refuse.
#[test]
fn override_errors_name_the_override_and_names_stay_in_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let helix = scenario("helix");
    let (h, o) = (helix.to_str().unwrap(), out.to_str().unwrap());
    refuses(&["sim", h, "--set", "scenario.dt=-1", "--out", o], &["--set: scenario.dt: -1 s"], Some(&out));
    refuses(
        &["sim", h, "--set", "follower.2.eta0=[1,2,3]", "--out", o],
        &["--set: follower[1].eta0", "invalid length 3", "(--set follower.2.eta0)"],
        Some(&out),
    );
    refuses(&["sim", h, "--set", "controller.mu1=fast", "--out", o], &["--set: controller.mu1"], Some(&out));
    for name in ["../../x", "a/b", ".hidden", ""] {
        let set = format!("scenario.name=\"{name}\"");
        let out =
            Command::new(MUV).current_dir(tmp.path()).args(["sim", h, "--set", &set, "--quiet"]).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "name {name:?}: {}", String::from_utf8_lossy(&out.stderr));
        assert!(String::from_utf8_lossy(&out.stderr).contains("scenario.name"));
    }
    assert!(!tmp.path().join("runs").exists() && !tmp.path().parent().unwrap().join("x").exists());
    refuses(&["gen", "--followers", "4", "--spacing", "1e308"], &["not a valid scenario", "not a finite number"], None);
}

/// A bounded mutation test. A few hundred seeded mutations of the helix scenario
/// (values out of range, of the wrong type or length, missing and unknown keys, renumbered
/// ids), each run for 0.5 s: never a panic or a hang; exit 0 only with finite numbers; exit 2
/// with a message and no run directory; exit 3 (diverged) with the divergence in the report.
#[test]
fn mutated_scenarios_never_panic_hang_or_lie() {
    use rand_chacha::ChaCha8Rng;
    use rand_chacha::rand_core::{Rng, SeedableRng};
    let tmp = tempfile::tempdir().unwrap();
    std::fs::copy(source("topology/odin.toml"), tmp.path().join("odin.toml")).unwrap();
    let mut base: toml::Table = std::fs::read_to_string(scenario("helix")).unwrap().parse().unwrap();
    base["scenario"]["duration"] = toml::Value::Float(0.5);
    // Every leaf of the file, as a path of keys and indices.
    fn leaves(v: &toml::Value, at: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
        match v {
            toml::Value::Table(t) => t.iter().for_each(|(k, v)| {
                at.push(k.clone());
                leaves(v, at, out);
                at.pop();
            }),
            toml::Value::Array(a) => a.iter().enumerate().for_each(|(i, v)| {
                at.push(i.to_string());
                leaves(v, at, out);
                at.pop();
            }),
            _ => out.push(at.clone()),
        }
    }
    fn at<'v>(v: &'v mut toml::Value, path: &[String]) -> &'v mut toml::Value {
        path.iter().fold(v, |v, p| match v {
            toml::Value::Table(t) => t.get_mut(p).unwrap(),
            toml::Value::Array(a) => &mut a[p.parse::<usize>().unwrap()],
            _ => unreachable!(),
        })
    }
    let mut paths = Vec::new();
    leaves(&toml::Value::Table(base.clone()), &mut Vec::new(), &mut paths);
    let values = [0.0, -1.0, 1e308, -1e308, 1e-300, 1e9, 0.5, 2.0, f64::NAN, f64::INFINITY, 1e-7, 0.999];
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut pick = |n: usize| (rng.next_u64() % n as u64) as usize;
    let (mut ok, mut refused, mut diverged) = (0, 0, 0);
    for m in 0..300 {
        let mut doc = toml::Value::Table(base.clone());
        let path = paths[pick(paths.len())].clone();
        let kind = pick(6);
        match kind {
            0 | 1 => *at(&mut doc, &path) = toml::Value::Float(values[pick(values.len())]),
            2 => *at(&mut doc, &path) = [toml::Value::String("x".into()), toml::Value::Boolean(true)][pick(2)].clone(),
            3 => {
                let (last, parent) = path.split_last().unwrap();
                match at(&mut doc, parent) {
                    toml::Value::Table(t) => drop(t.remove(last)),
                    toml::Value::Array(a) => drop(a.remove(last.parse::<usize>().unwrap())),
                    _ => unreachable!(),
                }
            }
            4 => {
                let parent = &path[..path.len() - 1];
                if let toml::Value::Table(t) = at(&mut doc, parent) {
                    t.insert("surprise".into(), toml::Value::Integer(1));
                } else if let toml::Value::Array(a) = at(&mut doc, parent) {
                    a.push(toml::Value::Float(1.0));
                }
            }
            _ => {
                let id = pick(7) as i64;
                let f = pick(4);
                let n = pick(2);
                let len = doc["follower"][f]["neighbours"].as_array().unwrap().len();
                doc["follower"][f]["neighbours"][n.min(len - 1)]["id"] = toml::Value::Integer(id);
            }
        }
        let file = tmp.path().join(format!("m{m}.toml"));
        std::fs::write(&file, toml::to_string(&doc).unwrap()).unwrap();
        let out_dir = tmp.path().join(format!("run{m}"));
        let mut child = Command::new(MUV)
            .args(["sim", file.to_str().unwrap(), "--quiet", "--no-plot", "--out", out_dir.to_str().unwrap()])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let until = std::time::Instant::now() + std::time::Duration::from_secs(60);
        let status = loop {
            if let Some(s) = child.try_wait().unwrap() {
                break s;
            }
            if std::time::Instant::now() > until {
                let _ = child.kill();
                panic!("mutation {m} ({path:?}, kind {kind}) hangs");
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        };
        let mut stderr = String::new();
        std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut stderr).unwrap();
        let what = format!("mutation {m} ({path:?}, kind {kind}): exit {:?}: {stderr}", status.code());
        assert!(!stderr.contains("panicked"), "{what}");
        match status.code() {
            Some(0) => {
                ok += 1;
                let states = std::fs::read_to_string(out_dir.join("states.csv")).unwrap();
                assert!(!states.contains("NaN") && !states.contains("inf"), "{what}: non-finite states");
                let report = std::fs::read_to_string(out_dir.join("report.json")).unwrap();
                assert!(!report.contains("NaN") && !report.contains("\"diverged\": {"), "{what}");
            }
            Some(2) => {
                refused += 1;
                assert!(stderr.starts_with("muv: ") && stderr.contains(": "), "{what}");
                assert!(!out_dir.exists(), "{what}: a refused scenario left a run directory");
            }
            Some(3) => {
                diverged += 1;
                let r: serde_json::Value =
                    serde_json::from_str(&std::fs::read_to_string(out_dir.join("report.json")).unwrap()).unwrap();
                assert!(r["diverged"]["at_s"].is_number(), "{what}");
            }
            _ => panic!("{what}"),
        }
        let _ = std::fs::remove_dir_all(&out_dir);
    }
    // The mutations reach every outcome, or the test tests less than it says.
    assert!(ok > 20 && refused > 100, "ok {ok}, refused {refused}, diverged {diverged}");
}

// ---------------------------------------------------------------------------------------------
// Divergence is a result, stated: each run that once crashed or printed NaNs stops where it
// diverges, says so, writes a report of the samples before, and exits with code 3.

/// Runs `muv sim` on the helix with `args` (no figures) and checks what a diverged run must
/// leave: exit code 3, `message` on stderr, `"diverged"` in report.json with the vehicle and the
/// time of the message, metrics of the samples before only, and no NaN, ∞ or null standing in
/// for one. Returns the report.
fn diverges(args: &[&str], message: &str, follower: u64, at_s: f64) -> serde_json::Value {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("run");
    let helix = scenario("helix");
    let out = muv_into([&["sim", helix.to_str().unwrap()][..], args].concat(), &out_dir);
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

/// The pitch through ±π/2 between two samples was never seen (the check was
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
        muv_into(["sim", scenario("helix").to_str().unwrap(), "--set", set], out);
    }
    let out = muv(["report", bad.to_str().unwrap(), good.to_str().unwrap()]);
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

/// `muv clean` says what it removes and when it exits non-zero; a dry run removes nothing.
#[test]
fn clean_has_help_and_a_dry_run_removes_nothing() {
    let help = muv(["clean", "--help"]);
    assert!(help.status.success());
    let text = String::from_utf8_lossy(&help.stdout);
    for needle in ["/dev/shm", "/tmp/iceoryx2", "alive", "Exit codes", "--dry-run"] {
        assert!(text.contains(needle), "`muv clean --help` lacks `{needle}`: {text}");
    }
    let out = muv(["clean", "--dry-run"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        assert!(line.starts_with("would remove muv") || line.starts_with("kept muv"), "{line}");
    }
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
                let path = crate::common::scenario(scenario);
                let o =
                    muv_into([&["sim", path.to_str().unwrap(), "--controller", controller][..], extra].concat(), &out);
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

/// A broken run directory is the same error for `muv plot` and `muv report`
/// (exit 2, naming the file): a truncated report.json, an empty or truncated recording.
#[test]
fn broken_run_directories_are_usage_errors_for_plot_and_report() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    muv_into_ok(["sim", scenario("helix").to_str().unwrap(), "--set", "scenario.duration=1"], &dir);
    let d = dir.to_str().unwrap();
    let report = std::fs::read(dir.join("report.json")).unwrap();
    std::fs::write(dir.join("report.json"), &report[..report.len() / 2]).unwrap();
    refuses(&["plot", d], &["report.json"], None);
    refuses(&["report", d], &["report.json"], None);
    // A report of the old schema, with its flat bounds: refused with the schema named.
    let mut old: serde_json::Value = serde_json::from_slice(&report).unwrap();
    old["schema"] = "muv-report/1".into();
    old["bounds"] = serde_json::json!({ "a0": 0.1, "notes": [] });
    std::fs::write(dir.join("report.json"), old.to_string()).unwrap();
    refuses(&["report", d], &["schema muv-report/1", "reads muv-report/2", "docs/report.md"], None);
    std::fs::write(dir.join("report.json"), &report).unwrap();
    let states = std::fs::read(dir.join("states.bin")).unwrap();
    std::fs::write(dir.join("states.bin"), b"").unwrap();
    refuses(&["plot", d], &["states.bin", "not a muv recording"], None);
    std::fs::write(dir.join("states.bin"), &states[..states.len() - 100]).unwrap();
    refuses(&["plot", d], &["states.bin", "truncated"], None);
}

/// Link settings out of their domain are refused by both runtimes, with the field and
/// the reason, before anything runs.
#[test]
fn bad_links_are_refused_by_both_runtimes() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let helix = scenario("helix");
    let (h, o) = (helix.to_str().unwrap(), out.to_str().unwrap());
    for cmd in ["sim", "run"] {
        refuses(&[cmd, h, "--set", "links.loss_p=1.5", "--out", o], &["links.loss_p", "[0, 1]"], Some(&out));
        refuses(&[cmd, h, "--set", "links.loss=\"often\"", "--out", o], &["links.loss"], Some(&out));
        refuses(&[cmd, h, "--set", "broadcast.threshold_m=-1", "--out", o], &["broadcast.threshold_m"], Some(&out));
    }
    // `muv run` models the links (tests/processes/links.rs): it no longer refuses them.
}

/// A run whose links lost or delayed packets has them per edge in report.json, and
/// `muv report` prints their table; a sweep over a link key prints the link columns.
#[test]
fn lossy_links_are_reported_per_edge() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let helix = scenario("helix");
    let h = helix.to_str().unwrap();
    muv_into_ok(["sim", h, "--set", "scenario.duration=10", "--set", "links.latency_s=0.03"], &dir);
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    let links = report["links"].as_array().unwrap();
    assert_eq!(links.len(), 6, "one entry per directed edge of the helix");
    for l in links {
        // 1000 sent, the last 3 still under way; every state used was 3 samples old.
        assert_eq!(
            (l["sent"].as_u64(), l["delivered"].as_u64(), l["in_flight"].as_u64()),
            (Some(1000), Some(997), Some(3))
        );
        assert!((l["age_s"]["max"].as_f64().unwrap() - 0.03).abs() < 1e-12, "{l}");
    }
    let table = muv(["report", dir.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&table.stdout);
    assert!(text.contains("links (docs/model.md §10)") && text.contains("| 3 → 4 | 1000 | 997 |"), "{text}");
    let out = tmp.path().join("sweep");
    let grid = ["--grid", "links.latency_s=0,0.05", "--quiet", "--markdown", "--out", out.to_str().unwrap()];
    let sweep = muv([&["sweep", h, "--set", "scenario.duration=5"][..], &grid].concat());
    let md = String::from_utf8_lossy(&sweep.stdout);
    assert!(md.contains("state packets per edge") && md.contains("| 500 | 100.0 | 0.00 |"), "{md}");
}

/// What muv says is for its user: a table written as an array of tables (or the reverse) is
/// named in TOML's words, not serde's (`links[0]: invalid type: map, expected u64`); a user's
/// number is printed in its shortest form (`-1e308`, not 309 digits); `--parquet` into a file
/// names the path and what it must be; every command's help lists its exit codes (`muv run`
/// can end 3, diverged); the MCAP file gets the mode a plain create gives under the umask
/// (tempfile's 0600 before); Zenoh's errors carry no path of the build machine's cargo
/// registry and say `listen` for an address given to `--listen`.
#[test]
fn messages_speak_the_users_words() {
    let muv = |args: &[&str]| {
        let out = crate::common::muv(args);
        (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
    };
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let (r, h) = (run.to_str().unwrap(), scenario("helix"));
    let h = h.to_str().unwrap();
    // Tables and arrays of tables.
    rejects(
        |t| t.replace("[links]", "[[links]]") + "\n[[links]]\nlatency_s = 0.1\n",
        &[],
        &["links: is a table `[links]`, not an array of tables `[[links]]`"],
    );
    rejects(|t| t + "\n[[broadcast]]\npolicy = \"event\"\n", &[], &["broadcast: is a table `[broadcast]`"]);
    rejects(|t| format!("receiver = 3\n{t}"), &[], &["receiver: is a table `[receiver]`, not a value"]);
    rejects(
        |t| format!("thruster_fault = 2\n{t}"),
        &[],
        &["thruster_fault: is an array of tables `[[thruster_fault]]`"],
    );
    let (code, e) = muv(&["sim", h, "--set", "controller.mu1=[1,2]", "--out", r]);
    assert_eq!(code, Some(2));
    assert!(e.contains("an array, where a number belongs"), "{e}");
    // Numbers in their shortest form.
    for (set, expect) in [
        ("scenario.dt=-1e308", "-1e308 s"),
        ("links.latency_s=-1e308", "-1e308: must be ≥ 0"),
        ("controller.alpha1=1e300", "1e300: must lie in (0.5, 1)"),
        ("links.loss_p=1e200", "1e200: a probability"),
    ] {
        let (code, e) = muv(&["sim", h, "--set", set, "--quiet", "--out", r]);
        assert_eq!(code, Some(2), "{set}: {e}");
        assert!(e.contains(expect) && e.len() < 200, "{set}: expected `{expect}` in a short message: {e}");
    }
    for args in [&["--kill", "2@1e300"][..], &["--thruster-fault", "2:1@1e300=off"], &["--realtime", "1e-300"]] {
        let (code, e) = muv(&[&["run", h, "--quiet", "--out", r][..], args].concat());
        assert_eq!(code, Some(2), "{args:?}: {e}");
        assert!(e.contains("1e300") || e.contains("1e-300"), "{args:?}: {e}");
        assert!(e.len() < 300 && !e.contains("00000000000"), "{args:?}: {e}");
    }
    assert!(!run.exists());
    // Export: a file as --parquet DIR; the MCAP file's mode.
    assert_eq!(muv(&["sim", h, "--set", "scenario.duration=1", "--quiet", "--no-plot", "--out", r]).0, Some(0));
    let file = tmp.path().join("a-file");
    std::fs::write(&file, "x").unwrap();
    let (code, e) = muv(&["export", r, "--parquet", file.to_str().unwrap()]);
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains(file.to_str().unwrap()) && e.contains("must be a new or empty directory"), "{e}");
    let mode = |umask: u32, args: &[&str], path: &Path| {
        use std::os::unix::{fs::PermissionsExt, process::CommandExt};
        let mut cmd = Command::new(MUV);
        cmd.args(args);
        // SAFETY: umask(2) in the child before exec; it touches no memory.
        unsafe {
            cmd.pre_exec(move || {
                libc::umask(umask);
                Ok(())
            })
        };
        assert!(cmd.output().unwrap().status.success(), "{args:?}");
        std::fs::metadata(path).unwrap().permissions().mode() & 0o777
    };
    for umask in [0o022, 0o027] {
        let mcap = tmp.path().join(format!("run-{umask:o}.mcap"));
        let pq = tmp.path().join(format!("pq-{umask:o}"));
        let m = mode(umask, &["export", r, "--mcap", mcap.to_str().unwrap()], &mcap);
        let p = mode(umask, &["export", r, "--parquet", pq.to_str().unwrap()], &pq.join("states.parquet"));
        assert_eq!((m, p), (0o666 & !umask, 0o666 & !umask), "umask {umask:o}: mcap {m:o}, parquet {p:o}");
    }
    // Every command's help lists its exit codes.
    for (command, codes) in [
        ("run", &["0 ", "1 ", "2 ", "3 diverged", "130 interrupted"][..]),
        ("sim", &["0 ", "1 ", "2 ", "3 diverged", "130 interrupted"]),
        ("sweep", &["0 ", "1 ", "2 ", "130 interrupted"]),
        ("replay", &["0 ", "1 ", "2 ", "130 "]),
        ("plot", &["0 ", "1 ", "2 "]),
        ("export", &["0 ", "1 ", "2 "]),
        ("report", &["0 ", "1 ", "2 "]),
        ("gen", &["0 ", "1 ", "2 "]),
        ("bounds", &["0 ", "1 ", "2 "]),
        ("clean", &["0 ", "1 "]),
        ("agent", &["0 ", "1 ", "2 "]),
    ] {
        let out = crate::common::muv([command, "--help"]);
        let text = String::from_utf8_lossy(&out.stdout).replace('\n', " ");
        let listed = text.split("Exit codes:").nth(1).unwrap_or_else(|| panic!("muv {command} --help: no exit codes"));
        for code in codes {
            assert!(listed.contains(code), "muv {command} --help lacks exit code `{code}`: {listed}");
        }
    }
    // Zenoh: an address given to --listen cannot be "reached"; no build path in any message.
    #[cfg(feature = "hosts")]
    for (args, expect) in [
        (
            &["agent", "--name", "a", "--insecure", "--listen", "tcp/10.255.255.1:7447"][..],
            "cannot listen on tcp/10.255.255.1:7447",
        ),
        // Plain TCP off loopback is refused before Zenoh is asked.
        (&["agent", "--name", "a", "--listen", "tcp/10.255.255.1:7447"], "not a loopback address"),
        (&["agent", "--name", "a", "--listen", "tcp/localhost:x"], "cannot listen on tcp/localhost:x"),
        (&["agent", "--name", "a", "--listen", "nowhere"], "--listen nowhere:"),
        (&["run", h, "--connect", "bogus", "--place", "2@b", "--out", r], "--connect bogus:"),
    ] {
        let (code, e) = muv(args);
        assert_eq!(code, Some(2), "{args:?}: {e}");
        assert!(e.contains(expect), "{args:?}: expected `{expect}` in {e}");
        assert!(!e.contains(".rs:") && !e.contains(".cargo"), "{args:?}: a source location in {e}");
    }
}

/// The shared medium, the MAC and the encodings: every new key's bad value, in the file and by
/// `--set`.
#[test]
fn bad_values_of_the_shared_medium_the_mac_and_the_encoding() {
    let with =
        |tables: &'static str| move |s: String| s.replacen("[[follower]]", &format!("{tables}\n[[follower]]"), 1);
    let shared = "[links]\nmedium = \"shared\"\nbitrate_bps = 2400.0\n";
    rejects(with("[links]\nmedium = \"air\"\n"), &[], &["bad.toml", "links.medium", "unknown variant `air`"]);
    rejects(with("[links]\nmedium = \"shared\"\n"), &[], &["bad.toml", "links.bitrate_bps", "needs a bit rate"]);
    rejects(with("[mac]\nscheme = \"tdma\"\n"), &[], &["bad.toml", "mac.scheme", "links.medium = \"shared\""]);
    let cases: [(&'static str, &[&str]); 4] = [
        ("[mac]\nscheme = \"csma\"\n", &["mac.scheme", "unknown variant `csma`"]),
        ("[mac]\nguard_s = -0.5\n", &["mac.guard_s", "must be ≥ 0"]),
        ("[mac]\nscheme = \"aloha\"\np_transmit = 0.0\n", &["mac.p_transmit", "(0, 1]"]),
        (
            "[mac]\nscheme = \"tdma\"\norder = [0, 1, 2, 4]\n",
            &["mac.order", "vehicle 3 has no slot, yet a follower reads it"],
        ),
    ];
    for (mac, expect) in cases {
        let text: &'static str = Box::leak(format!("{shared}\n{mac}").into_boxed_str());
        rejects(with(text), &[], &[&["bad.toml"][..], expect].concat());
    }
    rejects(
        with("[broadcast]\nencoding = \"f16\"\n"),
        &[],
        &["bad.toml", "broadcast.encoding", "unknown variant `f16`"],
    );
    rejects(
        with("[broadcast]\nencoding = \"q16\"\nq16_angle_rad = 0.0\n"),
        &[],
        &["bad.toml", "broadcast.q16_angle_rad", "a range must be > 0"],
    );
    // By `--set`: the override is blamed.
    let sets = ["--set", "links.medium=\"shared\"", "--set", "links.bitrate_bps=2400", "--set", "mac.scheme=\"tdma\""];
    rejects(
        |s| s.replace("duration = 150.0", "duration = 15.0"),
        &[&sets[..], &["--set", "links.sound_speed_mps=1500"]].concat(),
        &["links.max_range_m", "largest propagation delay"],
    );
    rejects(
        |s| s.replace("duration = 150.0", "duration = 15.0"),
        &[&sets[..4], &["--set", "follower.2.neighbours.0.link.packet_bytes=16"]].concat(),
        &["--set", "follower[1].neighbours[0].link.packet_bytes", "only the loss keys"],
    );
}
