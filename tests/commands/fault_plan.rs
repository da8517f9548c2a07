//! The fault plan (src/fleet/fault.rs) and faults in the one-process engine: parsing, validation,
//! what a kill and a restart do to the record, and bad fault flags at the command line.
//! (Faults of real processes are in tests/processes/process_faults.rs.)

use std::path::Path;

use muv::fleet::engine::Engine;
use muv::fleet::fault::DeathPolicy;
use muv::fleet::fault::{FaultAction, FaultAt, FaultError, FaultPlan};
use muv::fleet::scenario::{Override, Scenario};
use muv::output::record::RunRecord;
use muv::paper::control::ControllerKind;

use crate::common::{muv, scenario};

fn at(s: &str) -> FaultAt {
    s.parse().unwrap()
}

fn plan(kills: &[&str], restarts: &[&str]) -> FaultPlan {
    FaultPlan {
        kills: kills.iter().map(|s| at(s)).collect(),
        restarts: restarts.iter().map(|s| at(s)).collect(),
        on_death: DeathPolicy::Zero,
        thrusters: Vec::new(),
    }
}

fn helix(overrides: &[&str]) -> Scenario {
    let o: Vec<Override> = overrides.iter().map(|s| s.parse().unwrap()).collect();
    Scenario::load(&scenario("helix"), &o).unwrap()
}

fn simulate(s: &Scenario, faults: FaultPlan) -> RunRecord {
    let mut engine = Engine::new(s, ControllerKind::AfxdoEt).with_faults(faults);
    let mut rec = RunRecord::new(&s.follower_ids(), s.steps());
    engine.run(&mut rec, |_| {}).unwrap();
    rec.derive_events();
    rec
}

