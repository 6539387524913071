//! One triangle into a view's colour and depth buffers, by the rules a Vulkan rasteriser follows:
//! clipping to the view volume (`0 <= z <= w`, plus a guard band in x and y), back faces culled
//! (counter-clockwise in NDC is the front), vertices snapped to 1/256 pixel, pixel centres sampled
//! at `+0.5` with the top-left fill rule, depth interpolated linearly in window space and tested
//! with `Less`, the normal interpolated perspective-correctly. Shading is deferred: the depth pass
//! keeps each pixel's nearest normal and colour, and [`Target::resolve`] shades every covered pixel
//! once ([`shade`]), which gives what shading every fragment that passes the depth test would.
//!
//! Two triangles that share an edge therefore cover every pixel centre along it exactly once, and
//! a view's pixels depend only on its own primitives.

use glam::{Vec3, Vec4};

use super::shade::{shade, unorm8};

/// Subpixel bits of the snapped window coordinates (what llvmpipe and most GPUs use).
const SUBPIXEL_BITS: u32 = 8;
const ONE: i64 = 1 << SUBPIXEL_BITS;
const HALF: i64 = ONE / 2;
/// The guard band, in multiples of the view's half-width: triangles reaching beyond it are clipped
/// in x and y too, so that snapped coordinates stay small.
const GUARD: f32 = 64.0;
/// Outcode bits of a clip-space vertex: beyond each side of the view volume, and of the guard band.
const RIGHT: u8 = 1;
const LEFT: u8 = 2;
const ABOVE: u8 = 4;
const BELOW: u8 = 8;
const NEAR: u8 = 16;
const FAR: u8 = 32;
const GUARD_BAND: u8 = 64;
/// The sides of the view volume.
pub(crate) const OUTSIDE: u8 = RIGHT | LEFT | ABOVE | BELOW | NEAR | FAR;
/// What needs clipping: depth outside [0, w], or x / y beyond the guard band.
const CLIP: u8 = NEAR | FAR | GUARD_BAND;

/// Which sides of the view volume (and of the guard band) `p` lies beyond.
#[inline(always)]
pub(crate) fn outcode(p: Vec4) -> u8 {
    let g = GUARD * p.w;
    let bit = |beyond: bool, b: u8| if beyond { b } else { 0 };
    bit(p.x > p.w, RIGHT)
        | bit(p.x < -p.w, LEFT)
        | bit(p.y > p.w, ABOVE)
        | bit(p.y < -p.w, BELOW)
        | bit(p.z < 0.0, NEAR)
        | bit(p.z > p.w, FAR)
        | bit(p.x.abs() > g || p.y.abs() > g, GUARD_BAND)
}

/// Most vertices of a triangle clipped by six planes.
const MAX_CLIPPED: usize = 9;

/// A vertex after the vertex stage: clip-space position and world normal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct ClipVertex {
    /// Clip-space position (`mvp * [p, 1]`).
    pub pos: Vec4,
    /// World-space normal (not normalised).
    pub normal: Vec3,
    /// The sides of the view volume and of the guard band it lies beyond ([`outcode`]).
    pub code: u8,
}

impl ClipVertex {
    /// The vertex at clip-space `pos` with the world normal `normal`.
    #[inline(always)]
    pub fn new(pos: Vec4, normal: Vec3) -> ClipVertex {
        ClipVertex { pos, normal, code: outcode(pos) }
    }

    fn lerp(self, other: ClipVertex, t: f32) -> ClipVertex {
        ClipVertex::new(self.pos.lerp(other.pos, t), self.normal.lerp(other.normal, t))
    }
}

/// The depth buffer of one `res x res` view (rows top first), with the normal and the colour of
/// the nearest fragment of every pixel (planes of one channel each, so that [`Target::resolve`]
/// vectorises).
pub(crate) struct Target {
    /// Side, pixels.
    pub res: usize,
    /// `res * res` depths in [0, 1]; 1 where nothing was drawn.
    pub depth: Vec<f32>,
    /// The nearest fragment's interpolated normal (any length), x, y and z planes.
    normal: [Vec<f32>; 3],
    /// The nearest fragment's flat linear colour, r, g and b planes.
    color: [Vec<f32>; 3],
}

