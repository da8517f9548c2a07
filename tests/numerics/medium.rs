//! The shared acoustic medium (src/fleet/link/medium.rs, mac.rs): a small case checked by
//! hand (collisions, half-duplex, range, timing), TDMA's slots, the counts adding up, the
//! seeding, refusals of bad values, and that `medium = "edges"` is the links of before.

use muv::fleet::engine::{Engine, StateSample};
use muv::fleet::link::mac::{MacParams, MacScheme};
use muv::fleet::link::{BroadcastParams, BroadcastPolicy, EdgeStats, LinkParams, Network, ReceiverParams};
use muv::fleet::scenario::{Override, Scenario};
use muv::output::record::RunRecord;
use muv::paper::control::ControllerKind;

use crate::common::scenario;

const DT: f64 = 0.01;

/// The leader, follower 1 and follower 2 on the x axis at `x`, at sample `step`.
fn line(step: u64, x: [f64; 3]) -> Vec<StateSample> {
    (0..3u32)
        .map(|id| StateSample {
            step,
            id,
            alive: true,
            eta: [x[id as usize], 0.0, 0.0, 0.0, 0.0, 0.0],
            nu: [0.0; 6],
            eta_dot: [0.0; 6],
            disturbance: [0.0; 6],
        })
        .collect()
}

/// F1 reads the leader and F2, F2 reads the leader; everyone broadcasts once a second (at
/// k = 0, 100, …); 120 B at 9600 bit/s is 0.1 s on the air; sound at 1500 m/s.
fn three(max_range_m: f64) -> Network {
    let link = LinkParams {
        bitrate_bps: 9600.0,
        packet_bytes: 120,
        sound_speed_mps: 1500.0,
        max_range_m,
        ..LinkParams::default()
    };
    let broadcast = BroadcastParams { policy: BroadcastPolicy::Periodic, period_s: 1.0, ..BroadcastParams::default() };
    let slots = [vec![0, 2], vec![0]];
    let links = [vec![(0, link), (2, link)], vec![(0, link)]];
    Network::new(3, broadcast, ReceiverParams::default(), DT, &[1, 2], &slots, &links).shared(
        3,
        &link,
        &MacParams::default(),
    )
}

/// Runs `net` for 100 samples (one broadcast each) with the vehicles at `x`: the deliveries as
/// (sample, receiver id, sender id), and the counts of the edges 0 → 1, 2 → 1, 0 → 2.
fn hundred(mut net: Network, x: [f64; 3]) -> (Vec<(u64, u32, u32)>, Vec<EdgeStats>) {
    let mut got = Vec::new();
    for k in 0..100 {
        net.step(k, &line(k, x));
        if k == 0 {
            assert_eq!(net.transmissions().len(), 3, "all three start at once");
        }
        got.extend(net.deliveries().iter().map(|d| (k, d.receiver as u32 + 1, d.packet.id)));
    }
    (got, net.stats().into_iter().map(|(_, _, _, s)| s).collect())
}

#[test]
fn a_hand_checked_channel_collides_goes_deaf_and_ends_at_its_range() {
    // L at 300 m, F1 at 0, F2 at 330 m. At F1: L's packet is on [0.2, 0.3] s, F2's on
    // [0.22, 0.32] s: they overlap, both are lost. At F2: L's packet is on [0.02, 0.12] s while
    // F2 itself transmits on [0, 0.1] s: lost to half-duplex.
    let (got, s) = hundred(three(0.0), [300.0, 0.0, 330.0]);
    assert!(got.is_empty(), "{got:?}");
    assert_eq!((s[0].collisions, s[1].collisions, s[2].half_duplex), (1, 1, 1), "{s:?}");
    assert_eq!((s[0].half_duplex, s[1].half_duplex, s[2].collisions), (0, 0, 0));
    // With a range of 320 m F1 does not hear F2 at all (not even as interference): L's packet
    // arrives alone, whole at 0.3 s, sample 30.
    let (got, s) = hundred(three(320.0), [300.0, 0.0, 330.0]);
    assert_eq!(got, vec![(30, 1, 0)]);
    assert_eq!((s[0].delivered, s[1].dropped_out_of_range, s[2].half_duplex), (1, 1, 1), "{s:?}");
    // L at 300 m, F2 at 500 m: at F1 [0.2, 0.3] and [0.333, 0.433] s do not overlap; at F2 L's
    // packet is on [0.133, 0.233] s, after F2's own transmission. All three arrive, each at
    // the first sample at or after its last bit.
    let (got, s) = hundred(three(0.0), [300.0, 0.0, 500.0]);
    assert_eq!(got, vec![(24, 2, 0), (30, 1, 0), (44, 1, 2)]);
    for e in &s {
        assert_eq!((e.sent, e.delivered, e.collisions, e.half_duplex, e.in_flight), (1, 1, 0, 0, 0), "{e:?}");
    }
}

