//! Tessellation of the primitive shapes into indexed triangle meshes, and the CPU-side mesh store.
//!
//! Cuboids, cylinders and balls are unit meshes (half-extent / radius 1) that instances scale by their
//! size, cylinders and balls in three levels of detail picked by projected size; convex hulls are built once per distinct point set (parry3d) and cached by a hash of their
//! point bytes. All meshes share one vertex array and one index array so the renderer binds them once.
//! Triangles are counter-clockwise seen from outside.

use std::collections::HashMap;
use std::f32::consts::{PI, TAU};
use std::hash::{DefaultHasher, Hash, Hasher};

use glam::Vec3;

/// One vertex: position (3) then normal (3), local frame.
pub(crate) type Vertex = [f32; 6];

/// Segments around a cylinder, per level of detail (coarse to fine).
pub(crate) const CYLINDER_SEGMENTS: [u32; LODS] = [10, 24, 48];
/// (segments, rings) of a sphere, per level of detail.
pub(crate) const SPHERE_SEGMENTS: [(u32, u32); LODS] = [(8, 5), (16, 10), (32, 16)];
/// Number of levels of detail of the curved unit meshes.
pub(crate) const LODS: usize = 3;
/// Beyond this many stored vertices the hull cache is dropped and rebuilt on demand.
const MAX_VERTICES: usize = 1 << 20;

/// Where one mesh lives in the shared arrays.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct MeshRange {
    /// First index in the index array.
    pub first_index: u32,
    /// Number of indices.
    pub index_count: u32,
    /// First vertex in the vertex array (the mesh's indices are absolute: they start here).
    pub first_vertex: u32,
    /// Number of vertices.
    pub vertex_count: u32,
}

/// Mesh id of the unit cube [-1, 1]^3.
pub(crate) const CUBE: usize = 0;
/// Mesh ids of the unit cylinder along z (radius 1, z in [-1, 1]), coarse to fine.
pub(crate) const CYLINDER: [usize; LODS] = [1, 2, 3];
/// Mesh ids of the unit sphere, coarse to fine.
pub(crate) const SPHERE: [usize; LODS] = [4, 5, 6];

/// A hull's points and its mesh id (`None` when degenerate).
type CachedHull = (Vec<Vec3>, Option<usize>);

/// All meshes in two shared arrays, plus the convex-hull cache.
pub(crate) struct MeshLibrary {
    /// Vertices of every mesh.
    pub vertices: Vec<Vertex>,
    /// Indices of every mesh (relative to their mesh's base vertex).
    pub indices: Vec<u32>,
    /// Mesh id -> range.
    pub ranges: Vec<MeshRange>,
    /// Point-bytes hash -> the hulls with that hash.
    hulls: HashMap<u64, Vec<CachedHull>>,
    /// Sizes of the arrays holding only the unit meshes.
    static_len: (usize, usize, usize),
}

impl MeshLibrary {
    /// The library with the three unit meshes.
    pub fn new() -> MeshLibrary {
        let mut lib = MeshLibrary {
            vertices: Vec::new(),
            indices: Vec::new(),
            ranges: Vec::new(),
            hulls: HashMap::new(),
            static_len: (0, 0, 0),
        };
        let (v, i) = unit_cube();
        lib.push(&v, &i);
        for segments in CYLINDER_SEGMENTS {
            let (v, i) = unit_cylinder(segments);
            lib.push(&v, &i);
        }
        for (segments, rings) in SPHERE_SEGMENTS {
            let (v, i) = unit_sphere(segments, rings);
            lib.push(&v, &i);
        }
        debug_assert_eq!(lib.ranges.len(), SPHERE[LODS - 1] + 1);
        lib.static_len = (lib.vertices.len(), lib.indices.len(), lib.ranges.len());
        lib
    }

    /// Number of vertices and indices of the unit meshes alone (they never move).
    pub fn static_len(&self) -> (usize, usize) {
        (self.static_len.0, self.static_len.1)
    }

