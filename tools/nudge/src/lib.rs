//! Nudge senders: the UDP packets a nudge device sends to rt-loop (`rt_loop::nudge_packet`),
//! from a script ([`script`]) or from the keyboard ([`keyboard`]).

pub mod cli;
pub mod keyboard;
pub mod script;
pub mod sender;

pub use sender::{DeviceState, NudgeSender};
