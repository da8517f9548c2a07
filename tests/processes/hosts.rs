//! Several hosts on one machine: an agent (`muv agent`) in an iceoryx2 domain of its own,
//! joined to the run's host over loopback TCP (Zenoh), runs some followers of a `muv run`.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use crate::common::{MUV, alive, deaths, muv, muv_into_ok, muv_ok, processes, report, scenario, serial, shm_files};

/// A free TCP port on loopback (bound, read, released: the agent binds it right after).
pub(crate) fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// A `muv agent` process, killed with the test should the test fail.
pub(crate) struct Agent {
    child: Child,
    pub(crate) endpoint: String,
    // Its work directory (and its standard error, agent.err), removed with the test.
    work: tempfile::TempDir,
}

impl Agent {
    pub(crate) fn start(name: &str) -> Agent {
        Agent::start_with(name, Command::new(MUV), format!("tcp/127.0.0.1:{}", free_port()))
    }

    /// An agent started by `muv` (a command that runs it, as `ip netns exec NS muv`) listening
    /// on `endpoint`.
    pub(crate) fn start_with(name: &str, muv: Command, endpoint: String) -> Agent {
        Agent::start_args(name, muv, endpoint, &[])
    }

    /// The same with more flags of `muv agent` (`--tls DIR`, `--allow-follower …`, limits).
    pub(crate) fn start_args(name: &str, mut muv: Command, endpoint: String, extra: &[&str]) -> Agent {
        let work = tempfile::tempdir().unwrap();
        let err = std::fs::File::create(work.path().join("agent.err")).unwrap();
        let mut child = muv
            .args(["agent", "--quiet", "--name", name, "--listen", &endpoint, "--work"])
            .arg(work.path().join("runs"))
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(err)
            .spawn()
            .unwrap();
        // It says where it listens once it serves.
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
        let said = std::fs::read_to_string(work.path().join("agent.err")).unwrap_or_default();
        assert!(line.contains("listening on"), "agent said {line:?}, {said}");
        Agent { child, endpoint, work }
    }

    /// What it said on standard error so far.
    pub(crate) fn stderr(&self) -> String {
        std::fs::read_to_string(self.work.path().join("agent.err")).unwrap_or_default()
    }

    pub(crate) fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Ctrl-C, and its exit status.
    pub(crate) fn interrupt(mut self) -> std::process::ExitStatus {
        unsafe { libc::kill(self.child.id() as i32, libc::SIGINT) };
        let until = Instant::now() + Duration::from_secs(10);
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                return status;
            }
            assert!(Instant::now() < until, "the agent did not end on Ctrl-C");
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Agent {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The shared-memory files of the run in `dir` (its prefix is in processes.json) and of every
/// domain `agent` made (a prefix starts with `muv` and its creator's pid in base 36): other
/// tests' runs on the machine do not count.
pub(crate) fn files_of(dir: Option<&Path>, agent: u32) -> Vec<String> {
    let mut prefixes = vec![format!("muv{}_", base36(agent))];
    if let Some(dir) = dir {
        prefixes.push(processes(dir)["prefix"].as_str().unwrap().to_owned());
    }
    shm_files().into_iter().filter(|f| prefixes.iter().any(|p| f.starts_with(p.as_str()))).collect()
}

fn base36(mut v: u32) -> String {
    let mut out = Vec::new();
    loop {
        out.push(b"0123456789abcdefghijklmnopqrstuvwxyz"[(v % 36) as usize]);
        v /= 36;
        if v == 0 {
            break;
        }
    }
    out.reverse();
    String::from_utf8(out).unwrap()
}

pub(crate) fn run_args<'a>(agent: &'a Agent, out: &'a Path, extra: &[&'a str]) -> Vec<String> {
    let mut v: Vec<String> = vec!["run".into(), scenario("helix").to_str().unwrap().into()];
    v.extend(["--connect".into(), agent.endpoint.clone(), "--out".into(), out.display().to_string()]);
    v.extend(["--quiet".into(), "--no-plot".into()]);
    v.extend(extra.iter().map(|s| s.to_string()));
    v
}

