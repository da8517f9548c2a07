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

/// CPU time of `clock` (`CLOCK_THREAD_CPUTIME_ID`: this thread; `CLOCK_PROCESS_CPUTIME_ID`:
/// every thread of the process), ms.
fn cpu_ms(clock: libc::clockid_t) -> f64 {
    let mut t = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime(2) writes only into `t`, which lives across the call.
    unsafe { libc::clock_gettime(clock, &mut t) };
    t.tv_sec as f64 * 1e3 + t.tv_nsec as f64 * 1e-6
}

/// One run of `scenario` into `recorder`: the loop's wall time, the CPU time of the loop's
/// thread and of the whole process (a recorder's own threads included), ms.
fn timed<R: Recorder>(scenario: &Scenario, recorder: &mut R) -> [f64; 3]
where
    R::Error: std::fmt::Debug,
{
    let mut engine = Engine::new(scenario, ControllerKind::AfxdoEt);
    let (thread, process) = (cpu_ms(libc::CLOCK_THREAD_CPUTIME_ID), cpu_ms(libc::CLOCK_PROCESS_CPUTIME_ID));
    let start = Instant::now();
    let (_, result) = engine.run_while(recorder, |_| true);
    let wall = start.elapsed().as_secs_f64() * 1e3;
    let cpu = [cpu_ms(libc::CLOCK_THREAD_CPUTIME_ID) - thread, cpu_ms(libc::CLOCK_PROCESS_CPUTIME_ID) - process];
    result.expect("the helix runs");
    [wall, cpu[0], cpu[1]]
}

fn main() {
    // `cargo bench` passes `--bench`; `cargo test --benches` passes nothing: run once then.
    let runs = if std::env::args().any(|a| a == "--bench") { 30 } else { 1 };
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("topology/helix.toml");
    let scenario = Scenario::load(&path, &[]).expect("topology/helix.toml");
    let tmp = tempfile::tempdir().expect("a temporary directory");
    let dir = RunDir::new(tmp.path());
    let cases = ["no output", "in memory (RunRecord)", "streamed to files (RunWriter)"];
    // Per case: wall, loop thread CPU, process CPU, one vector of each over the runs.
    let mut ms: Vec<[Vec<f64>; 3]> = vec![Default::default(); cases.len()];
    let mut push = |case: usize, m: [f64; 3]| (0..3).for_each(|i| ms[case][i].push(m[i]));
    for _ in 0..runs {
        let mut sink = Discard(0.0);
        push(0, timed(&scenario, &mut sink));
        black_box(sink.0);
        let mut record = RunRecord::new(&scenario.follower_ids(), scenario.steps());
        push(1, timed(&scenario, &mut record));
        black_box(&record);
        drop(record);
        let mut writer = RunWriter::create(&dir, &scenario).expect("the recordings");
        // The writer's thread finishes what it was given after the loop: its CPU counts too.
        let process = cpu_ms(libc::CLOCK_PROCESS_CPUTIME_ID);
        let mut m = timed(&scenario, &mut writer);
        writer.finish().expect("the recordings");
        m[2] = cpu_ms(libc::CLOCK_PROCESS_CPUTIME_ID) - process;
        push(2, m);
    }
    for (case, ms) in cases.iter().zip(&mut ms) {
        ms.iter_mut().for_each(|v| v.sort_by(f64::total_cmp));
        let [wall, thread, process] = &*ms;
        let mid = wall.len() / 2;
        println!(
            "helix 150 s afxdo-et, {case}, {runs} runs: wall min {:.1} ms, median {:.1} ms; CPU of the loop's thread median {:.1} ms, of the process {:.1} ms",
            wall[0], wall[mid], thread[mid], process[mid]
        );
    }
}
