//! Several hosts, and nobody else: mutual TLS between a launcher and its agents with the
//! fleet's certificates (`muv certs`), agents that refuse plain TCP off loopback unless told
//! `--insecure`, run only the programs their operator allowed, and keep to their limits.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use muv::net::Security;
use muv::net::wire::{PROTOCOL, Refusal, StartReply, StartRequest};

use super::hosts::{Agent, files_of, free_port, refused, run_args, sim, wait_for};
use crate::common::{MUV, alive, muv, muv_ok, python, report, scenario, serial, source};

/// The fleet's authority in `dir` and credentials for each of `names` (dir/NAME/).
fn certs(dir: &Path, names: &[&str]) -> PathBuf {
    let mut args = vec!["certs".to_string(), dir.display().to_string()];
    for n in names {
        args.extend(["--name".to_string(), n.to_string()]);
    }
    muv_ok(&args);
    dir.to_path_buf()
}

/// An agent serving mutual TLS on loopback with its credentials of `pki`.
fn tls_agent(name: &str, pki: &Path, extra: &[&str]) -> Agent {
    let creds = pki.join(name);
    let mut args = vec!["--tls", creds.to_str().unwrap()];
    args.extend(extra);
    Agent::start_args(name, Command::new(MUV), format!("tls/127.0.0.1:{}", free_port()), &args)
}

/// `muv run` of the helix against `agent` with the credentials in `creds`.
fn tls_run(agent: &Agent, out: &Path, creds: &Path, extra: &[&str]) -> Vec<String> {
    let mut v = run_args(agent, out, extra);
    v.extend(["--tls".to_string(), creds.display().to_string()]);
    v
}

/// The same endpoint over plain TCP (a TLS agent's port, spoken to without TLS).
fn as_tcp(endpoint: &str) -> String {
    endpoint.replacen("tls/", "tcp/", 1)
}

/// A start request whose scenario is the helix's as `muv run` resolves it, with `overrides`
/// (a request a launcher would never send, made by hand as an attacker with a session would).
fn request(run: &str, followers: Vec<u32>, overrides: &[&str]) -> StartRequest {
    let overrides: Vec<muv::fleet::scenario::Override> = overrides.iter().map(|o| o.parse().unwrap()).collect();
    let s = muv::fleet::scenario::Scenario::load(&scenario("helix"), &overrides).unwrap();
    let scenario_toml = s.resolved_toml(muv::output::run_dir::RunDir::VEHICLE);
    StartRequest {
        protocol: PROTOCOL,
        run: run.into(),
        hash: muv::runtime::scenario_hash(scenario_toml.as_bytes()),
        scenario_toml,
        vehicle_toml: s.vehicle_toml(),
        followers,
        controller: muv::paper::control::ControllerKind::AfxdoEt,
        spin_us: 0,
    }
}

/// Asks `agent` to start `req` from `session`, retrying while the agent is not yet known to it.
fn ask(session: &muv::net::zenoh::Session, agent: &str, req: &StartRequest) -> StartReply {
    let until = Instant::now() + Duration::from_secs(10);
    loop {
        match muv::runtime::hosts::bridge::request_start(session, agent, req).unwrap() {
            Some(r) => return r,
            None if Instant::now() < until => std::thread::sleep(Duration::from_millis(100)),
            None => panic!("agent {agent} never answered"),
        }
    }
}

fn plain_session(endpoint: &str) -> muv::net::zenoh::Session {
    let plain = Security::Plain { insecure: false };
    muv::net::open_session(&[], &[endpoint.to_owned()], Duration::from_secs(5), &plain).unwrap()
}

