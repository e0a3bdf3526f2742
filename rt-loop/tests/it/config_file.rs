//! The configuration file: the example parses to the defaults, unknown fields and bad values
//! are refused with a message that names them.

use std::path::Path;

use rt_loop::config::{ConfigError, LoopConfig};

#[test]
fn example_config_is_the_defaults() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("rt-loop.toml");
    let config = LoopConfig::load(&path).unwrap();
    assert_eq!(config, LoopConfig::default());
    assert_eq!(
        LoopConfig::from_toml("", Path::new("empty")).unwrap(),
        LoopConfig::default()
    );
}

#[test]
fn unknown_fields_are_refused() {
    let err = LoopConfig::from_toml("[nudge]\ngama = 2.0\n", Path::new("x.toml")).unwrap_err();
    assert!(matches!(err, ConfigError::Parse { .. }));
    assert!(err.to_string().contains("gama"), "{err}");
    let err = LoopConfig::from_toml("[nudges]\n", Path::new("x.toml")).unwrap_err();
    assert!(err.to_string().contains("nudges"), "{err}");
}

#[test]
fn bad_values_are_refused() {
    let err = LoopConfig::from_toml("[nudge]\ntau_s = -1.0\n", Path::new("x.toml")).unwrap_err();
    assert!(err.to_string().contains("tau_s"), "{err}");
    let err = LoopConfig::from_toml(
        "[envelope]\nworkspace_min = [0.0, 0.0, 2.0]\n",
        Path::new("x.toml"),
    )
    .unwrap_err();
    assert!(err.to_string().contains("workspace"), "{err}");
    // A tiny rate would overflow the filter's nanosecond period; huge time constants are
    // typos.
    for bad in [
        "rate_hz = 1e-300",
        "rate_hz = 1000.0",
        "stale_after_s = 1e300",
    ] {
        let err =
            LoopConfig::from_toml(&format!("[nudge]\n{bad}\n"), Path::new("x.toml")).unwrap_err();
        let name = bad.split(' ').next().unwrap();
        assert!(err.to_string().contains(name), "{bad}: {err}");
    }
    // A generator past the envelope's limits, or a velocity loop that overshoots at 125 Hz.
    for bad in [
        "limit_fraction = 1.5",
        "limit_fraction = 0.0",
        "velocity_gain = 200.0",
        "position_gain = nan",
    ] {
        let err = LoopConfig::from_toml(&format!("[trajectory]\n{bad}\n"), Path::new("x.toml"))
            .unwrap_err();
        let name = bad.split(' ').next().unwrap();
        assert!(err.to_string().contains(name), "{bad}: {err}");
    }
    let err = LoopConfig::from_toml("[rt]\npriority = 120\n", Path::new("x.toml")).unwrap_err();
    assert!(err.to_string().contains("priority"), "{err}");
    let err = LoopConfig::from_toml("[rt]\nwarm_up_us = 9000\n", Path::new("x.toml")).unwrap_err();
    assert!(err.to_string().contains("warm_up_us"), "{err}");
    let ok = LoopConfig::from_toml("[rt]\nwarm_up_us = 0\n", Path::new("x.toml")).unwrap();
    assert_eq!(ok.rt.warm_up_us, 0);
    let err = LoopConfig::load(Path::new("/nonexistent/rt-loop.toml")).unwrap_err();
    assert!(matches!(err, ConfigError::Read { .. }));
}
