//! What a run with links that are not ideal leaves: the age columns of the follower
//! CSVs, `links.bin`, the figures `link-age` and `link-messages` with the numbers they are drawn
//! from, and the error-vs-loss figure of a sweep over a loss parameter; a run with ideal links
//! leaves none of them.

use std::path::{Path, PathBuf};

use muv::fleet::scenario::Override;
use muv::output::plot::{Run, plot_run};
use muv::paper::control::ControllerKind;
use muv::sim::{SimConfig, run};
use muv::sweep::{self, GridAxis, SweepConfig};

use crate::common::scenario;

fn sim(dir: &Path, sets: &[&str]) {
    run(
        &SimConfig {
            overrides: sets.iter().map(|s| s.parse::<Override>().unwrap()).collect(),
            out: Some(dir.to_path_buf()),
            quiet: true,
            ..SimConfig::new(scenario("helix"))
        },
        &Default::default(),
    )
    .expect("simulation");
}

/// Bursty loss, a latency of 5 samples and a saturated 80 kbit/s link, for 20 s.
const LOSSY: [&str; 7] = [
    "scenario.duration=20",
    "links.loss=\"gilbert_elliott\"",
    "links.ge_p_good_bad=0.05",
    "links.ge_p_bad_good=0.3",
    "links.ge_loss_bad=0.8",
    "links.latency_s=0.05",
    "links.bitrate_bps=80000",
];

/// (width, height) of a PNG, from its IHDR chunk; panics unless it is a PNG.
fn png_size(path: &Path) -> (u32, u32) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}: not a PNG", path.display());
    assert!(bytes.len() > 10_000, "{}: only {} bytes", path.display(), bytes.len());
    let be = |i: usize| u32::from_be_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
    (be(16), be(20))
}

#[test]
fn ideal_links_leave_no_age_columns_no_links_bin_and_no_link_figures() {
    let dir = tempfile::tempdir().unwrap();
    // `[receiver]` alone, and an event policy with thresholds 0, are still the ideal link.
    let ideal = [
        "scenario.duration=5",
        "receiver.predict=\"constant_velocity\"",
        "broadcast.policy=\"event\"",
        "broadcast.threshold_m=0.0",
        "broadcast.threshold_rad=0.0",
    ];
    sim(dir.path(), &ideal);
    let csv = std::fs::read_to_string(dir.path().join("follower-2.csv")).unwrap();
    assert!(csv.lines().next().unwrap().ends_with(",event,seq"), "{}", csv.lines().next().unwrap());
    assert!(!dir.path().join("links.bin").exists());
    assert!(!dir.path().join("figures/link-age.png").exists());
    assert!(!dir.path().join("figures/link-messages.png").exists());
    assert!(!dir.path().join("medium.bin").exists());
    assert!(!dir.path().join("figures/channel-occupancy.png").exists());
}

#[test]
fn the_follower_csv_has_the_age_of_each_neighbours_state_it_used() {
    let dir = tempfile::tempdir().unwrap();
    sim(dir.path(), &LOSSY);
    let loaded = Run::load(dir.path()).unwrap();
    // F2 reads the leader and F1; F4 the leader and F3.
    for (id, neighbours) in [(1, vec![0]), (2, vec![0, 1]), (3, vec![0]), (4, vec![0, 3])] {
        let csv = std::fs::read_to_string(dir.path().join(format!("follower-{id}.csv"))).unwrap();
        let mut lines = csv.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let names: Vec<String> = neighbours.iter().map(|j| format!("age_s_{j}")).collect();
        assert_eq!(header[header.len() - names.len()..], names, "follower {id}");
        let ages: Vec<Vec<(u64, f64)>> = neighbours.iter().map(|j| loaded.link_ages(*j, id)).collect();
        let mut rows = 0;
        for (k, line) in lines.enumerate() {
            let cells: Vec<&str> = line.split(',').collect();
            assert_eq!(cells.len(), header.len(), "follower {id}, row {k}");
            for (m, cell) in cells[header.len() - names.len()..].iter().enumerate() {
                let age: f64 = cell.parse().unwrap();
                assert_eq!(ages[m][k], (k as u64, age), "follower {id}, neighbour {}, sample {k}", neighbours[m]);
                // Latency 5 samples and 2 of transmission: nothing is fresher, once arrived.
                if k >= 7 {
                    assert!(age >= 0.07 - 1e-12, "follower {id} at sample {k}: age {age}");
                }
            }
            rows += 1;
        }
        assert_eq!(rows, 2000);
    }
}

