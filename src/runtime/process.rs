//! The processes of a run and how they are started: every role is the one `muv` executable,
//! re-executed under the role's name.
//!
//! `cargo run` builds one binary, `cargo install` installs one, and a copied `muv` carries
//! every role with it: there is no sibling program that could be missing. Each process is still
//! named by its role — `argv[0]` is `muv-physics`, `muv-follower` or `muv-monitor`, and
//! [`name_this_process`] sets the kernel's name (`/proc/<pid>/comm`) to the same.
//!
//! A role is handed its configuration as data, not as flags: whoever starts it writes its
//! [`RoleConfig`] into the run directory (`roles/`, named by
//! [`RunDir`]), and the process's one argument says where
//! (`muv-follower --config <dir>/roles/follower-2.json`), so `ps`, `pgrep muv-follower` and
//! `pkill -9 -f 'roles/follower-2.json'` find the process of one vehicle.

use std::ffi::OsStr;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::AtomicBool;

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::{Error, WakeupError};
use crate::ipc::{RUN_ENV, RunId};
use crate::output::run_dir::RunDir;
use crate::runtime::follower::{Ending, FollowerProcess, Pack, PackConfig, paper_controller};
use crate::runtime::lifecycle;
use crate::runtime::monitor::{MonitorConfig, MonitorProcess};
use crate::runtime::physics::{PhysicsConfig, PhysicsProcess};

/// A process of a run besides the launcher.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProcessRole {
    /// Owns the vehicles' states and integrates them (one per run).
    Physics,
    /// One follower's observer, controller and trigger (one per follower).
    Follower,
    /// Counts the messages that cross shared memory (one per run).
    Monitor,
}

impl ProcessRole {
    /// Every role.
    pub const ALL: [ProcessRole; 3] = [ProcessRole::Physics, ProcessRole::Follower, ProcessRole::Monitor];

    /// The process name (`argv[0]` and `/proc/<pid>/comm`, at most 15 bytes).
    pub fn process_name(self) -> &'static str {
        match self {
            ProcessRole::Physics => "muv-physics",
            ProcessRole::Follower => "muv-follower",
            ProcessRole::Monitor => "muv-monitor",
        }
    }

    /// The hidden subcommand of `muv` that runs this role.
    pub fn subcommand(self) -> &'static str {
        match self {
            ProcessRole::Physics => "physics",
            ProcessRole::Follower => "follower",
            ProcessRole::Monitor => "monitor",
        }
    }

    /// The role whose process name is the file name of `argv0` (`…/muv-physics` → physics).
    pub fn from_argv0(argv0: &OsStr) -> Option<ProcessRole> {
        let name = Path::new(argv0).file_name()?;
        ProcessRole::ALL.into_iter().find(|r| name == r.process_name())
    }

    /// A command that starts this role for `run`: the running executable under the role's
    /// name, with the run's prefix in the environment, no standard input, and the parent's
    /// death delivered as SIGTERM (so that no process of a run outlives whoever started it).
    pub fn command(self, run: &RunId) -> Result<Command, Error> {
        // /proc/self/exe is the very file this process runs, even after a rebuild replaced or
        // removed it on disk: every process of a run is the same program.
        let exe = Path::new("/proc/self/exe");
        let mut cmd = if exe.exists() {
            Command::new(exe)
        } else {
            // Without it the role cannot be started: say which, and why (the executable is not found).
            let exe = std::env::current_exe().map_err(|source| Error::Spawn {
                role: format!("{} (cannot locate muv)", self.process_name()),
                source,
            })?;
            Command::new(exe)
        };
        cmd.arg0(self.process_name());
        of_run(&mut cmd, run);
        Ok(cmd)
    }

    /// Runs this role's process on the configuration at `config` until its run ends: names
    /// the process, reads its [`RoleConfig`], enters `SCHED_FIFO` if its wake-ups ask
    /// (`--rt-priority`; the physics and the followers are what a sample waits for, the monitor
    /// only counts) and runs it ([`lifecycle::run`]). A follower process runs one follower, or
    /// a pack of them.
    ///
    /// `stop` is raised by the binary's signal handler (SIGINT, SIGTERM, SIGHUP); only the
    /// physics acts on it (it ends the run and tells the others).
    pub fn run(self, config: &Path, stop: &AtomicBool) -> Result<(), Error> {
        name_this_process(self);
        match self {
            ProcessRole::Physics => {
                let cfg = PhysicsConfig::read(config)?;
                enter_rt_priority_of(&cfg.wakeup)?;
                lifecycle::run::<PhysicsProcess>(cfg, stop).map(drop)
            }
            ProcessRole::Follower => {
                let pack = PackConfig::read(config)?;
                // Dropped once the followers have ended, their nodes gone, however they ended.
                let _orphaned = pack.of_agent.then(crate::runtime::stale::OrphanedRun::of_this_process);
                enter_rt_priority_of(&pack.wakeup)?;
                if let [cfg] = &pack.followers()[..] {
                    let (id, controller) = (cfg.id, paper_controller(cfg)?);
                    return match lifecycle::run::<FollowerProcess>((cfg.clone(), controller), stop)? {
                        (Ending::Stopped, _) => Ok(()),
                        (Ending::PhysicsGone, _) => Err(Error::PhysicsGone { follower: id }),
                    };
                }
                let ended = lifecycle::run::<Pack>(pack, stop)?;
                match ended.iter().find(|(_, e, _)| *e == Ending::PhysicsGone) {
                    Some((id, _, _)) => Err(Error::PhysicsGone { follower: *id }),
                    None => Ok(()),
                }
            }
            ProcessRole::Monitor => lifecycle::run::<MonitorProcess>(MonitorConfig::read(config)?, stop).map(drop),
        }
    }
}

