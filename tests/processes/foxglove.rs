//! `muv run --foxglove`: a WebSocket client speaking `foxglove.sdk.v1` watches a lockstep helix
//! run, and the run's bytes are `muv sim`'s whatever the viewers do.

use std::collections::BTreeMap;
use std::net::TcpStream;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, WebSocket};

use crate::common::*;

type Socket = WebSocket<TcpStream>;

/// A port nobody listens on now (the test then gives it to the run).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// Connects to the server on `port` as the Foxglove app does, retrying while the run starts.
fn connect(port: u16, within: Duration) -> Option<Socket> {
    let until = Instant::now() + within;
    while Instant::now() < until {
        if let Ok(stream) = TcpStream::connect(("127.0.0.1", port)) {
            let mut req = format!("ws://127.0.0.1:{port}/").into_client_request().unwrap();
            req.headers_mut().insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
            if let Ok((ws, response)) = tungstenite::client(req, stream) {
                assert_eq!(response.headers()["Sec-WebSocket-Protocol"], "foxglove.sdk.v1");
                return Some(ws);
            }
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    None
}

/// The JSON messages until the advertisement of `want` channels: (serverInfo, channels by id).
fn handshake(ws: &mut Socket, want: usize) -> (serde_json::Value, BTreeMap<u64, serde_json::Value>) {
    let (mut info, mut channels) = (serde_json::Value::Null, BTreeMap::new());
    while channels.len() < want {
        if let Message::Text(t) = ws.read().expect("read") {
            let v: serde_json::Value = serde_json::from_str(&t).unwrap();
            match v["op"].as_str() {
                Some("serverInfo") => info = v,
                Some("advertise") => {
                    for c in v["channels"].as_array().unwrap() {
                        channels.insert(c["id"].as_u64().unwrap(), c.clone());
                    }
                }
                _ => {}
            }
        }
    }
    (info, channels)
}

/// Subscribes to every channel, subscription id = channel id.
fn subscribe_all(ws: &mut Socket, channels: &BTreeMap<u64, serde_json::Value>) {
    let subs: Vec<_> = channels.keys().map(|id| serde_json::json!({"id": id, "channelId": id})).collect();
    let msg = serde_json::json!({"op": "subscribe", "subscriptions": subs});
    ws.send(Message::Text(msg.to_string().into())).unwrap();
}

/// The advertised channels by topic: (channel id, schema name unread).
fn topics(channels: &BTreeMap<u64, serde_json::Value>) -> BTreeMap<String, (u64, String)> {
    channels
        .values()
        .map(|c| (c["topic"].as_str().unwrap().to_string(), (c["id"].as_u64().unwrap(), String::new())))
        .collect()
}

/// One data frame: 0x01, u32 LE subscription, u64 LE log time ns, the message.
fn frame(b: &[u8]) -> Option<(u64, u64, &[u8])> {
    if b.len() < 13 || b[0] != 1 {
        return None;
    }
    let sub = u32::from_le_bytes(b[1..5].try_into().ok()?) as u64;
    let t = u64::from_le_bytes(b[5..13].try_into().ok()?);
    Some((sub, t, &b[13..]))
}

/// `muv run` of the helix with `args`, into `dir`, stderr piped.
fn start_run(dir: &Path, args: &[&str]) -> Reaped {
    let child = Command::new(MUV)
        .args(["run", scenario("helix").to_str().unwrap()])
        .args(args)
        .args(["--quiet", "--no-plot", "--out"])
        .arg(dir)
        .stderr(Stdio::piped())
        .spawn()
        .expect("start muv");
    Reaped(child)
}

fn wait(run: &mut Reaped) -> (bool, String) {
    let child = &mut run.0;
    let status = child.wait().unwrap();
    let mut err = String::new();
    if let Some(mut e) = child.stderr.take() {
        std::io::Read::read_to_string(&mut e, &mut err).unwrap();
    }
    (status.success(), err)
}

/// states.csv's rows: (id, step) → the x, y, z text (its t is k·dt, dt = 0.01 s).
fn states_csv(dir: &Path) -> BTreeMap<(u32, u64), [String; 3]> {
    let csv = std::fs::read_to_string(dir.join("states.csv")).unwrap();
    csv.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let step = (f[0].parse::<f64>().unwrap() / 0.01).round() as u64;
            ((f[1].parse().unwrap(), step), [f[3].into(), f[4].into(), f[5].into()])
        })
        .collect()
}

