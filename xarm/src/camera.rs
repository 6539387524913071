//! Camera sources for the policy loop.
//!
//! [`SimCameras`] renders a local copy of a simulated scene with our renderer: the **arm joints
//! come from the controller** (its latest report), while the **objects are simulated locally**
//! (the controller knows nothing about them). The owner of the shared [`World`] advances it with
//! each executed action ([`super::bridge::Tick::executed`], through [`World::step`]) so that the
//! objects respond to the arm as in the simulator, and judges success with the task's
//! predicates. Frames draw the world as its physics left it, arm included: stepped with the
//! executed actions, its arm follows the controller's (the largest gap between the two TCPs is
//! kept, [`SimCameras::max_gap_mm`]) except where the local scene stops the hand at a contact the
//! controller does not know about, which is what a real camera would see of a real arm. The
//! reported joints lag the last servo command by up to one report period, so drawing them would
//! show the arm slightly behind. The gripper opening comes from the local scene (the report
//! streams carry no gripper position), as in the simulator.
//!
//! A real camera source implements [`CameraSource`]: grab the latest frame of the front and the
//! wrist camera, resize to `resolution`² RGB (the model's input), and stamp `captured` with the
//! capture time so that the watchdog can hold on stale frames.

use std::cell::RefCell;
use std::rc::Rc;
use std::time::Instant;

use regen_core::render::{Renderer, observe_blocking};
use regen_core::sim::Action;
use regen_core::sim::kinematics::{GRIPPER_TCP_OFFSET, tcp_pose};
use regen_core::sim::world::World;

use super::bridge::{CameraSource, Frames, Tick, TickFlow, executed_action};
use super::client::ArmStatus;
use super::error::XarmError;
use super::pose::{pose_from_wire, pose_to_wire};

/// Steps a local scene after a tick so that its arm follows the controller's: the action that
/// takes the scene's TCP to the tick's last target (what the controller's arm executed, clamped
/// as the simulator clamps actions), applied with [`World::step`], so objects respond as in the
/// simulator and a contact can stop the hand. Returns the applied action and the answer for the
/// loop: [`TickFlow::Reached`] with the pose the scene's TCP got to, so that the next action
/// starts where the hand really is (as in `regen eval`) rather than inside the obstacle.
pub fn follow(world: &mut World, tick: &Tick) -> ([f32; 7], TickFlow) {
    let here = pose_to_wire(&tcp_pose(&world.joints(), GRIPPER_TCP_OFFSET));
    let a = Action(executed_action(&here, &tick.target, tick.executed[6])).clamped();
    world.step(&Action(a));
    let reached = pose_to_wire(&tcp_pose(&world.joints(), GRIPPER_TCP_OFFSET));
    (a, TickFlow::Reached(reached))
}

/// Renders agentview and wrist images of a local [`World`] whose arm mirrors the controller.
pub struct SimCameras {
    world: Rc<RefCell<World>>,
    renderer: Renderer,
    max_gap_mm: f32,
}

impl SimCameras {
    /// Renders `world` with a renderer at `resolution`.
    pub fn new(world: Rc<RefCell<World>>, resolution: u32) -> Result<SimCameras, XarmError> {
        let renderer = pollster::block_on(Renderer::new(resolution))?;
        Ok(SimCameras { world, renderer, max_gap_mm: 0.0 })
    }

    /// The largest distance between the local scene's TCP and the controller's reported TCP at
    /// a frame, mm (with the controller's TCP offset set to the scene's gripper, 172 mm).
    pub fn max_gap_mm(&self) -> f32 {
        self.max_gap_mm
    }
}

impl CameraSource for SimCameras {
    fn frames(&mut self, status: &ArmStatus, _resolution: u32) -> Result<Frames, XarmError> {
        let world = self.world.borrow();
        let gap = (world.tcp_pose().pos - world.robot_base().mul(&pose_from_wire(&status.pose)).pos).length();
        self.max_gap_mm = self.max_gap_mm.max(gap * 1000.0);
        let Some((agentview, wrist)) = observe_blocking(&[&*world], &mut self.renderer)?.pop() else {
            return Err(XarmError::Camera("the renderer returned too few images".into()));
        };
        let gripper_units = Some(world.gripper_units());
        Ok(Frames { agentview, wrist, captured: Instant::now(), gripper_units })
    }
}
