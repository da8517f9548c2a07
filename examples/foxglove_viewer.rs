//! A Foxglove viewer without the app, for scripts/bench-foxglove.sh: connects to a
//! `muv run --foxglove` server (`foxglove.sdk.v1`), subscribes to every channel, then reads
//! everything (`read`) or nothing at all (`stall`) until the server closes.
//!
//! `cargo run --example foxglove_viewer -- PORT read|stall`

use std::net::TcpStream;
use std::time::{Duration, Instant};

use tungstenite::Message;
use tungstenite::client::IntoClientRequest;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let port: u16 = args.get(1).ok_or_else(|| anyhow::anyhow!("usage: PORT read|stall"))?.parse()?;
    let stall = args.get(2).map(String::as_str) == Some("stall");
    // The run is starting: retry for 30 s.
    let until = Instant::now() + Duration::from_secs(30);
    let mut ws = loop {
        if let Ok(stream) = TcpStream::connect(("127.0.0.1", port)) {
            let mut req = format!("ws://127.0.0.1:{port}/").into_client_request()?;
            req.headers_mut().insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse()?);
            if let Ok((ws, _)) = tungstenite::client(req, stream) {
                break ws;
            }
        }
        anyhow::ensure!(Instant::now() < until, "no server on port {port}");
        std::thread::sleep(Duration::from_millis(2));
    };
    let (mut channels, mut frames, mut bytes) = (Vec::new(), 0u64, 0u64);
    while let Ok(m) = ws.read() {
        match m {
            Message::Text(t) => {
                let v: serde_json::Value = serde_json::from_str(&t)?;
                if v["op"] == "advertise" {
                    for c in v["channels"].as_array().into_iter().flatten() {
                        channels.push(c["id"].as_u64().unwrap_or(0));
                    }
                    let subs: Vec<_> =
                        channels.iter().map(|id| serde_json::json!({"id": id, "channelId": id})).collect();
                    ws.send(Message::Text(
                        serde_json::json!({"op": "subscribe", "subscriptions": subs}).to_string().into(),
                    ))?;
                    if stall {
                        // Never read again: the server's queue for this client fills.
                        loop {
                            std::thread::sleep(Duration::from_secs(3600));
                        }
                    }
                }
            }
            Message::Binary(b) => {
                frames += 1;
                bytes += b.len() as u64;
            }
            _ => {}
        }
    }
    eprintln!("foxglove_viewer: {frames} frames, {bytes} bytes on {} channels", channels.len());
    Ok(())
}
