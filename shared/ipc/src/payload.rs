//! How each payload crosses shared memory ([`Payload`]): whole, or as its fixed fields and the
//! rows in use.
//!
//! A process keeps every payload as its `messages` struct, sized for the largest run
//! ([`MAX_ROBOTS`] robots), and reads or writes only the rows in use. An iceoryx2 publisher's
//! shared memory holds a sample for every slot of every subscriber's queue, so the payloads
//! that grow with the robots go as a slice as long as the run has robots, with their fixed
//! fields in the sample's user header: the records ([`Record`]: a [`RecordHeader`] and a
//! [`RecordEntry`] per robot; 514 queue slots for each subscriber), the scans ([`Scan`]: a
//! [`TickHeader`] and a [`ScanEntry`] per robot; 1 kB a robot) and the measurements
//! ([`Measurement`]: a [`TickHeader`] and a [`MeasurementEntry`] per robot; every robot
//! subscribes). A 2-follower run's record sample is 3 rows of 120 bytes, not 129. The others
//! go whole: the truth (read by the sensor alone), the leader state (its rows are the
//! followers' slots, 48 bytes each), the IOAA events (sized by the obstacle cap) and the
//! recorder's progress.

use crate::messages::{
    CopyUsed, LeaderEvents, LeaderState, MAX_ROBOTS, Measurement, Progress, Reading, Record, RecordRow, Scan, Truth,
};
use crate::transport::{self, Ipc, Sizing, Topic, TransportError};
use formation_core::sensor::MAX_OBSTACLES;
use iceoryx2::node::Node;
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::{LoanError, ReceiveError, SendError};
use iceoryx2::prelude::{IceoryxSend, ZeroCopySend};
use iceoryx2::sample::Sample;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use std::fmt::Debug;

/// A payload's topic as iceoryx2 carries it.
pub type Factory<T> = PortFactory<Ipc, <T as Payload>::Wire, <T as Payload>::Header>;
/// A payload's publisher.
pub type Pub<T> = Publisher<Ipc, <T as Payload>::Wire, <T as Payload>::Header>;
/// A payload's subscriber.
pub type Sub<T> = Subscriber<Ipc, <T as Payload>::Wire, <T as Payload>::Header>;
/// A received sample of a payload.
pub type Received<T> = Sample<Ipc, <T as Payload>::Wire, <T as Payload>::Header>;

/// Why a payload could not be sent.
#[derive(Debug)]
pub enum SendFailure {
    /// No sample could be loaned.
    Loan(LoanError),
    /// The sample could not be sent.
    Send(SendError),
}

/// How a payload crosses shared memory: the iceoryx2 payload and user header of its topic, and
/// the copies between them and the process's struct (only the rows in use).
pub trait Payload: Copy + Debug + 'static {
    /// iceoryx2's payload: the struct itself, or a slice of rows.
    type Wire: ?Sized + Debug + IceoryxSend + 'static;
    /// iceoryx2's user header: `()`, or the fixed fields of a slice payload.
    type Header: Debug + ZeroCopySend + 'static;

    /// Opens (or creates) `topic` for a run of `sizing` with the project's QoS.
    fn open(node: &Node<Ipc>, topic: &Topic, sizing: Sizing) -> Result<Factory<Self>, TransportError>;

    /// Opens `topic` as the run made it, asking for no size ([`transport::attach_topic`]).
    fn attach(node: &Node<Ipc>, topic: &Topic) -> Result<Factory<Self>, TransportError>;

    /// A publisher that can loan a sample for every robot of a run of `sizing`.
    fn publisher(factory: &Factory<Self>, sizing: Sizing) -> Result<Pub<Self>, PublisherCreateError>;

    /// Loans a sample, writes `value`'s rows in use into it and sends it.
    fn send(publisher: &Pub<Self>, value: &Self) -> Result<(), SendFailure>;

    /// The next waiting sample, if any.
    fn receive(subscriber: &Sub<Self>) -> Result<Option<Received<Self>>, ReceiveError>;

    /// Copies a sample's rows in use into `into` (rows past them keep what they held).
    fn copy_out(sample: &Received<Self>, into: &mut Self);
}