/// Waits until processes.json names the remote followers; returns (id, pid) of each.
pub(crate) fn remote_pids(dir: &Path) -> Vec<(u32, u32)> {
    let until = Instant::now() + Duration::from_secs(20);
    loop {
        if let Ok(text) = std::fs::read_to_string(dir.join("processes.json"))
            && let Ok(p) = serde_json::from_str::<serde_json::Value>(&text)
            && let Some(remote) = p["remote_followers"].as_object()
        {
            return remote.iter().map(|(id, v)| (id.parse().unwrap(), v["pid"].as_u64().unwrap() as u32)).collect();
        }
        assert!(Instant::now() < until, "no remote followers in processes.json");
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn parent_of(pid: u32) -> Option<u32> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    stat.rsplit_once(") ")?.1.split(' ').nth(1)?.parse().ok()
}

pub(crate) fn wait_for(child: &mut Child, limit: Duration) -> std::process::ExitStatus {
    let until = Instant::now() + limit;
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        assert!(Instant::now() < until, "muv run did not end within {limit:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

pub(crate) fn sim(out: &Path, set: &str) -> Output {
    muv_into_ok(["sim", scenario("helix").to_str().unwrap(), "--set", set], out)
}

#[test]
fn followers_on_another_host_equal_sim_and_are_the_agents_children() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let (run, reference) = (tmp.path().join("run"), tmp.path().join("sim"));
    let agent = Agent::start("hosts-b1");
    let set = "scenario.duration=20";
    let mut launcher =
        Command::new(MUV).args(run_args(&agent, &run, &["--place", "3,4@hosts-b1", "--set", set])).spawn().unwrap();
    let remote = remote_pids(&run);
    assert_eq!(remote.iter().map(|(id, _)| *id).collect::<Vec<_>>(), vec![3, 4]);
    for (id, pid) in &remote {
        // Read while the run runs: a remote follower is the agent's child, not the launcher's.
        if let Some(parent) = parent_of(*pid) {
            assert_eq!(parent, agent.pid(), "follower {id} (pid {pid}) is not the agent's child");
        }
    }
    let local = processes(&run)["followers"].as_object().unwrap().keys().cloned().collect::<Vec<_>>();
    assert_eq!(local, vec!["1", "2"], "the launcher started only the local followers");
    assert!(wait_for(&mut launcher, Duration::from_secs(120)).success());
    sim(&reference, set);
    for f in ["states.csv", "events.csv", "follower-1.csv", "follower-2.csv", "follower-3.csv", "follower-4.csv"] {
        let (a, b) = (std::fs::read(run.join(f)).unwrap(), std::fs::read(reference.join(f)).unwrap());
        assert!(a == b, "{f} differs between muv run across two hosts and muv sim");
    }
    let (rr, rs) = (report(&run), report(&reference));
    assert_eq!(rr["followers"], rs["followers"]);
    let hosts = rr["runtime"]["hosts"].as_array().unwrap();
    assert_eq!(hosts.len(), 1);
    let h = &hosts[0];
    assert_eq!(h["agent"], "hosts-b1");
    assert_eq!(h["followers"], serde_json::json!([3, 4]));
    let steps = rr["steps"].as_u64().unwrap();
    // One message per sample down (and the stop), one per follower and sample up (and hellos).
    assert!(h["messages_to"].as_u64().unwrap() >= steps, "{h}");
    assert!(h["messages_from"].as_u64().unwrap() >= 2 * steps, "{h}");
    assert!(h["bytes_to"].as_u64().unwrap() > steps * 100, "{h}");
    assert!(h["round_trip_us"][0].as_f64().unwrap() > 0.0, "{h}");
    for (_, pid) in &remote {
        assert!(!alive(*pid), "remote follower {pid} outlived the run");
    }
    // `muv report` shows what crossed.
    let table = muv(["report", run.to_str().unwrap()]);
    let table = String::from_utf8_lossy(&table.stdout);
    assert!(table.contains("hosts (docs/runtime.md §7)") && table.contains("hosts-b1 ("), "{table}");
    // The agent lives on, and holds nothing of the finished run in either domain.
    assert_eq!(files_of(Some(&run), agent.pid()), Vec::<String>::new(), "files left in /dev/shm or /tmp/iceoryx2");
    assert!(agent.interrupt().success(), "the agent's Ctrl-C exit");
}

#[test]
fn an_agent_killed_in_a_realtime_run_is_the_death_of_its_followers() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let agent = Agent::start("hosts-b2");
    let args = run_args(&agent, &run, &["--place", "3,4@hosts-b2", "--set", "scenario.duration=10", "--realtime", "2"]);
    let launched = Instant::now();
    let mut launcher = Command::new(MUV).args(args).spawn().unwrap();
    let remote = remote_pids(&run);
    std::thread::sleep(Duration::from_millis(1500));
    // The physics started after the launch: at most this much simulated time has passed.
    let killed_by_s = 2.0 * launched.elapsed().as_secs_f64();
    unsafe { libc::kill(agent.pid() as i32, libc::SIGKILL) };
    assert!(wait_for(&mut launcher, Duration::from_secs(60)).success(), "the run must finish");
    let r = report(&run);
    let deaths: Vec<(u64, f64, f64)> = r["faults"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| f["kind"] == "death")
        .map(|f| (f["follower"].as_u64().unwrap(), f["at_s"].as_f64().unwrap(), f["detected_at_s"].as_f64().unwrap()))
        .collect();
    let mut dead: Vec<u64> = deaths.iter().map(|d| d.0).collect();
    dead.sort_unstable();
    assert_eq!(dead, vec![3, 4], "{}", r["faults"]);
    // Detected within 1 s of wall time (2 s of simulated time at factor 2) of the kill.
    assert!(deaths.iter().all(|d| d.2 <= killed_by_s + 2.0), "killed by t = {killed_by_s} s: {deaths:?}");
    assert_eq!(r["steps"].as_u64().unwrap(), 1000, "the run goes on to its end");
    // The followers did not run on as orphans.
    let until = Instant::now() + Duration::from_secs(3);
    while remote.iter().any(|(_, p)| alive(*p)) && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(20));
    }
    for (id, pid) in &remote {
        assert!(!alive(*pid), "follower {id} (pid {pid}) outlived its agent");
    }
    // Their recordings did not come back: the report says so, where they are, and counts
    // their commands as the monitor saw them, not as 0.
    for f in &r["followers"].as_array().unwrap()[2..] {
        let why = f["recording_missing"].as_str().unwrap_or_else(|| panic!("follower {}: {f}", f["id"]));
        assert!(why.contains("agent hosts-b2") && why.contains("work directory"), "{why}");
        assert!(f["events"].as_u64().unwrap() > 0 && f["events"] == f["messages_sent"], "{f}");
    }
    assert!(r["followers"][0].get("recording_missing").is_none());
    // The last of the killed agent's followers removed its domain: nothing is left to clean.
    assert_eq!(files_of(Some(&run), agent.pid()), Vec::<String>::new(), "files left in /dev/shm or /tmp/iceoryx2");
}

