//! The command line's words for the library's choices (laws, fault policies, graph shapes) and
//! the fault flags every running command shares. The library has no command line: its enums
//! only name themselves (`name`, `ALL`, `FromStr`), and this file makes clap flags of them.

use clap::builder::{PossibleValuesParser, TypedValueParser};

use muv::fleet::fault::{DeathPolicy, FaultAt, FaultPlan, ThrusterFault};
use muv::ipc::{Wakeup, WakeupConfig};

/// A flag's parser for one of `all`, by `name`: the help lists the names, a wrong one is a
/// usage error naming them.
pub fn choice<T: Copy + Send + Sync + 'static>(
    all: &'static [T],
    name: fn(T) -> &'static str,
) -> impl TypedValueParser<Value = T> {
    PossibleValuesParser::new(all.iter().map(|x| name(*x))).map(move |s| {
        // PossibleValuesParser has checked that `s` is one of the names.
        all.iter().copied().find(|x| name(*x) == s).unwrap_or(all[0])
    })
}

/// The fault flags of `muv run` and `muv sim` (one definition for both).
#[derive(Debug, Clone, Default, PartialEq, clap::Args)]
pub struct FaultArgs {
    /// Kill a follower at a simulated time, e.g. --kill 2@40 (repeatable): `muv run` sends
    /// SIGKILL to its process, `muv sim` stops its controller.
    #[arg(long = "kill", value_name = "FOLLOWER@SECONDS")]
    pub kills: Vec<FaultAt>,
    /// Start a killed follower again at a simulated time, e.g. --restart 2@70 (repeatable): a
    /// new process in `muv run` (lockstep waits for it to join at exactly that sample, real time
    /// takes it back when it is up), a new controller at exactly that sample in `muv sim`.
    #[arg(long = "restart", value_name = "FOLLOWER@SECONDS")]
    pub restarts: Vec<FaultAt>,
    /// Thrusters of a dead follower: off (zero, it drifts) or its last command (hold).
    #[arg(long, value_parser = choice(&DeathPolicy::ALL, DeathPolicy::name), default_value = "zero")]
    pub on_death: DeathPolicy,
    /// A thruster that fails at a simulated time, e.g. --thruster-fault 2:3@40=off (repeatable):
    /// FOLLOWER:THRUSTER@SECONDS=off|stuck|scale:X, with ,until:SECONDS for a recovery; the
    /// same as a [[thruster_fault]] table of the scenario.
    #[arg(long = "thruster-fault", value_name = "F:T@S=MODE")]
    pub thruster_faults: Vec<ThrusterFault>,
}

impl FaultArgs {
    /// The plan these flags ask for.
    pub fn plan(&self) -> FaultPlan {
        FaultPlan {
            kills: self.kills.clone(),
            restarts: self.restarts.clone(),
            on_death: self.on_death,
            thrusters: self.thruster_faults.clone(),
        }
    }
}

/// The wake-up flags of `muv run` (its roles get the settings in their configuration).
#[derive(Debug, Clone, Default, PartialEq, clap::Args)]
pub struct WakeupArgs {
    /// How the processes of a run wake each other up every sample: `futex`, a futex word in a
    /// page of shared memory every process of the run maps (one system call per wait, one
    /// wake-up for all followers), or `sockets`, iceoryx2's events over Unix datagram sockets
    /// (7 system calls per wait; the mechanism before the futex page, kept to measure against).
    /// The data travels in iceoryx2 samples either way.
    #[arg(long, value_name = "MECHANISM", value_parser = choice(&Wakeup::ALL, Wakeup::name), default_value = "futex")]
    pub wakeup: Wakeup,
    /// Spin this many µs before blocking in a wait (futex only; 0, the default, blocks at
    /// once). Only for machines with a core per process: with fewer cores a spinning process
    /// takes the time slice of the one it waits for.
    #[arg(long, value_name = "US", default_value_t = 0)]
    pub spin_us: u64,
    /// Run the physics and the followers under SCHED_FIFO at priority P (1–99), so that a woken
    /// process runs at once, ahead of whatever else the machine runs: for real-time runs on a
    /// busy machine (BENCHMARKS.md §4.6). Needs root or RLIMIT_RTPRIO; not with --spin-us.
    #[arg(long, value_name = "P")]
    pub rt_priority: Option<u8>,
}

impl WakeupArgs {
    /// The library's settings.
    pub fn config(&self) -> WakeupConfig {
        WakeupConfig {
            mechanism: self.wakeup,
            spin: std::time::Duration::from_micros(self.spin_us),
            rt_priority: self.rt_priority,
        }
    }
}

/// `--follower-cmd ID=COMMAND`: follower ID's controller is the user's program COMMAND, split
/// into words as a POSIX shell would (quotes kept together, no expansion): the same as
/// `command = [...]` in that follower's table of the scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct FollowerCmd {
    /// The follower.
    pub id: u32,
    /// The program and its arguments.
    pub argv: Vec<String>,
}

/// `KEY=COMMAND` (`form`: what the flag expects, with an example; `what`: what a key names, in
/// the error): the key, and the command split into words as a POSIX shell would, refused if it
/// names no program.
fn key_and_command<'a>(s: &'a str, form: &str, what: &str) -> Result<(&'a str, Vec<String>), String> {
    let (key, command) = s.split_once('=').ok_or_else(|| format!("`{s}`: expected {form}"))?;
    let argv = shlex::split(command).ok_or_else(|| format!("`{command}`: unbalanced quotes"))?;
    if argv.first().is_none_or(|p| p.trim().is_empty()) {
        return Err(format!("{what}{}: an empty command", key.trim()));
    }
    Ok((key, argv))
}

impl std::str::FromStr for FollowerCmd {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (id, argv) = key_and_command(s, "ID=COMMAND, e.g. 2='python3 ctrl.py'", "follower ")?;
        let id = id.trim().parse().map_err(|_| format!("`{id}`: a follower id is a whole number"))?;
        Ok(FollowerCmd { id, argv })
    }
}

/// `muv agent --allow-follower NAME=COMMAND`: a program the agent's operator allows a run to
/// ask for by name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AllowedProgram {
    /// The name a scenario's `program` gives.
    pub name: String,
    /// The program and its arguments.
    pub argv: Vec<String>,
}

impl std::str::FromStr for AllowedProgram {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (name, argv) = key_and_command(s, "NAME=COMMAND, e.g. ctrl='python3 /opt/ctrl.py'", "")?;
        if !muv::fleet::scenario::is_program_name(name) {
            return Err(format!("`{name}`: a name is 1 to 32 ASCII letters, digits, '_', '-' or '.'"));
        }
        Ok(AllowedProgram { name: name.to_owned(), argv })
    }
}

impl FollowerCmd {
    /// The scenario override it stands for (`follower.ID.command`).
    pub fn as_override(&self) -> muv::fleet::scenario::Override {
        let value = toml::Value::Array(self.argv.iter().cloned().map(toml::Value::String).collect());
        muv::fleet::scenario::Override { key: format!("follower.{}.command", self.id), value }
    }
}
