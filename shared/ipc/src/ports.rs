//! The port sets a run's processes join with, opened in one place so each binary and the
//! benchmark floor's role of it open the same services in the same order.

use crate::messages::{LeaderEvents, Measurement, Progress, Record, Truth};
use crate::transport::{
    self, CommandSubscriber, Inlet, Ipc, Outlet, Timer, Topic, TransportError, command_subscriber, events,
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
    /// Opens the plant's ports for the robots `names` (leader first).
    pub fn open(node: &Node<Ipc>, names: &[String]) -> Result<Self, TransportError> {
        Ok(Self {
            measurement: Outlet::open(node, &Topic::Measurement)?,
            truth: Outlet::open(node, &Topic::Truth)?,
            record: Outlet::open(node, &Topic::Record)?,
            progress: Inlet::open(node, &Topic::Progress)?,
            commands: names.iter().map(|n| command_subscriber(node, n)).collect::<Result<_, _>>()?,
            wakes: transport::listener(node, events::COMMANDS)?,
            start: transport::listener(node, events::START)?,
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
    /// Opens the recorder's ports.
    pub fn open(node: &Node<Ipc>) -> Result<Self, TransportError> {
        Ok(Self {
            records: Inlet::open(node, &Topic::Record)?,
            leader_events: Inlet::open(node, &Topic::LeaderEvents)?,
            progress: Outlet::open(node, &Topic::Progress)?,
            ready: transport::listener(node, events::READY)?,
            start: transport::notifier(node, events::START)?,
            timer: Timer::new()?,
        })
    }
}
