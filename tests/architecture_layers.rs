//! The module layering in ARCHITECTURE.md holds: no source file imports a module its layer does
//! not allow, and every top-level module is listed.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn layers() -> BTreeMap<String, BTreeSet<String>> {
    let text =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("ARCHITECTURE.md"))
            .unwrap();
    let block = text
        .split("```layers")
        .nth(1)
        .expect("ARCHITECTURE.md has a ```layers block");
    let block = block.split("```").next().unwrap();
    block
        .lines()
        .filter_map(|line| line.split_once(':'))
        .map(|(module, allowed)| {
            (
                module.trim().to_string(),
                allowed.split_whitespace().map(str::to_string).collect(),
            )
        })
        .collect()
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

#[test]
fn modules_import_only_what_their_layer_allows() {
    let layers = layers();
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let mut violations = Vec::new();
    for file in files {
        let relative = file.strip_prefix(&src).unwrap();
        let module = relative
            .components()
            .next()
            .unwrap()
            .as_os_str()
            .to_string_lossy()
            .trim_end_matches(".rs")
            .to_string();
        if module == "lib" || module == "main" {
            continue;
        }
        let Some(allowed) = layers.get(&module) else {
            violations.push(format!(
                "module '{module}' ({}) is not in ARCHITECTURE.md's layers block",
                relative.display()
            ));
            continue;
        };
        let text = std::fs::read_to_string(&file).unwrap();
        assert!(
            text.starts_with("//!"),
            "{} does not start with a //! line",
            relative.display()
        );
        for (line_no, line) in text.lines().enumerate() {
            for (index, _) in line.match_indices("crate::") {
                let rest = &line[index + "crate::".len()..];
                let target: String = rest
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_')
                    .collect();
                if target.is_empty() || target == module || !layers.contains_key(&target) {
                    continue;
                }
                if !allowed.contains(&target) {
                    violations.push(format!(
                        "{}:{}: {module} imports {target}",
                        relative.display(),
                        line_no + 1
                    ));
                }
            }
        }
    }
    assert!(
        violations.is_empty(),
        "layering violations:\n{}",
        violations.join("\n")
    );
}
