// One pipeline family for every frame of a batch: per-frame projection and light in a
// dynamically offset uniform, per-instance camera_from_mesh matrices in a vertex buffer.

struct Frame {
    // clip_from_camera built from the pinhole intrinsics (reverse-Z, infinite far plane).
    proj: mat4x4<f32>,
    // Unit direction towards the light, camera frame.
    light: vec4<f32>,
    // x: ambient, y: diffuse weight.
    params: vec4<f32>,
};

@group(0) @binding(0) var<uniform> frame: Frame;

struct VertexIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    // camera_from_mesh with the instance's scale folded in, by columns.
    @location(2) m0: vec4<f32>,
    @location(3) m1: vec4<f32>,
    @location(4) m2: vec4<f32>,
    @location(5) m3: vec4<f32>,
    @location(6) colour: vec4<f32>,
    // 1 / scale^2 per axis: turns M's upper 3x3 into the normal matrix (M^-T = R S^-1).
    @location(7) normal_scale: vec4<f32>,
};

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) cam: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) colour: vec4<f32>,
};

@vertex
fn vs_main(v: VertexIn) -> VertexOut {
    let m = mat4x4<f32>(v.m0, v.m1, v.m2, v.m3);
    let cam = m * vec4<f32>(v.position, 1.0);
    var out: VertexOut;
    out.clip = frame.proj * cam;
    out.cam = cam.xyz;
    out.normal = mat3x3<f32>(v.m0.xyz, v.m1.xyz, v.m2.xyz) * (v.normal * v.normal_scale.xyz);
    out.colour = v.colour;
    return out;
}

struct FragmentOut {
    @location(0) colour: vec4<f32>,
    // The camera-frame z of the surface at the pixel centre, metres, as f32 bits (an integer
    // target works on every backend, GL included; 0 bits = 0.0 = no surface).
    @location(1) depth_bits: u32,
};

@fragment
fn fs_main(in: VertexOut, @builtin(front_facing) front: bool) -> FragmentOut {
    var n = normalize(in.normal);
    if (!front) {
        n = -n;
    }
    let lambert = max(dot(n, frame.light.xyz), 0.0);
    let shade = frame.params.x + frame.params.y * lambert;
    var out: FragmentOut;
    out.colour = vec4<f32>(clamp(in.colour.rgb * shade, vec3<f32>(0.0), vec3<f32>(1.0)), in.colour.a);
    out.depth_bits = bitcast<u32>(in.cam.z);
    return out;
}