fn helix(overrides: &[&str]) -> Scenario {
    let overrides: Vec<Override> = overrides.iter().map(|o| o.parse().unwrap()).collect();
    Scenario::load(&scenario("helix"), &overrides).unwrap()
}

fn record(scenario: &Scenario) -> (RunRecord, Engine) {
    let mut engine = Engine::new(scenario, ControllerKind::AfxdoEt);
    let mut rec = RunRecord::new(&scenario.follower_ids(), scenario.steps());
    engine.run(&mut rec, |_| {}).unwrap();
    (rec, engine)
}

/// A 2400 bit/s shared channel with sound at 1500 m/s and a 100 m range, for 30 s.
const SHARED: [&str; 5] = [
    "scenario.duration=30",
    "links.medium=\"shared\"",
    "links.bitrate_bps=2400",
    "links.sound_speed_mps=1500",
    "links.max_range_m=100",
];

#[test]
fn tdma_never_has_two_transmissions_in_one_slot_and_nothing_collides() {
    for bitrate in ["links.bitrate_bps=2400", "links.bitrate_bps=9600"] {
        let s = helix(&[&SHARED[..], &["mac.scheme=\"tdma\"", "mac.order=[3, 0, 1, 4, 2]", bitrate]].concat());
        let mut engine = Engine::new(&s, ControllerKind::AfxdoEt);
        let mut rec = RunRecord::new(&s.follower_ids(), s.steps());
        let frame = engine.network.tdma_frame().expect("a TDMA frame");
        let order = [3u32, 0, 1, 4, 2];
        let mut slots = std::collections::BTreeMap::new();
        for k in 0..s.steps() {
            engine.step(k, &mut rec).unwrap();
            for t in engine.network.transmissions() {
                let slot = frame.slot_of(k);
                assert!(slots.insert(slot, t.from).is_none(), "{bitrate}: two transmissions in slot {slot}");
                assert_eq!(order[(slot % 5) as usize], t.from, "{bitrate}: slot {slot} is not {}'s", t.from);
                assert_eq!(k % frame.slot_samples, 0, "{bitrate}: a transmission inside a slot, at k = {k}");
                // It ends within its slot, the propagation to 100 m and the guard after it.
                assert!(t.end_s + 100.0 / 1500.0 + 0.01 <= (slot + 1) as f64 * frame.slot_s(s.dt()) + 1e-9);
            }
        }
        assert!(slots.len() > 10, "{bitrate}: {} transmissions", slots.len());
        for (from, to, _, e) in engine.network.stats() {
            assert_eq!((e.collisions, e.half_duplex), (0, 0), "{bitrate}: {from} → {to}: {e:?}");
            assert!(e.delivered > 0, "{bitrate}: {from} → {to}");
        }
    }
}

