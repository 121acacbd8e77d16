//! The module graph ARCHITECTURE.md describes, checked from the sources: no import circle among
//! the host's top-level modules, and the floors that must stay light import only what their
//! docs allow. (Test code, `tests.rs` files and `#[cfg(test)]` modules, is not counted.)

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

const SRC: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/src");

/// Top-level module -> the top-level modules it names through `crate::`.
fn graph() -> BTreeMap<String, BTreeSet<String>> {
    let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut stack = vec![Path::new(SRC).to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
                continue;
            }
            let rel = path.strip_prefix(SRC).unwrap().to_string_lossy().into_owned();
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

/// A path of imports from `from` back to itself, if there is one.
fn circle(g: &BTreeMap<String, BTreeSet<String>>, from: &str) -> Option<Vec<String>> {
    let mut stack = vec![(from.to_string(), vec![from.to_string()])];
    let mut seen = BTreeSet::new();
    while let Some((at, path)) = stack.pop() {
        for next in g.get(&at).into_iter().flatten() {
            if next == from {
                return Some([path.clone(), vec![next.clone()]].concat());
            }
            if g.contains_key(next) && seen.insert(next.clone()) {
                stack.push((next.clone(), [path.clone(), vec![next.clone()]].concat()));
            }
        }
    }
    None
}

#[test]
fn the_module_graph_has_no_circle() {
    let g = graph();
    assert!(g.len() > 20, "found the modules: {:?}", g.keys());
    for module in g.keys() {
        assert_eq!(circle(&g, module), None, "an import circle through {module}");
    }
}

/// The floors of ARCHITECTURE.md's module graph, top first: a module imports only modules on
/// floors below its own.
const FLOORS: &[&[&str]] = &[
    &["cli"],
    &["bench", "mcp"],
    &["campaign"],
    &["replay", "report", "metaworld", "scripted"],
    &["round"],
    &["skills", "measure", "notebook"],
    &["invoke"],
    &["registry"],
    &["episode_args"],
    &["acceptance", "backend"],
    &["ledger"],
    &["objective"],
    &["gate", "episodes", "document", "artifacts"],
    &["digest", "crash"],
];

#[test]
fn every_module_imports_only_floors_below_its_own() {
    let g = graph();
    let floor = |m: &str| FLOORS.iter().position(|f| f.contains(&m));
    for (module, uses) in &g {
        let own = floor(module).unwrap_or_else(|| panic!("{module} is on no floor of ARCHITECTURE.md's module graph"));
        for u in uses.iter().filter(|u| g.contains_key(*u)) {
            let theirs = floor(u).unwrap_or_else(|| panic!("{u} is on no floor"));
            assert!(theirs > own, "{module} (floor {own}) imports {u} (floor {theirs}): an edge that does not run down");
        }
    }
}

#[test]
fn the_lower_floors_import_only_what_their_docs_allow() {
    let g = graph();
    let allowed: &[(&str, &[&str])] = &[
        ("digest", &[]),
        ("crash", &[]),
        ("document", &[]),
        ("episodes", &[]),
        ("gate", &[]),
        ("artifacts", &["crash", "digest"]),
        ("objective", &["digest", "document", "gate"]),
        ("ledger", &["artifacts", "crash", "digest", "gate", "objective"]),
    ];
    for (module, may) in allowed {
        let uses = &g[*module];
        let extra: Vec<&String> = uses.iter().filter(|u| !may.contains(&u.as_str())).collect();
        assert!(extra.is_empty(), "{module} imports {extra:?}; ARCHITECTURE.md allows only {may:?}");
    }
}
