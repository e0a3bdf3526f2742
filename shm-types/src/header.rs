//! The header that starts every shared-memory payload.

/// Layout version of every payload in this crate. Bump it whenever any payload changes shape;
/// a receiver drops samples whose header carries another version.
pub const LAYOUT_VERSION: u32 = 3;

/// First field of every payload: layout version, sequence number and monotonic stamp.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Header {
    /// [`LAYOUT_VERSION`] of the writer.
    pub layout_version: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Sequence number, per publisher, starting at 1.
    pub seq: u64,
    /// Monotonic clock (CLOCK_MONOTONIC) at publication, ns.
    pub stamp_ns: u64,
}

impl Header {
    /// A header of the current layout.
    pub const fn new(seq: u64, stamp_ns: u64) -> Self {
        Self {
            layout_version: LAYOUT_VERSION,
            reserved: 0,
            seq,
            stamp_ns,
        }
    }

    /// Whether a received header has this build's layout.
    pub const fn is_current(&self) -> bool {
        self.layout_version == LAYOUT_VERSION
    }
}

const _: () = assert!(core::mem::size_of::<Header>() == 24);
const _: () = assert!(core::mem::align_of::<Header>() == 8);

/// Implements iceoryx2's zero-copy marker for a `#[repr(C)]` payload made of plain data.
macro_rules! zero_copy_payload {
    ($ty:ty, $name:literal) => {
        // SAFETY: the type is `#[repr(C)]`, made only of integers, floats and fixed arrays of
        // them (no pointers, references or handles), so it has one layout in every process; the
        // type name is unique per layout version.
        unsafe impl iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend for $ty {
            unsafe fn type_name() -> &'static str {
                $name
            }
        }
    };
}
pub(crate) use zero_copy_payload;