/// Payloads that go whole: the struct is the sample.
macro_rules! whole {
    ($($t:ty),*) => {$(
        impl Payload for $t {
            type Wire = $t;
            type Header = ();

            fn open(node: &Node<Ipc>, topic: &Topic, sizing: Sizing) -> Result<Factory<Self>, TransportError> {
                transport::open_topic::<$t>(node, topic, sizing)
            }

            fn attach(node: &Node<Ipc>, topic: &Topic) -> Result<Factory<Self>, TransportError> {
                transport::attach_topic::<$t, ()>(node, topic)
            }

            fn publisher(factory: &Factory<Self>, _: Sizing) -> Result<Pub<Self>, PublisherCreateError> {
                factory.publisher_builder().create()
            }

            fn send(publisher: &Pub<Self>, value: &Self) -> Result<(), SendFailure> {
                let s = publisher.loan_uninit().map_err(SendFailure::Loan)?;
                s.write_payload(*value).send().map(|_| ()).map_err(SendFailure::Send)
            }

            fn receive(subscriber: &Sub<Self>) -> Result<Option<Received<Self>>, ReceiveError> {
                subscriber.receive()
            }

            fn copy_out(sample: &Received<Self>, into: &mut Self) {
                sample.payload().copy_used(into);
            }
        }
    )*};
}

whole!(Truth, LeaderState, LeaderEvents, Progress);

/// Payloads that go as a user header and a slice of rows, one per robot in use.
macro_rules! rows {
    ($t:ty, $row:ty, $header:ty) => {
        impl Payload for $t {
            type Wire = [$row];
            type Header = $header;

            fn open(node: &Node<Ipc>, topic: &Topic, sizing: Sizing) -> Result<Factory<Self>, TransportError> {
                transport::open_rows_topic::<$row, $header>(node, topic, sizing)
            }

            fn attach(node: &Node<Ipc>, topic: &Topic) -> Result<Factory<Self>, TransportError> {
                transport::attach_rows_topic::<$row, $header>(node, topic)
            }

            fn publisher(factory: &Factory<Self>, sizing: Sizing) -> Result<Pub<Self>, PublisherCreateError> {
                factory.publisher_builder().initial_max_slice_len(sizing.robot_count()).create()
            }

            fn send(publisher: &Pub<Self>, value: &Self) -> Result<(), SendFailure> {
                let n = (value.robots as usize).min(MAX_ROBOTS);
                let mut s = publisher.loan_slice_uninit(n).map_err(SendFailure::Loan)?;
                *s.user_header_mut() = <$header>::of(value);
                s.write_from_fn(|i| <$row>::of(value, i)).send().map(|_| ()).map_err(SendFailure::Send)
            }

            fn receive(subscriber: &Sub<Self>) -> Result<Option<Received<Self>>, ReceiveError> {
                subscriber.receive()
            }

            fn copy_out(sample: &Received<Self>, into: &mut Self) {
                let rows = sample.payload();
                let rows = &rows[..rows.len().min(MAX_ROBOTS)];
                sample.user_header().set(into, rows.len());
                for (i, row) in rows.iter().enumerate() {
                    row.set(into, i);
                }
            }
        }
    };
}

rows!(Record, RecordEntry, RecordHeader);
rows!(Scan, ScanEntry, TickHeader);
rows!(Measurement, MeasurementEntry, TickHeader);

/// A row type's copies to and from its payload struct.
trait Row<T>: Sized {
    /// Row `i` of `value`.
    fn of(value: &T, i: usize) -> Self;
    /// Writes itself as row `i` of `into`.
    fn set(&self, into: &mut T, i: usize);
}

/// A header type's copies to and from its payload struct.
trait Head<T>: Sized {
    /// The fixed fields of `value`.
    fn of(value: &T) -> Self;
    /// Writes them into `into`, which has `robots` rows in use.
    fn set(&self, into: &mut T, robots: usize);
}

/// The fixed fields of a [`Record`] (its sample's user header).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("formation.v1.RecordHeader")]
pub struct RecordHeader {
    /// Tick k.
    pub tick: u64,
    /// [`Record::flags`].
    pub flags: u32,
    /// Reserved.
    pub reserved: u32,
    /// [`Record::period_error_ns`].
    pub period_error_ns: i64,
    /// [`Record::closure_ns`].
    pub closure_ns: i64,
}

/// One robot of a [`Record`] on the wire.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("formation.v1.RecordEntry")]
pub struct RecordEntry {
    /// [`Record::status`] of the robot.
    pub status: u8,
    /// Reserved.
    pub reserved: [u8; 7],
    /// Its row.
    pub row: RecordRow,
}

