//! Off-screen rendering of the agentview and wrist cameras.
//!
//! [`Renderer`] draws many [`View`]s (a slice of [`Primitive`]s seen by a [`Camera`]) per call with
//! one of two engines that share the draws and the lighting: wgpu (one GPU submission with one
//! read-back, on Vulkan/GL natively, lavapipe/llvmpipe when there is no GPU, and WebGPU/WebGL2 in
//! the browser) or the built-in CPU rasteriser ([`BackendChoice::Cpu`]). [`sample`] holds a
//! deterministic scene for benchmarks.

mod adapter;
mod batch;
mod draw;
#[cfg(all(test, not(target_arch = "wasm32")))]
mod engine_tests;
mod gpu;
mod mesh;
mod observe;
mod oneshot;
mod raster;
mod renderer;
pub mod sample;
pub mod scene;
mod shade;
mod targets;
#[cfg(all(test, not(target_arch = "wasm32")))]
mod tests;
mod triangle;

pub use adapter::BackendChoice;
#[cfg(not(target_arch = "wasm32"))]
pub use observe::observe_blocking;
pub use observe::{CameraPair, observe, render_pairs};
pub use renderer::{BACKGROUND, MAX_RES, MIN_RES, Renderer};
pub use scene::{Camera, Primitive, View};

/// The renderer the tests draw with: the default one ([`BackendChoice::Any`]: the CPU engine on a
/// machine without a hardware GPU).
#[cfg(all(test, not(target_arch = "wasm32")))]
pub(crate) fn test_renderer(res: u32) -> Renderer {
    pollster::block_on(Renderer::new(res)).unwrap_or_else(|e| panic!("cannot create a renderer: {e}"))
}

/// The wgpu engine on any adapter (software ones included), for the tests that compare the
/// engines. A machine without a Vulkan or GL driver fails the test with the reason instead of
/// skipping it (CI has Mesa lavapipe).
#[cfg(all(test, not(target_arch = "wasm32")))]
pub(crate) fn test_wgpu_renderer(res: u32) -> Renderer {
    pollster::block_on(Renderer::with_backend(res, BackendChoice::Wgpu)).unwrap_or_else(|e| {
        panic!("cannot create a wgpu renderer ({e}); a Vulkan or GL driver is needed (e.g. Mesa lavapipe)")
    })
}
