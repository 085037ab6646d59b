//! The port sets a run's processes join with, opened in one place so each binary and the
//! benchmark floor's role of it open the same services in the same order.

use crate::harness::{self, Latest};
use crate::messages::{LeaderEvents, LeaderState, Measurement, Progress, Record, Scan, Truth};
use crate::transport::{
    self, CommandOutlet, CommandSubscriber, Inlet, Ipc, Outlet, Sizing, Timer, Topic, TransportError,
    command_subscriber, events,
};
use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;

/// The plant's ports: what it publishes each tick, each robot's command, and its wake-ups.
#[derive(Debug)]
pub struct PlantPorts {
    /// Every robot's measurement.
    pub measurement: Outlet<Measurement>,
    /// The true states, for the obstacle sensor.
    pub truth: Outlet<Truth>,
    /// Each tick, for the recorder's flight log.
    pub record: Outlet<Record>,
    /// The recorder's flow control.
    pub progress: Inlet<Progress>,
    /// Each robot's command, in robot order.
    pub commands: Vec<CommandSubscriber>,
    /// Any robot's (or the recorder's) wake-up on `formation/commands`.
    pub wakes: Listener<Ipc>,
    /// The launcher's `formation/start`.
    pub start: Listener<Ipc>,
}

impl PlantPorts {
    /// Opens the plant's ports for the robots `names` (leader first) of a run of `sizing`.
    pub fn open(node: &Node<Ipc>, names: &[String], sizing: Sizing) -> Result<Self, TransportError> {
        Ok(Self {
            measurement: Outlet::open(node, &Topic::Measurement, sizing)?,
            truth: Outlet::open(node, &Topic::Truth, sizing)?,
            record: Outlet::open(node, &Topic::Record, sizing)?,
            progress: Inlet::open(node, &Topic::Progress, sizing)?,
            commands: names.iter().map(|n| command_subscriber(node, n, sizing)).collect::<Result<_, _>>()?,
            wakes: transport::listener(node, events::COMMANDS, sizing)?,
            start: transport::listener(node, events::START, sizing)?,
        })
    }
}

/// The leader's ports: the plant's measurements and the sensor's scans in, its state, its
/// events and its command out.
#[derive(Debug)]
pub struct LeaderPorts {
    /// The plant's measurements (read only).
    pub measurement: Latest<Measurement>,
    /// The obstacle sensor's scans (the trigger).
    pub scan: Latest<Scan>,
    /// The leader's state, for the followers.
    pub state_out: Outlet<LeaderState>,
    /// The leader's IOAA events and corrective control.
    pub events_out: Outlet<LeaderEvents>,
    /// The leader's command.
    pub command: CommandOutlet,
}

impl LeaderPorts {
    /// Opens the leader's ports of a run of `sizing`, and the listener of its one wake-up a
    /// tick, on the scan: the plant publishes the measurement of tick k before the truth the
    /// sensor scans, so the scan of tick k finds the measurement already here (on one host;
    /// from a bridge it may come later).
    pub fn open(node: &Node<Ipc>, sizing: Sizing) -> Result<(Self, Listener<Ipc>), TransportError> {
        let measurement = Latest::open(node, &Topic::Measurement, sizing, Measurement::ZERO)?;
        let (scan, wakes) = harness::trigger(node, &Topic::Scan, sizing, Scan::ZERO)?;
        let state_out = Outlet::open(node, &Topic::Leader, sizing)?;
        let events_out = Outlet::open(node, &Topic::LeaderEvents, sizing)?;
        let command = CommandOutlet::open(node, 0, "leader", sizing)?;
        Ok((Self { measurement, scan, state_out, events_out, command }, wakes))
    }
}

/// A follower's ports: the plant's measurements, the leader's state and (for the safety layer)
/// the scans in, its command out.
#[derive(Debug)]
pub struct FollowerPorts {
    /// The plant's measurements (read only).
    pub measurement: Latest<Measurement>,
    /// The leader's state (the trigger).
    pub leader: Latest<LeaderState>,
    /// The safety layer needs this robot's obstacle scan; in paper mode it is not read.
    pub scan: Option<Latest<Scan>>,
    /// This robot's command.
    pub command: CommandOutlet,
}

impl FollowerPorts {
    /// Opens the ports of robot `slot` (named `name`) of a run of `sizing`, the scans only if
    /// `scan`, and the listener of its one wake-up a tick, on the leader's state: the leader's
    /// state of tick k is published after the leader read the measurement and the scan of tick
    /// k, so both are in this process's queues when it comes (on one host; from a bridge they
    /// may come after it).
    pub fn open(
        node: &Node<Ipc>,
        slot: usize,
        name: &str,
        sizing: Sizing,
        scan: bool,
    ) -> Result<(Self, Listener<Ipc>), TransportError> {
        let measurement = Latest::open(node, &Topic::Measurement, sizing, Measurement::ZERO)?;
        let (leader, wakes) = harness::trigger(node, &Topic::Leader, sizing, LeaderState::ZERO)?;
        let scan = if scan { Some(Latest::open(node, &Topic::Scan, sizing, Scan::ZERO)?) } else { None };
        let command = CommandOutlet::open(node, slot, name, sizing)?;
        Ok((Self { measurement, leader, scan, command }, wakes))
    }
}

/// The recorder's ports (`formation run` and the benchmark floor): the plant's records and the
/// leader's events in, flow control out, and the start-up handshake.
#[derive(Debug)]
pub struct RecorderPorts {
    /// The plant's record of every tick.
    pub records: Inlet<Record>,
    /// The leader's IOAA events and corrective control.
    pub leader_events: Inlet<LeaderEvents>,
    /// The newest tick recorded, for the plant's lockstep window.
    pub progress: Outlet<Progress>,
    /// Every process's announcement on `formation/ready`.
    pub ready: Listener<Ipc>,
    /// `formation/start`, for the plant.
    pub start: Notifier<Ipc>,
    /// Paces the start-up wait and the recorder's checks.
    pub timer: Timer,
}

impl RecorderPorts {
    /// Opens the recorder's ports of a run of `sizing`.
    pub fn open(node: &Node<Ipc>, sizing: Sizing) -> Result<Self, TransportError> {
        Ok(Self {
            records: Inlet::open(node, &Topic::Record, sizing)?,
            leader_events: Inlet::open(node, &Topic::LeaderEvents, sizing)?,
            progress: Outlet::open(node, &Topic::Progress, sizing)?,
            ready: transport::listener(node, events::READY, sizing)?,
            start: transport::notifier(node, events::START, sizing)?,
            timer: Timer::new()?,
        })
    }
}
