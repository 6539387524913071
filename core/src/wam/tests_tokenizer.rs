//! Tests of the image tokenizer (shapes, gradients, conversions, training). Its held-out PSNR on
//! random scene renders is measured by `regen train-tokenizer`.

use candle_core::{DType, Device, Var};
use candle_nn::{VarBuilder, VarMap};

use super::ops::{seeded_var_builder, vars_without_grad};
use super::tokenizer::*;
use crate::data::{Image, mean_psnr, psnr};

/// Synthetic scene-like images: a background, two coloured rectangles and a darker band.
fn synthetic(n: usize, res: u32) -> Vec<Image> {
    (0..n)
        .map(|k| {
            let mut img = Image::new(res, res);
            let (x0, y0) = ((k * 7) % (res as usize / 2), (k * 5) % (res as usize / 2));
            for y in 0..res as usize {
                for x in 0..res as usize {
                    let mut px = [150u8, 160, 175];
                    if y > res as usize * 3 / 4 {
                        px = [90, 80, 70];
                    }
                    if (x0..x0 + 9).contains(&x) && (y0..y0 + 7).contains(&y) {
                        px = [200, 40 + (k * 30 % 150) as u8, 30];
                    }
                    if (res as usize - 12..res as usize - 4).contains(&x) && (4..12 + k % 6).contains(&y) {
                        px = [20, 60, 190];
                    }
                    let i = (y * res as usize + x) * 3;
                    img.data[i..i + 3].copy_from_slice(&px);
                }
            }
            img
        })
        .collect()
}

fn build(cfg: &TokenizerConfig, seed: u64) -> (VarMap, ImageTokenizer) {
    let vm = VarMap::new();
    let t =
        ImageTokenizer::new(cfg.clone(), seeded_var_builder(&vm, seed, DType::F32, &Device::Cpu)).unwrap();
    (vm, t)
}

#[test]
fn shapes_and_ranges() {
    for cfg in [TokenizerConfig::tiny(), TokenizerConfig::small()] {
        let (_, tok) = build(&cfg, 0);
        let r = cfg.res as u32;
        let x = images_to_tensor(&synthetic(2, r), &Device::Cpu).unwrap();
        let z = tok.encode(&x).unwrap();
        let l = cfg.latent_res();
        assert_eq!(z.dims(), &[2, cfg.latent_channels, l, l]);
        assert!(z.abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap() < 1.0);
        let y = tok.decode(&z).unwrap();
        assert_eq!(y.dims(), x.dims());
        assert!(y.min_all().unwrap().to_scalar::<f32>().unwrap() >= 0.0);
        assert!(y.max_all().unwrap().to_scalar::<f32>().unwrap() <= 1.0);
        assert!(tok.decode(&x).is_err());
        assert!(tok.encode(&z).is_err());
    }
    assert_eq!(TokenizerConfig::small().latent_res(), 8);
    assert!(
        ImageTokenizer::new(
            TokenizerConfig { downsample: 3, ..TokenizerConfig::tiny() },
            VarBuilder::from_varmap(&VarMap::new(), DType::F32, &Device::Cpu)
        )
        .is_err()
    );
}

#[test]
fn every_tokenizer_variable_receives_a_gradient() {
    for cfg in
        [TokenizerConfig { blocks: 2, l1_weight: 0.1, ..TokenizerConfig::tiny() }, TokenizerConfig::small()]
    {
        let (vm, tok) = build(&cfg, 1);
        let x = images_to_tensor(&synthetic(2, cfg.res as u32), &Device::Cpu).unwrap();
        let grads = tok.loss(&x).unwrap().backward().unwrap();
        assert!(!vm.all_vars().is_empty());
        assert_eq!(vars_without_grad(&vm, &grads).unwrap(), Vec::<String>::new(), "{cfg:?}");
    }
}

#[test]
fn frozen_copy_passes_gradients_to_inputs_only() {
    let cfg = TokenizerConfig::tiny();
    let (vm, tok) = build(&cfg, 2);
    let frozen = tok.frozen();
    let x = Var::from_tensor(&images_to_tensor(&synthetic(1, 32), &Device::Cpu).unwrap()).unwrap();
    let z = frozen.encode(x.as_tensor()).unwrap();
    let same = (z.clone() - tok.encode(x.as_tensor()).unwrap()).unwrap().abs().unwrap().max_all().unwrap();
    assert_eq!(same.to_scalar::<f32>().unwrap(), 0.0);
    let grads = frozen.decode(&z).unwrap().sum_all().unwrap().backward().unwrap();
    assert!(grads.get(x.as_tensor()).is_some());
    assert_eq!(vars_without_grad(&vm, &grads).unwrap().len(), vm.all_vars().len());
}

