//! What crosses formation's processes: the `#[repr(C)]` zero-copy payloads, the iceoryx2
//! transport (namespaces, services, QoS, the timerfd), the arguments and exit codes every
//! process binary shares, and the bridge's encoding and routes between hosts. The mathematics
//! is `formation-core`; this crate only carries it.
//!
//! - [`messages`]: the payloads that cross processes.
//! - [`payload`]: how each crosses shared memory: whole, or its fixed fields and the rows in use.
//! - [`transport`]: iceoryx2 namespaces, services and QoS, the timerfd.
//! - [`process`]: arguments and exit codes shared by the process binaries.
//! - [`remote`]: the envelope a bridge sends between hosts.
//! - [`routes`]: which topics each host's bridge carries.
//! - [`children`]: child processes always reaped, and the wait until each joined the run.
//! - [`harness`]: the loop every process runs on: its triggers, one watch timer.
//! - [`ports`]: the port sets the plant and the recorder join a run with.
//! - [`latency`]: the chain latency histogram of `formation bench --latency`.

pub mod children;
pub mod harness;
pub mod latency;
pub mod messages;
pub mod payload;
pub mod ports;
pub mod process;
pub mod remote;
pub mod routes;
pub mod transport;
