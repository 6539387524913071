//! What the renderer draws: world-space primitives, seen by a [`Camera`] (defined with the
//! simulator, which places the cameras: `docs/architecture.md` §3).

pub use crate::sim::Camera;
use crate::sim::{Pose, Shape};

/// One shape in world space with a colour.
#[derive(Clone, Debug, PartialEq)]
pub struct Primitive {
    /// The geometry (cylinders along local z).
    pub shape: Shape,
    /// World pose of the shape.
    pub pose: Pose,
    /// Linear RGB in `[0, 1]`.
    pub color: [f32; 3],
}

/// One image to render: a scene seen by a camera.
#[derive(Clone, Copy, Debug)]
pub struct View<'a> {
    /// The primitives of the scene.
    pub primitives: &'a [Primitive],
    /// The camera.
    pub camera: Camera,
}