/// The flag that tells a role's process where its configuration is.
pub const CONFIG_FLAG: &str = "--config";

/// The configuration of a role's process, handed over as data: whoever starts the process
/// writes it as JSON into the run directory ([`RoleConfig::command`]), the process reads it
/// back with one typed call ([`RoleConfig::read`]). The launcher, the physics (a restarted
/// follower) and an agent (its followers) write the same types.
pub trait RoleConfig: Serialize + DeserializeOwned {
    /// The role whose process it configures.
    const ROLE: ProcessRole;

    /// Its file in its run directory ([`RunDir`] names it).
    fn file(&self) -> PathBuf;

    /// What a configuration must hold besides its fields' types, as the sentence of an error.
    fn check(&self) -> Result<(), String> {
        Ok(())
    }

    /// Writes it into its file (whole or not at all) and returns the command that starts its
    /// process in `run` on it ([`ProcessRole::command`], with [`CONFIG_FLAG`] and the file).
    fn command(&self, run: &RunId) -> Result<Command, Error> {
        let path = self.file();
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(Error::io(dir))?;
        }
        crate::runtime::write_json(&path, self)?;
        let mut cmd = Self::ROLE.command(run)?;
        cmd.arg(CONFIG_FLAG).arg(&path);
        Ok(cmd)
    }

    /// Reads the configuration at `path`: a file that is missing, unreadable or not this
    /// role's is [`Error::RoleConfig`] naming it.
    fn read(path: &Path) -> Result<Self, Error> {
        let name = Self::ROLE.process_name();
        let fail = |why: String| Error::RoleConfig { path: path.display().to_string(), why };
        let text = std::fs::read_to_string(path)
            .map_err(|e| fail(format!("cannot read this configuration of {name}: {e}")))?;
        let cfg: Self = serde_json::from_str(&text).map_err(|e| fail(format!("not a configuration of {name}: {e}")))?;
        cfg.check().map_err(|why| fail(format!("not a configuration of {name}: {why}")))?;
        Ok(cfg)
    }
}

/// What every process of a run gets, muv's roles and the user's follower programs alike: the
/// run's prefix and the launcher's pid in the environment, no standard input, and the parent's
/// death delivered as SIGTERM (so that no process of a run outlives whoever started it).
fn of_run(cmd: &mut Command, run: &RunId) {
    let parent = std::process::id();
    cmd.env(RUN_ENV, run.prefix()).env(PARENT_ENV, parent.to_string()).stdin(Stdio::null());
    // SAFETY: the closure runs in the child between fork and exec and calls only
    // async-signal-safe functions (prctl, getppid, _exit); it allocates nothing.
    unsafe {
        cmd.pre_exec(move || {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM as libc::c_ulong);
            // The parent may have died before prctl: then nobody would ever be told.
            if libc::getppid() as u32 != parent {
                libc::_exit(1);
            }
            Ok(())
        });
    }
}

