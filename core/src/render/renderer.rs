//! The off-screen renderer: many views per call, drawn by the GPU engine (wgpu) or the CPU engine
//! (the built-in rasteriser) from the same instanced draws.

#[cfg(not(target_arch = "wasm32"))]
use super::adapter;
use super::adapter::BackendChoice;
use super::batch::Batch;
use super::gpu::Gpu;
use super::mesh::MeshLibrary;
use super::raster;
use super::scene::View;
use crate::data::Image;
use crate::error::{Error, Result};

/// Background colour (linear RGB): a light grey-blue.
pub const BACKGROUND: [f64; 3] = [0.70, 0.75, 0.82];
/// Smallest supported image side.
pub const MIN_RES: u32 = 16;
/// Largest supported image side.
pub const MAX_RES: u32 = 512;
/// Views per call of the CPU engine (longer slices are split, to bound its memory).
const CPU_BATCH: usize = 1024;

/// What draws the images.
enum Engine {
    /// wgpu on an adapter (a GPU, or a software Vulkan/GL driver such as lavapipe).
    Gpu(Box<Gpu>),
    /// The built-in CPU rasteriser (`render/triangle.rs`).
    Cpu,
}

/// An off-screen renderer of square RGB images.
///
/// Both engines draw the same instanced unit meshes with the same lighting (`render/shade.rs`),
/// and a view's pixels never depend on the rest of its batch. The GPU engine puts every view of a
/// call in one submission with one read-back; the CPU engine (no driver needed, the same pixels on
/// every machine) draws the views in parallel on the CPU. Buffers are kept and grown between
/// calls.
pub struct Renderer {
    res: u32,
    engine: Engine,
    meshes: MeshLibrary,
    batch: Batch,
}

impl Renderer {
    /// A renderer of `res x res` images (`res` in 16..=512, else [`Error::InvalidArgument`]) on
    /// [`BackendChoice::Any`]: natively, a hardware GPU when there is one, else the CPU engine.
    pub async fn new(res: u32) -> Result<Renderer> {
        Renderer::with_backend(res, BackendChoice::Any).await
    }

    /// [`Self::new`] restricted to `choice`. Natively, the `REGEN_RENDERER` environment variable
    /// (`cpu`, `wgpu` or `auto`) overrides [`BackendChoice::Any`], and `WGPU_BACKEND` restricts the
    /// wgpu backends.
    pub async fn with_backend(res: u32, choice: BackendChoice) -> Result<Renderer> {
        check_res(res)?;
        let choice = match choice {
            BackendChoice::Any => BackendChoice::from_env()?,
            c => c,
        };
        let engine = match choice {
            BackendChoice::Cpu => return Renderer::cpu(res),
            #[cfg(not(target_arch = "wasm32"))]
            BackendChoice::Any => match adapter::hardware_adapter().await {
                Some(a) => Engine::Gpu(Box::new(Gpu::open(res, a).await?)),
                None => Engine::Cpu,
            },
            c => Engine::Gpu(Box::new(Gpu::new(res, c).await?)),
        };
        Ok(Renderer::on(res, engine))
    }

    /// A renderer on the CPU engine, which needs no graphics driver and cannot fail to start.
    pub fn cpu(res: u32) -> Result<Renderer> {
        check_res(res)?;
        Ok(Renderer::on(res, Engine::Cpu))
    }

    fn on(res: u32, engine: Engine) -> Renderer {
        Renderer { res, engine, meshes: MeshLibrary::new(), batch: Batch::default() }
    }

    /// The image side, pixels.
    pub fn res(&self) -> u32 {
        self.res
    }

    /// The engine in use, e.g. `"llvmpipe (LLVM 15.0.7, 256 bits) (vulkan)"` or
    /// `"regen CPU rasteriser (2 threads)"`.
    pub fn adapter_info(&self) -> String {
        match &self.engine {
            Engine::Gpu(g) => g.info().to_string(),
            Engine::Cpu => format!("regen CPU rasteriser ({} threads)", rayon::current_num_threads()),
        }
    }

    /// The backend in use: wgpu's name (`"vulkan"`, `"gl"`, `"webgpu"`, ...) or `"cpu"`.
    pub fn backend_name(&self) -> &'static str {
        match &self.engine {
            Engine::Gpu(g) => g.backend_name(),
            Engine::Cpu => "cpu",
        }
    }

    /// Most views drawn in one submission (longer slices are split into several).
    pub fn max_batch(&self) -> usize {
        match &self.engine {
            Engine::Gpu(g) => g.max_batch(self.res),
            Engine::Cpu => CPU_BATCH,
        }
    }

    /// Render every view, returning one upright (top row first) `res x res` image per view.
    ///
    /// Up to [`Renderer::max_batch`] views go into one command submission with one read-back.
    pub async fn render(&mut self, views: &[View<'_>]) -> Result<Vec<Image>> {
        if let Engine::Gpu(g) = &self.engine {
            g.check_errors()?;
        }
        let mut out = Vec::with_capacity(views.len());
        for chunk in views.chunks(self.max_batch()) {
            if self.meshes.trim() {
                if let Engine::Gpu(g) = &mut self.engine {
                    g.meshes_trimmed(self.meshes.static_len());
                }
            }
            self.batch.build(&mut self.meshes, chunk, self.res);
            let images = match &mut self.engine {
                Engine::Gpu(g) => g.render(&self.meshes, &self.batch, self.res, chunk.len()).await?,
                Engine::Cpu => raster::render(&self.meshes, &self.batch, chunk.len(), self.res),
            };
            out.extend(images);
        }
        Ok(out)
    }

    /// [`Renderer::render`], blocking the calling thread until the images are back.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn render_blocking(&mut self, views: &[View<'_>]) -> Result<Vec<Image>> {
        pollster::block_on(self.render(views))
    }
}

fn check_res(res: u32) -> Result<()> {
    if (MIN_RES..=MAX_RES).contains(&res) {
        Ok(())
    } else {
        Err(Error::InvalidArgument(format!("render resolution {res} outside {MIN_RES}..={MAX_RES}")))
    }
}
