//! The rtde crate's integration tests, one binary: the codec (round trips, malformed input),
//! the client against scripted controllers, and the zero-allocation cycle.

mod alloc;
mod client_errors;
mod codec;
