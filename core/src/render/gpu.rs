//! The GPU engine: wgpu off-screen rendering of many views per submission, one read-back.

use std::sync::{Arc, Mutex};

use super::adapter;
use super::adapter::BackendChoice;
use super::batch::{Batch, Instance};
use super::mesh::{MeshLibrary, Vertex};
use super::oneshot;
use super::renderer::BACKGROUND;
use super::shade;
use super::targets::{COLOR_FORMAT, DEPTH_FORMAT, GrowBuffer, Layers, Layout};
use crate::data::Image;
use crate::error::{Error, Result};

/// Most views (texture layers) per submission (WebGL2 and WebGPU guarantee 256 layers).
const MAX_LAYERS: u32 = 256;
/// Most read-back bytes per submission (larger batches are split).
const MAX_READBACK: u64 = 128 << 20;

type ErrorSlot = Arc<Mutex<Option<String>>>;

/// The wgpu engine of a [`super::Renderer`].
///
/// Each view is drawn into its own layer of a colour texture array (so a view's pixels are the same
/// whether it is rendered alone or in a batch) with instanced unit meshes; all views of a call go in
/// one command submission and come back with one buffer copy and one mapping. GPU buffers and
/// textures are kept and grown between calls.
pub(crate) struct Gpu {
    device: wgpu::Device,
    queue: wgpu::Queue,
    info: String,
    backend: wgpu::Backend,
    max_layers: u32,
    pipeline: wgpu::RenderPipeline,
    /// Vertices and indices of `meshes` already on the GPU.
    uploaded: (usize, usize),
    vertices: GrowBuffer,
    indices: GrowBuffer,
    instances: GrowBuffer,
    readback: GrowBuffer,
    /// The read-back buffer may be mapped or mapping (a cancelled or failed `render`).
    readback_busy: bool,
    layers: Layers,
    errors: ErrorSlot,
    /// Keeps the WebGL context of the fallback adapter alive.
    #[cfg(target_arch = "wasm32")]
    _surface: Option<wgpu::Surface<'static>>,
}

impl Gpu {
    /// The engine on an adapter `choice` allows, for `res x res` images (`res` already checked).
    ///
    /// Picks any adapter, preferring hardware and falling back to a software one (lavapipe,
    /// llvmpipe); the `WGPU_BACKEND` environment variable can restrict the backends on native.
    pub async fn new(res: u32, choice: BackendChoice) -> Result<Gpu> {
        #[cfg(not(target_arch = "wasm32"))]
        let adapter = adapter::native_adapter(choice).await.map_err(no_adapter)?;
        #[cfg(target_arch = "wasm32")]
        let (adapter, surface) = adapter::web_adapter(choice).await;
        #[cfg(target_arch = "wasm32")]
        let adapter = adapter.map_err(no_adapter)?;
        Gpu::open(
            res,
            adapter,
            #[cfg(target_arch = "wasm32")]
            surface,
        )
        .await
    }