/// The environment a follower program of the user's reads (docs/protocol.md): the run directory,
/// its id, the resolved scenario, the wake-up mechanism, the protocol version, and for a
/// restarted process the sample it restarts at.
pub mod env {
    /// The run directory (holds scenario.toml, where the follower writes `follower-<id>.bin`).
    pub const RUN_DIR: &str = "MUV_RUN_DIR";
    /// The follower's id in the scenario.
    pub const FOLLOWER: &str = "MUV_FOLLOWER";
    /// The resolved scenario file of the run (`<run dir>/scenario.toml`).
    pub const SCENARIO: &str = "MUV_SCENARIO";
    /// `futex` or `sockets` (`muv run --wakeup`).
    pub const WAKEUP: &str = "MUV_WAKEUP";
    /// The follower protocol this muv speaks ([`crate::ipc::PROTOCOL_VERSION`]).
    pub const PROTOCOL: &str = "MUV_PROTOCOL";
    /// The run's law (`--controller`), for a program that wants to follow it.
    pub const CONTROLLER: &str = "MUV_CONTROLLER";
    /// A restarted process: the sample it joins at (absent for a process of the start).
    pub const RESTART_AT: &str = "MUV_RESTART_AT";
    /// `ideal`: the follower reads its neighbours' states in the fleet sample; `delivered`: the links are
    /// not ideal, and it reads what they delivered to it (`link/to/<id>`).
    pub const LINKS: &str = "MUV_LINKS";
}

/// A follower whose controller is a program of the user's, as a run starts it.
#[derive(Debug, Clone, Copy)]
pub struct FollowerProgram<'a> {
    /// The follower.
    pub id: u32,
    /// The program and its arguments.
    pub command: &'a [String],
    /// The run's law (`--controller`), which the program may follow.
    pub controller: crate::paper::control::ControllerKind,
    /// How the processes of the run wake each other up.
    pub wakeup: crate::ipc::WakeupConfig,
    /// The links are not ideal: it reads what they delivered.
    pub delivered: bool,
}

impl FollowerProgram<'_> {
    /// What starts it in the run in `dir` (`restart_at`: a restarted process, joining at that
    /// sample): the program with its arguments, from the launcher's working directory, with
    /// the environment of [`mod@env`], standard output and error appended to `follower-<id>.log`
    /// of the run directory, and what every process of a run gets (the run's prefix, the
    /// parent's death as SIGTERM).
    pub fn command(&self, run: &RunId, dir: &RunDir, restart_at: Option<u64>) -> Result<Command, Error> {
        let id = self.id;
        let (program, args) = self.command.split_first().ok_or(Error::EmptyCommand { follower: id })?;
        let log_path = dir.follower_log(id);
        let log =
            std::fs::OpenOptions::new().create(true).append(true).open(&log_path).map_err(Error::io(&log_path))?;
        let err = log.try_clone().map_err(Error::io(&log_path))?;
        let mut cmd = Command::new(program);
        cmd.args(args)
            .env(env::RUN_DIR, dir.path())
            .env(env::FOLLOWER, id.to_string())
            .env(env::SCENARIO, dir.scenario())
            .env(env::WAKEUP, self.wakeup.mechanism.name())
            .env(env::PROTOCOL, crate::ipc::PROTOCOL_VERSION.to_string())
            .env(env::CONTROLLER, self.controller.name())
            .env(env::LINKS, if self.delivered { "delivered" } else { "ideal" })
            .stdout(log)
            .stderr(err);
        match restart_at {
            Some(k) => cmd.env(env::RESTART_AT, k.to_string()),
            None => cmd.env_remove(env::RESTART_AT),
        };
        of_run(&mut cmd, run);
        Ok(cmd)
    }
}

pub use crate::fleet::scenario::shown;

