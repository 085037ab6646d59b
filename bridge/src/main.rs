//! `formation-bridge`: one per host of a multi-host run (`[hosts]`, see `formation_core::hosts`).
//!
//! It subscribes, on this host's iceoryx2, to the topics published here that another host reads
//! and puts them on Zenoh under `formation/<run id>/<topic>`; it publishes, on this host's
//! iceoryx2, what arrives from Zenoh for the topics published elsewhere that a process here
//! reads. Zenoh runs over TLS with mutual authentication (the scenario's CA, this host's
//! certificate and key; `quic/` endpoints are TLS 1.3 over QUIC, `tls/` TLS over TCP), with
//! explicit endpoints and no scouting unless the scenario asks.
//!
//! Liveliness: the bridge holds a token `formation/<run>/alive/<host>` and one
//! `formation/<run>/ready/<process>` per process of this host whose iceoryx2 node is alive. The
//! main host's bridge turns remote `ready` tokens into the local ready handshake and logs every
//! remote process and bridge that comes and goes. When the main host's bridge ends (the run is
//! over) it puts `formation/<run>/done` and every other bridge exits with status 0.
//!
//! Every sample from Zenoh is checked (`formation_ipc::remote::decode`: size, decode, version, run id,
//! key, content) before it reaches shared memory; rejects are dropped and counted, and the
//! counts are written with `--stats FILE` at exit.

use anyhow::Context;
use clap::Parser;
use formation_core::hosts::{Hosts, local_run_id};
use formation_ipc::messages::{CommandWire, LeaderEvents, LeaderState, Measurement, Scan};
use formation_ipc::payload::Payload;
use formation_ipc::remote::{self, DropReason, Remote};
use formation_ipc::transport::{
    self, CommandOutlet, Inlet, Ipc, Outlet, Role, Sizing, Timer, Topic, TransportError, Wakeup, events,
};
use iceoryx2::prelude::*;
use std::collections::{BTreeMap, VecDeque};
use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use zenoh::Wait;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::{Locality, SampleKind};

/// Forwards one host's share of a run between iceoryx2 and Zenoh (TLS, mutual authentication).
///
/// Started by `formation run SCENARIO --host NAME --run-id ID`, one per host; by hand only to
/// debug. The scenario's `[hosts]` section says which processes are on which host, the Zenoh
/// endpoints and the certificates.
#[derive(Debug, Parser)]
#[command(name = "formation-bridge", version, about, long_about)]
struct Args {
    /// The run id shared by every host (the iceoryx2 namespace here is `<ID>-<HOST>`).
    #[arg(long, value_name = "ID")]
    run_id: String,
    /// The scenario (with `[hosts]`); use the run directory's scenario.toml.
    #[arg(long, value_name = "SCENARIO")]
    scenario: String,
    /// This host's name in `[hosts]`.
    #[arg(long, value_name = "NAME")]
    host: String,
    /// Write the forwarding and drop counts as JSON to FILE at exit.
    #[arg(long, value_name = "FILE")]
    stats: Option<std::path::PathBuf>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    formation_ipc::process::main_with(&format!("bridge-{}", args.host), || run(&args))
}

