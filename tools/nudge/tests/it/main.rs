//! The nudge senders' integration tests, one binary.

mod senders;
