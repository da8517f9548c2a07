//! The whole 150 s helix (15 000 samples, 4 followers, `afxdo-et`) in one process, 30 times
//! back to back: the minimum and the median wall time of the loop, by what records it — nothing
//! (the numerics alone), a [`RunRecord`] in memory (what `muv sweep` and the `muv sim` before the
//! streaming record did), and the [`RunWriter`] of `muv sim` (the recordings streamed to files in
//! a temporary directory). The three cases alternate run by run, so that the VM's drift falls
//! on each alike. On a shared VM the minimum is the steadiest estimate (criterion's `whole run`
//! in benches/fleet_step.rs measures the first case, with more spread here).
//!
//!     cargo bench --bench whole_run

use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

use muv::fleet::engine::{Engine, Recorder};
use muv::fleet::scenario::Scenario;
use muv::output::digest::RunWriter;
use muv::output::record::RunRecord;
use muv::output::run_dir::RunDir;
use muv::paper::control::ControllerKind;

mod common;
use common::Discard;

/// The loop's wall time, ms, of one run of `scenario` into `recorder`.
fn timed<R: Recorder>(scenario: &Scenario, recorder: &mut R) -> f64
where
    R::Error: std::fmt::Debug,
{
    let mut engine = Engine::new(scenario, ControllerKind::AfxdoEt);
    let start = Instant::now();
    let (_, result) = engine.run_while(recorder, |_| true);
    let ms = start.elapsed().as_secs_f64() * 1e3;
    result.expect("the helix runs");
    ms
}

fn main() {
    // `cargo bench` passes `--bench`; `cargo test --benches` passes nothing: run once then.
    let runs = if std::env::args().any(|a| a == "--bench") { 30 } else { 1 };
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("topology/helix.toml");
    let scenario = Scenario::load(&path, &[]).expect("topology/helix.toml");
    let tmp = tempfile::tempdir().expect("a temporary directory");
    let dir = RunDir::new(tmp.path());
    let cases = ["no output", "in memory (RunRecord)", "streamed to files (RunWriter)"];
    let mut ms: Vec<Vec<f64>> = vec![Vec::new(); cases.len()];
    for _ in 0..runs {
        let mut sink = Discard(0.0);
        ms[0].push(timed(&scenario, &mut sink));
        black_box(sink.0);
        let mut record = RunRecord::new(&scenario.follower_ids(), scenario.steps());
        ms[1].push(timed(&scenario, &mut record));
        black_box(&record);
        drop(record);
        let mut writer = RunWriter::create(&dir, &scenario).expect("the recordings");
        ms[2].push(timed(&scenario, &mut writer));
        writer.finish().expect("the recordings");
    }
    for (case, ms) in cases.iter().zip(&mut ms) {
        ms.sort_by(f64::total_cmp);
        println!(
            "helix 150 s afxdo-et, {case}, {runs} runs: min {:.1} ms, median {:.1} ms",
            ms[0],
            ms[ms.len() / 2]
        );
    }
}
