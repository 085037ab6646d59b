//! `formation view`: a running system served live to Foxglove over the Foxglove WebSocket
//! protocol (the official SDK's server), with the channels of [`crate::viz`].
//!
//! Like `formation top` it only subscribes to the run's services (records, IOAA events) and
//! never publishes into the run, so the plant cannot be slowed by it: its subscriptions
//! overwrite their oldest sample when full, and it reads them on its own 25 Hz timer, never
//! woken by the plant. The WebSocket server runs on the SDK's own tokio runtime; a client that
//! is slow or disconnects only loses messages of its own queue.

use crate::viz::{self, Channels, TickView};
use anyhow::Context as _;
use formation_core::ioaa::IoaaEvent;
use formation_core::scenario::Scenario;
use formation_ipc::messages::{LeaderEvents, Record};
use formation_ipc::transport::{self, Reader, Role, Sizing, Timer, Topic};
use formation_log::flightlog::RowRecord;
use foxglove::websocket::Capability;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use std::net::{SocketAddr, TcpListener};
use std::time::Duration;

/// The default `--listen` address (Foxglove's usual port).
pub const DEFAULT_LISTEN: &str = "127.0.0.1:8765";
/// How often the viewer reads the run and sends a scene.
pub const REFRESH: Duration = Duration::from_millis(40);

/// Why a `--listen` address cannot be served: the user's input (exit 2).
#[derive(Debug, thiserror::Error)]
pub enum ListenError {
    /// Not `HOST:PORT` with a numeric IP address.
    #[error("--listen {given}: not an address (want IP:PORT, e.g. {DEFAULT_LISTEN}): {error}")]
    Malformed {
        /// What was given.
        given: String,
        /// Why it does not parse.
        error: std::net::AddrParseError,
    },
    /// The address cannot be bound (in use, or not an address of this machine).
    #[error("--listen {addr}: cannot listen there: {error}")]
    Unavailable {
        /// The address.
        addr: SocketAddr,
        /// What binding it said.
        error: std::io::Error,
    },
}

/// Parses a `--listen` value.
pub fn parse_listen(given: &str) -> Result<SocketAddr, ListenError> {
    given.parse().map_err(|error| ListenError::Malformed { given: given.to_string(), error })
}

/// Checks that `addr` can be listened on now (it is free), so `formation run --view` refuses a
/// bad address before it starts anything.
pub fn check_listen(addr: SocketAddr) -> Result<(), ListenError> {
    TcpListener::bind(addr).map(drop).map_err(|error| ListenError::Unavailable { addr, error })
}

/// What `formation view` serves.
#[derive(Debug, Clone)]
pub struct ViewOptions {
    /// The run to attach to.
    pub run_id: String,
    /// The run's scenario (its robots, obstacles, d_s, d_r and period).
    pub scenario: Scenario,
    /// Where the WebSocket server listens.
    pub listen: SocketAddr,
}

/// Where `formation view RUN_ID` looks for the run's scenario without `--scenario`: the default
/// run directory's `scenario.toml`.
pub fn default_scenario_path(run_id: &str) -> std::path::PathBuf {
    std::path::PathBuf::from("runs").join(run_id).join("scenario.toml")
}

/// Starts the WebSocket server on `listen` and the channels in its context.
fn serve(scenario: &Scenario, listen: SocketAddr) -> anyhow::Result<(foxglove::WebSocketServerHandle, Channels)> {
    let ctx = foxglove::Context::new();
    let channels = Channels::new(&ctx, scenario)?;
    let server = ctx
        .websocket_server()
        .name(format!("formation {}", scenario.name))
        .bind(listen.ip().to_string(), listen.port())
        .capabilities([Capability::Time])
        .start_blocking()
        .map_err(|e| match e {
            foxglove::FoxgloveError::Bind(error) => {
                anyhow::Error::new(ListenError::Unavailable { addr: listen, error })
            }
            e => anyhow::Error::new(e).context(format!("starting the WebSocket server on {listen}")),
        })?;
    Ok((server, channels))
}

