//! The frozen image tokenizer: a small convolutional autoencoder that maps a `R x R` RGB image to a
//! `C x R/f x R/f` grid of bounded (tanh) latents and back.
//!
//! It is trained once on random renders of every suite's scenes ([`super::scenes`]: random layouts
//! and arm poses, never task demonstrations) and then frozen; the WAM's transformer works on its
//! latents. Encoder: a pixel unshuffle by `patch` (space to depth: no work at full resolution),
//! a 3x3 conv, then per 2x stage a stride-2 3x3 conv, with `blocks` residual 3x3 convs per
//! resolution, all SiLU, and a 3x3 conv to the latents. Decoder: the mirror, upsampling by sub-pixel
//! convolution ([`super::ops::pixel_shuffle`], whose backward is a plain permute, unlike candle's
//! grouped-conv upsample gradient), sigmoid output. Loss: MSE plus an optional L1 term. Every layer
//! runs at `R/patch` resolution or below, which keeps candle's CPU convolutions (and their
//! expensive backward passes) on few, wide matrices.

use candle_core::{DType, Device, Tensor};
use candle_nn::{AdamW, Conv2d, Conv2dConfig, Module, Optimizer, ParamsAdamW, VarBuilder, VarMap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::fused;
use super::ops::{mse, pixel_shuffle, pixel_unshuffle, seeded_var_builder};
use crate::data::{Image, mean_psnr};
use crate::error::{Error, Result};

/// Hyper-parameters of the [`ImageTokenizer`] (stored in checkpoints).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TokenizerConfig {
    /// Image side in pixels.
    pub res: usize,
    /// Latent channels C.
    pub latent_channels: usize,
    /// Channels at patch resolution (doubling per 2x stage, at most 4x).
    pub hidden: usize,
    /// Spatial downsampling factor f: latents are `R/f x R/f`.
    pub downsample: usize,
    /// Pixel-unshuffle factor p applied to the image first (f/p must be a power of two: the number
    /// of stride-2 stages after it).
    pub patch: usize,
    /// Residual 3x3 conv layers per resolution, in the encoder and the decoder.
    pub blocks: usize,
    /// Weight of the L1 term added to the MSE loss.
    pub l1_weight: f32,
}

impl Default for TokenizerConfig {
    fn default() -> Self {
        TokenizerConfig::small()
    }
}

impl TokenizerConfig {
    /// Tests: 32x32 images to 8x8x8 latents, trains in seconds.
    pub fn tiny() -> TokenizerConfig {
        TokenizerConfig {
            res: 32,
            latent_channels: 8,
            hidden: 8,
            downsample: 4,
            patch: 2,
            blocks: 0,
            l1_weight: 0.0,
        }
    }

    /// Default (CPU): 64x64 images to 8x8x16 latents.
    pub fn small() -> TokenizerConfig {
        TokenizerConfig {
            res: 64,
            latent_channels: 16,
            hidden: 32,
            downsample: 8,
            patch: 4,
            blocks: 0,
            l1_weight: 0.0,
        }
    }

    /// Number of stride-2 stages after the pixel unshuffle.
    pub fn stages(&self) -> usize {
        (self.downsample / self.patch.max(1)).trailing_zeros() as usize
    }

    /// Side of the latent grid.
    pub fn latent_res(&self) -> usize {
        self.res / self.downsample.max(1)
    }

    /// Channels at stage `s` (0 = patch resolution).
    fn channels(&self, s: usize) -> usize {
        self.hidden << s.min(2)
    }

    /// Floating-point operations (2 per multiply-add) of the convolutions that encode one image and
    /// that decode one latent grid: `(encode, decode)`.
    pub fn flops(&self) -> (f64, f64) {
        let conv = |cin: usize, cout: usize, side: usize| 2.0 * 9.0 * (cin * cout * side * side) as f64;
        let (n, p2, top) = (self.stages(), 3 * self.patch * self.patch, self.res / self.patch.max(1));
        let side = |s: usize| top >> s;
        let blocks = |s: usize| self.blocks as f64 * conv(self.channels(s), self.channels(s), side(s));
        let mut enc = conv(p2, self.channels(0), top) + blocks(0);
        let mut dec = conv(self.latent_channels, self.channels(n), side(n)) + blocks(0);
        for s in 1..=n {
            enc += conv(self.channels(s - 1), self.channels(s), side(s)) + blocks(s);
            dec += conv(self.channels(s), 4 * self.channels(s - 1), side(s)) + blocks(s);
        }
        enc += conv(self.channels(n), self.latent_channels, side(n));
        dec += conv(self.channels(0), p2, top);
        (enc, dec)
    }