/// Pixels shaded per pass of [`Target::resolve`].
const RESOLVE_CHUNK: usize = 64;

impl Target {
    /// An empty target (depth 1 everywhere).
    pub fn new(res: usize) -> Target {
        let n = res * res;
        let plane = || vec![0.0; n];
        Target {
            res,
            depth: vec![1.0; n],
            normal: [plane(), plane(), plane()],
            color: [plane(), plane(), plane()],
        }
    }

    /// Clear to depth 1, keeping the buffers.
    pub fn clear(&mut self) {
        self.depth.fill(1.0);
    }

    /// The image: every covered pixel shaded, the rest `background` (RGB bytes, top row first).
    pub fn resolve(&self, background: [u8; 3]) -> Vec<u8> {
        let n = self.depth.len();
        let mut out = vec![0; 3 * n];
        let [nx, ny, nz] = &self.normal;
        let mut lit = [[0u8; RESOLVE_CHUNK]; 3];
        for start in (0..n).step_by(RESOLVE_CHUNK) {
            let end = (start + RESOLVE_CHUNK).min(n);
            let mut s = [0f32; RESOLVE_CHUNK];
            for (((s, x), y), z) in
                s.iter_mut().zip(&nx[start..end]).zip(&ny[start..end]).zip(&nz[start..end])
            {
                *s = shade(*x, *y, *z);
            }
            for (ch, plane) in lit.iter_mut().zip(&self.color) {
                for ((o, c), s) in ch.iter_mut().zip(&plane[start..end]).zip(&s) {
                    *o = unorm8(c * s);
                }
            }
            let px = out[3 * start..3 * end].chunks_exact_mut(3);
            for (j, (p, d)) in px.zip(&self.depth[start..end]).enumerate() {
                if *d < 1.0 {
                    p.copy_from_slice(&[lit[0][j], lit[1][j], lit[2][j]]);
                } else {
                    p.copy_from_slice(&background);
                }
            }
        }
        out
    }

    /// Draw the triangle `v` in the flat linear colour `color`.
    pub fn draw(&mut self, v: [ClipVertex; 3], color: Vec3) {
        let (a, b, c) = (v[0].code, v[1].code, v[2].code);
        // Outside one side of the view volume (most of a scene, for the wrist camera): nothing.
        if a & b & c & OUTSIDE != 0 {
            return;
        }
        if (a | b | c) & CLIP == 0 {
            self.raster(v, color);
            return;
        }
        let mut poly = [v[0]; MAX_CLIPPED];
        poly[1] = v[1];
        poly[2] = v[2];
        let mut n = 3;
        let planes: [fn(Vec4) -> f32; 6] = [
            |p| p.z,
            |p| p.w - p.z,
            |p| GUARD * p.w - p.x,
            |p| GUARD * p.w + p.x,
            |p| GUARD * p.w - p.y,
            |p| GUARD * p.w + p.y,
        ];
        for plane in planes {
            n = clip(&mut poly, n, plane);
            if n < 3 {
                return;
            }
        }
        for k in 1..n - 1 {
            self.raster([poly[0], poly[k], poly[k + 1]], color);
        }
    }

