//! The loop's configuration file (TOML, unknown fields refused) and its command-line overrides.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use crate::chunk_schedule::ScheduleConfig;
use crate::control_core::{CoreConfig, WatchdogConfig};
use crate::envelope::EnvelopeConfig;
use crate::nudge_filter::NudgeFilterConfig;
use crate::rt_setup::RtConfig;
use crate::trajectory::TrajectoryConfig;

/// The robot connection.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotConfig {
    /// Controller host name or address.
    pub host: String,
    /// RTDE port.
    pub rtde_port: u16,
    /// Secondary/primary script port the control script is uploaded to.
    pub script_port: u16,
}

impl Default for RobotConfig {
    fn default() -> Self {
        Self {
            host: "127.0.0.1".into(),
            rtde_port: 30004,
            script_port: 30002,
        }
    }
}

/// The nudge device input.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct NudgeInputConfig {
    /// UDP address to listen on (loopback by default).
    pub listen: SocketAddr,
    /// The nudge device's address: only its datagrams are taken (port 0: any port of that
    /// host). Unset, any sender that reaches `listen` is taken; rt-loop warns when that is
    /// not a loopback address.
    #[serde(default)]
    pub device: Option<SocketAddr>,
    /// File holding the key shared with the nudge device (64 hexadecimal digits, readable by
    /// its owner only). Set, only datagrams signed with it are taken (`rt_loop::nudge_auth`);
    /// a bad tag or a replayed packet is dropped and counted, never recorded.
    #[serde(default)]
    pub key_file: Option<std::path::PathBuf>,
}

impl Default for NudgeInputConfig {
    fn default() -> Self {
        Self {
            listen: crate::nudge_input::DEFAULT_NUDGE_ADDR
                .parse()
                .expect("valid default"),
            device: None,
            key_file: None,
        }
    }
}

/// iceoryx2 services.
#[derive(Clone, Debug, Default, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServicesConfig {
    /// Prefix of every service name (empty: `flowcorrect/<name>`).
    pub prefix: String,
}

/// The recorder.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecorderConfig {
    /// Folder the episode files go to; empty: record nothing.
    pub directory: PathBuf,
    /// Task name written into the episode meta.
    pub task: String,
    /// Scene seed written into the episode meta.
    pub seed: u64,
}

impl Default for RecorderConfig {
    fn default() -> Self {
        Self {
            directory: PathBuf::new(),
            task: "unnamed".into(),
            seed: 0,
        }
    }
}

/// The whole file.
#[derive(Clone, Debug, Default, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct LoopConfig {
    /// Robot connection.
    #[serde(default)]
    pub robot: RobotConfig,
    /// Nudge input.
    #[serde(default)]
    pub nudge_input: NudgeInputConfig,
    /// Service names.
    #[serde(default)]
    pub services: ServicesConfig,
    /// Real-time set-up.
    #[serde(default)]
    pub rt: RtConfig,
    /// Recorder.
    #[serde(default)]
    pub recorder: RecorderConfig,
    /// Chunk scheduling.
    #[serde(default)]
    pub schedule: ScheduleConfig,
    /// Nudge filter.
    #[serde(default)]
    pub nudge: NudgeFilterConfig,
    /// Trajectory generator.
    #[serde(default)]
    pub trajectory: TrajectoryConfig,
    /// Safety envelope.
    #[serde(default)]
    pub envelope: EnvelopeConfig,
    /// Watchdogs.
    #[serde(default)]
    pub watchdog: WatchdogConfig,
}

/// Why a configuration could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not valid TOML for this format.
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message (names the field).
        message: String,
    },
    /// A value is out of range.
    #[error("invalid configuration: {0}")]
    Invalid(String),
}

impl LoopConfig {
    /// Parses TOML text (`origin` names it in errors) and validates it.
    pub fn from_toml(text: &str, origin: &Path) -> Result<Self, ConfigError> {
        let config: Self = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: origin.to_owned(),
            message: e.to_string(),
        })?;
        config.validate()?;
        Ok(config)
    }

    /// Reads and validates a file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml(&text, path)
    }

    /// Checks every value.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.core().validate().map_err(ConfigError::Invalid)?;
        if self.rt.priority < 0 || self.rt.priority > 99 {
            return Err(ConfigError::Invalid(format!(
                "rt.priority must be 0..=99, got {}",
                self.rt.priority
            )));
        }
        // A lead of half a period or more would warm closer to the previous cycle than to
        // the one it is for.
        let period_us = shm_types::dims::CONTROL_PERIOD_NS / 1_000;
        if u64::from(self.rt.warm_up_us) >= period_us / 2 {
            return Err(ConfigError::Invalid(format!(
                "rt.warm_up_us must be below half the {period_us} µs period, got {}",
                self.rt.warm_up_us
            )));
        }
        if u64::from(self.rt.spin_us) >= period_us / 4 {
            return Err(ConfigError::Invalid(format!(
                "rt.spin_us must be below a quarter of the {period_us} µs period, got {}",
                self.rt.spin_us
            )));
        }
        Ok(())
    }

    /// The core's part.
    pub fn core(&self) -> CoreConfig {
        CoreConfig {
            schedule: self.schedule,
            nudge: self.nudge,
            trajectory: self.trajectory,
            envelope: self.envelope,
            watchdog: self.watchdog,
        }
    }
}