#[test]
fn a_remote_follower_killed_mid_run_is_detected_and_the_run_finishes() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let agent = Agent::start("hosts-b3");
    let args = run_args(&agent, &run, &["--place", "3@hosts-b3", "--set", "scenario.duration=60"]);
    let mut launcher = Command::new(MUV).args(args).spawn().unwrap();
    let remote = remote_pids(&run);
    std::thread::sleep(Duration::from_millis(700));
    unsafe { libc::kill(remote[0].1 as i32, libc::SIGKILL) };
    assert!(wait_for(&mut launcher, Duration::from_secs(120)).success());
    let r = report(&run);
    let deaths = deaths(&r);
    assert_eq!(deaths, vec![3], "{}", r["faults"]);
    assert_eq!(r["steps"].as_u64().unwrap(), 6000, "the run goes on to its end");
    // The agent handed back what follower 3 recorded before it died.
    assert!(std::fs::metadata(run.join("follower-3.bin")).unwrap().len() > 0);
    assert_eq!(files_of(Some(&run), agent.pid()), Vec::<String>::new(), "files left in /dev/shm or /tmp/iceoryx2");
    assert!(agent.interrupt().success());
}

pub(crate) fn refused(args: &[String], what: &str) -> String {
    let out = muv(args);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(2), "{what}: {stderr}");
    stderr
}

