//! The seeded random helpers every module shares: the splitmix64 finaliser that derives one seed
//! from others, and reproducible Gaussian samples.
//!
//! Both give the same numbers on every platform (native and wasm), which is what makes init states,
//! expert noise and model sampling reproducible from a seed.
//!
//! ```
//! use rand::SeedableRng;
//! use regen_core::rng::{gaussian, splitmix64};
//!
//! assert_eq!(splitmix64(0), splitmix64(0));
//! assert_ne!(splitmix64(0), splitmix64(1));
//! let noise = gaussian(&mut rand_chacha::ChaCha8Rng::seed_from_u64(7), 3, 1.0);
//! assert_eq!(noise.len(), 3);
//! ```

use rand::Rng;

/// The splitmix64 finaliser: a bijective mix of 64 bits, used to derive independent seeds
/// (`splitmix64(seed ^ splitmix64(tag))`).
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// `n` standard-normal samples scaled by `std` (Box-Muller on `rng`; reproducible across platforms).
pub fn gaussian(rng: &mut impl Rng, n: usize, std: f32) -> Vec<f32> {
    let mut out = Vec::with_capacity(n + 1);
    while out.len() < n {
        let u1: f32 = rng.random::<f32>().max(f32::MIN_POSITIVE);
        let u2: f32 = rng.random::<f32>();
        let r = (-2.0 * u1.ln()).sqrt() * std;
        let a = std::f32::consts::TAU * u2;
        out.push(r * a.cos());
        out.push(r * a.sin());
    }
    out.truncate(n);
    out
}
