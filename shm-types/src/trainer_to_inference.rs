//! Payloads from the trainer (or an operator's command) to inference: `adapter`.

use crate::dims::PATH_CAPACITY;
use crate::header::{Header, zero_copy_payload};

/// What an [`AdapterCommand`] asks inference to do.
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AdapterAction {
    /// Validate the package at `path` and switch to it between two chunks.
    Load = 1,
    /// Go back to the adapter that ran before the current one.
    Rollback = 2,
    /// Run the base policy with no adapter.
    Unload = 3,
}

impl AdapterAction {
    /// Decodes the wire value; `None` for an unknown one.
    pub fn from_u32(v: u32) -> Option<Self> {
        match v {
            1 => Some(Self::Load),
            2 => Some(Self::Rollback),
            3 => Some(Self::Unload),
            _ => None,
        }
    }
}

/// Adapter announcement.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AdapterCommand {
    /// Payload header.
    pub header: Header,
    /// [`AdapterAction`] as u32.
    pub action: u32,
    /// Adapter version (monotonic per trainer).
    pub version: u32,
    /// sha256 of the package's `adapter.toml`.
    pub sha256: [u8; 32],
    /// Number of valid bytes in `path`.
    pub path_len: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// UTF-8 path of the package folder.
    pub path: [u8; PATH_CAPACITY],
}
zero_copy_payload!(AdapterCommand, "flowcorrect::AdapterCommand::v3");

impl AdapterCommand {
    /// A load command; `None` when the path does not fit.
    pub fn load(path: &str, version: u32, sha256: [u8; 32]) -> Option<Self> {
        let bytes = path.as_bytes();
        if bytes.len() > PATH_CAPACITY {
            return None;
        }
        let mut cmd = Self::simple(AdapterAction::Load);
        cmd.version = version;
        cmd.sha256 = sha256;
        cmd.path[..bytes.len()].copy_from_slice(bytes);
        cmd.path_len = bytes.len() as u32;
        Some(cmd)
    }

    /// A command without a package (rollback, unload).
    pub fn simple(action: AdapterAction) -> Self {
        Self {
            // A valid layout version; the sender sets sequence and stamp.
            header: Header::new(0, 0),
            action: action as u32,
            version: 0,
            sha256: [0; 32],
            path_len: 0,
            reserved: 0,
            path: [0; PATH_CAPACITY],
        }
    }

    /// The path, if it is valid UTF-8 within the capacity.
    pub fn path_str(&self) -> Option<&str> {
        let n = self.path_len as usize;
        if n > PATH_CAPACITY {
            return None;
        }
        core::str::from_utf8(&self.path[..n]).ok()
    }
}

const _: () = assert!(core::mem::size_of::<AdapterCommand>() == 24 + 8 + 32 + 8 + PATH_CAPACITY);
