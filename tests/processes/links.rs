//! Links that are not ideal in `muv run`: the physics decides every delivery (one library
//! function, `link::Network::step`), each follower process reads only what arrived, and a
//! lockstep run gives `muv sim`'s bytes with loss, delay, bit rate and propagation together.

use crate::common::{leftovers, muv_into_ok, report, scenario, serial, shm_files};

/// Gilbert–Elliott bursts, a fixed latency, a bit rate and propagation at 1500 m/s, on every
/// edge; `extra` adds to them (queue, broadcast policy).
fn link_settings(extra: &[&'static str]) -> Vec<&'static str> {
    let mut sets = vec![
        "scenario.duration=30",
        "links.loss=\"gilbert_elliott\"",
        "links.ge_p_good_bad=0.05",
        "links.ge_p_bad_good=0.3",
        "links.ge_loss_bad=0.8",
        "links.latency_s=0.03",
        "links.bitrate_bps=80000",
        "links.sound_speed_mps=1500",
    ];
    sets.extend(extra);
    sets.into_iter().flat_map(|s| ["--set", s]).collect()
}

/// `muv run` (lockstep) and `muv sim` of `name` with `args`: the same bytes in every CSV, the
/// same `links` in report.json, the monitor's delivered counts those of the report, and
/// nothing left in shared memory.
fn assert_links_same_as_sim(name: &str, args: &[&str]) {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let (run, sim) = (tmp.path().join("run"), tmp.path().join("sim"));
    let scen = scenario(name);
    let all = [&[scen.to_str().unwrap()], args].concat();
    let before = shm_files();
    muv_into_ok([&["run"], &all[..]].concat(), &run);
    muv_into_ok([&["sim"], &all[..]].concat(), &sim);
    let files = ["states.csv", "events.csv", "follower-1.csv", "follower-2.csv", "follower-3.csv", "follower-4.csv"];
    // links.bin: what every edge did at every sample, the physics' record against the engine's.
    for file in files.iter().chain(&["links.bin"]) {
        let (a, b) = (std::fs::read(run.join(file)).unwrap(), std::fs::read(sim.join(file)).unwrap());
        assert!(a == b, "{name} {args:?}: {file} differs between muv run and muv sim");
    }
    // The follower CSVs carry the age of each neighbour's state, one column per neighbour, and
    // some of those ages are not 0.
    let scen_text = std::fs::read_to_string(run.join("scenario.toml")).unwrap();
    let resolved: toml::Value = toml::from_str(&scen_text).unwrap();
    for f in resolved["follower"].as_array().unwrap() {
        let id = f["id"].as_integer().unwrap();
        let csv = std::fs::read_to_string(run.join(format!("follower-{id}.csv"))).unwrap();
        let header = csv.lines().next().unwrap();
        let ages: String = f["neighbours"].as_array().unwrap().iter().map(|n| format!(",age_s_{}", n["id"])).collect();
        assert!(header.ends_with(&format!("seq{ages}")), "{name}: follower-{id}.csv header {header}");
        let fields = header.split(',').count();
        let old = csv.lines().skip(1).filter(|l| l.rsplit(',').next().unwrap().parse::<f64>().unwrap() > 0.0).count();
        assert!(old > 0, "{name}: follower {id} never used an old state");
        assert!(csv.lines().all(|l| l.split(',').count() == fields), "{name}: follower-{id}.csv rows");
    }
    if args.iter().any(|a| a.contains("medium=\"shared\"")) {
        // medium.bin: every transmission on the shared channel, the physics' against the engine's.
        let (a, b) = (std::fs::read(run.join("medium.bin")).unwrap(), std::fs::read(sim.join("medium.bin")).unwrap());
        assert!(a == b && a.len() > 100, "{name} {args:?}: medium.bin differs between muv run and muv sim");
    }
    let (rr, rs) = (report(&run), report(&sim));
    assert_eq!(rr["links"], rs["links"], "{name}: report.json links");
    assert_eq!(rr["medium"], rs["medium"], "{name}: report.json medium (the shared channel)");
    let shared = args.iter().any(|a| a.contains("medium=\"shared\""));
    assert_eq!(rr["medium"].is_object(), shared, "{name}: medium {}", rr["medium"]);
    assert_eq!(rr["followers"], rs["followers"], "{name}: per-follower numbers");
    let links = rr["links"].as_array().unwrap();
    assert!(links.iter().any(|l| l["dropped"].as_u64().unwrap() > 0), "{name}: the links lost nothing");
    assert!(links.iter().any(|l| l["age_s"]["max"].as_f64().unwrap() > 0.0), "{name}: no state was ever old");
    assert!(rr["runtime"].get("link_mismatches").is_none(), "{name}: {:?}", rr["runtime"]["link_mismatches"]);
    // The monitor counted the delivery messages that crossed shared memory, per edge.
    let monitor: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("monitor.json")).unwrap()).unwrap();
    assert_eq!(monitor["delivery_gaps"], 0);
    let counted = monitor["delivered"].as_array().unwrap();
    assert_eq!(counted.len(), links.len());
    for l in links {
        let seen = counted.iter().find(|c| c["from"] == l["from"] && c["to"] == l["to"]).unwrap();
        assert_eq!(seen["delivered"], l["delivered"], "edge {} → {}", l["from"], l["to"]);
    }
    assert_eq!(leftovers(&before, &run), Vec::<String>::new(), "the run left files in /dev/shm or /tmp/iceoryx2");
}

