//! STL loading for collision meshes: binary and ASCII files, vertices in metres after scaling.

use std::path::Path;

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
