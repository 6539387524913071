//! The simulator state that fully determines a world of a given task (for re-execution).

use serde::{Deserialize, Serialize};

use super::pose::Pose;

/// Everything that changes while a world runs. Together with the suite and task it rebuilds the world
/// exactly ([`crate::suites::Task::build_world`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimState {
    /// xArm7 joint angles, radians.
    pub joints: [f32; 7],
    /// Gripper position in xArm units: 0 = closed, 850 = fully open.
    pub gripper: f32,
    /// Poses of the free objects, by name (world frame).
    pub objects: Vec<(String, Pose)>,
    /// Articulation values (drawer slide in metres, knob angle in radians), by name.
    pub articulations: Vec<(String, f32)>,
    /// Name of the grasped body, if any, and its pose in the hand (TCP) frame.
    pub grasped: Option<(String, Pose)>,
    /// Steps taken since the episode began.
    pub step: u32,
}
