//! Payloads from the camera (or the scene simulator) to inference: `point_cloud`.

use crate::dims::POINT_CAPACITY;
use crate::header::{Header, zero_copy_payload};

/// A point cloud in the robot base frame, fixed capacity, `count` valid points.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointCloud {
    /// Payload header (stamp = capture time).
    pub header: Header,
    /// Number of valid points at the front of `points`.
    pub count: u32,
    /// Camera or frame id.
    pub frame_id: u32,
    /// Points, m, base frame.
    pub points: [[f32; 3]; POINT_CAPACITY],
}
zero_copy_payload!(PointCloud, "flowcorrect::PointCloud::v3");

impl Default for PointCloud {
    fn default() -> Self {
        Self {
            header: Header::default(),
            count: 0,
            frame_id: 0,
            points: [[0.0; 3]; POINT_CAPACITY],
        }
    }
}

impl PointCloud {
    /// The valid points (`count` clamped to the capacity, so a corrupt count cannot overrun).
    pub fn valid(&self) -> &[[f32; 3]] {
        &self.points[..(self.count as usize).min(POINT_CAPACITY)]
    }
}

const _: () = assert!(core::mem::size_of::<PointCloud>() == 24 + 8 + 12 * POINT_CAPACITY);
const _: () = assert!(core::mem::align_of::<PointCloud>() == 8);
