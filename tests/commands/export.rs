//! `muv export --mcap`: the MCAP file read back with the `mcap` crate's reader (the channels and
//! schemas Foxglove needs, one pose per vehicle and sample, positions equal to states.csv's,
//! unit quaternions of φ, θ, ψ), and bad input refused with exit 2 and nothing left behind.

use std::collections::BTreeMap;
use std::ffi::OsStr;
use std::path::Path;

use muv::output::mcap::{POSE_SCHEMA, TRANSFORM_SCHEMA, export, orientation};
use muv::sim::{SimConfig, run};

use crate::common::{Scratch, muv, scenario};

fn sim(dir: &Path) {
    run(
        &SimConfig {
            overrides: vec!["scenario.duration=5".parse().expect("override")],
            out: Some(dir.to_path_buf()),
            quiet: true,
            faults: muv::fleet::fault::FaultPlan {
                kills: vec![muv::fleet::fault::FaultAt { id: 2, t: 2.0 }],
                ..Default::default()
            },
            ..SimConfig::new(scenario("helix"))
        },
        &Default::default(),
    )
    .expect("simulation");
}

#[test]
fn export_reads_back_with_the_poses_of_states_csv() {
    let scratch = Scratch::new("roundtrip");
    let run_dir = scratch.0.join("run");
    sim(&run_dir);
    let file = scratch.0.join("run.mcap");
    let dir = muv::output::run_dir::RunDir::new(&run_dir);
    let summary = export(&dir, &file).expect("export");
    let bytes = std::fs::read(&file).expect("mcap file");

    // states.csv: per vehicle, its rows in sample order (x, y, z, φ, θ, ψ).
    let csv = std::fs::read_to_string(run_dir.join("states.csv")).expect("states.csv");
    let mut rows: BTreeMap<u32, Vec<[f64; 6]>> = BTreeMap::new();
    let mut texts: BTreeMap<u32, Vec<Vec<String>>> = BTreeMap::new();
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let eta: Vec<f64> = f[3..9].iter().map(|x| x.parse().expect("number")).collect();
        rows.entry(f[1].parse().expect("id")).or_default().push(eta.try_into().expect("six"));
        texts.entry(f[1].parse().expect("id")).or_default().push(f[3..6].iter().map(|x| x.to_string()).collect());
    }
    let samples = rows[&0].len();
    let dt = dir.read_report().expect("report").dt;
    assert_eq!(samples as f64, (5.0 / dt).round(), "5 s of samples");

    let mut poses: BTreeMap<String, Vec<serde_json::Value>> = BTreeMap::new();
    let mut raw: BTreeMap<String, Vec<String>> = BTreeMap::new();
    let mut topics: BTreeMap<String, (String, u64)> = BTreeMap::new();
    let mut count = 0;
    for m in mcap::MessageStream::new(&bytes).expect("mcap") {
        let m = m.expect("message");
        count += 1;
        let schema = m.channel.schema.as_ref().expect("schema");
        assert_eq!(schema.encoding, "jsonschema");
        assert_eq!(m.channel.message_encoding, "json");
        let e = topics.entry(m.channel.topic.clone()).or_insert((schema.name.clone(), 0));
        e.1 += 1;
        let v: serde_json::Value = serde_json::from_slice(&m.data).expect("json");
        if schema.name == POSE_SCHEMA {
            let t =
                v["timestamp"]["sec"].as_u64().unwrap() as f64 + v["timestamp"]["nsec"].as_u64().unwrap() as f64 * 1e-9;
            let k = poses.get(&m.channel.topic).map_or(0, Vec::len);
            assert!((t - k as f64 * dt).abs() < 1e-9, "log time is simulation time");
            assert_eq!(m.log_time, (k as f64 * dt * 1e9).round() as u64);
            poses.entry(m.channel.topic.clone()).or_default().push(v);
            raw.entry(m.channel.topic.clone()).or_default().push(String::from_utf8(m.data.to_vec()).expect("utf-8"));
        }
    }
    assert_eq!(count, summary.messages);
    assert_eq!(topics["/tf"], (TRANSFORM_SCHEMA.to_string(), 1));
    assert_eq!(topics["/faults"].1, 1, "the kill");
    for id in 0..=4u32 {
        assert_eq!(topics[&format!("/vehicle/{id}/pose")], (POSE_SCHEMA.to_string(), samples as u64));
    }
    for id in 1..=4u32 {
        let expect = if id == 2 { (2.0 / dt).round() as u64 } else { samples as u64 };
        for suffix in ["errors", "disturbance", "gamma_hat", "tau", "thrusters"] {
            assert_eq!(topics[&format!("/vehicle/{id}/{suffix}")].1, expect, "{id} {suffix}");
        }
        assert!(topics[&format!("/vehicle/{id}/events")].1 >= 1);
    }
    for (id, eta) in &rows {
        let p = &poses[&format!("/vehicle/{id}/pose")];
        for k in [0, 1, 17, samples - 1] {
            let pose = &p[k]["pose"];
            assert_eq!(p[k]["frame_id"], "ned");
            // Exactly states.csv's numbers: both are the shortest round-trip text of the same f64
            // (serde_json's parser may be an ulp off, so the text is compared).
            let text = &raw[&format!("/vehicle/{id}/pose")][k];
            let [x, y, z] = [0, 1, 2].map(|c| &texts[id][k][c]);
            let position = format!("\"position\":{{\"x\":{x},\"y\":{y},\"z\":{z}}}");
            assert!(text.contains(&position), "vehicle {id} sample {k}: {text} lacks {position}");
            let o = &pose["orientation"];
            let q: Vec<f64> = ["x", "y", "z", "w"].iter().map(|c| o[*c].as_f64().unwrap()).collect();
            assert!((q.iter().map(|x| x * x).sum::<f64>() - 1.0).abs() < 1e-12, "unit");
            let expect = orientation(eta[k][3], eta[k][4], eta[k][5]);
            assert!(q.iter().zip(expect).all(|(a, b)| (a - b).abs() < 1e-15), "{q:?} {expect:?}");
            // The quaternion's rotation is the paper's J₁(η) (Rz(ψ)Ry(θ)Rx(φ)).
            let uq = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]));
            let eta6 = nalgebra::Vector6::from_row_slice(&eta[k]);
            let r = muv::paper::model::rotation(&eta6);
            let diff =
                uq.to_rotation_matrix().matrix().iter().zip(r.iter()).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(diff < 1e-12, "vehicle {id} sample {k}: {diff}");
        }
    }
}

