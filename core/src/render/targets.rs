//! GPU resources reused between calls: growable buffers, the colour layers and the read-back layout.

use crate::data::Image;

/// Colour format of the layers (linear, not sRGB: stored bytes are colour * shade * 255).
pub(crate) const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
/// Depth format.
pub(crate) const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// A buffer that is recreated (larger) when a request does not fit.
pub(crate) struct GrowBuffer {
    label: &'static str,
    usage: wgpu::BufferUsages,
    buffer: Option<wgpu::Buffer>,
}

impl GrowBuffer {
    /// An empty buffer slot.
    pub fn new(label: &'static str, usage: wgpu::BufferUsages) -> GrowBuffer {
        GrowBuffer { label, usage, buffer: None }
    }

    /// Make room for `size` bytes; returns true when the buffer was (re)created (contents lost).
    pub fn reserve(&mut self, device: &wgpu::Device, size: u64) -> bool {
        let size = size.max(256).next_multiple_of(wgpu::COPY_BUFFER_ALIGNMENT);
        if self.buffer.as_ref().is_some_and(|b| b.size() >= size) {
            return false;
        }
        let size = size.max(self.buffer.as_ref().map_or(0, |b| b.size() * 2)).next_power_of_two();
        self.buffer = Some(device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(self.label),
            size,
            usage: self.usage,
            mapped_at_creation: false,
        }));
        true
    }

    /// The buffer (call [`GrowBuffer::reserve`] first).
    pub fn get(&self) -> Option<&wgpu::Buffer> {
        self.buffer.as_ref()
    }
}

/// Where each view of a batch goes: the views are tiled row-major into `cols x rows` atlases of
/// `res x res` tiles, one atlas per layer of the colour array; the read-back holds the layers one
/// after the other, each `rows * res` rows of `bytes_per_row`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Layout {
    /// Tile (image) side, pixels.
    pub res: u32,
    /// Number of views.
    pub count: u32,
    /// Tiles per atlas row.
    pub cols: u32,
    /// Tile rows per atlas.
    pub rows: u32,
    /// Atlases (layers) used.
    pub layers: u32,
}

impl Layout {
    /// A near-square layout of `count` views, atlases at most `max_side` pixels wide and high.
    pub fn new(res: u32, count: u32, max_side: u32) -> Layout {
        let count = count.max(1);
        let max_tiles = (max_side / res).max(1);
        let cols = (count as f64).sqrt().ceil().clamp(1.0, max_tiles as f64) as u32;
        let rows = count.div_ceil(cols).min(max_tiles);
        Layout { res, count, cols, rows, layers: count.div_ceil(cols * rows) }
    }

    /// Atlas width and height, pixels.
    pub fn size(&self) -> (u32, u32) {
        (self.cols * self.res, self.rows * self.res)
    }

    /// The layer and the top-left pixel of view `i`'s tile.
    pub fn tile(&self, i: u32) -> (u32, u32, u32) {
        let per_layer = self.cols * self.rows;
        let k = i % per_layer;
        (i / per_layer, (k % self.cols) * self.res, (k / self.cols) * self.res)
    }

    /// Read-back row pitch, aligned to `COPY_BYTES_PER_ROW_ALIGNMENT` (256).
    pub fn bytes_per_row(&self) -> u32 {
        (self.size().0 * 4).next_multiple_of(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT)
    }

    /// Bytes of the read-back buffer that are written.
    pub fn readback_size(&self) -> u64 {
        self.bytes_per_row() as u64 * self.size().1 as u64 * self.layers as u64
    }

    /// Cut the mapped read-back bytes into one upright RGB image per view.
    pub fn extract(&self, bytes: &[u8]) -> Vec<Image> {
        let res = self.res as usize;
        let bpr = self.bytes_per_row() as usize;
        let layer_bytes = bpr * self.size().1 as usize;
        (0..self.count)
            .map(|i| {
                let (layer, x, y) = self.tile(i);
                let at = layer as usize * layer_bytes + y as usize * bpr + x as usize * 4;
                let mut data = vec![0u8; res * res * 3];
                for (r, dst) in data.chunks_exact_mut(res * 3).enumerate() {
                    let src = &bytes[at + r * bpr..at + r * bpr + res * 4];
                    for (d, s) in dst.chunks_exact_mut(3).zip(src.chunks_exact(4)) {
                        (d[0], d[1], d[2]) = (s[0], s[1], s[2]);
                    }
                }
                Image { width: self.res, height: self.res, data }
            })
            .collect()
    }
}

