//! A role's process started on a configuration it cannot run (by hand, or by another muv): it
//! fails at once, before it opens anything, naming the file and what is wrong with it.

use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Command, Output};

use crate::common::MUV;

/// The role `name` (its argv[0], as `muv run` starts it) on the configuration `config`,
/// outside any run.
fn role(name: &str, config: Option<&Path>) -> Output {
    let mut cmd = Command::new(MUV);
    cmd.arg0(name).env_remove("MUV_RUN");
    if let Some(path) = config {
        cmd.arg("--config").arg(path);
    }
    cmd.output().expect("start muv")
}

fn refused(out: &Output, says: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains(says), "expected `{says}` in {stderr}");
}

#[test]
fn a_role_on_a_missing_or_foreign_configuration_fails_naming_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let config = |name: &str, text: &str| {
        let path = tmp.path().join(name);
        std::fs::write(&path, text).unwrap();
        path
    };
    let missing = tmp.path().join("roles/physics.json");
    let says = format!("muv-physics: {}: cannot read this configuration of muv-physics: ", missing.display());
    refused(&role("muv-physics", Some(&missing)), &says);

    // The monitor's configuration handed to a follower process, as argv[0] and as the subcommand.
    let monitor = config("monitor.json", r#"{ "dir": "run", "live": false }"#);
    let subcommand = Command::new(MUV).arg("follower").arg("--config").arg(&monitor).env_remove("MUV_RUN").output();
    for out in [role("muv-follower", Some(&monitor)), subcommand.unwrap()] {
        refused(&out, &format!("{}: not a configuration of muv-follower: ", monitor.display()));
        refused(&out, "unknown field `live`");
    }
    let toml = config("monitor.toml", "dir = \"run\"\nlive = false\n");
    refused(&role("muv-monitor", Some(&toml)), "not a configuration of muv-monitor");
    let wakeup = r#"{ "mechanism": "futex", "spin": { "secs": 0, "nanos": 0 }, "rt_priority": null }"#;
    let pack = r#"{ "dir": "run", "ids": [], "controller": "afxdo-et", "restart_at": null, "wakeup": W }"#;
    let no_follower = config("follower.json", &pack.replace('W', wakeup));
    refused(&role("muv-follower", Some(&no_follower)), "not a configuration of muv-follower: it names no follower");
    // No configuration at all: a usage error of the command line.
    refused(&role("muv-physics", None), "--config");
}
