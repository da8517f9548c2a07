//! Thruster faults: what off, stuck and scale do to the applied forces in the one-process
//! engine, wrapped angle errors, and bad thruster-fault input at the command line and in a file.

use std::ffi::OsStr;
use std::path::Path;

use muv::fleet::engine::Engine;
use muv::fleet::fault::{FaultPlan, ThrusterFault, ThrusterMode};
use muv::fleet::scenario::{Override, Scenario};
use muv::output::record::RunRecord;
use muv::paper::control::ControllerKind;

use crate::common::{muv, muv_ok, scenario};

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
        let helix = scenario("helix");
        let args = ["sim", "--quiet", "--no-plot", "--set", "scenario.duration=1", "--out", out.to_str().unwrap()];
        muv_ok([&args[..], &[helix.to_str().unwrap()], flags].concat());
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
    let h = helix.to_str().unwrap();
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
            let grid: &[&str] = if command == "sweep" { &["--grid", "controller.mu1=10,20"] } else { &[] };
            let out =
                muv([&[command, h, "--thruster-fault", flag, "--quiet", "--out", out_dir.to_str().unwrap()], grid]
                    .concat());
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
    let out = muv([
        OsStr::new("sim"),
        file.as_os_str(),
        "--quiet".as_ref(),
        "--out".as_ref(),
        tmp.path().join("r").as_os_str(),
    ]);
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

/// Wrapped angles: F2 of the helix, restarted at 60 s after 30 s dead, never has a
/// neighbour term η_2 − η_j − Δη_2j with an attitude component beyond π (each term rebuilt from
/// the recorded states with the library's eq. 25 for that edge alone, and their sum checked
/// bit for bit against the η̃ F2 recorded); unwrapped, the terms carry the turns it made while
/// dead. Measured: the largest attitude component of a term after the restart is 13.242 rad
/// unwrapped (two turns of yaw) and 1.132 rad wrapped; F2 settles 36.48 s after the restart
/// unwrapped, 33.35 s wrapped (the table of docs/results.md); the rest of the return is the
/// velocity loop's (docs/results.md, "How fast a restarted follower returns").
#[test]
fn wrapped_neighbour_terms_stay_within_pi_after_a_restart_and_settling_is_quoted() {
    use muv::paper::control::{NeighbourState, consensus, wrap_angle};
    use muv::paper::math::Vector6;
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
    let mut measured = Vec::new();
    for wrap in [false, true] {
        let s = helix(&[&format!("controller.wrap_angles={wrap}")], &[]);
        let rec = simulate(&s, plan.clone());
        let spec = s.follower(2).unwrap();
        let edges = s.edges(spec);
        let per_sample = s.file.followers.len() + 1;
        let slot = |id: u32| if id == 0 { 0 } else { s.follower_ids().iter().position(|x| *x == id).unwrap() + 1 };
        let mut worst = 0.0f64;
        for sample in rec.followers[1].1.iter().filter(|x| x.step >= 6000) {
            let states = &rec.states[sample.step as usize * per_sample..][..per_sample];
            let eta = Vector6::from(states[2].eta);
            let mut sum = Vector6::zeros();
            for edge in &edges {
                let j = &states[slot(edge.neighbour)];
                let nb = NeighbourState { eta: j.eta.into(), eta_dot: j.eta_dot.into(), alive: j.alive };
                let term = consensus(&eta, std::slice::from_ref(edge), &[nb], wrap).unwrap().eta_tilde;
                worst = term.iter().skip(3).fold(worst, |m, a| m.max(a.abs()));
                if wrap {
                    assert!(term.iter().skip(3).all(|a| *a > -PI && *a <= PI), "t = {}: {term:?}", sample.step);
                }
                sum += term;
            }
            let recorded = Vector6::from(sample.eta_tilde);
            assert!(sum.iter().zip(recorded.iter()).all(|(a, b)| a.to_bits() == b.to_bits()), "η̃ rebuilt");
        }
        let info = muv::sim::run_info(
            &s,
            ControllerKind::AfxdoEt,
            &muv::output::report::follower_counts(&rec),
            s.steps(),
            &plan,
            0.0,
        );
        let report = muv::output::report::build(&info, &rec);
        let settling = report.followers[1].after_restart.as_ref().unwrap().settling_after_s.unwrap();
        eprintln!(
            "restart 2@60 after 2@30, wrap_angles = {wrap}: largest attitude component of a neighbour term \
             after the restart {worst:.3} rad, settles {settling:.2} s after the restart"
        );
        measured.push((worst, settling));
    }
    let [(raw, unwrapped), (within, wrapped)] = measured[..] else { unreachable!() };
    assert!(within <= PI && (within - 1.132).abs() < 0.01, "wrapped: {within} rad (measured 1.132)");
    assert!((raw - 13.242).abs() < 0.01, "unwrapped, F2 comes back with its turns: {raw} rad (measured 13.242)");
    assert!((36.3..36.7).contains(&unwrapped), "unwrapped settling {unwrapped} s (measured 36.48 s)");
    assert!((33.2..33.5).contains(&wrapped), "wrapped settling {wrapped} s (measured 33.35 s)");
}

