//! Thruster faults (issue 17): what off, stuck and scale do to the applied forces in the one-process
//! engine, wrapped angle errors, and bad thruster-fault input at the command line and in a file.

use std::path::Path;
use std::process::Command;

use muv::fleet::engine::Engine;
use muv::fleet::fault::{FaultPlan, ThrusterFault, ThrusterMode};
use muv::fleet::scenario::{Override, Scenario};
use muv::output::record::RunRecord;
use muv::paper::control::ControllerKind;

use crate::common::scenario;

const MUV: &str = env!("CARGO_BIN_EXE_muv");

fn helix(overrides: &[&str], faults: &[&str]) -> Scenario {
    let o: Vec<Override> = overrides.iter().map(|s| s.parse().unwrap()).collect();
    let mut s = Scenario::load(&scenario("helix"), &o).unwrap();
    let plan = FaultPlan { thrusters: faults.iter().map(|f| f.parse().unwrap()).collect(), ..Default::default() };
    plan.validate(&s).unwrap();
    plan.into_scenario(&mut s);
    s
}

fn simulate(s: &Scenario, plan: FaultPlan) -> RunRecord {
    let mut engine = Engine::new(s, ControllerKind::AfxdoEt).with_faults(plan);
    let mut rec = RunRecord::new(&s.follower_ids(), s.steps());
    engine.run(&mut rec, |_| {}).unwrap();
    rec
}

/// The applied force of `follower`'s thruster `t` (1…8) at sample `step`, and its clamped
/// command then (the command held from the follower's last event).
fn applied_and_command(s: &Scenario, rec: &RunRecord, follower: u32, t: usize, step: u64) -> (f64, f64) {
    let row = rec.thrusters.iter().find(|r| r.step == step && r.follower == follower).unwrap();
    let index = s.follower_ids().iter().position(|id| *id == follower).unwrap();
    let held = rec.followers[index].1.iter().rev().find(|x| x.step <= step && x.event).unwrap();
    let limit = s.vehicle.thrusters.limit;
    (row.applied[t - 1], held.thrust[t - 1].clamp(-limit, limit))
}

#[test]
fn the_flag_parses_and_prints_back() {
    let f: ThrusterFault = "2:3@40=scale:0.5,until:80".parse().unwrap();
    assert_eq!(
        f,
        ThrusterFault {
            follower: 2,
            thruster: 3,
            at_s: 40.0,
            mode: ThrusterMode::Scale,
            scale: Some(0.5),
            until_s: Some(80.0)
        }
    );
    assert_eq!(f.to_string(), "2:3@40=scale:0.5,until:80");
    assert!("2:3@40=broken".parse::<ThrusterFault>().unwrap_err().contains("unknown mode"));
}

/// off gives 0, stuck keeps the force of the fault's sample, scale gives X times the command,
/// each from its sample until its recovery; the other thrusters and followers are untouched.
#[test]
fn off_stuck_and_scale_do_what_they_say_to_the_applied_forces() {
    let s = helix(&["scenario.duration=20"], &["1:1@5=off,until:10", "2:5@5=stuck", "3:2@5=scale:0.25,until:15"]);
    let rec = simulate(&s, FaultPlan::default());
    let steps = s.steps();
    assert_eq!(rec.thrusters.len() as u64, steps * 4, "a row per follower and sample");
    let stuck = applied_and_command(&s, &rec, 2, 5, 500).1;
    for step in 0..steps {
        let (a, c) = applied_and_command(&s, &rec, 1, 1, step);
        assert_eq!(a, if (500..1000).contains(&step) { 0.0 } else { c }, "off at {step}");
        let (a, c) = applied_and_command(&s, &rec, 2, 5, step);
        assert_eq!(a, if step >= 500 { stuck } else { c }, "stuck at {step}");
        let (a, c) = applied_and_command(&s, &rec, 3, 2, step);
        assert_eq!(a, if (500..1500).contains(&step) { 0.25 * c } else { c }, "scale at {step}");
        let (a, c) = applied_and_command(&s, &rec, 4, 1, step);
        assert_eq!(a, c, "follower 4 has no fault");
    }
    // A run without thruster faults records no thrust (its files stay as they were).
    assert!(simulate(&helix(&["scenario.duration=1"], &[]), FaultPlan::default()).thrusters.is_empty());
}

/// The resolved scenario.toml of a run without thruster faults or the new controller fields
/// has none of them; with the flag, it holds the table.
#[test]
fn the_resolved_scenario_holds_thruster_faults_only_when_there_are_some() {
    let tmp = tempfile::tempdir().unwrap();
    for (flags, expected) in [(&[][..], false), (&["--thruster-fault", "1:1@0.5=off"][..], true)] {
        let out = tmp.path().join(format!("run-{expected}"));
        let st = Command::new(MUV)
            .args(["sim", "--quiet", "--no-plot", "--set", "scenario.duration=1", "--out"])
            .arg(&out)
            .arg(scenario("helix"))
            .args(flags)
            .status()
            .unwrap();
        assert!(st.success());
        let text = std::fs::read_to_string(out.join("scenario.toml")).unwrap();
        assert_eq!(text.contains("[[thruster_fault]]"), expected);
        assert!(!text.contains("wrap_angles") && !text.contains("fault_aware") && !text.contains("diagnosis_delay_s"));
        assert_eq!(out.join("thrusters.csv").exists(), expected);
        let report = crate::common::report(&out);
        let thruster = report["faults"].as_array().unwrap().iter().any(|f| f["kind"] == "thruster");
        assert_eq!(thruster, expected, "a `thruster` entry in report.json's faults");
    }
}