#[test]
fn every_packet_offered_is_delivered_lost_or_in_flight_once() {
    for extra in [
        &["mac.scheme=\"aloha\"", "mac.p_transmit=0.05"][..],
        &["mac.scheme=\"aloha\"", "mac.p_transmit=1.0", "links.queue=\"fifo\""][..],
        &["mac.scheme=\"tdma\"", "links.loss=\"gilbert_elliott\"", "links.ge_p_good_bad=0.1", "links.ge_loss_bad=0.9"],
        &["broadcast.policy=\"event\"", "links.loss=\"bernoulli\"", "links.loss_p=0.2", "links.max_range_m=8"][..],
    ] {
        let s = helix(&[&SHARED[..], extra].concat());
        let (rec, engine) = record(&s);
        let mut collided = 0;
        for (from, to, _, e) in engine.network.stats() {
            let accounted =
                e.delivered + e.dropped + e.dropped_out_of_range + e.collisions + e.half_duplex + e.in_flight;
            assert_eq!(accounted, e.sent, "{extra:?}: {from} → {to}: {e:?}");
            collided += e.collisions;
            let mine = rec.links.iter().filter(|l| l.from == from && l.to == to);
            assert_eq!(mine.map(|l| u64::from(l.delivered)).sum::<u64>(), e.delivered, "{extra:?}: {from} → {to}");
        }
        if extra[0].contains("p_transmit=0.05") {
            assert!(collided > 0, "{extra:?}: random access never collided");
        }
        let medium = engine.network.medium_stats().unwrap();
        assert_eq!(medium.modems.len(), 5);
        assert!(medium.busy_s > 0.0 && medium.busy_s <= 30.0 + medium.airtime_s, "{medium:?}");
    }
}

#[test]
fn the_same_seed_gives_the_same_channel_and_another_seed_another() {
    // A modem tries a sample in 500: about one packet in ten seconds each, most of which arrive.
    let aloha = [&SHARED[..], &["mac.scheme=\"aloha\"", "mac.p_transmit=0.002"]].concat();
    let (a, ea) = record(&helix(&aloha));
    let (b, _) = record(&helix(&aloha));
    assert!(a == b, "one seed, two runs that differ");
    assert!(ea.network.stats().iter().all(|(_, _, _, e)| e.delivered > 0), "{:?}", ea.network.stats());
    let (c, _) = record(&helix(&[&aloha[..], &["links.seed=2"]].concat()));
    assert!(a != c, "another seed, the same run");
}

#[test]
fn medium_edges_and_no_mac_written_out_are_the_links_of_before_bit_for_bit() {
    let lossy = [
        "scenario.duration=20",
        "links.loss=\"gilbert_elliott\"",
        "links.ge_p_good_bad=0.05",
        "links.latency_s=0.03",
        "links.bitrate_bps=80000",
        "links.sound_speed_mps=1500",
    ];
    let (a, ea) = record(&helix(&lossy));
    let explicit = [&lossy[..], &["links.medium=\"edges\"", "mac.scheme=\"none\""]].concat();
    let s = helix(&explicit);
    let (b, eb) = record(&s);
    assert_eq!(a, b);
    assert_eq!(ea.network.stats(), eb.network.stats());
    assert!(!eb.network.is_shared() && eb.network.medium_stats().is_none());
    // The resolved scenario of such a run names neither key, as before they existed.
    let resolved = s.resolved_toml("odin.toml");
    assert!(!resolved.contains("medium") && !resolved.contains("[mac]"), "{resolved}");
    // A shared one says so, and reads back the same.
    let shared = helix(&[&SHARED[..], &["mac.scheme=\"tdma\""]].concat());
    let text = shared.resolved_toml("odin.toml");
    assert!(text.contains("medium = \"shared\"") && text.contains("[mac]"), "{text}");
    let back: muv::fleet::scenario::ScenarioFile = toml::from_str(&text).unwrap();
    assert_eq!(back.links, shared.file.links);
    assert_eq!(back.mac.scheme, MacScheme::Tdma);
}