/// The rows of a CSV file of a run directory as numbers (empty cells as NaN).
fn csv_rows(dir: &Path, file: &str) -> Vec<Vec<f64>> {
    std::fs::read_to_string(dir.join(file))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|x| x.parse().unwrap_or(f64::NAN)).collect())
        .collect()
}

/// report.json's numbers after each thruster fault, recomputed from the CSV files of a short
/// run: the saturated samples (a command beyond ±150 N) and the largest applied force (from
/// thrusters.csv) from the fault's sample on, RMS ‖η̃‖ and settling after it; whether the
/// thrusters left span six degrees of freedom, and how the follower then allocates (one
/// horizontal thruster off: the other three still give X, Y, N: weighted; two off: least
/// squares); a restart's numbers likewise; a run without thruster faults has none of the keys.
#[test]
fn the_report_gives_saturation_and_largest_thrust_after_each_thruster_fault() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let helix = scenario("helix");
    muv_ok(
        [
            &["sim", "--quiet", "--no-plot", "--set", "scenario.duration=12", "--set", "controller.fault_aware=true"][..],
            &["--thruster-fault", "1:1@4=off", "--thruster-fault", "3:1@5=off", "--thruster-fault", "3:2@5=stuck"],
            &["--kill", "4@2", "--restart", "4@6", "--out", out.to_str().unwrap(), helix.to_str().unwrap()],
        ]
        .concat(),
    );
    let r = crate::common::report(&out);
    let thrusters = csv_rows(&out, "thrusters.csv");
    let after = |f: &serde_json::Value, id: u32, from: f64| {
        let rows: Vec<Vec<f64>> =
            csv_rows(&out, &format!("follower-{id}.csv")).into_iter().filter(|v| v[0] >= from - 1e-9).collect();
        let thrust = |v: &Vec<f64>| v[32..40].to_vec();
        let saturated = rows.iter().filter(|v| thrust(v).iter().any(|x| x.abs() > 150.0)).count() as u64;
        assert_eq!(f["saturated_steps"], saturated, "F{id}: saturated samples after {from} s");
        let e = |v: &Vec<f64>| v[1..7].iter().map(|x| x * x).sum::<f64>().sqrt();
        let rms = (rows.iter().map(|v| e(v).powi(2)).sum::<f64>() / rows.len() as f64).sqrt();
        let reported = f["rms_formation_error_after"].as_f64().unwrap();
        assert!((reported - rms).abs() <= 1e-12 * rms.max(1.0), "F{id}: RMS after {from} s {reported} vs {rms}");
        let last_out = rows.iter().rposition(|v| e(v) >= 0.1);
        let settling = match last_out {
            None => Some(0.0),
            Some(i) if i + 1 < rows.len() => Some(rows[i + 1][0] - from),
            Some(_) => None,
        };
        match (f["settling_after_s"].as_f64(), settling) {
            (Some(a), Some(b)) => assert!((a - b).abs() < 1e-9, "F{id}: settling {a} vs {b}"),
            (a, b) => assert_eq!(a, b, "F{id}: settling"),
        }
        let max = thrusters
            .iter()
            .filter(|v| v[1] == id as f64 && v[0] >= from - 1e-9)
            .flat_map(|v| v[2..10].to_vec())
            .fold(0.0f64, |m, x| m.max(x.abs()));
        assert_eq!(f["max_applied_thrust_n"].as_f64().unwrap(), max, "F{id}: largest applied force");
    };
    let f1 = &r["followers"][0]["thruster_faults"];
    assert_eq!(f1.as_array().unwrap().len(), 1);
    assert_eq!((f1[0]["at_s"].as_f64(), f1[0]["spans_6dof"].as_bool()), (Some(4.0), Some(true)));
    assert_eq!(f1[0]["allocation"], "weighted");
    after(&f1[0], 1, 4.0);
    let f3 = &r["followers"][2]["thruster_faults"];
    assert_eq!(f3.as_array().unwrap().len(), 2);
    for f in f3.as_array().unwrap() {
        assert_eq!((f["spans_6dof"].as_bool(), f["allocation"].as_str()), (Some(false), Some("least-squares")));
        after(f, 3, 5.0);
    }
    // Measured: F1 (one horizontal thruster off at 4 s, re-allocated) never saturates again and
    // its largest force is 31.4 N; F3 (two off at 5 s, least squares) saturates on 676 of the
    // 700 samples after, at 150 N; F4, restarted at 6 s after 4 s dead, on all 600.
    assert_eq!(f1[0]["saturated_steps"], 0);
    assert_eq!(f3[0]["saturated_steps"], 676);
    assert_eq!(r["followers"][3]["after_restart"]["saturated_steps"], 600);
    assert!(r["followers"][1].get("thruster_faults").is_none(), "F2 had no thruster fault");
    after(&r["followers"][3]["after_restart"], 4, 6.0);
    // Without thruster faults nor restarts, no new key.
    let plain = tmp.path().join("plain");
    muv_ok([
        "sim",
        "--quiet",
        "--no-plot",
        "--set",
        "scenario.duration=2",
        "--out",
        plain.to_str().unwrap(),
        helix.to_str().unwrap(),
    ]);
    let text = std::fs::read_to_string(plain.join("report.json")).unwrap();
    assert!(!text.contains("thruster_faults") && !text.contains("after_restart"));
}
