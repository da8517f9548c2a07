//! The links between vehicles (src/fleet/link/mod.rs): loss statistics against theory, delays in
//! samples, bit rate and queues, the broadcast policies, and that the defaults are the ideal
//! link of before, bit for bit.

use muv::fleet::engine::{Engine, StateSample};
use muv::fleet::link::{BroadcastParams, BroadcastPolicy, LinkParams, LossModel, Network, QueuePolicy, ReceiverParams};
use muv::fleet::scenario::{Override, Scenario};
use muv::output::record::RunRecord;
use muv::paper::control::ControllerKind;

use crate::common::scenario;

const DT: f64 = 0.01;

/// A leader at `x_leader` and one follower at the origin, at sample `step`.
fn states(step: u64, x_leader: f64) -> Vec<StateSample> {
    let s = |id, x| StateSample {
        step,
        id,
        alive: true,
        eta: [x, 0.0, 0.0, 0.0, 0.0, 0.0],
        nu: [0.0; 6],
        eta_dot: [0.0; 6],
        disturbance: [0.0; 6],
    };
    vec![s(0, x_leader), s(1, 0.0)]
}

/// One edge 0 → 1 with `link`, every sample broadcast.
fn one_edge(link: LinkParams) -> Network {
    Network::new(7, BroadcastParams::default(), ReceiverParams::default(), DT, &[1], &[vec![0]], &[vec![(0, link)]])
}

/// Whether each of `n` packets arrived in its own sample (links without delay).
fn arrivals(link: LinkParams, n: u64) -> Vec<bool> {
    let mut net = one_edge(link);
    (0..n)
        .map(|k| {
            net.step(k, &states(k, 10.0));
            net.deliveries().iter().any(|d| d.packet.step == k)
        })
        .collect()
}

#[test]
fn bernoulli_loss_is_within_three_sigma_of_p() {
    for p in [0.05, 0.2, 0.4] {
        let n = 20_000;
        let link = LinkParams { loss: LossModel::Bernoulli, loss_p: p, ..LinkParams::default() };
        let lost = arrivals(link, n).iter().filter(|a| !**a).count() as f64;
        let sigma = (n as f64 * p * (1.0 - p)).sqrt();
        assert!((lost - n as f64 * p).abs() < 3.0 * sigma, "p = {p}: {lost} of {n} lost, expected {}", n as f64 * p);
    }
}

#[test]
fn gilbert_elliott_bursts_and_share_of_bad_match_theory() {
    // Good never loses, Bad always: a burst of losses is a stay in Bad.
    for (p_gb, p_bg) in [(0.05, 0.2), (0.02, 0.5), (0.01, 0.05)] {
        let link = LinkParams {
            loss: LossModel::GilbertElliott,
            ge_p_good_bad: p_gb,
            ge_p_bad_good: p_bg,
            ge_loss_good: 0.0,
            ge_loss_bad: 1.0,
            ..LinkParams::default()
        };
        let got = arrivals(link, 200_000);
        let lost = got.iter().filter(|a| !**a).count() as f64;
        let mut bursts = Vec::new();
        let mut run = 0u64;
        for a in &got {
            if *a {
                if run > 0 {
                    bursts.push(run);
                }
                run = 0;
            } else {
                run += 1;
            }
        }
        let mean_burst = bursts.iter().sum::<u64>() as f64 / bursts.len() as f64;
        let share_bad = lost / got.len() as f64;
        let (burst_theory, share_theory) = (1.0 / p_bg, p_gb / (p_gb + p_bg));
        assert!((mean_burst / burst_theory - 1.0).abs() < 0.1, "mean burst {mean_burst}, theory {burst_theory}");
        assert!((share_bad / share_theory - 1.0).abs() < 0.1, "share of Bad {share_bad}, theory {share_theory}");
    }
}

#[test]
fn a_fixed_latency_of_d_samples_is_an_age_of_d_samples() {
    for d in [1u64, 5, 23] {
        let link = LinkParams { latency_s: d as f64 * DT, ..LinkParams::default() };
        let mut net = one_edge(link);
        for k in 0..200 {
            net.step(k, &states(k, 10.0));
            if k >= d {
                assert_eq!(net.age(0, 0, k), Some(d), "latency {d} samples, at k = {k}");
            }
        }
    }
}

#[test]
fn propagation_is_distance_over_c_rounded_up_to_the_sample() {
    // 1000 m at 1500 m/s is 0.667 s: 67 samples of 10 ms.
    for (x, samples) in [(1000.0, 67u64), (15.0, 1), (1500.0, 100), (0.0, 0)] {
        let link = LinkParams { sound_speed_mps: 1500.0, ..LinkParams::default() };
        let mut net = one_edge(link);
        for k in 0..300 {
            net.step(k, &states(k, x));
        }
        assert_eq!(net.age(0, 0, 299), Some(samples), "{x} m");
    }
}

