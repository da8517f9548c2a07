//! One fleet step of the helix scenario (4 followers: controllers + RK4 plant), and a whole
//! 150 s run without output, in one process.

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use std::path::Path;

use muv::fleet::engine::Engine;
use muv::fleet::scenario::Scenario;
use muv::paper::control::ControllerKind;

mod common;
use common::Discard;

fn bench(c: &mut Criterion) {
    let scenario = Scenario::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("topology/helix.toml"), &[]).unwrap();
    for kind in [ControllerKind::AfxdoEt, ControllerKind::NdoDsc] {
        c.bench_function(&format!("fleet step helix {kind}"), |b| {
            let mut engine = Engine::new(&scenario, kind);
            let mut sink = Discard(0.0);
            // Warm into the steady phase, then measure steps there (time keeps advancing).
            let mut k = 0;
            for _ in 0..2000 {
                engine.step(k, &mut sink).unwrap();
                k += 1;
            }
            b.iter(|| {
                engine.step(black_box(k), &mut sink).unwrap();
                k += 1;
            });
            black_box(sink.0);
        });
    }
    let mut group = c.benchmark_group("whole run");
    group.sample_size(10);
    group.bench_function("helix 150 s afxdo-et, no output", |b| {
        b.iter(|| {
            let mut engine = Engine::new(&scenario, ControllerKind::AfxdoEt);
            let mut sink = Discard(0.0);
            engine.run(&mut sink, |_| {}).unwrap();
            black_box(sink.0)
        })
    });
    group.finish();
}

criterion_group! {
    name = benches;
    // No plots: they need system fonts, which a fresh machine lacks.
    config = Criterion::default().without_plots();
    targets = bench
}
criterion_main!(benches);
