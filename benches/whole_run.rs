//! The whole 150 s helix (15 000 samples, 4 followers, `afxdo-et`) in one process without
//! output, 30 times back to back: the minimum and the median wall time. On a shared VM the
//! minimum is the steadiest estimate of the numerics' cost (criterion's `whole run` in
//! benches/fleet_step.rs measures the same work, with more spread here).
//!
//!     cargo bench --bench whole_run

use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

use muv::fleet::engine::Engine;
use muv::fleet::scenario::Scenario;
use muv::paper::control::ControllerKind;

mod common;
use common::Discard;

fn main() {
    // `cargo bench` passes `--bench`; `cargo test --benches` passes nothing: run once then.
    let runs = if std::env::args().any(|a| a == "--bench") { 30 } else { 1 };
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("topology/helix.toml");
    let scenario = Scenario::load(&path, &[]).expect("topology/helix.toml");
    let mut ms: Vec<f64> = (0..runs)
        .map(|_| {
            let mut engine = Engine::new(&scenario, ControllerKind::AfxdoEt);
            let mut sink = Discard(0.0);
            let start = Instant::now();
            engine.run(&mut sink, |_| {}).expect("the helix runs");
            black_box(sink.0);
            start.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    ms.sort_by(f64::total_cmp);
    println!("helix 150 s afxdo-et, no output, {runs} runs: min {:.1} ms, median {:.1} ms", ms[0], ms[ms.len() / 2]);
}