#[test]
fn export_refuses_bad_input_with_exit_2_and_leaves_nothing() {
    let scratch = Scratch::new("bad");
    let out = scratch.0.join("x.mcap");
    let o = muv([OsStr::new("export"), scratch.0.as_os_str(), "--mcap".as_ref(), out.as_os_str()]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("not a run directory"), "{err}");
    assert!(!out.exists());

    let run_dir = scratch.0.join("run");
    sim(&run_dir);
    let missing = scratch.0.join("no-such-dir/x.mcap");
    let o = muv([OsStr::new("export"), run_dir.as_os_str(), "--mcap".as_ref(), missing.as_os_str()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no-such-dir"));

    // A truncated recording: named, exit 2, no file.
    let states = run_dir.join("states.bin");
    let len = std::fs::metadata(&states).unwrap().len();
    std::fs::OpenOptions::new().write(true).open(&states).unwrap().set_len(len - 7).unwrap();
    let o = muv([OsStr::new("export"), run_dir.as_os_str(), "--mcap".as_ref(), out.as_os_str()]);
    assert_eq!(o.status.code(), Some(2), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("states.bin"));
    let left: Vec<_> = std::fs::read_dir(&scratch.0).unwrap().flatten().map(|e| e.file_name()).collect();
    assert_eq!(left.len(), 1, "only the run directory: {left:?}");
}

/// The exported scene colours each edge by the age of the state its receiver holds (links.bin),
/// and the log has the run's divergence at its time, as the live view draws and says them.
#[test]
fn export_draws_the_links_ages_and_logs_the_divergence() {
    let scratch = Scratch::new("ages");
    let run_dir = scratch.0.join("run");
    let sets = ["scenario.dt=0.1", "scenario.duration=10", "links.latency_s=0.3"];
    let mut args =
        vec!["sim".to_string(), scenario("helix").display().to_string(), "--quiet".into(), "--no-plot".into()];
    args.extend(sets.iter().flat_map(|s| ["--set".to_string(), s.to_string()]));
    args.extend(["--out".to_string(), run_dir.display().to_string()]);
    let o = muv(&args);
    assert_eq!(o.status.code(), Some(3), "the run diverges: {}", String::from_utf8_lossy(&o.stderr));
    let file = scratch.0.join("run.mcap");
    let dir = muv::output::run_dir::RunDir::new(&run_dir);
    export(&dir, &file).expect("export");
    let report = dir.read_report().expect("report");
    let d = report.diverged.expect("diverged");
    let bytes = std::fs::read(&file).expect("mcap file");
    let (mut divergence, mut graphs, mut stale) = (false, 0, false);
    for m in mcap::MessageStream::new(&bytes).expect("mcap") {
        let m = m.expect("message");
        let v: serde_json::Value = serde_json::from_slice(&m.data).expect("json");
        if m.channel.topic == "/log" && v["message"] == format!("divergence: {d}") {
            assert_eq!(m.log_time, muv::output::channels::seconds_ns(d.at_s));
            assert_eq!(v["level"], 4);
            divergence = true;
        }
        if m.channel.topic == "/scene" {
            let g = v["entities"].as_array().unwrap().iter().find(|e| e["id"] == "graph").expect("graph")["lines"][0]
                .clone();
            let (points, colours) = (g["points"].as_array().unwrap(), g["colors"].as_array().unwrap());
            assert_eq!(colours.len(), points.len(), "one colour per end of each edge");
            // 0.3 s of latency: after the first packets, every edge holds a state ≥ 0.3 s old.
            stale |= colours.iter().all(|c| c["r"].as_f64().unwrap() > 0.1);
            graphs += 1;
        }
    }
    assert!(divergence, "the divergence {d} is logged");
    assert!(graphs > 0 && stale, "{graphs} scenes");
}
