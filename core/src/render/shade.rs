//! The lighting model, once for both engines: Lambert shading with an ambient term and two
//! directional lights, on a flat colour per primitive. The GPU engine's WGSL takes these constants
//! by substitution ([`wgsl_source`]); the CPU engine calls [`shade`].

/// Ambient term.
pub(crate) const AMBIENT: f32 = 0.35;
/// Key light: from above, slightly from the front-right (unit vector, world frame).
pub(crate) const KEY_DIR: [f32; 3] = [0.3313, 0.2209, 0.9173];
/// Key light strength.
pub(crate) const KEY: f32 = 0.55;
/// Fill light: from the other side, low (unit vector, world frame).
pub(crate) const FILL_DIR: [f32; 3] = [-0.5872, -0.7179, 0.3737];
/// Fill light strength.
pub(crate) const FILL: f32 = 0.25;

/// The shading factor of a surface with the world normal `(x, y, z)` (any length), as the
/// fragment shader computes it: `AMBIENT + KEY max(n.k, 0) + FILL max(n.f, 0)` with `n` normalised.
/// Scalar arguments, so that a loop over pixels calling it vectorises.
#[inline(always)]
pub(crate) fn shade(x: f32, y: f32, z: f32) -> f32 {
    let inv = 1.0 / (x * x + y * y + z * z).sqrt();
    let [k0, k1, k2] = KEY_DIR;
    let [f0, f1, f2] = FILL_DIR;
    let key = ((x * k0 + y * k1 + z * k2) * inv).max(0.0);
    let fill = ((x * f0 + y * f1 + z * f2) * inv).max(0.0);
    AMBIENT + KEY * key + FILL * fill
}

/// A linear colour channel stored in an 8-bit unorm target: clamped to [0, 1], times 255, rounded.
#[inline(always)]
pub(crate) fn unorm8(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8
}

/// `shader.wgsl` with the lighting constants written in.
pub(crate) fn wgsl_source() -> String {
    let vec3 = |v: [f32; 3]| format!("vec3<f32>({:?}, {:?}, {:?})", v[0], v[1], v[2]);
    include_str!("shader.wgsl")
        .replace("{AMBIENT}", &format!("{AMBIENT:?}"))
        .replace("{KEY_DIR}", &vec3(KEY_DIR))
        .replace("{KEY}", &format!("{KEY:?}"))
        .replace("{FILL_DIR}", &vec3(FILL_DIR))
        .replace("{FILL}", &format!("{FILL:?}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shader_source_carries_every_constant() {
        let src = wgsl_source();
        for needle in ["0.35", "0.3313", "0.55", "-0.5872", "0.25"] {
            assert!(src.contains(needle), "{needle} missing from the shader");
        }
        assert!(!["{AMBIENT}", "{KEY_DIR}", "{KEY}", "{FILL_DIR}", "{FILL}"].iter().any(|p| src.contains(p)));
    }

    #[test]
    fn shading_is_scale_free_and_lit_from_above() {
        let up = shade(0.0, 0.0, 1.0);
        assert!((shade(0.0, 0.0, 7.0) - up).abs() < 1e-6);
        assert!(up > shade(0.0, 0.0, -1.0) && (shade(0.0, 0.0, -1.0) - AMBIENT).abs() < 1e-6);
        assert_eq!((unorm8(-1.0), unorm8(0.5), unorm8(2.0)), (0, 128, 255));
    }
}
