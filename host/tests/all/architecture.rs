//! The crate graph ARCHITECTURE.md describes, checked from the manifests and the sources: every
//! dependency between the workspace's crates runs down a floor, only `agentic-skills` (and the
//! crates above it) reach wasmtime, only this crate links pyo3, and inside each crate with several
//! modules the `crate::` imports form floors too. Cargo already refuses a circle between crates;
//! these checks refuse an edge that would be legal for cargo but runs up the architecture.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

/// The floors of ARCHITECTURE.md's crate graph, top first.
const CRATE_FLOORS: &[&[&str]] = &[
    &["agentic-robotics"],
    &["agentic-engine", "agentic-skills"],
    &["agentic-measure", "agentic-library"],
    &["agentic-tools"],
    &["agentic-ledger", "agentic-backend"],
    &["agentic-objective"],
    &["agentic-gate", "agentic-core"],
];

/// Each workspace crate: its folder and its normal (not dev) dependencies.
fn crates() -> BTreeMap<String, (PathBuf, BTreeSet<String>)> {
    let workspace: toml::Table = toml::from_str(&std::fs::read_to_string(root().join("Cargo.toml")).unwrap()).unwrap();
    let members = workspace["workspace"]["members"].as_array().unwrap();
    members
        .iter()
        .map(|m| {
            let dir = root().join(m.as_str().unwrap());
            let manifest: toml::Table = toml::from_str(&std::fs::read_to_string(dir.join("Cargo.toml")).unwrap()).unwrap();
            let name = manifest["package"]["name"].as_str().unwrap().to_string();
            let deps = manifest.get("dependencies").and_then(|d| d.as_table()).map(|d| d.keys().cloned().collect()).unwrap_or_default();
            (name, (dir, deps))
        })
        .collect()
}

fn floor_of(floors: &[&[&str]], name: &str) -> usize {
    floors.iter().position(|f| f.contains(&name)).unwrap_or_else(|| panic!("{name} is on no floor of ARCHITECTURE.md's graph"))
}

#[test]
fn every_crate_depends_only_on_crates_below_it() {
    let crates = crates();
    assert_eq!(crates.len(), CRATE_FLOORS.iter().map(|f| f.len()).sum::<usize>(), "the workspace's members and the floors disagree: {:?}", crates.keys());
    for (name, (_, deps)) in &crates {
        let own = floor_of(CRATE_FLOORS, name);
        for dep in deps.iter().filter(|d| crates.contains_key(*d)) {
            let theirs = floor_of(CRATE_FLOORS, dep);
            assert!(theirs > own, "{name} (floor {own}) depends on {dep} (floor {theirs}): an edge that does not run down");
        }
    }
}

/// The crates `name` builds on, itself included.
fn closure(crates: &BTreeMap<String, (PathBuf, BTreeSet<String>)>, name: &str) -> BTreeSet<String> {
    let mut seen = BTreeSet::from([name.to_string()]);
    let mut stack = vec![name.to_string()];
    while let Some(at) = stack.pop() {
        for dep in crates[&at].1.iter().filter(|d| crates.contains_key(*d)) {
            if seen.insert(dep.clone()) {
                stack.push(dep.clone());
            }
        }
    }
    seen
}

#[test]
fn only_the_sandbox_links_wasmtime_and_only_the_binary_links_python() {
    let crates = crates();
    let reaches = |name: &str, dep: &str| closure(&crates, name).iter().any(|c| crates[c].1.contains(dep));
    let with_wasmtime: BTreeSet<&str> = crates.keys().map(String::as_str).filter(|c| reaches(c, "wasmtime")).collect();
    assert_eq!(with_wasmtime, BTreeSet::from(["agentic-robotics", "agentic-skills"]));
    let with_python: BTreeSet<&str> = crates.keys().map(String::as_str).filter(|c| reaches(c, "pyo3")).collect();
    assert_eq!(with_python, BTreeSet::from(["agentic-robotics"]));
    let gate = &crates["agentic-gate"].1;
    assert!(gate.iter().all(|d| !d.starts_with("agentic-")), "the gate must be usable alone; it depends on {gate:?}");
}

