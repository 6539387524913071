//! The CPU engine: the same instanced draws as the GPU engine ([`Batch`]), run by the rasteriser of
//! [`super::triangle`] on the CPU, one view per task (rayon). No graphics driver, no read-back, and
//! the same pixels on every machine.

use glam::{Vec3, Vec4};
use rayon::prelude::*;

use super::batch::{Batch, Instance, instance_parts};
use super::mesh::MeshLibrary;
use super::renderer::BACKGROUND;
use super::shade::unorm8;
use super::triangle::{ClipVertex, OUTSIDE, Target};
use crate::data::Image;

/// Draw every view of `batch` (`views` of them) at `res` pixels.
pub(crate) fn render(meshes: &MeshLibrary, batch: &Batch, views: usize, res: u32) -> Vec<Image> {
    let background = BACKGROUND.map(|c| unorm8(c as f32));
    (0..views)
        .into_par_iter()
        .map_init(
            || (Vec::new(), Target::new(res as usize)),
            |(scratch, target), i| {
                target.clear();
                for draw in &batch.draws[batch.view_draws[i].clone()] {
                    for inst in &batch.instances[draw.instances.start as usize..draw.instances.end as usize] {
                        draw_instance(target, scratch, meshes, draw.mesh, inst);
                    }
                }
                Image { width: res, height: res, data: target.resolve(background) }
            },
        )
        .collect()
}

/// The vertex stage of one instance (into `scratch`), then its triangles.
fn draw_instance(
    target: &mut Target,
    scratch: &mut Vec<ClipVertex>,
    meshes: &MeshLibrary,
    mesh: usize,
    inst: &Instance,
) {
    let (mvp, nrm, color) = instance_parts(inst);
    let range = meshes.ranges[mesh];
    let first = range.first_vertex as usize;
    scratch.clear();
    let vertices = &meshes.vertices[first..first + range.vertex_count as usize];
    let mut all = OUTSIDE;
    scratch.extend(vertices.iter().map(|v| {
        let c = ClipVertex::new(mvp * Vec4::new(v[0], v[1], v[2], 1.0), nrm * Vec3::new(v[3], v[4], v[5]));
        all &= c.code;
        c
    }));
    // The whole instance is beyond one side of the view volume.
    if all != 0 {
        return;
    }
    let first_index = range.first_index as usize;
    let indices = &meshes.indices[first_index..first_index + range.index_count as usize];
    for tri in indices.chunks_exact(3) {
        let v = |k: usize| scratch[tri[k] as usize - first];
        target.draw([v(0), v(1), v(2)], color);
    }
}