impl Head<Record> for RecordHeader {
    fn of(r: &Record) -> Self {
        let Record { tick, robots: _, flags, period_error_ns, closure_ns, status: _, rows: _ } = *r;
        Self { tick, flags, reserved: 0, period_error_ns, closure_ns }
    }

    fn set(&self, into: &mut Record, robots: usize) {
        let Self { tick, flags, reserved: _, period_error_ns, closure_ns } = *self;
        (into.tick, into.robots, into.flags) = (tick, robots as u32, flags);
        (into.period_error_ns, into.closure_ns) = (period_error_ns, closure_ns);
    }
}

impl Row<Record> for RecordEntry {
    fn of(r: &Record, i: usize) -> Self {
        Self { status: r.status[i], reserved: [0; 7], row: r.rows[i] }
    }

    fn set(&self, into: &mut Record, i: usize) {
        (into.status[i], into.rows[i]) = (self.status, self.row);
    }
}

/// The fixed fields of a [`Scan`] or a [`Measurement`]: the tick.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("formation.v1.TickHeader")]
pub struct TickHeader {
    /// Tick k.
    pub tick: u64,
}

/// [`Head`] of a payload whose fixed fields are its tick and its robot count.
macro_rules! tick_header {
    ($($t:ty),*) => {$(
        impl Head<$t> for TickHeader {
            fn of(value: &$t) -> Self {
                Self { tick: value.tick }
            }

            fn set(&self, into: &mut $t, robots: usize) {
                (into.tick, into.robots) = (self.tick, robots as u32);
            }
        }
    )*};
}

tick_header!(Scan, Measurement);

/// One robot's scan on the wire: up to [`MAX_OBSTACLES`] readings.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("formation.v1.ScanEntry")]
pub struct ScanEntry {
    /// Readings in use.
    pub count: u32,
    /// Reserved.
    pub reserved: u32,
    /// The readings.
    pub readings: [Reading; MAX_OBSTACLES],
}

impl Row<Scan> for ScanEntry {
    fn of(s: &Scan, i: usize) -> Self {
        Self { count: s.counts[i], reserved: 0, readings: s.readings[i] }
    }

    fn set(&self, into: &mut Scan, i: usize) {
        let c = (self.count as usize).min(MAX_OBSTACLES);
        into.counts[i] = c as u32;
        into.readings[i][..c].copy_from_slice(&self.readings[..c]);
    }
}

/// One robot's measurement on the wire.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("formation.v2.MeasurementEntry")]
pub struct MeasurementEntry {
    /// [`Measurement::z`] of the robot.
    pub z: [f64; 3],
    /// [`Measurement::applied`] of the robot.
    pub applied: [f64; 2],
    /// [`Measurement::tracked`] of the robot.
    pub tracked: [f64; 2],
    /// [`Measurement::lost`] of the robot.
    pub lost: u8,
    /// Reserved.
    pub reserved: [u8; 7],
}

impl Row<Measurement> for MeasurementEntry {
    fn of(m: &Measurement, i: usize) -> Self {
        Self { z: m.z[i], applied: m.applied[i], tracked: m.tracked[i], lost: m.lost[i], reserved: [0; 7] }
    }