#[test]
fn bad_values_of_the_medium_and_the_mac_name_the_field() {
    let path = scenario("helix");
    let shared = ["links.medium=\"shared\"", "links.bitrate_bps=2400"];
    for (sets, field) in [
        (&["links.medium=\"air\""][..], "links.medium"),
        (&["links.medium=\"shared\""][..], "links.bitrate_bps"),
        (&["mac.scheme=\"tdma\""][..], "mac.scheme"),
        (&[shared[0], shared[1], "mac.scheme=\"csma\""][..], "mac.scheme"),
        (&[shared[0], shared[1], "mac.guard_s=-0.1"][..], "mac.guard_s"),
        (&[shared[0], shared[1], "mac.p_transmit=0.0"][..], "mac.p_transmit"),
        (&[shared[0], shared[1], "mac.p_transmit=1.5"][..], "mac.p_transmit"),
        (&[shared[0], shared[1], "mac.order=[0, 1, 2, 3, 9]"][..], "mac.order"),
        (&[shared[0], shared[1], "mac.order=[0, 1, 2, 3, 3]"][..], "mac.order"),
        (&[shared[0], shared[1], "mac.order=[0, 1, 2, 4]"][..], "mac.order"),
        (&[shared[0], shared[1], "mac.scheme=\"tdma\"", "links.sound_speed_mps=1500"][..], "links.max_range_m"),
        (
            &[shared[0], shared[1], "follower.2.neighbours.0.link.bitrate_bps=9600"][..],
            "follower[1].neighbours[0].link.bitrate_bps",
        ),
        (
            &[shared[0], shared[1], "follower.2.neighbours.1.link.max_range_m=9"][..],
            "follower[1].neighbours[1].link.max_range_m",
        ),
    ] {
        let overrides: Vec<Override> = sets.iter().map(|s| s.parse().unwrap()).collect();
        let e = Scenario::load(&path, &overrides).unwrap_err();
        assert_eq!(e.field, field, "{sets:?}: {e}");
        assert!(!e.reason.is_empty());
    }
    // The loss keys may still differ per edge on a shared channel.
    let ok = [
        shared[0],
        shared[1],
        "follower.2.neighbours.0.link.loss=\"bernoulli\"",
        "follower.2.neighbours.0.link.loss_p=0.5",
    ];
    Scenario::load(&path, &ok.iter().map(|s| s.parse().unwrap()).collect::<Vec<Override>>()).unwrap();
}

#[test]
fn with_no_mac_every_sample_broadcasts_start_together_and_always_collide() {
    // Five modems free at the same samples start together: every receiver is transmitting
    // while its neighbours' packets arrive (the propagation over a few metres is far shorter
    // than the 0.56 s on the air), and hears none of them.
    let (_, engine) = record(&helix(&SHARED));
    for (from, to, _, e) in engine.network.stats() {
        assert_eq!(e.delivered, 0, "{from} → {to}: {e:?}");
        assert!(e.half_duplex > 0, "{from} → {to}: {e:?}");
    }
    let m = MacParams::default();
    assert_eq!(m.scheme, MacScheme::None);
}

#[test]
fn tdma_gives_no_slot_to_a_vehicle_left_out_of_its_order() {
    // Nobody reads F2 or F4: a frame of three slots, theirs silent.
    let s = helix(&[&SHARED[..], &["mac.scheme=\"tdma\"", "mac.order=[0, 1, 3]"]].concat());
    let mut engine = Engine::new(&s, ControllerKind::AfxdoEt);
    let mut rec = RunRecord::new(&s.follower_ids(), s.steps());
    let frame = engine.network.tdma_frame().unwrap();
    assert_eq!(frame.slots, 3);
    for k in 0..s.steps() {
        engine.step(k, &mut rec).unwrap();
        for t in engine.network.transmissions() {
            assert_eq!([0, 1, 3][(frame.slot_of(k) % 3) as usize], t.from, "k = {k}");
        }
    }
    let medium = engine.network.medium_stats().unwrap();
    let sent: Vec<u64> = medium.modems.iter().map(|m| m.transmissions).collect();
    assert!(sent[0] > 0 && sent[1] > 0 && sent[3] > 0 && sent[2] == 0 && sent[4] == 0, "{sent:?}");
    assert!(engine.network.stats().iter().all(|(_, _, _, e)| e.collisions + e.half_duplex == 0));
}
