//! The flight log of formation runs: every tick's states, commands, estimates and IOAA events
//! in CRC-checked bincode frames, written by `formation run`, read back by `formation export`
//! and `formation plot`, replayed by a restarted plant or leader.
//!
//! - [`codec`]: the one module that knows bincode (swap the codec here).
//! - [`flightlog`]: the format, the writer, the reader, fault analysis and export.
//! - [`replay`]: a restarted leader takes up its predecessor's state from the log.

pub mod codec;
pub mod flightlog;
pub mod replay;