/// The Zenoh configuration of `host`: peer mode, its endpoints, TLS with mutual
/// authentication, no scouting unless asked, a short lease (SPEC §10).
fn zenoh_config(hosts: &Hosts, host: &str) -> anyhow::Result<zenoh::Config> {
    let h = hosts.host(host).map_err(anyhow::Error::msg)?;
    for (what, p) in [("hosts.ca", &hosts.ca), ("certificate", &h.cert), ("key", &h.key)] {
        anyhow::ensure!(p.is_file(), "{what} {}: no such file", p.display());
    }
    if h.listen.iter().chain(&h.connect).any(|e| e.starts_with("tls/")) {
        // zenoh-link-tls 1.10 reads and writes one rustls stream from two tasks without a lock
        // (eclipse-zenoh/zenoh#2557); we saw such links drop mid-run ("handshake not complete").
        tracing::warn!(
            "host {host}: tls/ endpoints are known to drop links under load in Zenoh 1.10 (unsynchronised TLS \
             stream); prefer quic/ (TLS 1.3, same certificates)"
        );
    }
    let mut c = zenoh::Config::default();
    let mut set = |key: &str, value: serde_json::Value| -> anyhow::Result<()> {
        c.insert_json5(key, &value.to_string()).map_err(|e| anyhow::anyhow!("zenoh config {key}: {e}"))
    };
    let path = |p: &std::path::Path| serde_json::Value::String(p.display().to_string());
    set("mode", "peer".into())?;
    set("listen/endpoints", serde_json::json!(h.listen))?;
    set("connect/endpoints", serde_json::json!(h.connect))?;
    set(
        "connect/retry",
        serde_json::json!({"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2.0}),
    )?;
    set("scouting/multicast/enabled", hosts.scouting.into())?;
    set("scouting/gossip/enabled", hosts.scouting.into())?;
    set("transport/link/tls/root_ca_certificate", path(&hosts.ca))?;
    set("transport/link/tls/listen_certificate", path(&h.cert))?;
    set("transport/link/tls/listen_private_key", path(&h.key))?;
    set("transport/link/tls/connect_certificate", path(&h.cert))?;
    set("transport/link/tls/connect_private_key", path(&h.key))?;
    set("transport/link/tls/enable_mtls", true.into())?;
    set("transport/link/tx/lease", hosts.lease_ms.into())?;
    // Control traffic: no shared-memory transport between hosts, no plugins, no admin space.
    set("adminspace/enabled", false.into())?;
    Ok(c)
}

/// One topic carried from iceoryx2 to Zenoh.
enum Outbound {
    Measurement(Inlet<Measurement>),
    Scan(Inlet<Scan>),
    Leader(Inlet<LeaderState>),
    Events(Inlet<LeaderEvents>),
    Command(transport::CommandSubscriber),
}

/// Reused copies of the large payloads, so forwarding does not allocate.
struct Scratch {
    m: Box<Measurement>,
    s: Box<Scan>,
    l: Box<LeaderState>,
    e: Box<LeaderEvents>,
}

/// One topic carried from Zenoh to iceoryx2.
enum Inbound {
    Measurement(Outlet<Measurement>, Box<Measurement>),
    Scan(Outlet<Scan>, Box<Scan>),
    Leader(Outlet<LeaderState>, Box<LeaderState>),
    Events(Outlet<LeaderEvents>, Box<LeaderEvents>),
    Command(CommandOutlet, usize, CommandWire),
}

/// What the bridge counted.
#[derive(Debug, Default)]
struct Counts {
    out: BTreeMap<String, u64>,
    inn: BTreeMap<String, u64>,
    dropped: BTreeMap<&'static str, u64>,
    ignored: u64,
    events: Vec<String>,
}

/// A sample from Zenoh, handed from its callback thread to the loop.
enum Arrival {
    Data(String, Vec<u8>),
    Ready(String, String, bool),
    Alive(String, String, bool),
    Done,
}

fn run(args: &Args) -> anyhow::Result<()> {
    transport::check_run_id(&args.run_id)?;
    let scenario = formation_core::scenario::Scenario::load(&args.scenario, &[])?;
    let hosts = scenario.hosts.clone().context("the scenario has no [hosts] section")?;
    let host = hosts.host(&args.host).map_err(anyhow::Error::msg)?.clone();
    let run_id = args.run_id.as_str();
    let local = local_run_id(run_id, &args.host);
    transport::check_run_id(&local).with_context(|| format!("run id {run_id} with host {}", args.host))?;
    let robots = scenario.robot_names();
    let sizing = Sizing::of(&scenario)?;
    let routes = formation_ipc::routes::routes(&hosts, &args.host, &robots);
    let main_host = hosts.main_host().to_string();
    let is_main = main_host == args.host;

    let config = transport::config(&local)?;
    // A predecessor that was killed left its ports behind; they go before ours open.
    transport::reap_dead_nodes(&config);
    let node = transport::node(&config, &format!("bridge-{}", args.host))?;

    let session = zenoh::open(zenoh_config(&hosts, &args.host)?)
        .wait()
        .map_err(|e| anyhow::anyhow!("opening the Zenoh session of host {}: {e}", args.host))?;

    // iceoryx2 → Zenoh.
    let mut outbound = Vec::new();
    let mut command_listener = None;
    for t in &routes.outbound {
        let o = match t {
            Topic::Measurement => Outbound::Measurement(Inlet::open(&node, t, sizing)?),
            Topic::Scan => Outbound::Scan(Inlet::open(&node, t, sizing)?),
            Topic::Leader => Outbound::Leader(Inlet::open(&node, t, sizing)?),
            Topic::LeaderEvents => Outbound::Events(Inlet::open(&node, t, sizing)?),
            Topic::Command(name) => {
                if command_listener.is_none() {
                    command_listener = Some(transport::listener(&node, events::COMMANDS, sizing)?);
                }
                Outbound::Command(transport::command_subscriber(&node, name, sizing)?)
            }
            other => anyhow::bail!("{} cannot cross hosts", other.name()),
        };
        let publisher = session
            .declare_publisher(remote::key(run_id, t))
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::RealTime)
            .express(true)
            .allowed_destination(Locality::Remote)
            .wait()
            .map_err(|e| anyhow::anyhow!("Zenoh publisher of {}: {e}", t.name()))?;
        outbound.push((t.name(), o, publisher));
    }

    // Zenoh → iceoryx2.
    let mut inbound: BTreeMap<String, (Topic, String, Inbound)> = BTreeMap::new();
    for t in &routes.inbound {
        let i = match t {
            Topic::Measurement => Inbound::Measurement(Outlet::open(&node, t, sizing)?, Box::new(Measurement::ZERO)),
            Topic::Scan => Inbound::Scan(Outlet::open(&node, t, sizing)?, Box::new(Scan::ZERO)),
            Topic::Leader => Inbound::Leader(Outlet::open(&node, t, sizing)?, Box::new(LeaderState::ZERO)),
            Topic::LeaderEvents => Inbound::Events(Outlet::open(&node, t, sizing)?, Box::new(LeaderEvents::ZERO)),
            Topic::Command(name) => {
                let index = robots.iter().position(|r| r == name).context("command of an unknown robot")?;
                Inbound::Command(
                    CommandOutlet::open(&node, index, name, sizing)?,
                    index,
                    CommandWire::zero(index as u32),
                )
            }
            other => anyhow::bail!("{} cannot cross hosts", other.name()),
        };
        inbound.insert(remote::key(run_id, t), (t.clone(), t.name(), i));
    }
    let known: Vec<String> = robots
        .iter()
        .map(|r| Topic::Command(r.clone()))
        .chain([Topic::Measurement, Topic::Scan, Topic::Leader, Topic::LeaderEvents])
        .map(|t| remote::key(run_id, &t))
        .collect();

    let wakeup = Wakeup::new()?;
    let queue: Arc<Mutex<VecDeque<Arrival>>> = Arc::default();
    let push = {
        let (queue, waker) = (queue.clone(), wakeup.waker());
        move |a: Arrival| {
            if let Ok(mut q) = queue.lock() {
                q.push_back(a);
            }
            waker.wake();
        }
    };
    let zerr = |what: &str| {
        let what = what.to_string();
        move |e: zenoh::Error| anyhow::anyhow!("Zenoh {what}: {e}")
    };
    let data_key = format!("formation/{run_id}/**");
    let _data = {
        let push = push.clone();
        session
            .declare_subscriber(&data_key)
            .allowed_origin(Locality::Remote)
            .callback(move |s| {
                let key = s.key_expr().as_str().to_string();
                if key.ends_with("/done") {
                    push(Arrival::Done);
                } else {
                    push(Arrival::Data(key, s.payload().to_bytes().into_owned()));
                }
            })
            .wait()
            .map_err(zerr("subscriber"))?
    };
    // Liveliness of remote processes (ready) and bridges (alive), each token per instance.
    let liveliness = |kind: &str, arrival: fn(String, String, bool) -> Arrival| {
        let push = push.clone();
        session
            .liveliness()
            .declare_subscriber(format!("formation/{run_id}/{kind}/*/*"))
            .history(true)
            .callback(move |s| {
                if let Some((name, instance)) = remote::token_parts(s.key_expr().as_str()) {
                    push(arrival(name.to_string(), instance.to_string(), s.kind() == SampleKind::Put));
                }
            })
            .wait()
            .map_err(zerr("liveliness subscriber"))
    };
    let _ready_sub = liveliness("ready", Arrival::Ready)?;
    let _alive_sub = liveliness("alive", Arrival::Alive)?;
    let instance = session.zid().to_string();
    let _alive = session
        .liveliness()
        .declare_token(remote::alive_key(run_id, &args.host, &instance))
        .wait()
        .map_err(zerr("liveliness token"))?;
    let done_publisher = session.declare_publisher(remote::done_key(run_id)).wait().map_err(zerr("publisher"))?;

    let ready_notifier = if is_main { Some(transport::notifier(&node, events::READY, sizing)?) } else { None };
    let local_processes: Vec<String> = host.processes.clone();
    let mut tokens: BTreeMap<String, zenoh::liveliness::LivelinessToken> = BTreeMap::new();

    // iceoryx2 0.10 can lose a notification under load: a 5 ms poll bounds what one costs, and
    // every 40th poll (200 ms) looks at this host's nodes for the liveliness tokens.
    let poll = Timer::new()?;
    poll.every(Duration::from_millis(5))?;
    let mut scratch = Scratch {
        m: Box::new(Measurement::ZERO),
        s: Box::new(Scan::ZERO),
        l: Box::new(LeaderState::ZERO),
        e: Box::new(LeaderEvents::ZERO),
    };
    let ws = transport::waitset()?;
    let mut guards = Vec::new();
    for (_, o, _) in &outbound {
        let l = match o {
            Outbound::Measurement(i) => &i.listener,
            Outbound::Scan(i) => &i.listener,
            Outbound::Leader(i) => &i.listener,
            Outbound::Events(i) => &i.listener,
            Outbound::Command(_) => continue,
        };
        guards.push(transport::attach(&ws, "listener", l)?);
    }
    if let Some(l) = &command_listener {
        guards.push(transport::attach(&ws, "commands", l)?);
    }
    guards.push(transport::attach(&ws, "wakeup", &wakeup)?);
    guards.push(transport::attach(&ws, "poll", &poll)?);

    // Every route counted from zero; the loop only increments (no allocation per sample).
    let mut counts = Counts {
        out: routes.outbound.iter().map(|t| (t.name(), 0)).collect(),
        inn: routes.inbound.iter().map(|t| (t.name(), 0)).collect(),
        ..Counts::default()
    };
    let mut buf = Vec::with_capacity(1024);
    let mut arrivals: VecDeque<Arrival> = VecDeque::new();
    let mut polls = 0u64;
    let mut done = false;
    let mut failure = None;
    tracing::info!(
        "bridge of host {} (run {run_id}{}): out {:?}, in {:?}",
        args.host,
        if is_main { ", main host" } else { "" },
        routes.outbound.iter().map(Topic::name).collect::<Vec<_>>(),
        routes.inbound.iter().map(Topic::name).collect::<Vec<_>>()
    );
    let result = transport::wait_and_process(&ws, "bridge loop", |_| {
        let mut step = || -> anyhow::Result<()> {
            poll.ack();
            wakeup.ack();
            if let Some(l) = &command_listener {
                transport::drain(l, events::COMMANDS)?;
            }
            for (t, o, publisher) in &outbound {
                let mut sent = 0u64;
                let mut put = |bytes: &[u8]| -> anyhow::Result<()> {
                    publisher.put(bytes.to_vec()).wait().map_err(|e| anyhow::anyhow!("Zenoh put: {e}"))?;
                    sent += 1;
                    Ok(())
                };
                match o {
                    Outbound::Measurement(i) => forward(i, &mut scratch.m, run_id, &mut buf, &mut put)?,
                    Outbound::Scan(i) => forward(i, &mut scratch.s, run_id, &mut buf, &mut put)?,
                    Outbound::Leader(i) => forward(i, &mut scratch.l, run_id, &mut buf, &mut put)?,
                    Outbound::Events(i) => forward(i, &mut scratch.e, run_id, &mut buf, &mut put)?,
                    Outbound::Command(sub) => {
                        while let Some(s) = sub
                            .receive()
                            .map_err(|error| TransportError::Receive { topic: events::COMMANDS.into(), error })?
                        {
                            remote::encode(run_id, s.payload(), &mut buf)?;
                            put(&buf)?;
                        }
                    }
                }
                if let Some(c) = counts.out.get_mut(t.as_str()) {
                    *c += sent;
                }
            }
            // Swap the callbacks' queue for the (empty) one handled last time: no allocation
            // per wake-up, and the lock is held only for the swap.
            if let Ok(mut q) = queue.lock() {
                std::mem::swap(&mut *q, &mut arrivals);
            }
            for a in arrivals.drain(..) {
                match a {
                    Arrival::Data(key, bytes) => match inbound.get_mut(&key) {
                        Some((t, name, i)) => match deliver(i, run_id, t, &bytes) {
                            Ok(()) => {
                                if let Some(c) = counts.inn.get_mut(name.as_str()) {
                                    *c += 1;
                                }
                            }
                            Err(Delivery::Dropped(r)) => {
                                *counts.dropped.entry(r.as_str()).or_default() += 1;
                                tracing::debug!("dropped a sample on {key}: {}", r.as_str());
                            }
                            Err(Delivery::Failed(e)) => return Err(e),
                        },
                        None if known.contains(&key) => counts.ignored += 1,
                        None => {
                            *counts.dropped.entry(DropReason::Key.as_str()).or_default() += 1;
                            tracing::debug!("dropped a sample under an unexpected key {key}");
                        }
                    },
                    Arrival::Ready(name, zid, up) => {
                        let remote_process = !local_processes.contains(&name);
                        if remote_process {
                            let what =
                                format!("{name} on host {} (via instance {zid})", hosts.host_of(&name).unwrap_or("?"));
                            let line = if up { format!("{what} is up") } else { format!("{what} is gone") };
                            if up {
                                tracing::info!("{line}");
                            } else {
                                tracing::warn!("{line}");
                            }
                            counts.events.push(line);
                        }
                        if let (true, true, Some(n)) = (up, remote_process, &ready_notifier) {
                            if let Some(role) = role_of(&name, &robots) {
                                n.notify_with_custom_event_id(transport::ready_id(role))
                                    .map_err(|error| TransportError::Notify { topic: events::READY.into(), error })?;
                            }
                        }
                    }
                    Arrival::Alive(h, zid, up) if h != args.host => {
                        let carried = hosts.hosts.get(&h).map(|x| x.processes.join(", ")).unwrap_or_default();
                        let line = if up {
                            format!("bridge of host {h} joined ({carried}; instance {zid})")
                        } else {
                            format!("bridge of host {h} vanished (instance {zid}): {carried} unreachable through it")
                        };
                        if up {
                            tracing::info!("{line}");
                        } else {
                            tracing::warn!("{line}");
                        }
                        counts.events.push(line);
                    }
                    Arrival::Alive(..) => {}
                    Arrival::Done if !is_main => {
                        tracing::info!("the main host ({main_host}) ended the run");
                        done = true;
                    }
                    Arrival::Done => {}
                }
            }
            polls += 1;
            if polls % 40 == 1 {
                let alive = alive_nodes(&config);
                for p in &local_processes {
                    let up = alive.contains(p);
                    if up && !tokens.contains_key(p) {
                        let t = session
                            .liveliness()
                            .declare_token(remote::ready_key(run_id, p, &instance))
                            .wait()
                            .map_err(zerr("liveliness token"))?;
                        tokens.insert(p.clone(), t);
                    } else if !up {
                        if let Some(t) = tokens.remove(p) {
                            let _ = t.undeclare().wait();
                        }
                    }
                }
            }
            Ok(())
        };
        match step() {
            Ok(()) if done => CallbackProgression::Stop,
            r => formation_ipc::process::keep_going(r, &mut failure),
        }
    });
    drop(guards);
    if is_main {
        // Tell the other hosts the run is over.
        let _ = done_publisher.put(vec![1u8]).wait();
        std::thread::sleep(Duration::from_millis(100));
    }
    for (_, t) in std::mem::take(&mut tokens) {
        let _ = t.undeclare().wait();
    }
    let dropped: u64 = counts.dropped.values().sum();
    tracing::info!(
        "bridge of host {}: forwarded out {:?}, in {:?}; dropped {dropped} {:?}; ignored {}",
        args.host,
        counts.out,
        counts.inn,
        counts.dropped,
        counts.ignored
    );
    if let Some(path) = &args.stats {
        let mut dropped_all: BTreeMap<&str, u64> = DropReason::ALL.iter().map(|r| (r.as_str(), 0)).collect();
        dropped_all.extend(counts.dropped.iter().map(|(k, v)| (*k, *v)));
        let v = serde_json::json!({
            "host": args.host,
            "run_id": run_id,
            "main_host": main_host,
            "forwarded_out": counts.out,
            "forwarded_in": counts.inn,
            "dropped": dropped_all,
            "ignored": counts.ignored,
            "events": counts.events,
        });
        std::fs::write(path, serde_json::to_string_pretty(&v)? + "\n")
            .with_context(|| format!("writing {}", path.display()))?;
    }
    drop(session);
    result?;
    failure.map_or(Ok(()), Err)
}

/// Puts every waiting sample of `inlet` on Zenoh.
fn forward<T: Remote + Payload>(
    inlet: &Inlet<T>,
    scratch: &mut T,
    run_id: &str,
    buf: &mut Vec<u8>,
    put: &mut impl FnMut(&[u8]) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    inlet.drain_events()?;
    let mut err = None;
    inlet.for_each_into(scratch, |s| {
        if err.is_some() {
            return;
        }
        err = remote::encode(run_id, s, buf).map_err(anyhow::Error::from).and_then(|()| put(buf)).err();
    })?;
    err.map_or(Ok(()), Err)
}

enum Delivery {
    Dropped(DropReason),
    Failed(anyhow::Error),
}

/// Checks a sample from Zenoh and publishes it on this host's iceoryx2.
fn deliver(i: &mut Inbound, run_id: &str, topic: &Topic, bytes: &[u8]) -> Result<(), Delivery> {
    fn relay<T: Remote + Payload>(
        o: &Outlet<T>,
        m: &mut T,
        run_id: &str,
        topic: &Topic,
        bytes: &[u8],
    ) -> Result<(), Delivery> {
        remote::decode(run_id, topic, bytes, m).map_err(Delivery::Dropped)?;
        o.send(m).map_err(|e| match e {
            // More rows than this run has robots (the slice is sized by the run): it does not
            // fit, like rows beyond the payload.
            TransportError::Loan { error: iceoryx2::port::LoanError::ExceedsMaxLoanSize, .. } => {
                Delivery::Dropped(DropReason::Content)
            }
            e => Delivery::Failed(e.into()),
        })
    }
    match i {
        Inbound::Measurement(o, m) => relay(o, m, run_id, topic, bytes),
        Inbound::Scan(o, m) => relay(o, m, run_id, topic, bytes),
        Inbound::Leader(o, m) => relay(o, m, run_id, topic, bytes),
        Inbound::Events(o, m) => relay(o, m, run_id, topic, bytes),
        Inbound::Command(o, index, c) => {
            remote::decode(run_id, topic, bytes, c).map_err(Delivery::Dropped)?;
            // Only the robot this key belongs to may drive it.
            if c.robot as usize != *index {
                return Err(Delivery::Dropped(DropReason::Content));
            }
            o.send(c).map_err(|e| Delivery::Failed(e.into()))
        }
    }
}

/// The ready-handshake role of process `name`.
fn role_of(name: &str, robots: &[String]) -> Option<Role> {
    match name {
        "plant" => Some(Role::Plant),
        "sensor" => Some(Role::Sensor),
        r => robots.iter().position(|x| x == r).map(Role::Robot),
    }
}

/// Names of this host's live iceoryx2 nodes.
fn alive_nodes(config: &iceoryx2::config::Config) -> Vec<String> {
    use iceoryx2::node::NodeView;
    let mut v = Vec::new();
    let _ = Node::<Ipc>::list(config, |state| {
        if let NodeState::Alive(view) = state {
            if let Some(d) = view.details() {
                v.push(d.name().to_string());
            }
        }
        CallbackProgression::Continue
    });
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cli_is_consistent() {
        use clap::CommandFactory;
        Args::command().debug_assert();
    }

    #[test]
    fn roles_of_processes() {
        let robots = vec!["leader".to_string(), "f1".to_string()];
        assert_eq!(role_of("plant", &robots), Some(Role::Plant));
        assert_eq!(role_of("f1", &robots), Some(Role::Robot(1)));
        assert_eq!(role_of("f7", &robots), None);
    }
}
