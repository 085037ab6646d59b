//! The Unix-domain-socket baseline: the same chain (plant → sensor → leader → followers →
//! plant, plant → recorder → plant) as separate processes, one stream socket per hop, blocking
//! reads, each message bincode-encoded through `formation_log::codec` with a payload as large as the
//! iceoryx2 one. No control work, as in the floor.

use crate::procs::{self, Children};
use anyhow::{Context, bail};
use formation_ipc::latency::Latency;
use formation_ipc::messages::{CommandWire, LeaderState, Measurement, Progress, Record, Scan, Truth};
use formation_ipc::transport::RECORD_WINDOW;
use serde::{Deserialize, Serialize};
use std::io::{Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// One message: the tick and as many f64 as the iceoryx2 payload has bytes / 8.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Msg {
    tick: u64,
    flags: u32,
    data: Vec<f64>,
}

impl Msg {
    fn sized<T>(tick: u64) -> Self {
        Self { tick, flags: 0, data: vec![0.0; size_of::<T>() / 8] }
    }
}

/// Which process of the baseline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum UdsRole {
    /// Sends truth and measurements, reads every command, records.
    Plant,
    /// Truth → scan.
    Sensor,
    /// Measurement + scan → leader state (to each follower) + command.
    Leader,
    /// Measurement + leader state → command.
    Follower,
}

impl UdsRole {
    fn as_str(self) -> &'static str {
        match self {
            UdsRole::Plant => "plant",
            UdsRole::Sensor => "sensor",
            UdsRole::Leader => "leader",
            UdsRole::Follower => "follower",
        }
    }
}

/// What a role is told.
#[derive(Debug, Clone)]
pub struct UdsArgs {
    /// The directory of the sockets.
    pub dir: PathBuf,
    /// Robot index of a follower.
    pub index: usize,
    /// Followers.
    pub followers: usize,
    /// Ticks.
    pub ticks: u64,
    /// The plant: where to write the latency histogram.
    pub latency_file: Option<PathBuf>,
}

/// How long the processes have to find each other.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(10);

fn sock(dir: &Path, name: &str) -> PathBuf {
    dir.join(format!("{name}.sock"))
}

fn bind(dir: &Path, name: &str) -> anyhow::Result<UnixListener> {
    let p = sock(dir, name);
    UnixListener::bind(&p).with_context(|| format!("binding {}", p.display()))
}

/// Connects to `name`, retrying every 2 ms (start-up only) until it is bound.
fn connect(dir: &Path, name: &str) -> anyhow::Result<UnixStream> {
    let p = sock(dir, name);
    let deadline = Instant::now() + CONNECT_TIMEOUT;
    loop {
        match UnixStream::connect(&p) {
            Ok(s) => return Ok(s),
            Err(e) if Instant::now() > deadline => {
                return Err(e).with_context(|| format!("connecting {}", p.display()));
            }
            Err(_) => std::thread::sleep(Duration::from_millis(2)),
        }
    }
}

fn accept(l: &UnixListener) -> anyhow::Result<UnixStream> {
    Ok(l.accept().context("accept")?.0)
}

/// Writes one length-prefixed frame in one write.
fn send(s: &mut UnixStream, m: &Msg, buf: &mut Vec<u8>) -> anyhow::Result<()> {
    buf.clear();
    buf.extend_from_slice(&[0; 4]);
    let n = formation_log::codec::encode_into(m, buf)?;
    buf[..4].copy_from_slice(&u32::try_from(n)?.to_le_bytes());
    s.write_all(buf).context("send")?;
    Ok(())
}

/// Reads one frame (blocking); `None` at end of stream.
fn recv(s: &mut UnixStream, buf: &mut Vec<u8>) -> anyhow::Result<Option<Msg>> {
    let mut len = [0u8; 4];
    match s.read_exact(&mut len) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(None),
        Err(e) => return Err(e).context("receive"),
    }
    buf.resize(u32::from_le_bytes(len) as usize, 0);
    s.read_exact(buf).context("receive")?;
    Ok(Some(formation_log::codec::decode::<Msg>(buf)?.0))
}

