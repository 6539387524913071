//! The xArm7 tabletop simulator: kinematics, shapes, bodies, quasi-static physics.
//!
//! Physics model (quasi-static, deterministic): every control step the hand moves to the IK solution
//! of the commanded TCP target, cut short where it would penetrate a fixture or the table; free
//! objects it runs into are pushed horizontally; closing fingers pinch the widest body between them,
//! which then follows the hand rigidly (free objects) or along its joint (drawer handles, knobs);
//! released or pushed objects fall straight down (at most [`world::MAX_FALL`] per step) onto
//! whatever supports them and carry what rests on them. Objects keep their orientation unless held.
//! The arm links themselves are not collision-checked; the hand and a held object are.

pub mod action;
pub mod body;
pub mod camera;
pub mod collide;
pub mod hand;
pub mod kinematics;
pub mod pose;
pub mod shape;
pub mod state;
pub mod world;

pub use action::{Action, POS_SCALE, ROT_SCALE};
pub use body::{Body, BodyKind, Joint, Site};
pub use camera::Camera;
pub use pose::Pose;
pub use shape::{Part, Shape};
pub use state::SimState;
pub use world::{StepInfo, World, WorldSpec};
