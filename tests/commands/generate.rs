//! `muv gen`: generated scenarios load and validate, their offsets agree around every cycle,
//! their initial states sit near their slots, the same seed gives the same file, and a bad
//! request is a clear error.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use muv::fleet::engine::Engine;
use muv::fleet::generate::{
    self as fleet, ATTITUDE_JITTER, FLEET_VEHICLE_FILE, GenError, GenRequest, GraphKind, MAX_FOLLOWERS,
    POSITION_JITTER, odin_path,
};
use muv::fleet::scenario::{Scenario, ScenarioFile};
use muv::output::record::RunRecord;
use muv::paper::control::ControllerKind;

use crate::common::{scenario, source};

const SIZES: [usize; 3] = [1, 7, 64];

/// A fresh directory of its own for one test.
fn temp_dir(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("gen-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create the test directory");
    dir
}

fn request(n: usize, graph: GraphKind, seed: u64) -> GenRequest {
    GenRequest { seed, ..GenRequest::new(n, graph) }
}

/// Writes `text` to `dir/name` and loads it.
fn load_text(dir: &Path, name: &str, text: &str) -> Scenario {
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write the scenario");
    Scenario::load(&path, &[]).unwrap_or_else(|e| panic!("{name} does not load: {e}\n{text}"))
}

/// Depth of every follower: the length of the longest path from the leader (the graphs are
/// DAGs with edges from lower to higher ids only).
fn depths(file: &ScenarioFile) -> BTreeMap<u32, usize> {
    let mut depth = BTreeMap::from([(0u32, 0usize)]);
    for f in &file.followers {
        let d = f.neighbours.iter().map(|n| depth[&n.id] + 1).max().expect("at least one neighbour");
        depth.insert(f.id, d);
    }
    depth
}

/// Everything a generated file promises, beyond `Scenario::load` accepting it.
fn check_fleet(file: &ScenarioFile, req: &GenRequest) {
    let n = req.followers;
    assert_eq!(file.followers.len(), n);
    assert_eq!(file.scenario.name, format!("fleet-{}-{n}", req.graph));
    let ids: Vec<u32> = file.followers.iter().map(|f| f.id).collect();
    assert_eq!(ids, (1..=n as u32).collect::<Vec<_>>());

    // Edges only from lower ids: acyclic, and each follower reached from the leader.
    for f in &file.followers {
        assert!(!f.neighbours.is_empty(), "follower {} reads no one", f.id);
        assert!(f.neighbours.iter().all(|nb| nb.id < f.id), "follower {}: edge from a higher id", f.id);
    }
    let depth = depths(file);
    let max_depth = depth.values().copied().max().unwrap_or(0);
    match req.graph {
        GraphKind::Chain => {
            assert_eq!(max_depth, n, "chain depth");
            for f in &file.followers {
                assert_eq!(f.neighbours.iter().map(|nb| nb.id).collect::<Vec<_>>(), vec![f.id - 1]);
            }
        }
        GraphKind::Tree => {
            assert_eq!(max_depth, (n as f64 + 1.0).log2().floor() as usize, "tree depth");
            for f in &file.followers {
                assert_eq!(f.neighbours.iter().map(|nb| nb.id).collect::<Vec<_>>(), vec![(f.id - 1) / 2]);
            }
        }
        GraphKind::RandomDag => {
            for f in &file.followers {
                let k = f.neighbours.len();
                assert!((1..=3.min(f.id as usize)).contains(&k), "follower {} reads {k}", f.id);
            }
        }
    }

    // Potentials from the leader along the graph (ids ascending: parents first), then every
    // edge must agree with them: offsets consistent around every cycle.
    let mut potential: BTreeMap<u32, [f64; 6]> = BTreeMap::from([(0, [0.0; 6])]);
    for f in &file.followers {
        let first = &f.neighbours[0];
        let p = potential[&first.id];
        potential.insert(f.id, std::array::from_fn(|a| p[a] + first.offset[a]));
    }
    for f in &file.followers {
        for nb in &f.neighbours {
            let (pi, pj) = (potential[&f.id], potential[&nb.id]);
            for (a, offset) in nb.offset.iter().enumerate() {
                let want = pi[a] - pj[a];
                assert!(
                    (offset - want).abs() < 1e-9,
                    "edge {} → {}: offset[{a}] = {offset}, slots say {want}",
                    nb.id,
                    f.id
                );
            }
        }
    }

    // The slots: on the grid, distinct, never the leader's, attitude offsets 0, as `slots` says.
    let slots = fleet::slots(n, req.spacing);
    let mut seen = std::collections::BTreeSet::new();
    for f in &file.followers {
        let p = potential[&f.id];
        let slot = slots[f.id as usize - 1];
        for a in 0..3 {
            assert!((p[a] - slot[a]).abs() < 1e-9, "follower {}: slot", f.id);
            let k = p[a] / req.spacing;
            assert!((k - k.round()).abs() < 1e-9, "follower {}: off the grid", f.id);
        }
        assert_eq!(&p[3..], &[0.0; 3], "follower {}: attitude offset", f.id);
        let cell = p.map(|x| (x / req.spacing).round() as i64);
        assert_ne!(&cell[..3], &[0, 0, 0], "follower {} at the leader's slot", f.id);
        assert!(seen.insert(cell), "follower {}: slot taken twice", f.id);
    }

    // Initial states near their slots, at rest.
    let leader = file.leader.eta0();
    for f in &file.followers {
        let slot = slots[f.id as usize - 1];
        for a in 0..6 {
            let (centre, half) =
                if a < 3 { (leader[a] + slot[a], POSITION_JITTER) } else { (leader[a], ATTITUDE_JITTER) };
            assert!((f.eta0[a] - centre).abs() <= half + 1e-9, "follower {}: eta0[{a}] = {}", f.id, f.eta0[a]);
        }
        assert_eq!(f.nu0, [0.0; 6]);
    }
}