/// Inside a crate: top-level module -> the top-level modules it names through `crate::`
/// (test code, `tests.rs` files and `#[cfg(test)]` modules, is not counted).
fn modules(src: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut stack = vec![src.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
                continue;
            }
            let rel = path.strip_prefix(src).unwrap().to_string_lossy().into_owned();
            if !rel.ends_with(".rs") || rel.ends_with("tests.rs") || rel == "lib.rs" || rel == "main.rs" {
                continue;
            }
            let module = rel.split('/').next().unwrap().trim_end_matches(".rs").to_string();
            let text = std::fs::read_to_string(&path).unwrap();
            let code = text.split("#[cfg(test)]").next().unwrap();
            let uses = g.entry(module.clone()).or_default();
            for (i, _) in code.match_indices("crate::") {
                let name: String = code[i + 7..].chars().take_while(|c| c.is_ascii_lowercase() || *c == '_').collect();
                if !name.is_empty() && name != module {
                    uses.insert(name);
                }
            }
        }
    }
    g
}

/// The module floors of the crates with several top-level modules, top first.
const MODULE_FLOORS: &[(&str, &[&[&str]])] = &[
    ("agentic-robotics", &[&["cli"], &["bench", "mcp"], &["campaign"], &["autopilot"], &["metaworld", "worker"]]),
    ("agentic-engine", &[&["replay", "report", "scripted"], &["round"], &["notebook"]]),
    ("agentic-tools", &[&["invoke"], &["registry"], &["episode_args"], &["acceptance"]]),
    ("agentic-core", &[&["artifacts"], &["crash", "digest", "document", "episodes"]]),
];

#[test]
fn inside_each_crate_every_module_imports_only_floors_below_its_own() {
    let crates = crates();
    for (name, floors) in MODULE_FLOORS {
        let g = modules(&crates[*name].0.join("src"));
        assert!(g.len() >= 2, "{name}: found the modules {:?}", g.keys());
        for (module, uses) in &g {
            let own = floor_of(floors, module);
            for u in uses.iter().filter(|u| g.contains_key(*u)) {
                let theirs = floor_of(floors, u);
                assert!(theirs > own, "{name}: {module} (floor {own}) imports {u} (floor {theirs}): an edge that does not run down");
            }
        }
    }
}

#[test]
fn the_check_sees_an_edge_that_runs_up() {
    // The floors above are only as good as the parser that reads the imports.
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("notebook.rs"), "use crate::round::Engine;\n#[cfg(test)]\nuse crate::replay;\n").unwrap();
    std::fs::write(dir.path().join("round.rs"), "pub struct Engine;\n").unwrap();
    let g = modules(dir.path());
    assert_eq!(g["notebook"], BTreeSet::from(["round".to_string()]));
    let floors: &[&[&str]] = &[&["round"], &["notebook"]];
    assert!(floor_of(floors, "round") < floor_of(floors, "notebook"));
}

#[test]
fn only_measurement_runs_an_evaluator() {
    // `execute_for_host` skips the invocability check; outside the pipeline itself, only the
    // host's measurement may name it.
    let mut callers = BTreeSet::new();
    for (name, (dir, _)) in crates() {
        let mut stack = vec![dir.join("src")];
        while let Some(at) = stack.pop() {
            for entry in std::fs::read_dir(&at).unwrap() {
                let path = entry.unwrap().path();
                if path.is_dir() {
                    stack.push(path);
                } else if std::fs::read_to_string(&path).unwrap().contains("execute_for_host(") {
                    callers.insert(name.clone());
                }
            }
        }
    }
    assert_eq!(callers, BTreeSet::from(["agentic-measure".to_string(), "agentic-tools".to_string()]));
}
