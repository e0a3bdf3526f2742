//! Episode files (MCAP with JSON records) from disk: a file reads as an episode or gives an
//! error that names it; nothing panics, however the bytes are crafted.
#![no_main]

use libfuzzer_sys::fuzz_target;
use shm_types::episode::Episode;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let _ = Episode::from_bytes(Path::new("fuzz.mcap"), data);
});
