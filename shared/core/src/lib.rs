//! The pure core of formation: the paper's mathematics as pure functions, the per-tick
//! controllers, the scenario format and the in-process simulator. No IPC, no command line:
//! nalgebra, serde, toml and rand only, so everything here builds and tests on its own.
//!
//! The controller is the observer-based leader-following formation control with obstacle
//! avoidance of `../shared/paper/observer-formation-control.md`, read as `SPEC.md` says. The
//! flight log is `formation-log`; what crosses processes (payloads, iceoryx2, the process
//! arguments) is `formation-ipc`.
//!
//! # Layout
//! - [`angle`]: heading wrap to [-π, π).
//! - [`model`]: the unicycle of eq. (1) and its Jacobians.
//! - [`ekf`]: the observer of eqs. (3)-(7).
//! - [`riccati`]: the LQR gain of eqs. (14)-(15): the paper's form, SDA, warm-started Newton.
//! - [`mod@reference`]: formation slots and the feasible discrete follower reference.
//! - [`control`]: gain control (eqs. (8)-(16)) and corrective control (eqs. (17)-(24)).
//! - [`filter`]: the shape set-point filter.
//! - [`faults`]: fault injection specs and the supervision policy.
//! - [`ioaa`]: IOAA (Table 1, Steps 1-8, Remark 2) as a state machine.
//! - [`sensor`]: obstacle-relative states, range-limited; a held scan and its deadline.
//! - [`controllers`]: the leader's and a follower's per-tick controllers.
//! - [`plant`]: true states and measurements, and the plant's rule for late commands.
//! - [`scenario`]: scenario files, validation, `--set`, the embedded scenarios.
//! - [`hosts`]: the `[hosts]` section: processes spread over several machines.
//! - [`sim`]: the in-process simulator.
//! - [`sweep`]: random obstacle fields in both safety modes, on all cores.
//! - [`record`]: `trajectory.csv` rows and `summary.json`.
//! - [`safety`]: the safety layer that guarantees d_s (SPEC §6).
//! - [`tracking`]: `filter` mode's tracking law from any error, blended with the LQR.
//! - [`safe_slot`]: `filter` mode's slots moved out of obstacle and robot clearance.
//! - [`route`]: `filter` mode's shortest way round obstacles to a follower's slot.
//! - [`watch`]: a follower's rule for a lost leader.
//! - [`pacing`]: `filter` mode's formation feedback: the leader's reference waits for followers.

pub mod angle;
pub mod control;
pub mod controllers;
pub mod ekf;
pub mod faults;
pub mod filter;
pub mod hosts;
pub mod ioaa;
pub mod model;
pub mod pacing;
pub mod plant;
pub mod record;
pub mod reference;
pub mod riccati;
pub mod route;
pub mod safe_slot;
pub mod safety;
pub mod scenario;
pub mod sensor;
pub mod sim;
pub mod sweep;
pub mod tracking;
pub mod watch;
