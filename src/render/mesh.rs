//! CPU triangle meshes: generated primitives (unit box, unit cylinder, disk) and COLLADA (.dae)
//! meshes loaded once per process and cached by path, with their material colours baked into
//! the vertices.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};

use super::RenderError;

/// One vertex: position and normal in the mesh frame (metres), linear RGBA colour.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Vertex {
    pub position_m: [f32; 3],
    pub normal: [f32; 3],
    pub color: [f32; 4],
}

/// An indexed triangle list (counter-clockwise front faces).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MeshData {
    pub vertices: Vec<Vertex>,
    pub indices: Vec<u32>,
}

impl MeshData {
    pub fn triangle_count(&self) -> usize {
        self.indices.len() / 3
    }

    /// Axis-aligned bounds of the vertices in the mesh frame: (min, max), metres.
    pub fn bounds_m(&self) -> ([f32; 3], [f32; 3]) {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for v in &self.vertices {
            for k in 0..3 {
                lo[k] = lo[k].min(v.position_m[k]);
                hi[k] = hi[k].max(v.position_m[k]);
            }
        }
        (lo, hi)
    }

    fn push_quad(&mut self, corners: [[f32; 3]; 4], normal: [f32; 3]) {
        let base = self.vertices.len() as u32;
        for position_m in corners {
            self.vertices.push(Vertex {
                position_m,
                normal,
                color: [1.0; 4],
            });
        }
        self.indices
            .extend_from_slice(&[base, base + 1, base + 2, base, base + 2, base + 3]);
    }
}

/// The box [-1, 1]^3 (scale it by the half extents), flat-shaded, white.
pub fn unit_box() -> MeshData {
    let mut mesh = MeshData::default();
    // each face: its normal axis and sign; corners counter-clockwise seen from outside
    for axis in 0..3 {
        for sign in [1.0f32, -1.0] {
            let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
            let mut corners = [[0.0f32; 3]; 4];
            let pattern = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)];
            for (corner, (a, b)) in corners.iter_mut().zip(pattern) {
                corner[axis] = sign;
                corner[u] = a;
                corner[v] = b * sign;
            }
            let mut normal = [0.0; 3];
            normal[axis] = sign;
            mesh.push_quad(corners, normal);
        }
    }
    mesh
}

/// The cylinder of radius 1 along z from -1 to 1 (scale by radius, radius, half height), with
/// `segments` sides, smooth sides and flat caps, white.
pub fn unit_cylinder(segments: u32) -> MeshData {
    let segments = segments.max(3);
    let mut mesh = MeshData::default();
    let angle = |k: u32| std::f32::consts::TAU * k as f32 / segments as f32;
    // side: a ring of vertex pairs with radial normals
    for k in 0..=segments {
        let (s, c) = angle(k).sin_cos();
        for z in [-1.0, 1.0] {
            mesh.vertices.push(Vertex {
                position_m: [c, s, z],
                normal: [c, s, 0.0],
                color: [1.0; 4],
            });
        }
    }
    for k in 0..segments {
        let (b0, t0, b1, t1) = (2 * k, 2 * k + 1, 2 * k + 2, 2 * k + 3);
        mesh.indices.extend_from_slice(&[b0, b1, t1, b0, t1, t0]);
    }
    // caps: a centre vertex and a rim
    for z in [-1.0f32, 1.0] {
        let centre = mesh.vertices.len() as u32;
        mesh.vertices.push(Vertex {
            position_m: [0.0, 0.0, z],
            normal: [0.0, 0.0, z],
            color: [1.0; 4],
        });
        for k in 0..segments {
            let (s, c) = angle(k).sin_cos();
            mesh.vertices.push(Vertex {
                position_m: [c, s, z],
                normal: [0.0, 0.0, z],
                color: [1.0; 4],
            });
        }
        for k in 0..segments {
            let a = centre + 1 + k;
            let b = centre + 1 + (k + 1) % segments;
            if z > 0.0 {
                mesh.indices.extend_from_slice(&[centre, a, b]);
            } else {
                mesh.indices.extend_from_slice(&[centre, b, a]);
            }
        }
    }
    mesh
}

/// The disk of radius 1 in the z = 0 plane facing +z, white.
pub fn unit_disk(segments: u32) -> MeshData {
    let segments = segments.max(3);
    let mut mesh = MeshData::default();
    mesh.vertices.push(Vertex {
        position_m: [0.0; 3],
        normal: [0.0, 0.0, 1.0],
        color: [1.0; 4],
    });
    for k in 0..segments {
        let (s, c) = (std::f32::consts::TAU * k as f32 / segments as f32).sin_cos();
        mesh.vertices.push(Vertex {
            position_m: [c, s, 0.0],
            normal: [0.0, 0.0, 1.0],
            color: [1.0; 4],
        });
    }
    for k in 0..segments {
        mesh.indices
            .extend_from_slice(&[0, 1 + k, 1 + (k + 1) % segments]);
    }
    mesh
}

