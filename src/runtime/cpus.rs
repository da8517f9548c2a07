//! `muv run --cpus LIST`: the CPUs a run's processes may run on (docs/runtime.md §3, Placement).
//!
//! The physics, the monitor and every follower process (muv's and the user's programs) get the
//! same affinity, set in the child before it executes, so that every thread it starts inherits
//! it, and so do the followers the physics restarts. The launcher keeps its own: it sleeps
//! between polls and gathers the run once the others have ended.
//!
//! Without `--cpus`, a lockstep run of at most [`ONE_CPU_UP_TO`] follower processes puts them
//! all on one CPU ([`CpuList::default_for`]): a hand-off then never wakes a halted vCPU, which
//! on a VM is an IPI and a VM exit per hop (BENCHMARKS.md §4.7 measured the helix 1.9–5.4× faster
//! so, and 64 follower processes slower on a quiet machine); `--cpus all` leaves every run unpinned.

use std::process::Command;
use std::str::FromStr;

use rustix::thread::{CpuSet, sched_getaffinity, sched_setaffinity};

use crate::error::CpusError;

/// A set of CPUs by number, as `--cpus` gives it: `0`, `0,1`, `0-3,6` (sorted, each once); or
/// `all`, empty: wherever the kernel puts them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CpuList(Vec<usize>);

/// Follower processes (of this host) up to which a lockstep run without `--cpus` runs on one
/// CPU: measured at 4 (faster on one CPU) and 64 (not); between them, unmeasured, unpinned.
pub const ONE_CPU_UP_TO: usize = 4;

impl FromStr for CpuList {
    type Err = CpusError;

    fn from_str(s: &str) -> Result<Self, CpusError> {
        if s == "all" {
            return Ok(CpuList(Vec::new()));
        }
        let bad = |why: &str| CpusError::Syntax { value: s.into(), why: why.into() };
        let number = |n: &str| n.trim().parse::<usize>().map_err(|_| bad("CPUs are numbers, as in 0, 0,1 or 0-3"));
        let mut cpus = Vec::new();
        for part in s.split(',') {
            match part.split_once('-') {
                Some((from, to)) => {
                    let (from, to) = (number(from)?, number(to)?);
                    if from > to {
                        return Err(bad("a range goes up, as in 0-3"));
                    }
                    if to >= CpuSet::MAX_CPU {
                        return Err(CpusError::TooLarge { cpu: to, max: CpuSet::MAX_CPU - 1 });
                    }
                    cpus.extend(from..=to);
                }
                None => cpus.push(number(part)?),
            }
        }
        if let Some(cpu) = cpus.iter().find(|c| **c >= CpuSet::MAX_CPU) {
            return Err(CpusError::TooLarge { cpu: *cpu, max: CpuSet::MAX_CPU - 1 });
        }
        cpus.sort_unstable();
        cpus.dedup();
        Ok(CpuList(cpus))
    }
}

impl std::fmt::Display for CpuList {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.is_all() {
            true => f.write_str("all"),
            false => f.write_str(&shown(&self.0)),
        }
    }
}

/// CPUs as a list of ranges (`0-3,6`).
fn shown(cpus: &[usize]) -> String {
    let mut ranges: Vec<(usize, usize)> = Vec::new();
    for &c in cpus {
        match ranges.last_mut() {
            Some((_, to)) if *to + 1 == c => *to = c,
            _ => ranges.push((c, c)),
        }
    }
    let range = |(from, to): &(usize, usize)| if from == to { from.to_string() } else { format!("{from}-{to}") };
    ranges.iter().map(range).collect::<Vec<_>>().join(",")
}

impl CpuList {
    /// The CPUs, in order (none for `all`).
    pub fn cpus(&self) -> &[usize] {
        &self.0
    }

    /// `all`: no pinning.
    pub fn is_all(&self) -> bool {
        self.0.is_empty()
    }

