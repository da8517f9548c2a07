//! What the launcher of `muv run` reads of a run's recordings to say what happened (the counts,
//! stalls and samples of its `RunInfo`), read as the recordings stream: a follower's log one
//! record at a time, never a run held in memory. The report's metrics and the views come from
//! [`super::digest::finish`], as in `muv sim`.

use std::collections::BTreeMap;

use serde::de::DeserializeOwned;

use super::record::{self, EventRow, RecordError, Records};
use super::report::{Fault, FaultKind, FollowerCount};
use super::run_dir::RunDir;
use muv_fleet::engine::StateSample;
use muv_fleet::fault::DeathPolicy;
use muv_fleet::scenario::Scenario;
use muv_paper::control::FollowerSample;

/// The stalls of one follower's log, found as its samples stream in: the log jumping over at
/// least `min_missed` samples without a new process (whose first sample is always an event with
/// sequence number 1) starting there. In lockstep the physics waits for every live follower, so
/// only real time has them.
#[derive(Debug, Clone)]
pub struct StallMeter {
    follower: u32,
    dt: f64,
    min_missed: u64,
    last: Option<u64>,
    stalls: Vec<Fault>,
}

impl StallMeter {
    /// The meter of follower `follower`, sampled every `dt` s.
    pub fn new(follower: u32, dt: f64, min_missed: u64) -> Self {
        StallMeter { follower, dt, min_missed, last: None, stalls: Vec::new() }
    }

    /// The follower's next sample (in log order).
    pub fn push(&mut self, next: &FollowerSample) {
        let restarted = next.event && next.seq == 1;
        if let Some(last) = self.last.filter(|last| next.step > last + self.min_missed && !restarted) {
            let missed = next.step - last - 1;
            self.stalls.push(Fault {
                kind: FaultKind::Stall,
                follower: self.follower,
                at_s: (last + 1) as f64 * self.dt,
                detected_at_s: Some(next.step as f64 * self.dt),
                policy: Some(DeathPolicy::Hold),
                duration_s: Some(missed as f64 * self.dt),
            });
        }
        self.last = Some(next.step);
    }

    /// The stalls found so far, in log order (a live view logs each once it is found).
    pub fn found(&self) -> &[Fault] {
        &self.stalls
    }

    /// The stalls found, in log order.
    pub fn finish(self) -> Vec<Fault> {
        self.stalls
    }
}

/// What the followers' logs say: per follower (scenario order) the samples it ran and the
/// commands its event flags say it sent, and every stall.
#[derive(Debug, Clone, Default)]
pub struct FollowerLogs {
    /// Per follower, scenario order.
    pub counts: Vec<FollowerCount>,
    /// Every follower's stalls ([`StallMeter`]), follower by follower.
    pub stalls: Vec<Fault>,
}

/// The records of a process's recording: none when the process died before it wrote its file
/// (its death is in the report), an error when the file is there but does not read.
fn records<T: DeserializeOwned>(path: &std::path::Path) -> Result<Option<Records<T>>, RecordError> {
    match Records::open(path) {
        Err(RecordError::Io { source, .. }) if source.kind() == std::io::ErrorKind::NotFound => Ok(None),
        open => open.map(Some),
    }
}

/// Reads every `follower-<i>.bin` of the run once: their counts and stalls (a stall misses at
/// least `min_missed` samples of `dt` s).
pub fn follower_logs(dir: &RunDir, scenario: &Scenario, dt: f64, min_missed: u64) -> Result<FollowerLogs, RecordError> {
    let mut logs = FollowerLogs::default();
    for id in scenario.follower_ids() {
        let mut count = FollowerCount { id, samples: 0, events: 0 };
        let mut stalls = StallMeter::new(id, dt, min_missed);
        for s in records::<FollowerSample>(&dir.follower_bin(id))?.into_iter().flatten() {
            let s = s?;
            count.samples += 1;
            count.events += u64::from(s.event);
            stalls.push(&s);
        }
        logs.counts.push(count);
        logs.stalls.extend(stalls.finish());
    }
    Ok(logs)
}

/// The whole samples `states.bin` holds (one record per vehicle each), from the count of record
/// bytes in its header: the file itself is not read, so the physics may be writing it. A
/// recording of a physics that died holds part of its last sample until
/// [`RunDir::trim_recordings`] cuts it to whole records: then this is how far the physics got.
/// 0 without the file.
pub fn whole_samples(dir: &RunDir, scenario: &Scenario) -> Result<u64, RecordError> {
    let Some(bytes) = record::recorded_bytes(&dir.states_bin())? else {
        return Ok(0);
    };
    let vehicles: Vec<u32> = std::iter::once(0).chain(scenario.follower_ids()).collect();
    samples_in(bytes as u64, &vehicles, scenario.steps())
}