#[test]
fn a_receiver_out_of_range_gets_nothing() {
    let link = LinkParams { max_range_m: 50.0, ..LinkParams::default() };
    let mut net = one_edge(link);
    for k in 0..100 {
        net.step(k, &states(k, 60.0));
        assert!(net.deliveries().is_empty());
    }
    let (_, _, _, stats) = &net.stats()[0];
    assert_eq!((stats.sent, stats.delivered, stats.dropped_out_of_range), (100, 0, 100));
}

#[test]
fn a_slow_link_saturates_and_its_queue_policy_sets_the_age() {
    // 168 B at 9600 bit/s: 0.14 s per packet, 14 samples; the leader offers one per sample.
    let base = LinkParams { bitrate_bps: 9600.0, ..LinkParams::default() };
    let run = |queue| {
        let mut net = one_edge(LinkParams { queue, ..base });
        let mut ages = Vec::new();
        for k in 0..2000 {
            net.step(k, &states(k, 10.0));
            ages.push(net.age(0, 0, k).unwrap_or(0));
        }
        (ages, net.stats().remove(0).3)
    };
    let (latest, stats) = run(QueuePolicy::Latest);
    let reports = muv::output::report::link_reports(&[(0, 1, base, stats.clone())], DT, 20.0);
    assert!(reports[0].saturated, "{:?}", reports[0]);
    assert!(reports[0].utilisation > 10.0);
    // `latest` sends the newest waiting state: the age stays bounded by two packet times.
    assert!(latest[1000..].iter().all(|a| *a <= 2 * 15), "latest: max age {:?}", latest.iter().max());
    assert!(stats.dropped > 1500, "latest replaces what waited: {} dropped", stats.dropped);
    // `fifo` keeps everything: the queue, and the age, grow without bound.
    let (fifo, stats) = run(QueuePolicy::Fifo);
    assert!(fifo[1999] > 1500, "fifo: age {} at the end", fifo[1999]);
    assert!(fifo.windows(200).step_by(200).all(|w| w[199] >= w[0]));
    assert_eq!(stats.dropped, 0);
}

fn helix(overrides: &[&str]) -> Scenario {
    let path = scenario("helix");
    let overrides: Vec<Override> = overrides.iter().map(|o| o.parse().unwrap()).collect();
    Scenario::load(&path, &overrides).unwrap()
}

fn record(scenario: &Scenario) -> (RunRecord, Engine) {
    let mut engine = Engine::new(scenario, ControllerKind::AfxdoEt);
    let mut rec = RunRecord::new(&scenario.follower_ids(), scenario.steps());
    engine.run(&mut rec, |_| {}).unwrap();
    (rec, engine)
}

#[test]
fn ideal_settings_written_out_equal_the_defaults_bit_for_bit() {
    let short = "scenario.duration=30.0";
    let (a, _) = record(&helix(&[short]));
    let explicit = [
        short,
        "links.latency_s=0.0",
        "links.sound_speed_mps=0.0",
        "links.bitrate_bps=0.0",
        "links.max_range_m=0.0",
        "links.loss=\"bernoulli\"",
        "links.loss_p=0.0",
        "broadcast.policy=\"every_sample\"",
        "receiver.predict=\"hold\"",
    ];
    let (b, _) = record(&helix(&explicit));
    assert_eq!(a, b);
    // Event broadcast with thresholds 0 sends every sample: the same bits again.
    let (c, engine) = record(&helix(&[
        short,
        "broadcast.policy=\"event\"",
        "broadcast.threshold_m=0.0",
        "broadcast.threshold_rad=0.0",
    ]));
    assert_eq!(a, c);
    assert!(engine.network.stats().iter().all(|(_, _, _, s)| s.sent == 3000 && s.delivered == 3000));
}

#[test]
fn event_broadcast_with_prediction_halves_the_messages_and_keeps_the_formation() {
    let s = helix(&[
        "broadcast.policy=\"event\"",
        "broadcast.threshold_m=0.01",
        "broadcast.threshold_rad=0.01",
        "receiver.predict=\"constant_velocity\"",
    ]);
    let (rec, engine) = record(&s);
    for (from, to, _, stats) in engine.network.stats() {
        assert!(stats.sent * 2 <= s.steps(), "{from} → {to}: {} of {} samples sent", stats.sent, s.steps());
    }
    for (id, samples) in &rec.followers {
        let last = samples.last().unwrap();
        let e = last.eta_tilde.iter().map(|x| x * x).sum::<f64>().sqrt();
        assert!(e < 0.05, "follower {id}: final |η̃| = {e}");
    }
}

