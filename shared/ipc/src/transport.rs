//! iceoryx2 transport: one namespace per run, the service layout, one place that sets the
//! project's QoS, and a timerfd the WaitSets can wait on.
//!
//! # Services of a run (SPEC §8)
//! | topic | publisher → subscribers |
//! | --- | --- |
//! | `formation/measurement` | plant → leader, followers ([`Measurement`]) |
//! | `formation/truth` | plant → sensor ([`Truth`]) |
//! | `formation/scan` | sensor → leader, followers ([`Scan`]) |
//! | `formation/leader` | leader → followers ([`LeaderState`]) |
//! | `formation/leader-events` | leader → recorder ([`LeaderEvents`], only when there are any) |
//! | `formation/command/<robot>` | that robot → plant ([`CommandWire`]; one publisher at most) |
//! | `formation/record` | plant → recorder ([`Record`]) |
//! | `formation/progress` | recorder → plant ([`Progress`]) |
//!
//! Every topic has an event service of the same name whose notifications wake the subscribers;
//! the robots and the recorder wake the plant through the one `formation/commands` event
//! (event id = robot index, or [`RECORDER_EVENT`]). Processes announce themselves on
//! `formation/ready` (event id [`ready_id`]) and the plant starts on `formation/start`.
//!
//! # Sizes
//! Every service is made for the run's robots, not for [`MAX_ROBOTS`]: each process opens it
//! with the run's [`Sizing`] (the scenario's robot count), and a publisher's shared memory is
//! one sample per slot of every subscriber's queue, so it grows with the subscriber count the
//! service is made for. The topics every robot reads (measurement, scan, leader state) and the
//! events are made for the run's robots and [`SPARE_PORTS`]; the others (truth, commands,
//! records, progress, IOAA events), read by the plant, the sensor, the recorder, a bridge and
//! tools only, for [`SPARE_PORTS`] whatever the run. The payloads that grow with the robots
//! cross as a slice as long as the run has robots ([`crate::payload`]). A tool that watches a
//! run it did not start ([`Reader::attach`]) opens the topics as they are and never makes one.
//!
//! [`Measurement`]: crate::messages::Measurement
//! [`Truth`]: crate::messages::Truth
//! [`Scan`]: crate::messages::Scan
//! [`LeaderState`]: crate::messages::LeaderState
//! [`LeaderEvents`]: crate::messages::LeaderEvents
//! [`CommandWire`]: crate::messages::CommandWire
//! [`Record`]: crate::messages::Record
//! [`Progress`]: crate::messages::Progress

use crate::messages::{CommandStamp, CommandWire, MAX_ROBOTS};
use crate::payload::{self, Payload, SendFailure};
use iceoryx2::node::NodeCreationFailure;
use iceoryx2::port::listener::ListenerCreateError;
use iceoryx2::port::listener::ListenerWaitError;
use iceoryx2::port::notifier::NotifierCreateError;
use iceoryx2::port::notifier::NotifierNotifyError;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::port::update_connections::ConnectionFailure;
use iceoryx2::port::{LoanError, ReceiveError, SendError};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::{EventOpenError, EventOpenOrCreateError};
use iceoryx2::service::builder::publish_subscribe::{
    Builder as PublishSubscribeBuilder, PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::{event, publish_subscribe};
use iceoryx2::service::service_name::ServiceNameError;
use iceoryx2::waitset::{WaitSetAttachmentError, WaitSetCreateError, WaitSetGuard, WaitSetRunError};
use nix::sys::time::TimeSpec;
use nix::sys::timerfd::{ClockId, Expiration, TimerFd, TimerFlags, TimerSetTimeFlags};
use std::fmt::Debug;
use std::os::fd::{AsFd, AsRawFd};
use std::path::PathBuf;
use std::time::Duration;
use thiserror::Error;

/// The iceoryx2 service type every process uses.
pub type Ipc = ipc::Service;

/// Where each run's iceoryx2 files live: `<RUN_ROOT>/<run id>/`.
pub const RUN_ROOT: &str = "/tmp/iceoryx2/formation";

/// Event id the recorder uses on `formation/commands` when it has written a tick.
pub const RECORDER_EVENT: usize = 200;

/// The viewer's event id on `formation/ready` (beyond every robot's, 2 + r).
const VIEWER_READY: usize = RECORDER_EVENT + 1;

/// Largest event id in use.
const EVENT_ID_MAX: usize = 255;

/// Ports a service has beyond the run's robots: the plant, the sensor, the recorder, a bridge,
/// `formation top` and `formation view`, and a restarted process whose dead predecessor's port
/// is not cleaned up yet. The topics no robot reads have this many subscribers at most.
pub const SPARE_PORTS: usize = 8;

/// How long [`Reader::attach`] waits for a run's topic to appear.
const ATTACH_WAIT: Duration = Duration::from_secs(2);

/// What a run's services are made for: its robot count (leader included), from the scenario
/// every process of the run reads. Each process opens the run's services with the same sizing;
/// iceoryx2 refuses an opener that asks for more ports than the service was made with
/// ([`TransportError::OpenTopic`], [`TransportError::OpenEvent`], with a hint saying so), and
/// accepts one that asks for fewer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sizing {
    robots: usize,
}

impl Sizing {
    /// The largest run: [`MAX_ROBOTS`] robots.
    pub const MAX: Sizing = Sizing { robots: MAX_ROBOTS };

    /// A run of `robots` robots, leader included (1 to [`MAX_ROBOTS`]).
    pub fn robots(robots: usize) -> Result<Self, TransportError> {
        if (1..=MAX_ROBOTS).contains(&robots) { Ok(Self { robots }) } else { Err(TransportError::Sizing { robots }) }
    }

    /// A run of the leader and `followers` followers.
    pub fn followers(followers: usize) -> Result<Self, TransportError> {
        Self::robots(followers.saturating_add(1))
    }

    /// The run of `scenario`.
    pub fn of(scenario: &formation_core::scenario::Scenario) -> Result<Self, TransportError> {
        Self::followers(scenario.followers.len())
    }

    /// The robot count, leader included.
    pub fn robot_count(self) -> usize {
        self.robots
    }

