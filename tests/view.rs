//! `formation view` / `formation run --view`: a Foxglove WebSocket client (a blocking
//! tungstenite client) watches a live run.
//!
//! The Foxglove SDK's server (0.25) speaks the Foxglove WebSocket protocol under the subprotocol
//! name `foxglove.sdk.v1`, the same messages as `foxglove.websocket.v1` under a new name; the
//! Foxglove app offers both, and so does this client, as the app does.

use crate::util::{Launch, Scratch, exclusive, formation, processes_with, text};
use foxglove::Decode;
use foxglove::schemas::{Log, PoseInFrame, SceneUpdate};
use std::collections::BTreeMap;
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::time::{Duration, Instant};
use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, WebSocket};

/// A port nobody listens on now.
fn free_addr() -> SocketAddr {
    TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap()
}

/// What the Foxglove app offers.
const SUBPROTOCOLS: &str = "foxglove.websocket.v1, foxglove.sdk.v1";

/// Opens a TCP connection to `addr`, retrying until `limit` (the viewer starts once every
/// process of the run is up). Every read on it times out after 5 s.
fn tcp(addr: SocketAddr, limit: Duration) -> TcpStream {
    let deadline = Instant::now() + limit;
    loop {
        if let Ok(stream) = TcpStream::connect_timeout(&addr, Duration::from_secs(1)) {
            stream.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
            return stream;
        }
        assert!(Instant::now() < deadline, "nothing listens on {addr} after {limit:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// A WebSocket handshake on `stream` offering `subprotocols`.
fn handshake(
    addr: SocketAddr,
    stream: TcpStream,
    subprotocols: &str,
) -> Result<(WebSocket<TcpStream>, String), String> {
    let mut req = format!("ws://{addr}").into_client_request().unwrap();
    req.headers_mut().insert("Sec-WebSocket-Protocol", subprotocols.parse().unwrap());
    match tungstenite::client::client(req, stream) {
        Ok((ws, resp)) => {
            let chosen = resp.headers().get("Sec-WebSocket-Protocol").map(|v| v.to_str().unwrap().to_string());
            Ok((ws, chosen.unwrap_or_default()))
        }
        Err(e) => Err(format!("{e:?}")),
    }
}

/// Connects as the Foxglove app does.
fn connect(addr: SocketAddr, limit: Duration) -> WebSocket<TcpStream> {
    let (ws, chosen) = handshake(addr, tcp(addr, limit), SUBPROTOCOLS).expect("WebSocket handshake");
    assert_eq!(chosen, "foxglove.sdk.v1");
    ws
}

/// One advertised channel.
#[derive(Debug, Clone)]
struct Advertised {
    id: u64,
    encoding: String,
    schema_name: String,
    schema_encoding: String,
}

/// Reads text messages until the advertisement of `want` topics, up to `limit`.
fn advertised(ws: &mut WebSocket<TcpStream>, want: &[String], limit: Duration) -> BTreeMap<String, Advertised> {
    let deadline = Instant::now() + limit;
    let mut channels = BTreeMap::new();
    let mut server_info = false;
    while !want.iter().all(|t| channels.contains_key(t)) {
        assert!(Instant::now() < deadline, "advertised {:?}, want {want:?}", channels.keys());
        let Message::Text(t) = ws.read().expect("read from the viewer") else { continue };
        let v: serde_json::Value = serde_json::from_str(&t).unwrap();
        match v["op"].as_str() {
            Some("serverInfo") => {
                server_info = true;
                let caps = v["capabilities"].as_array().unwrap();
                assert!(caps.iter().any(|c| c == "time"), "{v}");
            }
            Some("advertise") => {
                for c in v["channels"].as_array().unwrap() {
                    channels.insert(
                        c["topic"].as_str().unwrap().to_string(),
                        Advertised {
                            id: c["id"].as_u64().unwrap(),
                            encoding: c["encoding"].as_str().unwrap().to_string(),
                            schema_name: c["schemaName"].as_str().unwrap().to_string(),
                            schema_encoding: c["schemaEncoding"].as_str().unwrap_or_default().to_string(),
                        },
                    );
                }
            }
            _ => {}
        }
    }
    assert!(server_info, "no serverInfo before the advertisement");
    channels
}

#[test]
fn a_foxglove_client_sees_the_live_run_and_leaving_does_not_disturb_it() {
    let _x = exclusive();
    let dir = Scratch::new("view");
    let out = dir.path().join("run");
    let addr = free_addr();
    let listen = addr.to_string();
    let args = ["paper-part3", "--mode", "realtime", "--quiet", "--no-plots", "--set", "duration=10", "--view"];
    let mut l = Launch::start(&[&args[..], &["--listen", &listen]].concat(), &out);
    let mut ws = connect(addr, Duration::from_secs(60));
    // A client that knows only the old name is refused by the SDK's server (a 400): what
    // an old Foxglove Studio or Lichtblick would see.
    let old = handshake(addr, tcp(addr, Duration::from_secs(5)), "foxglove.websocket.v1");
    assert!(old.as_ref().is_err_and(|e| e.contains("400")), "{:?}", old.map(|(_, p)| p));

    let robots = ["leader", "f1", "f2"];
    let mut want: Vec<String> = ["/scene", "/tf", "/events", "/formation/shape"].map(String::from).to_vec();
    for r in robots {
        want.push(format!("/robots/{r}/pose"));
        want.push(format!("/robots/{r}/state"));
    }
    let ch = advertised(&mut ws, &want, Duration::from_secs(10));
    let schema = |t: &str| {
        let c = &ch[t];
        (c.encoding.as_str(), c.schema_name.as_str(), c.schema_encoding.as_str())
    };
    assert_eq!(schema("/scene"), ("protobuf", "foxglove.SceneUpdate", "protobuf"));
    assert_eq!(schema("/tf"), ("protobuf", "foxglove.FrameTransforms", "protobuf"));
    assert_eq!(schema("/events"), ("protobuf", "foxglove.Log", "protobuf"));
    assert_eq!(schema("/robots/f1/pose"), ("protobuf", "foxglove.PoseInFrame", "protobuf"));
    assert_eq!(schema("/robots/f1/state"), ("json", "formation.RobotState", "jsonschema"));
    assert_eq!(schema("/formation/shape"), ("json", "formation.Shape", "jsonschema"));

    // Subscribe to the scene, f1's pose, f1's state and the events (subscription ids 1-4).
    let subs = [("/scene", 1), ("/robots/f1/pose", 2), ("/robots/f1/state", 3), ("/events", 4)];
    let subscriptions: Vec<_> =
        subs.iter().map(|(t, id)| serde_json::json!({ "id": id, "channelId": ch[*t].id })).collect();
    let msg = serde_json::json!({ "op": "subscribe", "subscriptions": subscriptions }).to_string();
    ws.send(Message::Text(msg.into())).unwrap();

    // paper-part3 passes obstacle 0 at 8.59 s and detects obstacle 1 at 8.85 s (`formation
    // sim`): IOAA events well after the client subscribed.
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut last: BTreeMap<u32, u64> = BTreeMap::new();
    let mut got: BTreeMap<u32, usize> = BTreeMap::new();
    let mut scene = None;
    let mut pose = None;
    let mut state = None;
    let mut states = BTreeMap::<String, usize>::new();
    let mut ioaa = None;
    while got.get(&1).copied().unwrap_or(0) < 20 || got.get(&2).copied().unwrap_or(0) < 50 || ioaa.is_none() {
        assert!(Instant::now() < deadline, "messages received per subscription: {got:?}");
        let Message::Binary(b) = ws.read().expect("read from the viewer") else { continue };
        if b[0] != 1 {
            continue; // a time message
        }
        let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
        let ts = u64::from_le_bytes(b[5..13].try_into().unwrap());
        let payload = &b[13..];
        // Run time, not wall time: within the 10 s of the run.
        assert!(ts <= 10_000_000_000, "subscription {sub}: timestamp {ts} is not run time");
        // One message a tick on the per-tick channels; the events of a tick share its time
        // (under load, f1 and f2 can both miss the same tick: two "command held" events).
        if let Some(&prev) = last.get(&sub) {
            let ordered = if sub == 4 { ts >= prev } else { ts > prev };
            assert!(ordered, "subscription {sub}: timestamp {ts} after {prev}");
        }
        last.insert(sub, ts);
        *got.entry(sub).or_default() += 1;
        match sub {
            1 => scene = Some(SceneUpdate::decode(payload).expect("a SceneUpdate")),
            2 => pose = Some(PoseInFrame::decode(payload).expect("a PoseInFrame")),
            3 => {
                let s = serde_json::from_slice::<serde_json::Value>(payload).expect("JSON");
                *states.entry(s["state"].as_str().unwrap_or("(none)").to_string()).or_default() += 1;
                state = Some(s);
            }
            4 => {
                let log = Log::decode(payload).expect("a Log");
                if log.name == "ioaa" {
                    ioaa = Some(log);
                }
            }
            _ => panic!("message of subscription {sub}"),
        }
    }
    // The scene has every robot, its estimate, the slots, the polygon, the obstacles' discs.
    let scene = scene.unwrap();
    let ids: Vec<&str> = scene.entities.iter().map(|e| e.id.as_str()).collect();
    for want in [
        "robot/leader",
        "robot/f1",
        "robot/f2",
        "estimate/f1",
        "slot/f1",
        "slot/f2",
        "formation",
        "obstacle/0",
        "obstacle/1",
    ] {
        assert!(ids.contains(&want), "{want} missing from the scene: {ids:?}");
    }
    let leader = scene.entities.iter().find(|e| e.id == "robot/leader").unwrap();
    assert_eq!(leader.arrows.len(), 1);
    assert_eq!(leader.frame_id, "world");
    let obstacle = scene.entities.iter().find(|e| e.id == "obstacle/0").unwrap();
    let diameters: Vec<f64> = obstacle.cylinders.iter().map(|c| c.size.unwrap().x).collect();
    assert_eq!(diameters.len(), 2);
    assert!((diameters[0] - 1.2).abs() < 1e-9 && (diameters[1] - 1.6).abs() < 1e-9, "{diameters:?}");
    assert_eq!(scene.entities.iter().find(|e| e.id == "formation").unwrap().lines[0].points.len(), 3);
    let pose = pose.unwrap();
    assert_eq!(pose.frame_id, "world");
    assert!(pose.pose.unwrap().position.unwrap().x.is_finite());
    let state = state.expect("f1's state");
    for k in ["deviation", "estimation_error", "heading_error", "v", "omega", "x", "x_hat"] {
        assert!(state[k].is_number(), "{k} in {state}");
    }
    // f1 is ok most ticks; under load a missed tick shows as "held" (and a run of them as
    // "lost") for those ticks.
    let names = ["ok", "held", "lost", "braking"];
    assert!(states.keys().all(|s| names.contains(&s.as_str())), "f1's states: {states:?}");
    assert!(states.get("ok").is_some_and(|&n| 2 * n > got[&3]), "f1's states: {states:?}");
    let ioaa = ioaa.unwrap();
    assert!(ioaa.message.contains("obstacle"), "{ioaa:?}");
    // At its tick's run time (1.82, 8.59 or 8.85 s).
    let t = ioaa.timestamp.unwrap();
    assert!([1, 8].contains(&t.sec()) && t.nsec() % 10_000_000 == 0, "{ioaa:?}");

    // The client leaves without a close handshake; the run goes on and completes.
    drop(ws);
    let o = l.wait(Duration::from_secs(60)).clone();
    assert!(o.status.success(), "{}", text(&o));
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["timing"]["ticks"], 1001, "{summary}");
    let id = l.run_id().unwrap();
    assert!(formation_ipc::transport::namespace_files(&id).is_empty());
    assert!(processes_with(&id).is_empty(), "processes left: {:?}", processes_with(&id));
    // The viewer said where it listens.
    assert!(String::from_utf8_lossy(&o.stderr).contains(&format!("ws://{addr}")), "{}", text(&o));
}

#[test]
fn a_lockstep_run_writes_the_same_trajectory_with_a_viewer_attached() {
    let _x = exclusive();
    let dir = Scratch::new("view-lockstep");
    let args = ["paper-part3", "--mode", "lockstep", "--quiet", "--no-plots", "--set", "duration=4"];
    let mut csv = Vec::new();
    for view in [false, true] {
        let out = dir.path().join(format!("run-{view}"));
        let listen = free_addr().to_string();
        let extra: &[&str] = if view { &["--view", "--listen", &listen] } else { &[] };
        let mut l = Launch::start(&[&args[..], extra].concat(), &out);
        let o = l.wait(Duration::from_secs(120)).clone();
        assert!(o.status.success(), "{}", text(&o));
        if view {
            let log = std::fs::read_to_string(out.join("logs").join("view.log")).unwrap();
            assert!(log.contains(&format!("ws://{listen}")), "the viewer ran: {log}");
            // It was attached: it read the run's records (not necessarily to the last: the
            // launcher stops it when the recording ends, maybe before its next wake-up).
            let read = log
                .lines()
                .find_map(|l| l.split_once(" records of run "))
                .map(|(n, _)| n.rsplit(' ').next().unwrap().parse::<u64>().unwrap());
            assert!(read.is_some_and(|n| n > 0), "the viewer read records: {log}");
        }
        csv.push(std::fs::read(out.join("trajectory.csv")).unwrap());
    }
    assert!(csv[0] == csv[1], "trajectory.csv differs with the viewer ({} vs {} bytes)", csv[0].len(), csv[1].len());
}

#[test]
fn a_bad_listen_address_exits_2_with_the_reason() {
    let _x = exclusive();
    let o = formation(&["view", "no-such-run", "--listen", "localhost-8765"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--listen localhost-8765") && err.contains("IP:PORT"), "{err}");

    let taken = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let dir = Scratch::new("view-bad");
    let out = dir.path().join("run");
    for args in [
        vec!["view", "no-such-run", "--listen", &addr],
        vec!["run", "paper-part3", "--quiet", "--view", "--listen", &addr, "--out", out.to_str().unwrap()],
    ] {
        let o = formation(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", text(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(&format!("--listen {addr}: cannot listen there")) && err.contains("in use"), "{err}");
    }
    assert!(!out.exists(), "a refused run starts nothing");
}