/// Runs one role process.
pub fn role(kind: UdsRole, a: &UdsArgs) -> anyhow::Result<()> {
    nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGTERM).context("prctl(PR_SET_PDEATHSIG)")?;
    let d = &a.dir;
    let mut buf = Vec::new();
    let mut out = Vec::new();
    match kind {
        UdsRole::Plant => {
            let robots = a.followers + 1;
            let cmd_l: Vec<UnixListener> =
                (0..robots).map(|r| bind(d, &format!("cmd-{r}"))).collect::<Result<_, _>>()?;
            let prog_l = bind(d, "progress")?;
            let mut truth = connect(d, "truth")?;
            let mut meas: Vec<UnixStream> =
                (0..robots).map(|r| connect(d, &format!("meas-{r}"))).collect::<Result<_, _>>()?;
            let mut record = connect(d, "record")?;
            let mut cmds: Vec<UnixStream> = cmd_l.iter().map(accept).collect::<Result<_, _>>()?;
            let mut progress = accept(&prog_l)?;
            let mut lat = Latency::new();
            let (mut sent, mut acked) = (0u64, 0u64);
            for k in 0..a.ticks {
                let t0 = Instant::now();
                send(&mut truth, &Msg::sized::<Truth>(k), &mut out)?;
                let m = Msg::sized::<Measurement>(k);
                for s in &mut meas {
                    send(s, &m, &mut out)?;
                }
                for (r, s) in cmds.iter_mut().enumerate() {
                    let c = recv(s, &mut buf)?.with_context(|| format!("robot {r} hung up at tick {k}"))?;
                    anyhow::ensure!(c.tick == k, "robot {r}: command of tick {} at tick {k}", c.tick);
                }
                lat.record_ns(i64::try_from(t0.elapsed().as_nanos()).unwrap_or(i64::MAX));
                let mut rec = Msg::sized::<Record>(k);
                rec.flags = if k + 1 == a.ticks { Record::LAST } else { 0 };
                send(&mut record, &rec, &mut out)?;
                sent += 1;
                while sent - acked > RECORD_WINDOW {
                    recv(&mut progress, &mut buf)?.context("the recorder hung up")?;
                    acked += 1;
                }
            }
            if let Some(p) = &a.latency_file {
                lat.write(p)?;
            }
        }
        UdsRole::Sensor => {
            let l = bind(d, "truth")?;
            let mut scan = connect(d, "scan")?;
            let mut truth = accept(&l)?;
            while let Some(t) = recv(&mut truth, &mut buf)? {
                send(&mut scan, &Msg::sized::<Scan>(t.tick), &mut out)?;
            }
        }
        UdsRole::Leader => {
            let (ml, sl) = (bind(d, "meas-0")?, bind(d, "scan")?);
            let mut states: Vec<UnixStream> =
                (1..=a.followers).map(|i| connect(d, &format!("state-{i}"))).collect::<Result<_, _>>()?;
            let mut cmd = connect(d, "cmd-0")?;
            let (mut meas, mut scan) = (accept(&ml)?, accept(&sl)?);
            while let Some(m) = recv(&mut meas, &mut buf)? {
                let Some(s) = recv(&mut scan, &mut buf)? else { break };
                anyhow::ensure!(s.tick == m.tick, "scan of tick {} with measurement {}", s.tick, m.tick);
                let st = Msg::sized::<LeaderState>(m.tick);
                for s in &mut states {
                    send(s, &st, &mut out)?;
                }
                send(&mut cmd, &Msg::sized::<CommandWire>(m.tick), &mut out)?;
            }
        }
        UdsRole::Follower => {
            let i = a.index;
            anyhow::ensure!((1..=a.followers).contains(&i), "--index {i}: followers are 1 to {}", a.followers);
            let (ml, sl) = (bind(d, &format!("meas-{i}"))?, bind(d, &format!("state-{i}"))?);
            let mut cmd = connect(d, &format!("cmd-{i}"))?;
            let (mut meas, mut state) = (accept(&ml)?, accept(&sl)?);
            while let Some(m) = recv(&mut meas, &mut buf)? {
                let Some(s) = recv(&mut state, &mut buf)? else { break };
                anyhow::ensure!(s.tick == m.tick, "leader state of tick {} with measurement {}", s.tick, m.tick);
                send(&mut cmd, &Msg::sized::<CommandWire>(m.tick), &mut out)?;
            }
        }
    }
    Ok(())
}