    /// The subscribers `topic`'s service is made for: every robot reads the measurements, the
    /// scans and the leader state; the other topics have the plant, the sensor, the recorder, a
    /// bridge and tools as readers.
    pub fn subscribers(self, topic: &Topic) -> usize {
        match topic {
            Topic::Measurement | Topic::Scan | Topic::Leader => self.robots + SPARE_PORTS,
            Topic::Truth | Topic::LeaderEvents | Topic::Command(_) | Topic::Record | Topic::Progress => SPARE_PORTS,
        }
    }

    /// The nodes `topic`'s service is made for: its subscribers, its publisher and a restarted
    /// one whose dead predecessor is not cleaned up yet.
    pub fn nodes(self, topic: &Topic) -> usize {
        self.subscribers(topic) + 2
    }

    /// The notifiers, listeners and nodes of every event service: each robot notifies
    /// `formation/commands` and `formation/ready`; the events are small (no payload), so every
    /// one is made alike.
    pub fn event_ports(self) -> usize {
        self.robots + SPARE_PORTS
    }
}

/// A transport failure: one variant per operation, each keeping iceoryx2's own error value
/// (match on it; never on the text) and naming the topic, event or loop it was for. The names
/// are built only when an operation fails: the hot paths (loan, send, notify, receive, listen)
/// allocate nothing when they succeed (`tests/no_alloc.rs`).
#[derive(Debug, Error)]
pub enum TransportError {
    /// The run id cannot name files.
    #[error("run id `{0}`: use 1 to 40 characters from A-Z, a-z, 0-9, '-' and '_'")]
    BadRunId(String),
    /// A run's services were asked for a robot count no run can have.
    #[error("services for {robots} robots: a run has 1 to {MAX_ROBOTS} (the leader and up to {} followers)", MAX_ROBOTS - 1)]
    Sizing {
        /// The robot count asked for.
        robots: usize,
    },
    /// iceoryx2 refused a name (a node's, a file prefix, a root path).
    #[error("{kind} `{name}`: {error:?}")]
    Name {
        /// What the name was for.
        kind: &'static str,
        /// The name.
        name: String,
        /// iceoryx2's error.
        error: SemanticStringError,
    },
    /// iceoryx2 refused a service name.
    #[error("service name `{name}`: {error:?}")]
    ServiceName {
        /// The name.
        name: String,
        /// iceoryx2's error.
        error: ServiceNameError,
    },
    /// The node could not be created.
    #[error("create node {name}: {error:?}")]
    Node {
        /// The node's name.
        name: String,
        /// iceoryx2's error.
        error: NodeCreationFailure,
    },
    /// The topic's service exists with another payload layout or QoS, or could not be made.
    #[error("open {topic}: {error:?}{}", incompatible_hint(.error, .payload))]
    OpenTopic {
        /// The topic.
        topic: String,
        /// iceoryx2's error.
        error: PublishSubscribeOpenOrCreateError,
        /// The payload type this process expected.
        payload: &'static str,
    },
    /// The event service could not be opened or made.
    #[error("open event {event}: {error:?}{}", event_hint(.error))]
    OpenEvent {
        /// The event.
        event: String,
        /// iceoryx2's error.
        error: EventOpenOrCreateError,
    },
    /// A tool could not open a topic of a run it watches (the run has not made it yet, or it
    /// carries another payload layout).
    #[error("attach to {topic}: {error:?}{}", attach_hint(.error))]
    AttachTopic {
        /// The topic.
        topic: String,
        /// iceoryx2's error.
        error: PublishSubscribeOpenError,
    },
    /// No publisher could be made on a topic.
    #[error("publisher of {topic}: {error:?}{}", publisher_hint(.error))]
    Publisher {
        /// The topic.
        topic: String,
        /// iceoryx2's error.
        error: PublisherCreateError,
    },
    /// No subscriber could be made on a topic.
    #[error("subscriber of {topic}: {error:?}")]
    Subscriber {
        /// The topic.
        topic: String,
        /// iceoryx2's error.
        error: SubscriberCreateError,
    },
    /// No notifier could be made on an event.
    #[error("notifier of {event}: {error:?}")]
    Notifier {
        /// The event.
        event: String,
        /// iceoryx2's error.
        error: NotifierCreateError,
    },
    /// No listener could be made on an event.
    #[error("listener of {event}: {error:?}")]
    Listener {
        /// The event.
        event: String,
        /// iceoryx2's error.
        error: ListenerCreateError,
    },
    /// A publisher could not connect its new subscribers.
    #[error("connections of {topic}: {error:?}")]
    Connections {
        /// The topic.
        topic: String,
        /// iceoryx2's error.
        error: ConnectionFailure,
    },
    /// No sample could be loaned to publish on a topic.
    #[error("loan on {topic}: {error:?}")]
    Loan {
        /// The topic.
        topic: String,
        /// iceoryx2's error.
        error: LoanError,
    },
    /// A sample could not be sent.
    #[error("send on {topic}: {error:?}")]
    Send {
        /// The topic.
        topic: String,
        /// iceoryx2's error.
        error: SendError,
    },
    /// A topic's event could not be notified.
    #[error("notify {topic}: {error:?}")]
    Notify {
        /// The topic or event.
        topic: String,
        /// iceoryx2's error.
        error: NotifierNotifyError,
    },
    /// A sample could not be received.
    #[error("receive on {topic}: {error:?}")]
    Receive {
        /// The topic.
        topic: String,
        /// iceoryx2's error.
        error: ReceiveError,
    },
    /// A listener could not take its notifications.
    #[error("listen on {topic}: {error:?}")]
    Listen {
        /// The topic or event.
        topic: String,
        /// iceoryx2's error.
        error: ListenerWaitError,
    },
    /// The WaitSet could not be made.
    #[error("create WaitSet: {0:?}")]
    WaitSet(WaitSetCreateError),
    /// A listener, timer or eventfd could not be attached to a WaitSet.
    #[error("attach {what} to the WaitSet: {error:?}")]
    Attach {
        /// What was attached.
        what: &'static str,
        /// iceoryx2's error.
        error: WaitSetAttachmentError,
    },
    /// A WaitSet's wait failed.
    #[error("{what}: WaitSet wait: {error:?}")]
    Wait {
        /// The loop that waited.
        what: &'static str,
        /// iceoryx2's error.
        error: WaitSetRunError,
    },
    /// The timer or an eventfd failed.
    #[error("timerfd: {0}")]
    Timer(#[from] nix::Error),
    /// The run's configuration could not be written as TOML.
    #[error("encode iceoryx2.toml: {0}")]
    ConfigToml(#[from] toml::ser::Error),
    /// A helper thread (the node scan) could not start.
    #[error("start the {what} thread: {error}")]
    Thread {
        /// The thread.
        what: &'static str,
        /// The OS's error.
        error: std::io::Error,
    },
}

impl TransportError {
    /// Whether a tool found no such topic in the run ([`Reader::attach`]): the run has not made
    /// it (yet), e.g. a host where no process reads it.
    pub fn is_missing(&self) -> bool {
        matches!(self, TransportError::AttachTopic { error: PublishSubscribeOpenError::DoesNotExist, .. })
    }
}

/// The hint for a service that carries another payload layout under the same type name, or
/// was made for fewer robots than this process asked for.
fn incompatible_hint(error: &PublishSubscribeOpenOrCreateError, payload: &str) -> String {
    use PublishSubscribeOpenError as E;
    match error {
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(E::IncompatibleTypes) => {
            format!(
                " (the service carries a different payload layout under the same type name: a process built from \
                 other sources than this {payload} ; rebuild every process from one tree)"
            )
        }
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
            E::DoesNotSupportRequestedAmountOfSubscribers | E::DoesNotSupportRequestedAmountOfNodes,
        ) => SMALLER_RUN.to_string(),
        _ => String::new(),
    }
}

/// The hint for an event service made for fewer robots than this process asked for.
fn event_hint(error: &EventOpenOrCreateError) -> &'static str {
    use EventOpenError as E;
    match error {
        EventOpenOrCreateError::EventOpenError(
            E::DoesNotSupportRequestedAmountOfNotifiers
            | E::DoesNotSupportRequestedAmountOfListeners
            | E::DoesNotSupportRequestedAmountOfNodes,
        ) => SMALLER_RUN,
        _ => "",
    }
}

