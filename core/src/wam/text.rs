//! The instruction encoder: a deterministic hashed bag of features, with no learned weights.
//!
//! Choice (`docs/architecture.md` §7): the WAM needs an instruction embedding that tells the 33
//! instructions of the four suites apart, is identical natively and in wasm, and needs no download.
//! A pretrained language model (T5, CLIP) would be hundreds of megabytes and slow in the browser,
//! and the benchmark only ever sees these 33 fixed sentences, so the encoder is a feature hash: the
//! text is lower-cased, punctuation becomes spaces, and its words, word bigrams (so word order
//! matters: "the bowl on the plate" vs "the plate on the bowl") and the character trigrams of each
//! word (robust to inflections and typos) are hashed with seeded FNV-1a into a `dim`-dimensional
//! signed bag (the sign is a second hash bit, so collisions cancel on average instead of piling
//! up), then L2-normalised. Very frequent function words get a lower weight. The policy learns a
//! projection of this vector; the [`TextEncoderConfig`] is stored in checkpoints so that encodings
//! match.

use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};

use super::ops::{FNV_BASIS, fnv1a};
use crate::error::{Error, Result};

/// The encoder's kind tag, as stored in checkpoints.
pub const HASHED_BAG_V1: &str = "hashed-bag-v1";

/// Words weighted down (they occur in almost every instruction).
const STOP_WORDS: [&str; 8] = ["the", "a", "an", "it", "and", "of", "to", "up"];

/// Configuration of the text encoder, stored in checkpoints.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TextEncoderConfig {
    /// Kind tag (`hashed-bag-v1`).
    pub kind: String,
    /// Output dimension.
    pub dim: usize,
    /// Hash seed.
    pub seed: u64,
    /// Weight of a word unigram feature.
    pub word_weight: f32,
    /// Weight of a word bigram feature.
    pub bigram_weight: f32,
    /// Weight of a character trigram feature.
    pub trigram_weight: f32,
    /// Multiplier of every feature that involves a stop word.
    pub stop_word_weight: f32,
}

impl Default for TextEncoderConfig {
    fn default() -> Self {
        TextEncoderConfig {
            kind: HASHED_BAG_V1.to_string(),
            dim: 512,
            seed: 0x5245_4745_4E00_0001,
            word_weight: 1.0,
            bigram_weight: 1.0,
            trigram_weight: 0.35,
            stop_word_weight: 0.25,
        }
    }
}

/// A deterministic, weight-free instruction encoder (see the module documentation).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TextEncoder {
    cfg: TextEncoderConfig,
}

/// Lower-cases and replaces everything that is not a letter or digit by a space; returns the words.
pub fn normalise(text: &str) -> Vec<String> {
    let cleaned: String = text
        .chars()
        .flat_map(char::to_lowercase)
        .map(|c| if c.is_alphanumeric() { c } else { ' ' })
        .collect();
    cleaned.split_whitespace().map(str::to_string).collect()
}

impl TextEncoder {
    /// An encoder from a configuration; [`Error::Model`] for an unknown kind or a zero dimension.
    pub fn new(cfg: TextEncoderConfig) -> Result<TextEncoder> {
        if cfg.kind != HASHED_BAG_V1 {
            return Err(Error::Model(format!(
                "unknown text encoder `{}` (expected {HASHED_BAG_V1})",
                cfg.kind
            )));
        }
        if cfg.dim == 0 {
            return Err(Error::Model("text encoder dimension must be positive".into()));
        }
        Ok(TextEncoder { cfg })
    }

    /// The default encoder with another output dimension (`dim` > 0).
    pub fn with_dim(dim: usize) -> Result<TextEncoder> {
        TextEncoder::new(TextEncoderConfig { dim, ..TextEncoderConfig::default() })
    }

    /// Output dimension.
    pub fn dim(&self) -> usize {
        self.cfg.dim
    }

    /// The configuration (to store in a checkpoint).
    pub fn config(&self) -> &TextEncoderConfig {
        &self.cfg
    }

    fn add(&self, v: &mut [f32], tag: u8, feature: &str, weight: f32) {
        let h = fnv1a(feature.as_bytes(), fnv1a(&[tag], FNV_BASIS ^ self.cfg.seed));
        let index = (h % self.cfg.dim as u64) as usize;
        let sign = if (h >> 63) == 0 { 1.0 } else { -1.0 };
        v[index] += sign * weight;
    }