    /// Drop the cached hulls when the store has grown too large; returns whether it did.
    pub fn trim(&mut self) -> bool {
        if self.vertices.len() <= MAX_VERTICES {
            return false;
        }
        let (v, i, r) = self.static_len;
        self.vertices.truncate(v);
        self.indices.truncate(i);
        self.ranges.truncate(r);
        self.hulls.clear();
        true
    }

    /// The mesh id of the convex hull of `points`, built on first use; `None` when degenerate.
    pub fn hull(&mut self, points: &[Vec3]) -> Option<usize> {
        let mut hasher = DefaultHasher::new();
        for p in points {
            p.to_array().map(f32::to_bits).hash(&mut hasher);
        }
        let key = hasher.finish();
        let cached = self.hulls.get(&key).and_then(|b| b.iter().find(|(pts, _)| pts.as_slice() == points));
        if let Some((_, id)) = cached {
            return *id;
        }
        let id = hull_mesh(points).map(|(v, i)| self.push(&v, &i));
        self.hulls.entry(key).or_default().push((points.to_vec(), id));
        id
    }

    /// Appends a mesh. Its indices are stored offset by the vertices before it (absolute), so a
    /// draw needs no base vertex: WebGL2 has none (wgpu's `DownlevelFlags::BASE_VERTEX`).
    fn push(&mut self, vertices: &[Vertex], indices: &[u32]) -> usize {
        let base = self.vertices.len() as u32;
        self.ranges.push(MeshRange {
            first_index: self.indices.len() as u32,
            index_count: indices.len() as u32,
            first_vertex: base,
            vertex_count: vertices.len() as u32,
        });
        self.vertices.extend_from_slice(vertices);
        self.indices.extend(indices.iter().map(|i| i + base));
        self.ranges.len() - 1
    }
}

fn vertex(p: Vec3, n: Vec3) -> Vertex {
    [p.x, p.y, p.z, n.x, n.y, n.z]
}

/// The cube [-1,1]^3 with flat faces (4 vertices per face).
pub(crate) fn unit_cube() -> (Vec<Vertex>, Vec<u32>) {
    let mut v = Vec::with_capacity(24);
    let mut i = Vec::with_capacity(36);
    for axis in 0..3 {
        for sign in [1.0f32, -1.0] {
            let mut n = Vec3::ZERO;
            n[axis] = sign;
            // Two tangents with u x w = n so the quad is counter-clockwise seen from outside.
            let mut u = Vec3::ZERO;
            u[(axis + 1) % 3] = 1.0;
            let w = n.cross(u);
            let base = v.len() as u32;
            for (a, b) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                v.push(vertex(n + u * a + w * b, n));
            }
            i.extend_from_slice(&[base, base + 1, base + 2, base, base + 2, base + 3]);
        }
    }
    (v, i)
}

/// The cylinder of radius 1 along z, z in [-1, 1], smooth sides and flat caps.
pub(crate) fn unit_cylinder(segments: u32) -> (Vec<Vertex>, Vec<u32>) {
    let mut v = Vec::new();
    let mut i = Vec::new();
    let ring = |k: u32| {
        let a = TAU * k as f32 / segments as f32;
        Vec3::new(a.cos(), a.sin(), 0.0)
    };
    // Sides: a bottom and a top vertex per segment boundary (the seam is duplicated).
    for k in 0..=segments {
        let r = ring(k);
        v.push(vertex(r - Vec3::Z, r));
        v.push(vertex(r + Vec3::Z, r));
    }
    for k in 0..segments {
        let (b0, t0, b1, t1) = (2 * k, 2 * k + 1, 2 * k + 2, 2 * k + 3);
        i.extend_from_slice(&[b0, b1, t1, b0, t1, t0]);
    }
    // Caps: a centre vertex and a fan.
    for sign in [1.0f32, -1.0] {
        let n = Vec3::Z * sign;
        let centre = v.len() as u32;
        v.push(vertex(n, n));
        for k in 0..segments {
            v.push(vertex(ring(k) + n, n));
        }
        for k in 0..segments {
            let a = centre + 1 + k;
            let b = centre + 1 + (k + 1) % segments;
            if sign > 0.0 {
                i.extend_from_slice(&[centre, a, b]);
            } else {
                i.extend_from_slice(&[centre, b, a]);
            }
        }
    }
    (v, i)
}