    /// The engine on `adapter` (with the WebGL surface that keeps its context alive, in wasm).
    pub async fn open(
        res: u32,
        adapter: wgpu::Adapter,
        #[cfg(target_arch = "wasm32")] surface: Option<wgpu::Surface<'static>>,
    ) -> Result<Gpu> {
        let info = adapter.get_info();
        let backend = info.backend;
        // Browsers may hide the adapter's name (WebGPU does): then only the backend is shown.
        let info = if info.name.is_empty() {
            format!("({})", info.backend)
        } else {
            format!("{} ({})", info.name, info.backend)
        };
        let limits = adapter.limits();
        if limits.max_texture_dimension_2d < res {
            let max = limits.max_texture_dimension_2d;
            return Err(Error::Render(format!("{info}: textures limited to {max} px")));
        }
        let max_layers = limits.max_texture_array_layers.clamp(1, MAX_LAYERS);
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("regen renderer"),
                required_features: wgpu::Features::empty(),
                required_limits: limits,
                experimental_features: wgpu::ExperimentalFeatures::disabled(),
                memory_hints: wgpu::MemoryHints::Performance,
                trace: wgpu::Trace::Off,
            })
            .await
            .map_err(|e| Error::Render(format!("{info}: cannot open device: {e}")))?;
        let errors = ErrorSlot::default();
        let slot = errors.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| record(&slot, e.to_string())));
        let slot = errors.clone();
        device.set_device_lost_callback(move |reason, msg| {
            record(&slot, format!("device lost ({reason:?}): {msg}"))
        });
        let pipeline = pipeline(&device);
        use wgpu::BufferUsages as U;
        Ok(Gpu {
            pipeline,
            info,
            backend,
            max_layers,
            uploaded: (0, 0),
            vertices: GrowBuffer::new("regen vertices", U::VERTEX | U::COPY_DST),
            indices: GrowBuffer::new("regen indices", U::INDEX | U::COPY_DST),
            instances: GrowBuffer::new("regen instances", U::VERTEX | U::COPY_DST),
            readback: GrowBuffer::new("regen read-back", U::MAP_READ | U::COPY_DST),
            readback_busy: false,
            layers: Layers::default(),
            errors,
            device,
            queue,
            #[cfg(target_arch = "wasm32")]
            _surface: surface,
        })
    }

    /// The adapter, e.g. `"llvmpipe (LLVM 15.0.7, 256 bits) (vulkan)"`.
    pub fn info(&self) -> &str {
        &self.info
    }

    /// The graphics backend, as wgpu names it.
    pub fn backend_name(&self) -> &'static str {
        self.backend.to_str()
    }

    /// Most views of `res` pixels drawn in one submission.
    pub fn max_batch(&self, res: u32) -> usize {
        let layout = Layout { res, count: 1 };
        let by_bytes = (MAX_READBACK / layout.readback_size()) as u32;
        self.max_layers.min(by_bytes).max(1) as usize
    }

    /// The first error the device reported since the last call, if any.
    pub fn check_errors(&self) -> Result<()> {
        let msg = self.errors.lock().unwrap_or_else(|p| p.into_inner()).take();
        msg.map_or(Ok(()), |m| Err(Error::Render(format!("{}: {m}", self.info))))
    }

    /// The mesh store dropped its hulls: only its unit meshes are still on the GPU.
    pub fn meshes_trimmed(&mut self, static_len: (usize, usize)) {
        self.uploaded = static_len;
    }

    /// Draw the `count` views of `batch` at `res` pixels in one submission and read them back.
    pub async fn render(
        &mut self,
        meshes: &MeshLibrary,
        batch: &Batch,
        res: u32,
        count: usize,
    ) -> Result<Vec<Image>> {
        self.check_errors()?;
        let layout = Layout { res, count: count as u32 };
        self.upload(meshes, batch);
        self.layers.reserve(&self.device, res, layout.count);
        if std::mem::take(&mut self.readback_busy) {
            if let Some(b) = self.readback.get() {
                b.unmap();
            }
        }
        self.readback.reserve(&self.device, layout.readback_size());
        let missing = || Error::Render("internal: GPU resource not allocated".into());
        let readback = self.readback.get().ok_or_else(missing)?;
        let color = self.layers.color.as_ref().ok_or_else(missing)?;

        let mut encoder = self.device.create_command_encoder(&Default::default());
        for i in 0..count {
            self.encode_view(&mut encoder, meshes, batch, i)?;
        }
        encoder.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture: color,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: readback,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(layout.bytes_per_row()),
                    rows_per_image: Some(res),
                },
            },
            wgpu::Extent3d { width: res, height: res, depth_or_array_layers: layout.count },
        );
        let submission = self.queue.submit([encoder.finish()]);

        let size = layout.readback_size();
        let (tx, rx) = oneshot::channel();
        readback.map_async(wgpu::MapMode::Read, ..size, move |r| tx.send(r));
        self.readback_busy = true;
        // Native: blocks until the copy is done and runs the callback. WebGPU: no effect (the
        // browser calls back). WebGL: fences auto-finish, so this runs the callback.
        self.device
            .poll(wgpu::PollType::Wait { submission_index: Some(submission), timeout: None })
            .map_err(|e| Error::Render(format!("waiting for the GPU: {e}")))?;
        let mapped = rx.await.ok_or_else(|| Error::Render("read-back callback dropped".into()))?;
        mapped.map_err(|e| Error::Render(format!("mapping the read-back buffer: {e}")))?;
        let images = readback
            .get_mapped_range(..size)
            .map(|bytes| layout.extract(&bytes))
            .map_err(|e| Error::Render(format!("reading the read-back buffer: {e}")));
        readback.unmap();
        self.readback_busy = false;
        self.check_errors()?;
        images
    }

    /// Upload new meshes (growing the buffers) and this batch's instances.
    fn upload(&mut self, m: &MeshLibrary, batch: &Batch) {
        let vsize = std::mem::size_of::<Vertex>();
        if self.vertices.reserve(&self.device, (m.vertices.len() * vsize) as u64) {
            self.uploaded.0 = 0;
        }
        if self.indices.reserve(&self.device, (m.indices.len() * 4) as u64) {
            self.uploaded.1 = 0;
        }
        let (v0, i0) = self.uploaded;
        if let Some(b) = self.vertices.get().filter(|_| v0 < m.vertices.len()) {
            let bytes = bytemuck::cast_slice(&m.vertices[v0..]);
            self.queue.write_buffer(b, (v0 * vsize) as u64, bytes);
        }
        if let Some(b) = self.indices.get().filter(|_| i0 < m.indices.len()) {
            self.queue.write_buffer(b, (i0 * 4) as u64, bytemuck::cast_slice(&m.indices[i0..]));
        }
        self.uploaded = (m.vertices.len(), m.indices.len());
        let inst: &[u8] = bytemuck::cast_slice(&batch.instances);
        self.instances.reserve(&self.device, inst.len() as u64);
        if let Some(b) = self.instances.get().filter(|_| !inst.is_empty()) {
            self.queue.write_buffer(b, 0, inst);
        }
    }

    /// One render pass drawing view `i` into colour layer `i`.
    fn encode_view(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        meshes: &MeshLibrary,
        batch: &Batch,
        i: usize,
    ) -> Result<()> {
        let missing = || Error::Render("internal: render target not allocated".into());
        let color = self.layers.views.get(i).ok_or_else(missing)?;
        let depth = self.layers.depth.as_ref().ok_or_else(missing)?;
        let [r, g, b] = BACKGROUND;
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("regen view"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: color,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color { r, g, b, a: 1.0 }),
                    store: wgpu::StoreOp::Store,
                },
            })],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: depth,
                depth_ops: Some(wgpu::Operations {
                    load: wgpu::LoadOp::Clear(1.0),
                    store: wgpu::StoreOp::Discard,
                }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        let draws = &batch.draws[batch.view_draws[i].clone()];
        if draws.is_empty() {
            return Ok(());
        }
        let (Some(vb), Some(ib), Some(inst)) =
            (self.vertices.get(), self.indices.get(), self.instances.get())
        else {
            return Err(Error::Render("internal: mesh buffers not allocated".into()));
        };
        pass.set_pipeline(&self.pipeline);
        pass.set_vertex_buffer(0, vb.slice(..));
        pass.set_vertex_buffer(1, inst.slice(..));
        pass.set_index_buffer(ib.slice(..), wgpu::IndexFormat::Uint32);
        for d in draws {
            let m = meshes.ranges[d.mesh];
            let indices = m.first_index..m.first_index + m.index_count;
            pass.draw_indexed(indices, 0, d.instances.clone());
        }
        Ok(())
    }
}