    /// The L2-normalised feature vector of `text` (`dim` values; all zero for text without words).
    pub fn encode(&self, text: &str) -> Vec<f32> {
        let words = normalise(text);
        let stop = |w: &str| if STOP_WORDS.contains(&w) { self.cfg.stop_word_weight } else { 1.0 };
        let mut v = vec![0f32; self.cfg.dim];
        for (i, w) in words.iter().enumerate() {
            self.add(&mut v, b'w', w, self.cfg.word_weight * stop(w));
            if let Some(next) = words.get(i + 1) {
                let weight = self.cfg.bigram_weight * stop(w).max(stop(next));
                self.add(&mut v, b'b', &format!("{w} {next}"), weight);
            }
            let chars: Vec<char> = format!("#{w}#").chars().collect();
            for tri in chars.windows(3) {
                let tri: String = tri.iter().collect();
                self.add(&mut v, b't', &tri, self.cfg.trigram_weight * stop(w));
            }
        }
        let norm = v.iter().map(|x| x * x).sum::<f32>().sqrt();
        if norm > 0.0 {
            v.iter_mut().for_each(|x| *x /= norm);
        }
        v
    }

    /// Encodes a batch into a `[B, dim]` f32 tensor on `device`.
    pub fn encode_batch(&self, texts: &[&str], device: &Device) -> Result<Tensor> {
        let data: Vec<f32> = texts.iter().flat_map(|t| self.encode(t)).collect();
        Ok(Tensor::from_vec(data, (texts.len(), self.cfg.dim), device)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::suites::Suite;

    fn cosine(a: &[f32], b: &[f32]) -> f32 {
        a.iter().zip(b).map(|(x, y)| x * y).sum()
    }

    #[test]
    fn tells_all_33_instructions_apart() {
        let enc = TextEncoder::default();
        let all: Vec<&str> = Suite::ALL.iter().flat_map(|s| s.instructions().iter().copied()).collect();
        assert_eq!(all.len(), 33);
        let vecs: Vec<Vec<f32>> = all.iter().map(|t| enc.encode(t)).collect();
        let mut worst = (0.0f32, 0, 0);
        for i in 0..all.len() {
            assert!((cosine(&vecs[i], &vecs[i]) - 1.0).abs() < 1e-5);
            for j in i + 1..all.len() {
                assert_ne!(vecs[i], vecs[j]);
                let c = cosine(&vecs[i], &vecs[j]);
                if c > worst.0 {
                    worst = (c, i, j);
                }
            }
        }
        println!("max pairwise cosine {:.3}: `{}` vs `{}`", worst.0, all[worst.1], all[worst.2]);
        assert!(worst.0 < 0.98, "max cosine {worst:?}");
    }

    #[test]
    fn deterministic_and_case_and_punctuation_insensitive() {
        let enc = TextEncoder::default();
        let a = enc.encode("Put the bowl on the plate.");
        assert_eq!(a, enc.encode("Put the bowl on the plate."));
        assert_eq!(a, enc.encode("  put THE bowl, on the plate!"));
        assert_ne!(a, enc.encode("Put the plate on the bowl."));
        assert!(enc.encode("?!").iter().all(|x| *x == 0.0));
        // Pinned values: the encoding must never change silently (checkpoints depend on it).
        let nz: Vec<usize> = a.iter().enumerate().filter(|(_, x)| **x != 0.0).map(|(i, _)| i).collect();
        assert_eq!(nz[..6], [4, 24, 60, 90, 144, 184]);
        assert!((a[4] - 0.105_257_19).abs() < 1e-6, "{}", a[4]);
    }

    #[test]
    fn batch_and_config() {
        let enc = TextEncoder::with_dim(64).unwrap();
        let t = enc.encode_batch(&["turn on the stove", "open the drawer"], &Device::Cpu).unwrap();
        assert_eq!(t.dims(), &[2, 64]);
        let row: Vec<f32> = t.get(1).unwrap().to_vec1().unwrap();
        assert_eq!(row, enc.encode("open the drawer"));
        let json = serde_json::to_string(enc.config()).unwrap();
        let back: TextEncoderConfig = serde_json::from_str(&json).unwrap();
        assert_eq!(TextEncoder::new(back).unwrap(), enc);
        assert!(TextEncoder::new(TextEncoderConfig { kind: "t5".into(), ..Default::default() }).is_err());
        assert!(TextEncoder::with_dim(0).is_err());
    }
}