/// The hint for a tool that found no such service in the run.
fn attach_hint(error: &PublishSubscribeOpenError) -> &'static str {
    match error {
        PublishSubscribeOpenError::DoesNotExist => " (the run has not made it: is the run still starting, or over?)",
        PublishSubscribeOpenError::IncompatibleTypes => {
            " (the service carries a different payload layout: rebuild every process from one tree)"
        }
        _ => "",
    }
}

/// Why a process may ask a run's service for more ports than it has.
const SMALLER_RUN: &str = " (the run's services were made for fewer robots than this process's scenario has: give \
                           every process of a run the same scenario)";

/// The hint for a topic that already has its one publisher (a robot's command topic).
fn publisher_hint(error: &PublisherCreateError) -> &'static str {
    match error {
        PublisherCreateError::ExceedsMaxSupportedPublishers => {
            " (the topic has its one publisher: is another controller already driving this robot?)"
        }
        _ => "",
    }
}

/// A process in a run, for the ready handshake.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The plant.
    Plant,
    /// The obstacle sensor.
    Sensor,
    /// Robot r (0 the leader, i for f_i).
    Robot(usize),
    /// `formation view`, once it reads the run's records (`formation run --view` starts the
    /// plant then).
    Viewer,
}

/// The event id a process announces itself with on `formation/ready`.
pub fn ready_id(role: Role) -> EventId {
    EventId::new(match role {
        Role::Plant => 0,
        Role::Sensor => 1,
        Role::Robot(r) => 2 + r,
        Role::Viewer => VIEWER_READY,
    })
}

/// Checks a run id.
pub fn check_run_id(run_id: &str) -> Result<(), TransportError> {
    let ok = !run_id.is_empty()
        && run_id.len() <= 40
        && run_id.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_');
    if ok { Ok(()) } else { Err(TransportError::BadRunId(run_id.to_string())) }
}

/// A fresh run id: time and process id, so concurrent runs never share one.
pub fn new_run_id() -> String {
    let ms = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_millis());
    format!("r{:x}-{:x}", ms, std::process::id())
}

/// The file-name prefix of a run's iceoryx2 resources.
pub fn prefix(run_id: &str) -> String {
    format!("iox2_fm_{run_id}_")
}

/// The directory of a run's iceoryx2 files.
pub fn root_dir(run_id: &str) -> PathBuf {
    PathBuf::from(RUN_ROOT).join(run_id)
}

/// The iceoryx2 configuration of a run: its own prefix and root path, so runs never meet.
pub fn config(run_id: &str) -> Result<Config, TransportError> {
    check_run_id(run_id)?;
    let mut c = Config::default();
    let pre = prefix(run_id);
    c.global.prefix =
        FileName::new(pre.as_bytes()).map_err(|error| TransportError::Name { kind: "prefix", name: pre, error })?;
    let root = format!("{}/", root_dir(run_id).display());
    let path =
        Path::new(root.as_bytes()).map_err(|error| TransportError::Name { kind: "root path", name: root, error })?;
    c.global.set_root_path(&path);
    Ok(c)
}

/// Every file a run has in the file system: under its root directory and in `/dev/shm`.
pub fn namespace_files(run_id: &str) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![root_dir(run_id)];
    while let Some(d) = stack.pop() {
        if let Ok(rd) = std::fs::read_dir(&d) {
            for e in rd.flatten() {
                let p = e.path();
                if p.is_dir() { stack.push(p) } else { out.push(p) }
            }
        }
    }
    let pre = prefix(run_id);
    if let Ok(rd) = std::fs::read_dir("/dev/shm") {
        out.extend(rd.flatten().filter(|e| e.file_name().to_string_lossy().starts_with(&pre)).map(|e| e.path()));
    }
    out
}

/// Removes everything a run left in the file system (after all its processes ended).
/// Returns how many files were removed.
pub fn remove_namespace(run_id: &str) -> std::io::Result<usize> {
    check_run_id(run_id).map_err(std::io::Error::other)?;
    let files = namespace_files(run_id);
    let n = files.len();
    for f in &files {
        if f.starts_with("/dev/shm") {
            let _ = std::fs::remove_file(f);
        }
    }
    match std::fs::remove_dir_all(root_dir(run_id)) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e),
        _ => {}
    }
    Ok(n)
}