    /// Rasterise a triangle that lies inside the clip volume.
    fn raster(&mut self, v: [ClipVertex; 3], color: Vec3) {
        let res = self.res as f32;
        // Window coordinates (y down), snapped; 1/w for perspective-correct attributes.
        let mut x = [0i64; 3];
        let mut y = [0i64; 3];
        let mut z = [0f32; 3];
        let mut n = [Vec3::ZERO; 3];
        for k in 0..3 {
            let p = v[k].pos;
            let inv_w = 1.0 / p.w;
            let wx = (p.x * inv_w * 0.5 + 0.5) * res;
            let wy = (0.5 - p.y * inv_w * 0.5) * res;
            x[k] = snap(wx);
            y[k] = snap(wy);
            z[k] = p.z * inv_w;
            n[k] = v[k].normal * inv_w;
        }
        // Counter-clockwise in NDC (y up) is clockwise in window coordinates: a negative area.
        let area = (x[1] - x[0]) * (y[2] - y[0]) - (x[2] - x[0]) * (y[1] - y[0]);
        if area >= 0 {
            return;
        }
        // Reorder to a positive area, so that every edge function is positive inside.
        x.swap(1, 2);
        y.swap(1, 2);
        z.swap(1, 2);
        n.swap(1, 2);
        let area = -area;
        let lo = |a: i64, b: i64, c: i64| a.min(b).min(c);
        let hi = |a: i64, b: i64, c: i64| a.max(b).max(c);
        let last = self.res as i64 - 1;
        // Pixel p's centre is at p * ONE + HALF.
        let x0 = (lo(x[0], x[1], x[2]) - HALF + ONE - 1).div_euclid(ONE).max(0);
        let x1 = (hi(x[0], x[1], x[2]) - HALF).div_euclid(ONE).min(last);
        let y0 = (lo(y[0], y[1], y[2]) - HALF + ONE - 1).div_euclid(ONE).max(0);
        let y1 = (hi(y[0], y[1], y[2]) - HALF).div_euclid(ONE).min(last);
        if x0 > x1 || y0 > y1 {
            return;
        }
        // Edge k runs from vertex k+1 to k+2 (so it is zero there and `area` at vertex k).
        let edge = |k: usize| {
            let (a, b) = ((k + 1) % 3, (k + 2) % 3);
            let (dx, dy) = (x[b] - x[a], y[b] - y[a]);
            // Top-left rule (window y down, this winding): a left edge goes up, a top edge right.
            let top_left = dy < 0 || (dy == 0 && dx > 0);
            let (px, py) = (x0 * ONE + HALF, y0 * ONE + HALF);
            let e = dx * (py - y[a]) - dy * (px - x[a]) - i64::from(!top_left);
            (e, -dy * ONE, dx * ONE)
        };
        let edges = [edge(0), edge(1), edge(2)];
        let inv_area = 1.0 / area as f32;
        let (dz1, dz2) = (z[1] - z[0], z[2] - z[0]);
        let mut row = [edges[0].0, edges[1].0, edges[2].0];
        for py in y0..=y1 {
            let mut e = row;
            let line = py as usize * self.res;
            for px in x0..=x1 {
                if (e[0] | e[1] | e[2]) >= 0 {
                    let i = line + px as usize;
                    // The excluded edges carry a bias of -1 (1/65536 pixel^2): negligible here.
                    let (b1, b2) = (e[1] as f32 * inv_area, e[2] as f32 * inv_area);
                    let depth = z[0] + b1 * dz1 + b2 * dz2;
                    if depth < self.depth[i] {
                        self.depth[i] = depth;
                        let b0 = e[0] as f32 * inv_area;
                        let normal = n[0] * b0 + n[1] * b1 + n[2] * b2;
                        for k in 0..3 {
                            self.normal[k][i] = normal[k];
                            self.color[k][i] = color[k];
                        }
                    }
                }
                for k in 0..3 {
                    e[k] += edges[k].1;
                }
            }
            for k in 0..3 {
                row[k] += edges[k].2;
            }
        }
    }
}

/// A window coordinate in 1/[`ONE`] pixels, rounded half away from zero (as `f32::round`, without
/// its libm call on baseline x86-64).
#[inline]
fn snap(v: f32) -> i64 {
    let s = v * ONE as f32;
    (s + 0.5f32.copysign(s)) as i64
}