/// The environment variable that tells a role process the pid of the process that started it
/// (the launcher, or the physics for a restarted follower), for [`parent_gone`].
pub const PARENT_ENV: &str = "MUV_PARENT";

/// Whether the process that started this one has died. The kernel reparents an orphan (to init
/// or a subreaper), so `getppid()` then differs from the pid the parent put in [`PARENT_ENV`];
/// since the reparenting is done before the death signal of `PR_SET_PDEATHSIG` is sent, this
/// is true whenever that signal has come, and stays true should the signal be lost (blocked,
/// or caught while the handler was not yet installed). `false` for a process started without
/// [`PARENT_ENV`] (by hand, or by a muv from before it).
pub fn parent_gone() -> bool {
    static PARENT: std::sync::OnceLock<Option<u32>> = std::sync::OnceLock::new();
    let parent = *PARENT.get_or_init(|| std::env::var(PARENT_ENV).ok().and_then(|v| v.parse().ok()));
    // SAFETY: getppid(2) cannot fail and touches no memory.
    parent.is_some_and(|p| unsafe { libc::getppid() } as u32 != p)
}

/// Names the calling process after its role in the kernel (`/proc/self/comm`, what `ps -o comm`
/// and `pgrep` match), which otherwise keeps the executable's file name.
pub fn name_this_process(role: ProcessRole) {
    let mut name = [0u8; 16];
    let bytes = role.process_name().as_bytes();
    name[..bytes.len()].copy_from_slice(bytes);
    // SAFETY: PR_SET_NAME reads a NUL-terminated string of at most 16 bytes from `name`, which
    // lives across the call.
    unsafe {
        libc::prctl(libc::PR_SET_NAME, name.as_ptr() as libc::c_ulong);
    }
}

/// Waits for `child` until `until`, then kills it: a process of a run ends by itself when the
/// run does, or is ended. Returns once it is reaped.
pub fn reap_by(child: &mut std::process::Child, until: std::time::Instant) {
    loop {
        match child.try_wait() {
            Ok(Some(_)) | Err(_) => return,
            Ok(None) if std::time::Instant::now() >= until => {
                let _ = child.kill();
                let _ = child.wait();
                return;
            }
            Ok(None) => std::thread::sleep(std::time::Duration::from_millis(5)),
        }
    }
}

/// Checks `--rt-priority P` before anything starts: 1–99, never with a spin (a spinning
/// `SCHED_FIFO` process can take a CPU from everything below it), and allowed to this user
/// (root, or an `RLIMIT_RTPRIO` of at least P).
pub fn check_rt_priority(w: &crate::ipc::WakeupConfig) -> Result<(), WakeupError> {
    let Some(priority) = w.rt_priority else { return Ok(()) };
    if !(1..=99).contains(&priority) {
        return Err(WakeupError::PriorityRange { priority });
    }
    if !w.spin.is_zero() {
        return Err(WakeupError::PriorityWithSpin);
    }
    let mut limit = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
    // SAFETY: geteuid(2) cannot fail; getrlimit(2) writes only into `limit`, which lives across the call.
    let allowed = unsafe {
        libc::geteuid() == 0
            || (libc::getrlimit(libc::RLIMIT_RTPRIO, &mut limit) == 0 && limit.rlim_cur >= u64::from(priority))
    };
    if !allowed {
        return Err(WakeupError::PriorityNotAllowed { priority });
    }
    Ok(())
}

/// [`enter_rt_priority`] at the priority of `w`, if it has one.
fn enter_rt_priority_of(w: &crate::ipc::WakeupConfig) -> Result<(), WakeupError> {
    w.rt_priority.map_or(Ok(()), enter_rt_priority)
}

