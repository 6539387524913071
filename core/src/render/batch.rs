//! CPU side of one submission: per-instance data and draw ranges for a batch of views.
//!
//! Instances are grouped per view (each view has its own viewport) and, within a view, by mesh, so a
//! view costs one instanced draw per distinct mesh. All meshes live in one shared vertex/index buffer.

use std::ops::Range;

use glam::{Mat3, Mat4, Vec3};

use super::mesh::{CUBE, CYLINDER, MeshLibrary, SPHERE};
use super::scene::{Camera, Primitive, View};
use crate::sim::Shape;

/// Per-instance data: the MVP matrix (4 columns), then the world normal matrix (3 columns, xyz) with
/// the colour's r, g, b in the w components.
pub(crate) type Instance = [f32; 28];

/// One instanced draw of a mesh.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct Draw {
    /// Mesh id in the [`MeshLibrary`].
    pub mesh: usize,
    /// Instance range in the instance buffer.
    pub instances: Range<u32>,
}

/// Instances and draws of a batch, reused between calls.
#[derive(Default)]
pub(crate) struct Batch {
    /// All instances, view after view.
    pub instances: Vec<Instance>,
    /// All draws, view after view.
    pub draws: Vec<Draw>,
    /// For each view, its range in `draws`.
    pub view_draws: Vec<Range<usize>>,
    scratch: Vec<(usize, Instance)>,
}

impl Batch {
    /// Fill the batch from `views` rendered at `res` pixels, adding convex-hull meshes to `meshes`.
    pub fn build(&mut self, meshes: &mut MeshLibrary, views: &[View<'_>], res: u32) {
        self.instances.clear();
        self.draws.clear();
        self.view_draws.clear();
        for view in views {
            let vp = view.camera.view_proj();
            let focal = res as f32 * 0.5 / (view.camera.fov_y_deg.to_radians() * 0.5).tan();
            self.scratch.clear();
            for p in view.primitives {
                if let Some((mesh, scale)) = mesh_of(meshes, p, &view.camera, focal) {
                    self.scratch.push((mesh, instance(vp, p, scale)));
                }
            }
            self.scratch.sort_by_key(|(mesh, _)| *mesh);
            let first_draw = self.draws.len();
            for (mesh, inst) in &self.scratch {
                let at = self.instances.len() as u32;
                let in_view = self.draws.len() > first_draw;
                match self.draws.last_mut() {
                    Some(d) if in_view && d.mesh == *mesh => d.instances.end = at + 1,
                    _ => self.draws.push(Draw { mesh: *mesh, instances: at..at + 1 }),
                }
                self.instances.push(*inst);
            }
            self.view_draws.push(first_draw..self.draws.len());
        }
    }
}

/// The mesh id and the local scale of a primitive's unit mesh; `None` for a degenerate hull.
fn mesh_of(meshes: &mut MeshLibrary, p: &Primitive, camera: &Camera, focal: f32) -> Option<(usize, Vec3)> {
    Some(match &p.shape {
        Shape::Cuboid { half } => (CUBE, half.abs()),
        Shape::Cylinder { half_height, radius } => {
            let (r, h) = (radius.abs(), half_height.abs());
            (CYLINDER[lod(camera, focal, p.pose.pos, r, r.max(h))], Vec3::new(r, r, h))
        }
        Shape::Ball { radius } => {
            let r = radius.abs();
            (SPHERE[lod(camera, focal, p.pose.pos, r, r)], Vec3::splat(r))
        }
        Shape::ConvexHull { points } => (meshes.hull(points)?, Vec3::ONE),
    })
}

/// Level of detail (0 = coarse) of a curved shape of `radius` and bounding `extent` centred at `pos`,
/// from its projected radius in pixels (`focal` = focal length in pixels).
fn lod(camera: &Camera, focal: f32, pos: Vec3, radius: f32, extent: f32) -> usize {
    let dist = (pos - camera.eye).length() - extent;
    let px = radius * focal / dist.max(camera.near.max(1e-6));
    if px < 4.0 {
        0
    } else if px < 20.0 {
        1
    } else {
        2
    }
}

/// The instance data of `p` drawn with a unit mesh scaled by `scale`.
fn instance(view_proj: Mat4, p: &Primitive, scale: Vec3) -> Instance {
    let model = Mat4::from_scale_rotation_translation(scale, p.pose.rot, p.pose.pos);
    let mvp = view_proj * model;
    // Inverse-transpose of R*S is R*S^-1 (the shader renormalises).
    let inv = Vec3::new(safe_recip(scale.x), safe_recip(scale.y), safe_recip(scale.z));
    let normal = Mat3::from_quat(p.pose.rot) * Mat3::from_diagonal(inv);
    let mut out = [0.0; 28];
    out[..16].copy_from_slice(&mvp.to_cols_array());
    for (k, col) in [normal.x_axis, normal.y_axis, normal.z_axis].iter().enumerate() {
        out[16 + 4 * k..19 + 4 * k].copy_from_slice(&col.to_array());
        out[19 + 4 * k] = p.color[k].clamp(0.0, 1.0);
    }
    out
}

/// The parts of an [`Instance`], as the vertex shader reads them: the MVP matrix, the world normal
/// matrix and the linear colour.
pub(crate) fn instance_parts(inst: &Instance) -> (Mat4, Mat3, Vec3) {
    let col = |k: usize| Vec3::new(inst[16 + 4 * k], inst[17 + 4 * k], inst[18 + 4 * k]);
    let color = Vec3::new(inst[19], inst[23], inst[27]);
    (Mat4::from_cols_slice(&inst[..16]), Mat3::from_cols(col(0), col(1), col(2)), color)
}

fn safe_recip(x: f32) -> f32 {
    if x > 1e-12 { 1.0 / x } else { 1e12 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::Pose;

    #[test]
    fn groups_by_mesh_within_each_view() {
        let cube = |x: f32| Primitive {
            shape: Shape::cuboid(0.1, 0.1, 0.1),
            pose: Pose::from_pos(Vec3::new(x, 0.0, 0.0)),
            color: [1.0, 0.0, 0.0],
        };
        let ball = Primitive { shape: Shape::Ball { radius: 0.1 }, pose: Pose::IDENTITY, color: [0.0; 3] };
        let prims = [cube(0.0), ball.clone(), cube(1.0)];
        let camera = Camera {
            eye: Vec3::new(1.0, 0.0, 0.0),
            target: Vec3::ZERO,
            up: Vec3::Z,
            fov_y_deg: 45.0,
            near: 0.01,
            far: 10.0,
        };
        let views = [View { primitives: &prims, camera }, View { primitives: &prims[1..2], camera }];
        let mut meshes = MeshLibrary::new();
        let mut batch = Batch::default();
        batch.build(&mut meshes, &views, 64);
        assert_eq!(batch.instances.len(), 4);
        assert_eq!(
            batch.draws,
            vec![
                Draw { mesh: CUBE, instances: 0..2 },
                Draw { mesh: SPHERE[1], instances: 2..3 },
                Draw { mesh: SPHERE[1], instances: 3..4 },
            ]
        );
        assert_eq!(batch.view_draws, vec![0..2, 2..3]);
    }
}