#[test]
fn bad_hosts_input_is_refused_before_anything_starts() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let agent = Agent::start("hosts-b4");
    let out = |n: &str| -> PathBuf { tmp.path().join(n) };
    let e = refused(&run_args(&agent, &out("a"), &["--place", "3@nosuch"]), "an unknown agent");
    assert!(e.contains("no agent named nosuch") && e.contains("hosts-b4"), "{e}");
    let mut unreachable = run_args(&agent, &out("b"), &["--place", "3@hosts-b4"]);
    let dead_end = format!("tcp/127.0.0.1:{}", free_port());
    unreachable[3] = dead_end.clone();
    let e = refused(&unreachable, "an unreachable endpoint");
    assert!(e.contains("cannot reach") && e.contains(&dead_end), "{e}");
    let e = refused(&run_args(&agent, &out("c"), &["--place", "9@hosts-b4"]), "an unknown follower");
    assert!(e.contains("no follower 9"), "{e}");
    let e = refused(&run_args(&agent, &out("d"), &["--place", "3@hosts-b4", "--kill", "3@5"]), "a remote kill");
    assert!(e.contains("--kill"), "{e}");
    let e = refused(&run_args(&agent, &out("e"), &["--place", "3@hosts-b4", "--wakeup", "sockets"]), "sockets");
    assert!(e.contains("futex"), "{e}");
    let mut no_connect = run_args(&agent, &out("f"), &["--place", "3@hosts-b4"]);
    no_connect.drain(2..4);
    let e = refused(&no_connect, "--place without --connect");
    assert!(e.contains("--connect"), "{e}");
    for n in ["a", "b", "c", "d", "e", "f"] {
        assert!(!out(n).exists(), "a refused run left its directory {n}");
    }
    let e = refused(
        &["agent".into(), "--name".into(), "no/slash".into(), "--listen".into(), agent.endpoint.clone()],
        "a bad name",
    );
    assert!(e.contains("agent name"), "{e}");
    assert_eq!(files_of(None, agent.pid()), Vec::<String>::new(), "files left in /dev/shm or /tmp/iceoryx2");
    assert!(agent.interrupt().success());
}

#[test]
fn an_agent_refuses_a_scenario_whose_hash_differs() {
    use muv::net::wire::{PROTOCOL, StartReply, StartRequest};
    let _s = serial();
    let agent = Agent::start("hosts-b5");
    let plain = muv::net::Security::Plain { insecure: false };
    let session =
        muv::net::open_session(&[], std::slice::from_ref(&agent.endpoint), Duration::from_secs(5), &plain).unwrap();
    let text = std::fs::read_to_string(scenario("helix")).unwrap();
    let request = StartRequest {
        protocol: PROTOCOL,
        run: "muvtest_hash".into(),
        scenario_toml: text,
        vehicle_toml: String::new(),
        hash: 12345,
        followers: vec![3],
        controller: muv::paper::control::ControllerKind::AfxdoEt,
        spin_us: 0,
    };
    // The agent's queryable may take a moment to be known to a new session.
    let until = Instant::now() + Duration::from_secs(10);
    let reply = loop {
        match muv::runtime::hosts::bridge::request_start(&session, "hosts-b5", &request).unwrap() {
            Some(r) => break r,
            None if Instant::now() < until => std::thread::sleep(Duration::from_millis(100)),
            None => panic!("the agent never answered"),
        }
    };
    match reply {
        StartReply::Refused(why) => assert!(why.to_string().contains("hash"), "{why}"),
        other => panic!("a wrong hash was accepted: {other:?}"),
    }
    drop(session);
    assert!(agent.interrupt().success());
}

#[test]
fn ctrl_c_ends_an_agent_and_every_follower_it_started() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let agent = Agent::start("hosts-b6");
    let args = run_args(&agent, &run, &["--place", "2,4@hosts-b6", "--set", "scenario.duration=8", "--realtime", "2"]);
    let mut launcher = Command::new(MUV).args(args).spawn().unwrap();
    let remote = remote_pids(&run);
    std::thread::sleep(Duration::from_millis(1200));
    let agent_pid = agent.pid();
    let status = agent.interrupt();
    assert!(status.success(), "the agent's exit on Ctrl-C: {status}");
    for (id, pid) in &remote {
        assert!(!alive(*pid), "follower {id} (pid {pid}) outlived its agent's Ctrl-C");
    }
    assert!(wait_for(&mut launcher, Duration::from_secs(60)).success(), "the run must finish");
    let r = report(&run);
    let mut dead = deaths(&r);
    // Found in the same sample or one apart: in either order.
    dead.sort_unstable();
    assert_eq!(dead, vec![2, 4], "{}", r["faults"]);
    // The agent removed its run's domain before it went; the launcher its own.
    assert_eq!(files_of(Some(&run), agent_pid), Vec::<String>::new(), "files left in /dev/shm or /tmp/iceoryx2");
}

