//! RTDE (Real-Time Data Exchange, protocol v2) for the UR10: a sans-IO codec usable by both
//! the client and the controller simulator, the client the 125 Hz loop runs on, and the
//! URScript servo program it uploads.
//!
//! - [`wire`]: the 3-byte header, package types, big-endian cursors, the stream [`Framer`].
//! - [`types`]: the type strings (`BOOL` … `VECTOR6UINT32`, `NOT_FOUND`, `IN_USE`) and values.
//! - [`messages`]: `V`, `v`, `M`, `O`, `I`, `S`, `P` requests and replies.
//! - [`recipe`]: recipes and data packages (`U`) against them.
//! - [`script`]: the servo program (URScript) and its register map.
//! - [`client`]: the blocking set-up and the non-allocating per-cycle `receive` / `send`.
//!
//! Every codec function writes into a caller buffer or borrows from the input, so a data
//! package for a fixed recipe is encoded and decoded without touching the heap.

pub mod client;
pub mod messages;
pub mod recipe;
pub mod script;
pub mod types;
pub mod wire;

pub use client::{ClientCodec, RobotStateSample, RtdeClient, RtdeConfig, ServoCommand};
pub use messages::{ControllerVersion, NameList, Reply, Request, TypeList};
pub use recipe::Recipe;
pub use script::{RegisterRange, ScriptParams, ScriptState};
pub use types::{FieldType, Value};
pub use wire::{Framer, Package, PackageType, Reader, Writer};

/// Everything that can go wrong on an RTDE connection. Every variant means the peer or the
/// stream can no longer be trusted: the caller closes the connection.
#[derive(Debug, thiserror::Error)]
pub enum RtdeError {
    /// A package or field ended early (a truncated header or payload, a stream cut short).
    #[error("package truncated")]
    Truncated,
    /// The size field is below the header length or above the largest package.
    #[error("package size field {0} is impossible")]
    BadSize(usize),
    /// The payload holds more bytes than its type defines (the size field lied).
    #[error("{0} unexpected bytes after the package's fields")]
    TrailingBytes(usize),
    /// A type byte that protocol v2 does not define.
    #[error("unknown package type 0x{0:02x}")]
    UnknownPackageType(u8),
    /// A type string that protocol v2 does not define.
    #[error("unknown field type string")]
    UnknownFieldType,
    /// A set-up reply marked a field `NOT_FOUND` or `IN_USE`.
    #[error("recipe field {index} is {ty:?}: the recipe is unusable")]
    FieldUnavailable {
        /// Index of the field in the recipe.
        index: usize,
        /// `NOT_FOUND` or `IN_USE`.
        ty: FieldType,
    },
    /// A recipe holding unusable fields was used.
    #[error("the recipe holds NOT_FOUND or IN_USE fields")]
    UnusableRecipe,
    /// A recipe with more fields than [`recipe::MAX_RECIPE_FIELDS`].
    #[error("recipe has too many fields")]
    RecipeTooLarge,
    /// A data package for a recipe id that was never set up.
    #[error("data package for unknown recipe {0}")]
    UnknownRecipe(u8),
    /// A data package whose length does not match its recipe.
    #[error("data package holds {got} bytes, its recipe {expected}")]
    DataLength {
        /// Bytes the recipe defines.
        expected: usize,
        /// Bytes received.
        got: usize,
    },
    /// Value count differs from the recipe.
    #[error("{got} values for a recipe of {expected} fields")]
    ValueCount {
        /// Fields in the recipe.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// A value of the wrong type for its field.
    #[error("value of type {got:?} for a {expected:?} field")]
    TypeMismatch {
        /// Field type.
        expected: FieldType,
        /// Value type.
        got: FieldType,
    },
    /// Text that is not UTF-8.
    #[error("text is not UTF-8")]
    BadText,
    /// The output buffer cannot hold the package.
    #[error("buffer too small for the package")]
    BufferTooSmall,
    /// The peer answered something other than the reply the protocol requires.
    #[error("unexpected package: {0}")]
    Unexpected(&'static str),
    /// The controller refused a request.
    #[error("controller refused: {0}")]
    Refused(&'static str),
    /// The control script did not report running in time, or stopped.
    #[error("control script: {0}")]
    Script(&'static str),
    /// A command the client refuses to send (a non-finite target).
    #[error("invalid command: {0}")]
    InvalidCommand(&'static str),
    /// No package within the read timeout.
    #[error("no data within the read timeout")]
    Timeout,
    /// The peer closed the connection.
    #[error("connection closed by the peer")]
    Closed,
    /// Socket error.
    #[error("socket: {0}")]
    Io(#[from] std::io::Error),
}
