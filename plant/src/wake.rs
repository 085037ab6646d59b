//! The plant's work at a wake-up of its WaitSet: drain every input, the watchdog's checks, then
//! as many lockstep ticks as the commands allow, or the realtime tick that is due.

use crate::tick::{Loop, NODE_SCAN, WATCHDOG};
use formation_core::scenario::TimingMode;
use formation_ipc::latency::Latency;
use formation_ipc::messages::{CommandWire, Measurement, Progress, Record, Truth};
use formation_ipc::transport::{self, Inlet, Ipc, Outlet, Timer};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use std::path::Path;

/// The plant's ports and timers.
pub(crate) struct Ports {
    pub(crate) measurement: Outlet<Measurement>,
    pub(crate) truth: Outlet<Truth>,
    pub(crate) record: Outlet<Record>,
    pub(crate) progress: Inlet<Progress>,
    /// Each robot's command, in robot order.
    pub(crate) subs: Vec<Subscriber<Ipc, CommandWire, ()>>,
    /// Any robot's command came.
    pub(crate) commands: Listener<Ipc>,
    /// Realtime: the next tick's deadline.
    pub(crate) timer: Timer,
    /// Every [`WATCHDOG`].
    pub(crate) watchdog: Timer,
}

/// The wait loop's state besides the tick's: the node scan and `--latency-histogram`.
pub(crate) struct Wake<'a> {
    lp: Loop,
    ports: &'a Ports,
    config: &'a iceoryx2::config::Config,
    /// Realtime: the dead-node scan, on a thread of its own so it never delays a tick.
    scan: Option<transport::DeadNodeScan>,
    /// Tick k's publish time, the histogram and the last tick whose latency is recorded.
    published_ns: i64,
    latency: Option<Latency>,
    latency_path: Option<&'a Path>,
    latency_tick: Option<u64>,
}

impl<'a> Wake<'a> {
    /// Publishes the first tick (and, realtime, arms the timer for the next).
    pub(crate) fn start(
        mut lp: Loop,
        ports: &'a Ports,
        config: &'a iceoryx2::config::Config,
        latency_path: Option<&'a Path>,
    ) -> anyhow::Result<Self> {
        let scan = match lp.mode {
            TimingMode::Realtime => Some(transport::DeadNodeScan::start(config, NODE_SCAN)?),
            TimingMode::Lockstep => None,
        };
        // Tick k is due at started_ns + k·T. A resumed plant (k > 0) goes on from now: its next
        // tick is one period away, not k periods (which froze the run for as long as it had run).
        lp.started_ns = transport::now_ns() - lp.k as i64 * lp.period_ns;
        let latency = latency_path.map(|_| Latency::new());
        let published_ns = transport::now_ns();
        lp.publish(&ports.measurement, &ports.truth)?;
        if lp.mode == TimingMode::Realtime {
            ports.timer.fire_at(lp.started_ns + (lp.k as i64 + 1) * lp.period_ns)?;
        }
        Ok(Self { lp, ports, config, scan, published_ns, latency, latency_path, latency_tick: None })
    }

    /// One wake-up; `timer` and `watchdog`: whether they fired.
    pub(crate) fn on_wake(&mut self, timer: bool, watchdog: bool) -> anyhow::Result<()> {
        let p = self.ports;
        // Every wake-up drains every listener and reads every input: iceoryx2 0.10 can lose
        // a notification under load (seen on formation/commands in long lockstep runs), and
        // the watchdog then costs one period instead of the run.
        p.progress.drain_events()?;
        let lp = &mut self.lp;
        p.progress.for_each(|q| lp.recorded = Some(lp.recorded.map_or(q.tick, |r| r.max(q.tick))))?;
        p.commands.try_wait(|_| {}).map_err(transport::err("listen on commands"))?;
        if watchdog {
            self.on_watchdog()?;
        }
        if self.lp.done {
            return Ok(());
        }
        self.lp.poll(&p.subs)?;
        if let Some(h) = self.latency.as_mut() {
            if self.lp.have_all() && self.latency_tick != Some(self.lp.k) {
                h.record_ns(transport::now_ns() - self.published_ns);
                self.latency_tick = Some(self.lp.k);
            }
        }
        match self.lp.mode {
            TimingMode::Lockstep => self.lockstep_ticks()?,
            TimingMode::Realtime if timer => self.realtime_tick()?,
            TimingMode::Realtime => {}
        }
        if let (true, Some(path)) = (self.lp.done, self.latency_path) {
            if let Some(h) = self.latency.take() {
                h.write(path)?;
            }
        }
        Ok(())
    }

    fn on_watchdog(&mut self) -> anyhow::Result<()> {
        let p = self.ports;
        p.watchdog.ack();
        // A process restarted while the plant waits (lockstep, held up by a dead
        // sensor) gets the last measurement and truth within a watchdog period.
        p.measurement.update_connections()?;
        p.truth.update_connections()?;
        // Realtime: what the scan's thread found (every NODE_SCAN); lockstep: a scan here, only
        // while the plant is held up waiting for a command.
        if let Some(scan) = &self.scan {
            let lp = &mut self.lp;
            scan.found(|name| lp.dead(name));
            return Ok(());
        }
        if !self.lp.done && self.lp.waiting_since.elapsed() >= WATCHDOG {
            self.lp.scan_nodes(self.config);
            self.lp.check_stall();
        }
        Ok(())
    }

    /// Lockstep: every tick whose commands are all in (and the recorder's window allows).
    fn lockstep_ticks(&mut self) -> anyhow::Result<()> {
        let p = self.ports;
        // Flow control only when a recorder listens (a hand-started plant may have none).
        let recorder = p.record.subscribers() > 0;
        while !self.lp.done && self.lp.have_all() && (!recorder || self.lp.window_open()) {
            self.lp.finish(&p.record, None, false)?;
            if !self.lp.done {
                self.published_ns = transport::now_ns();
                self.lp.publish(&p.measurement, &p.truth)?;
            }
        }
        Ok(())
    }

    /// Realtime: the tick whose deadline the timer marked.
    fn realtime_tick(&mut self) -> anyhow::Result<()> {
        let p = self.ports;
        p.timer.ack();
        let due = self.lp.started_ns + (self.lp.k as i64 + 1) * self.lp.period_ns;
        let late = transport::now_ns() - due;
        let excused = formation_core::plant::excused(due - self.published_ns, self.lp.period_ns);
        self.lp.finish(&p.record, Some(late), excused)?;
        if !self.lp.done {
            self.published_ns = transport::now_ns();
            self.lp.publish(&p.measurement, &p.truth)?;
            p.timer.fire_at(due + self.lp.period_ns)?;
        }
        Ok(())
    }
}