#[test]
fn every_size_and_graph_loads_and_validates() {
    let dir = temp_dir("sizes");
    // A copy of the vehicle next to the files, for the ones that name it relatively.
    std::fs::copy(source("topology/odin.toml"), dir.join("odin.toml")).expect("copy the vehicle");
    for graph in GraphKind::ALL {
        for n in SIZES {
            let req = request(n, graph, 42);
            let file = fleet::generate(&req).unwrap_or_else(|e| panic!("{graph} {n}: {e}"));
            assert_eq!(file.scenario.vehicle, odin_path());
            check_fleet(&file, &req);

            // With the default (absolute) vehicle path: loads, and reads back the same value.
            let text = fleet::to_toml(&file, &req).expect("to_toml");
            assert!(text.starts_with(&format!("# Generated by `{}`.", req.command_line())), "{text}");
            let loaded = load_text(&dir, &format!("{graph}-{n}-abs.toml"), &text);
            assert_eq!(loaded.file, file, "{graph} {n}: TOML round trip");
            assert_eq!(loaded.file.followers.len(), n);

            // With a relative vehicle path, next to a copy of the vehicle.
            let req = GenRequest { vehicle: Some(PathBuf::from("odin.toml")), ..req };
            let file = fleet::generate(&req).expect("generate with --vehicle");
            let text = fleet::to_toml(&file, &req).expect("to_toml");
            assert!(text.lines().next().is_some_and(|l| l.contains("--vehicle odin.toml")));
            let loaded = load_text(&dir, &format!("{graph}-{n}-rel.toml"), &text);
            assert_eq!(loaded.file, file);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn write_fleet_is_self_contained() {
    let dir = temp_dir("write");
    for graph in GraphKind::ALL {
        let req = request(7, graph, 3);
        let path = dir.join(graph.name()).join("fleet.toml");
        let scenario = fleet::write_fleet(&req, &path).unwrap_or_else(|e| panic!("{graph}: {e}"));
        assert_eq!(scenario.file.scenario.vehicle, PathBuf::from(FLEET_VEHICLE_FILE));
        assert!(path.with_file_name(FLEET_VEHICLE_FILE).is_file());
        check_fleet(&scenario.file, &req);
        // The same fleet as `generate`, but for the vehicle path.
        let mut generated = fleet::generate(&req).expect("generate");
        generated.scenario.vehicle = PathBuf::from(FLEET_VEHICLE_FILE);
        assert_eq!(scenario.file, generated);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn base_tables_come_from_the_base_scenario() {
    let helix = Scenario::load(&scenario("helix"), &[]).expect("helix loads");
    let file = fleet::generate(&GenRequest::new(4, GraphKind::Tree)).expect("generate");
    assert_eq!(file.leader, helix.file.leader);
    assert_eq!(file.disturbance, helix.file.disturbance);
    assert_eq!(file.observer, helix.file.observer);
    assert_eq!(file.controller, helix.file.controller);
    assert_eq!(file.ndo_dsc, helix.file.ndo_dsc);
    assert_eq!((file.scenario.dt, file.scenario.duration), (helix.file.scenario.dt, helix.file.scenario.duration));
    assert_eq!(fleet::HELIX_TOML, std::fs::read_to_string(scenario("helix")).expect("read"));

    // Another base, by path: its leader and gains, its vehicle by absolute path.
    let dubins_path = scenario("dubins");
    let dubins = Scenario::load(&dubins_path, &[]).expect("dubins loads");
    let req = GenRequest { base: Some(dubins_path.clone()), ..GenRequest::new(7, GraphKind::RandomDag) };
    let file = fleet::generate(&req).expect("generate on dubins");
    assert_eq!(file.leader, dubins.file.leader);
    assert_eq!(file.disturbance, dubins.file.disturbance);
    assert!(file.scenario.vehicle.is_absolute(), "{}", file.scenario.vehicle.display());
    let dir = temp_dir("base");
    let text = fleet::to_toml(&file, &req).expect("to_toml");
    assert!(text.contains(&format!("--base {}", dubins_path.display())));
    let loaded = load_text(&dir, "dubins-fleet.toml", &text);
    check_fleet(&loaded.file, &req);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_same_seed_gives_the_same_file() {
    for graph in GraphKind::ALL {
        let a = request(64, graph, 7);
        let first = fleet::to_toml(&fleet::generate(&a).expect("generate"), &a).expect("to_toml");
        let again = fleet::to_toml(&fleet::generate(&a).expect("generate"), &a).expect("to_toml");
        assert_eq!(first, again, "{graph}: same seed, different file");
        let b = request(64, graph, 8);
        let other = fleet::generate(&b).expect("generate");
        assert_ne!(fleet::generate(&a).expect("generate").followers, other.followers, "{graph}: seed ignored");
    }
    // The random DAG's edges depend on the seed; the fixed graphs' do not.
    assert_ne!(fleet::graph(GraphKind::RandomDag, 64, 1), fleet::graph(GraphKind::RandomDag, 64, 2));
    assert_eq!(fleet::graph(GraphKind::Chain, 64, 1), fleet::graph(GraphKind::Chain, 64, 2));
    assert_eq!(fleet::graph(GraphKind::Tree, 64, 1), fleet::graph(GraphKind::Tree, 64, 2));
    // The perturbations do not depend on the graph (their own ChaCha stream).
    let chain = fleet::generate(&request(7, GraphKind::Chain, 5)).expect("generate");
    let dag = fleet::generate(&request(7, GraphKind::RandomDag, 5)).expect("generate");
    let eta0 = |f: &ScenarioFile| f.followers.iter().map(|f| f.eta0).collect::<Vec<_>>();
    assert_eq!(eta0(&chain), eta0(&dag));
}

const PINNED: &str = "[(1, [-1.996, 4.679, 4.929, 0.021, -0.08, 0.023], [0]), \
    (2, [-0.401, 3.381, 4.888, 0.056, -0.017, -0.004], [0]), \
    (3, [0.022, 7.368, 4.536, -0.038, -0.016, -0.019], [0, 1, 2])]";

/// Pins the stream: a change of PRNG, seeding or conversion changes every generated file.
#[test]
fn the_stream_is_pinned() {
    let file = fleet::generate(&request(3, GraphKind::RandomDag, 2024)).expect("generate");
    let got: Vec<(u32, [f64; 6], Vec<u32>)> =
        file.followers.iter().map(|f| (f.id, f.eta0, f.neighbours.iter().map(|n| n.id).collect())).collect();
    let pinned = PINNED;
    assert_eq!(format!("{got:?}"), pinned);
}

#[test]
fn slots_fill_the_grid_nearest_first() {
    let s = fleet::slots(64, 2.0);
    assert_eq!(&fleet::slots(7, 2.0)[..], &s[..7], "slots must not depend on N");
    // The six nearest are the axis neighbours, the level four first.
    let mut axis: Vec<[f64; 3]> = s[..6].to_vec();
    assert!(axis[..4].iter().all(|p| p[2] == 0.0));
    axis.sort_by(|a, b| a.partial_cmp(b).expect("finite"));
    let want =
        [[-2.0, 0.0, 0.0], [0.0, -2.0, 0.0], [0.0, 0.0, -2.0], [0.0, 0.0, 2.0], [0.0, 2.0, 0.0], [2.0, 0.0, 0.0]];
    let mut want = want.to_vec();
    want.sort_by(|a, b| a.partial_cmp(b).expect("finite"));
    assert_eq!(axis, want);
    let norm = |p: &[f64; 3]| p.iter().map(|x| x * x).sum::<f64>();
    assert!(s.windows(2).all(|w| norm(&w[0]) <= norm(&w[1])), "nearest first");
    assert_eq!(fleet::slots(MAX_FOLLOWERS, 1.0).len(), MAX_FOLLOWERS);
}

#[test]
fn bad_requests_are_clear_errors() {
    let err = fleet::generate(&GenRequest::new(0, GraphKind::Chain)).expect_err("N = 0");
    assert!(matches!(err, GenError::NoFollowers));
    assert_eq!(err.to_string(), "--followers 0: a formation needs at least one follower");
    assert!(err.is_usage());

    let err = fleet::generate(&GenRequest::new(MAX_FOLLOWERS + 1, GraphKind::Tree)).expect_err("too many");
    assert!(matches!(err, GenError::TooManyFollowers(n) if n == MAX_FOLLOWERS + 1));
    assert!(err.to_string().contains(&format!("at most {MAX_FOLLOWERS}")), "{err}");
    assert!(fleet::generate(&GenRequest::new(MAX_FOLLOWERS, GraphKind::RandomDag)).is_ok());

    for spacing in [0.0, -2.0, f64::NAN, f64::INFINITY] {
        let req = GenRequest { spacing, ..GenRequest::new(3, GraphKind::Chain) };
        let err = fleet::generate(&req).expect_err("bad spacing");
        assert!(matches!(err, GenError::BadSpacing(_)), "{spacing}: {err}");
        assert!(err.to_string().starts_with(&format!("--spacing {spacing}:")), "{err}");
    }

    let err = "star".parse::<GraphKind>().expect_err("unknown graph");
    assert_eq!(err.to_string(), "unknown graph `star`: expected chain, tree or random-dag");
    assert!(err.is_usage());
    for kind in GraphKind::ALL {
        assert_eq!(kind.to_string().parse::<GraphKind>().expect("round trip"), kind);
    }

    let missing =
        GenRequest { base: Some(PathBuf::from("/nonexistent/base.toml")), ..GenRequest::new(2, GraphKind::Chain) };
    let err = fleet::generate(&missing).expect_err("missing base");
    assert!(matches!(err, GenError::Base(_)), "{err}");
    assert!(err.to_string().starts_with("base scenario: /nonexistent/base.toml"), "{err}");
}

/// The graph names as `muv gen --graph` takes them, and as they parse.
#[test]
fn the_command_line_takes_the_graph_names() {
    assert_eq!("random-dag".parse::<GraphKind>().unwrap(), GraphKind::RandomDag);
    assert!("star".parse::<GraphKind>().is_err());
    let muv = |graph: &str| crate::common::muv(["gen", "--followers", "3", "--graph", graph]);
    assert!(muv("random-dag").status.success());
    let star = muv("star");
    assert_eq!(star.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&star.stderr).contains("chain, tree, random-dag"));
}

/// A generated 7-follower fleet flies: 200 samples of the paper's controller, finite states,
/// and the formation error does not grow.
#[test]
fn a_generated_fleet_flies() {
    let dir = temp_dir("fly");
    let req = request(7, GraphKind::RandomDag, 11);
    let scenario = fleet::write_fleet(&req, &dir.join("fleet.toml")).expect("write and load");
    let mut engine = Engine::new(&scenario, ControllerKind::AfxdoEt);
    let steps = 200;
    let mut record = RunRecord::new(&scenario.follower_ids(), steps);
    for step in 0..steps {
        engine.step(step, &mut record).unwrap_or_else(|e| panic!("step {step}: {e}"));
    }
    assert_eq!(record.states.len(), steps as usize * 8);
    for s in &record.states {
        assert!(s.eta.iter().chain(&s.nu).all(|x| x.is_finite()), "step {} vehicle {}: {s:?}", s.step, s.id);
    }
    // Distance of each follower from its slot, at the start and at the end.
    let slots = fleet::slots(7, req.spacing);
    let error = |step: u64| -> f64 {
        let at = |id: u32| &record.states[step as usize * 8 + id as usize];
        (1..=7u32)
            .map(|id| {
                let (leader, me, slot) = (at(0), at(id), slots[id as usize - 1]);
                (0..3).map(|a| (me.eta[a] - leader.eta[a] - slot[a]).powi(2)).sum::<f64>().sqrt()
            })
            .fold(0.0, f64::max)
    };
    assert!(error(steps - 1) <= error(0) + 0.1, "formation error grew: {} → {}", error(0), error(steps - 1));
    let _ = std::fs::remove_dir_all(&dir);
}
