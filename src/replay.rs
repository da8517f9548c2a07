//! `muv replay RUN_DIR --follower I`: follower I's controller run again, in one process, on the
//! inputs it had in the recorded run, and compared sample by sample with `follower-I.bin`.
//!
//! Its inputs are all in the run directory: its own state (states.bin), its neighbours' states
//! as its links delivered them (the scenario's [`Network`] run again on the recorded states: it
//! is deterministic in the scenario and the states), the samples it ran (those in
//! `follower-I.bin`: a kill or a stall is a gap) and its restarts (report.json's faults). A gap
//! that no restart ends is a stall: the controller resumes ([`Follower::resume`]) as the
//! follower process did. With nothing changed the replay is bit-identical to the recording;
//! `--set` changes the scenario (a gain) and the comparison says what differs. A fault-aware
//! follower (`controller.fault_aware`) is told of its thruster faults at the samples the run
//! told it ([`tell_diagnosis`]), from the `[[thruster_fault]]`s of the run's scenario.toml.
//!
//! A replay is open loop: the inputs are the recorded states, so a changed gain changes what the
//! controller computes and sends (τ̄, events), never the states it then reads; the figure
//! ([`ReplayOutcome::draw`], `figures/replay-f<I>.png`) shows where the two part.
//!
//! The controller's internal state (observer, filter, held command) is not recorded, so a replay
//! always runs from the first sample; `--from`/`--to` only narrow the comparison.

use std::collections::BTreeMap;
use std::path::Path;

use crate::error::Error;
use crate::fleet::engine::{FleetParams, StateSample, tell_diagnosis};
use crate::fleet::link::Network;
use crate::fleet::scenario::neighbour_slots;
use crate::fleet::scenario::{Override, Scenario};
use crate::output::plot::replay::{self as replay_figure, ReplayFigure};
use crate::output::record::RunRecord;
use crate::output::report::{FaultKind, Report};
use crate::output::run_dir::RunDir;
use crate::paper::control::{Follower, FollowerSample, NeighbourState};
use crate::paper::math::{Num, Vector6};

/// A validated `muv replay` request.
#[derive(Debug, Clone)]
pub struct ReplayConfig {
    /// The run directory.
    pub dir: RunDir,
    /// The follower whose controller is replayed.
    pub follower: u32,
    /// `--set` overrides applied to the run's resolved scenario.
    pub overrides: Vec<Override>,
    /// Compare only from this simulated time, s.
    pub from_s: Option<f64>,
    /// Compare only up to this simulated time, s.
    pub to_s: Option<f64>,
}

/// What a replay found.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReplayOutcome {
    /// Samples compared.
    pub samples: u64,
    /// Samples whose outputs differ in any bit.
    pub differing: u64,
    /// The first of them.
    pub first_divergent: Option<u64>,
    /// max |Δτ̄| over the compared samples and components, N or N·m.
    pub max_tau_bar_diff: f64,
    /// Events in the compared window: recorded, replayed.
    pub events: (u64, u64),
    /// The replayed samples, for a figure.
    pub replayed: Vec<FollowerSample>,
    /// The recorded samples of the same window.
    pub recorded: Vec<FollowerSample>,
    /// The sampling period, s.
    pub dt: f64,
    /// What was replayed, for a title: scenario, controller, follower and the changes.
    pub title: String,
}

impl ReplayOutcome {
    /// Whether the replay is the recording, bit for bit.
    pub fn identical(&self) -> bool {
        self.differing == 0
    }

    /// Draws the recorded and the replayed outputs of the window into `png`
    /// (`output::plot::replay`).
    pub fn draw(&self, follower: u32, png: &Path) -> Result<(), Error> {
        let fig = ReplayFigure {
            title: &self.title,
            follower,
            dt: self.dt,
            recorded: &self.recorded,
            replayed: &self.replayed,
            first_divergent: self.first_divergent,
        };
        Ok(replay_figure::draw(&fig, png)?)
    }
}

/// `muv replay --follower I`: replays, says what it found on `out` and, where the replay
/// differs from the recording, draws the figure (into `figure`, else the run directory's
/// `figures/`) and, with `check`, ends with [`Error::ReplayDiffers`].
pub fn run(cfg: &ReplayConfig, figure: Option<&Path>, check: bool, out: &mut impl std::io::Write) -> Result<(), Error> {
    let follower = cfg.follower;
    let o = replay(cfg)?;
    let then = "a replay reads the neighbours' states from states.bin, which has every vehicle's";
    if let Some(note) = crate::output::run_dir::missing_note(&cfg.dir, then) {
        eprintln!("{note}");
    }
    let stdout = |e| Error::Io { path: "stdout".into(), source: e };
    let Some(first) = o.first_divergent else {
        return writeln!(out, "follower {follower}: {} samples replayed, identical to the recording", o.samples)
            .map_err(stdout);
    };
    writeln!(
        out,
        "follower {follower}: {} of {} samples differ; first divergent sample {first}; events recorded {}, replayed {}; max |Δτ̄| = {:.6e}",
        o.differing, o.samples, o.events.0, o.events.1, o.max_tau_bar_diff
    )
    .map_err(stdout)?;
    let png = match figure {
        Some(path) => path.to_path_buf(),
        None => {
            std::fs::create_dir_all(cfg.dir.figures()).map_err(Error::io(&cfg.dir.figures()))?;
            cfg.dir.replay_figure(follower)
        }
    };
    o.draw(follower, &png)?;
    writeln!(out, "figure: {}", png.display()).map_err(stdout)?;
    match check {
        true => Err(Error::ReplayDiffers { follower, differing: o.differing, samples: o.samples, first }),
        false => Ok(()),
    }
}