    /// Checks the configuration; [`Error::InvalidArgument`] when it cannot build a tokenizer.
    pub fn validate(&self) -> Result<()> {
        let ok = self.patch >= 1
            && self.downsample >= self.patch
            && self.downsample.is_multiple_of(self.patch)
            && (self.downsample / self.patch).is_power_of_two()
            && self.res.is_multiple_of(self.downsample)
            && self.latent_channels > 0
            && self.hidden > 0;
        if ok { Ok(()) } else { Err(Error::InvalidArgument(format!("bad tokenizer config {self:?}"))) }
    }
}

/// The convolutional autoencoder (see the module documentation).
#[derive(Clone, Debug)]
pub struct ImageTokenizer {
    cfg: TokenizerConfig,
    /// Encoder: input conv, stride-2 convs (stages 1..), output conv.
    enc: Vec<Conv2d>,
    /// Decoder: input conv, upsampling convs (stages 1..), output conv.
    dec: Vec<Conv2d>,
    /// Residual convs per stage (0..=stages), encoder then decoder.
    enc_blocks: Vec<Vec<Conv2d>>,
    dec_blocks: Vec<Vec<Conv2d>>,
    /// Whether untracked CPU convolutions run the fused kernel ([`fused::conv3x3`]).
    fused: bool,
}

fn conv3(c_in: usize, c_out: usize, stride: usize, vb: VarBuilder) -> Result<Conv2d> {
    let cfg = Conv2dConfig { padding: 1, stride, ..Default::default() };
    Ok(candle_nn::conv2d(c_in, c_out, 3, cfg, vb)?)
}

/// `c` applied to `x`: the fused kernel where it applies ([`fused::conv3x3`]), candle's otherwise.
fn conv(c: &Conv2d, x: &Tensor, fused: bool) -> Result<Tensor> {
    match c.bias() {
        Some(b) if fused => fused::conv3x3(x, c.weight(), b, c.config().stride),
        _ => Ok(c.forward(x)?),
    }
}

fn residual(x: Tensor, convs: &[Conv2d], fused: bool) -> Result<Tensor> {
    convs.iter().try_fold(x, |x, c| Ok((&x + conv(c, &x, fused)?.silu()?)?))
}

fn detach(c: &Conv2d) -> Conv2d {
    Conv2d::new(c.weight().detach(), c.bias().map(Tensor::detach), *c.config())
}

fn detach_all(v: &[Conv2d]) -> Vec<Conv2d> {
    v.iter().map(detach).collect()
}

impl ImageTokenizer {
    /// Builds the tokenizer's parameters under `vb` (new variables or a checkpoint's).
    pub fn new(cfg: TokenizerConfig, vb: VarBuilder) -> Result<ImageTokenizer> {
        cfg.validate()?;
        let (n, p2) = (cfg.stages(), 3 * cfg.patch * cfg.patch);
        let (ve, vd) = (vb.pp("enc"), vb.pp("dec"));
        let mut enc = vec![conv3(p2, cfg.channels(0), 1, ve.pp("in"))?];
        let mut dec = vec![conv3(cfg.latent_channels, cfg.channels(n), 1, vd.pp("in"))?];
        for s in 1..=n {
            enc.push(conv3(cfg.channels(s - 1), cfg.channels(s), 2, ve.pp(format!("down{s}")))?);
            dec.push(conv3(cfg.channels(s), 4 * cfg.channels(s - 1), 1, vd.pp(format!("up{s}")))?);
        }
        enc.push(conv3(cfg.channels(n), cfg.latent_channels, 1, ve.pp("out"))?);
        dec.push(conv3(cfg.channels(0), p2, 1, vd.pp("out"))?);
        let blocks = |vb: &VarBuilder| -> Result<Vec<Vec<Conv2d>>> {
            (0..=n)
                .map(|s| {
                    let c = cfg.channels(s);
                    (0..cfg.blocks).map(|b| conv3(c, c, 1, vb.pp(format!("block{s}_{b}")))).collect()
                })
                .collect()
        };
        let (enc_blocks, dec_blocks) = (blocks(&ve)?, blocks(&vd)?);
        Ok(ImageTokenizer { cfg, enc, dec, enc_blocks, dec_blocks, fused: true })
    }

    /// A copy whose weights are detached from every variable: gradients flow through it to its
    /// inputs but never into the tokenizer (use it inside the WAM, where the tokenizer is frozen).
    pub fn frozen(&self) -> ImageTokenizer {
        ImageTokenizer {
            cfg: self.cfg.clone(),
            enc: detach_all(&self.enc),
            dec: detach_all(&self.dec),
            enc_blocks: self.enc_blocks.iter().map(|b| detach_all(b)).collect(),
            dec_blocks: self.dec_blocks.iter().map(|b| detach_all(b)).collect(),
            fused: self.fused,
        }
    }

    /// Picks the fused convolution kernel (the default) or candle's own (same function): the
    /// switch the tests compare them with.
    pub fn set_fused(&mut self, fused: bool) {
        self.fused = fused;
    }

