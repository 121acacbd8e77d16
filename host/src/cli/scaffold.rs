//! `agentic-robot skill new NAME --lang rust|python|js`: a working skill to start from.
//!
//! Writes the skill's source where `skill build` looks for its language (a crate in the Rust
//! guests' workspace, `skills-py/NAME/app.py`, `skills-js/NAME/skill.js`) and its library folder
//! (`SKILL.md` valid for the library and the Agent Skills validator, and a fixture), from the
//! templates in `host/templates/skill/`. The template resumes the champion with the trainer, so
//! it shows a typed parameter, a registry check, a tool call and a proposal. Nothing existing is
//! overwritten: a name already in the library or among the sources is refused before anything
//! is written.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use agentic_library::Language;

use super::skill::Sources;

const SKILL_MD: &str = include_str!("../../templates/skill/SKILL.md.in");
const FIXTURE: &str = include_str!("../../templates/skill/fixture.json");
const RUST: &str = include_str!("../../templates/skill/rust.rs");
const RUST_MANIFEST: &str = include_str!("../../templates/skill/Cargo.toml.in");
const PYTHON: &str = include_str!("../../templates/skill/python.py");
const JS: &str = include_str!("../../templates/skill/js.js");

/// Rust's strict and reserved keywords (cargo refuses them as crate names when it builds).
const RUST_KEYWORDS: [&str; 51] = [
    "as", "async", "await", "break", "const", "continue", "crate", "dyn", "else", "enum", "extern", "false", "fn", "for", "if", "impl", "in", "let", "loop", "match", "mod", "move", "mut", "pub",
    "ref", "return", "self", "static", "struct", "super", "trait", "true", "type", "unsafe", "use", "where", "while", "abstract", "become", "box", "do", "final", "gen", "macro", "override", "priv",
    "try", "typeof", "unsized", "virtual", "yield",
];

/// The files of a new skill `name` in `language`: (path, contents), library folder first.
fn files(library: &Path, sources: &Sources, name: &str, language: Language) -> Vec<(PathBuf, String)> {
    let fill = |t: &str, source: &Path| t.replace("{{name}}", name).replace("{{language}}", language.as_str()).replace("{{source}}", &source.display().to_string());
    let code: Vec<(PathBuf, &str)> = match language {
        Language::Rust => vec![(sources.rust.join(name).join("src/lib.rs"), RUST), (sources.rust.join(name).join("Cargo.toml"), RUST_MANIFEST)],
        Language::Python => vec![(sources.python.join(name).join("app.py"), PYTHON)],
        Language::Javascript => vec![(sources.js.join(name).join("skill.js"), JS)],
    };
    let main = code[0].0.clone();
    let dir = library.join(name);
    let mut out = vec![(dir.join(agentic_library::MANIFEST), fill(SKILL_MD, &main)), (dir.join("tests/resumes-the-champion.json"), fill(FIXTURE, &main))];
    out.extend(code.into_iter().map(|(p, t)| (p, fill(t, &main))));
    out
}

/// Writes a new skill; returns the paths written. Refuses a name the library would refuse, and
/// any name whose library folder or source folder exists.
pub fn new_skill(library: &Path, sources: &Sources, name: &str, language: Language) -> Result<Vec<PathBuf>> {
    // The library's rule, and cargo's for a crate (a Rust skill's name is its package's).
    if !agentic_library::valid_name(name) || !name.starts_with(|c: char| c.is_ascii_lowercase()) {
        return Err(super::BadInput(format!("NAME {name:?}: expected 1-64 lowercase letters, digits and hyphens, starting with a letter and not ending with a hyphen")).into());
    }
    if language == Language::Rust && ["sdk", "target"].contains(&name) {
        return Err(super::BadInput(format!("NAME {name}: {} keeps its own `{name}` folder; choose another name", sources.rust.display())).into());
    }
    if language == Language::Rust && RUST_KEYWORDS.contains(&name.replace('-', "_").as_str()) {
        return Err(super::BadInput(format!("NAME {name}: a Rust keyword cannot name a crate; choose another name")).into());
    }
    let files = files(library, sources, name, language);
    let source_dir = files.last().and_then(|(p, _)| p.ancestors().find(|a| a.file_name().is_some_and(|n| n == name))).map(Path::to_path_buf);
    let dirs: Vec<PathBuf> = [Some(library.join(name)), source_dir].into_iter().flatten().collect();
    for dir in &dirs {
        if dir.exists() {
            return Err(super::BadInput(format!("NAME {name}: {} already exists; choose another name", dir.display())).into());
        }
    }
    let written = write_all(&files, language, sources, name);
    if written.is_err() {
        // Nothing half-made stays behind: the two folders were absent before.
        for dir in &dirs {
            let _ = std::fs::remove_dir_all(dir);
        }
        if language == Language::Rust {
            let _ = lock_workspace(sources);
        }
    }
    written?;
    Ok(files.into_iter().map(|(p, _)| p).collect())
}

fn write_all(files: &[(PathBuf, String)], language: Language, sources: &Sources, name: &str) -> Result<()> {
    for (path, text) in files {
        std::fs::create_dir_all(path.parent().unwrap_or(Path::new(".")))?;
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
    }
    if language == Language::Rust {
        lock_workspace(sources).with_context(|| format!("adding {name} to {}/Cargo.lock", sources.rust.display()))?;
    }
    Ok(())
}

/// Records the guests' workspace members in its lock (offline: a new member needs nothing the
/// lock does not already hold), so `skill build --locked` accepts a new crate.
fn lock_workspace(sources: &Sources) -> Result<()> {
    let out = std::process::Command::new("cargo")
        .args(["metadata", "--offline", "--format-version", "1", "--manifest-path"])
        .arg(sources.rust.join("Cargo.toml"))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .output()
        .context("running cargo metadata for the skills' workspace")?;
    anyhow::ensure!(out.status.success(), "cargo metadata failed: {}", String::from_utf8_lossy(&out.stderr).trim());
    Ok(())
}