fn no_adapter(e: String) -> Error {
    Error::Render(format!("no graphics adapter (install Mesa lavapipe or llvmpipe?): {e}"))
}

fn record(slot: &ErrorSlot, msg: String) {
    let mut s = slot.lock().unwrap_or_else(|p| p.into_inner());
    s.get_or_insert(msg);
}

/// The instanced, depth-tested, back-face-culled pipeline (no bind groups: all data is per instance).
fn pipeline(device: &wgpu::Device) -> wgpu::RenderPipeline {
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("regen shader"),
        source: wgpu::ShaderSource::Wgsl(shade::wgsl_source().into()),
    });
    let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some("regen layout"),
        bind_group_layouts: &[],
        immediate_size: 0,
    });
    let vertex_attrs = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3];
    let instance_attrs = wgpu::vertex_attr_array![
        2 => Float32x4, 3 => Float32x4, 4 => Float32x4, 5 => Float32x4,
        6 => Float32x4, 7 => Float32x4, 8 => Float32x4
    ];
    let buffers = [
        Some(wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<Vertex>() as u64,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &vertex_attrs,
        }),
        Some(wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<Instance>() as u64,
            step_mode: wgpu::VertexStepMode::Instance,
            attributes: &instance_attrs,
        }),
    ];
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some("regen pipeline"),
        layout: Some(&layout),
        vertex: wgpu::VertexState {
            module: &module,
            entry_point: Some("vs_main"),
            compilation_options: Default::default(),
            buffers: &buffers,
        },
        primitive: wgpu::PrimitiveState {
            topology: wgpu::PrimitiveTopology::TriangleList,
            front_face: wgpu::FrontFace::Ccw,
            cull_mode: Some(wgpu::Face::Back),
            ..Default::default()
        },
        depth_stencil: Some(wgpu::DepthStencilState {
            format: DEPTH_FORMAT,
            depth_write_enabled: Some(true),
            depth_compare: Some(wgpu::CompareFunction::Less),
            stencil: Default::default(),
            bias: Default::default(),
        }),
        multisample: Default::default(),
        fragment: Some(wgpu::FragmentState {
            module: &module,
            entry_point: Some("fs_main"),
            compilation_options: Default::default(),
            targets: &[Some(COLOR_FORMAT.into())],
        }),
        multiview_mask: None,
        cache: None,
    })
}
