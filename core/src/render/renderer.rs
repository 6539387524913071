//! The off-screen wgpu renderer: many views per submission, one read-back.

use std::sync::{Arc, Mutex};

use super::adapter;
use super::batch::{Batch, Instance};
use super::mesh::{MeshLibrary, Vertex};
use super::oneshot;
use super::scene::View;
use super::targets::{COLOR_FORMAT, DEPTH_FORMAT, GrowBuffer, Layout, TargetCache};
use crate::data::Image;
use crate::error::{Error, Result};

/// Background colour (linear RGB): a light grey-blue.
pub const BACKGROUND: [f64; 3] = [0.70, 0.75, 0.82];
/// Smallest supported image side.
pub const MIN_RES: u32 = 16;
/// Largest supported image side.
pub const MAX_RES: u32 = 512;
/// Most views per submission.
const MAX_VIEWS: u32 = 256;
/// Largest atlas side (WebGL2 and WebGPU guarantee 2048).
const MAX_ATLAS: u32 = 2048;
/// Most read-back bytes per submission (larger batches are split).
const MAX_READBACK: u64 = 128 << 20;

type ErrorSlot = Arc<Mutex<Option<String>>>;

/// An off-screen renderer of square RGB images.
///
/// Each view is drawn into its own layer of a colour texture array (so a view's pixels are the same
/// whether it is rendered alone or in a batch) with instanced unit meshes; all views of a call go in
/// one command submission and come back with one buffer copy and one mapping. GPU buffers and
/// textures are kept and grown between calls.
pub struct Renderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    info: String,
    res: u32,
    max_layers: u32,
    max_atlas: u32,
    pipeline: wgpu::RenderPipeline,
    meshes: MeshLibrary,
    batch: Batch,
    /// Vertices and indices of `meshes` already on the GPU.
    uploaded: (usize, usize),
    vertices: GrowBuffer,
    indices: GrowBuffer,
    instances: GrowBuffer,
    readback: GrowBuffer,
    /// The read-back buffer may be mapped or mapping (a cancelled or failed `render`).
    readback_busy: bool,
    targets: TargetCache,
    errors: ErrorSlot,
    /// Keeps the WebGL context of the fallback adapter alive.
    #[cfg(target_arch = "wasm32")]
    _surface: Option<wgpu::Surface<'static>>,
}

impl Renderer {
    /// A renderer of `res x res` images (`res` in 16..=512, else [`Error::InvalidArgument`]).
    ///
    /// Picks any adapter, preferring hardware and falling back to a software one (lavapipe,
    /// llvmpipe); the `WGPU_BACKEND` environment variable can restrict the backends on native.
    pub async fn new(res: u32) -> Result<Renderer> {
        if !(MIN_RES..=MAX_RES).contains(&res) {
            return Err(Error::InvalidArgument(format!(
                "render resolution {res} outside {MIN_RES}..={MAX_RES}"
            )));
        }
        #[cfg(not(target_arch = "wasm32"))]
        let adapter = adapter::native_adapter().await;
        #[cfg(target_arch = "wasm32")]
        let (adapter, surface) = adapter::web_adapter().await;
        let adapter = adapter.map_err(|e| {
            Error::Render(format!("no graphics adapter (install Mesa lavapipe or llvmpipe?): {e}"))
        })?;
        let info = adapter.get_info();
        let info = format!("{} ({})", info.name, info.backend);
        let limits = adapter.limits();
        if limits.max_texture_dimension_2d < res {
            let max = limits.max_texture_dimension_2d;
            return Err(Error::Render(format!("{info}: textures limited to {max} px")));
        }
        let max_layers = limits.max_texture_array_layers.max(1);
        let max_atlas = limits.max_texture_dimension_2d.min(MAX_ATLAS);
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
        Ok(Renderer {
            pipeline,
            info,
            res,
            max_layers,
            max_atlas,
            meshes: MeshLibrary::new(),
            batch: Batch::default(),
            uploaded: (0, 0),
            vertices: GrowBuffer::new("regen vertices", U::VERTEX | U::COPY_DST),
            indices: GrowBuffer::new("regen indices", U::INDEX | U::COPY_DST),
            instances: GrowBuffer::new("regen instances", U::VERTEX | U::COPY_DST),
            readback: GrowBuffer::new("regen read-back", U::MAP_READ | U::COPY_DST),
            readback_busy: false,
            targets: TargetCache::default(),
            errors,
            device,
            queue,
            #[cfg(target_arch = "wasm32")]
            _surface: surface,
        })
    }

