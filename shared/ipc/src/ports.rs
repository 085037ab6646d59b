//! The port sets a run's processes join with, opened in one place so each binary and the
//! benchmark floor's role of it open the same services in the same order.

use crate::messages::{LeaderEvents, Measurement, Progress, Record, Truth};
use crate::transport::{
    self, CommandSubscriber, Inlet, Ipc, Outlet, Sizing, Timer, Topic, TransportError, command_subscriber, events,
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
