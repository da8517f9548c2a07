//! `muv sim` streams its record (the recordings written as it goes, the views and the
//! report derived from them in one pass over the files). Here the same run is also held whole in
//! memory ([`RunRecord`]), its report built by [`report::build`] and its CSV views written from
//! the vectors; both must give the same report.json and the same CSV bytes — the helix, the
//! Dubins path, a run with every kind of fault and lossy links, and a run that diverges.

use std::collections::HashMap;
use std::path::Path;

use muv::fleet::bounds::{self, measured::proof_constants_from_record};
use muv::fleet::engine::{Engine, StateSample};
use muv::fleet::fault::{DeathPolicy, FaultPlan};
use muv::fleet::scenario::{Override, Scenario};
use muv::output::record::{EventsCsv, FollowerCsv, RunRecord, StatesCsv, ThrustersCsv};
use muv::output::report::{self, Report};
use muv::output::run_dir::REPORT_OMEGA;
use muv::paper::control::ControllerKind;
use muv::sim::{SimConfig, run};

use crate::common::scenario;

/// The run held in memory: the engine into a [`RunRecord`], then the report and the views from
/// the vectors, written into `dir` under the names the run directory uses.
fn in_memory(path: &Path, overrides: &[Override], faults: &FaultPlan, dir: &Path) -> Report {
    let mut s = Scenario::load(path, overrides).unwrap();
    faults.into_scenario(&mut s);
    let mut engine = Engine::new(&s, ControllerKind::AfxdoEt).with_faults(faults.clone());
    let mut rec = RunRecord::new(&s.follower_ids(), s.steps());
    let mut steps_run = 0;
    let result = engine.run(&mut rec, |k| steps_run = k + 1);
    rec.derive_events();

    let counts = report::follower_counts(&rec);
    let mut info = muv::sim::run_info(&s, ControllerKind::AfxdoEt, &counts, steps_run, faults, 0.0);
    info.links = report::link_reports(&engine.network.stats(), s.dt(), steps_run as f64 * s.dt());
    info.diverged = result.err().map(Into::into);
    let mut r = report::build(&info, &rec);
    // The measured constants, like every metric, are of the samples before a divergence.
    let end = info.diverged.as_ref().map_or(u64::MAX, |d| d.step);
    let states: Vec<StateSample> = rec.states.iter().filter(|x| x.step < end).copied().collect();
    let followers: Vec<_> =
        rec.followers.iter().map(|(id, v)| (*id, v.iter().filter(|x| x.step < end).copied().collect())).collect();
    let constants = proof_constants_from_record(&s, &states, &followers, report::RMS_FROM_S);
    r.bounds = Some(bounds::fixed_time_bounds_with(&s, REPORT_OMEGA, &constants)).filter(|b| b.is_finite());

    write_views(&s, &rec, dir);
    r
}

/// The CSV views of a record in memory: states of whole samples only, every event, each
/// follower's samples with (links not ideal) the age of each neighbour's state at that sample,
/// and the applied thrust when the run recorded it.
fn write_views(s: &Scenario, rec: &RunRecord, dir: &Path) {
    let dt = s.dt();
    let per_sample = s.file.followers.len() + 1;
    let mut states = StatesCsv::create(&dir.join("states.csv"), dt).unwrap();
    let whole: Vec<&[StateSample]> = rec.states.chunk_by(|a, b| a.step == b.step).collect();
    whole.iter().filter(|g| g.len() == per_sample).flat_map(|g| g.iter()).for_each(|x| states.push(x).unwrap());
    states.finish().unwrap();

    let mut events = EventsCsv::create(&dir.join("events.csv"), dt).unwrap();
    rec.events.iter().for_each(|e| events.push(e).unwrap());
    events.finish().unwrap();

    let lossy = !s.network().is_ideal();
    let ages: HashMap<(u64, u32, u32), u64> = rec.links.iter().map(|l| ((l.step, l.from, l.to), l.age)).collect();
    for ((id, samples), spec) in rec.followers.iter().zip(&s.file.followers) {
        let neighbours: Vec<u32> = spec.neighbours.iter().map(|n| n.id).collect();
        let columns = lossy.then_some(&neighbours[..]);
        let mut csv = FollowerCsv::create(&dir.join(format!("follower-{id}.csv")), dt, columns).unwrap();
        for x in samples {
            let row: Vec<Option<u64>> = match lossy {
                true => neighbours.iter().map(|j| ages.get(&(x.step, *j, *id)).copied()).collect(),
                false => Vec::new(),
            };
            csv.push(x, &row).unwrap();
        }
        csv.finish().unwrap();
    }

    if !rec.thrusters.is_empty() {
        let mut csv = ThrustersCsv::create(&dir.join("thrusters.csv"), dt).unwrap();
        rec.thrusters.iter().for_each(|r| csv.push(r).unwrap());
        csv.finish().unwrap();
    }
}

