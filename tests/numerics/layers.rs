//! The folder tree is the architecture: one crate per layer of `src/`, each importing only the
//! crates below it, and inside every crate modules that do not import each other in a circle.
//!
//! The compiler already refuses an import of a crate a manifest does not list; these tests keep
//! the manifests in the order of the layers, the modules of the top crate in theirs, and every
//! crate's module graph free of cycles, which no compiler checks.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The crates bottom to top: folder under `src/`, package name, the muv crates it may depend on.
const CRATES: &[(&str, &str, &[&str])] = &[
    ("paper", "muv-paper", &[]),
    ("fleet", "muv-fleet", &["muv-paper"]),
    ("output", "muv-output", &["muv-paper", "muv-fleet"]),
    ("ipc", "muv-ipc", &["muv-paper", "muv-fleet"]),
    ("net", "muv-net", &["muv-paper", "muv-fleet", "muv-ipc"]),
];

/// What a lower crate must never reach for, even through a manifest edit: the command line, and
/// (below the runtime) processes' shared memory, the network or the live view's server (the
/// Foxglove channels are defined in muv-output as JSON; only the `muv` crate serves them).
const FORBIDDEN: &[(&str, &[&str])] = &[
    ("fleet", &["clap", "iceoryx2", "zenoh", "memmap2", "plotters", "foxglove"]),
    ("output", &["clap", "iceoryx2", "zenoh", "foxglove"]),
    ("ipc", &["clap", "zenoh", "plotters", "foxglove"]),
    ("net", &["clap", "plotters", "foxglove"]),
];

/// The modules of the top crate (`muv`, the commands and the processes) bottom to top; a module
/// may import its own and the ones before it, and every crate below.
const TOP: &[(&str, &[&str])] = &[
    ("error", &[]),
    ("sim", &["error"]),
    ("sweep", &["error", "sim"]),
    ("replay", &["error"]),
    ("runtime", &["error", "sim"]),
    ("reports", &["error", "sim", "runtime"]),
];