#[test]
fn link_figures_are_drawn_from_the_counts_of_the_report() {
    let dir = tempfile::tempdir().unwrap();
    sim(dir.path(), &LOSSY);
    let written = plot_run(dir.path(), None).unwrap();
    for name in ["link-age", "link-messages"] {
        let png = dir.path().join(format!("figures/{name}.png"));
        assert!(written.contains(&png) && written.contains(&png.with_extension("svg")), "{name} not written");
        // One panel per follower with a neighbour: 260 + 4 · 300 px.
        assert_eq!(png_size(&png), (1800, 1460), "{name}");
        let svg = std::fs::read_to_string(png.with_extension("svg")).unwrap();
        assert!(svg.contains("</svg>") && svg.contains("F4"), "{name}.svg");
    }
    // What the figures draw adds up to the report's numbers, edge by edge.
    let loaded = Run::load(dir.path()).unwrap();
    let links = loaded.report.links.clone();
    assert_eq!(links.len(), 6);
    assert_eq!(loaded.link_edges(), links.iter().map(|l| (l.from, l.to)).collect::<Vec<_>>());
    for l in &links {
        let bins = loaded.message_bins(l.from, l.to);
        assert_eq!(bins.len(), 20, "one bin per second of the 20 s run");
        assert!(bins.iter().enumerate().all(|(s, b)| b.second == s as u64));
        assert_eq!(bins.iter().map(|b| b.sent).sum::<u64>(), l.sent, "{} → {}: sent", l.from, l.to);
        assert_eq!(bins.iter().map(|b| b.delivered).sum::<u64>(), l.delivered, "{} → {}", l.from, l.to);
        // Every sample offered a packet (100 per second); the saturated link (16.8 ms a packet)
        // lets at most 1/1.68 of them out, and the bursts lose some of those.
        assert!(bins.iter().all(|b| b.sent == 100), "{} → {}", l.from, l.to);
        assert!(l.delivered * 168 < l.sent * 100 && l.delivered > l.sent / 5, "{} → {}: {}", l.from, l.to, l.delivered);
        let ages = loaded.link_ages(l.from, l.to);
        assert_eq!(ages.len(), 2000);
        let max = ages.iter().map(|a| a.1).fold(0.0, f64::max);
        let mean = ages.iter().map(|a| a.1).sum::<f64>() / ages.len() as f64;
        assert_eq!(max, l.age_s.max, "{} → {}: age max", l.from, l.to);
        assert!((mean - l.age_s.mean).abs() < 1e-12, "{} → {}: age mean {mean} vs {}", l.from, l.to, l.age_s.mean);
    }
}

#[test]
fn a_sweep_over_a_loss_parameter_draws_the_error_against_the_loss() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = |out: PathBuf, grid: &[&str]| SweepConfig {
        scenario: scenario("helix"),
        grid: grid.iter().map(|g| g.parse::<GridAxis>().unwrap()).collect(),
        overrides: ["scenario.duration=25", "links.loss=\"bernoulli\""].iter().map(|s| s.parse().unwrap()).collect(),
        controller: ControllerKind::AfxdoEt,
        out,
        jobs: 2,
        quiet: true,
        faults: Default::default(),
    };
    let grid = ["receiver.predict=hold,constant_velocity", "links.loss_p=0,0.2"];
    let outcome = sweep::run(&cfg(dir.path().join("loss"), &grid), &Default::default()).unwrap();
    let (png, svg) = outcome.loss_figure.clone().expect("a loss grid draws error-vs-loss");
    assert_eq!(png, dir.path().join("loss/error-vs-loss.png"));
    assert_eq!(png_size(&png), (1400, 1000));
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.contains("lost") && text.contains("predict=constant_velocity"), "axis and curves");
    // The x axis is the loss measured: 0 without loss, about 20 % with loss_p = 0.2.
    for p in &outcome.points {
        let lost = p.lost_pct().unwrap();
        let p_set = if p.label().contains("loss_p=0.2") { 20.0 } else { 0.0 };
        assert!((lost - p_set).abs() < 1.5, "{}: {lost} % lost", p.label());
        assert!(p.rms_mean().is_some_and(f64::is_finite), "{}", p.label());
    }
    // A grid over anything else draws no such figure.
    let other = sweep::run(&cfg(dir.path().join("other"), &["links.latency_s=0,0.05"]), &Default::default()).unwrap();
    assert!(other.loss_figure.is_none());
    assert!(!dir.path().join("other/error-vs-loss.png").exists());
}

