//! `muv sim`: the whole fleet in one process, the reference of every other mode.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use crate::error::Error;
use crate::fleet::engine::Engine;
use crate::fleet::fault::{FaultAt, FaultPlan};
use crate::fleet::scenario::{Override, Scenario};
use crate::fleet::wire;
use crate::output::digest::{self, CsvViews, RunWriter};
use crate::output::report::{Fault, FaultKind, FollowerCount, MessageCount, Report, RunInfo, RunMode};
use crate::output::run_dir::{self, RunDir};
use crate::paper::control::ControllerKind;

/// A validated `muv sim` request.
#[derive(Debug, Clone)]
pub struct SimConfig {
    /// The scenario file.
    pub scenario: PathBuf,
    /// `--set` overrides.
    pub overrides: Vec<Override>,
    /// The law.
    pub controller: ControllerKind,
    /// The run directory (default `runs/<scenario>-<controller>-<time>`).
    pub out: Option<PathBuf>,
    /// No progress bar, no table.
    pub quiet: bool,
    /// Replace what a run directory given as `out` holds.
    pub force: bool,
    /// Kills and restarts of followers' controllers (no start-up delay in one process).
    pub faults: FaultPlan,
    /// The CSV views to write (`--csv`).
    pub csv: CsvViews,
}

/// What a finished run leaves: its directory and its report.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    /// The run directory.
    pub dir: PathBuf,
    /// `report.json`, parsed.
    pub report: Report,
}

impl RunOutcome {
    /// What the command ends with once the run directory is complete (figures included): a
    /// diverged run is [`Error::Diverged`] (exit code 3), naming where and when.
    pub fn verdict(&self) -> Result<(), Error> {
        self.report.diverged.clone().map_or(Ok(()), |d| Err(Error::Diverged(d)))
    }
}

/// The thrust messages the followers' events amount to (`counts`: their events), per follower
/// and per service (what `muv sim` would have sent; in `muv run` the monitor counts the real
/// ones).
pub fn logical_messages(counts: &[FollowerCount]) -> (BTreeMap<u32, MessageCount>, BTreeMap<String, MessageCount>) {
    let per_follower: BTreeMap<u32, MessageCount> = counts
        .iter()
        .map(|c| (c.id, MessageCount { count: c.events, bytes: c.events * wire::THRUST_BYTES as u64 }))
        .collect();
    let services = crate::output::report::thrust_messages(&per_follower);
    (per_follower, services)
}

/// The run-level facts of a single-process run whose followers recorded `counts` and that
/// completed `steps_run` samples (a follower's own count is less once it has been killed) with
/// the faults of `faults`.
pub fn run_info(
    scenario: &Scenario,
    kind: ControllerKind,
    counts: &[FollowerCount],
    steps_run: u64,
    faults: &FaultPlan,
    wall_s: f64,
) -> RunInfo {
    let (sent, mut messages) = logical_messages(counts);
    let state_bytes = wire::STATE_BYTES as u64;
    messages.extend(crate::output::report::state_messages(scenario, steps_run, state_bytes));
    RunInfo {
        scenario: scenario.file.scenario.name.clone(),
        controller: kind,
        mode: RunMode::Sim,
        dt: scenario.dt(),
        steps: steps_run,
        thrust_limit: scenario.vehicle.thrusters.limit,
        wall_s,
        sent,
        messages,
        edges: crate::output::report::edge_loads(scenario, counts, state_bytes),
        links: Vec::new(),
        faults: with_thruster_faults(fault_log(faults, scenario.dt()), scenario),
        interrupted: false,
        deadline_misses: 0,
        diverged: None,
        thruster_faults: crate::output::report::thruster_fault_infos(scenario),
    }
}

/// The report's `faults` of a one-process run: every kill and restart happens, and is seen, at
/// exactly its sample.
pub fn fault_log(plan: &FaultPlan, dt: f64) -> Vec<Fault> {
    let at = |f: &FaultAt| f.step(dt) as f64 * dt;
    let mut log: Vec<Fault> = plan
        .kills
        .iter()
        .map(|f| Fault {
            kind: FaultKind::Kill,
            follower: f.id,
            at_s: at(f),
            detected_at_s: Some(at(f)),
            policy: Some(plan.on_death),
            duration_s: None,
        })
        .chain(plan.restarts.iter().map(|f| Fault {
            kind: FaultKind::Restart,
            follower: f.id,
            at_s: at(f),
            detected_at_s: Some(at(f)),
            policy: None,
            duration_s: None,
        }))
        .collect();
    log.sort_by(|a, b| a.at_s.total_cmp(&b.at_s).then(a.follower.cmp(&b.follower)));
    log
}

/// `log` with the scenario's thruster faults (kind `thruster`), in time order.
pub fn with_thruster_faults(mut log: Vec<Fault>, scenario: &Scenario) -> Vec<Fault> {
    let dt = scenario.dt();
    let c = &scenario.file.controller;
    let delay = (c.diagnosis_delay_s / dt).round() * dt;
    log.extend(scenario.file.thruster_faults.iter().map(|f| {
        let at_s = f.start(dt) as f64 * dt;
        Fault {
            kind: FaultKind::Thruster,
            follower: f.follower,
            at_s,
            detected_at_s: c.fault_aware.then_some(at_s + delay),
            policy: None,
            duration_s: f.until_s.map(|_| (f.end(dt) - f.start(dt)) as f64 * dt),
        }
    }));
    log.sort_by(|a, b| a.at_s.total_cmp(&b.at_s).then(a.follower.cmp(&b.follower)));
    log
}

/// Runs a scenario in one process and writes its run directory.
pub fn run(cfg: &SimConfig) -> Result<RunOutcome, Error> {
    let mut scenario = Scenario::load(&cfg.scenario, &cfg.overrides)?;
    cfg.faults.validate(&scenario)?;
    cfg.faults.into_scenario(&mut scenario);
    let out = RunDir::for_run(cfg.out.as_deref(), &scenario, cfg.controller);
    out.prepare(&scenario, cfg.force, cfg.csv)?;
    let steps = scenario.steps();
    let mut engine = Engine::new(&scenario, cfg.controller).with_faults(cfg.faults.clone());
    // The recordings are written as the run goes: memory does not grow with its length, and a
    // run killed at any sample leaves what it recorded.
    let mut rec = RunWriter::create(&out, &scenario)?;
    let bar = crate::progress::bar(steps, cfg.quiet);
    let start = Instant::now();
    let mut steps_run = 0;
    let result = engine.run(&mut rec, |k| {
        steps_run = k + 1;
        if k % 256 == 0 {
            bar.set_position(k);
        }
    });
    let wall_s = start.elapsed().as_secs_f64();
    bar.finish_and_clear();
    let counts = rec.counts.clone();
    rec.finish()?;
    let mut info = run_info(&scenario, cfg.controller, &counts, steps_run, &cfg.faults, wall_s);
    info.links =
        crate::output::report::link_reports(&engine.network.stats(), scenario.dt(), steps_run as f64 * scenario.dt());
    // A divergence is the run's result: stated in the report, the exit code is the caller's.
    info.diverged = result.err().map(Into::into);
    let (views, skipped) = cfg.csv.resolve(&scenario);
    if let Some(why) = skipped {
        eprintln!("muv: {why}");
    }
    let report = digest::finish(&out, &scenario, &info, false, views)?;
    if !cfg.quiet {
        eprint!("{}", run_dir::summary_table(&report));
        eprintln!("run directory: {}", out.path().display());
    }
    Ok(RunOutcome { dir: out.path().to_path_buf(), report })
}