/// The colour atlases (layers of one array texture) and one shared depth buffer.
pub(crate) struct Targets {
    /// Atlas width and height, pixels.
    pub size: (u32, u32),
    /// The colour array texture.
    pub color: wgpu::Texture,
    /// One render view per layer.
    pub views: Vec<wgpu::TextureView>,
    /// The depth view (cleared at the start of every layer's pass).
    pub depth: wgpu::TextureView,
}

/// Most atlas sizes kept between calls.
const KEEP_TARGETS: usize = 4;

/// Render targets of the atlas sizes used recently (a single view does not clear a large atlas).
#[derive(Default)]
pub(crate) struct TargetCache {
    kept: Vec<Targets>,
}

impl TargetCache {
    /// Make the targets for `layout` current (created on first use, the least recently used dropped).
    pub fn prepare(&mut self, device: &wgpu::Device, layout: &Layout) {
        let size = layout.size();
        let found = self.kept.iter().position(|t| t.size == size && t.views.len() >= layout.layers as usize);
        let targets = match found {
            Some(k) => self.kept.remove(k),
            None => {
                self.kept.retain(|t| t.size != size);
                Targets::new(device, size, layout.layers)
            }
        };
        if self.kept.len() >= KEEP_TARGETS {
            self.kept.remove(0);
        }
        self.kept.push(targets);
    }

    /// The targets made current by [`TargetCache::prepare`].
    pub fn current(&self) -> Option<&Targets> {
        self.kept.last()
    }
}

impl Targets {
    fn new(device: &wgpu::Device, (w, h): (u32, u32), layers: u32) -> Targets {
        let depth = texture(device, (w, h), 1, DEPTH_FORMAT, "regen depth", wgpu::TextureUsages::RENDER_ATTACHMENT);
        // Powers of two >= 2: always a 2-D array (never a cube map on GL, which takes multiples of 6).
        let layers = layers.max(2).next_power_of_two();
        let usage = wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC;
        let color = texture(device, (w, h), layers, COLOR_FORMAT, "regen colour atlases", usage);
        let views = (0..layers)
            .map(|layer| {
                color.create_view(&wgpu::TextureViewDescriptor {
                    label: Some("regen colour atlas"),
                    dimension: Some(wgpu::TextureViewDimension::D2),
                    base_array_layer: layer,
                    array_layer_count: Some(1),
                    ..Default::default()
                })
            })
            .collect();
        Targets { size: (w, h), color, views, depth: depth.create_view(&Default::default()) }
    }
}

fn texture(
    device: &wgpu::Device,
    (width, height): (u32, u32),
    layers: u32,
    format: wgpu::TextureFormat,
    label: &str,
    usage: wgpu::TextureUsages,
) -> wgpu::Texture {
    device.create_texture(&wgpu::TextureDescriptor {
        label: Some(label),
        size: wgpu::Extent3d { width, height, depth_or_array_layers: layers },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage,
        view_formats: &[],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_are_near_square_and_split_into_layers() {
        let l = Layout::new(64, 64, 2048);
        assert_eq!((l.cols, l.rows, l.layers, l.size()), (8, 8, 1, (512, 512)));
        assert_eq!(l.tile(9), (0, 64, 64));
        let l = Layout::new(512, 20, 2048);
        assert_eq!((l.cols, l.rows, l.layers), (4, 4, 2));
        assert_eq!(l.tile(17), (1, 512, 0));
        let l = Layout::new(16, 1, 2048);
        assert_eq!((l.cols, l.rows, l.layers, l.size()), (1, 1, 1, (16, 16)));
        assert_eq!(Layout::new(32, 3, 2048).size(), (64, 64));
    }

    #[test]
    fn extract_drops_padding_and_alpha() {
        let l = Layout::new(16, 2, 2048);
        assert_eq!((l.cols, l.rows, l.layers), (2, 1, 1));
        assert_eq!(l.bytes_per_row(), 256);
        assert_eq!(l.readback_size(), 16 * 256);
        let mut bytes = vec![0u8; l.readback_size() as usize];
        // View 1 (right tile), row 2, pixel 3.
        let at = 2 * 256 + (16 + 3) * 4;
        bytes[at..at + 4].copy_from_slice(&[10, 20, 30, 255]);
        let images = l.extract(&bytes);
        assert_eq!(images.len(), 2);
        assert_eq!(images[1].pixel(3, 2), [10, 20, 30]);
        assert_eq!(images[0].pixel(3, 2), [0, 0, 0]);
        assert_eq!(images[1].data.len(), 16 * 16 * 3);
    }
}
