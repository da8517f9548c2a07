//! What every process of a run goes through, and the one loop that takes it there:
//! [`Process::start`], [`Process::step`] until a step says [`Flow::Done`] (or a stop ends the
//! steps, for the process that heeds one), then [`Process::stop`], which is handed how the
//! steps ended, an error included, and says what the process leaves.
//!
//! The physics, a follower, a pack of followers, the monitor and the launcher are processes
//! ([`PhysicsProcess`](super::physics::PhysicsProcess),
//! [`FollowerProcess`](super::follower::FollowerProcess), [`Pack`](super::follower::Pack),
//! [`MonitorProcess`](super::monitor::MonitorProcess),
//! [`Launcher`](super::launch::Launcher)); [`run`] is the loop of each.

use std::sync::atomic::{AtomicBool, Ordering};

use crate::runtime::Flow;

/// A process of a run as its loop sees it.
///
/// `stop` is the flag the binary's signal handler raises (SIGINT, SIGTERM, SIGHUP); every
/// method that waits is handed it.
pub trait Process: Sized {
    /// What it starts from.
    type Config;
    /// Why its steps ended, when they ended without an error.
    type Ending;
    /// What it leaves once stopped.
    type Summary;
    /// What it fails with.
    type Error;

    /// What a stop seen before a step does ([`stopping`]: the flag raised, or the process that
    /// started this one dead): `Some(f)` ends the steps with `f`'s ending; `None`, the default,
    /// steps on. Only the physics ends on one: it decides when the run ends and tells the
    /// others, who wait for it so that no recording is cut short.
    const ON_STOP: Option<fn(&mut Self) -> Self::Ending> = None;

    /// Joins the run.
    fn start(cfg: Self::Config, stop: &AtomicBool) -> Result<Self, Self::Error>;

    /// One step (a sample, a wake-up, a poll): [`Flow::Done`] when the steps are over.
    fn step(&mut self, stop: &AtomicBool) -> Result<Flow<Self::Ending>, Self::Error>;

    /// Ends the process, however its steps `ended`: an error among them is the process's
    /// error, unless the process says otherwise (the physics writes its summary either way).
    fn stop(self, ended: Result<Self::Ending, Self::Error>) -> Result<Self::Summary, Self::Error>;
}

/// Runs a process from its start to its stop: [`Process::start`], [`Process::step`] until one
/// says [`Flow::Done`] or fails (or a stop is seen, for a process with
/// [`ON_STOP`](Process::ON_STOP)), [`Process::stop`] with how the steps ended.
pub fn run<P: Process>(cfg: P::Config, stop: &AtomicBool) -> Result<P::Summary, P::Error> {
    let mut process = P::start(cfg, stop)?;
    let ended = loop {
        if let Some(on_stop) = P::ON_STOP
            && stopping(stop)
        {
            break Ok(on_stop(&mut process));
        }
        match process.step(stop) {
            Ok(Flow::Continue) => {}
            Ok(Flow::Done(ending)) => break Ok(ending),
            Err(e) => break Err(e),
        }
    };
    process.stop(ended)
}

/// Whether a process must stop now: a signal raised `stop`, or the process that started it is
/// dead. Its death also arrives as SIGTERM (`PR_SET_PDEATHSIG`), but asking the kernel at every
/// step means that not even a lost signal can leave the fleet flying with nobody to gather it.
pub fn stopping(stop: &AtomicBool) -> bool {
    stop.load(Ordering::SeqCst) || crate::runtime::process::parent_gone()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Counts its steps; done at step `last`; raises the stop flag during step `raise`.
    struct Counter {
        steps: u32,
        last: u32,
        raise: Option<u32>,
        stopped_by_signal: bool,
    }

    impl Process for Counter {
        type Config = (u32, Option<u32>);
        type Ending = &'static str;
        type Summary = (u32, &'static str, bool);
        type Error = String;
        const ON_STOP: Option<fn(&mut Self) -> &'static str> = Some(|c| {
            c.stopped_by_signal = true;
            "stopped"
        });

        fn start((last, raise): (u32, Option<u32>), _stop: &AtomicBool) -> Result<Self, String> {
            Ok(Counter { steps: 0, last, raise, stopped_by_signal: false })
        }

        fn step(&mut self, stop: &AtomicBool) -> Result<Flow<&'static str>, String> {
            self.steps += 1;
            if self.raise == Some(self.steps) {
                stop.store(true, Ordering::SeqCst);
            }
            match self.steps {
                n if n == self.last => Ok(Flow::Done("done")),
                n if n > 10 => Err("too many".into()),
                _ => Ok(Flow::Continue),
            }
        }

        fn stop(self, ended: Result<&'static str, String>) -> Result<(u32, &'static str, bool), String> {
            Ok((self.steps, ended?, self.stopped_by_signal))
        }
    }

    #[test]
    fn the_loop_steps_until_done_a_stop_or_an_error_and_stop_is_told_which() {
        let run = |cfg| run::<Counter>(cfg, &AtomicBool::new(false));
        assert_eq!(run((5, None)), Ok((5, "done", false)));
        // A stop raised during a step is seen before the next one.
        assert_eq!(run((5, Some(3))), Ok((3, "stopped", true)));
        // Raised during the last step: the steps are over, none is interrupted.
        assert_eq!(run((3, Some(3))), Ok((3, "done", false)));
        assert_eq!(run((50, None)), Err("too many".into()));
    }
}