    /// The image side, pixels.
    pub fn res(&self) -> u32 {
        self.res
    }

    /// The adapter in use, e.g. `"llvmpipe (LLVM 15.0.7, 256 bits) (vulkan)"`.
    pub fn adapter_info(&self) -> String {
        self.info.clone()
    }

    /// Most views drawn in one submission (longer slices are split into several).
    pub fn max_batch(&self) -> usize {
        let mut n = MAX_VIEWS;
        while n > 1 && !self.fits(&self.layout(n)) {
            n -= n / 16 + 1;
        }
        n as usize
    }

    fn layout(&self, count: u32) -> Layout {
        Layout::new(self.res, count, self.max_atlas)
    }

    fn fits(&self, layout: &Layout) -> bool {
        layout.layers <= self.max_layers && layout.readback_size() <= MAX_READBACK
    }

    /// Render every view, returning one upright (top row first) `res x res` image per view.
    ///
    /// Up to [`Renderer::max_batch`] views go into one command submission with one read-back.
    pub async fn render(&mut self, views: &[View<'_>]) -> Result<Vec<Image>> {
        self.check_errors()?;
        let mut out = Vec::with_capacity(views.len());
        for chunk in views.chunks(self.max_batch()) {
            out.extend(self.render_batch(chunk).await?);
        }
        Ok(out)
    }

    /// [`Renderer::render`], blocking the calling thread until the images are back.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn render_blocking(&mut self, views: &[View<'_>]) -> Result<Vec<Image>> {
        pollster::block_on(self.render(views))
    }

    fn check_errors(&self) -> Result<()> {
        let msg = self.errors.lock().unwrap_or_else(|p| p.into_inner()).take();
        msg.map_or(Ok(()), |m| Err(Error::Render(format!("{}: {m}", self.info))))
    }