#[test]
fn with_ten_percent_loss_the_helix_still_converges() {
    let (rec, _) = record(&helix(&["links.loss=\"bernoulli\"", "links.loss_p=0.1"]));
    for (id, samples) in &rec.followers {
        let last = samples.last().unwrap();
        let e = last.eta_tilde.iter().map(|x| x * x).sum::<f64>().sqrt();
        assert!(e.is_finite() && e < 0.05, "follower {id}: final |η̃| = {e}");
    }
}

#[test]
fn the_same_seed_gives_the_same_losses_and_another_seed_others() {
    let lossy = ["scenario.duration=20.0", "links.loss=\"gilbert_elliott\"", "links.ge_p_good_bad=0.1"];
    let (a, _) = record(&helix(&lossy));
    let (b, _) = record(&helix(&lossy));
    assert_eq!(a, b);
    let mut other = lossy.to_vec();
    other.push("links.seed=2");
    let (c, _) = record(&helix(&other));
    assert_ne!(a, c);
}

#[test]
fn a_per_edge_link_overrides_the_links_table() {
    let s = helix(&["follower.2.neighbours.1.link.loss=\"bernoulli\"", "follower.2.neighbours.1.link.loss_p=1.0"]);
    let (_, engine) = record(&s);
    for (from, to, _, stats) in engine.network.stats() {
        if (from, to) == (1, 2) {
            assert_eq!(stats.delivered, 0);
        } else {
            assert_eq!(stats.delivered, stats.sent, "{from} → {to}");
        }
    }
}

#[test]
fn bad_link_settings_name_the_field() {
    let path = scenario("helix");
    for (set, field) in [
        ("links.loss_p=1.5", "links.loss_p"),
        ("links.ge_p_bad_good=-0.1", "links.ge_p_bad_good"),
        ("links.latency_s=-1.0", "links.latency_s"),
        ("links.bitrate_bps=-5.0", "links.bitrate_bps"),
        ("links.max_range_m=-5.0", "links.max_range_m"),
        ("broadcast.threshold_m=-0.1", "broadcast.threshold_m"),
        ("broadcast.period_s=0.0", "broadcast.period_s"),
        ("links.loss=\"sometimes\"", "links.loss"),
        ("broadcast.policy=\"whenever\"", "broadcast.policy"),
        ("follower.2.neighbours.0.link.loss_p=2.0", "follower[1].neighbours[0].link.loss_p"),
    ] {
        let e = Scenario::load(&path, &[set.parse().unwrap()]).unwrap_err();
        assert_eq!(e.field, field, "{set}: {e}");
    }
}

#[test]
fn periodic_broadcast_sends_every_period() {
    let b = BroadcastParams { policy: BroadcastPolicy::Periodic, period_s: 0.1, ..BroadcastParams::default() };
    let mut net =
        Network::new(1, b, ReceiverParams::default(), DT, &[1], &[vec![0]], &[vec![(0, LinkParams::default())]]);
    for k in 0..1000 {
        net.step(k, &states(k, 10.0));
        assert_eq!(net.age(0, 0, k), Some(k % 10));
    }
    assert_eq!(net.stats()[0].3.sent, 100);
}

#[test]
fn the_link_samples_add_up_to_the_report_counts_of_every_edge() {
    // Loss, delay and a saturated bit rate together: every kind of count moves.
    let s = helix(&[
        "scenario.duration=20.0",
        "links.loss=\"bernoulli\"",
        "links.loss_p=0.2",
        "links.latency_s=0.05",
        "links.bitrate_bps=80000",
    ]);
    let (rec, engine) = record(&s);
    let stats = engine.network.stats();
    assert_eq!(rec.links.len() as u64, s.steps() * stats.len() as u64, "one sample per edge and sample");
    for (from, to, _, st) in &stats {
        let mine: Vec<_> = rec.links.iter().filter(|l| l.from == *from && l.to == *to).collect();
        assert_eq!(mine.iter().filter(|l| l.sent).count() as u64, st.sent, "{from} → {to}: sent");
        assert_eq!(mine.iter().map(|l| u64::from(l.delivered)).sum::<u64>(), st.delivered, "{from} → {to}");
        let mut ages = std::collections::BTreeMap::new();
        mine.iter().for_each(|l| *ages.entry(l.age).or_insert(0u64) += 1);
        assert_eq!(ages, st.ages, "{from} → {to}: the ages the receiver used");
        // 5 samples of latency, 2 of transmission: never fresher than 7 samples after the start.
        assert!(mine.iter().filter(|l| l.step >= 7).all(|l| l.age >= 7), "{from} → {to}");
    }
}