/// How many whole samples of at most `steps` fill `bytes` record bytes of `states.bin`, a
/// sample being one record per vehicle of `vehicles` (ids, the leader's 0 first).
///
/// A record's length depends on the sample only through the encoding of its step (a varint:
/// the same over long runs of steps), so the samples are counted run by run, each run's end
/// found by bisection.
fn samples_in(bytes: u64, vehicles: &[u32], steps: u64) -> Result<u64, RecordError> {
    let step_len = |k: u64| record::encoded_len(&k).map(|l| l as u64);
    let mut rest = 0;
    for &id in vehicles {
        let sample = StateSample {
            step: 0,
            id,
            alive: true,
            eta: [0.0; 6],
            nu: [0.0; 6],
            eta_dot: [0.0; 6],
            disturbance: [0.0; 6],
        };
        rest += record::encoded_len(&sample)? as u64 - step_len(0)?;
    }
    let (mut k, mut left) = (0, bytes);
    while k < steps {
        let len = step_len(k)?;
        let sample_len = rest + vehicles.len() as u64 * len;
        // The steps k..end encode their step in `len` bytes.
        let (mut lo, mut end) = (k, steps);
        while end - lo > 1 {
            let mid = lo + (end - lo) / 2;
            if step_len(mid)? == len { lo = mid } else { end = mid }
        }
        let fit = left / sample_len;
        if fit < end - k {
            return Ok(k + fit);
        }
        left -= (end - k) * sample_len;
        k = end;
    }
    Ok(k)
}

/// The transmissions `events.bin` holds per follower; `None` when it holds none (a monitor that
/// died before it recorded any: the followers' flags say them).
pub fn recorded_events(dir: &RunDir) -> Result<Option<BTreeMap<u32, u64>>, RecordError> {
    let mut per: BTreeMap<u32, u64> = BTreeMap::new();
    for e in records::<EventRow>(&dir.events_bin())?.into_iter().flatten() {
        *per.entry(e?.follower).or_default() += 1;
    }
    Ok((!per.is_empty()).then_some(per))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_header_count_says_how_many_whole_samples_a_recording_holds() {
        // Steps across the varint boundary at 251, ids of one and three bytes.
        let vehicles = [0u32, 3, 300];
        let mut lens = Vec::new();
        for step in 0..300u64 {
            let len: usize = vehicles
                .iter()
                .map(|&id| {
                    let s = StateSample {
                        step,
                        id,
                        alive: step % 2 == 0,
                        eta: [1.5; 6],
                        nu: [-2.0; 6],
                        eta_dot: [0.25; 6],
                        disturbance: [3.0; 6],
                    };
                    record::encoded_len(&s).unwrap()
                })
                .sum();
            lens.push(len as u64);
        }
        let mut total = 0;
        for (k, len) in lens.iter().enumerate() {
            assert_eq!(samples_in(total, &vehicles, 300).unwrap(), k as u64);
            assert_eq!(samples_in(total + len - 1, &vehicles, 300).unwrap(), k as u64);
            total += len;
        }
        assert_eq!(samples_in(total, &vehicles, 300).unwrap(), 300);
        assert_eq!(samples_in(total * 2, &vehicles, 300).unwrap(), 300);
    }

    fn sample(step: u64, event: bool, seq: u64) -> FollowerSample {
        FollowerSample {
            step,
            eta_tilde: [0.0; 6],
            nu_tilde: [0.0; 6],
            f_hat: [0.0; 6],
            gamma_hat: 0.0,
            chi_c: [0.0; 6],
            tau_bar: [0.0; 6],
            tau: [0.0; 6],
            thrust: [0.0; 8],
            event,
            seq,
        }
    }

    #[test]
    fn a_gap_in_a_log_is_a_stall_unless_a_new_process_starts_there() {
        let log = [
            sample(0, true, 1),
            sample(1, false, 1),
            // 2..=12 missed by the same process (seq goes on): a stall of 11 samples.
            sample(13, true, 2),
            sample(14, false, 2),
            // Killed, and a new process from 40 (its first command is number 1): no stall.
            sample(40, true, 1),
            // 2 missed: too short to be a stall at a threshold of 5.
            sample(43, false, 1),
        ];
        let stalls = |min_missed| {
            let mut meter = StallMeter::new(2, 0.01, min_missed);
            log.iter().for_each(|s| meter.push(s));
            meter.finish()
        };
        let s = stalls(5);
        assert_eq!(s.len(), 1, "{s:?}");
        assert_eq!((s[0].kind, s[0].follower), (FaultKind::Stall, 2));
        assert_eq!((s[0].at_s, s[0].detected_at_s), (0.02, Some(0.13)));
        assert!((s[0].duration_s.unwrap() - 0.11).abs() < 1e-12);
        assert_eq!(stalls(1).len(), 2);
    }
}