/// `kill -9` of a launcher whose followers 3 and 4 run on an agent: nobody fetches their
/// recordings, which the agent keeps in its work directory. `muv report DIR` rebuilds the report
/// saying so of each (`recording_missing`, with the monitor's count of its commands, not 0);
/// `muv export` and `muv replay` work on the rest of the fleet, naming the followers left out,
/// and a replay of follower 3 is refused saying why.
#[test]
fn a_launcher_killed_with_followers_on_an_agent_is_rebuilt_saying_their_recordings_are_missing() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let agent = Agent::start("hosts-b7");
    let args = run_args(&agent, &run, &["--place", "3,4@hosts-b7", "--set", "scenario.duration=20", "--realtime", "2"]);
    let mut launcher = Command::new(MUV).args(args).spawn().unwrap();
    let remote = remote_pids(&run);
    std::thread::sleep(Duration::from_millis(2500));
    unsafe { libc::kill(launcher.id() as i32, libc::SIGKILL) };
    launcher.wait().unwrap();
    // The agent ends the run whose launcher it lost, after Zenoh's lease.
    let until = Instant::now() + Duration::from_secs(10);
    while remote.iter().any(|(_, p)| alive(*p)) && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(20));
    }
    let local = processes(&run);
    let pids = ["physics", "monitor"].iter().map(|k| local[k].as_u64().unwrap() as u32);
    let pids: Vec<u32> =
        pids.chain(local["followers"].as_object().unwrap().values().map(|v| v.as_u64().unwrap() as u32)).collect();
    while pids.iter().any(|p| alive(*p)) && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(20));
    }
    let name = local["prefix"].as_str().unwrap().trim_end_matches('_').to_owned();
    assert!(
        agent.work.path().join("runs").join(&name).join("follower-3.bin").is_file(),
        "the agent did not keep follower 3's recording"
    );

    let out = Command::new(MUV).arg("report").arg(&run).output().unwrap();
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success() && stderr.contains("rebuilt"), "{stderr}");
    assert!(
        stderr.contains("follower 3 has no recording") && stderr.contains("follower 4 has no recording"),
        "{stderr}"
    );
    assert!(stdout.contains("**No recording:**") && stdout.contains("F3, F4"), "{stdout}");
    let r = report(&run);
    for f in &r["followers"].as_array().unwrap()[2..] {
        let why = f["recording_missing"].as_str().unwrap_or_else(|| panic!("follower {}: {f}", f["id"]));
        assert!(why.contains("agent hosts-b7") && why.contains("launcher died") && why.contains(&name), "{why}");
        assert!(f["events"].as_u64().unwrap() > 0 && f["events"] == f["messages_sent"], "{f}");
    }
    for f in &r["followers"].as_array().unwrap()[..2] {
        assert!(f.get("recording_missing").is_none() && f["steps_run"].as_u64().unwrap() > 0, "{f}");
    }

    let mcap = tmp.path().join("run.mcap");
    let out = Command::new(MUV).arg("export").arg(&run).arg("--mcap").arg(&mcap).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && mcap.is_file(), "{stderr}");
    assert!(stderr.contains("followers [3, 4] have no recording"), "{stderr}");
    let out = Command::new(MUV).arg("replay").arg(&run).args(["--follower", "1"]).output().unwrap();
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success() && stdout.contains("identical to the recording"), "{stdout}{stderr}");
    assert!(stderr.contains("followers [3, 4] have no recording"), "{stderr}");
    let out = Command::new(MUV).arg("replay").arg(&run).args(["--follower", "3"]).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("follower 3 has no recording to replay") && stderr.contains("hosts-b7"), "{stderr}");

    // The killed launcher's own files are a dead run's (`muv clean`); the agent's domain is gone.
    let clean = Command::new(MUV).arg("clean").output().unwrap();
    assert!(clean.status.success(), "{}", String::from_utf8_lossy(&clean.stderr));
    assert_eq!(files_of(Some(&run), agent.pid()), Vec::<String>::new(), "files left in /dev/shm or /tmp/iceoryx2");
    assert!(agent.interrupt().success());
}