/// A directory removed when dropped.
struct TempDir(PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// What one baseline run measured.
#[derive(Debug)]
pub struct UdsOutcome {
    /// Ticks recorded.
    pub ticks: u64,
    /// From the first record's connection to the last record (s).
    pub wall_s: f64,
    /// The plant's loop-closure latency.
    pub latency: Latency,
}

/// Runs the baseline once: spawns the roles (this executable), records in this process.
pub fn run(exe: &Path, followers: usize, ticks: u64, n: usize, stall: Duration) -> anyhow::Result<UdsOutcome> {
    let dir = TempDir(std::env::temp_dir().join(format!("formation-bench-uds-{}-{n}", std::process::id())));
    let _ = std::fs::remove_dir_all(&dir.0);
    std::fs::create_dir_all(&dir.0).with_context(|| format!("creating {}", dir.0.display()))?;
    let latency_path = dir.0.join("latency.json");
    let record_l = bind(&dir.0, "record")?;
    let mut children = Children::default();
    let common = |role: UdsRole, index: usize| -> Vec<String> {
        let mut v: Vec<String> =
            ["--uds-role", role.as_str(), "--index", &index.to_string()].iter().map(|s| s.to_string()).collect();
        v.extend(["--followers".into(), followers.to_string(), "--role-ticks".into(), ticks.to_string()]);
        v.extend(["--uds-dir".into(), dir.0.display().to_string()]);
        v
    };
    let mut plant = common(UdsRole::Plant, 0);
    plant.extend(["--latency-file".into(), latency_path.display().to_string()]);
    children.spawn("plant", exe, &plant)?;
    children.spawn("sensor", exe, &common(UdsRole::Sensor, 0))?;
    children.spawn("leader", exe, &common(UdsRole::Leader, 0))?;
    for i in 1..=followers {
        children.spawn(&formation_core::scenario::robot_name(i), exe, &common(UdsRole::Follower, i))?;
    }
    let mut progress = {
        let deadline = Instant::now() + CONNECT_TIMEOUT;
        loop {
            if let Some((name, st)) = children.exited() {
                bail!("{name} exited during start-up ({st})");
            }
            match UnixStream::connect(sock(&dir.0, "progress")) {
                Ok(s) => break s,
                Err(_) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(2)),
                Err(e) => return Err(e).context("connecting to the plant's progress socket"),
            }
        }
    };
    let mut record = accept(&record_l)?;
    record.set_read_timeout(Some(stall))?;
    let (mut buf, mut out) = (Vec::new(), Vec::new());
    let started = Instant::now();
    let mut got = 0u64;
    loop {
        let r = recv(&mut record, &mut buf)
            .with_context(|| format!("no record for {stall:?} after {got} ticks"))?
            .with_context(|| format!("the plant hung up after {got} ticks"))?;
        anyhow::ensure!(r.tick == got, "record of tick {} after {got} records", r.tick);
        got += 1;
        // The plant leaves after the last record; it does not read the last acks.
        let _ = send(&mut progress, &Msg::sized::<Progress>(r.tick), &mut out);
        if r.flags & Record::LAST != 0 {
            break;
        }
    }
    let wall_s = started.elapsed().as_secs_f64();
    let (by_themselves, st) = children.wait_all_for(Duration::from_secs(5));
    anyhow::ensure!(by_themselves, "the baseline's processes did not end after the last tick");
    procs::check_statuses(&st)?;
    let latency = Latency::read(&latency_path)?;
    Ok(UdsOutcome { ticks: got, wall_s, latency })
}