/// Puts the calling process under `SCHED_FIFO` at priority `p` (a role of a run started with
/// `--rt-priority`): it then runs as soon as it is woken, ahead of every ordinary process.
pub fn enter_rt_priority(priority: u8) -> Result<(), WakeupError> {
    let param = libc::sched_param { sched_priority: i32::from(priority) };
    // SAFETY: sched_setscheduler(2) on this process (pid 0) reads only `param`.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
        return Err(WakeupError::EnterFifo { priority, source: std::io::Error::last_os_error() });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn argv0_names_a_role() {
        for role in ProcessRole::ALL {
            assert!(role.process_name().len() <= 15);
            assert_eq!(ProcessRole::from_argv0(OsStr::new(role.process_name())), Some(role));
            let path = format!("/some/dir/{}", role.process_name());
            assert_eq!(ProcessRole::from_argv0(OsStr::new(&path)), Some(role));
        }
        assert_eq!(ProcessRole::from_argv0(OsStr::new("muv")), None);
        assert_eq!(ProcessRole::from_argv0(OsStr::new("target/release/muv")), None);
    }
    /// What the launcher, the physics and an agent write is what the role reads, field for
    /// field, at the file the command names; a file that is missing, of another role, or of no
    /// follower is refused naming the file.
    #[test]
    fn a_role_configuration_reads_back_as_written() {
        use crate::fleet::fault::{DeathPolicy, FaultPlan};
        use crate::ipc::{Wakeup, WakeupConfig};
        use crate::paper::control::ControllerKind;
        use crate::runtime::physics::{Pacing, join_timeout};
        use std::time::Duration;

        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("run");
        let run_dir = RunDir::new(&dir);
        let run = RunId::generate();
        let wakeup = WakeupConfig { mechanism: Wakeup::Sockets, spin: Duration::from_micros(7), rt_priority: Some(3) };
        // The file a command starts its process on, and what it holds.
        fn written<C: RoleConfig + PartialEq + std::fmt::Debug>(cfg: &C, run: &RunId) -> PathBuf {
            let cmd = cfg.command(run).unwrap();
            let args: Vec<&OsStr> = cmd.get_args().collect();
            assert_eq!(args, [OsStr::new(CONFIG_FLAG), cfg.file().as_os_str()]);
            assert_eq!(&C::read(&cfg.file()).unwrap(), cfg);
            cfg.file()
        }
        let physics = PhysicsConfig {
            dir: run_dir.clone(),
            pacing: Pacing::from_flags(Some(0.1 + 0.2), Some(7), None),
            quiet: true,
            faults: FaultPlan {
                kills: vec!["2@40.125".parse().unwrap()],
                restarts: vec!["2@1e-5".parse().unwrap()],
                on_death: DeathPolicy::Hold,
                thrusters: Vec::new(),
            },
            controller: ControllerKind::NdoDsc,
            wakeup,
            join_timeout: join_timeout(Some(1234)),
        };
        assert_eq!(written(&physics, &run), dir.join("roles/physics.json"));
        let lockstep = PhysicsConfig { pacing: Pacing::from_flags(None, None, Some(9)), ..physics.clone() };
        written(&lockstep, &run);
        let monitor = MonitorConfig { dir: run_dir.clone(), live: true, foxglove: None };
        assert_eq!(written(&monitor, &run), dir.join("roles/monitor.json"));
        let pack = PackConfig {
            dir: run_dir,
            ids: vec![3, 1, 4],
            controller: ControllerKind::AfxdoTt,
            restart_at: None,
            wakeup,
            of_agent: false,
        };
        assert_eq!(written(&pack, &run), dir.join("roles/followers-3-4.json"));
        let restart = PackConfig { ids: vec![2], restart_at: Some(700), ..pack.clone() };
        assert_eq!(written(&restart, &run), dir.join("roles/follower-2-restart-700.json"));
        assert_eq!(restart.followers()[0].restart_at, Some(700));

        let refused = |e: Error, says: &str| {
            let text = e.to_string();
            assert!(matches!(e, Error::RoleConfig { .. }) && e.exit_code() == crate::error::EXIT_USAGE, "{text}");
            assert!(text.contains(says), "{text}");
        };
        refused(
            MonitorConfig::read(&physics.file()).unwrap_err(),
            "roles/physics.json: not a configuration of muv-monitor",
        );
        refused(
            PhysicsConfig::read(&dir.join("none.json")).unwrap_err(),
            "none.json: cannot read this configuration of muv-physics",
        );
        let none = PackConfig { ids: Vec::new(), ..pack };
        crate::runtime::write_json(&none.file(), &none).unwrap();
        refused(PackConfig::read(&none.file()).unwrap_err(), "it names no follower");
    }
}