fn norm(v: &[f64; 6]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// Seconds after `from` until ‖η̃‖ stays under 0.1 (the report's settling rule).
fn settles_after(samples: &[muv::paper::control::FollowerSample], from: u64, dt: f64) -> f64 {
    let last_high = samples.iter().filter(|s| s.step >= from && norm(&s.eta_tilde) >= 0.1).map(|s| s.step).max();
    last_high.map_or(0.0, |k| (k + 1 - from) as f64 * dt)
}

#[test]
fn fault_times_parse_and_round_to_the_nearest_sample() {
    assert_eq!(at("2@40"), FaultAt { id: 2, t: 40.0 });
    assert_eq!(at(" 3 @ 0.125 ").step(0.01), 13);
    assert_eq!(at("1@29.996").step(0.01), 3000);
    for bad in ["2", "x@40", "2@soon", "2@-1", "2@inf", "2@NaN"] {
        assert!(bad.parse::<FaultAt>().is_err(), "{bad} was accepted");
    }
}

proptest::proptest! {
    /// A fault time prints back to itself: `muv sim` keeps its plan in sim.json as these texts,
    /// and the report a killed run gets from them must place every fault at its sample.
    #[test]
    fn fault_times_print_back_to_themselves(id in 1u32..100_000, t in 0.0f64..1e7) {
        let f = FaultAt { id, t };
        let back: FaultAt = f.to_string().parse().unwrap();
        proptest::prop_assert_eq!(back, f);
        proptest::prop_assert_eq!(back.step(0.01), f.step(0.01));
    }
}

#[test]
fn a_plan_alternates_kill_and_restart_per_follower() {
    let s = helix(&[]);
    assert_eq!(plan(&["2@30", "2@80", "4@10"], &["2@60", "2@90"]).validate(&s), Ok(()));
    let err = |p: FaultPlan| p.validate(&s).unwrap_err();
    let says = |p: FaultPlan, text: &str| {
        let e = err(p).to_string();
        assert!(e.contains(text), "{e:?} does not say {text:?}");
    };
    says(plan(&[], &["2@60"]), "no --kill before it");
    says(plan(&["2@30"], &["2@20"]), "no --kill before it");
    says(plan(&["2@30", "2@40"], &[]), "already dead");
    says(plan(&["2@30"], &["2@30.001"]), "same sample");
    says(plan(&["7@30"], &[]), "no follower 7");
    says(plan(&["2@150"], &[]), "end of the run");
    // The error is typed: the variant says which rule, the message which flag.
    assert!(matches!(err(plan(&[], &["2@60"])), FaultError::NotDead { at } if at.id == 2));
    assert!(matches!(err(plan(&["2@30", "2@40"], &[])), FaultError::AlreadyDead { killed, .. } if killed.t == 30.0));
    assert!(matches!(err(plan(&["2@30"], &["2@30.001"])), FaultError::SameSample { .. }));
    assert!(matches!(
        err(plan(&["7@30"], &[])),
        FaultError::NoSuchFollower { action: FaultAction::Kill, at: FaultAt { id: 7, .. } }
    ));
    assert_eq!(err(plan(&["2@150"], &[])).to_string(), "--kill 2@150: not before the end of the run (150 s)");
}

#[test]
fn a_kill_stops_the_follower_and_leaves_the_others_untouched() {
    let s = Scenario::load(&scenario("dubins"), &["scenario.duration=60".parse().unwrap()]).unwrap();
    let clean = simulate(&s, FaultPlan::default());
    let faulty = simulate(&s, plan(&["1@40"], &[]));
    let (_, f1) = &faulty.followers[0];
    assert_eq!(f1.len(), 4000, "F1 runs the samples before its kill only");
    // The sample of the kill still shows F1 alive (the physics learns of it during that
    // sample), the next one shows it dead.
    let alive = |k: usize| faulty.states[k * 5 + 1].alive;
    assert!(alive(3999) && alive(4000) && !alive(4001));
    // F3 reads only the leader: nothing of it changes. F2 and F4 had F1 as a neighbour.
    assert_eq!(faulty.followers[2], clean.followers[2]);
    assert_eq!(faulty.followers[1].1[..4000], clean.followers[1].1[..4000]);
    assert_ne!(faulty.followers[1].1[4000..], clean.followers[1].1[4000..]);
}

#[test]
fn a_restart_starts_a_fresh_controller_at_exactly_its_sample() {
    let s = helix(&[]);
    let clean = simulate(&s, FaultPlan::default());
    let rec = simulate(&s, plan(&["2@30"], &["2@60"]));
    let (_, f2) = &rec.followers[1];
    assert!(!f2.iter().any(|x| (3000..6000).contains(&x.step)), "samples while dead");
    let first = f2.iter().find(|x| x.step >= 6000).unwrap();
    assert_eq!(first.step, 6000);
    assert!(first.event && first.seq == 1, "a new controller's first command is event 1");
    assert_eq!(first.gamma_hat, 0.0, "the observer starts afresh");
    // F2 is nobody's neighbour in the helix: the others fly exactly as without the fault.
    for i in [0, 2, 3] {
        assert_eq!(rec.followers[i], clean.followers[i]);
    }
    // The report does not take the dead time for an inter-event interval, and knows the fault.
    let info = muv::sim::run_info(
        &s,
        ControllerKind::AfxdoEt,
        &muv::output::report::follower_counts(&rec),
        s.steps(),
        &plan(&["2@30"], &["2@60"]),
        1.0,
    );
    let report = muv::output::report::build(&info, &rec);
    let r2 = &report.followers[1];
    assert!(r2.inter_event_s.max.unwrap() < 2.0, "max interval {:?}", r2.inter_event_s.max);
    assert_eq!((r2.died_at_s, r2.restarted_at_s, r2.alive_at_end), (Some(30.0), Some(60.0), true));
    assert_eq!(r2.steps_run, 12000);
    assert_eq!(report.steps, 15000);
}

/// Is ‖η̃₂‖ < 0.1 within 30 s of `--restart 2@60`? Not at the paper's gains. Dead for 30 s, F2
/// drifts ≈ 10 m from its slot and turns two full turns; what then limits the return is the
/// velocity loop, whose error decays with a time constant of about M/(K12 + K22) ≈ 9 s at the
/// paper's gains, so the fault-free start from a 2.6 m offset already takes 29.7 s. The return is
/// as fast as the gains allow: with the paper's gains it takes ≈ 36.5 s, with K12 = K22 = 15 it is
/// under 30 s (scripts/restart-settling.sh makes the runs of the table in docs/results.md).
#[test]
fn a_restarted_follower_settles_as_fast_as_its_velocity_gains_allow() {
    let faults = plan(&["2@30"], &["2@60"]);
    let paper = helix(&[]);
    let rec = simulate(&paper, faults.clone());
    let after = settles_after(&rec.followers[1].1, 6000, paper.dt());
    assert!((33.0..40.0).contains(&after), "paper gains: settled {after} s after the restart");
    let stiff = helix(&["controller.k12=15", "controller.k22=15"]);
    let rec = simulate(&stiff, faults);
    let after = settles_after(&rec.followers[1].1, 6000, stiff.dt());
    assert!(after < 30.0, "K12 = K22 = 15: settled {after} s after the restart");
    assert!(norm(&rec.followers[1].1.last().unwrap().eta_tilde) < 0.01);
}

/// `muv sim`, `muv run` and `muv sweep` reject a bad plan before anything runs: exit 2, the
/// flag and the reason, no run directory.
#[test]
fn bad_fault_flags_are_rejected_before_running() {
    let tmp = tempfile::tempdir().unwrap();
    let helix = scenario("helix");
    let h = helix.to_str().unwrap();
    let cases: [(&[&str], &str); 5] = [
        (&["--restart", "2@60"], "no --kill before it"),
        (&["--kill", "2@30", "--kill", "2@40"], "already dead"),
        (&["--kill", "9@30"], "no follower 9"),
        (&["--kill", "2@200"], "end of the run"),
        (&["--kill", "2@later"], "is not a time"),
    ];
    for command in ["sim", "run", "sweep"] {
        for (flags, reason) in cases {
            let out_dir = tmp.path().join("run");
            let grid: &[&str] = if command == "sweep" { &["--grid", "controller.mu1=10,20"] } else { &[] };
            let out = muv([&[command, h][..], flags, &["--quiet", "--out", out_dir.to_str().unwrap()], grid].concat());
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "muv {command} {flags:?}: {stderr}");
            assert!(stderr.contains(reason), "muv {command} {flags:?}: expected `{reason}` in {stderr}");
            assert!(!Path::new(&out_dir).exists(), "muv {command} {flags:?} left a run directory");
        }
    }
}