/// A 9600 bit/s shared channel under TDMA, sound at 1500 m/s within 100 m, for 20 s.
const SHARED_TDMA: [&str; 6] = [
    "scenario.duration=20",
    "links.medium=\"shared\"",
    "links.bitrate_bps=9600",
    "links.sound_speed_mps=1500",
    "links.max_range_m=100",
    "mac.scheme=\"tdma\"",
];

#[test]
fn a_shared_channel_reports_airtime_per_vehicle_and_losses_per_receiver() {
    let dir = tempfile::tempdir().unwrap();
    let aloha = ["mac.scheme=\"aloha\"", "mac.p_transmit=0.01"];
    sim(dir.path(), &[&SHARED_TDMA[..5], &aloha].concat());
    let report = crate::common::report(dir.path());
    let medium = &report["medium"];
    assert_eq!(medium["scheme"], "aloha");
    // 168 B at 9600 bit/s.
    assert!((medium["packet_airtime_s"].as_f64().unwrap() - 0.14).abs() < 1e-12);
    let vehicles = medium["vehicles"].as_array().unwrap();
    assert_eq!(vehicles.iter().map(|v| v["id"].as_u64().unwrap()).collect::<Vec<_>>(), [0, 1, 2, 3, 4]);
    let mut airtime = 0.0;
    for v in vehicles {
        let n = v["transmissions"].as_f64().unwrap();
        assert!((v["airtime_s"].as_f64().unwrap() - n * 0.14).abs() < 1e-9, "{v}");
        assert!((v["utilisation"].as_f64().unwrap() - n * 0.14 / 20.0).abs() < 1e-9, "{v}");
        airtime += n * 0.14;
    }
    // The channel is busy at most the sum of the airtimes (less where they overlap).
    let busy = medium["busy_share"].as_f64().unwrap();
    assert!(busy > 0.0 && busy * 20.0 <= airtime + 1e-9, "busy {busy}, airtime {airtime}");
    assert!((medium["idle_share"].as_f64().unwrap() + busy - 1.0).abs() < 1e-12);
    // Each receiver's losses are those of its edges.
    let links = report["links"].as_array().unwrap();
    let count = |l: &serde_json::Value, k: &str| l.get(k).and_then(serde_json::Value::as_u64).unwrap_or(0);
    let mut collided = 0;
    for r in medium["receivers"].as_array().unwrap() {
        let mine: Vec<_> = links.iter().filter(|l| l["to"] == r["id"]).collect();
        assert_eq!(r["collisions"].as_u64(), Some(mine.iter().map(|l| count(l, "collisions")).sum()), "{r}");
        assert_eq!(r["half_duplex"].as_u64(), Some(mine.iter().map(|l| count(l, "half_duplex")).sum()), "{r}");
        collided += r["collisions"].as_u64().unwrap();
    }
    assert!(collided > 0, "random access never collided");
    // `muv report` prints the channel's table, a line per vehicle.
    let out = crate::common::muv_ok(["report", dir.path().to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    let table = text.split("shared channel (docs/model.md §10):").nth(1).expect("the shared channel's table");
    assert_eq!(table.lines().filter(|l| l.starts_with("| helix")).count(), 5, "{text}");
    // medium.bin holds every transmission, and the figure draws a bar for each.
    let sent: Vec<muv::fleet::link::medium::Transmission> =
        muv::output::record::read_bin(&dir.path().join("medium.bin")).unwrap();
    for v in vehicles {
        let mine = sent.iter().filter(|t| u64::from(t.from) == v["id"].as_u64().unwrap()).count();
        assert_eq!(Some(mine as u64), v["transmissions"].as_u64(), "{v}");
    }
    assert!(sent.windows(2).all(|w| w[0].start_s <= w[1].start_s), "in the order they started");
    assert!(sent.iter().all(|t| (t.end_s - t.start_s - 0.14).abs() < 1e-9));
    let written = plot_run(dir.path(), None).unwrap();
    let png = dir.path().join("figures/channel-occupancy.png");
    assert!(written.contains(&png), "channel-occupancy not drawn");
    assert_eq!(png_size(&png), (1800, 860));
    let svg = std::fs::read_to_string(png.with_extension("svg")).unwrap();
    assert!(
        svg.contains("who transmits when") && svg.contains(&format!("{} in all", sent.len())),
        "the figure's title"
    );
    let loaded = Run::load(dir.path()).unwrap();
    let busy = loaded.busy_bins();
    assert_eq!(busy.len(), 20, "a bin per second (the last transmission may end past 20 s: {busy:?})");
    let mean = busy.iter().map(|b| b.1).sum::<f64>() / 20.0;
    assert!((mean - medium["busy_share"].as_f64().unwrap()).abs() < 1e-9, "busy {mean} vs the report's");
    // Independent edges report none of it: their report.json is that of before.
    let edges = tempfile::tempdir().unwrap();
    sim(edges.path(), &LOSSY);
    assert!(!edges.path().join("medium.bin").exists());
    let text = std::fs::read_to_string(edges.path().join("report.json")).unwrap();
    assert!(!text.contains("\"medium\"") && !text.contains("collisions") && !text.contains("half_duplex"));
    let out = crate::common::muv_ok(["report", edges.path().to_str().unwrap()]);
    assert!(!String::from_utf8_lossy(&out.stdout).contains("shared channel"));
}

#[test]
fn a_sweep_over_shared_channels_adds_the_channels_columns() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = SweepConfig {
        scenario: scenario("helix"),
        grid: ["mac.scheme=tdma,aloha"].iter().map(|g| g.parse::<GridAxis>().unwrap()).collect(),
        overrides: SHARED_TDMA[..5].iter().map(|s| s.parse().unwrap()).collect(),
        controller: ControllerKind::AfxdoEt,
        out: dir.path().join("sweep"),
        jobs: 2,
        quiet: true,
        faults: Default::default(),
    };
    let outcome = sweep::run(&cfg, &Default::default()).unwrap();
    let table = sweep::markdown_table(&outcome);
    let header = table.lines().next().unwrap();
    assert!(header.ends_with("| collided or deaf % | channel busy % |"), "{header}");
    assert!(table.lines().all(|l| l.matches('|').count() == header.matches('|').count()), "{table}");
    let tdma = &outcome.points[0];
    assert_eq!(tdma.collided_pct(), Some(0.0), "TDMA in range never collides");
    assert!(tdma.busy_pct().is_some_and(|b| b > 0.0 && b < 100.0));
    // A sweep over independent edges keeps the table of before.
    let edges = SweepConfig {
        grid: ["links.loss_p=0,0.1"].iter().map(|g| g.parse::<GridAxis>().unwrap()).collect(),
        overrides: ["scenario.duration=5", "links.loss=\"bernoulli\""].iter().map(|s| s.parse().unwrap()).collect(),
        out: dir.path().join("edges"),
        ..cfg
    };
    let table = sweep::markdown_table(&sweep::run(&edges, &Default::default()).unwrap());
    assert!(
        table
            .lines()
            .next()
            .unwrap()
            .ends_with("| age p99 (s, worst edge) | true RMS ‖η̃‖ after 20 s (mean) | true settling s (mean) |"),
        "{table}"
    );
}

#[test]
fn the_true_formation_error_is_the_followers_own_over_ideal_links_and_apart_over_lost_ones() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = SweepConfig {
        scenario: scenario("helix"),
        grid: ["links.loss_p=0,1"].iter().map(|g| g.parse::<GridAxis>().unwrap()).collect(),
        overrides: ["scenario.duration=40", "links.loss=\"bernoulli\""].iter().map(|s| s.parse().unwrap()).collect(),
        controller: ControllerKind::AfxdoEt,
        out: dir.path().join("sweep"),
        jobs: 2,
        quiet: true,
        faults: Default::default(),
    };
    let outcome = sweep::run(&cfg, &Default::default()).unwrap();
    let (ideal, lost) = (&outcome.points[0], &outcome.points[1]);
    // Every packet arrives: what a follower computes is the truth.
    for (f, t) in ideal.followers.iter().zip(&ideal.true_formation) {
        let (own, truth) = (f.rms_formation_error_after_20s.unwrap(), t.0.unwrap());
        assert!((own - truth).abs() < 1e-12, "F{}: own {own}, true {truth}", f.id);
        assert_eq!(f.settling_time_s, t.1, "F{}", f.id);
    }
    // Nothing arrives: each follower holds its neighbours' states of t = 0 and tracks them,
    // while the leader goes on.
    assert!(lost.true_rms_mean().unwrap() > 10.0 * lost.rms_mean().unwrap(), "{:?}", lost.true_formation);
    assert_eq!(lost.true_settling_mean(), None);
    let table = sweep::markdown_table(&outcome);
    assert!(table.lines().next().unwrap().contains("| true RMS ‖η̃‖ after 20 s (mean) | true settling s (mean) |"));
}