/// Runs follower `cfg.follower`'s controller on its recorded inputs and compares.
pub fn replay(cfg: &ReplayConfig) -> Result<ReplayOutcome, Error> {
    let (report, record) = cfg.dir.read_record()?;
    let scenario = Scenario::load(&cfg.dir.scenario(), &cfg.overrides)?;
    let i = replayed_index(cfg, &scenario)?;
    if let Some(why) = report.followers.iter().find(|f| f.id == cfg.follower).and_then(|f| f.recording_missing.clone())
        && !record.followers.iter().any(|(id, _)| *id == cfg.follower)
    {
        return Err(Error::NoRecording { follower: cfg.follower, dir: cfg.dir.path().display().to_string(), why });
    }
    let params = FleetParams::new(&scenario, report.controller);
    let dt = params.control.dt;
    let recorded = Recorded::of(&record, &report, &scenario, cfg.follower, dt);
    let (from, to) = window(cfg, dt)?;
    let changes: Vec<String> = cfg.overrides.iter().map(|o| format!("{}={}", o.key, o.value)).collect();
    let mut out = ReplayOutcome {
        dt,
        title: format!(
            "{} · {} — follower F{} replayed{}",
            report.scenario,
            report.controller,
            cfg.follower,
            if changes.is_empty() { String::new() } else { format!(" with {}", changes.join(", ")) }
        ),
        ..Default::default()
    };
    replay_window(&scenario, &params, i, &recorded, (from, to), &mut out)?;
    if out.samples == 0 {
        let ran = match (recorded.samples.keys().next(), recorded.samples.keys().next_back()) {
            (Some(a), Some(b)) => {
                format!("it ran samples {a}…{b} (t = {}…{} s)", Num::sample_time(*a, dt), Num::sample_time(*b, dt))
            }
            _ => "it recorded no sample".into(),
        };
        let why = format!("follower {} has no sample in this window: {ran}", cfg.follower);
        return Err(Error::ReplayWindow { from_s: cfg.from_s, to_s: cfg.to_s, why });
    }
    Ok(out)
}

/// Where the replayed follower stands among the scenario's followers; refused for a follower
/// that is a program of the user's (not muv's to run again) or that the run did not have.
fn replayed_index(cfg: &ReplayConfig, scenario: &Scenario) -> Result<usize, Error> {
    let program = scenario.follower(cfg.follower).and_then(|f| f.program.as_deref());
    let command = match (scenario.command_of(cfg.follower), program) {
        (Some(command), _) => Some(crate::fleet::scenario::shown(command)),
        (None, Some(name)) => Some(format!("an agent's program {name}")),
        (None, None) => None,
    };
    if let Some(command) = command {
        return Err(Error::ExternalFollower { follower: cfg.follower, command, what: "muv replay --follower" });
    }
    let ids = scenario.follower_ids();
    ids.iter().position(|id| *id == cfg.follower).ok_or_else(|| Error::NotInRun {
        dir: cfg.dir.path().display().to_string(),
        follower: cfg.follower,
        ids: ids.clone(),
    })
}

/// The samples `--from`/`--to` compare, first and last (both included).
fn window(cfg: &ReplayConfig, dt: f64) -> Result<(u64, u64), Error> {
    let window = |why: String| Error::ReplayWindow { from_s: cfg.from_s, to_s: cfg.to_s, why };
    if let Some(t) = cfg.from_s.into_iter().chain(cfg.to_s).find(|t| !(t.is_finite() && *t >= 0.0)) {
        return Err(window(format!("{} s: a time of the run is a finite number ≥ 0 s", Num(t))));
    }
    let from = cfg.from_s.map_or(0, |t| (t / dt).round() as u64);
    let to = cfg.to_s.map_or(u64::MAX, |t| (t / dt).round() as u64);
    if from > to {
        return Err(window(format!("an empty window: sample {from} is after sample {to}")));
    }
    Ok((from, to))
}

/// What the run recorded that a replay reads: every sample's states in the order of
/// `Plant::states` (leader, then scenario order), the replayed follower's outputs and the samples
/// it was restarted at.
struct Recorded {
    follower: u32,
    states: BTreeMap<u64, Vec<Option<StateSample>>>,
    samples: BTreeMap<u64, FollowerSample>,
    restarts: Vec<u64>,
}

