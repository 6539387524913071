//! Image augmentation for WAM training: a random shift (a random crop of the edge-padded image, as
//! DrQ / Diffusion Policy do) and colour jitter (brightness, contrast, saturation).
//!
//! The tokenizer is frozen and its latents are precomputed ([`super::SampleSet`]), so augmentation
//! happens in image space *before* encoding: each frame gets `copies` augmented variants, encoded
//! once; a mini-batch then picks, per sample, the clean frame or one of its variants. The variant's
//! draw ([`AugmentParams`]) is made once per episode and copy, so the current and the future frame of
//! a sample get the same shift and colour change: the input and the future-frame target are
//! augmented alike, and "nothing moved" stays the right answer for a still scene.

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::data::Image;

/// Augmentation settings (stored in the training run's config).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AugmentConfig {
    /// Augmented variants per frame (0 disables augmentation).
    pub copies: usize,
    /// Largest shift in pixels, each axis (the image is edge-padded by this much and cropped back).
    pub max_shift: u32,
    /// Brightness jitter: the image is scaled by a factor in `[1 - b, 1 + b]`.
    pub brightness: f32,
    /// Contrast jitter: deviations from the mean grey are scaled by a factor in `[1 - c, 1 + c]`.
    pub contrast: f32,
    /// Saturation jitter: deviations from each pixel's grey are scaled by a factor in `[1 - s, 1 + s]`.
    pub saturation: f32,
}

impl Default for AugmentConfig {
    fn default() -> Self {
        AugmentConfig { copies: 2, max_shift: 4, brightness: 0.15, contrast: 0.15, saturation: 0.15 }
    }
}

impl AugmentConfig {
    /// No augmentation.
    pub fn none() -> AugmentConfig {
        AugmentConfig { copies: 0, ..AugmentConfig::default() }
    }

    /// One augmented copy of `img`, drawn from `rng`.
    pub fn apply(&self, img: &Image, rng: &mut impl Rng) -> Image {
        self.draw(rng).apply(img)
    }

    /// One random draw of the augmentation (shift and colour factors), to apply to several images.
    pub fn draw(&self, rng: &mut impl Rng) -> AugmentParams {
        let s = self.max_shift as i64;
        let (dx, dy) = if s > 0 { (rng.random_range(-s..=s), rng.random_range(-s..=s)) } else { (0, 0) };
        let mut jitter = |r: f32| if r > 0.0 { 1.0 + rng.random_range(-r..=r) } else { 1.0 };
        let (brightness, contrast, saturation) =
            (jitter(self.brightness), jitter(self.contrast), jitter(self.saturation));
        AugmentParams { dx, dy, brightness, contrast, saturation }
    }
}

/// One draw of [`AugmentConfig`]: a shift and three colour factors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AugmentParams {
    /// Horizontal shift, pixels.
    pub dx: i64,
    /// Vertical shift, pixels.
    pub dy: i64,
    /// Brightness factor.
    pub brightness: f32,
    /// Contrast factor.
    pub contrast: f32,
    /// Saturation factor.
    pub saturation: f32,
}

impl AugmentParams {
    /// `img` shifted (edge-padded) and colour-jittered by this draw.
    pub fn apply(&self, img: &Image) -> Image {
        let (dx, dy) = (self.dx, self.dy);
        let (b, c, sat) = (self.brightness, self.contrast, self.saturation);
        let (w, h) = (img.width as i64, img.height as i64);
        let n = (w * h) as f32;
        let mean =
            if n > 0.0 { img.data.iter().map(|&v| f32::from(v)).sum::<f32>() / (3.0 * n) } else { 0.0 };
        let mut out = Image::new(img.width, img.height);
        for y in 0..h {
            let sy = (y + dy).clamp(0, h - 1);
            for x in 0..w {
                let sx = (x + dx).clamp(0, w - 1);
                let src = ((sy * w + sx) * 3) as usize;
                let px = [0, 1, 2].map(|k| f32::from(img.data[src + k]));
                let grey = (px[0] + px[1] + px[2]) / 3.0;
                let dst = ((y * w + x) * 3) as usize;
                for (o, &p) in out.data[dst..dst + 3].iter_mut().zip(&px) {
                    let v = grey + (p - grey) * sat;
                    let v = mean + (v - mean) * c;
                    *o = (v * b).round().clamp(0.0, 255.0) as u8;
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;

    fn gradient(res: u32) -> Image {
        let mut img = Image::new(res, res);
        for (i, px) in img.data.chunks_exact_mut(3).enumerate() {
            let (x, y) = (i as u32 % res, i as u32 / res);
            px.copy_from_slice(&[(x * 8) as u8, (y * 8) as u8, 128]);
        }
        img
    }

    #[test]
    fn identity_settings_change_nothing() {
        let img = gradient(16);
        let cfg = AugmentConfig { copies: 1, max_shift: 0, brightness: 0.0, contrast: 0.0, saturation: 0.0 };
        assert_eq!(cfg.apply(&img, &mut ChaCha8Rng::seed_from_u64(0)), img);
    }

    #[test]
    fn seeded_varied_and_shift_bounded() {
        let img = gradient(16);
        let cfg = AugmentConfig::default();
        let a = cfg.apply(&img, &mut ChaCha8Rng::seed_from_u64(1));
        assert_eq!(a, cfg.apply(&img, &mut ChaCha8Rng::seed_from_u64(1)));
        assert_ne!(a, cfg.apply(&img, &mut ChaCha8Rng::seed_from_u64(2)));
        assert_ne!(a, img);
        // A pure shift moves the red ramp (x * 8) by at most max_shift pixels.
        let shift = AugmentConfig { brightness: 0.0, contrast: 0.0, saturation: 0.0, ..cfg };
        for seed in 0..20 {
            let s = shift.apply(&img, &mut ChaCha8Rng::seed_from_u64(seed));
            let centre = ((8 * 16 + 8) * 3) as usize;
            let moved = (i32::from(s.data[centre]) - i32::from(img.data[centre])).abs() / 8;
            assert!(moved <= 4, "shifted {moved} px");
        }
    }
}
