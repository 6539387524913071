//! PNG encoding of RGB8 images (the `png` crate).

use std::path::Path;

use anyhow::Context;
use regen_core::data::Image;

use crate::files::AtomicFile;

/// Encodes `img` as an 8-bit RGB PNG.
pub fn encode_png(img: &Image, out: impl std::io::Write) -> anyhow::Result<()> {
    anyhow::ensure!(
        img.data.len() == (img.width * img.height * 3) as usize,
        "image buffer of {} bytes does not match {}x{} RGB",
        img.data.len(),
        img.width,
        img.height
    );
    let mut enc = png::Encoder::new(out, img.width, img.height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().context("PNG header")?;
    writer.write_image_data(&img.data).context("PNG data")?;
    writer.finish().context("PNG end")?;
    Ok(())
}

/// Writes `img` to `path` as a PNG, atomically.
pub fn write_png(path: &Path, img: &Image) -> anyhow::Result<()> {
    let mut file = AtomicFile::create(path)?;
    encode_png(img, file.writer()).with_context(|| format!("cannot encode {}", path.display()))?;
    file.commit()
}
