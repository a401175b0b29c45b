//! The live view (`swarm run --live-view`, cargo feature `live-view`): a WebSocket client
//! speaking the Foxglove protocol connects to a running swarm, gets the server's info and
//! the advertisement of the recording's channels with their schemas, subscribes and
//! receives scene messages as the run goes, and the run still ends cleanly. The clients:
//! one of this test's own (the frames' bytes), and the official client library
//! `@foxglove/ws-protocol` (tests/js/live-view-client.mjs) under both names of the
//! protocol, `foxglove.websocket.v1` (the published specification's, Lichtblick's,
//! PlotJuggler's) and `foxglove.sdk.v1` (the `foxglove` crate's).
//!
//! Built only with the feature: `cargo test --release --features live-view --test
//! live_view` (`.ci/run` runs it).

#![cfg(feature = "live-view")]

mod common;

use common::*;
use std::io::{BufRead, BufReader};
use std::process::Stdio;
use std::time::{Duration, Instant};
use tungstenite::client::IntoClientRequest;
use tungstenite::Message;

#[test]
fn a_foxglove_client_gets_the_channels_and_the_scene_of_a_running_swarm() {
    let dir = out_dir("live-view");
    std::fs::create_dir_all(&dir).unwrap();
    // a realtime run of 10 s of the default scenario
    let mut s = swarm_scenario::default_scenario();
    s.name = "live-view".into();
    s.time.time_limit_s = 20.0;
    // (node and its readers are ready before the run starts)
    let _ = node_readers();
    let file = dir.with_extension("toml");
    std::fs::write(&file, s.to_toml()).unwrap();
    let mut run = swarm()
        .args([
            "run",
            &file.display().to_string(),
            "--mode",
            "realtime",
            "--no-plot",
            "-q",
        ])
        .args([
            "--live-view",
            "127.0.0.1:0",
            "--out",
            &dir.join("run").display().to_string(),
        ])
        .stdin(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // the world says where it listens (stderr), within the start-up time
    let stderr = run.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let mut addr = None;
    let deadline = Instant::now() + Duration::from_secs(20);
    while addr.is_none() && Instant::now() < deadline {
        if let Ok(line) = rx.recv_timeout(Duration::from_millis(200)) {
            if let Some(rest) = line.split("live view on ws://").nth(1) {
                addr = rest.split_whitespace().next().map(str::to_string);
            }
        }
    }
    let addr = addr.expect("the world never said where its live view listens");
    let mut req = format!("ws://{addr}").into_client_request().unwrap();
    req.headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let (mut ws, _) = tungstenite::connect(req).expect("connect to the live view");
    if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_ref() {
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    }
    let mut server_info = false;
    let mut channels = serde_json::Map::new();
    let mut scene_id = None;
    let mut scene_messages = 0;
    let mut times = 0;
    let deadline = Instant::now() + Duration::from_secs(30);
    // (the time message follows each batch of messages: wait for both)
    while (scene_messages < 3 || times == 0) && Instant::now() < deadline {
        match ws.read().expect("read from the live view") {
            Message::Text(t) => {
                let v: serde_json::Value = serde_json::from_str(t.as_str()).unwrap();
                match v["op"].as_str() {
                    Some("serverInfo") => server_info = true,
                    Some("advertise") => {
                        for c in v["channels"].as_array().unwrap() {
                            channels.insert(c["topic"].as_str().unwrap().to_string(), c.clone());
                            if c["topic"] == "/scene" {
                                scene_id = c["id"].as_u64();
                                let sub = serde_json::json!({ "op": "subscribe", "subscriptions": [ { "id": 1, "channelId": c["id"] } ] });
                                ws.send(Message::text(sub.to_string())).unwrap();
                            }
                        }
                    }
                    _ => {}
                }
            }
            Message::Binary(b) => match b.first() {
                // message data: op 1, subscription id (u32 LE), log time (u64 LE), payload
                Some(1) => {
                    assert_eq!(u32::from_le_bytes(b[1..5].try_into().unwrap()), 1);
                    let payload: serde_json::Value = serde_json::from_slice(&b[13..]).expect("a JSON scene");
                    assert!(
                        payload["entities"].as_array().is_some_and(|e| !e.is_empty()),
                        "{payload}"
                    );
                    scene_messages += 1;
                }
                // time: op 2, sim time (u64 LE ns)
                Some(2) => times += 1,
                _ => {}
            },
            _ => {}
        }
    }
    assert!(server_info, "no serverInfo");
    assert!(scene_id.is_some(), "/scene was not advertised: {:?}", channels.keys());
    for (topic, schema) in [
        ("/tf", "foxglove.FrameTransforms"),
        ("/log", "foxglove.Log"),
        ("/vehicle/ugv-0/state", "swarm.VehicleState"),
    ] {
        let c = channels.get(topic).unwrap_or_else(|| panic!("{topic} not advertised"));
        assert_eq!(c["schemaName"], schema);
        assert_eq!(c["encoding"], "json");
        assert_eq!(c["schemaEncoding"], "jsonschema");
    }
    assert!(scene_messages >= 3, "{scene_messages} scene messages in 30 s");
    assert!(times > 0, "no sim time was broadcast");
    drop(ws);
    // the official client library, under each name of the protocol
    for protocol in ["foxglove.websocket.v1", "foxglove.sdk.v1"] {
        let out = node_script("live-view-client.mjs", &[&format!("ws://{addr}"), protocol]);
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{protocol}: {}\n{stdout}\n{}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
        let seen: serde_json::Value = serde_json::from_str(stdout.trim()).expect("the client prints JSON");
        assert_eq!(seen["subprotocol"], protocol, "{seen}");
        assert_eq!(seen["serverInfo"]["name"], "swarm", "{seen}");
        assert!(
            seen["serverInfo"]["capabilities"]
                .as_array()
                .is_some_and(|c| c.iter().any(|c| c == "time")),
            "{seen}"
        );
        assert!(seen["scene"].as_u64().unwrap() >= 3, "{seen}");
        assert!(seen["time"].as_u64().unwrap() >= 1, "{seen}");
        for (topic, schema) in [
            ("/scene", "foxglove.SceneUpdate"),
            ("/tf", "foxglove.FrameTransforms"),
            ("/log", "foxglove.Log"),
            ("/vehicle/ugv-0/state", "swarm.VehicleState"),
        ] {
            let c = &seen["channels"][topic];
            assert_eq!(c["schemaName"], schema, "{topic}: {seen}");
            assert_eq!(c["encoding"], "json", "{topic}: {seen}");
            assert_eq!(c["schemaEncoding"], "jsonschema", "{topic}: {seen}");
            assert!(c["schemaBytes"].as_u64().unwrap() > 0, "{topic}: {seen}");
        }
    }
    // a client offering no name of the protocol is refused
    let mut req = format!("ws://{addr}").into_client_request().unwrap();
    req.headers_mut()
        .insert("Sec-WebSocket-Protocol", "other.v1".parse().unwrap());
    match tungstenite::connect(req) {
        Err(tungstenite::Error::Http(r)) => assert_eq!(r.status(), 400),
        other => panic!(
            "a client offering other.v1 was not refused with 400: {:?}",
            other.map(|_| ())
        ),
    }
    let (status, _) = wait_exit(&mut run, Duration::from_secs(60));
    assert!(status.success(), "{status}");
    assert!(dir.join("run/run.mcap").is_file());
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_file(&file);
}