/// The helix in one process with follower `id` stalled over samples `from..to` (it runs none of
/// them; its thrusters hold the last command, as the physics holds it for a stopped process),
/// then going on at `to` with [`muv::paper::control::Follower::resume`] or, with `resume` false, as
/// if one sample had passed (what a follower process did before). Returns its samples.
fn stalled(s: &Scenario, id: u32, from: u64, to: u64, resume: bool) -> Vec<muv::paper::control::FollowerSample> {
    use muv::paper::math::Vector6;
    let mut e = Engine::new(s, ControllerKind::AfxdoEt);
    let slots = muv::fleet::scenario::neighbour_slots(s);
    let (mut states, mut out) = (Vec::new(), Vec::new());
    let mut nu_before = Vector6::zeros();
    for k in 0..e.params.steps {
        e.plant.states(&e.params, k, &mut states).unwrap();
        for (i, f) in e.followers.iter_mut().enumerate() {
            if f.id == id && (from..to).contains(&k) {
                continue;
            }
            let own = &states[1 + i];
            let nu = Vector6::from(own.nu);
            if f.id == id && k == to && resume {
                f.resume(&e.params.control, &nu_before, &nu);
            }
            let neighbours: Vec<_> = slots[i].iter().map(|j| states[*j].as_neighbour()).collect();
            let sample = f.step(&e.params.control, k, &own.eta.into(), &nu, &neighbours).unwrap();
            if sample.event {
                e.plant.command(i, &sample.thrust);
            }
            if f.id == id {
                nu_before = nu;
                out.push(sample);
            }
        }
        e.plant.advance(&e.params, k).unwrap();
    }
    out
}