    /// Where a run without `--cpus` puts its processes: a lockstep run of at most
    /// [`ONE_CPU_UP_TO`] follower processes on the highest-numbered CPU this process may run on
    /// (on this project's VM, CPU 0 takes more of the machine's interrupts: BENCHMARKS.md §4.7);
    /// other runs, and a machine that does not let affinity be set, unpinned (`None`).
    pub fn default_for(follower_processes: usize, lockstep: bool) -> Option<CpuList> {
        if !lockstep || follower_processes > ONE_CPU_UP_TO {
            return None;
        }
        let allowed = sched_getaffinity(None).ok()?;
        let last = (0..CpuSet::MAX_CPU).rev().find(|c| allowed.is_set(*c))?;
        let one = CpuList(vec![last]);
        one.check().is_ok().then_some(one)
    }

    /// Checks, before anything of the run exists, that its processes can be confined to these
    /// CPUs: each is one this process may run on (its own affinity, which a container or
    /// `taskset` narrows), and the kernel lets affinity be set here.
    pub fn check(&self) -> Result<(), CpusError> {
        if self.is_all() {
            return Ok(());
        }
        let allowed = sched_getaffinity(None).map_err(|e| CpusError::Unavailable { source: e.into() })?;
        let mine: Vec<usize> = (0..CpuSet::MAX_CPU).filter(|c| allowed.is_set(*c)).collect();
        if let Some(cpu) = self.0.iter().find(|c| !allowed.is_set(**c)) {
            return Err(CpusError::NotAllowed { cpu: *cpu, allowed: shown(&mine) });
        }
        // Setting the affinity it has changes nothing, and fails where setting any would.
        sched_setaffinity(None, &allowed).map_err(|e| CpusError::Unavailable { source: e.into() })
    }

    /// Has `cmd`'s process start on these CPUs.
    pub fn confine(&self, cmd: &mut Command) {
        use std::os::unix::process::CommandExt;
        let mut set = CpuSet::new();
        self.0.iter().for_each(|c| set.set(*c));
        // SAFETY: the closure runs in the child between fork and exec; it makes one system call
        // (sched_setaffinity(2) on the calling thread, through rustix) on a set built before the
        // fork, and allocates nothing.
        unsafe {
            cmd.pre_exec(move || sched_setaffinity(None, &set).map_err(std::io::Error::from));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lists_and_ranges_parse_sorted_once() {
        let parse = |s: &str| s.parse::<CpuList>().map(|l| l.cpus().to_vec());
        assert_eq!(parse("0").unwrap(), [0]);
        assert_eq!(parse("1,0").unwrap(), [0, 1]);
        assert_eq!(parse("0-1").unwrap(), [0, 1]);
        assert_eq!(parse("0-3,6,2").unwrap(), [0, 1, 2, 3, 6]);
        assert_eq!("0-3,6".parse::<CpuList>().unwrap().to_string(), "0-3,6");
        assert!("all".parse::<CpuList>().unwrap().is_all());
        assert_eq!("all".parse::<CpuList>().unwrap().to_string(), "all");
        for bad in ["", "a", "1-", "3-1", "0,,1", "-1"] {
            assert!(matches!(parse(bad), Err(CpusError::Syntax { .. })), "{bad}");
        }
        assert!(matches!(parse("100000"), Err(CpusError::TooLarge { cpu: 100000, .. })));
    }

    #[test]
    fn small_lockstep_fleets_default_to_one_cpu() {
        assert_eq!(CpuList::default_for(ONE_CPU_UP_TO + 1, true), None);
        assert_eq!(CpuList::default_for(1, false), None);
        let one = CpuList::default_for(ONE_CPU_UP_TO, true).expect("affinity can be set here");
        assert_eq!(one.cpus().len(), 1);
        one.check().unwrap();
    }

    #[test]
    fn a_cpu_this_process_may_not_use_is_refused() {
        let last = CpuSet::MAX_CPU - 1;
        let e = CpuList(vec![last]).check().unwrap_err();
        assert!(matches!(e, CpusError::NotAllowed { cpu, .. } if cpu == last), "{e}");
    }
}