/// Sutherland-Hodgman: keep the part of polygon `poly[..n]` where `plane >= 0`; returns the new
/// vertex count.
fn clip(poly: &mut [ClipVertex; MAX_CLIPPED], n: usize, plane: fn(Vec4) -> f32) -> usize {
    let src = *poly;
    let mut out = 0;
    for k in 0..n {
        let (a, b) = (src[k], src[(k + 1) % n]);
        let (da, db) = (plane(a.pos), plane(b.pos));
        if da >= 0.0 {
            poly[out] = a;
            out += 1;
        }
        if (da >= 0.0) != (db >= 0.0) && out < MAX_CLIPPED {
            poly[out] = a.lerp(b, da / (da - db));
            out += 1;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const RES: usize = 16;

    /// A clip-space vertex at window pixel coordinates (`px`, `py`) and depth `z`, with w = 1.
    fn at(px: f32, py: f32, z: f32) -> ClipVertex {
        let r = RES as f32;
        ClipVertex::new(Vec4::new(px / r * 2.0 - 1.0, 1.0 - py / r * 2.0, z, 1.0), Vec3::Z)
    }

    fn covered(t: &Target) -> Vec<bool> {
        t.depth.iter().map(|d| *d < 1.0).collect()
    }

    #[test]
    fn two_triangles_sharing_an_edge_cover_each_pixel_once() {
        // A square split along its diagonal, corners on pixel centres' grid lines.
        let (a, b, c, d) = (at(2.0, 2.0, 0.5), at(12.0, 2.0, 0.5), at(12.0, 12.0, 0.5), at(2.0, 12.0, 0.5));
        let mut count = vec![0u32; RES * RES];
        // Counter-clockwise in NDC: a -> d -> c is counter-clockwise with y up.
        for tri in [[a, d, c], [a, c, b]] {
            let mut t = Target::new(RES);
            t.draw(tri, Vec3::ONE);
            for (n, hit) in count.iter_mut().zip(covered(&t)) {
                *n += u32::from(hit);
            }
        }
        let want =
            (0..RES * RES).map(|i| u32::from((2..12).contains(&(i % RES)) && (2..12).contains(&(i / RES))));
        assert!(count.iter().copied().eq(want), "coverage {count:?}");
    }

    #[test]
    fn back_faces_are_culled_and_depth_keeps_the_nearest() {
        let (a, b, c) = (at(0.0, 0.0, 0.2), at(0.0, 16.0, 0.2), at(16.0, 16.0, 0.2));
        let mut t = Target::new(RES);
        t.draw([a, c, b], Vec3::ONE);
        assert!(covered(&t).iter().all(|h| !h), "a clockwise triangle was drawn");
        t.draw([a, b, c], Vec3::new(1.0, 0.0, 0.0));
        let far = [at(0.0, 0.0, 0.6), at(0.0, 16.0, 0.6), at(16.0, 16.0, 0.6)];
        t.draw(far, Vec3::new(0.0, 1.0, 0.0));
        let img = t.resolve([0, 0, 0]);
        let px = &img[3 * (12 * RES + 3)..3 * (12 * RES + 3) + 3];
        assert!(px[0] > 0 && px[1] == 0, "the far triangle overwrote the near one: {px:?}");
        assert!((t.depth[12 * RES + 3] - 0.2).abs() < 1e-6);
    }

    #[test]
    fn triangles_through_the_near_plane_are_clipped_not_lost() {
        // One vertex behind the eye (w < 0): the visible part still covers the lower half.
        let behind = ClipVertex::new(Vec4::new(0.0, 3.0, -2.0, -1.0), Vec3::Z);
        let (l, r) = (at(0.0, 15.5, 0.5), at(16.0, 15.5, 0.5));
        let mut t = Target::new(RES);
        t.draw([l, r, behind], Vec3::ONE);
        t.draw([l, behind, r], Vec3::ONE);
        let hits = covered(&t).iter().filter(|h| **h).count();
        assert!(hits > 0 && hits < RES * RES, "{hits} pixels");
        assert!(t.depth.iter().all(|d| (0.0..=1.0).contains(d)));
    }
}