/// A node of a run.
pub fn node(config: &Config, name: &str) -> Result<Node<Ipc>, TransportError> {
    let n =
        NodeName::new(name).map_err(|error| TransportError::Name { kind: "node name", name: name.into(), error })?;
    NodeBuilder::new()
        .name(&n)
        .config(config)
        .create::<Ipc>()
        .map_err(|error| TransportError::Node { name: name.into(), error })
}

/// The topics of a run and their QoS.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Topic {
    /// `formation/measurement`.
    Measurement,
    /// `formation/truth`.
    Truth,
    /// `formation/scan`.
    Scan,
    /// `formation/leader`.
    Leader,
    /// `formation/leader-events`.
    LeaderEvents,
    /// `formation/command/<robot name>`.
    Command(String),
    /// `formation/record`.
    Record,
    /// `formation/progress`.
    Progress,
}

impl Topic {
    /// The service name.
    pub fn name(&self) -> String {
        match self {
            Topic::Measurement => "formation/measurement".into(),
            Topic::Truth => "formation/truth".into(),
            Topic::Scan => "formation/scan".into(),
            Topic::Leader => "formation/leader".into(),
            Topic::LeaderEvents => "formation/leader-events".into(),
            Topic::Command(r) => format!("formation/command/{r}"),
            Topic::Record => "formation/record".into(),
            Topic::Progress => "formation/progress".into(),
        }
    }

    /// Subscriber buffer: the recorder's inputs are deep so a busy machine loses nothing.
    fn buffer(&self) -> usize {
        match self {
            Topic::Record => RECORD_BUFFER,
            Topic::LeaderEvents => 256,
            _ => 4,
        }
    }
}

/// How many records the plant may be ahead of the recorder in lockstep.
pub const RECORD_WINDOW: u64 = 256;
const RECORD_BUFFER: usize = 2 * RECORD_WINDOW as usize;

/// Opens (or creates) a publish-subscribe topic with the project's QoS: one publisher, history
/// of one for late joiners, safe overflow on (SPEC §9), ports for the run's `sizing`.
pub fn open_topic<T: Debug + ZeroCopySend + 'static>(
    node: &Node<Ipc>,
    topic: &Topic,
    sizing: Sizing,
) -> Result<publish_subscribe::PortFactory<Ipc, T, ()>, TransportError> {
    open_topic_with_header::<T, ()>(node, topic, sizing)
}

/// [`open_topic`] with a user header `H` in every sample (a command's [`CommandStamp`]).
pub fn open_topic_with_header<T: Debug + ZeroCopySend + 'static, H: Debug + ZeroCopySend + 'static>(
    node: &Node<Ipc>,
    topic: &Topic,
    sizing: Sizing,
) -> Result<publish_subscribe::PortFactory<Ipc, T, H>, TransportError> {
    let name = topic.name();
    let sn = service_name(&name)?;
    qos(node.service_builder(&sn).publish_subscribe::<T>().user_header::<H>(), topic, sizing)
        .open_or_create()
        .map_err(|error| TransportError::OpenTopic { topic: name, error, payload: std::any::type_name::<T>() })
}

/// [`open_topic_with_header`] for a payload that is a slice of `R` (as long as the run has
/// robots; `crate::payload`) after a user header `H`.
pub fn open_rows_topic<R: Debug + ZeroCopySend + 'static, H: Debug + ZeroCopySend + 'static>(
    node: &Node<Ipc>,
    topic: &Topic,
    sizing: Sizing,
) -> Result<publish_subscribe::PortFactory<Ipc, [R], H>, TransportError> {
    let name = topic.name();
    let sn = service_name(&name)?;
    qos(node.service_builder(&sn).publish_subscribe::<[R]>().user_header::<H>(), topic, sizing)
        .open_or_create()
        .map_err(|error| TransportError::OpenTopic { topic: name, error, payload: std::any::type_name::<[R]>() })
}

/// The project's QoS of `topic` in a run of `sizing`: one publisher, history of one for late
/// joiners, safe overflow on (SPEC §9), ports for the run.
fn qos<P: Debug + IceoryxSend + ?Sized, H: Debug + ZeroCopySend>(
    builder: PublishSubscribeBuilder<P, H, Ipc>,
    topic: &Topic,
    sizing: Sizing,
) -> PublishSubscribeBuilder<P, H, Ipc> {
    builder
        .max_publishers(1)
        .max_subscribers(sizing.subscribers(topic))
        .max_nodes(sizing.nodes(topic))
        .history_size(1)
        .subscriber_max_buffer_size(topic.buffer())
        .enable_safe_overflow(true)
}

/// Opens a topic of a run as its processes made it, asking for no port count: for a tool that
/// watches a run it did not start and does not know its size (`formation top`, `formation
/// view`). It never makes the service (one made by a tool would be too small for the run's
/// processes); it waits up to 2 s for the run to make it.
pub fn attach_topic<T: Debug + ZeroCopySend + 'static, H: Debug + ZeroCopySend + 'static>(
    node: &Node<Ipc>,
    topic: &Topic,
) -> Result<publish_subscribe::PortFactory<Ipc, T, H>, TransportError> {
    let name = topic.name();
    let sn = service_name(&name)?;
    let open = || node.service_builder(&sn).publish_subscribe::<T>().user_header::<H>().open();
    retry_missing(open, |e| *e == PublishSubscribeOpenError::DoesNotExist)
        .map_err(|error| TransportError::AttachTopic { topic: name, error })
}

/// [`attach_topic`] for a payload that is a slice of `R` after a user header `H`.
pub fn attach_rows_topic<R: Debug + ZeroCopySend + 'static, H: Debug + ZeroCopySend + 'static>(
    node: &Node<Ipc>,
    topic: &Topic,
) -> Result<publish_subscribe::PortFactory<Ipc, [R], H>, TransportError> {
    let name = topic.name();
    let sn = service_name(&name)?;
    let open = || node.service_builder(&sn).publish_subscribe::<[R]>().user_header::<H>().open();
    retry_missing(open, |e| *e == PublishSubscribeOpenError::DoesNotExist)
        .map_err(|error| TransportError::AttachTopic { topic: name, error })
}