/// What a viewer received: poses (vehicle, log time ns, JSON text), log lines (time, JSON),
/// counts of plot-topic messages and scenes.
struct Seen {
    poses: Vec<(u32, u64, String)>,
    logs: Vec<(u64, serde_json::Value)>,
    stats: usize,
    scenes: usize,
    /// Each scene's line list of the formation graph.
    graphs: Vec<serde_json::Value>,
}

/// Reads until the server closes (the run's end), checking each message's form.
fn read_all(ws: &mut Socket, by_topic: &BTreeMap<String, (u64, String)>) -> Seen {
    let topic_of: BTreeMap<u64, String> = by_topic.iter().map(|(t, (id, _))| (*id, t.clone())).collect();
    let mut poses: Vec<(u32, u64, String)> = Vec::new();
    let mut logs: Vec<(u64, serde_json::Value)> = Vec::new();
    let mut stats = 0;
    let mut scenes = 0;
    let mut graphs = Vec::new();
    ws.get_mut().set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    while let Ok(m) = ws.read() {
        let Message::Binary(b) = m else { continue };
        let Some((sub, t, body)) = frame(&b) else { continue };
        let topic = &topic_of[&sub];
        let v: serde_json::Value = serde_json::from_slice(body).unwrap();
        let stamp =
            v["timestamp"]["sec"].as_u64().unwrap_or(0) * 1_000_000_000 + v["timestamp"]["nsec"].as_u64().unwrap_or(0);
        if let Some(id) = topic.strip_prefix("/vehicle/").and_then(|r| r.strip_suffix("/pose")) {
            assert_eq!(stamp, t, "log time = the message's time");
            poses.push((id.parse().unwrap(), t, String::from_utf8(body.to_vec()).unwrap()));
        } else if topic == "/log" {
            logs.push((t, v));
        } else if topic.ends_with("/stats") {
            assert!(v["eta_norm"].as_f64().unwrap() >= 0.0);
            assert!((0.0..=100.0).contains(&v["savings_pct"].as_f64().unwrap()));
            stats += 1;
        } else if topic == "/scene" {
            assert!(!v["entities"].as_array().unwrap().is_empty());
            scenes += 1;
            if let Some(g) = v["entities"].as_array().unwrap().iter().find(|e| e["id"] == "graph") {
                graphs.push(g["lines"][0].clone());
            }
        }
    }
    Seen { poses, logs, stats, scenes, graphs }
}

impl Seen {
    /// Every pose is states.csv's row of its time, to the digit; the kill and the restart of
    /// follower 2 are logged at 3 s and 5 s, and no death.
    fn check(&self, dir: &Path) {
        let rows = states_csv(dir);
        let dt = 0.01;
        assert!(self.poses.len() > 50, "{} poses", self.poses.len());
        for (id, t, text) in &self.poses {
            let step = (*t as f64 * 1e-9 / dt).round() as u64;
            let [x, y, z] = &rows[&(*id, step)];
            let want = format!("\"position\":{{\"x\":{x},\"y\":{y},\"z\":{z}}}");
            assert!(text.contains(&want), "vehicle {id} at {t} ns: {text} lacks {want}");
        }
        assert!(self.stats > 0 && self.scenes > 0, "{} stats, {} scenes", self.stats, self.scenes);
        let lines: Vec<(u64, &str)> = self.logs.iter().map(|(t, v)| (*t, v["message"].as_str().unwrap())).collect();
        assert!(lines.contains(&(3_000_000_000, "kill: follower 2 at 3.000 s")), "{lines:?}");
        assert!(lines.contains(&(5_000_000_000, "restart: follower 2 at 5.000 s")), "{lines:?}");
        assert!(!lines.iter().any(|(_, l)| l.starts_with("death")), "a planned kill is no death: {lines:?}");
    }
}