fn csv_names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".csv"))
        .collect();
    v.sort();
    v
}

/// Runs `muv sim` (the library's, which streams) and the in-memory run of the same scenario, and
/// compares their report.json (the wall time aside) and every CSV file byte for byte. Returns the
/// streamed report.
fn same_outputs(name: &str, sets: &[&str], faults: FaultPlan) -> Report {
    let tmp = tempfile::tempdir().unwrap();
    let (streamed_dir, memory_dir) = (tmp.path().join("streamed"), tmp.path().join("memory"));
    std::fs::create_dir(&memory_dir).unwrap();
    let overrides: Vec<Override> = sets.iter().map(|s| s.parse().unwrap()).collect();
    let outcome = run(
        &SimConfig {
            overrides: overrides.clone(),
            out: Some(streamed_dir.clone()),
            quiet: true,
            faults: faults.clone(),
            ..SimConfig::new(scenario(name))
        },
        &Default::default(),
    )
    .unwrap();
    let streamed = outcome.report;
    let mut memory = in_memory(&scenario(name), &overrides, &faults, &memory_dir);
    (memory.wall_s, memory.realtime_factor) = (streamed.wall_s, streamed.realtime_factor);

    let json = |r: &Report| serde_json::to_string_pretty(r).unwrap() + "\n";
    let on_disk = std::fs::read_to_string(streamed_dir.join("report.json")).unwrap();
    assert_eq!(on_disk, json(&streamed), "{name}: report.json is the report returned");
    let read_back: Report = serde_json::from_str(&on_disk).unwrap();
    assert_eq!(read_back, streamed, "{name}: report.json reads back as the report, floats to the bit");
    assert_eq!(json(&streamed), json(&memory), "{name} {sets:?}: streamed and in-memory reports differ");

    let names = csv_names(&streamed_dir);
    assert_eq!(names, csv_names(&memory_dir), "{name}: the same CSV files");
    for file in &names {
        let (a, b) = (std::fs::read(streamed_dir.join(file)).unwrap(), std::fs::read(memory_dir.join(file)).unwrap());
        assert!(a.len() > 40, "{name}: {file} holds {} bytes", a.len());
        assert!(a == b, "{name} {sets:?}: {file} differs ({} bytes streamed, {} in memory)", a.len(), b.len());
    }
    streamed
}

#[test]
fn the_helix_streamed_equals_the_helix_in_memory() {
    let r = same_outputs("helix", &[], FaultPlan::default());
    assert_eq!(r.steps, 15_000);
    assert!(r.bounds.is_some(), "the helix's bounds are finite");
}

#[test]
fn the_dubins_path_streamed_equals_it_in_memory() {
    let r = same_outputs("dubins", &[], FaultPlan::default());
    assert_eq!(r.steps, 15_000);
}

/// A kill and a restart of one follower, a kill for good of another (its neighbours hold its
/// last state), a stuck thruster, and bursty loss with latency: every recording there is
/// (thrusters.bin, links.bin, the age columns), followers with gaps, events numbered from 1 again.
#[test]
fn a_run_with_faults_and_lossy_links_streamed_equals_it_in_memory() {
    let faults = FaultPlan {
        kills: vec!["2@10".parse().unwrap(), "1@25".parse().unwrap()],
        restarts: vec!["2@18".parse().unwrap()],
        on_death: DeathPolicy::Hold,
        thrusters: vec!["3:2@12=stuck".parse().unwrap()],
    };
    let sets = [
        "scenario.duration=40",
        "links.loss=\"gilbert_elliott\"",
        "links.ge_p_good_bad=0.05",
        "links.ge_p_bad_good=0.3",
        "links.ge_loss_bad=0.8",
        "links.latency_s=0.05",
    ];
    let r = same_outputs("helix", &sets, faults);
    assert_eq!(r.faults.len(), 4, "{:?}", r.faults);
    assert!(!r.links.is_empty(), "the lossy links are reported");
    let f3 = r.followers.iter().find(|f| f.id == 3).unwrap();
    assert_eq!(f3.thruster_faults.len(), 1);
}

/// Metrics stop at the divergence, in both passes; the states of the sample that diverged are
/// not a whole sample.
#[test]
fn a_diverged_run_streamed_equals_it_in_memory() {
    let r = same_outputs("helix", &["scenario.dt=0.05"], FaultPlan::default());
    let d = r.diverged.expect("dt = 0.05 diverges");
    assert_eq!((d.follower, d.step), (4, 234));
}