/// Bad thruster faults: exit 2 with the field and the reason, before anything runs.
#[test]
fn bad_thruster_faults_are_rejected_before_running() {
    let tmp = tempfile::tempdir().unwrap();
    let helix = scenario("helix");
    let cases: [(&str, &str); 7] = [
        ("2:9@30=off", "thruster: 9"),
        ("7:1@30=off", "follower: 7"),
        ("2:1@30=scale:-1", "scale: -1"),
        ("2:1@200=off", "not before the end of the run"),
        ("2:1@30=off,until:20", "until_s: 20 s: must be after at_s"),
        ("2:1@30=broken", "unknown mode"),
        ("2:1@30=off,until:200", "after the end of the run"),
    ];
    for command in ["sim", "run", "sweep"] {
        for (flag, reason) in cases {
            let out_dir = tmp.path().join("run");
            let mut cmd = Command::new(MUV);
            cmd.arg(command).arg(&helix).args(["--thruster-fault", flag, "--quiet", "--out"]).arg(&out_dir);
            if command == "sweep" {
                cmd.args(["--grid", "controller.mu1=10,20"]);
            }
            let out = cmd.output().unwrap();
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "muv {command} {flag}: {stderr}");
            assert!(stderr.contains(reason), "muv {command} {flag}: expected `{reason}` in {stderr}");
            assert!(!Path::new(&out_dir).exists(), "muv {command} {flag} left a run directory");
        }
    }
    // The same in a scenario file: the file, the table's field, the reason.
    let file = tmp.path().join("faulty.toml");
    let vehicle = helix.parent().unwrap().join("odin.toml");
    let text = std::fs::read_to_string(&helix)
        .unwrap()
        .replace("vehicle = \"odin.toml\"", &format!("vehicle = {:?}", vehicle.display().to_string()));
    std::fs::write(
        &file,
        format!("{text}\n[[thruster_fault]]\nfollower = 2\nthruster = 0\nat_s = 30.0\nmode = \"off\"\n"),
    )
    .unwrap();
    let out =
        Command::new(MUV).arg("sim").arg(&file).arg("--quiet").arg("--out").arg(tmp.path().join("r")).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("thruster_fault[0].thruster") && stderr.contains("1…8"), "{stderr}");
}

fn norm(v: &[f64; 6]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// With one thruster off at 30 s, a fault-aware fleet (told after 1 s) ends in formation:
/// every final ‖η̃‖ < 0.01; the paper's unaware allocation is measured and quoted.
#[test]
fn fault_aware_allocation_keeps_the_formation_with_one_thruster_off() {
    let finals = |aware: bool| -> Vec<f64> {
        let flag = format!("controller.fault_aware={aware}");
        let s = helix(&[&flag, "controller.diagnosis_delay_s=1"], &["2:1@30=off"]);
        let rec = simulate(&s, FaultPlan::default());
        rec.followers.iter().map(|(_, f)| norm(&f.last().unwrap().eta_tilde)).collect()
    };
    let (aware, unaware) = (finals(true), finals(false));
    eprintln!("final ‖η̃‖ with thruster 2:1 off at 30 s: aware {aware:?}, unaware {unaware:?}");
    assert!(aware.iter().all(|e| *e < 0.01), "aware: {aware:?}");
}

/// Wrapped angles: the attitude of each neighbour term lies in (−π, π], so a follower restarted
/// after 30 s dead never sees more than h·π of attitude error in η̃.
#[test]
fn wrapped_angle_terms_never_exceed_pi() {
    use muv::paper::control::wrap_angle;
    use std::f64::consts::PI;
    for x in [-7.0 * PI, -PI, -3.0, 0.0, 3.0, PI, 3.5 * PI, 1e6] {
        let w = wrap_angle(x);
        assert!(w > -PI && w <= PI, "{x} → {w}");
        assert!(((x - w) / (2.0 * PI)).fract().abs() < 1e-6 || ((x - w) / (2.0 * PI)).fract().abs() > 1.0 - 1e-6);
    }
    let plan = FaultPlan {
        kills: vec!["2@30".parse().unwrap()],
        restarts: vec!["2@60".parse().unwrap()],
        ..Default::default()
    };
    for wrap in [false, true] {
        let s = helix(&[&format!("controller.wrap_angles={wrap}")], &[]);
        let rec = simulate(&s, plan.clone());
        let worst = rec.followers[1]
            .1
            .iter()
            .map(|x| x.eta_tilde[3..].iter().fold(0.0f64, |m, a| m.max(a.abs())))
            .fold(0.0, f64::max);
        let last = norm(&rec.followers[1].1.last().unwrap().eta_tilde);
        eprintln!(
            "restart 2@60 after 2@30, wrap_angles = {wrap}: largest attitude term of η̃ {worst:.3} rad, final ‖η̃‖ {last:.4}"
        );
        if wrap {
            assert!(worst <= 2.0 * PI, "two neighbours, each within π: {worst}");
        }
    }
}