#[test]
fn with_the_fleets_certificates_the_helix_across_hosts_equals_sim_and_no_outsider_gets_in() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let pki = certs(&tmp.path().join("pki"), &["launcher", "trust-b1"]);
    let foreign = certs(&tmp.path().join("other-ca"), &["launcher"]);
    let agent = tls_agent("trust-b1", &pki, &[]);
    let (run, reference) = (tmp.path().join("run"), tmp.path().join("sim"));
    let set = "scenario.duration=20";
    let args = tls_run(&agent, &run, &pki.join("launcher"), &["--place", "3,4@trust-b1", "--set", set]);
    let mut launcher = Command::new(MUV).args(args).spawn().unwrap();
    // While it runs, peers without a certificate of the fleet's authority cannot even open a
    // session with the agent (the launcher listens on nothing): what they would publish as
    // states or commands of the run has no way in.
    let outsiders = [
        (as_tcp(&agent.endpoint), Security::Plain { insecure: false }),
        (
            agent.endpoint.clone(),
            Security::Tls(muv::net::security::TlsFiles::from_dir(&foreign.join("launcher")).unwrap()),
        ),
    ];
    for (endpoint, security) in &outsiders {
        let opened = muv::net::open_session(&[], std::slice::from_ref(endpoint), Duration::from_secs(2), security);
        assert!(opened.is_err(), "a peer without the fleet's certificate opened a session on {endpoint}");
    }
    assert!(wait_for(&mut launcher, Duration::from_secs(120)).success());
    sim(&reference, set);
    for f in ["states.csv", "events.csv", "follower-1.csv", "follower-2.csv", "follower-3.csv", "follower-4.csv"] {
        let (a, b) = (std::fs::read(run.join(f)).unwrap(), std::fs::read(reference.join(f)).unwrap());
        assert!(a == b, "{f} differs between muv run over mutual TLS and muv sim");
    }
    let h = &report(&run)["runtime"]["hosts"][0];
    assert_eq!(
        (&h["authenticated"], &h["encrypted"], &h["agent_insecure"]),
        (&true.into(), &true.into(), &false.into())
    );
    let table = muv(["report", run.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&table.stdout).contains("| mutual TLS |"), "{table:?}");
    let said = agent.stderr();
    assert!(
        said.contains("muv agent trust-b1: refused a connection"),
        "the agent said nothing of the outsiders: {said}"
    );
    assert_eq!(files_of(Some(&run), agent.pid()), Vec::<String>::new(), "files left in /dev/shm or /tmp/iceoryx2");
    assert!(agent.interrupt().success());
}

#[test]
fn a_launcher_without_the_right_credentials_is_refused_on_both_sides_before_anything_starts() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let pki = certs(&tmp.path().join("pki"), &["launcher", "trust-b2"]);
    let foreign = certs(&tmp.path().join("other-ca"), &["launcher"]);
    // Signed by the fleet's authority, but it expired yesterday.
    muv::net::certs::make(&pki, &["expired".into()], muv::net::certs::Validity::relative(-10, -1)).unwrap();
    let agent = tls_agent("trust-b2", &pki, &[]);
    let out = |n: &str| tmp.path().join(n);
    let place = ["--place", "3,4@trust-b2"];

    let mut plain = run_args(&agent, &out("plain"), &place);
    plain[3] = as_tcp(&agent.endpoint);
    let e = refused(&plain, "plain TCP to a TLS agent");
    assert!(e.contains("cannot reach"), "{e}");
    for (name, creds) in [("foreign", foreign.join("launcher")), ("expired", pki.join("expired"))] {
        let e = refused(&tls_run(&agent, &out(name), &creds, &place), name);
        assert!(e.contains("cannot reach") && e.contains("TLS handshake"), "{name}: {e}");
    }
    let e = refused(&run_args(&agent, &out("none"), &place), "a tls/ endpoint without --tls");
    assert!(e.contains("needs credentials"), "{e}");
    for n in ["plain", "foreign", "expired", "none"] {
        assert!(!out(n).exists(), "a refused run left its directory {n}");
    }
    let said = agent.stderr();
    assert!(said.matches("refused a connection").count() >= 3, "the agent said nothing of the refusals: {said}");
    assert!(!said.contains("started"), "{said}");
    assert_eq!(files_of(None, agent.pid()), Vec::<String>::new(), "files left in /dev/shm or /tmp/iceoryx2");
    assert!(agent.interrupt().success());
}