/// Calls `open` until it succeeds, fails otherwise than `missing`, or [`ATTACH_WAIT`] passed.
fn retry_missing<F, E>(open: impl Fn() -> Result<F, E>, missing: impl Fn(&E) -> bool) -> Result<F, E> {
    let until = std::time::Instant::now() + ATTACH_WAIT;
    loop {
        match open() {
            Err(e) if missing(&e) && std::time::Instant::now() < until => {
                std::thread::sleep(Duration::from_millis(20));
            }
            r => return r,
        }
    }
}

/// Opens (or creates) the event service `name` with the project's QoS and ports for the run's
/// `sizing`.
pub fn open_event(node: &Node<Ipc>, name: &str, sizing: Sizing) -> Result<event::PortFactory<Ipc>, TransportError> {
    let sn = service_name(name)?;
    node.service_builder(&sn)
        .event()
        .max_notifiers(sizing.event_ports())
        .max_listeners(sizing.event_ports())
        .max_nodes(sizing.event_ports())
        .event_id_max_value(EVENT_ID_MAX)
        .open_or_create()
        .map_err(|error| TransportError::OpenEvent { event: name.into(), error })
}

fn service_name(name: &str) -> Result<ServiceName, TransportError> {
    ServiceName::new(name).map_err(|error| TransportError::ServiceName { name: name.into(), error })
}

/// The names of the events that are not a topic's own.
pub mod events {
    /// robots and recorder → plant.
    pub const COMMANDS: &str = "formation/commands";
    /// every process → launcher.
    pub const READY: &str = "formation/ready";
    /// launcher → plant.
    pub const START: &str = "formation/start";
}

/// A publisher and the notifier of its topic's event.
#[derive(Debug)]
pub struct Outlet<T: Payload> {
    publisher: payload::Pub<T>,
    factory: payload::Factory<T>,
    notifier: iceoryx2::port::notifier::Notifier<Ipc>,
    name: String,
}

impl<T: Payload> Outlet<T> {
    /// Publishes to `topic` of a run of `sizing` and notifies its event.
    pub fn open(node: &Node<Ipc>, topic: &Topic, sizing: Sizing) -> Result<Self, TransportError> {
        let name = topic.name();
        let factory = T::open(node, topic, sizing)?;
        let publisher =
            T::publisher(&factory, sizing).map_err(|error| TransportError::Publisher { topic: name.clone(), error })?;
        let notifier = notifier(node, &name, sizing)?;
        Ok(Self { publisher, factory, notifier, name })
    }

    /// How many subscribers the topic has now.
    pub fn subscribers(&self) -> usize {
        use iceoryx2::prelude::PortFactory;
        self.factory.dynamic_config().number_of_subscribers()
    }

    /// Sends `value` and wakes the subscribers.
    pub fn send(&self, value: &T) -> Result<(), TransportError> {
        self.send_quiet(value)?;
        self.notifier.notify().map_err(|error| TransportError::Notify { topic: self.name.clone(), error })?;
        Ok(())
    }

    /// Connects subscribers that joined since the last send and hands them the history (the
    /// last sample): a process restarted while this publisher waits (a lockstep plant held up
    /// by a dead sensor) gets the sample it needs now, not at the next send.
    pub fn update_connections(&self) -> Result<(), TransportError> {
        use iceoryx2::port::update_connections::UpdateConnections;
        self.publisher
            .update_connections()
            .map_err(|error| TransportError::Connections { topic: self.name.clone(), error })
    }

    /// Sends without notifying (the rows in use: [`Payload`]).
    pub fn send_quiet(&self, value: &T) -> Result<(), TransportError> {
        T::send(&self.publisher, value).map_err(|e| match e {
            SendFailure::Loan(error) => TransportError::Loan { topic: self.name.clone(), error },
            SendFailure::Send(error) => TransportError::Send { topic: self.name.clone(), error },
        })
    }
}

/// A subscriber without a listener: read when something else wakes the process, never woken
/// itself (no datagram is sent to it: the publisher's notify reaches only listeners).
#[derive(Debug)]
pub struct Reader<T: Payload> {
    subscriber: payload::Sub<T>,
    name: String,
}

impl<T: Payload> Reader<T> {
    /// Subscribes to `topic` of a run of `sizing`.
    pub fn open(node: &Node<Ipc>, topic: &Topic, sizing: Sizing) -> Result<Self, TransportError> {
        Self::subscribe(T::open(node, topic, sizing)?, topic.name())
    }

    /// Subscribes to `topic` of a run this process did not start, as the run made it
    /// ([`attach_topic`]).
    pub fn attach(node: &Node<Ipc>, topic: &Topic) -> Result<Self, TransportError> {
        Self::subscribe(T::attach(node, topic)?, topic.name())
    }

    fn subscribe(factory: payload::Factory<T>, name: String) -> Result<Self, TransportError> {
        let subscriber = factory
            .subscriber_builder()
            .create()
            .map_err(|error| TransportError::Subscriber { topic: name.clone(), error })?;
        Ok(Self { subscriber, name })
    }

    /// Calls `f` with every sample waiting, oldest first, each copied into `into` (its rows in
    /// use: [`Payload::copy_out`]).
    pub fn for_each_into(&self, into: &mut T, mut f: impl FnMut(&T)) -> Result<(), TransportError> {
        let fail = |error| TransportError::Receive { topic: self.name.clone(), error };
        while let Some(s) = T::receive(&self.subscriber).map_err(fail)? {
            T::copy_out(&s, into);
            f(into);
        }
        Ok(())
    }

    /// Copies the newest waiting sample into `into` (its rows in use), if any; returns whether
    /// one came. Older waiting samples are released uncopied.
    pub fn latest(&self, into: &mut T) -> Result<bool, TransportError> {
        let fail = |error| TransportError::Receive { topic: self.name.clone(), error };
        let mut newest = None;
        while let Some(s) = T::receive(&self.subscriber).map_err(fail)? {
            newest = Some(s);
        }
        if let Some(s) = &newest {
            T::copy_out(s, into);
        }
        Ok(newest.is_some())
    }
}

impl<T: Payload<Wire = T, Header = ()> + ZeroCopySend> Reader<T> {
    /// Calls `f` with every sample waiting, oldest first, in place (a payload that goes whole).
    pub fn for_each(&self, mut f: impl FnMut(&T)) -> Result<(), TransportError> {
        let fail = |error| TransportError::Receive { topic: self.name.clone(), error };
        while let Some(s) = self.subscriber.receive().map_err(fail)? {
            f(s.payload());
        }
        Ok(())
    }
}

