//! paper-eval's integration tests, one binary: the protocol's data, the stage cache, and the
//! whole protocol in its `--quick` form through the real binaries.

mod cache;
mod protocol;
mod quick;