/// Two network namespaces joined by a veth pair, as scripts/netns.sh makes them: two "hosts"
/// with network stacks of their own (the machine's shared memory is still one). Removed when
/// dropped. `None`, said on stderr, where they cannot be made (not root, no `ip`).
struct Netns {
    a: String,
    b: String,
}

impl Netns {
    const ADDR_A: &str = "10.232.0.1";
    const ADDR_B: &str = "10.232.0.2";

    fn up() -> Option<Netns> {
        let tag = std::process::id();
        let ip = |args: &[&str]| Command::new("ip").args(args).output().is_ok_and(|o| o.status.success());
        let (a, b) = (format!("muv-ta-{tag}"), format!("muv-tb-{tag}"));
        if !ip(&["netns", "add", &a]) {
            eprintln!("skipped: cannot create a network namespace (root and ip needed)");
            return None;
        }
        let ns = Netns { a, b };
        let (va, vb) = (format!("mta{tag}"), format!("mtb{tag}"));
        let (cidr_a, cidr_b) = (format!("{}/24", Netns::ADDR_A), format!("{}/24", Netns::ADDR_B));
        let steps: [&[&str]; 10] = [
            &["netns", "add", &ns.b],
            &["link", "add", &va, "type", "veth", "peer", "name", &vb],
            &["link", "set", &va, "netns", &ns.a],
            &["link", "set", &vb, "netns", &ns.b],
            &["-n", &ns.a, "addr", "add", &cidr_a, "dev", &va],
            &["-n", &ns.b, "addr", "add", &cidr_b, "dev", &vb],
            &["-n", &ns.a, "link", "set", "lo", "up"],
            &["-n", &ns.b, "link", "set", "lo", "up"],
            &["-n", &ns.a, "link", "set", &va, "up"],
            &["-n", &ns.b, "link", "set", &vb, "up"],
        ];
        for args in steps {
            assert!(ip(args), "ip {}", args.join(" "));
        }
        Some(ns)
    }

    /// `muv` in namespace `ns`: `ip netns exec` execs it, so the child's pid is muv's.
    fn muv(ns: &str) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", ns, MUV]);
        c
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        // The veth pair goes with its namespaces.
        for ns in [&self.a, &self.b] {
            let _ = Command::new("ip").args(["netns", "del", ns]).output();
        }
    }
}

/// An agent `kill -9`ed in the middle of a run, each "host" in a network namespace of its own:
/// the run finishes (exit 0, the deaths in its report), and what it had in shared memory is
/// gone when it has — the launcher's domain and the agent's, whose last follower to end removed
/// it — without `muv clean`.
#[test]
fn an_agent_killed_outright_leaves_nothing_of_the_finished_run_in_shared_memory() {
    let _s = serial();
    let Some(ns) = Netns::up() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    // Off loopback, every link is mutual TLS.
    let pki = tmp.path().join("pki");
    muv_ok(["certs", pki.to_str().unwrap(), "--name", "launcher", "--name", "hosts-b8"]);
    let (mine, its) = (pki.join("launcher"), pki.join("hosts-b8"));
    let endpoint = format!("tls/{}:7447", Netns::ADDR_B);
    let agent = Agent::start_args("hosts-b8", Netns::muv(&ns.b), endpoint, &["--tls", its.to_str().unwrap()]);
    let extra = ["--place", "3,4@hosts-b8", "--set", "scenario.duration=10", "--realtime", "2", "--tls"];
    let mut args = run_args(&agent, &run, &extra);
    args.push(mine.display().to_string());
    let mut launcher = Netns::muv(&ns.a).args(args).spawn().unwrap();
    let remote = remote_pids(&run);
    std::thread::sleep(Duration::from_millis(1500));
    unsafe { libc::kill(agent.pid() as i32, libc::SIGKILL) };
    assert!(wait_for(&mut launcher, Duration::from_secs(60)).success(), "the run must finish");
    let r = report(&run);
    let mut dead = deaths(&r);
    dead.sort_unstable();
    assert_eq!(dead, vec![3, 4], "{}", r["faults"]);
    for (id, pid) in &remote {
        assert!(!alive(*pid), "follower {id} (pid {pid}) outlived the run");
    }
    assert_eq!(files_of(Some(&run), agent.pid()), Vec::<String>::new(), "files left in /dev/shm or /tmp/iceoryx2");
}