#[test]
fn a_viewer_sees_the_poses_of_states_csv_and_the_faults_at_their_times() {
    let _serial = serial();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let before = shm_files();
    let port = free_port();
    let address = format!("127.0.0.1:{port}");
    let mut run = start_run(
        &dir,
        &["--set", "scenario.duration=30", "--kill", "2@3", "--restart", "2@5", "--foxglove", &address],
    );
    let mut ws = connect(port, Duration::from_secs(30)).expect("the server accepts a client");
    // 5 poses, 4 plot topics, /tf, /scene, /log.
    let (info, channels) = handshake(&mut ws, 12);
    assert_eq!(info["name"], "muv");
    assert_eq!(info["metadata"]["scenario"], "helix", "{info}");
    assert_eq!(info["metadata"]["controller"], "afxdo-et");
    let by_topic: BTreeMap<String, (u64, String)> = channels
        .values()
        .map(|c| {
            assert_eq!(c["encoding"], "json");
            (
                c["topic"].as_str().unwrap().to_string(),
                (c["id"].as_u64().unwrap(), c["schemaName"].as_str().unwrap().into()),
            )
        })
        .collect();
    for id in 0..=4 {
        assert_eq!(by_topic[&format!("/vehicle/{id}/pose")].1, "foxglove.PoseInFrame");
    }
    for id in 1..=4 {
        assert_eq!(by_topic[&format!("/vehicle/{id}/stats")].1, "muv.FollowerStats");
    }
    assert_eq!(by_topic["/tf"].1, "foxglove.FrameTransform");
    assert_eq!(by_topic["/scene"].1, "foxglove.SceneUpdate");
    assert_eq!(by_topic["/log"].1, "foxglove.Log");
    subscribe_all(&mut ws, &channels);

    let seen = read_all(&mut ws, &by_topic);
    let (ok, err) = wait(&mut run);
    assert!(ok, "{err}");
    assert!(err.contains(&format!("foxglove: ws://127.0.0.1:{port}")), "{err}");

    seen.check(&dir);
    assert_eq!(leftovers(&before, &dir), Vec::<String>::new());
}

#[test]
fn a_stalled_viewer_and_one_that_leaves_change_no_byte() {
    let _serial = serial();
    let tmp = tempfile::tempdir().unwrap();
    let (dir, sim) = (tmp.path().join("run"), tmp.path().join("sim"));
    let before = shm_files();
    let port = free_port();
    let address = format!("127.0.0.1:{port}");
    let mut run = start_run(&dir, &["--set", "scenario.duration=40", "--foxglove", &address]);
    // One subscribes to everything and never reads again; one reads a little and leaves.
    let mut stalled = connect(port, Duration::from_secs(30)).expect("connect");
    let (_, channels) = handshake(&mut stalled, 12);
    subscribe_all(&mut stalled, &channels);
    let mut leaving = connect(port, Duration::from_secs(30)).expect("connect");
    let (_, channels) = handshake(&mut leaving, 12);
    subscribe_all(&mut leaving, &channels);
    for _ in 0..20 {
        let _ = leaving.read();
    }
    drop(leaving);
    let (ok, err) = wait(&mut run);
    assert!(ok, "{err}");
    drop(stalled);
    muv_into_ok(["sim", scenario("helix").to_str().unwrap(), "--set", "scenario.duration=40"], &sim);
    for file in ["states.csv", "events.csv", "follower-1.csv", "follower-2.csv", "follower-3.csv", "follower-4.csv"] {
        assert!(std::fs::read(dir.join(file)).unwrap() == std::fs::read(sim.join(file)).unwrap(), "{file} differs");
    }
    assert_eq!(report(&dir)["runtime"]["sequence_gaps"], 0);
    assert_eq!(leftovers(&before, &dir), Vec::<String>::new());
}

#[test]
fn a_port_in_use_is_refused_before_anything_starts() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let address = taken.local_addr().unwrap().to_string();
    let o = muv_into(["run", scenario("helix").to_str().unwrap(), "--foxglove", &address], &dir);
    assert_eq!(o.status.code(), Some(2), "{}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains(&address), "{err}");
    assert!(!dir.exists(), "nothing started: no run directory");
    let o = muv_into(["run", scenario("helix").to_str().unwrap(), "--foxglove", "nowhere"], &dir);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("HOST:PORT"));
}

#[test]
fn a_live_replay_is_served_as_the_run_was() {
    let _serial = serial();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("sim");
    let before = shm_files();
    let args = ["--set", "scenario.duration=10", "--kill", "2@3", "--restart", "2@5"];
    muv_into_ok([&["sim", scenario("helix").to_str().unwrap()][..], &args[..]].concat(), &dir);
    let port = free_port();
    let address = format!("127.0.0.1:{port}");
    // A prefix of the test's own: what the playback and its watcher leave is found by it.
    let run = muv::ipc::RunId::generate();
    let child = Command::new(MUV)
        .args(["replay", dir.to_str().unwrap(), "--live", "--speed", "2", "--foxglove", &address])
        .args(["--prefix", run.prefix()])
        .stderr(Stdio::piped())
        .spawn()
        .expect("start muv replay");
    let mut replay = Reaped(child);
    let mut ws = connect(port, Duration::from_secs(30)).expect("the server accepts a client");
    let (info, channels) = handshake(&mut ws, 12);
    assert_eq!(info["metadata"]["scenario"], "helix", "{info}");
    subscribe_all(&mut ws, &channels);
    let by_topic = topics(&channels);
    let seen = read_all(&mut ws, &by_topic);
    let (ok, err) = wait(&mut replay);
    assert!(ok, "{err}");
    seen.check(&dir);
    let left: Vec<_> = shm_files().into_iter().filter(|f| !before.contains(f) && f.starts_with(run.prefix())).collect();
    assert_eq!(left, Vec::<String>::new(), "the playback or its watcher left files");
}

