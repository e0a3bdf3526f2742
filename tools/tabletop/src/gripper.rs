//! The parallel-jaw gripper as solids: two fingers and a palm, posed from the TCP.
//!
//! TCP frame: origin midway between the fingertips, z along the tool axis (from the flange
//! towards the tips), x the closing axis, y along the finger pads. The fingers occupy
//! TCP z ∈ [−finger_length, 0] with inner faces at x = ±width/2; the palm sits behind them.

use super::shape::Shape;
use nalgebra::Vector3;
use shm_types::pose::Pose;

/// Gripper dimensions, m.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GripperGeometry {
    /// Width between the pads at command 1.0 (fully open).
    pub open_width: f64,
    /// Finger thickness along the closing axis.
    pub finger_thickness: f64,
    /// Pad width along TCP y.
    pub pad_width: f64,
    /// Finger length along the tool axis.
    pub finger_length: f64,
    /// Palm depth along the tool axis.
    pub palm_depth: f64,
    /// Palm half extent along TCP y.
    pub palm_half_y: f64,
}

impl GripperGeometry {
    /// A 2F-85-like gripper opened to `open_width`.
    pub fn with_open_width(open_width: f64) -> Self {
        Self {
            open_width,
            finger_thickness: 0.010,
            pad_width: 0.022,
            finger_length: 0.045,
            palm_depth: 0.040,
            palm_half_y: 0.035,
        }
    }

    /// Finger shape (a box along the tool axis).
    pub fn finger_shape(&self) -> Shape {
        Shape::Box {
            half_x: self.finger_thickness / 2.0,
            half_y: self.pad_width / 2.0,
            height: self.finger_length,
        }
    }

    /// Palm shape.
    pub fn palm_shape(&self) -> Shape {
        Shape::Box {
            half_x: self.open_width / 2.0 + self.finger_thickness,
            half_y: self.palm_half_y,
            height: self.palm_depth,
        }
    }

    /// World pose of a finger (`side` −1 or +1 along TCP x) at pad distance `width`.
    pub fn finger_pose(&self, tcp: &Pose, width: f64, side: f64) -> Pose {
        let local = Vector3::new(
            side * (width / 2.0 + self.finger_thickness / 2.0),
            0.0,
            -self.finger_length,
        );
        Pose::new(tcp.position + tcp.rotation * local, tcp.rotation)
    }

    /// World pose of the palm.
    pub fn palm_pose(&self, tcp: &Pose) -> Pose {
        let local = Vector3::new(0.0, 0.0, -self.finger_length - self.palm_depth);
        Pose::new(tcp.position + tcp.rotation * local, tcp.rotation)
    }

    /// The three solids (left finger, right finger, palm) at opening `width`.
    pub fn solids(&self, tcp: &Pose, width: f64) -> [(Shape, Pose); 3] {
        [
            (self.finger_shape(), self.finger_pose(tcp, width, -1.0)),
            (self.finger_shape(), self.finger_pose(tcp, width, 1.0)),
            (self.palm_shape(), self.palm_pose(tcp)),
        ]
    }
}