    /// Its configuration.
    pub fn config(&self) -> &TokenizerConfig {
        &self.cfg
    }

    /// `[B, 3, R, R]` images in [0, 1] to `[B, C, R/f, R/f]` latents in (-1, 1).
    pub fn encode(&self, images: &Tensor) -> Result<Tensor> {
        let (_, c, h, w) = images.dims4()?;
        if c != 3 || h != self.cfg.res || w != self.cfg.res {
            let r = self.cfg.res;
            return Err(Error::Model(format!("tokenizer expects [B, 3, {r}, {r}], got {:?}", images.dims())));
        }
        let x = images.affine(2.0, -1.0)?;
        let x = if self.cfg.patch > 1 { pixel_unshuffle(&x, self.cfg.patch)? } else { x };
        let n = self.cfg.stages();
        let f = self.fused;
        let mut x = residual(conv(&self.enc[0], &x, f)?.silu()?, &self.enc_blocks[0], f)?;
        for s in 1..=n {
            x = residual(conv(&self.enc[s], &x, f)?.silu()?, &self.enc_blocks[s], f)?;
        }
        Ok(conv(&self.enc[n + 1], &x, f)?.tanh()?)
    }

    /// `[B, C, R/f, R/f]` latents to `[B, 3, R, R]` images in (0, 1).
    pub fn decode(&self, latents: &Tensor) -> Result<Tensor> {
        let (_, c, h, w) = latents.dims4()?;
        let l = self.cfg.latent_res();
        if c != self.cfg.latent_channels || h != l || w != l {
            let c = self.cfg.latent_channels;
            return Err(Error::Model(format!(
                "tokenizer expects latents [B, {c}, {l}, {l}], got {:?}",
                latents.dims()
            )));
        }
        let n = self.cfg.stages();
        let f = self.fused;
        let mut x = conv(&self.dec[0], latents, f)?.silu()?;
        for s in (1..=n).rev() {
            x = residual(x, &self.dec_blocks[s], f)?;
            x = pixel_shuffle(&conv(&self.dec[s], &x, f)?, 2)?.silu()?;
        }
        x = residual(x, &self.dec_blocks[0], f)?;
        let x = conv(&self.dec[n + 1], &x, f)?;
        let x = if self.cfg.patch > 1 { pixel_shuffle(&x, self.cfg.patch)? } else { x };
        Ok(candle_nn::ops::sigmoid(&x)?)
    }

    /// Training loss of a batch of `[B, 3, R, R]` images: MSE (+ `l1_weight` * L1) of the reconstruction.
    pub fn loss(&self, images: &Tensor) -> Result<Tensor> {
        let rec = self.decode(&self.encode(images)?)?;
        let mut loss = mse(&rec, images)?;
        if self.cfg.l1_weight > 0.0 {
            let l1 = (&rec - images)?.abs()?.mean_all()?;
            loss = (loss + (l1 * f64::from(self.cfg.l1_weight))?)?;
        }
        Ok(loss)
    }

    /// Encodes and decodes images (in chunks of 64), on the tokenizer's device.
    pub fn reconstruct(&self, images: &[Image]) -> Result<Vec<Image>> {
        let device = self.enc[0].weight().device().clone();
        let mut out = Vec::with_capacity(images.len());
        for chunk in images.chunks(64) {
            let x = images_to_tensor(chunk, &device)?;
            out.extend(tensor_to_images(&self.decode(&self.encode(&x)?)?)?);
        }
        Ok(out)
    }
}

/// Images of one size to a `[B, 3, H, W]` f32 tensor in [0, 1].
pub fn images_to_tensor(images: &[Image], device: &Device) -> Result<Tensor> {
    let Some(first) = images.first() else {
        return Err(Error::InvalidArgument("no images".into()));
    };
    let (w, h) = (first.width as usize, first.height as usize);
    let mut bytes = Vec::with_capacity(images.len() * w * h * 3);
    for img in images {
        if img.width != first.width || img.height != first.height || img.data.len() != w * h * 3 {
            return Err(Error::InvalidArgument(format!(
                "images differ in size or are malformed ({}x{} vs {w}x{h})",
                img.width, img.height
            )));
        }
        bytes.extend_from_slice(&img.data);
    }
    let t = Tensor::from_vec(bytes, (images.len(), h, w, 3), device)?;
    Ok(t.permute((0, 3, 1, 2))?.to_dtype(DType::F32)?.affine(1.0 / 255.0, 0.0)?)
}