#[test]
fn ideal_links_record_no_link_samples_and_a_restart_resets_the_ages() {
    let (ideal, _) = record(&helix(&["scenario.duration=5.0"]));
    assert!(ideal.links.is_empty());
    // Periodic every 0.5 s and a restart of F2 at 3.02 s: from then it holds its neighbours'
    // states of that sample (age 0), whatever arrived before.
    let s = helix(&["scenario.duration=5.0", "broadcast.policy=\"periodic\"", "broadcast.period_s=0.5"]);
    let plan = muv::fleet::fault::FaultPlan {
        kills: vec!["2@3.0".parse().unwrap()],
        restarts: vec!["2@3.02".parse().unwrap()],
        ..Default::default()
    };
    let mut engine = Engine::new(&s, ControllerKind::AfxdoEt).with_faults(plan);
    let mut rec = RunRecord::new(&s.follower_ids(), s.steps());
    engine.run(&mut rec, |_| {}).unwrap();
    let into_2 = |step: u64| rec.links.iter().filter(move |l| l.to == 2 && l.step == step).map(|l| l.age);
    assert!(into_2(301).all(|a| a == 1), "{:?}", into_2(301).collect::<Vec<_>>());
    assert!(into_2(302).all(|a| a == 0), "{:?}", into_2(302).collect::<Vec<_>>());
    assert!(into_2(303).all(|a| a == 1));
    assert!(rec.links.iter().filter(|l| l.to == 1 && l.step == 302).all(|l| l.age == 2));
}

/// Delays past the run cost nothing and never wrap. With `latency_s = 1e6` a 600 s helix run's
/// network holds no packet at any sample: each is counted in flight when sent, so a sample's
/// work is its arrivals' and the run's time linear in its duration (before, every packet under
/// way was kept and scanned at every sample: 75/150/300/600 s took 0.7/3.8/18/273 s). A delay
/// beyond what a sample count holds (`latency_s = 2e17`, distance over a vanishing sound speed,
/// a vanishing bit rate) arrives never, where the arrival sample used to wrap around to now. A
/// delay within the run keeps only what arrives within it: 1 s is at most 101 packets an edge.
#[test]
fn delays_past_the_run_are_counted_not_kept_and_never_arrive_at_once() {
    let fleet = |s: &Scenario, k: u64| -> Vec<StateSample> {
        std::iter::once(0)
            .chain(s.follower_ids())
            .map(|id| StateSample { step: k, id, alive: true, ..states(k, 10.0 * f64::from(id))[0] })
            .collect()
    };
    let cases: [(&[&str], usize); 6] = [
        (&["links.latency_s=1e6"], 0),
        (&["links.latency_s=2e17"], 0),
        (&["links.sound_speed_mps=1e-300"], 0),
        (&["links.bitrate_bps=1e-300", "links.queue=fifo"], 0),
        (&["links.bitrate_bps=1e-300", "links.queue=latest"], 1),
        (&["links.latency_s=1"], 101),
    ];
    for (set, per_edge) in cases {
        let s = helix(&[&["scenario.duration=600"], set].concat());
        let mut net = s.network();
        let mut most = 0;
        let mut delivered = 0;
        for k in 0..s.steps() {
            net.step(k, &fleet(&s, k));
            delivered += net.deliveries().len();
            most = most.max(net.held());
        }
        assert!(most <= per_edge * net.edges(), "{set:?}: {most} packets held at once");
        for (from, to, _, e) in net.stats() {
            assert_eq!(e.sent, s.steps(), "{set:?}: {from} → {to}");
            assert_eq!(e.delivered + e.in_flight + e.dropped, e.sent, "{set:?}: {from} → {to}: {e:?}");
        }
        if per_edge == 101 {
            assert!(delivered > 0, "{set:?}: nothing arrived");
        } else {
            assert_eq!(delivered, 0, "{set:?}: a packet arrived");
        }
    }
    // Without the run's length (a network of its own), a delay of 2e17 s still never arrives.
    let link = LinkParams { latency_s: 2e17, ..LinkParams::default() };
    let mut net = one_edge(link);
    for k in 0..1000 {
        net.step(k, &states(k, 10.0));
        assert!(net.deliveries().is_empty(), "a packet arrived at k = {k}");
    }
}

