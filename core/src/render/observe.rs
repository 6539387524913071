//! Both cameras of many worlds in one renderer call: what evaluation, demonstration recording,
//! tokenizer scenes, the benchmarks and the xArm bridge's local scene all need.

use super::renderer::Renderer;
use super::scene::{Primitive, View};
use crate::data::Image;
use crate::error::{Error, Result};
use crate::sim::{Camera, World};

/// What the two cameras of one world see: its primitives, the agentview and the wrist camera.
#[derive(Clone, Debug)]
pub struct CameraPair {
    /// The world's primitives.
    pub primitives: Vec<Primitive>,
    /// The front camera.
    pub agentview: Camera,
    /// The wrist camera.
    pub wrist: Camera,
}

impl CameraPair {
    /// The pair of `world` in its current state.
    pub fn of(world: &World) -> CameraPair {
        CameraPair {
            primitives: world.primitives(),
            agentview: world.agentview_camera(),
            wrist: world.wrist_camera(),
        }
    }

    /// Both views, agentview first.
    pub fn views(&self) -> [View<'_>; 2] {
        [
            View { primitives: &self.primitives, camera: self.agentview },
            View { primitives: &self.primitives, camera: self.wrist },
        ]
    }
}

/// (agentview, wrist) of every pair, in order (the renderer batches as far as it can).
pub async fn render_pairs(pairs: &[CameraPair], renderer: &mut Renderer) -> Result<Vec<(Image, Image)>> {
    let views: Vec<View<'_>> = pairs.iter().flat_map(CameraPair::views).collect();
    let images = renderer.render(&views).await?;
    if images.len() != views.len() {
        return Err(Error::Render(format!("{} images for {} views", images.len(), views.len())));
    }
    let mut images = images.into_iter();
    let mut out = Vec::with_capacity(pairs.len());
    while let (Some(a), Some(w)) = (images.next(), images.next()) {
        out.push((a, w));
    }
    Ok(out)
}

/// (agentview, wrist) of every world in its current state.
pub async fn observe(worlds: &[&World], renderer: &mut Renderer) -> Result<Vec<(Image, Image)>> {
    let pairs: Vec<CameraPair> = worlds.iter().map(|w| CameraPair::of(w)).collect();
    render_pairs(&pairs, renderer).await
}

/// [`observe`], blocking the calling thread (pollster) until it is done.
#[cfg(not(target_arch = "wasm32"))]
pub fn observe_blocking(worlds: &[&World], renderer: &mut Renderer) -> Result<Vec<(Image, Image)>> {
    pollster::block_on(observe(worlds, renderer))
}