/// A subscriber and the listener of its topic's event.
#[derive(Debug)]
pub struct Inlet<T: Payload> {
    reader: Reader<T>,
    /// The listener to attach to a WaitSet.
    pub listener: iceoryx2::port::listener::Listener<Ipc>,
}

impl<T: Payload> Inlet<T> {
    /// Subscribes to `topic` of a run of `sizing` and listens to its event.
    pub fn open(node: &Node<Ipc>, topic: &Topic, sizing: Sizing) -> Result<Self, TransportError> {
        let reader = Reader::open(node, topic, sizing)?;
        let listener = listener(node, &reader.name, sizing)?;
        Ok(Self { reader, listener })
    }

    /// The subscriber and the listener apart (the listener goes to a WaitSet's owner).
    pub fn split(self) -> (Reader<T>, iceoryx2::port::listener::Listener<Ipc>) {
        (self.reader, self.listener)
    }

    /// Clears the listener's pending notifications.
    pub fn drain_events(&self) -> Result<(), TransportError> {
        drain(&self.listener, &self.reader.name)
    }

    /// Calls `f` with every sample waiting, oldest first, each copied into `into`.
    pub fn for_each_into(&self, into: &mut T, f: impl FnMut(&T)) -> Result<(), TransportError> {
        self.reader.for_each_into(into, f)
    }

    /// Copies the newest waiting sample into `into`, if any; returns whether one came.
    pub fn latest(&self, into: &mut T) -> Result<bool, TransportError> {
        self.reader.latest(into)
    }
}

impl<T: Payload<Wire = T, Header = ()> + ZeroCopySend> Inlet<T> {
    /// Calls `f` with every sample waiting, oldest first, in place.
    pub fn for_each(&self, f: impl FnMut(&T)) -> Result<(), TransportError> {
        self.reader.for_each(f)
    }
}

/// A notifier on one of the [`events`] (or a topic's) of a run of `sizing`.
pub fn notifier(
    node: &Node<Ipc>,
    name: &str,
    sizing: Sizing,
) -> Result<iceoryx2::port::notifier::Notifier<Ipc>, TransportError> {
    open_event(node, name, sizing)?
        .notifier_builder()
        .create()
        .map_err(|error| TransportError::Notifier { event: name.into(), error })
}

/// A listener on one of the [`events`] (or a topic's) of a run of `sizing`.
pub fn listener(
    node: &Node<Ipc>,
    name: &str,
    sizing: Sizing,
) -> Result<iceoryx2::port::listener::Listener<Ipc>, TransportError> {
    open_event(node, name, sizing)?
        .listener_builder()
        .create()
        .map_err(|error| TransportError::Listener { event: name.into(), error })
}

/// A timerfd on CLOCK_MONOTONIC that a WaitSet can wait on (SPEC §9: `attach_interval` rounds
/// to milliseconds; a timerfd does not).
#[derive(Debug)]
pub struct Timer {
    fd: TimerFd,
    descriptor: FileDescriptor,
}

impl FileDescriptorBased for Timer {
    fn file_descriptor(&self) -> &FileDescriptor {
        &self.descriptor
    }
}

impl SynchronousMultiplexing for Timer {}

impl Timer {
    /// A disarmed timer.
    pub fn new() -> Result<Self, TransportError> {
        let fd = TimerFd::new(ClockId::CLOCK_MONOTONIC, TimerFlags::TFD_NONBLOCK | TimerFlags::TFD_CLOEXEC)?;
        let descriptor =
            FileDescriptor::non_owning_new(fd.as_fd().as_raw_fd()).ok_or(TransportError::Timer(nix::Error::EBADF))?;
        Ok(Self { fd, descriptor })
    }

    /// Fires once at the absolute monotonic time `at` (ns).
    pub fn fire_at(&self, at_ns: i64) -> Result<(), TransportError> {
        let ts = TimeSpec::new(at_ns.div_euclid(1_000_000_000), at_ns.rem_euclid(1_000_000_000));
        self.fd.set(Expiration::OneShot(ts), TimerSetTimeFlags::TFD_TIMER_ABSTIME)?;
        Ok(())
    }

    /// Disarms it (a disarmed timer never fires; a pending expiration is dropped).
    pub fn disarm(&self) -> Result<(), TransportError> {
        self.fd.unset()?;
        Ok(())
    }

    /// Fires every `period`, the first time after one period.
    pub fn every(&self, period: Duration) -> Result<(), TransportError> {
        self.fd.set(Expiration::Interval(TimeSpec::from_duration(period)), TimerSetTimeFlags::empty())?;
        Ok(())
    }

    /// Consumes the expirations (call after the WaitSet reports the timer).
    pub fn ack(&self) {
        let _ = self.fd.wait();
    }
}

/// An eventfd a WaitSet can wait on: how another thread (e.g. a Zenoh callback) wakes a
/// process loop through a [`Waker`] (`Send + Sync`).
#[derive(Debug)]
pub struct Wakeup {
    fd: std::sync::Arc<nix::sys::eventfd::EventFd>,
    descriptor: FileDescriptor,
}

/// Wakes the loop of a [`Wakeup`]; clone it into other threads.
#[derive(Debug, Clone)]
pub struct Waker(std::sync::Arc<nix::sys::eventfd::EventFd>);

impl Waker {
    /// Wakes the loop.
    pub fn wake(&self) {
        let _ = self.0.write(1);
    }
}

impl FileDescriptorBased for Wakeup {
    fn file_descriptor(&self) -> &FileDescriptor {
        &self.descriptor
    }
}

impl SynchronousMultiplexing for Wakeup {}

impl Wakeup {
    /// A new, quiet eventfd.
    pub fn new() -> Result<Self, TransportError> {
        use nix::sys::eventfd::{EfdFlags, EventFd};
        let fd = EventFd::from_value_and_flags(0, EfdFlags::EFD_NONBLOCK | EfdFlags::EFD_CLOEXEC)?;
        let descriptor =
            FileDescriptor::non_owning_new(fd.as_fd().as_raw_fd()).ok_or(TransportError::Timer(nix::Error::EBADF))?;
        Ok(Self { fd: std::sync::Arc::new(fd), descriptor })
    }