/// The crates below, as the top crate re-exports them (`crate::fleet` is `muv_fleet`).
const REEXPORTED: &[&str] = &["paper", "fleet", "output", "progress", "ipc", "net"];

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap().flatten() {
        let path = entry.path();
        if path.is_dir() {
            // A folder with a manifest is a crate of its own.
            if !path.join("Cargo.toml").is_file() {
                rust_files(&path, out);
            }
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The top-level module a file of a crate rooted at `dir` belongs to: `engine/divergence.rs` →
/// `engine`; `None` for the crate root.
fn module_of(dir: &Path, file: &Path) -> Option<String> {
    let rel = file.strip_prefix(dir).unwrap();
    let first = rel.components().next().unwrap().as_os_str().to_string_lossy().into_owned();
    let name = first.trim_end_matches(".rs").to_string();
    (name != "lib" && name != "mod").then_some(name)
}

/// Every module a file names as `crate::<module>` (or, in a top-level module's own file, as
/// `super::<module>` outside an inline module), in `use` lines and in paths alike. Comments are left out: a doc link
/// is not a dependency.
fn imports(text: &str, top_level: bool) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let roots: &[&str] = if top_level { &["crate::", "super::"] } else { &["crate::"] };
    for line in text.lines().filter(|l| !l.trim_start().starts_with("//")) {
        for root in roots {
            // An indented `super::` is inside an inline module (`mod tests`): its parent.
            if *root == "super::" && line.starts_with(char::is_whitespace) {
                continue;
            }
            for (i, _) in line.match_indices(root) {
                // `muv_crate::…` and the like are not paths into this crate.
                if line[..i].ends_with(|c: char| c.is_ascii_alphanumeric() || c == '_') {
                    continue;
                }
                let rest = &line[i + root.len()..];
                let name: String = rest.chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect();
                if !name.is_empty() {
                    out.insert(name);
                }
            }
        }
    }
    out
}

/// Whether `file` is a top-level module's own file (`engine.rs`, `plot/mod.rs`), where
/// `super::` is the crate root.
fn is_top_level(dir: &Path, file: &Path) -> bool {
    let rel = file.strip_prefix(dir).unwrap();
    let depth = rel.components().count();
    depth == 1 || (depth == 2 && rel.file_name().is_some_and(|n| n == "mod.rs"))
}

/// The graph of a crate's top-level modules: module → the modules of the same crate it names.
fn module_graph(dir: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let mut files = Vec::new();
    rust_files(dir, &mut files);
    let modules: BTreeSet<String> = files.iter().filter_map(|f| module_of(dir, f)).collect();
    let mut graph: BTreeMap<String, BTreeSet<String>> = modules.iter().map(|m| (m.clone(), BTreeSet::new())).collect();
    for file in &files {
        let Some(from) = module_of(dir, file) else { continue };
        let text = std::fs::read_to_string(file).unwrap();
        for to in imports(&text, is_top_level(dir, file)) {
            if to != from && modules.contains(&to) {
                graph.get_mut(&from).unwrap().insert(to);
            }
        }
    }
    graph
}

/// A cycle of the graph, if it has one, as the modules along it.
fn a_cycle(graph: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        node: &str,
        graph: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        path: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        state.insert(node.to_string(), 1);
        path.push(node.to_string());
        for next in &graph[node] {
            match state.get(next.as_str()).copied().unwrap_or(0) {
                1 => {
                    let start = path.iter().position(|p| p == next).unwrap();
                    let mut cycle = path[start..].to_vec();
                    cycle.push(next.clone());
                    return Some(cycle);
                }
                0 => {
                    if let Some(c) = visit(next, graph, state, path) {
                        return Some(c);
                    }
                }
                _ => {}
            }
        }
        path.pop();
        state.insert(node.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for node in graph.keys() {
        if state.get(node).copied().unwrap_or(0) == 0
            && let Some(c) = visit(node, graph, &mut state, &mut Vec::new())
        {
            return Some(c);
        }
    }
    None
}

fn manifest(dir: &Path) -> toml::Table {
    std::fs::read_to_string(dir.join("Cargo.toml")).unwrap().parse().unwrap()
}

/// The muv crates (path dependencies) a manifest lists.
fn muv_dependencies(table: &toml::Table) -> BTreeSet<String> {
    table["dependencies"]
        .as_table()
        .unwrap()
        .iter()
        .filter(|(_, v)| v.get("path").is_some())
        .map(|(k, _)| k.clone())
        .collect()
}

#[test]
fn every_crate_depends_only_on_the_crates_below_it() {
    for (dir, name, below) in CRATES {
        let table = manifest(&root().join("src").join(dir));
        assert_eq!(table["package"]["name"].as_str(), Some(*name), "src/{dir}/Cargo.toml");
        for dep in muv_dependencies(&table) {
            assert!(below.contains(&dep.as_str()), "{name} depends on {dep}, which is not below it");
        }
    }
}

#[test]
fn no_lower_crate_reaches_for_the_command_line_or_the_processes() {
    for (dir, forbidden) in FORBIDDEN {
        let table = manifest(&root().join("src").join(dir));
        for dep in table["dependencies"].as_table().unwrap().keys() {
            assert!(!forbidden.contains(&dep.as_str()), "src/{dir}/Cargo.toml depends on {dep}");
        }
    }
}

#[test]
fn the_numerics_crate_depends_on_numerics_only() {
    let table = manifest(&root().join("src/paper"));
    for dep in table["dependencies"].as_table().unwrap().keys() {
        assert!(["nalgebra", "serde", "thiserror"].contains(&dep.as_str()), "muv-paper depends on {dep}");
    }
}

#[test]
fn every_crate_of_src_is_a_member_and_a_layer() {
    let table = manifest(root());
    let members: Vec<&str> =
        table["workspace"]["members"].as_array().unwrap().iter().map(|m| m.as_str().unwrap()).collect();
    for entry in std::fs::read_dir(root().join("src")).unwrap().flatten() {
        if entry.path().join("Cargo.toml").is_file() {
            let dir = entry.file_name().to_string_lossy().into_owned();
            assert!(members.contains(&format!("src/{dir}").as_str()), "src/{dir} is not a workspace member");
            assert!(CRATES.iter().any(|(d, _, _)| *d == dir), "src/{dir} is in no layer: add it to CRATES");
        }
    }
}

#[test]
fn the_top_crate_keeps_its_modules_in_order() {
    let src = root().join("src");
    let allowed: BTreeMap<&str, &[&str]> = TOP.iter().copied().collect();
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let mut wrong = Vec::new();
    for file in &files {
        let Some(module) = module_of(&src, file) else { continue };
        let Some(below) = allowed.get(module.as_str()) else {
            panic!("{} is in no layer: add `{module}` to TOP in tests/numerics/layers.rs", file.display());
        };
        for name in imports(&std::fs::read_to_string(file).unwrap(), is_top_level(&src, file)) {
            if name != module && !below.contains(&name.as_str()) && !REEXPORTED.contains(&name.as_str()) {
                wrong.push(format!("{} imports crate::{name}", file.strip_prefix(&src).unwrap().display()));
            }
        }
    }
    wrong.sort();
    wrong.dedup();
    assert!(wrong.is_empty(), "imports against the layers:\n{}", wrong.join("\n"));
}

#[test]
fn no_crate_has_a_cycle_of_modules() {
    let mut dirs = vec![root().join("src")];
    dirs.extend(CRATES.iter().map(|(d, _, _)| root().join("src").join(d)));
    let mut cycles = Vec::new();
    for dir in &dirs {
        if let Some(cycle) = a_cycle(&module_graph(dir)) {
            cycles.push(format!("{}: {}", dir.strip_prefix(root()).unwrap().display(), cycle.join(" → ")));
        }
    }
    assert!(cycles.is_empty(), "modules that import each other in a circle:\n{}", cycles.join("\n"));
}

#[test]
fn the_cycle_finder_finds_a_cycle() {
    let edges = [("a", "b"), ("b", "c"), ("c", "a"), ("c", "d")];
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (from, to) in edges {
        graph.entry(from.into()).or_default().insert(to.into());
        graph.entry(to.into()).or_default();
    }
    assert_eq!(a_cycle(&graph), Some(vec!["a".into(), "b".into(), "c".into(), "a".into()]));
    graph.get_mut("c").unwrap().remove("a");
    assert_eq!(a_cycle(&graph), None);
}
