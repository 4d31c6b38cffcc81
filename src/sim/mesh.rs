//! STL loading for collision meshes: binary and ASCII files, vertices in metres after scaling.

use std::path::Path;

use rapier3d::math::Vector;

use super::SimError;

/// The vertices of every triangle in an STL file, scaled per axis (duplicates kept: a convex hull
/// does not need the connectivity).
pub(crate) fn load_stl_vertices(path: &Path, scale: [f64; 3]) -> Result<Vec<[f64; 3]>, SimError> {
    let bytes = std::fs::read(path)
        .map_err(|e| SimError::Mesh(format!("cannot read {}: {e}", path.display())))?;
    let vertices =
        parse_stl(&bytes).map_err(|e| SimError::Mesh(format!("{}: {e}", path.display())))?;
    Ok(vertices
        .into_iter()
        .map(|v| [v[0] * scale[0], v[1] * scale[1], v[2] * scale[2]])
        .collect())
}

/// Parses STL bytes: binary when the size matches the triangle count in the header, else ASCII.
fn parse_stl(bytes: &[u8]) -> Result<Vec<[f64; 3]>, String> {
    if bytes.len() >= 84 {
        let count = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
        if count.checked_mul(50).and_then(|n| n.checked_add(84)) == Some(bytes.len()) {
            return Ok(parse_binary(&bytes[84..], count));
        }
    }
    let text =
        std::str::from_utf8(bytes).map_err(|_| "neither binary nor ASCII STL".to_string())?;
    parse_ascii(text)
}

fn parse_binary(body: &[u8], count: usize) -> Vec<[f64; 3]> {
    let mut vertices = Vec::with_capacity(count * 3);
    for triangle in body.chunks_exact(50).take(count) {
        // 12 bytes of normal, then three vertices of three little-endian f32 each
        for corner in 0..3 {
            let mut v = [0.0; 3];
            for (axis, value) in v.iter_mut().enumerate() {
                let at = 12 + corner * 12 + axis * 4;
                let raw = [
                    triangle[at],
                    triangle[at + 1],
                    triangle[at + 2],
                    triangle[at + 3],
                ];
                *value = f64::from(f32::from_le_bytes(raw));
            }
            vertices.push(v);
        }
    }
    vertices
}

fn parse_ascii(text: &str) -> Result<Vec<[f64; 3]>, String> {
    let mut vertices = Vec::new();
    for line in text.lines() {
        let mut words = line.split_whitespace();
        if words.next() != Some("vertex") {
            continue;
        }
        let mut v = [0.0; 3];
        for value in &mut v {
            *value = words
                .next()
                .and_then(|w| w.parse::<f64>().ok())
                .ok_or_else(|| format!("bad vertex line: {line}"))?;
        }
        vertices.push(v);
    }
    if vertices.is_empty() {
        return Err("no vertices".to_string());
    }
    Ok(vertices)
}

/// At most this many vertices per robot collision hull. The Panda's collision meshes have hulls
/// of 102-152 vertices; every physics step computes each moving hull's bounding box and every
/// contact query its support points by scanning the vertices, so the hulls are thinned (the
/// thinned hull lies inside the full one; `thinned_hulls_stay_close_to_the_full_ones` bounds
/// the difference).
pub(crate) const MAX_HULL_VERTICES: usize = 48;

/// The vertices of the convex hull of `points`, thinned to at most `max_vertices` by
/// farthest-point sampling (starting from the vertex farthest from the centroid). `None` for a
/// degenerate point set.
pub(crate) fn hull_vertices(points: &[Vector], max_vertices: usize) -> Option<Vec<Vector>> {
    let (vertices, _) = rapier3d::parry::transformation::try_convex_hull(points).ok()?;
    if vertices.len() <= max_vertices.max(4) {
        return Some(vertices);
    }
    let centroid = vertices.iter().copied().sum::<Vector>() / vertices.len() as f32;
    let first = (0..vertices.len()).max_by(|&a, &b| {
        (vertices[a] - centroid)
            .length_squared()
            .total_cmp(&(vertices[b] - centroid).length_squared())
    })?;
    let mut chosen = vec![vertices[first]];
    let mut distance: Vec<f32> = vertices
        .iter()
        .map(|v| (*v - vertices[first]).length_squared())
        .collect();
    while chosen.len() < max_vertices {
        let (next, _) = distance
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))?;
        let picked = vertices[next];
        chosen.push(picked);
        for (d, v) in distance.iter_mut().zip(&vertices) {
            *d = d.min((*v - picked).length_squared());
        }
    }
    Some(chosen)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn binary_and_ascii_stl_parse_to_the_same_triangle() {
        let corners = [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.5, 0.25]];
        let mut binary = vec![0u8; 80];
        binary.extend_from_slice(&1u32.to_le_bytes());
        binary.extend_from_slice(&[0u8; 12]);
        for c in &corners {
            for x in c {
                binary.extend_from_slice(&x.to_le_bytes());
            }
        }
        binary.extend_from_slice(&[0u8; 2]);
        let ascii = "solid t\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 1 0 0\n   \
                     vertex 0 0.5 0.25\n  endloop\n endfacet\nendsolid t\n";
        let from_binary = parse_stl(&binary).unwrap();
        let from_ascii = parse_stl(ascii.as_bytes()).unwrap();
        assert_eq!(from_binary, from_ascii);
        assert_eq!(from_binary[2], [0.0, 0.5, 0.25]);
        assert!(parse_stl(b"garbage").is_err());
    }

    #[test]
    fn thinned_hulls_stay_close_to_the_full_ones() {
        use rapier3d::parry::query::PointQuery;
        use rapier3d::parry::shape::ConvexPolyhedron;
        let dir = crate::model::assets_dir().join("panda_urdf/meshes/collision");
        for name in ["hand", "link0", "link1", "link4", "link7"] {
            let points: Vec<Vector> = load_stl_vertices(&dir.join(format!("{name}.stl")), [1.0; 3])
                .unwrap()
                .iter()
                .map(|v| Vector::new(v[0] as f32, v[1] as f32, v[2] as f32))
                .collect();
            let full = hull_vertices(&points, usize::MAX).unwrap();
            let thin = hull_vertices(&points, MAX_HULL_VERTICES).unwrap();
            assert!(
                full.len() > MAX_HULL_VERTICES,
                "{name}: {} vertices",
                full.len()
            );
            assert_eq!(thin.len(), MAX_HULL_VERTICES);
            let hull = ConvexPolyhedron::from_convex_hull(&thin).unwrap();
            // every dropped vertex is within 4 mm of the thinned hull
            let worst = full
                .iter()
                .map(|p| hull.distance_to_local_point(*p, true))
                .fold(0.0f32, f32::max);
            assert!(
                worst < 0.004,
                "{name}: a vertex {worst} m outside the thinned hull"
            );
        }
    }

    #[test]
    fn shipped_panda_collision_meshes_load() {
        let dir = crate::model::assets_dir().join("panda_urdf/meshes/collision");
        let hand = load_stl_vertices(&dir.join("hand.stl"), [1.0; 3]).unwrap();
        // 10084 bytes = 84 + 200 triangles * 50
        assert_eq!(hand.len(), 600);
        // the hand is about 20 cm wide across its y axis
        let (lo, hi) = hand.iter().fold((f64::MAX, f64::MIN), |(lo, hi), v| {
            (lo.min(v[1]), hi.max(v[1]))
        });
        assert!((hi - lo - 0.2).abs() < 0.02, "{lo} {hi}");
    }
}
