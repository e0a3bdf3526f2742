//! The RTDE client the 125 Hz loop runs on.
//!
//! [`RtdeClient::connect`] does the blocking set-up: connect, negotiate protocol v2, read the
//! controller version, set up the output recipe (at 125 Hz) and the input recipe, start, upload
//! the servo program on the script port and wait for its handshake. Then, every cycle,
//! [`RtdeClient::receive`] (blocking) or [`RtdeClient::try_receive`] (not waiting, for a loop that
//! paces itself) decodes the newest state package into a [`RobotStateSample`] and
//! [`RtdeClient::send`] writes a [`ServoCommand`]; neither allocates. The pure encode/decode
//! half is [`ClientCodec`], usable without sockets.

mod codec;
mod rx_stamp;
mod session;

pub use codec::{
    ClientCodec, INPUT_TYPES, OUTPUT_TYPES, RobotStateSample, ServoCommand, input_names,
    output_names,
};
pub use session::{RtdeClient, RtdeConfig};
