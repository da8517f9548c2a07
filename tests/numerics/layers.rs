//! The folder tree is the architecture: a layer of `src/` imports only the layers below it.
//!
//! `src/paper/` is a crate of its own, so the compiler already refuses iceoryx2 or clap there;
//! this test keeps the order of the layers of the `muv` crate itself, which one crate cannot
//! make a compile error.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Layers bottom to top; a module may import its own layer and the ones before it.
const LAYERS: &[(&str, &[&str])] = &[
    ("paper", &[]),
    ("progress", &[]),
    ("fleet", &["paper"]),
    ("output", &["paper", "fleet", "progress"]),
    ("ipc", &["paper", "fleet"]),
    ("net", &["paper", "fleet", "ipc"]),
    ("error", &["paper", "fleet", "output", "ipc", "net"]),
    ("sim", &["paper", "fleet", "output", "progress", "error"]),
    ("sweep", &["paper", "fleet", "output", "progress", "error", "sim"]),
    ("replay", &["paper", "fleet", "output", "error"]),
    ("runtime", &["paper", "fleet", "output", "ipc", "net", "progress", "error", "sim"]),
];

/// Imports that break the layering while it is being changed; each entry goes with its fix.
const NOT_YET: &[&str] = &[];

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap().flatten() {
        let path = entry.path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The top-level module a file of `src/` belongs to: `src/fleet/engine.rs` → `fleet`.
fn layer_of(src: &Path, file: &Path) -> String {
    let rel = file.strip_prefix(src).unwrap();
    let first = rel.components().next().unwrap().as_os_str().to_string_lossy().into_owned();
    first.trim_end_matches(".rs").to_string()
}

/// Every `crate::<layer>` a file names, in `use` lines and in paths alike.
fn imports(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    for (i, _) in text.match_indices("crate::") {
        let rest = &text[i + "crate::".len()..];
        let name: String = rest.chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect();
        if !name.is_empty() {
            out.push(name);
        }
    }
    out
}

#[test]
fn no_layer_imports_a_layer_above_it() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let allowed: BTreeMap<&str, &[&str]> = LAYERS.iter().copied().collect();
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let mut wrong = Vec::new();
    for file in &files {
        let layer = layer_of(&src, file);
        if layer == "lib" {
            continue;
        }
        let Some(below) = allowed.get(layer.as_str()) else {
            panic!("{} is in no layer: add `{layer}` to LAYERS in tests/numerics/layers.rs", file.display());
        };
        let text = std::fs::read_to_string(file).unwrap();
        // The paper crate's own `crate::` paths point into the paper crate.
        if layer == "paper" {
            continue;
        }
        for name in imports(&text) {
            if name != layer && !below.contains(&name.as_str()) {
                wrong.push(format!("{} imports crate::{name}", file.strip_prefix(&src).unwrap().display()));
            }
        }
    }
    wrong.sort();
    wrong.dedup();
    wrong.retain(|w| !NOT_YET.contains(&w.as_str()));
    assert!(wrong.is_empty(), "imports against the layers:\n{}", wrong.join("\n"));
}

#[test]
fn the_numerics_crate_depends_on_numerics_only() {
    let manifest = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("src/paper/Cargo.toml")).unwrap();
    let table: toml::Table = manifest.parse().unwrap();
    let deps: Vec<&String> = table["dependencies"].as_table().unwrap().keys().collect();
    for dep in &deps {
        assert!(["nalgebra", "serde", "thiserror"].contains(&dep.as_str()), "muv-paper depends on {dep}");
    }
}

#[test]
fn every_layer_names_only_the_layers_that_exist() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    for (layer, below) in LAYERS {
        for name in std::iter::once(layer).chain(below.iter()) {
            assert!(
                src.join(name).is_dir() || src.join(format!("{name}.rs")).is_file(),
                "LAYERS names `{name}`, which is not a module of src/"
            );
        }
    }
}