#[test]
fn off_loopback_an_agent_needs_credentials_or_says_it_is_insecure() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let pki = certs(&tmp.path().join("pki"), &["trust-b3"]);
    let creds = pki.join("trust-b3");
    let agent_refused = |extra: &[&str]| {
        let mut args = vec!["agent", "--name", "trust-b3"];
        args.extend(extra);
        refused(&args.iter().map(|s| s.to_string()).collect::<Vec<_>>(), &extra.join(" "))
    };
    let any = format!("tcp/0.0.0.0:{}", free_port());
    let e = agent_refused(&["--listen", &any]);
    assert!(e.contains("not a loopback address") && e.contains("--tls") && e.contains("--insecure"), "{e}");
    let e = agent_refused(&["--listen", &format!("tls/127.0.0.1:{}", free_port())]);
    assert!(e.contains("needs credentials"), "{e}");
    let e = agent_refused(&["--tls", creds.to_str().unwrap(), "--listen", &format!("tcp/127.0.0.1:{}", free_port())]);
    assert!(e.contains("every endpoint is tls/"), "{e}");
    let e = agent_refused(&["--tls", creds.to_str().unwrap(), "--insecure"]);
    assert!(e.contains("--tls and --insecure"), "{e}");
    // A private key others can read is nobody's own.
    let key = creds.join("key.pem");
    std::fs::set_permissions(&key, std::os::unix::fs::PermissionsExt::from_mode(0o644)).unwrap();
    let e = agent_refused(&["--tls", creds.to_str().unwrap()]);
    assert!(e.contains("key.pem") && e.contains("chmod 600"), "{e}");
    // A launcher too: plain TCP to another host needs --insecure.
    let e = refused(
        &["run", scenario("helix").to_str().unwrap(), "--connect", "tcp/10.0.0.2:7447", "--place", "3@b"]
            .map(String::from),
        "a launcher's plain TCP off loopback",
    );
    assert!(e.contains("not a loopback address"), "{e}");

    // With --insecure it serves, says so, and so does every run's report.
    let port = free_port();
    let agent = Agent::start_args("trust-b3", Command::new(MUV), format!("tcp/0.0.0.0:{port}"), &["--insecure"]);
    assert!(agent.stderr().contains("--insecure: no authentication, no encryption"), "{}", agent.stderr());
    let run = tmp.path().join("run");
    let mut args = run_args(&agent, &run, &["--place", "3@trust-b3", "--set", "scenario.duration=5"]);
    args[3] = format!("tcp/127.0.0.1:{port}");
    let out = muv(&args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let h = &report(&run)["runtime"]["hosts"][0];
    assert_eq!((&h["authenticated"], &h["agent_insecure"]), (&false.into(), &true.into()), "{h}");
    let table = muv(["report", run.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&table.stdout).contains("| TCP, insecure |"), "{table:?}");
    assert!(agent.interrupt().success());
}

#[test]
fn an_agent_runs_only_the_programs_its_operator_allowed() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let allowed = format!("afxdo={} {}", python().display(), source("examples/python/afxdo_et.py").display());
    let agent = Agent::start_args(
        "trust-b4",
        Command::new(MUV),
        format!("tcp/127.0.0.1:{}", free_port()),
        &["--allow-follower", &allowed],
    );
    let (run, reference) = (tmp.path().join("run"), tmp.path().join("sim"));
    let set = "scenario.duration=20";
    // The paper's follower in Python, the agent's operator's program, gives muv sim's bytes.
    let args = run_args(&agent, &run, &["--place", "3@trust-b4", "--set", set, "--set", "follower.3.program=afxdo"]);
    let out = muv(&args);
    assert!(out.status.success(), "{}\n{}", String::from_utf8_lossy(&out.stderr), agent.stderr());
    sim(&reference, set);
    for f in ["states.csv", "events.csv", "follower-3.csv"] {
        assert!(std::fs::read(run.join(f)).unwrap() == std::fs::read(reference.join(f)).unwrap(), "{f} differs");
    }
    assert_eq!(report(&run)["followers"][2]["program"], "program afxdo");
    assert!(run.join("follower-3.log").is_file(), "the program's log did not come back");

    // A name the operator did not list; a command (never run when sent); a program here.
    let out = |n: &str| tmp.path().join(n);
    let e = refused(&run_args(&agent, &out("a"), &["--place", "3@trust-b4", "--set", "follower.3.program=rm"]), "rm");
    assert!(e.contains("\"rm\"") && e.contains("allows: afxdo"), "{e}");
    let cmd = "3=touch /nonexistent/pwned";
    let e = refused(&run_args(&agent, &out("b"), &["--place", "3@trust-b4", "--follower-cmd", cmd]), "a command");
    assert!(e.contains("never runs a command sent over the network"), "{e}");
    let h = scenario("helix");
    let e = refused(&["run", h.to_str().unwrap(), "--set", "follower.3.program=afxdo"].map(String::from), "here");
    assert!(e.contains("place it on that agent"), "{e}");
    let e = refused(&["sim", h.to_str().unwrap(), "--set", "follower.3.program=afxdo"].map(String::from), "sim");
    assert!(e.contains("muv sim cannot run it"), "{e}");
    for n in ["a", "b"] {
        assert!(!out(n).exists(), "a refused run left its directory {n}");
    }
    // A request made by hand that carries a command: the agent refuses it, runs nothing.
    let marker = tmp.path().join("pwned");
    let session = plain_session(&agent.endpoint);
    let touch = format!("follower.3.command=[\"touch\", \"{}\"]", marker.display());
    match ask(&session, "trust-b4", &request("muvtest_cmd", vec![3], &[&touch])) {
        StartReply::Refused(Refusal::Command { follower: 3 }) => {}
        other => panic!("a command sent over the network was not refused: {other:?}"),
    }
    std::thread::sleep(Duration::from_millis(300));
    assert!(!marker.exists(), "the agent ran a command it was sent");
    drop(session);
    assert!(agent.interrupt().success());
}

