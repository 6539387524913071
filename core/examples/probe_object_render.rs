//! temporary render check (to be deleted)
use regen_core::render::{Renderer, View};
use regen_core::suites::*;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let suite: Suite = args[1].parse().unwrap();
    let t: usize = args[2].parse().unwrap();
    let at: Vec<u32> = args[3].split(',').map(|s| s.parse().unwrap()).collect();
    let mut r = pollster::block_on(Renderer::new(256)).unwrap();
    let task = suite.task(TaskId(t)).unwrap();
    let init = suite.init_state(TaskId(t), Split::Train, 0).unwrap();
    let mut w = task.build_world(init);
    let mut ex = task.expert(&w, 1, 1.0);
    for step in 0..=*at.iter().max().unwrap() {
        if at.contains(&step) {
            let p = w.primitives();
            let im = r.render_blocking(&[View { primitives: &p, camera: w.agentview_camera() }, View { primitives: &p, camera: w.wrist_camera() }]).unwrap();
            let img = im[0].hconcat(&im[1]);
            let mut out = format!("P6\n{} {}\n255\n", img.width, img.height).into_bytes();
            out.extend(&img.data);
            std::fs::write(format!("/tmp/r_{suite}_{t}_{step}.ppm"), out).unwrap();
        }
        let a = ex.act(&w);
        w.step(&a);
    }
}
