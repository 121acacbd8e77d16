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

/// The top-level modules a source file names: `crate::m`, `crate::{m, n}`, and, in a file at
/// the crate's top level, `super::m` (its parent is the crate root). Comments are skipped, and so
/// is test code (everything after the file's first `#[cfg(test)]`).
fn names_in(text: &str, top_level: bool) -> BTreeSet<String> {
    let code: String = text.split("#[cfg(test)]").next().unwrap().lines().map(|l| l.split("//").next().unwrap()).collect::<Vec<_>>().join("\n");
    let mut names = BTreeSet::new();
    let prefixes: &[&str] = if top_level { &["crate::", "super::"] } else { &["crate::"] };
    for prefix in prefixes {
        for (i, _) in code.match_indices(prefix) {
            let rest = &code[i + prefix.len()..];
            let group = if let Some(inner) = rest.strip_prefix('{') { &inner[..inner.find('}').unwrap_or(inner.len())] } else { rest };
            for part in group.split(',') {
                let name: String = part.trim_start().chars().take_while(|c| c.is_ascii_lowercase() || *c == '_').collect();
                if !name.is_empty() {
                    names.insert(name);
                }
                if !rest.starts_with('{') {
                    break;
                }
            }
        }
    }
    names
}

/// Inside a crate: top-level module -> the top-level modules of the crate it names.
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
            let names = names_in(&std::fs::read_to_string(&path).unwrap(), !rel.contains('/'));
            g.entry(module.clone()).or_default().extend(names.into_iter().filter(|n| *n != module));
        }
    }
    let known: BTreeSet<String> = g.keys().cloned().collect();
    g.values_mut().for_each(|uses| uses.retain(|u| known.contains(u)));
    g
}

/// Every import in `g` that does not run down `floors` (a module on no floor is one too).
fn violations(g: &BTreeMap<String, BTreeSet<String>>, floors: &[&[&str]]) -> Vec<String> {
    let floor = |m: &str| floors.iter().position(|f| f.contains(&m));
    let mut found = Vec::new();
    for (module, uses) in g {
        let Some(own) = floor(module) else {
            found.push(format!("{module} is on no floor"));
            continue;
        };
        for u in uses {
            match floor(u) {
                Some(theirs) if theirs > own => {}
                theirs => found.push(format!("{module} (floor {own}) imports {u} (floor {theirs:?})")),
            }
        }
    }
    found
}

/// The module floors of the crates with several top-level modules, top first.
const MODULE_FLOORS: &[(&str, &[&[&str]])] = &[
    ("agentic-robotics", &[&["cli"], &["bench", "mcp"], &["campaign"], &["autopilot", "watch"], &["metaworld", "worker"], &["ray"]]),
    ("agentic-engine", &[&["replay", "report", "scripted"], &["round"], &["fanout"], &["notebook"]]),
    ("agentic-skills", &[&["fixture", "host"], &["runtime"], &["abi"]]),
    ("agentic-measure", &[&["verify"], &["signing"]]),
    ("agentic-tools", &[&["conformance"], &["invoke"], &["split"], &["registry"], &["effect", "episode_args"], &["acceptance", "suite_arg"]]),
    ("agentic-objective", &[&["preflight", "suite"]]),
    ("agentic-gate", &[&["study"], &["procedure"], &["bootstrap", "config", "sequential"]]),
    ("agentic-core", &[&["artifacts"], &["crash", "digest", "document", "episodes"]]),
];

#[test]
fn inside_each_crate_every_module_imports_only_floors_below_its_own() {
    let crates = crates();
    for (name, (dir, _)) in &crates {
        let g = modules(&dir.join("src"));
        match MODULE_FLOORS.iter().find(|(c, _)| c == name) {
            Some((_, floors)) => assert_eq!(violations(&g, floors), Vec::<String>::new(), "{name}"),
            None => assert!(g.len() <= 1, "{name} has the modules {:?} but no floors in ARCHITECTURE.md", g.keys()),
        }
    }
}

#[test]
fn the_import_check_sees_an_edge_that_runs_up() {
    // The checks above are only as good as the parser and the floor rule: both must catch a
    // back edge written in each of the ways an import can be written.
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| std::fs::write(dir.path().join(name), text).unwrap();
    write("round.rs", "use crate::{notebook, replay::Snapshot};\n// crate::report in a comment is no import\n");
    write("notebook.rs", "use super::round::Engine;\n#[cfg(test)]\nuse crate::report;\n");
    write("replay.rs", "pub struct Snapshot;\n");
    write("report.rs", "pub fn html() {}\n");
    let g = modules(dir.path());
    assert_eq!(g["round"], BTreeSet::from(["notebook".to_string(), "replay".to_string()]));
    assert_eq!(g["notebook"], BTreeSet::from(["round".to_string()]), "super:: at the top level counts; test code does not");
    let floors: &[&[&str]] = &[&["replay", "report"], &["round"], &["notebook"]];
    assert_eq!(violations(&g, floors), ["notebook (floor 2) imports round (floor Some(1))", "round (floor 1) imports replay (floor Some(0))"]);
    assert_eq!(violations(&g, &[&["round", "notebook", "replay", "report"]]).len(), 3, "an edge inside one floor runs down nothing");
    // Three modules on no floor, and round's two imports of them.
    assert_eq!(violations(&g, &[&["round"]]).len(), 5, "modules on no floor are reported");
}

#[test]
fn only_measurement_runs_an_evaluator() {
    // `execute_for_host` skips the invocability check: it is defined in the pipeline and called
    // only by the host's measurement.
    let mut files = BTreeSet::new();
    for (dir, _) in crates().values() {
        let mut stack = vec![dir.join("src")];
        while let Some(at) = stack.pop() {
            for entry in std::fs::read_dir(&at).unwrap() {
                let path = entry.unwrap().path();
                if path.is_dir() {
                    stack.push(path);
                } else if std::fs::read_to_string(&path).unwrap().contains("execute_for_host(") {
                    files.insert(path.strip_prefix(root()).unwrap().to_string_lossy().into_owned());
                }
            }
        }
    }
    assert_eq!(files, BTreeSet::from(["crates/measure/src/lib.rs".to_string(), "crates/tools/src/invoke.rs".to_string()]));
}