    /// A handle that wakes this loop from any thread.
    pub fn waker(&self) -> Waker {
        Waker(self.fd.clone())
    }

    /// Consumes the wake-ups (call after the WaitSet reports it).
    pub fn ack(&self) {
        let _ = self.fd.read();
    }
}

/// CLOCK_MONOTONIC now, in ns.
pub fn now_ns() -> i64 {
    nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC)
        .map_or(0, |t| t.tv_sec() * 1_000_000_000 + t.tv_nsec())
}

/// A robot's command publisher (at most one per robot: [`open_topic`] sets
/// `max_publishers(1)`) and its wake-up of the plant on `formation/commands`.
#[derive(Debug)]
pub struct CommandOutlet {
    publisher: Publisher<Ipc, CommandWire, CommandStamp>,
    notifier: iceoryx2::port::notifier::Notifier<Ipc>,
    id: EventId,
    name: String,
}

impl CommandOutlet {
    /// Opens robot `index`'s (`name`'s) command topic of a run of `sizing`. Fails if another
    /// process already publishes on it.
    pub fn open(node: &Node<Ipc>, index: usize, name: &str, sizing: Sizing) -> Result<Self, TransportError> {
        let topic = Topic::Command(name.to_string());
        let tn = topic.name();
        let publisher = open_topic_with_header::<CommandWire, CommandStamp>(node, &topic, sizing)?
            .publisher_builder()
            .create()
            .map_err(|error| TransportError::Publisher { topic: tn.clone(), error })?;
        let notifier = notifier(node, events::COMMANDS, sizing)?;
        Ok(Self { publisher, notifier, id: EventId::new(index), name: tn })
    }

    /// Sends a command, stamped with the time it is sent, and wakes the plant.
    pub fn send(&self, c: &CommandWire) -> Result<(), TransportError> {
        let mut s =
            self.publisher.loan_uninit().map_err(|error| TransportError::Loan { topic: self.name.clone(), error })?;
        *s.user_header_mut() = CommandStamp { sent_ns: now_ns() };
        s.write_payload(*c).send().map_err(|error| TransportError::Send { topic: self.name.clone(), error })?;
        self.notifier
            .notify_with_custom_event_id(self.id)
            .map_err(|error| TransportError::Notify { topic: events::COMMANDS.to_string(), error })?;
        Ok(())
    }
}

/// The plant's (and a bridge's) side of a robot's command topic.
pub type CommandSubscriber = Subscriber<Ipc, CommandWire, CommandStamp>;

/// A subscriber to a robot's command topic of a run of `sizing` (the plant's side).
pub fn command_subscriber(node: &Node<Ipc>, name: &str, sizing: Sizing) -> Result<CommandSubscriber, TransportError> {
    let topic = Topic::Command(name.to_string());
    let tn = topic.name();
    open_topic_with_header::<CommandWire, CommandStamp>(node, &topic, sizing)?
        .subscriber_builder()
        .create()
        .map_err(|error| TransportError::Subscriber { topic: tn, error })
}

/// Announces on `formation/ready` of a run of `sizing` that `role`'s ports are all open.
pub fn announce_ready(node: &Node<Ipc>, role: Role, sizing: Sizing) -> Result<(), TransportError> {
    notifier(node, events::READY, sizing)?
        .notify_with_custom_event_id(ready_id(role))
        .map_err(|error| TransportError::Notify { topic: events::READY.into(), error })?;
    Ok(())
}

/// A WaitSet with the project's settings (SIGINT/SIGTERM end `wait_and_process`).
pub fn waitset() -> Result<WaitSet<Ipc>, TransportError> {
    WaitSetBuilder::new().create::<Ipc>().map_err(TransportError::WaitSet)
}

/// Attaches `x` (a listener, [`Timer`] or [`Wakeup`]) to `ws`; `what` names it in the error.
pub fn attach<'ws, 'a, T: SynchronousMultiplexing + Debug + ?Sized>(
    ws: &'ws WaitSet<Ipc>,
    what: &'static str,
    x: &'a T,
) -> Result<WaitSetGuard<'ws, 'a, Ipc>, TransportError> {
    ws.attach_notification(x).map_err(|error| TransportError::Attach { what, error })
}

/// Takes every pending notification of `listener` (of the event or topic `name`).
pub fn drain(listener: &iceoryx2::port::listener::Listener<Ipc>, name: &str) -> Result<(), TransportError> {
    listener.try_wait(|_| {}).map(|_| ()).map_err(|error| TransportError::Listen { topic: name.into(), error })
}

/// The run's iceoryx2 configuration as an `iceoryx2.toml`, for the stock `iox2` tools: written
/// to `<run dir>/config/iceoryx2.toml`, where `iox2` looks first when started in the run dir.
pub fn config_toml(run_id: &str) -> Result<String, TransportError> {
    let c = config(run_id)?;
    Ok(toml::to_string(&c)?)
}

/// Finds the run's dead nodes (processes that died without cleaning up), removes their stale
/// resources so their services can be reopened (SPEC §9), and returns their names.
pub fn reap_dead_nodes(config: &Config) -> Vec<String> {
    use iceoryx2::node::NodeView;
    let mut dead = Vec::new();
    let _ = Node::<Ipc>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            let name = view.details().as_ref().map(|d| d.name().to_string()).unwrap_or_default();
            let _ = view.try_remove_stale_resources();
            dead.push(name);
        }
        CallbackProgression::Continue
    });
    dead
}

/// [`reap_dead_nodes`] every `every` on a thread of its own, at normal scheduling, for a loop
/// that must not miss a deadline: the scan walks the run's node directory and took 1-3 ms on
/// this machine. Run on the realtime plant's own thread every 200 ms it made one tick in 40
/// late by that much (`formation run paper-part3 --mode realtime --set duration=30`: tick period
/// error p99 3.8 ms, against 0.58 ms with the scan every 20 s).
#[derive(Debug)]
pub struct DeadNodeScan {
    found: std::sync::mpsc::Receiver<Vec<String>>,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
}

impl Drop for DeadNodeScan {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
    }
}