impl Recorded {
    fn of(record: &RunRecord, report: &Report, scenario: &Scenario, follower: u32, dt: f64) -> Recorded {
        let ids = scenario.follower_ids();
        let slot_of: BTreeMap<u32, usize> = std::iter::once(0).chain(ids.iter().copied()).zip(0..).collect();
        let mut states: BTreeMap<u64, Vec<Option<StateSample>>> = BTreeMap::new();
        for s in &record.states {
            let Some(slot) = slot_of.get(&s.id) else { continue };
            states.entry(s.step).or_insert_with(|| vec![None; ids.len() + 1])[*slot] = Some(*s);
        }
        let samples = record
            .followers
            .iter()
            .find(|(id, _)| *id == follower)
            .map(|(_, s)| s.iter().map(|x| (x.step, *x)).collect())
            .unwrap_or_default();
        let restarts = report
            .faults
            .iter()
            .filter(|f| f.kind == FaultKind::Restart && f.follower == follower)
            .map(|f| (f.at_s / dt).round() as u64)
            .collect();
        Recorded { follower, states, samples, restarts }
    }
}

/// Runs follower `i`'s controller on the recorded inputs up to sample `to` (restarted and
/// resumed as in the run, told of its thruster faults as in the run) and compares its outputs
/// from sample `from` on, into `out`.
fn replay_window(
    scenario: &Scenario,
    params: &FleetParams,
    i: usize,
    recorded: &Recorded,
    (from, to): (u64, u64),
    out: &mut ReplayOutcome,
) -> Result<(), Error> {
    let dt = params.control.dt;
    let slots = neighbour_slots(scenario);
    let mut network: Network = scenario.network();
    // A fault-aware follower is told of its thruster faults as in the run (the fault plan is
    // part of the resolved scenario.toml).
    let thruster_faults = &scenario.file.thruster_faults;
    let aware = params.control.controller.fault_aware && !thruster_faults.is_empty();
    let diagnosis_delay = (scenario.file.controller.diagnosis_delay_s / dt).round() as u64;

    let own0 = scenario.file.followers[i].nu0;
    let edges = scenario.edges(&scenario.file.followers[i]);
    let id = recorded.follower;
    let mut follower = Follower::new(id, edges.clone(), &params.control, &Vector6::from(own0));
    let mut states: Vec<StateSample> = Vec::with_capacity(scenario.file.followers.len() + 1);
    let mut neighbours: Vec<NeighbourState> = Vec::with_capacity(slots[i].len());
    let mut last_run: Option<(u64, Vector6)> = None;
    for (&step, sample_states) in &recorded.states {
        if step > to {
            break;
        }
        states.clear();
        // A sample whose states are not all recorded (a cut run) ends the replay there.
        if sample_states.iter().any(Option::is_none) {
            break;
        }
        states.extend(sample_states.iter().flatten());
        network.step(step, &states);
        let own = states[1 + i];
        let nu = Vector6::from(own.nu);
        if recorded.restarts.contains(&step) {
            follower = Follower::new(id, edges.clone(), &params.control, &nu);
            network.restart(i, &slots[i], &states);
        } else if let Some((k, nu_before)) = last_run
            && k + 1 != step
            && recorded.samples.contains_key(&step)
        {
            // A gap that no restart ends: the process stalled and resumed.
            follower.resume(&params.control, &nu_before, &nu);
        }
        let Some(rec) = recorded.samples.get(&step) else { continue };
        if aware {
            tell_diagnosis(&mut follower, &params.control, thruster_faults, step, diagnosis_delay);
        }
        neighbours.clear();
        neighbours.extend(
            slots[i]
                .iter()
                .enumerate()
                .map(|(m, s)| network.neighbour(i, m, step).unwrap_or_else(|| states[*s].as_neighbour())),
        );
        let eta = Vector6::from(own.eta);
        let sample = follower
            .step(&params.control, step, &eta, &nu, &neighbours)
            .map_err(|e| Error::Model { t_s: step as f64 * dt, source: e })?;
        last_run = Some((step, nu));
        if step < from {
            continue;
        }
        out.samples += 1;
        out.events.0 += rec.event as u64;
        out.events.1 += sample.event as u64;
        if !same_bits(&sample, rec) {
            out.differing += 1;
            out.first_divergent.get_or_insert(step);
        }
        for (a, b) in sample.tau_bar.iter().zip(&rec.tau_bar) {
            out.max_tau_bar_diff = out.max_tau_bar_diff.max((a - b).abs());
        }
        out.replayed.push(sample);
        out.recorded.push(*rec);
    }
    Ok(())
}

/// Bit equality of two samples (a NaN equals the same NaN: the recording is what is compared).
fn same_bits(a: &FollowerSample, b: &FollowerSample) -> bool {
    let eq = |x: &[f64], y: &[f64]| x.len() == y.len() && x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits());
    a.step == b.step
        && a.event == b.event
        && a.seq == b.seq
        && a.gamma_hat.to_bits() == b.gamma_hat.to_bits()
        && eq(&a.eta_tilde, &b.eta_tilde)
        && eq(&a.nu_tilde, &b.nu_tilde)
        && eq(&a.f_hat, &b.f_hat)
        && eq(&a.chi_c, &b.chi_c)
        && eq(&a.tau_bar, &b.tau_bar)
        && eq(&a.tau, &b.tau)
        && eq(&a.thrust, &b.thrust)
}