#[test]
fn lockstep_equals_sim_with_bursty_loss_latency_bitrate_and_propagation_helix() {
    // Every sample offered on an 80 kbit/s link: saturated, `latest` replaces what waits.
    assert_links_same_as_sim("helix", &link_settings(&[]));
}

#[test]
fn lockstep_equals_sim_with_bursty_loss_latency_bitrate_and_propagation_dubins() {
    // A FIFO queue, periodic broadcast and constant-velocity prediction on the Dubins path.
    let extra = ["links.queue=\"fifo\"", "broadcast.policy=\"periodic\"", "receiver.predict=\"constant_velocity\""];
    assert_links_same_as_sim("dubins", &link_settings(&extra));
}

#[test]
fn lockstep_equals_sim_with_links_and_a_kill_and_restart() {
    // The restarted process boots from its neighbours' states of sample 2000 (as
    // `Network::restart` does) and then reads only its deliveries.
    let args = [link_settings(&["links.queue=\"fifo\""]), vec!["--kill", "2@10", "--restart", "2@20"]].concat();
    assert_links_same_as_sim("helix", &args);
}

/// A shared 9600 bit/s channel (sound at 1500 m/s, 200 m range, bursts of loss per reception)
/// for 30 s, with the MAC settings `extra`.
fn shared_settings(extra: &[&'static str]) -> Vec<&'static str> {
    let mut sets = vec![
        "scenario.duration=30",
        "links.medium=\"shared\"",
        "links.bitrate_bps=9600",
        "links.sound_speed_mps=1500",
        "links.max_range_m=200",
        "links.loss=\"gilbert_elliott\"",
        "links.ge_p_good_bad=0.05",
        "links.ge_p_bad_good=0.3",
        "links.ge_loss_bad=0.8",
    ];
    sets.extend(extra);
    sets.into_iter().flat_map(|s| ["--set", s]).collect()
}

#[test]
fn lockstep_equals_sim_on_a_shared_channel_without_a_mac() {
    // Event-triggered broadcasts, so that the modems do not all start at once.
    let extra = ["broadcast.policy=\"event\"", "broadcast.threshold_m=0.05", "receiver.predict=\"constant_velocity\""];
    assert_links_same_as_sim("helix", &shared_settings(&extra));
}

#[test]
fn lockstep_equals_sim_on_a_shared_channel_with_tdma_and_quantised_packets() {
    // And quantised packets: the followers see what the physics rounded, in both runtimes.
    let extra = ["mac.scheme=\"tdma\"", "links.queue=\"fifo\"", "broadcast.encoding=\"q16\""];
    assert_links_same_as_sim("helix", &shared_settings(&extra));
}

#[test]
fn lockstep_equals_sim_on_a_shared_channel_with_aloha_and_a_kill_and_restart() {
    let args = [
        shared_settings(&["mac.scheme=\"aloha\"", "mac.p_transmit=0.02"]),
        vec!["--kill", "2@10", "--restart", "2@20"],
    ]
    .concat();
    assert_links_same_as_sim("helix", &args);
}