fn savings(samples: &[muv::paper::control::FollowerSample]) -> f64 {
    100.0 * (1.0 - samples.iter().filter(|x| x.event).count() as f64 / samples.len() as f64)
}

/// A follower that missed 2 s of samples (its process SIGSTOPped in a real-time
/// run) went on as if one sample had passed: the whole momentum change of the gap became the
/// observer's error, γ̂ wound up from ≈ 12 to hundreds and the follower transmitted on almost
/// every sample to the end. Resumed from the current state, it keeps γ̂ and its savings.
#[test]
fn a_follower_that_missed_samples_resumes_without_windup() {
    let s = helix(&["scenario.duration=30"]);
    let clean = simulate(&s, FaultPlan::default());
    let clean_f2 = &clean.followers[1].1;
    let (from, to) = (800, 1000);
    let before = clean_f2[..from as usize].iter().map(|x| x.gamma_hat).fold(0.0, f64::max);
    let wound = stalled(&s, 2, from, to, false);
    let resumed = stalled(&s, 2, from, to, true);
    let after = |v: &[muv::paper::control::FollowerSample]| {
        v.iter().filter(|x| x.step >= to).map(|x| x.gamma_hat).fold(0.0, f64::max)
    };
    eprintln!(
        "savings: fault-free {:.1} %, stalled {:.1} %, resumed {:.1} %; max γ̂ before {before:.1}, after: stalled {:.1}, resumed {:.1}",
        savings(clean_f2),
        savings(&wound),
        savings(&resumed),
        after(&wound),
        after(&resumed)
    );
    assert!(after(&wound) > 3.0 * before, "the old way winds up (the reproducer of the issue)");
    assert!(after(&resumed) < 1.5 * before, "γ̂ after the stall: {} (before: {before})", after(&resumed));
    assert!((savings(clean_f2) - savings(&resumed)).abs() < 10.0);
    assert!(savings(clean_f2) - savings(&wound) > 20.0);
    assert_eq!(resumed.len(), clean_f2.len() - (to - from) as usize);
    // Its sequence numbers go on (the same process): no new first command.
    assert!(resumed.iter().filter(|x| x.seq == 1 && x.event).count() == 1);
}

