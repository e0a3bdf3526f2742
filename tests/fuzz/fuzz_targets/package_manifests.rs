//! Package manifests (`policy.toml`, `adapter.toml`) from a package folder: each parses and
//! validates, or gives an error; nothing panics.
#![no_main]

use policy::package::{AdapterManifest, PolicyManifest};
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(m) = toml::from_str::<PolicyManifest>(text) {
        let _ = m.validate(Path::new("policy.toml"));
    }
    let _ = toml::from_str::<AdapterManifest>(text);
});