/// Loads a COLLADA file: every mesh in it, node transforms and units applied, each with its
/// material's diffuse colour (linear RGB) baked into its vertices; flat normals where the file
/// has none.
pub fn load_collada(path: &Path) -> Result<MeshData, RenderError> {
    let loader = mesh_loader::Loader::default();
    let scene = loader
        .load_collada(path)
        .map_err(|e| RenderError::Mesh(format!("{}: {e}", path.display())))?;
    let mut out = MeshData::default();
    for (mesh, material) in scene.meshes.iter().zip(&scene.materials) {
        let color = material.color.diffuse.unwrap_or([0.8, 0.8, 0.8, 1.0]);
        let base = out.vertices.len() as u32;
        let has_normals = mesh.normals.len() == mesh.vertices.len();
        for (k, p) in mesh.vertices.iter().enumerate() {
            out.vertices.push(Vertex {
                position_m: *p,
                normal: if has_normals {
                    mesh.normals[k]
                } else {
                    [0.0, 0.0, 1.0]
                },
                color,
            });
        }
        for face in &mesh.faces {
            if face.iter().all(|&i| (i as usize) < mesh.vertices.len()) {
                out.indices.extend(face.iter().map(|&i| base + i));
            }
        }
        if !has_normals {
            flat_normals(&mut out, base);
        }
    }
    if out.indices.is_empty() {
        return Err(RenderError::Mesh(format!(
            "{}: no triangles in the file",
            path.display()
        )));
    }
    Ok(out)
}

/// Replaces the normals of vertices from `first_vertex` on by their triangles' face normals
/// (accumulated per shared vertex).
fn flat_normals(mesh: &mut MeshData, first_vertex: u32) {
    let mut sums = vec![[0.0f32; 3]; mesh.vertices.len() - first_vertex as usize];
    for tri in mesh.indices.chunks_exact(3) {
        if tri.iter().any(|&i| i < first_vertex) {
            continue;
        }
        let p = |i: u32| mesh.vertices[i as usize].position_m;
        let (a, b, c) = (p(tri[0]), p(tri[1]), p(tri[2]));
        let e1 = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let e2 = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        let n = [
            e1[1] * e2[2] - e1[2] * e2[1],
            e1[2] * e2[0] - e1[0] * e2[2],
            e1[0] * e2[1] - e1[1] * e2[0],
        ];
        for &i in tri {
            let s = &mut sums[(i - first_vertex) as usize];
            for k in 0..3 {
                s[k] += n[k];
            }
        }
    }
    for (v, n) in mesh.vertices[first_vertex as usize..].iter_mut().zip(sums) {
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        if len > 0.0 {
            v.normal = [n[0] / len, n[1] / len, n[2] / len];
        }
    }
}

/// Merges vertices with the same position and colour (COLLADA files repeat them per face),
/// averaging their normals, and drops triangles that became degenerate.
pub fn weld(mesh: &MeshData) -> MeshData {
    let mut index_of: HashMap<([u32; 3], [u32; 4]), u32> =
        HashMap::with_capacity(mesh.vertices.len());
    let mut out = MeshData::default();
    let mut normal_sums: Vec<[f32; 3]> = Vec::new();
    let remap: Vec<u32> = mesh
        .vertices
        .iter()
        .map(|v| {
            let key = (v.position_m.map(f32::to_bits), v.color.map(f32::to_bits));
            let index = *index_of.entry(key).or_insert_with(|| {
                out.vertices.push(*v);
                normal_sums.push([0.0; 3]);
                (out.vertices.len() - 1) as u32
            });
            let sum = &mut normal_sums[index as usize];
            for k in 0..3 {
                sum[k] += v.normal[k];
            }
            index
        })
        .collect();
    for (v, n) in out.vertices.iter_mut().zip(normal_sums) {
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        if len > 1e-12 {
            v.normal = [n[0] / len, n[1] / len, n[2] / len];
        }
    }
    for tri in mesh.indices.chunks_exact(3) {
        let [a, b, c] = [0, 1, 2].map(|k| remap[tri[k] as usize]);
        if a != b && b != c && a != c {
            out.indices.extend_from_slice(&[a, b, c]);
        }
    }
    out
}

/// A welded mesh reduced to about `triangle_fraction` of its triangles by quadric edge
/// collapse (meshoptimizer), stopping early where the error would exceed `max_relative_error`
/// of the mesh's extent; material borders are kept; unused vertices are dropped and triangles
/// ordered for the vertex cache.
pub fn simplify(welded: &MeshData, triangle_fraction: f32, max_relative_error: f32) -> MeshData {
    let target_indices =
        ((welded.indices.len() as f32 * triangle_fraction) as usize / 3).max(1) * 3;
    let vertex_bytes: &[u8] = bytemuck::cast_slice(&welded.vertices);
    let Ok(adapter) =
        meshopt::VertexDataAdapter::new(vertex_bytes, std::mem::size_of::<Vertex>(), 0)
    else {
        return welded.clone();
    };
    let indices = meshopt::simplify(
        &welded.indices,
        &adapter,
        target_indices,
        max_relative_error,
        meshopt::SimplifyOptions::None,
        None,
    );
    // keep only the vertices still referenced
    let mut new_index = vec![u32::MAX; welded.vertices.len()];
    let mut out = MeshData::default();
    for &i in &indices {
        if new_index[i as usize] == u32::MAX {
            new_index[i as usize] = out.vertices.len() as u32;
            out.vertices.push(welded.vertices[i as usize]);
        }
        out.indices.push(new_index[i as usize]);
    }
    out.indices = meshopt::optimize_vertex_cache(&out.indices, out.vertices.len());
    out
}

