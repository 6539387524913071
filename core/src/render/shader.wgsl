// ReGen off-screen renderer: instanced meshes, Lambert shading with ambient + two directional lights.
// World frame is z-up. Colours are linear RGB written to an Rgba8Unorm target (no sRGB encoding).

struct VsIn {
    @location(0) pos: vec3<f32>,
    @location(1) normal: vec3<f32>,
    // Per instance: the model-view-projection matrix (columns).
    @location(2) mvp0: vec4<f32>,
    @location(3) mvp1: vec4<f32>,
    @location(4) mvp2: vec4<f32>,
    @location(5) mvp3: vec4<f32>,
    // Per instance: the world normal matrix (columns, xyz) with the colour in w.
    @location(6) nrm0: vec4<f32>,
    @location(7) nrm1: vec4<f32>,
    @location(8) nrm2: vec4<f32>,
};

struct VsOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) normal: vec3<f32>,
    @location(1) @interpolate(flat) color: vec3<f32>,
};

// The lighting constants come from `shade.rs` (the CPU engine shades with the same numbers).
const AMBIENT: f32 = {AMBIENT};
const KEY_DIR: vec3<f32> = {KEY_DIR};
const KEY: f32 = {KEY};
const FILL_DIR: vec3<f32> = {FILL_DIR};
const FILL: f32 = {FILL};

@vertex
fn vs_main(v: VsIn) -> VsOut {
    let mvp = mat4x4<f32>(v.mvp0, v.mvp1, v.mvp2, v.mvp3);
    let nrm = mat3x3<f32>(v.nrm0.xyz, v.nrm1.xyz, v.nrm2.xyz);
    var out: VsOut;
    out.clip = mvp * vec4<f32>(v.pos, 1.0);
    out.normal = nrm * v.normal;
    out.color = vec3<f32>(v.nrm0.w, v.nrm1.w, v.nrm2.w);
    return out;
}

@fragment
fn fs_main(f: VsOut) -> @location(0) vec4<f32> {
    let n = normalize(f.normal);
    let shade = AMBIENT + KEY * max(dot(n, KEY_DIR), 0.0) + FILL * max(dot(n, FILL_DIR), 0.0);
    return vec4<f32>(min(f.color * shade, vec3<f32>(1.0)), 1.0);
}