    async fn render_batch(&mut self, views: &[View<'_>]) -> Result<Vec<Image>> {
        let layout = self.layout(views.len() as u32);
        if self.meshes.trim() {
            self.uploaded = self.meshes.static_len();
        }
        let t0 = std::time::Instant::now();
        self.batch.build(&mut self.meshes, views, self.res);
        let t1 = std::time::Instant::now();
        self.upload();
        self.targets.prepare(&self.device, &layout);
        if std::mem::take(&mut self.readback_busy) {
            if let Some(b) = self.readback.get() {
                b.unmap();
            }
        }
        self.readback.reserve(&self.device, layout.readback_size());
        let missing = || Error::Render("internal: GPU resource not allocated".into());
        let readback = self.readback.get().ok_or_else(missing)?;
        let targets = self.targets.current().ok_or_else(missing)?;

        let mut encoder = self.device.create_command_encoder(&Default::default());
        for layer in 0..layout.layers {
            self.encode_layer(&mut encoder, targets, &layout, layer)?;
        }
        let (width, height) = layout.size();
        encoder.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture: &targets.color,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: readback,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(layout.bytes_per_row()),
                    rows_per_image: Some(height),
                },
            },
            wgpu::Extent3d { width, height, depth_or_array_layers: layout.layers },
        );
        let t2 = std::time::Instant::now();
        let submission = self.queue.submit([encoder.finish()]);
        let t3 = std::time::Instant::now();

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
        let t4 = std::time::Instant::now();
        let images = readback
            .get_mapped_range(..size)
            .map(|bytes| layout.extract(&bytes))
            .map_err(|e| Error::Render(format!("reading the read-back buffer: {e}")));
        readback.unmap();
        let t5 = std::time::Instant::now();
        prof([t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4]);
        self.readback_busy = false;
        self.check_errors()?;
        images
    }

    /// Upload new meshes (growing the buffers) and this batch's instances.
    fn upload(&mut self) {
        let m = &self.meshes;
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
        let inst: &[u8] = bytemuck::cast_slice(&self.batch.instances);
        self.instances.reserve(&self.device, inst.len() as u64);
        if let Some(b) = self.instances.get().filter(|_| !inst.is_empty()) {
            self.queue.write_buffer(b, 0, inst);
        }
    }

    /// One render pass drawing the views of atlas `layer`, each in its tile's viewport.
    fn encode_layer(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        targets: &super::targets::Targets,
        layout: &Layout,
        layer: u32,
    ) -> Result<()> {
        let missing = || Error::Render("internal: render target not allocated".into());
        let color = targets.views.get(layer as usize).ok_or_else(missing)?;
        let [r, g, b] = BACKGROUND;
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("regen atlas"),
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
                view: &targets.depth,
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
        let (Some(vb), Some(ib), Some(inst)) =
            (self.vertices.get(), self.indices.get(), self.instances.get())
        else {
            return Err(Error::Render("internal: mesh buffers not allocated".into()));
        };
        pass.set_pipeline(&self.pipeline);
        pass.set_vertex_buffer(0, vb.slice(..));
        pass.set_vertex_buffer(1, inst.slice(..));
        pass.set_index_buffer(ib.slice(..), wgpu::IndexFormat::Uint32);
        let per_layer = layout.cols * layout.rows;
        let first = layer * per_layer;
        for i in first..(first + per_layer).min(layout.count) {
            let draws = &self.batch.draws[self.batch.view_draws[i as usize].clone()];
            if draws.is_empty() {
                continue;
            }
            let (_, x, y) = layout.tile(i);
            let res = layout.res;
            pass.set_viewport(x as f32, y as f32, res as f32, res as f32, 0.0, 1.0);
            pass.set_scissor_rect(x, y, res, res);
            let split = std::env::var_os("REGEN_SPLIT").is_some();
            for d in draws {
                let m = self.meshes.ranges[d.mesh];
                let indices = m.first_index..m.first_index + m.index_count;
                if split {
                    for k in d.instances.clone() {
                        pass.draw_indexed(indices.clone(), m.base_vertex, k..k + 1);
                    }
                } else {
                    pass.draw_indexed(indices, m.base_vertex, d.instances.clone());
                }
            }
        }
        Ok(())
    }
}

fn record(slot: &ErrorSlot, msg: String) {
    let mut s = slot.lock().unwrap_or_else(|p| p.into_inner());
    s.get_or_insert(msg);
}

/// The instanced, depth-tested, back-face-culled pipeline (no bind groups: all data is per instance).
fn pipeline(device: &wgpu::Device) -> wgpu::RenderPipeline {
    let module = device.create_shader_module(wgpu::include_wgsl!("shader.wgsl"));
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

static PROF: Mutex<([f64; 5], u32)> = Mutex::new(([0.0; 5], 0));
fn prof(d: [std::time::Duration; 5]) {
    if std::env::var_os("REGEN_PROF").is_none() {
        return;
    }
    let mut p = PROF.lock().unwrap();
    for k in 0..5 {
        p.0[k] += d[k].as_secs_f64();
    }
    p.1 += 1;
    if p.1 == 50 {
        let ms = p.0.map(|x| x * 1e3 / 50.0);
        eprintln!("PROF ms/call build {:.2} upload+encode {:.2} submit {:.2} wait {:.2} extract {:.2}", ms[0], ms[1], ms[2], ms[3], ms[4]);
        *p = ([0.0; 5], 0);
    }
}
