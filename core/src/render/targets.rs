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

/// Where each view of a batch goes: view `i` is layer `i` of the colour array, and its rows follow
/// view `i - 1`'s in the read-back buffer.
///
/// Every view is drawn at the origin of its own `res x res` layer, so a view's pixels do not depend
/// on the rest of the batch (a tiled atlas would shift vertices by the tile offset and round them
/// differently at the edges).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Layout {
    /// Image side, pixels.
    pub res: u32,
    /// Number of views.
    pub count: u32,
}

impl Layout {
    /// Read-back row pitch, aligned to `COPY_BYTES_PER_ROW_ALIGNMENT` (256).
    pub fn bytes_per_row(&self) -> u32 {
        (self.res * 4).next_multiple_of(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT)
    }

    /// Bytes of the read-back buffer that are written.
    pub fn readback_size(&self) -> u64 {
        self.bytes_per_row() as u64 * self.res as u64 * self.count as u64
    }

    /// Cut the mapped read-back bytes into one upright RGB image per view.
    pub fn extract(&self, bytes: &[u8]) -> Vec<Image> {
        let res = self.res as usize;
        let bpr = self.bytes_per_row() as usize;
        bytes
            .chunks_exact(bpr * res)
            .take(self.count as usize)
            .map(|layer| {
                let mut data = vec![0u8; res * res * 3];
                for (dst, src) in data.chunks_exact_mut(res * 3).zip(layer.chunks_exact(bpr)) {
                    for (d, s) in dst.chunks_exact_mut(3).zip(src.chunks_exact(4)) {
                        (d[0], d[1], d[2]) = (s[0], s[1], s[2]);
                    }
                }
                Image { width: self.res, height: self.res, data }
            })
            .collect()
    }
}

/// The colour layers (one per view) and one shared depth buffer, all `res x res`.
#[derive(Default)]
pub(crate) struct Layers {
    /// The colour array texture.
    pub color: Option<wgpu::Texture>,
    /// One render view per layer.
    pub views: Vec<wgpu::TextureView>,
    /// The depth view (cleared at the start of every layer's pass).
    pub depth: Option<wgpu::TextureView>,
}

impl Layers {
    /// Make sure there are at least `count` layers of `res x res` pixels.
    pub fn reserve(&mut self, device: &wgpu::Device, res: u32, count: u32) {
        if self.depth.is_none() {
            let usage = wgpu::TextureUsages::RENDER_ATTACHMENT;
            let depth = texture(device, res, 1, DEPTH_FORMAT, "regen depth", usage);
            self.depth = Some(depth.create_view(&Default::default()));
        }
        if self.views.len() >= count as usize {
            return;
        }
        // Powers of two >= 2: always a 2-D array (never a cube map on GL, which takes multiples of 6).
        let layers = count.max(2).next_power_of_two();
        let usage = wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC;
        let color = texture(device, res, layers, COLOR_FORMAT, "regen colour layers", usage);
        self.views = (0..layers)
            .map(|layer| {
                color.create_view(&wgpu::TextureViewDescriptor {
                    label: Some("regen colour layer"),
                    dimension: Some(wgpu::TextureViewDimension::D2),
                    base_array_layer: layer,
                    array_layer_count: Some(1),
                    ..Default::default()
                })
            })
            .collect();
        self.color = Some(color);
    }
}

fn texture(
    device: &wgpu::Device,
    res: u32,
    layers: u32,
    format: wgpu::TextureFormat,
    label: &str,
    usage: wgpu::TextureUsages,
) -> wgpu::Texture {
    device.create_texture(&wgpu::TextureDescriptor {
        label: Some(label),
        size: wgpu::Extent3d { width: res, height: res, depth_or_array_layers: layers },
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
    fn extract_drops_padding_and_alpha() {
        let l = Layout { res: 16, count: 2 };
        assert_eq!(l.bytes_per_row(), 256);
        assert_eq!(l.readback_size(), 2 * 16 * 256);
        let mut bytes = vec![0u8; l.readback_size() as usize];
        // Layer 1, row 2, pixel 3.
        let at = 16 * 256 + 2 * 256 + 3 * 4;
        bytes[at..at + 4].copy_from_slice(&[10, 20, 30, 255]);
        let images = l.extract(&bytes);
        assert_eq!(images.len(), 2);
        assert_eq!(images[1].pixel(3, 2), [10, 20, 30]);
        assert_eq!(images[0].pixel(3, 2), [0, 0, 0]);
        assert_eq!(images[1].data.len(), 16 * 16 * 3);
    }
}
