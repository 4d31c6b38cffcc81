//! The WGSL shaders parse and validate with naga (no GPU needed), and expose the entry points and
//! bindings the renderer binds.

use std::path::Path;

use naga::valid::{Capabilities, ValidationFlags, Validator};

fn shader_files() -> Vec<std::path::PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "wgsl"))
        .collect();
    files.sort();
    files
}

fn parse_and_validate(path: &Path) -> naga::Module {
    let source = std::fs::read_to_string(path).unwrap();
    let module = naga::front::wgsl::parse_str(&source)
        .unwrap_or_else(|e| panic!("{}: {}", path.display(), e.emit_to_string(&source)));
    Validator::new(ValidationFlags::all(), Capabilities::empty())
        .validate(&module)
        .unwrap_or_else(|e| panic!("{}: {}", path.display(), e.emit_to_string(&source)));
    module
}

#[test]
fn every_shader_validates() {
    let files = shader_files();
    assert!(!files.is_empty(), "no .wgsl files under shaders/");
    for file in files {
        parse_and_validate(&file);
    }
}

#[test]
fn scene_shader_has_the_renderers_entry_points_and_bindings() {
    let module =
        parse_and_validate(&Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders/scene.wgsl"));
    let entry = |name: &str| {
        module
            .entry_points
            .iter()
            .find(|e| e.name == name)
            .unwrap_or_else(|| panic!("entry point {name} missing"))
    };
    assert_eq!(entry("vs_shadow").stage, naga::ShaderStage::Vertex);
    assert_eq!(entry("vs_main").stage, naga::ShaderStage::Vertex);
    assert_eq!(entry("fs_main").stage, naga::ShaderStage::Fragment);
    // vertex inputs: 3 per vertex (position, normal, colour) + 9 per instance
    let vs = entry("vs_main");
    let locations: usize = vs
        .function
        .arguments
        .iter()
        .map(|a| match &module.types[a.ty].inner {
            naga::TypeInner::Struct { members, .. } => members.len(),
            _ => 1,
        })
        .sum();
    assert_eq!(locations, 12);
    // bindings: camera (0,0); light, shadow map, comparison sampler (1,0..2)
    let mut bindings: Vec<(u32, u32)> = module
        .global_variables
        .iter()
        .filter_map(|(_, g)| g.binding.as_ref().map(|b| (b.group, b.binding)))
        .collect();
    bindings.sort();
    assert_eq!(bindings, [(0, 0), (1, 0), (1, 1), (1, 2)]);
}

#[cfg(feature = "gui")]
#[test]
fn the_embedded_shader_is_the_file() {
    let file =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders/scene.wgsl"))
            .unwrap();
    assert_eq!(ds4d::render::SCENE_SHADER_WGSL, file);
}