/// A planned fault either happens or is refused, and a window of nothing is an error: a time
/// before the end that rounds to no sample run (4.999 s of a 5 s run at dt = 0.01 s is sample
/// 500; the last is 499, t = 4.99 s), a recovery on the fault's own sample or after the last one,
/// two faults of one thruster at once (flags, a file, or one of each), a doubled `until:`, and a
/// `muv replay --from/--to` window that is empty or holds no sample are each exit 2, saying why,
/// with nothing written.
#[test]
fn a_fault_or_a_window_that_would_do_nothing_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let helix = scenario("helix");
    let muv = |args: &[&str]| {
        let out = crate::common::muv(args);
        (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
    };
    let out_dir = tmp.path().join("run");
    let out = out_dir.to_str().unwrap();
    let h = helix.to_str().unwrap();
    let last = "after the run's last sample (k = 499, t = 4.99 s)";
    let cases: &[(&[&str], &str)] = &[
        (&["--kill", "2@4.999"], "--kill 2@4.999: 4.999 s is sample 500"),
        (&["--kill", "2@1", "--restart", "2@4.996"], "--restart 2@4.996: 4.996 s is sample 500"),
        (&["--thruster-fault", "2:1@4.999=off"], "at_s: 4.999 s is sample 500"),
        (&["--thruster-fault", "2:1@1=off,until:1.004"], "the fault would last no sample"),
        (&["--thruster-fault", "2:1@1=off,until:5"], "until_s: 5 s is sample 500"),
        (&["--thruster-fault", "2:1@1=off", "--thruster-fault", "2:1@1=stuck"], "may not overlap"),
        (&["--thruster-fault", "2:1@1=off,until:3", "--thruster-fault", "2:1@2.5=scale:0.5"], "may not overlap"),
        (&["--thruster-fault", "2:1@1=off,until:2,until:3"], "until is given twice"),
    ];
    for command in ["sim", "run"] {
        for (flags, reason) in cases {
            let mut args = vec![command, h, "--set", "scenario.duration=5", "--quiet", "--no-plot", "--out", out];
            args.extend_from_slice(flags);
            let (code, stderr) = muv(&args);
            assert_eq!(code, Some(2), "muv {command} {flags:?}: {stderr}");
            assert!(stderr.contains(reason), "muv {command} {flags:?}: expected `{reason}` in {stderr}");
            if reason.contains("sample 500") && !reason.contains("until") {
                assert!(stderr.contains(last), "muv {command} {flags:?}: the last sample is not named: {stderr}");
            }
            assert!(!out_dir.exists(), "muv {command} {flags:?} left a run directory");
        }
    }
    // Two faults of one thruster in a file, and a file's with a flag's.
    let vehicle = helix.parent().unwrap().join("odin.toml");
    let text = std::fs::read_to_string(&helix)
        .unwrap()
        .replace("vehicle = \"odin.toml\"", &format!("vehicle = {:?}", vehicle.display().to_string()));
    let fault = |at: f64, mode: &str| {
        format!("\n[[thruster_fault]]\nfollower = 2\nthruster = 3\nat_s = {at:?}\nmode = \"{mode}\"\n")
    };
    let file = tmp.path().join("doubled.toml");
    std::fs::write(&file, format!("{text}{}{}", fault(1.0, "off"), fault(1.0, "stuck"))).unwrap();
    let (code, stderr) = muv(&["sim", file.to_str().unwrap(), "--quiet", "--out", out]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("thruster_fault[1].at_s") && stderr.contains("thruster_fault[0]"), "{stderr}");
    let file = tmp.path().join("one.toml");
    std::fs::write(&file, format!("{text}{}", fault(1.0, "off"))).unwrap();
    let (code, stderr) =
        muv(&["sim", file.to_str().unwrap(), "--thruster-fault", "2:3@20=stuck", "--quiet", "--out", out]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("the scenario's thruster_fault[0]") && stderr.contains("may not overlap"), "{stderr}");
    assert!(!out_dir.exists());

    // The same samples in range run: the last sample (4.99 s) is a fault's to take.
    let (code, stderr) = muv(&[
        "sim",
        h,
        "--set",
        "scenario.duration=5",
        "--quiet",
        "--no-plot",
        "--out",
        out,
        "--kill",
        "2@4.99",
        "--thruster-fault",
        "3:1@4.994=off",
    ]);
    assert_eq!(code, Some(0), "{stderr}");
    let report = crate::common::report(&out_dir);
    let kinds: Vec<&str> = report["faults"].as_array().unwrap().iter().map(|f| f["kind"].as_str().unwrap()).collect();
    assert!(kinds.contains(&"kill") && kinds.contains(&"thruster"), "faults reported: {kinds:?}");

    // An empty comparison window is an error, not "0 samples replayed, identical".
    for (window, reason) in [
        (&["--from", "5", "--to", "1"][..], "an empty window"),
        (&["--from", "4.996", "--to", "4.999"][..], "no sample in this window: it ran samples 0…499"),
        (&["--from", "9"][..], "no sample in this window"),
        (&["--to=-1"][..], "a finite number ≥ 0"),
        (&["--from", "NaN"][..], "a finite number ≥ 0"),
    ] {
        let mut args = vec!["replay", out, "--follower", "3", "--check"];
        args.extend_from_slice(window);
        let (code, stderr) = muv(&args);
        assert_eq!(code, Some(2), "muv replay {window:?}: {stderr}");
        assert!(stderr.contains(reason), "muv replay {window:?}: expected `{reason}` in {stderr}");
    }
    // Follower 2, killed at its last sample, ran 0…498: a window of its death alone is empty.
    let (code, stderr) = muv(&["replay", out, "--follower", "2", "--from", "4.99", "--check"]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("it ran samples 0…498"), "{stderr}");
    let (code, stderr) = muv(&["replay", out, "--follower", "3", "--from", "4", "--to", "4.5", "--check"]);
    assert_eq!(code, Some(0), "{stderr}");
}
