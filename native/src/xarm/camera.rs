//! Camera sources for the policy loop.
//!
//! [`SimCameras`] renders a local copy of a simulated scene with our renderer: the **arm joints
//! come from the controller** (its latest report), while the **objects are simulated locally**
//! (the controller knows nothing about them). The owner of the shared [`World`] advances it with
//! each executed action ([`World::step`]) so that the objects respond to the arm as in the
//! simulator, and judges success with the task's predicates; before every render the world's
//! arm is snapped to the reported joints. The gripper in the local scene follows the commanded
//! action (the report streams carry no gripper position).
//!
//! A real camera source implements [`CameraSource`]: grab the latest frame of the front and the
//! wrist camera, resize to `resolution`² RGB (the model's input), and stamp `captured` with the
//! capture time so that the watchdog can hold on stale frames.

use std::cell::RefCell;
use std::rc::Rc;
use std::time::Instant;

use regen_core::render::{Renderer, View};
use regen_core::sim::world::World;

use super::bridge::{CameraSource, Frames};
use super::client::ArmStatus;

/// Renders agentview and wrist images of a local [`World`] whose arm mirrors the controller.
pub struct SimCameras {
    world: Rc<RefCell<World>>,
    renderer: Renderer,
}

impl SimCameras {
    /// Renders `world` with a renderer at `resolution`.
    pub fn new(world: Rc<RefCell<World>>, resolution: u32) -> anyhow::Result<SimCameras> {
        let renderer = pollster::block_on(Renderer::new(resolution))?;
        Ok(SimCameras { world, renderer })
    }
}

impl CameraSource for SimCameras {
    fn frames(&mut self, status: &ArmStatus, _resolution: u32) -> anyhow::Result<Frames> {
        let mut world = self.world.borrow_mut();
        let mut s = world.state();
        s.joints = status.joints;
        world.set_state(&s);
        let prims = world.primitives();
        let views = [
            View { primitives: &prims, camera: world.agentview_camera() },
            View { primitives: &prims, camera: world.wrist_camera() },
        ];
        let mut images = self.renderer.render_blocking(&views)?.into_iter();
        let (Some(agentview), Some(wrist)) = (images.next(), images.next()) else {
            anyhow::bail!("the renderer returned too few images");
        };
        Ok(Frames { agentview, wrist, captured: Instant::now() })
    }
}