/// Links that delay every state 0.3 s colour the graph's edges by the age of the state each
/// receiver holds; a run that diverges has its divergence logged at its time, as the report
/// says it. Real time ×5, so that the viewer is there before the end.
#[test]
fn a_viewer_sees_the_links_ages_and_the_divergence() {
    let _serial = serial();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let before = shm_files();
    let port = free_port();
    let address = format!("127.0.0.1:{port}");
    let args = ["--realtime", "5", "--set", "scenario.dt=0.1", "--set", "scenario.duration=10"];
    let mut run = start_run(&dir, &[&args[..], &["--set", "links.latency_s=0.3", "--foxglove", &address]].concat());
    let mut ws = connect(port, Duration::from_secs(30)).expect("the server accepts a client");
    let (_, channels) = handshake(&mut ws, 12);
    subscribe_all(&mut ws, &channels);
    let by_topic = topics(&channels);
    let seen = read_all(&mut ws, &by_topic);
    let status = run.0.wait().unwrap();
    assert_eq!(status.code(), Some(3), "the run diverges");
    let r = report(&dir);
    let d = &r["diverged"];
    let at_ns = (d["at_s"].as_f64().unwrap() * 1e9).round() as u64;
    let name = if d["follower"] == 0 { "the leader".to_string() } else { format!("follower {}", d["follower"]) };
    let line = |(t, v): &(u64, serde_json::Value)| (*t, v["message"].as_str().unwrap().to_string(), v["level"].clone());
    let lines: Vec<_> = seen.logs.iter().map(line).collect();
    assert!(
        lines.iter().any(|(t, l, level)| *t == at_ns && l.starts_with(&format!("divergence: {name}: ")) && level == 4),
        "{d} not in {lines:?}"
    );
    assert!(!seen.graphs.is_empty());
    let mut stale = false;
    for g in &seen.graphs {
        let (points, colours) = (g["points"].as_array().unwrap(), g["colors"].as_array().unwrap());
        assert_eq!(colours.len(), points.len(), "one colour per end of each edge: {g}");
        // Fresh is green; a state held 0.3 s or more has some red.
        stale |= colours.iter().any(|c| c["r"].as_f64().unwrap() > 0.1);
    }
    assert!(stale, "an edge drawn with the age of a delayed state: {:?}", seen.graphs.last());
    assert_eq!(leftovers(&before, &dir), Vec::<String>::new());
}

/// A follower stopped (SIGSTOP) for 1.5 s of a real-time run stalls; the viewer is told so at
/// the stall's start, as the report has it.
#[test]
fn a_viewer_is_told_of_a_stall() {
    let _serial = serial();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let before = shm_files();
    let port = free_port();
    let address = format!("127.0.0.1:{port}");
    let mut run = start_run(&dir, &["--realtime", "1", "--set", "scenario.duration=6", "--foxglove", &address]);
    let mut ws = connect(port, Duration::from_secs(30)).expect("the server accepts a client");
    let (_, channels) = handshake(&mut ws, 12);
    subscribe_all(&mut ws, &channels);
    let by_topic = topics(&channels);
    let reader = std::thread::spawn(move || read_all(&mut ws, &by_topic));
    std::thread::sleep(Duration::from_secs(2));
    let pid = processes(&dir)["followers"]["2"].as_i64().unwrap() as i32;
    // SAFETY: signals to the run's follower process, which this test started.
    unsafe { libc::kill(pid, libc::SIGSTOP) };
    std::thread::sleep(Duration::from_millis(1500));
    unsafe { libc::kill(pid, libc::SIGCONT) };
    let (ok, err) = wait(&mut run);
    assert!(ok, "{err}");
    let seen = reader.join().unwrap();
    let r = report(&dir);
    let stall = r["faults"].as_array().unwrap().iter().find(|f| f["kind"] == "stall").expect("a stall").clone();
    let at_s = stall["at_s"].as_f64().unwrap();
    let want = (muv::output::channels::seconds_ns(at_s), format!("stall: follower 2 at {at_s:.3} s"));
    let lines: Vec<(u64, String)> =
        seen.logs.iter().map(|(t, v)| (*t, v["message"].as_str().unwrap().to_string())).collect();
    assert!(lines.contains(&want), "{want:?} not in {lines:?}");
    assert_eq!(leftovers(&before, &dir), Vec::<String>::new());
}