/// Serves run `opts.run_id` until it ends (its last record), its namespace goes, or
/// SIGINT/SIGTERM.
pub fn view(opts: &ViewOptions) -> anyhow::Result<()> {
    let (server, mut channels) = serve(&opts.scenario, opts.listen)?;
    let config = transport::config(&opts.run_id)?;
    let node = transport::node(&config, &format!("view-{}", std::process::id()))?;
    let records = Reader::<Record>::attach(&node, &Topic::Record).context("attaching to the run's records")?;
    let events = Reader::<LeaderEvents>::attach(&node, &Topic::LeaderEvents).context("attaching to the IOAA events")?;
    transport::announce_ready(&node, Role::Viewer, Sizing::of(&opts.scenario)?)?;
    let timer = Timer::new()?;
    timer.every(REFRESH)?;
    let ws = transport::waitset()?;
    let _g = transport::attach(&ws, "timer", &timer)?;
    eprintln!(
        "formation view: run {} on ws://{} (Foxglove: Open connection, Foxglove WebSocket, this URL)",
        opts.run_id, opts.listen
    );
    let scenario = &opts.scenario;
    let mut buf = Box::new(Record::ZERO);
    let mut scratch = Box::new(Record::ZERO);
    let mut rows: Vec<RowRecord> = Vec::new();
    let mut status: Vec<u8> = Vec::new();
    let mut last_tick: Option<u64> = None;
    let mut read = 0u64;
    let mut pending = std::collections::VecDeque::new();
    let mut ended = false;
    let mut failure = None;
    // Reads what came since the last wake-up; returns whether the run has ended.
    let mut step = || -> anyhow::Result<bool> {
        timer.ack();
        // IOAA events go out in tick order with the records (an event of tick k before record
        // k's messages), so `/events` stays in time order; those ahead of every record read wait.
        events.for_each(|e| pending.extend(e.events()))?;
        let mut newest = None;
        let mut err = None;
        records.for_each_into(&mut scratch, |r| {
            if last_tick.is_some_and(|k| r.tick <= k) || err.is_some() {
                return;
            }
            while pending.front().is_some_and(|ev: &IoaaEvent| ev.tick <= r.tick) {
                if let Some(ev) = pending.pop_front() {
                    channels.ioaa(&ev, scenario.time(ev.tick));
                }
            }
            *buf = *r;
            viz::rows_of(&buf, &mut rows, &mut status);
            let k = TickView { tick: buf.tick, t: scenario.time(buf.tick), rows: &rows, status: &status };
            // The scene goes with the newest record of this wake-up (below); every record
            // gives the per-tick channels.
            err = channels.tick(&k).err();
            last_tick = Some(buf.tick);
            read += 1;
            ended |= buf.flags & Record::LAST != 0;
            newest = Some(buf.tick);
        })?;
        if let Some(e) = err {
            return Err(e);
        }
        if newest.is_some() {
            let t = scenario.time(buf.tick);
            channels.scene(&TickView { tick: buf.tick, t, rows: &rows, status: &status });
            server.broadcast_time(viz::nanos(t));
        }
        Ok(ended || !transport::root_dir(&opts.run_id).exists())
    };
    let result = transport::wait_and_process(&ws, "view", |_| match step() {
        Ok(true) => CallbackProgression::Stop,
        Ok(false) => CallbackProgression::Continue,
        Err(e) => {
            failure = Some(e);
            CallbackProgression::Stop
        }
    });
    server.stop().wait_blocking();
    eprintln!(
        "formation view: {read} records of run {} read, the last of tick {}",
        opts.run_id,
        last_tick.map_or("-".to_string(), |k| k.to_string())
    );
    let r = result?;
    if let Some(e) = failure {
        return Err(e);
    }
    match r {
        WaitSetRunResult::Interrupt | WaitSetRunResult::TerminationRequest | WaitSetRunResult::StopRequest => Ok(()),
        other => anyhow::bail!("formation view: the wait ended: {other:?}"),
    }
}