#[test]
fn conversions_and_psnr() {
    let imgs = synthetic(3, 16);
    let t = images_to_tensor(&imgs, &Device::Cpu).unwrap();
    assert_eq!(t.dims(), &[3, 3, 16, 16]);
    let px = imgs[1].pixel(4, 2);
    let v: f32 = t.get(1).unwrap().get(0).unwrap().get(2).unwrap().get(4).unwrap().to_scalar().unwrap();
    assert!((v - f32::from(px[0]) / 255.0).abs() < 1e-6);
    assert_eq!(tensor_to_images(&t).unwrap(), imgs);
    assert!(images_to_tensor(&[Image::new(4, 4), Image::new(8, 8)], &Device::Cpu).is_err());
    assert!(images_to_tensor(&[], &Device::Cpu).is_err());
    assert_eq!(psnr(&imgs[0], &imgs[0]), 100.0);
    let mut off = imgs[0].clone();
    off.data.iter_mut().for_each(|b| *b = if *b < 255 { *b + 1 } else { *b - 1 });
    let exact = 10.0 * (255.0f32 * 255.0).log10();
    assert!((psnr(&imgs[0], &off) - exact).abs() < 0.5);
    assert!(psnr(&imgs[0], &Image::new(3, 3)).is_nan());
    assert!(mean_psnr(&imgs, &imgs[..1]).is_nan());
}

#[test]
fn training_is_seeded_and_improves_psnr() {
    let cfg = TokenizerConfig::tiny();
    let images = synthetic(8, 32);
    let (vm0, _) = build(&cfg, 4);
    let before = mean_psnr(
        &images,
        &ImageTokenizer::new(cfg.clone(), VarBuilder::from_varmap(&vm0, DType::F32, &Device::Cpu))
            .unwrap()
            .reconstruct(&images)
            .unwrap(),
    );
    let mut losses = Vec::new();
    let (vm, report) = train_tokenizer(&images, &cfg, 100, 6, 1e-2, 4, &mut |_, l| losses.push(l)).unwrap();
    let tok =
        ImageTokenizer::new(cfg.clone(), VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu)).unwrap();
    let after = mean_psnr(&images, &tok.reconstruct(&images).unwrap());
    println!(
        "tiny tokenizer: PSNR {before:.1} -> {after:.1} dB, loss {} -> {}",
        losses[0], report.final_loss
    );
    assert_eq!(losses.len(), 100);
    assert!((after - report.train_psnr).abs() < 1e-3);
    assert!(after > before + 6.0, "PSNR {before} -> {after}");
    // Same seed, same run.
    let mut again = Vec::new();
    train_tokenizer(&images, &cfg, 3, 4, 1e-2, 9, &mut |_, l| again.push(l)).unwrap();
    let mut third = Vec::new();
    train_tokenizer(&images, &cfg, 3, 4, 1e-2, 9, &mut |_, l| third.push(l)).unwrap();
    assert_eq!(again, third);
    assert!(train_tokenizer(&synthetic(2, 16), &cfg, 1, 1, 1e-3, 0, &mut |_, _| {}).is_err());
}

#[test]
fn lr_schedule_warms_up_and_decays() {
    assert!(lr_at(0, 1000, 1.0) < 0.05);
    assert!((lr_at(50, 1000, 1.0) - 1.0).abs() < 1e-6);
    assert!(lr_at(999, 1000, 1.0) < 0.06);
    assert!(lr_at(500, 1000, 1.0) > lr_at(800, 1000, 1.0));
}

#[test]
fn the_fused_convolutions_leave_encode_and_decode_unchanged() {
    let cfg = TokenizerConfig { blocks: 1, ..TokenizerConfig::tiny() };
    let (_vm, tok) = build(&cfg, 3);
    let fused = tok.frozen();
    let mut plain = tok.frozen();
    plain.set_fused(false);
    let x = images_to_tensor(&synthetic(3, cfg.res as u32), &Device::Cpu).unwrap();
    let diff = |a: &candle_core::Tensor, b: &candle_core::Tensor| -> f32 {
        (a - b).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar().unwrap()
    };
    let (z, z0) = (fused.encode(&x).unwrap(), plain.encode(&x).unwrap());
    assert!(!z.track_op(), "an untracked encode takes the fused kernel");
    assert!(diff(&z, &z0) < 1e-5, "latents differ by {}", diff(&z, &z0));
    let (y, y0) = (fused.decode(&z0).unwrap(), plain.decode(&z0).unwrap());
    assert!(diff(&y, &y0) < 1e-5, "reconstructions differ by {}", diff(&y, &y0));
}
