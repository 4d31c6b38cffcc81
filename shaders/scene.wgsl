//! The scene shader: a depth-only pass from the key light (the shadow map), then lit, shadowed
//! surfaces (Blinn-Phong key light, a fill light and a sky/ground ambient), unlit overlays (the
//! pointing cue) and a checkered floor. World units are metres; colours are linear RGB.

// One camera: clip_from_world, and the eye position in the world frame.
struct Camera {
    clip_from_world: mat4x4<f32>,
    eye_world: vec4<f32>,
};

// The key light: light_clip_from_world (orthographic), the unit direction towards the light
// (world frame), its colour, the fill light's direction and colour, and the ambient terms.
struct Light {
    light_clip_from_world: mat4x4<f32>,
    to_key_world: vec4<f32>,
    key_color: vec4<f32>,
    to_fill_world: vec4<f32>,
    fill_color: vec4<f32>,
    sky_ambient: vec4<f32>,
    ground_ambient: vec4<f32>,
    // x: shadow-map texel size in uv units, y: normal offset in metres (the light's clip space
    // is orthographic: w = 1)
    shadow_params: vec4<f32>,
};

@group(0) @binding(0) var<uniform> camera: Camera;
@group(1) @binding(0) var<uniform> light: Light;
@group(1) @binding(1) var shadow_map: texture_depth_2d;
@group(1) @binding(2) var shadow_sampler: sampler_comparison;

struct VertexIn {
    @location(0) position_local: vec3<f32>,
    @location(1) normal_local: vec3<f32>,
    @location(2) color: vec4<f32>,
};

// Per draw: world_from_local (columns), the normal matrix (inverse transpose, columns), the
// colour multiplier and flags (x: lit, y: checker pattern, z: receives shadows, w: four
// shadow taps instead of one, for the robot's curved surfaces).
struct InstanceIn {
    @location(3) model_0: vec4<f32>,
    @location(4) model_1: vec4<f32>,
    @location(5) model_2: vec4<f32>,
    @location(6) model_3: vec4<f32>,
    @location(7) normal_0: vec4<f32>,
    @location(8) normal_1: vec4<f32>,
    @location(9) normal_2: vec4<f32>,
    @location(10) color: vec4<f32>,
    @location(11) flags: vec4<f32>,
};

// Colours and flags are constant over a triangle (one material per mesh section): flat.
struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) position_world: vec3<f32>,
    @location(1) normal_world: vec3<f32>,
    @location(2) @interpolate(flat) color: vec4<f32>,
    @location(3) @interpolate(flat) flags: vec4<f32>,
    // the point, pushed off its surface by the normal offset, in the key light's clip space
    @location(4) light_clip: vec3<f32>,
};

fn world_from_local(instance: InstanceIn) -> mat4x4<f32> {
    return mat4x4<f32>(instance.model_0, instance.model_1, instance.model_2, instance.model_3);
}

@vertex
fn vs_shadow(vertex: VertexIn, instance: InstanceIn) -> @builtin(position) vec4<f32> {
    let position_world = world_from_local(instance) * vec4<f32>(vertex.position_local, 1.0);
    return light.light_clip_from_world * position_world;
}

@vertex
fn vs_main(vertex: VertexIn, instance: InstanceIn) -> VertexOut {
    let position_world = world_from_local(instance) * vec4<f32>(vertex.position_local, 1.0);
    let normal_from_local = mat3x3<f32>(instance.normal_0.xyz, instance.normal_1.xyz, instance.normal_2.xyz);
    var out: VertexOut;
    out.clip = camera.clip_from_world * position_world;
    out.position_world = position_world.xyz;
    out.normal_world = normal_from_local * vertex.normal_local;
    out.color = vertex.color * instance.color;
    out.flags = instance.flags;
    let offset_world = position_world.xyz + normalize(out.normal_world) * light.shadow_params.y;
    out.light_clip = (light.light_clip_from_world * vec4<f32>(offset_world, 1.0)).xyz;
    return out;
}

// Fraction of the key light reaching a point given in the light's clip space (orthographic:
// no division): one bilinear comparison tap (2x2 texels), or four (4x4 texels) where `soft`.
fn key_visibility(light_clip: vec3<f32>, soft: bool) -> f32 {
    let uv = vec2<f32>(light_clip.x * 0.5 + 0.5, 0.5 - light_clip.y * 0.5);
    if (uv.x <= 0.0 || uv.x >= 1.0 || uv.y <= 0.0 || uv.y >= 1.0 || light_clip.z >= 1.0) {
        return 1.0;
    }
    if (!soft) {
        return textureSampleCompareLevel(shadow_map, shadow_sampler, uv, light_clip.z);
    }
    let texel = light.shadow_params.x;
    var lit = 0.0;
    lit += textureSampleCompareLevel(shadow_map, shadow_sampler, uv + vec2<f32>(-texel, -texel), light_clip.z);
    lit += textureSampleCompareLevel(shadow_map, shadow_sampler, uv + vec2<f32>(texel, -texel), light_clip.z);
    lit += textureSampleCompareLevel(shadow_map, shadow_sampler, uv + vec2<f32>(-texel, texel), light_clip.z);
    lit += textureSampleCompareLevel(shadow_map, shadow_sampler, uv + vec2<f32>(texel, texel), light_clip.z);
    return lit * 0.25;
}

@fragment
fn fs_main(in: VertexOut) -> @location(0) vec4<f32> {
    var albedo = in.color.rgb;
    if (in.flags.x < 0.5) {
        // unlit overlay (the pointing cue)
        return vec4<f32>(albedo, 1.0);
    }
    if (in.flags.y > 0.5) {
        // 0.25 m checker squares on the floor
        let cell = floor(in.position_world.xy / 0.25);
        let parity = (i32(cell.x) + i32(cell.y)) & 1;
        albedo = albedo * select(1.0, 0.78, parity == 1);
    }
    var normal = normalize(in.normal_world);
    let to_eye = normalize(camera.eye_world.xyz - in.position_world);
    // two-sided: meshes with open edges seen from behind still shade as front faces
    if (dot(normal, to_eye) < 0.0) {
        normal = -normal;
    }
    let to_key = light.to_key_world.xyz;
    let key_diffuse = max(dot(normal, to_key), 0.0);
    // surfaces turned away from the key light need no shadow lookup
    var visibility = 1.0;
    if (in.flags.z > 0.5 && key_diffuse > 0.0) {
        visibility = key_visibility(in.light_clip, in.flags.w > 0.5);
    }
    let half_vector = normalize(to_key + to_eye);
    // (n.h)^32: five squarings are cheaper than pow on a software rasteriser
    var specular = max(dot(normal, half_vector), 0.0);
    specular = specular * specular;
    specular = specular * specular;
    specular = specular * specular;
    specular = specular * specular;
    specular = specular * specular;
    let key_specular = specular * 0.15;
    let fill_diffuse = max(dot(normal, light.to_fill_world.xyz), 0.0);
    let sky_weight = 0.5 + 0.5 * normal.z;
    let ambient = mix(light.ground_ambient.rgb, light.sky_ambient.rgb, sky_weight);
    let color = albedo * (ambient + light.fill_color.rgb * fill_diffuse + light.key_color.rgb * key_diffuse * visibility)
        + light.key_color.rgb * key_specular * visibility;
    return vec4<f32>(color, 1.0);
}