    fn set(&self, into: &mut Measurement, i: usize) {
        (into.z[i], into.applied[i], into.tracked[i], into.lost[i]) = (self.z, self.applied, self.tracked, self.lost);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transport::{Outlet, Reader, config, node, remove_namespace};

    /// Each payload that crosses as rows arrives as it was sent, in samples as long as the run
    /// has robots; what is not in use is not copied.
    #[test]
    fn rows_cross_as_a_slice_as_long_as_the_run_and_arrive_as_sent() {
        let run = format!("t{}-rows", std::process::id());
        let cfg = config(&run).unwrap_or_else(|e| panic!("{e}"));
        let n = node(&cfg, "rows-test").unwrap_or_else(|e| panic!("{e}"));
        let sizing = Sizing::followers(2).unwrap_or_else(|e| panic!("{e}"));
        {
            let mut scan = Scan::ZERO;
            (scan.tick, scan.robots) = (7, 3);
            scan.counts[..3].copy_from_slice(&[0, 2, 1]);
            for (i, row) in scan.readings.iter_mut().enumerate() {
                for (j, r) in row.iter_mut().enumerate() {
                    *r = Reading { id: j as u32, reserved: 0, rel: [i as f64, j as f64, 1.0] };
                }
            }
            let out = Outlet::<Scan>::open(&n, &Topic::Scan, sizing).unwrap_or_else(|e| panic!("{e}"));
            let sub = Scan::open(&n, &Topic::Scan, sizing).unwrap_or_else(|e| panic!("{e}"));
            let sub = sub.subscriber_builder().create().unwrap_or_else(|e| panic!("{e:?}"));
            let reader = Reader::<Scan>::open(&n, &Topic::Scan, sizing).unwrap_or_else(|e| panic!("{e}"));
            out.send(&scan).unwrap_or_else(|e| panic!("{e}"));
            let sample = sub.receive().ok().flatten().unwrap_or_else(|| panic!("no scan"));
            assert_eq!((sample.payload().len(), sample.user_header().tick), (3, 7));
            let mut into = Box::new(Scan::ZERO);
            assert!(reader.latest(&mut into).unwrap_or_else(|e| panic!("{e}")));
            assert_eq!((into.tick, into.robots, &into.counts[..3]), (7, 3, &[0, 2, 1][..]));
            for i in 0..3 {
                let c = scan.counts[i] as usize;
                let rel = |s: &Scan| s.readings[i][..c].iter().map(|r| r.rel).collect::<Vec<_>>();
                assert_eq!(rel(&into), rel(&scan));
            }
            // What is not in use is not copied.
            assert_eq!(
                (into.readings[0][0].rel, into.readings[1][2].rel, into.readings[3][0].rel),
                ([0.0; 3], [0.0; 3], [0.0; 3])
            );
            // A scan of more robots than the run's does not fit.
            scan.robots = 4;
            assert!(matches!(out.send(&scan), Err(TransportError::Loan { .. })));

            let mut m = Measurement::ZERO;
            (m.tick, m.robots) = (9, 2);
            (m.z[1], m.lost[1], m.applied[1], m.tracked[1], m.z[2]) =
                ([1.0, 2.0, 3.0], 1, [0.5, 0.1], [4.0, -1.5], [5.0; 3]);
            let out = Outlet::<Measurement>::open(&n, &Topic::Measurement, sizing).unwrap_or_else(|e| panic!("{e}"));
            let reader = Reader::<Measurement>::open(&n, &Topic::Measurement, sizing).unwrap_or_else(|e| panic!("{e}"));
            out.send(&m).unwrap_or_else(|e| panic!("{e}"));
            let mut into = Box::new(Measurement::ZERO);
            assert!(reader.latest(&mut into).unwrap_or_else(|e| panic!("{e}")));
            assert_eq!(
                (into.tick, into.robots, into.z[1], into.lost[1], into.applied[1], into.tracked[1], into.z[2]),
                (9, 2, [1.0, 2.0, 3.0], 1, [0.5, 0.1], [4.0, -1.5], [0.0; 3])
            );

            let mut r = Record::ZERO;
            (r.tick, r.robots, r.flags, r.period_error_ns, r.closure_ns) = (5, 3, Record::LAST, -3, 250_000);
            r.status[2] = Record::LOST;
            r.rows[1].truth = [1.0, -1.0, 0.5];
            r.rows[2].command.u = [0.3, -0.2];
            let out = Outlet::<Record>::open(&n, &Topic::Record, sizing).unwrap_or_else(|e| panic!("{e}"));
            let reader = Reader::<Record>::attach(&n, &Topic::Record).unwrap_or_else(|e| panic!("{e}"));
            out.send(&r).unwrap_or_else(|e| panic!("{e}"));
            out.send(&Record { tick: 6, ..r }).unwrap_or_else(|e| panic!("{e}"));
            let mut into = Box::new(Record::ZERO);
            let mut ticks = Vec::new();
            reader
                .for_each_into(&mut into, |got| {
                    ticks.push(got.tick);
                    assert_eq!(
                        (got.robots, got.flags, got.period_error_ns, got.closure_ns, &got.status[..3], &got.rows[..3]),
                        (3, Record::LAST, -3, 250_000, &r.status[..3], &r.rows[..3])
                    );
                })
                .unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(ticks, [5, 6]);
        }
        drop(n);
        let _ = remove_namespace(&run);
    }
}
