//! The loop every process runs on (`plant`, `obstacle-sensor`, `leader`, `follower`, and the
//! benchmark floor's roles of them): the listened-to inputs whose events wake the process (one,
//! or the lockstep plant's two, or none for the realtime plant), other inputs read as latest
//! values, and one watch timer set to the time the step asks for.
//!
//! The wake-up policy, written once: the process sleeps in its WaitSet until a trigger's event
//! or the watch timer; each wake-up acknowledges the timer if it fired, drains every trigger's
//! notifications and calls the process's [`Step`], which reads its inputs, does its tick if it
//! has one, and says when to look again at the latest. For an input-driven process the timer
//! fires only when the trigger is late (pacing a wait, a brake, a retry), and it bounds the
//! cost of a lost iceoryx2 notification (SPEC §9) to one such wait; for the realtime plant it
//! is the tick's deadline. The first error ends the loop and is returned;
//! SIGTERM or SIGINT end it with `Ok`.

use crate::payload::Payload;
use crate::process::keep_going;
use crate::transport::{self, Inlet, Ipc, Reader, Sizing, Timer, Topic, TransportError};
use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::CallbackProgression;

/// The newest sample of a topic, kept in its own buffer: [`Latest::refresh`] takes what came
/// since the last look (the older ones are dropped), [`Latest::get`] gives the newest so far.
#[derive(Debug)]
pub struct Latest<T: Payload> {
    reader: Reader<T>,
    value: Box<T>,
    have: bool,
}

impl<T: Payload> Latest<T> {
    /// Reads `topic` of a run of `sizing` (never woken by it); `zero` fills the buffer until a
    /// sample comes.
    pub fn open(node: &Node<Ipc>, topic: &Topic, sizing: Sizing, zero: T) -> Result<Self, TransportError> {
        Ok(Self::from_reader(Reader::open(node, topic, sizing)?, zero))
    }

    /// A latest value over `reader`.
    pub fn from_reader(reader: Reader<T>, zero: T) -> Self {
        Self { reader, value: Box::new(zero), have: false }
    }

    /// Takes every sample that came since the last look; returns whether any did.
    pub fn refresh(&mut self) -> Result<bool, TransportError> {
        let got = self.reader.latest(&mut self.value)?;
        self.have |= got;
        Ok(got)
    }

    /// The newest sample so far, if one came.
    pub fn get(&self) -> Option<&T> {
        self.have.then_some(&*self.value)
    }
}

/// The input whose event wakes the process: its latest value (for the step) and its listener
/// (for [`run`]), on `topic` of a run of `sizing`. `zero` fills the buffer until a sample comes.
pub fn trigger<T: Payload>(
    node: &Node<Ipc>,
    topic: &Topic,
    sizing: Sizing,
    zero: T,
) -> Result<(Latest<T>, Listener<Ipc>), TransportError> {
    let (reader, listener) = Inlet::open(node, topic, sizing)?.split();
    Ok((Latest::from_reader(reader, zero), listener))
}

/// What a process does at a wake-up.
pub trait Step {
    /// Reads the inputs, does this wake-up's work, and returns the monotonic time (ns, as
    /// [`transport::now_ns`]) by which to look again if the triggers stay silent. `now_ns` is
    /// the time of the wake-up.
    fn on_wake(&mut self, now_ns: i64) -> anyhow::Result<i64>;
}

/// Runs `step` on the wake-ups of `trigger` (the listener of the step's trigger input, from
/// [`trigger`]) and of the watch timer until SIGTERM/SIGINT (then `Ok`) or the step's first
/// error. The first look is at `first_ns`; `what` names the loop in errors.
pub fn run(what: &'static str, trigger: &Listener<Ipc>, first_ns: i64, step: &mut impl Step) -> anyhow::Result<()> {
    run_on(what, &[trigger], &[], first_ns, step)
}

/// [`run`] with several triggers (the lockstep plant: every robot's commands and the recorder's
/// progress), and listeners that never wake the loop but are drained at every wake-up like the
/// triggers (`drained`: the realtime plant's, which ticks on its deadline whatever came). Every
/// wake-up drains every trigger, whatever the WaitSet reported: a listener
/// with many notifiers can be left with its state NOTIFIED and an empty socket by iceoryx2
/// 0.10 (README, "Lost notifications"; `../shared/SPEC.md` §9), and then only a drain wakes it, so each
/// is drained at least once per watch period. The watch timer is set again only when the step
/// asks for another time or it fired: a loop woken many times a tick for the same deadline
/// (the realtime plant) makes one timer call per tick, not one per wake-up.
pub fn run_on(
    what: &'static str,
    triggers: &[&Listener<Ipc>],
    drained: &[&Listener<Ipc>],
    first_ns: i64,
    step: &mut impl Step,
) -> anyhow::Result<()> {
    let ws = transport::waitset()?;
    let _guards = triggers.iter().map(|t| transport::attach(&ws, "a trigger", *t)).collect::<Result<Vec<_>, _>>()?;
    let watch = Timer::new()?;
    let gw = transport::attach(&ws, "the watch timer", &watch)?;
    watch.fire_at(first_ns)?;
    let mut armed = first_ns;
    let mut failure = None;
    transport::wait_and_process(&ws, what, |id| {
        let mut wake = || -> anyhow::Result<()> {
            let fired = id.has_event_from(&gw);
            if fired {
                watch.ack();
            }
            for t in triggers.iter().chain(drained) {
                transport::drain(t, what)?;
            }
            let next = step.on_wake(transport::now_ns())?;
            if fired || next != armed {
                watch.fire_at(next)?;
                armed = next;
            }
            Ok(())
        };
        keep_going(wake(), &mut failure)
    })?;
    failure.map_or(Ok(()), Err)
}

/// Blocks until `listener` is notified (the plant waits so for the launcher's start); `false`
/// if SIGTERM/SIGINT came first. `what` names the wait in errors.
pub fn wait_for(what: &'static str, listener: &Listener<Ipc>) -> Result<bool, TransportError> {
    let ws = transport::waitset()?;
    let g = transport::attach(&ws, what, listener)?;
    let mut came = false;
    transport::wait_and_process(&ws, what, |id| {
        came = id.has_event_from(&g);
        if came { CallbackProgression::Stop } else { CallbackProgression::Continue }
    })?;
    Ok(came)
}