/// A `[B, 3, H, W]` tensor in [0, 1] (clamped) to RGB8 images.
pub fn tensor_to_images(t: &Tensor) -> Result<Vec<Image>> {
    let (b, c, h, w) = t.dims4()?;
    if c != 3 {
        return Err(Error::Model(format!("expected 3 channels, got {c}")));
    }
    let bytes = (t.to_dtype(DType::F32)?.clamp(0f32, 1f32)? * 255.0)?.round()?.to_dtype(DType::U8)?;
    let bytes = bytes.permute((0, 2, 3, 1))?.flatten_all()?.to_vec1::<u8>()?;
    let n = h * w * 3;
    Ok((0..b)
        .map(|i| Image { width: w as u32, height: h as u32, data: bytes[i * n..(i + 1) * n].to_vec() })
        .collect())
}

/// What [`train_tokenizer`] did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TokenizerReport {
    /// Iterations run.
    pub iters: usize,
    /// Batch size.
    pub batch: usize,
    /// Peak learning rate.
    pub lr: f64,
    /// Seed.
    pub seed: u64,
    /// Number of training images.
    pub train_images: usize,
    /// Mean loss over the last 10% of iterations.
    pub final_loss: f32,
    /// Mean PSNR on (up to 256 of) the training images after training, dB.
    pub train_psnr: f32,
    /// Mean PSNR on held-out renders, dB, when the caller measured it.
    pub heldout_psnr: Option<f32>,
}

/// Learning rate at `iter`: linear warm-up over 5% of the run, then cosine decay to 5% of `lr`.
pub fn lr_at(iter: usize, iters: usize, lr: f64) -> f64 {
    let warm = (iters / 20).max(1);
    if iter < warm {
        return lr * (iter + 1) as f64 / warm as f64;
    }
    let t = (iter - warm) as f64 / (iters - warm).max(1) as f64;
    lr * (0.05 + 0.95 * 0.5 * (1.0 + (std::f64::consts::PI * t).cos()))
}

/// [`train_tokenizer_on`] on the CPU.
pub fn train_tokenizer(
    images: &[Image],
    cfg: &TokenizerConfig,
    iters: usize,
    batch: usize,
    lr: f64,
    seed: u64,
    on_progress: &mut dyn FnMut(usize, f32),
) -> Result<(VarMap, TokenizerReport)> {
    train_tokenizer_on(&Device::Cpu, images, cfg, iters, batch, lr, seed, on_progress)
}

/// Trains a fresh tokenizer (weights seeded by `seed`) on `images` (each `res x res`) with AdamW
/// (warm-up + cosine, [`lr_at`]), sampling batches with replacement from a generator seeded by
/// `seed`; calls `on_progress(iter, loss)` after every step. Returns the variables (build the
/// trained model with `ImageTokenizer::new(cfg, VarBuilder::from_varmap(..))`) and a report.
pub fn train_tokenizer_on(
    device: &Device,
    images: &[Image],
    cfg: &TokenizerConfig,
    iters: usize,
    batch: usize,
    lr: f64,
    seed: u64,
    on_progress: &mut dyn FnMut(usize, f32),
) -> Result<(VarMap, TokenizerReport)> {
    if images.is_empty() || batch == 0 {
        return Err(Error::InvalidArgument("tokenizer training needs images and a positive batch".into()));
    }
    if let Some(bad) = images.iter().find(|i| i.width as usize != cfg.res || i.height as usize != cfg.res) {
        return Err(Error::InvalidArgument(format!(
            "image {}x{}, tokenizer res {}",
            bad.width, bad.height, cfg.res
        )));
    }
    let varmap = VarMap::new();
    let model = ImageTokenizer::new(cfg.clone(), seeded_var_builder(&varmap, seed, DType::F32, device))?;
    let params = ParamsAdamW { lr, weight_decay: 1e-4, ..Default::default() };
    let mut opt = AdamW::new(varmap.all_vars(), params)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x544F_4B45_4E00_0000);
    let tail = (iters / 10).max(1);
    let (mut tail_sum, mut tail_n) = (0f64, 0usize);
    let mut picked = Vec::with_capacity(batch);
    for it in 0..iters {
        picked.clear();
        picked.extend((0..batch).map(|_| images[rng.random_range(0..images.len())].clone()));
        let x = images_to_tensor(&picked, device)?;
        opt.set_learning_rate(lr_at(it, iters, lr));
        let loss = model.loss(&x)?;
        opt.backward_step(&loss)?;
        let l = loss.to_scalar::<f32>()?;
        if it + tail >= iters {
            tail_sum += f64::from(l);
            tail_n += 1;
        }
        on_progress(it, l);
    }
    let sample = &images[..images.len().min(256)];
    let train_psnr = mean_psnr(sample, &model.reconstruct(sample)?);
    let final_loss = if tail_n > 0 { (tail_sum / tail_n as f64) as f32 } else { f32::NAN };
    let report = TokenizerReport {
        iters,
        batch,
        lr,
        seed,
        train_images: images.len(),
        final_loss,
        train_psnr,
        heldout_psnr: None,
    };
    Ok((varmap, report))
}
