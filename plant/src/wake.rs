//! The plant's step on the process harness (`formation_ipc::harness::run_on`; in lockstep woken
//! by any robot's command and the recorder's progress, in realtime by its deadlines): the
//! watchdog's checks when due, then as many lockstep ticks as the commands allow, or the
//! realtime tick that is due. The harness's watch timer is set to [`Wake::next_ns`].

use crate::tick::{Loop, NODE_SCAN, WATCHDOG};
use formation_core::scenario::TimingMode;
use formation_ipc::harness::Step;
use formation_ipc::latency::Latency;
use formation_ipc::ports::PlantPorts as Ports;
use formation_ipc::transport;
use std::path::Path;

/// The wait loop's state besides the tick's: the node scan and `--latency-histogram`.
pub(crate) struct Wake<'a> {
    lp: Loop,
    ports: &'a Ports,
    config: &'a iceoryx2::config::Config,
    /// Realtime: the dead-node scan, on a thread of its own so it never delays a tick.
    scan: Option<transport::DeadNodeScan>,
    latency: Option<Latency>,
    latency_path: Option<&'a Path>,
    latency_tick: Option<u64>,
    /// When the watchdog's checks are next due (every [`WATCHDOG`]).
    watchdog_ns: i64,
}

impl<'a> Wake<'a> {
    /// Publishes the first tick; [`Wake::next_ns`] is then the first look.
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
        lp.publish(&ports.measurement, &ports.truth)?;
        let watchdog_ns = lp.published_ns + WATCHDOG.as_nanos() as i64;
        Ok(Self { lp, ports, config, scan, latency, latency_path, latency_tick: None, watchdog_ns })
    }

    /// Realtime: when the tick after the published one is due.
    fn due_ns(&self) -> i64 {
        self.lp.started_ns + (self.lp.k as i64 + 1) * self.lp.period_ns
    }

    /// When to look again if no command comes: in realtime the next deadline (the watchdog's
    /// checks go with the first deadline after they are due, so at least once a period; a
    /// wake-up of their own cost the plant half a wake-up a tick more at T = 10 ms), otherwise
    /// the watchdog.
    pub(crate) fn next_ns(&self) -> i64 {
        match self.lp.mode {
            TimingMode::Realtime if !self.lp.done => self.due_ns(),
            _ => self.watchdog_ns,
        }
    }
}

impl Step for Wake<'_> {
    /// One wake-up. The harness has drained the command and progress listeners (every
    /// wake-up: iceoryx2 0.10 can lose a notification under load, seen on formation/commands
    /// in long lockstep runs, and the watchdog then costs one period instead of the run); every
    /// input is read here.
    fn on_wake(&mut self, now_ns: i64) -> anyhow::Result<i64> {
        let p = self.ports;
        let lp = &mut self.lp;
        p.progress.for_each(|q| lp.recorded = Some(lp.recorded.map_or(q.tick, |r| r.max(q.tick))))?;
        if now_ns >= self.watchdog_ns {
            self.watchdog_ns = now_ns + WATCHDOG.as_nanos() as i64;
            self.on_watchdog()?;
        }
        if !self.lp.done {
            self.tick(now_ns)?;
        }
        Ok(self.next_ns())
    }
}

impl Wake<'_> {
    /// The commands, then the ticks they allow (lockstep) or the one that is due (realtime).
    fn tick(&mut self, now_ns: i64) -> anyhow::Result<()> {
        let p = self.ports;
        self.lp.poll(&p.commands)?;
        if let Some(h) = self.latency.as_mut() {
            if self.lp.have_all() && self.latency_tick != Some(self.lp.k) {
                h.record_ns(transport::now_ns() - self.lp.published_ns);
                self.latency_tick = Some(self.lp.k);
            }
        }
        match self.lp.mode {
            TimingMode::Lockstep => self.lockstep_ticks()?,
            TimingMode::Realtime if now_ns >= self.due_ns() => self.realtime_tick()?,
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
                self.lp.publish(&p.measurement, &p.truth)?;
            }
        }
        Ok(())
    }

    /// Realtime: the tick whose deadline has come.
    fn realtime_tick(&mut self) -> anyhow::Result<()> {
        let p = self.ports;
        let due = self.due_ns();
        let late = transport::now_ns() - due;
        let excused = formation_core::plant::excused(due - self.lp.published_ns, self.lp.period_ns);
        self.lp.finish(&p.record, Some(late), excused)?;
        if !self.lp.done {
            self.lp.publish(&p.measurement, &p.truth)?;
        }
        Ok(())
    }
}
