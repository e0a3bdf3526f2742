//! The inference process's integration tests, one binary: the allocation-free chunk path and
//! the serving core's schedule.

mod allocations;
mod server;