#[test]
fn encodings_round_each_value_to_their_resolution_and_size_the_packet() {
    use muv::fleet::link::encoding::{Encoding, encode};
    let q16 = BroadcastParams::default().q16();
    assert_eq!(
        [Encoding::F64, Encoding::F32, Encoding::Q16].map(Encoding::packet_bytes),
        [muv::fleet::wire::STATE_BYTES as u32, 96, 60]
    );
    let state = StateSample {
        step: 7,
        id: 3,
        alive: true,
        eta: [123.456789, -0.001, 999.99, 0.1234567, -3.0, -40.0],
        nu: [0.3, -7.0, 1e-9, 0.02, -0.5, 2.5],
        eta_dot: [0.314159, 0.0, -0.3, 0.0, 1.0, -0.06283],
        disturbance: [1.0 / 3.0; 6],
    };
    assert_eq!(encode(&state, Encoding::F64, &q16), state);
    let f32 = encode(&state, Encoding::F32, &q16);
    for (a, b) in state.eta.iter().chain(&state.nu).zip(f32.eta.iter().chain(&f32.nu)) {
        assert_eq!(*b, f64::from(*a as f32));
    }
    let q = encode(&state, Encoding::Q16, &q16);
    assert_eq!((q.step, q.id, q.alive, q.disturbance), (state.step, state.id, state.alive, state.disturbance));
    // Within range: off by at most half a step of R / 32767; beyond it: clamped to ±R.
    let ranges = [[q16.position_m; 3], [q16.angle_rad; 3]].concat();
    for (n, &r) in ranges.iter().enumerate() {
        let v = state.eta[n];
        let want = v.clamp(-r, r);
        assert!((q.eta[n] - want).abs() <= r / 32767.0 / 2.0 + 1e-12, "η[{n}]: {v} sent as {}", q.eta[n]);
    }
    assert_eq!(q.eta[5], -q16.angle_rad, "a yaw of −40 rad is clamped to the range");
    assert_eq!(q.nu[3..], [0.02f64, -0.5, 2.0].map(|v| (v / 2.0 * 32767.0f64).round() * 2.0 / 32767.0));
    assert_eq!(q.eta_dot[1], 0.0, "0 is sent exactly");
}

#[test]
fn a_quantised_packet_is_what_the_receivers_see_and_its_size_is_the_encodings() {
    let s = helix(&["scenario.duration=5.0", "broadcast.encoding=\"q16\"", "broadcast.q16_position_m=100.0"]);
    let q16 = s.file.broadcast.q16();
    let mut engine = Engine::new(&s, ControllerKind::AfxdoEt);
    // Every sample sent and arriving at once, yet not the ideal link: the values are rounded.
    assert!(!engine.network.is_ideal());
    let mut rec = RunRecord::new(&s.follower_ids(), s.steps());
    for k in 0..s.steps() {
        engine.step(k, &mut rec).unwrap();
        let leader = rec.states.iter().rev().find(|st| st.id == 0 && st.step == k).unwrap();
        let seen = engine.network.neighbour(0, 0, k).unwrap();
        let sent = muv::fleet::link::encoding::encode(leader, muv::fleet::link::encoding::Encoding::Q16, &q16);
        assert_eq!(seen.eta, sent.as_neighbour().eta, "k = {k}");
        assert!((0..3).all(|n| (seen.eta[n] - leader.eta[n]).abs() <= 100.0 / 32767.0 / 2.0 + 1e-12));
    }
    // A 60 B packet every sample on every edge: 48 kbit/s offered.
    let reports = muv::output::report::link_reports(&engine.network.stats(), DT, 5.0);
    assert!(reports.iter().all(|r| (r.offered_bps - 48_000.0).abs() < 1e-9), "{reports:?}");
    // Written out as f64, the encoding is the default, bit for bit.
    let (a, _) = record(&helix(&["scenario.duration=5.0"]));
    let (b, eb) = record(&helix(&["scenario.duration=5.0", "broadcast.encoding=\"f64\""]));
    assert!(a == b && eb.network.is_ideal());
    for (set, field) in [
        ("broadcast.encoding=\"f16\"", "broadcast.encoding"),
        ("broadcast.q16_position_m=0.0", "broadcast.q16_position_m"),
        ("broadcast.q16_angle_rad=-1.0", "broadcast.q16_angle_rad"),
        ("broadcast.q16_speed_mps=0.0", "broadcast.q16_speed_mps"),
        ("broadcast.q16_turn_rate_radps=0.0", "broadcast.q16_turn_rate_radps"),
    ] {
        let e = Scenario::load(&scenario("helix"), &[set.parse().unwrap()]).unwrap_err();
        assert_eq!(e.field, field, "{set}: {e}");
    }
}