/// The resident memory of process `pid`, kB.
fn rss_kb(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let line = status.lines().find(|l| l.starts_with("VmRSS:")).unwrap();
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

#[test]
fn limits_are_refused_by_name_and_a_flood_of_requests_does_not_take_an_agent_down() {
    use muv::net::zenoh::Wait;
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let agent = Agent::start_args(
        "trust-b5",
        Command::new(MUV),
        format!("tcp/127.0.0.1:{}", free_port()),
        &["--max-followers-per-run", "1", "--max-runs", "1", "--max-recording-bytes", "2000000"],
    );
    let out = |n: &str| tmp.path().join(n);
    let e = refused(&run_args(&agent, &out("a"), &["--place", "3,4@trust-b5"]), "two followers");
    assert!(
        e.contains("followers in one run: 2 exceeds this agent's limit of 1 (`muv agent --max-followers-per-run`)"),
        "{e}"
    );
    // 150 s of helix: follower 3's recording alone may take more than 2 MB.
    let e = refused(&run_args(&agent, &out("b"), &["--place", "3@trust-b5"]), "a long recording");
    assert!(e.contains("--max-recording-bytes") && e.contains("2000000"), "{e}");
    assert!(!out("a").exists() && !out("b").exists());

    // One run at a time: a second is refused while the first (a request no launcher stands
    // behind) is served, and the agent ends that one itself once no launcher shows up.
    let session = plain_session(&agent.endpoint);
    let short = ["scenario.duration=1"];
    let first = ask(&session, "trust-b5", &request("muvtest_first", vec![3], &short));
    let StartReply::Started { pids, .. } = first else { panic!("{first:?}") };
    match ask(&session, "trust-b5", &request("muvtest_second", vec![4], &short)) {
        StartReply::Refused(Refusal::Limit { flag, asked: 2, max: 1, .. }) => assert_eq!(flag, "--max-runs"),
        other => panic!("a second run was not refused: {other:?}"),
    }
    let until = Instant::now() + Duration::from_secs(15);
    while !agent.stderr().contains("run muvtest_first: its launcher is gone") && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(agent.stderr().contains("run muvtest_first: its launcher is gone"), "{}", agent.stderr());
    let until = Instant::now() + Duration::from_secs(10);
    while pids.iter().any(|(_, p)| alive(*p)) && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(pids.iter().all(|(_, p)| !alive(*p)), "the orphaned run's follower lives on");

    // A flood: 5000 requests as fast as one session sends them, none waited for. The agent's
    // queue holds 16; the rest are dropped, its memory stays put, and it answers after.
    let before = rss_kb(agent.pid());
    let started = Instant::now();
    let key = muv::net::wire::key::start("trust-b5");
    let mut pending = Vec::new();
    for i in 0..5000u32 {
        let garbage = i.to_le_bytes().repeat(64);
        pending.push(session.get(&key).payload(garbage).timeout(Duration::from_secs(1)).wait().unwrap());
    }
    let sent = started.elapsed();
    drop(pending);
    std::thread::sleep(Duration::from_millis(1500));
    let after = rss_kb(agent.pid());
    let asked = Instant::now();
    let mut wrong = request("muvtest_after", vec![3], &short);
    wrong.hash ^= 1;
    match ask(&session, "trust-b5", &wrong) {
        StartReply::Refused(Refusal::Other(why)) => assert!(why.contains("hash"), "{why}"),
        other => panic!("{other:?}"),
    }
    eprintln!(
        "flood: 5000 requests sent in {sent:?}; agent RSS {before} kB before, {after} kB after; answered {:?} after",
        asked.elapsed()
    );
    assert!(alive(agent.pid()), "the flood took the agent down");
    assert!(after < before + 64 * 1024, "the agent grew from {before} kB to {after} kB under a flood");
    drop(session);
    assert_eq!(files_of(None, agent.pid()), Vec::<String>::new(), "files left in /dev/shm or /tmp/iceoryx2");
    assert!(agent.interrupt().success());
}