/// The unit UV sphere with smooth normals.
pub(crate) fn unit_sphere(segments: u32, rings: u32) -> (Vec<Vertex>, Vec<u32>) {
    let mut v = Vec::new();
    let mut i = Vec::new();
    for r in 0..=rings {
        let theta = PI * r as f32 / rings as f32; // 0 at the north pole (+z)
        for s in 0..=segments {
            let phi = TAU * s as f32 / segments as f32;
            let p = Vec3::new(theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos());
            v.push(vertex(p, p));
        }
    }
    let row = segments + 1;
    for r in 0..rings {
        for s in 0..segments {
            let (a, b) = (r * row + s, r * row + s + 1);
            let (c, d) = (a + row, b + row);
            if r != 0 {
                i.extend_from_slice(&[a, c, b]);
            }
            if r != rings - 1 {
                i.extend_from_slice(&[b, c, d]);
            }
        }
    }
    (v, i)
}

/// The flat-shaded convex hull of `points` (outward, counter-clockwise), `None` when degenerate.
pub(crate) fn hull_mesh(points: &[Vec3]) -> Option<(Vec<Vertex>, Vec<u32>)> {
    if points.len() < 4 || points.iter().any(|p| !p.is_finite()) {
        return None;
    }
    let (verts, tris) = parry3d::transformation::try_convex_hull(points).ok()?;
    if tris.is_empty() || verts.is_empty() {
        return None;
    }
    let centroid = verts.iter().copied().sum::<Vec3>() / verts.len() as f32;
    let mut v = Vec::with_capacity(tris.len() * 3);
    for t in &tris {
        let [a, b, c] = t.map(|k| verts.get(k as usize).copied());
        let (a, mut b, mut c) = (a?, b?, c?);
        let mut n = (b - a).cross(c - a);
        if n.dot((a + b + c) / 3.0 - centroid) < 0.0 {
            std::mem::swap(&mut b, &mut c);
            n = -n;
        }
        let n = n.normalize_or_zero();
        if n == Vec3::ZERO {
            continue;
        }
        v.extend_from_slice(&[vertex(a, n), vertex(b, n), vertex(c, n)]);
    }
    if v.is_empty() {
        return None;
    }
    let i = (0..v.len() as u32).collect();
    Some((v, i))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every triangle's geometric normal points away from the origin (outward for meshes centred on it).
    fn assert_outward((v, i): &(Vec<Vertex>, Vec<u32>)) {
        for t in i.chunks(3) {
            let p = |k: u32| Vec3::from_slice(&v[k as usize][..3]);
            let (a, b, c) = (p(t[0]), p(t[1]), p(t[2]));
            let n = (b - a).cross(c - a);
            assert!(n.dot(a + b + c) > 0.0, "inward triangle {t:?}");
        }
    }

    #[test]
    fn unit_meshes_are_closed_and_outward() {
        assert_outward(&unit_cube());
        for (c, (s, r)) in CYLINDER_SEGMENTS.into_iter().zip(SPHERE_SEGMENTS) {
            assert_outward(&unit_cylinder(c));
            assert_outward(&unit_sphere(s, r));
        }
        assert_eq!(unit_cube().1.len(), 36);
        assert_eq!(unit_cylinder(24).1.len(), 24 * 4 * 3);
    }

    #[test]
    fn hulls_are_cached_and_outward() {
        let pts: Vec<Vec3> = [-1.0f32, 1.0]
            .iter()
            .flat_map(|&x| [-1.0f32, 1.0].map(move |y| (x, y)))
            .flat_map(|(x, y)| [-0.5f32, 0.5].map(move |z| Vec3::new(x, y, z)))
            .collect();
        let mesh = hull_mesh(&pts).expect("a box hull");
        assert_outward(&mesh);
        let mut lib = MeshLibrary::new();
        let a = lib.hull(&pts);
        let b = lib.hull(&pts);
        assert!(a.is_some());
        assert_eq!(a, b);
        assert_eq!(lib.ranges.len(), SPHERE[LODS - 1] + 2);
        assert_eq!(lib.hull(&pts[..3]), None);
    }
}