impl DeadNodeScan {
    /// Starts the scanning thread; it ends at its next scan after this is dropped.
    pub fn start(config: &Config, every: std::time::Duration) -> Result<Self, TransportError> {
        let (tx, found) = std::sync::mpsc::channel();
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let (config, stopped) = (config.clone(), stop.clone());
        std::thread::Builder::new()
            .name("node-scan".into())
            .spawn(move || {
                crate::process::normal_scheduling();
                while !stopped.load(std::sync::atomic::Ordering::Relaxed) {
                    std::thread::sleep(every);
                    let dead = reap_dead_nodes(&config);
                    if !dead.is_empty() && tx.send(dead).is_err() {
                        return;
                    }
                }
            })
            .map_err(|error| TransportError::Thread { what: "node scan", error })?;
        Ok(Self { found, stop })
    }

    /// Calls `f` with the name of every dead node found since the last call.
    pub fn found(&self, mut f: impl FnMut(&str)) {
        for names in self.found.try_iter() {
            names.iter().for_each(|n| f(n));
        }
    }
}

/// `WaitSet::wait_and_process` that tells a real SIGINT from a stop and continue.
///
/// iceoryx2 0.10 maps every EINTR of its epoll wait to
/// [`WaitSetRunResult::Interrupt`](iceoryx2::waitset::WaitSetRunResult::Interrupt), and a
/// process that is stopped (SIGSTOP) and continued (SIGCONT) gets EINTR there although nobody
/// asked it to stop: without this, a hung-then-resumed controller would quit. A spurious
/// interrupt (no SIGINT/SIGTERM recorded by iceoryx2's handler) just waits again.
/// `what` names the loop in the error.
pub fn wait_and_process<F: FnMut(WaitSetAttachmentId<Ipc>) -> CallbackProgression>(
    ws: &WaitSet<Ipc>,
    what: &'static str,
    mut f: F,
) -> Result<iceoryx2::waitset::WaitSetRunResult, TransportError> {
    use iceoryx2::waitset::WaitSetRunResult;
    loop {
        let r = ws.wait_and_process(&mut f).map_err(|error| TransportError::Wait { what, error })?;
        if r == WaitSetRunResult::Interrupt && !iceoryx2_bb_posix::signal::SignalHandler::termination_requested() {
            continue;
        }
        return Ok(r);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::{LeaderState, Truth};

    /// A payload with LeaderState's type name and another layout: what an out-of-date build
    /// would publish.
    #[derive(Debug, Clone, Copy, ZeroCopySend)]
    #[repr(C)]
    #[type_name("formation.v1.LeaderState")]
    struct OldLeaderState {
        tick: u64,
    }

    #[test]
    fn a_different_payload_layout_is_refused_at_open() {
        let run = format!("t{}-layout", std::process::id());
        let cfg = config(&run).unwrap_or_else(|e| panic!("{e}"));
        let n = node(&cfg, "layout-test").unwrap_or_else(|e| panic!("{e}"));
        let sizing = Sizing::followers(2).unwrap_or_else(|e| panic!("{e}"));
        let ok = open_topic::<LeaderState>(&n, &Topic::Leader, sizing);
        assert!(ok.is_ok(), "{:?}", ok.err());
        let err =
            open_topic::<OldLeaderState>(&n, &Topic::Leader, sizing).err().map(|e| e.to_string()).unwrap_or_default();
        assert!(err.contains("formation/leader") && err.contains("different payload layout"), "{err}");
        drop(ok);
        drop(n);
        let _ = remove_namespace(&run);
        assert!(namespace_files(&run).is_empty());
    }

    /// A 2-follower run's services take its 3 robots and the spare ports, and no more; a process
    /// of a bigger run is refused with the reason, one of a smaller run is not; a tool attaches
    /// to what the run made and never makes a service itself.
    #[test]
    fn services_are_made_for_the_run_and_refuse_a_bigger_one() {
        use crate::messages::{Measurement, Record};
        use iceoryx2::prelude::PortFactory;
        let run = format!("t{}-sizing", std::process::id());
        let cfg = config(&run).unwrap_or_else(|e| panic!("{e}"));
        let n = node(&cfg, "sizing-test").unwrap_or_else(|e| panic!("{e}"));
        let size = |f| Sizing::followers(f).unwrap_or_else(|e| panic!("{e}"));
        let two = size(2);
        let m = Measurement::open(&n, &Topic::Measurement, two).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(m.static_config().max_subscribers(), 3 + SPARE_PORTS);
        let subscribers: Vec<_> = (0..3 + SPARE_PORTS).map(|_| m.subscriber_builder().create()).collect();
        assert!(subscribers.iter().all(Result::is_ok));
        assert!(m.subscriber_builder().create().is_err(), "more subscribers than the run was made for");
        drop(subscribers);
        let bigger = Measurement::open(&n, &Topic::Measurement, size(3)).err().map(|e| e.to_string());
        assert!(bigger.as_deref().is_some_and(|e| e.contains("made for fewer robots")), "{bigger:?}");
        assert!(Measurement::open(&n, &Topic::Measurement, size(1)).is_ok());
        let e = open_event(&n, events::COMMANDS, two).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(e.static_config().max_notifiers(), 3 + SPARE_PORTS);
        let bigger = open_event(&n, events::COMMANDS, size(3)).err().map(|e| e.to_string());
        assert!(bigger.as_deref().is_some_and(|e| e.contains("made for fewer robots")), "{bigger:?}");
        // The records are read by the recorder and tools, not by the robots: their size does not
        // grow with the run.
        let r = Record::open(&n, &Topic::Record, Sizing::MAX).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(r.static_config().max_subscribers(), SPARE_PORTS);
        // A tool attaches as the run made it, asking for nothing.
        assert!(Reader::<Measurement>::attach(&n, &Topic::Measurement).is_ok());
        let missing = Reader::<Truth>::attach(&n, &Topic::Truth).err();
        assert!(missing.as_ref().is_some_and(TransportError::is_missing), "{missing:?}");
        assert!(Sizing::robots(0).is_err() && Sizing::robots(MAX_ROBOTS + 1).is_err());
        assert!(Sizing::followers(MAX_ROBOTS - 1).is_ok_and(|s| s == Sizing::MAX));
        drop((m, e, r));
        drop(n);
        let _ = remove_namespace(&run);
        assert!(namespace_files(&run).is_empty());
    }

    #[test]
    fn run_ids_are_checked() {
        assert!(config("ok-id_1").is_ok());
        assert!(config("../etc").is_err());
        assert!(config("").is_err());
    }
}
