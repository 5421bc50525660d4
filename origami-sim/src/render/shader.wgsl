// One pipeline family for every frame of a batch: per-frame projection and light in a
// dynamically offset uniform, per-instance camera_from_mesh matrices in a vertex buffer.
// Triangle meshes go through vs_main/fs_main; spheres (ellipsoids), cylinders and capsules
// through vs_shape/fs_shape, which draw the back faces of the shape's bounding box and
// intersect each pixel's ray with the exact surface (depth and normal in closed form, a
// handful of triangles per shape whatever its size).

struct Frame {
    // clip_from_camera built from the pinhole intrinsics (reverse-Z, infinite far plane).
    proj: mat4x4<f32>,
    // Unit direction towards the light, camera frame.
    light: vec4<f32>,
    // x: ambient, y: diffuse weight, z: near plane distance (m).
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
    // Analytic shapes: x = kind (0 unit sphere, 1 unit cylinder along y, 2 capsule of unit
    // radius along y), y = the capsule's half-height over its radius.
    @location(8) shape: vec4<f32>,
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

struct ShapeOut {
    @builtin(position) clip: vec4<f32>,
    // Camera-frame point of the bounding box's surface (the ray through it starts at the
    // camera's centre, the origin).
    @location(0) cam: vec3<f32>,
    // The same point in the shape's unscaled frame.
    @location(1) local: vec3<f32>,
    // The camera's centre in the shape's frame.
    @location(2) @interpolate(flat) eye: vec3<f32>,
    @location(3) @interpolate(flat) colour: vec4<f32>,
    @location(4) @interpolate(flat) shape: vec4<f32>,
    @location(5) @interpolate(flat) m0: vec3<f32>,
    @location(6) @interpolate(flat) m1: vec3<f32>,
    @location(7) @interpolate(flat) m2: vec3<f32>,
    @location(8) @interpolate(flat) normal_scale: vec3<f32>,
};

@vertex
fn vs_shape(v: VertexIn) -> ShapeOut {
    // The unit cube, stretched along y to a capsule's length.
    var local = v.position;
    if (v.shape.x > 1.5) {
        local.y = local.y * (v.shape.y + 1.0);
    }
    let m = mat4x4<f32>(v.m0, v.m1, v.m2, v.m3);
    let cam = m * vec4<f32>(local, 1.0);
    var out: ShapeOut;
    out.clip = frame.proj * cam;
    out.cam = cam.xyz;
    out.local = local;
    // M = [R S | t]: the camera's centre maps to -S^-1 R^T t = -S^-2 (R S)^T t.
    let t = v.m3.xyz;
    out.eye = -vec3<f32>(dot(v.m0.xyz, t), dot(v.m1.xyz, t), dot(v.m2.xyz, t)) * v.normal_scale.xyz;
    out.colour = v.colour;
    out.shape = v.shape;
    out.m0 = v.m0.xyz;
    out.m1 = v.m1.xyz;
    out.m2 = v.m2.xyz;
    out.normal_scale = v.normal_scale.xyz;
    return out;
}

// No hit.
const MISS: f32 = 3.0e38;

// Entry parameter of the ray o + t d into the sphere of unit radius about c, or MISS.
fn hit_sphere(o: vec3<f32>, d: vec3<f32>, c: vec3<f32>) -> f32 {
    let oc = o - c;
    let a = dot(d, d);
    let b = dot(oc, d);
    let disc = b * b - a * (dot(oc, oc) - 1.0);
    if (disc < 0.0) {
        return MISS;
    }
    return (-b - sqrt(disc)) / a;
}

// Entry parameter into the side of the unit-radius cylinder about the y axis, |y| <= h.
fn hit_side(o: vec3<f32>, d: vec3<f32>, h: f32) -> f32 {
    let a = d.x * d.x + d.z * d.z;
    let b = o.x * d.x + o.z * d.z;
    let disc = b * b - a * (o.x * o.x + o.z * o.z - 1.0);
    if (a <= 0.0 || disc < 0.0) {
        return MISS;
    }
    let t = (-b - sqrt(disc)) / a;
    if (abs(o.y + t * d.y) > h) {
        return MISS;
    }
    return t;
}

// Parameter where the ray crosses the plane y = y0 inside the unit disc, or MISS.
fn hit_cap(o: vec3<f32>, d: vec3<f32>, y0: f32) -> f32 {
    if (d.y == 0.0) {
        return MISS;
    }
    let t = (y0 - o.y) / d.y;
    let p = o + t * d;
    if (p.x * p.x + p.z * p.z > 1.0) {
        return MISS;
    }
    return t;
}

// The nearer of two entries in front of the camera (t > 0).
fn nearer(a: f32, b: f32) -> f32 {
    if (b > 0.0 && b < a) {
        return b;
    }
    return a;
}

@fragment
fn fs_shape(in: ShapeOut) -> ShapeFragment {
    let o = in.eye;
    let d = in.local - in.eye;
    let kind = in.shape.x;
    var t = MISS;
    var on_cap = false;
    if (kind < 0.5) {
        t = nearer(t, hit_sphere(o, d, vec3<f32>(0.0)));
    } else if (kind < 1.5) {
        let side = nearer(MISS, hit_side(o, d, 1.0));
        let cap = nearer(nearer(MISS, hit_cap(o, d, 1.0)), hit_cap(o, d, -1.0));
        on_cap = cap < side;
        t = min(side, cap);
    } else {
        let h = in.shape.y;
        t = nearer(t, hit_side(o, d, h));
        t = nearer(t, hit_sphere(o, d, vec3<f32>(0.0, h, 0.0)));
        t = nearer(t, hit_sphere(o, d, vec3<f32>(0.0, -h, 0.0)));
    }
    // The camera-frame ray is t * cam (the camera's centre is the origin).
    let z = t * in.cam.z;
    if (t >= MISS || z < frame.params.z) {
        discard;
    }
    let p = o + t * d;
    var n_local = p;
    if (kind > 1.5) {
        n_local = p - vec3<f32>(0.0, clamp(p.y, -in.shape.y, in.shape.y), 0.0);
    } else if (on_cap) {
        n_local = vec3<f32>(0.0, sign(p.y), 0.0);
    } else if (kind > 0.5) {
        n_local = vec3<f32>(p.x, 0.0, p.z);
    }
    let n = normalize(mat3x3<f32>(in.m0, in.m1, in.m2) * (n_local * in.normal_scale));
    let lambert = max(dot(n, frame.light.xyz), 0.0);
    let shade = frame.params.x + frame.params.y * lambert;
    var out: ShapeFragment;
    out.colour = vec4<f32>(clamp(in.colour.rgb * shade, vec3<f32>(0.0), vec3<f32>(1.0)), in.colour.a);
    out.depth_bits = bitcast<u32>(z);
    // Reverse-Z as the projection: near / z.
    out.depth = frame.params.z / z;
    return out;
}

struct ShapeFragment {
    @location(0) colour: vec4<f32>,
    @location(1) depth_bits: u32,
    @builtin(frag_depth) depth: f32,
};
