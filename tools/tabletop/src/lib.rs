//! The tabletop scene simulator: the paper's four tasks with their geometry, kinematic contact
//! rules, a depth camera, scripted experts and scripted teachers. Sans-IO: [`Scene::step`]
//! takes the TCP pose, the gripper opening and the time.
//!
//! # Geometry ([`task`])
//!
//! Base frame, z up, table top at z = 0. Objects start in a 15 × 20 cm workspace
//! ([`task::WORKSPACE_CENTRE`]); the fixed target stands beside it ([`task::TARGET_POSITION`]).
//! - pick-and-place: a 57 mm cube, the gripper open to 67 mm (10 mm clearance); an open box of
//!   110 mm inner side, 45 mm walls.
//! - pouring: a cup (r 36 mm, h 95 mm; 65 mm for the out-of-distribution short cup) grasped
//!   from above, poured into a fixed cup (r 45 mm, h 100 mm).
//! - cup uprighting: the same cup lying on its side, opening towards −y, stood upright on a
//!   marked spot (r 20 mm).
//! - insertion: a round part (r 15 mm, h 60 mm) into a housing bore of r 17.5 mm (5 mm
//!   diametral clearance), 35 mm deep.
//!
//! # Contact rules ([`contact`], [`scene`])
//!
//! The gripper is two finger boxes and a palm box ([`gripper`]); solids touch when a surface
//! sample of one lies inside the other.
//! 1. **Grasp.** When the pads close onto the object, rays from each open pad probe it. The
//!    grasp holds only if both pads touch, over at least [`contact::MIN_CONTACT_DEPTH`] along
//!    the tool axis, the object's centre is within [`contact::MAX_PAD_OFFSET`] of the pad
//!    centre along the pads, and a cube face (a round body's axis) is within
//!    [`contact::MAX_FACE_MISALIGNMENT`] of the pads. A holding grasp centres the object between
//!    the pads and squares the cube to them; the object then moves rigidly with the TCP. A
//!    failed grasp squeezes the object out sideways along the pads.
//! 2. **Knock.** A finger or the palm that overlaps the free object pushes it horizontally
//!    (1 mm steps) along the solid's motion, or away from it when the solid moves straight
//!    down, until they no longer overlap. A standing object taller than
//!    [`contact::TIP_RATIO`] × its width, hit above half its height by a hand moving faster
//!    than [`contact::TIP_SPEED`] or by a solid coming straight down on it, tips over in the
//!    push direction and lies on its side (closing pads on a still hand slide it instead).
//!    Any other object a solid comes straight down on squirts out from under it and twists by
//!    [`contact::KNOCK_TWIST`] about the vertical. A gripper offset by more than the clearance lands a
//!    finger on the object and knocks it.
//! 3. **Slip and strip.** A held object pressed against a fixture or the table slides up in the
//!    pads (1 mm steps) up to [`tabletop::MAX_GRASP_SLIP`]; beyond that it is stripped from the
//!    grasp and falls.
//! 4. **Fall.** An object released (the gripper opens past it) or stripped keeps its horizontal
//!    position, snaps to its nearest resting orientation (the cube onto its lowest face; a
//!    round body upright if its axis is within 45° of vertical, otherwise on its side), rises
//!    clear of anything it overlaps, and drops straight down until the table or a fixture
//!    stops it. So an object released over a rim comes to rest on the rim.
//! 5. **Pour.** While the cup is held, its lip (the lowest rim point) counts as pouring when
//!    the cup is tilted past [`tabletop::POUR_TILT`] and the lip lies over the target cup's
//!    opening (5 mm inside its inner wall) and less than 12 cm above its rim.
//!
//! # Success ([`judge`])
//! - pick-and-place: released, resting on the box floor, inside the walls.
//! - pouring: the lip poured for at least [`tabletop::POUR_TIME_NS`].
//! - cup uprighting: released, axis within [`judge::UPRIGHT_TILT`] of vertical, standing on the
//!   table with its base centre on the spot.
//! - insertion: axis within [`judge::INSERTED_TILT`], in the bore, its base at least
//!   [`judge::INSERTION_DEPTH`] below the housing's top.
//!
//! # Camera ([`camera`])
//! One ray per pixel against the solids (objects, fixtures, fingers, palm; the arm's links are
//! not modelled), the nearest hit kept unless the table is nearer; points on the table
//! (z ≤ crop) dropped; range noise along the ray and random dropout; a uniform random subset
//! when more than the maximum count. Cups and the housing are open tubes, so the camera sees
//! into them.

pub mod camera;
pub mod contact;
pub mod expert;
pub mod gripper;
pub mod judge;
pub mod live;
pub mod picture;

pub mod scene;
pub mod shape;
pub mod task;
pub mod teacher;
pub mod trajectory;

pub use camera::{CameraConfig, DepthCamera};
pub use contact::Body;
pub use judge::Judgement;
pub use scene::{Scene, SceneEvents, StepEvents};
pub use task::{Placement, TaskGeometry, TaskKind};