/// How finely a loaded mesh is kept.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Detail {
    /// Fraction of the file's triangles kept (1 keeps them all, welded).
    pub triangle_fraction: f32,
    /// Largest simplification error, relative to the mesh's extent.
    pub max_relative_error: f32,
}

/// The monitor view's detail: about a fifth of the Panda's 134k triangles, errors under 0.2 %.
pub const FINE_DETAIL: Detail = Detail {
    triangle_fraction: 0.2,
    max_relative_error: 0.002,
};
/// Small images (84x84 observations) and the shadow map: about 1.2 % of the triangles (2.8k
/// for the whole arm), errors under 2 % of each link's size (under 3 mm: a fifth of an 84x84
/// agentview pixel).
pub const COARSE_DETAIL: Detail = Detail {
    triangle_fraction: 0.012,
    max_relative_error: 0.02,
};

type CacheKey = (PathBuf, u32, u32);

/// Process-wide cache of loaded meshes: each file is parsed (and each detail level derived)
/// once, however many scenes use it.
fn cache() -> &'static Mutex<HashMap<CacheKey, Arc<MeshData>>> {
    static CACHE: OnceLock<Mutex<HashMap<CacheKey, Arc<MeshData>>>> = OnceLock::new();
    CACHE.get_or_init(|| Mutex::new(HashMap::new()))
}

/// A COLLADA file at a detail level, through the process-wide cache.
pub fn load_collada_cached(path: &Path, detail: Detail) -> Result<Arc<MeshData>, RenderError> {
    let key = (
        path.to_path_buf(),
        detail.triangle_fraction.to_bits(),
        detail.max_relative_error.to_bits(),
    );
    if let Some(mesh) = cache()
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
        .get(&key)
    {
        return Ok(Arc::clone(mesh));
    }
    let welded = weld(&load_collada(path)?);
    let mesh = Arc::new(if detail.triangle_fraction >= 1.0 {
        welded
    } else {
        simplify(&welded, detail.triangle_fraction, detail.max_relative_error)
    });
    cache()
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
        .insert(key, Arc::clone(&mesh));
    Ok(mesh)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn signed_volume(mesh: &MeshData) -> f32 {
        mesh.indices
            .chunks_exact(3)
            .map(|t| {
                let [a, b, c] = [0, 1, 2].map(|k| mesh.vertices[t[k] as usize].position_m);
                (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                    + a[2] * (b[0] * c[1] - b[1] * c[0]))
                    / 6.0
            })
            .sum()
    }

    #[test]
    fn panda_meshes_face_outwards_at_both_details_so_back_faces_can_be_culled() {
        let dir = crate::model::assets_dir().join("panda_urdf/meshes/visual");
        let mut files: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        assert_eq!(files.len(), 10);
        for file in files {
            let full = weld(&load_collada(&file).unwrap());
            let full_volume = signed_volume(&full);
            assert!(full_volume > 0.0, "{}: {full_volume}", file.display());
            for detail in [FINE_DETAIL, COARSE_DETAIL] {
                let mesh = load_collada_cached(&file, detail).unwrap();
                assert!(mesh.triangle_count() <= full.triangle_count());
                // the simplified shell keeps the enclosed volume within 20 % (the coarse hand,
                // 171 triangles, loses 14 %)
                let volume = signed_volume(&mesh);
                assert!(
                    (volume / full_volume - 1.0).abs() < 0.2,
                    "{}: {volume} vs {full_volume}",
                    file.display()
                );
            }
        }
    }

    #[test]
    fn primitives_are_closed_and_face_outwards() {
        // a positive signed volume means counter-clockwise faces seen from outside
        let cube = unit_box();
        assert_eq!(cube.triangle_count(), 12);
        assert!((signed_volume(&cube) - 8.0).abs() < 1e-5);
        let cylinder = unit_cylinder(64);
        let exact = 2.0 * std::f32::consts::PI;
        let polygon = 2.0 * 64.0 * 0.5 * (std::f32::consts::TAU / 64.0).sin();
        assert!((signed_volume(&cylinder) - polygon).abs() < 1e-4);
        assert!(polygon < exact && polygon > 0.99 * exact);
        let disk = unit_disk(16);
        assert_eq!(disk.triangle_count(), 16);
        for t in disk.indices.chunks_exact(3) {
            let [a, b, c] = [0, 1, 2].map(|k| disk.vertices[t[k] as usize].position_m);
            let z = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
            assert!(z > 0.0);
        }
    }
}
