//! Authoring skills in three languages against the versioned host ABI: `skill new` templates
//! that build and pass `skill test` at once, the library's Python and JavaScript skills, every
//! SKILL.md through the Agent Skills reference validator, and the 0.1.0 builds running beside
//! their 0.2.0 rewrites.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common::bin;
use agentic_skills::abi::Abi;
use predicates::prelude::*;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A scratch project: the library, the WIT and every language's sources, sharing the clone's
/// toolchains (and the Rust guests' build directory, so nothing is compiled twice).
fn scratch_project(dir: &Path) {
    let r = repo();
    for part in ["skills", "wit", "skills-wasm"] {
        let status = Command::new("cp").arg("-r").arg(r.join(part)).arg(dir).status().unwrap();
        assert!(status.success());
    }
    for (lang, toolchain, lock) in [("skills-js", "node_modules", "package-lock.json"), ("skills-py", ".venv", "requirements.txt")] {
        assert!(r.join(lang).join(toolchain).exists(), "{lang}/{toolchain} is missing: run scripts/setup-skill-toolchains.sh (make test does)");
        std::fs::create_dir_all(dir.join(lang)).unwrap();
        std::os::unix::fs::symlink(r.join(lang).join(toolchain), dir.join(lang).join(toolchain)).unwrap();
        std::fs::copy(r.join(lang).join(lock), dir.join(lang).join(lock)).unwrap();
    }
    for (lang, skill) in [("skills-js", "survey-collect"), ("skills-py", "survey-tools")] {
        let status = Command::new("cp").arg("-r").arg(r.join(lang).join(skill)).arg(dir.join(lang)).status().unwrap();
        assert!(status.success());
    }
}

fn skill(dir: &Path) -> assert_cmd::Command {
    let mut c = bin();
    c.current_dir(dir).arg("skill");
    c
}

fn validate(skill_dir: &Path) {
    let validator = repo().join("skills-js/node_modules/.bin/skills-ref");
    let out = Command::new(&validator).arg("validate").arg(skill_dir).output().unwrap();
    assert!(out.status.success(), "{}: {}{}", skill_dir.display(), String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
}

#[test]
fn skill_new_writes_a_skill_that_builds_and_passes_its_fixture_in_every_language() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    scratch_project(d);
    for lang in ["rust", "python", "js"] {
        skill(d).args(["new", &format!("new-{lang}"), "--lang", lang]).assert().success().stdout(predicate::str::contains(format!("wrote skills/new-{lang}/SKILL.md")));
    }
    // Nothing is overwritten, and a name the library would refuse is refused before any write.
    skill(d).args(["new", "new-js", "--lang", "rust"]).assert().code(2).stderr(predicate::str::contains("skills/new-js already exists"));
    skill(d).args(["new", "Bad_Name", "--lang", "js"]).assert().code(2).stderr(predicate::str::contains("NAME \"Bad_Name\": expected 1-64 lowercase letters"));
    skill(d).args(["new", "x", "--lang", "go"]).assert().code(2).stderr(predicate::str::contains("\"go\" is not a skill language (expected rust, python or js)"));
    // Cargo's rule for a crate binds a Rust skill's name too; a crate cargo refuses is undone.
    skill(d).args(["new", "3d-reach", "--lang", "rust"]).assert().code(2).stderr(predicate::str::contains("starting with a letter"));
    skill(d).args(["new", "target", "--lang", "rust"]).assert().code(2).stderr(predicate::str::contains("keeps its own `target` folder"));
    skill(d).args(["new", "fn", "--lang", "rust"]).assert().code(2).stderr(predicate::str::contains("a Rust keyword cannot name a crate"));
    // When cargo cannot take the new crate (here: a broken workspace manifest), what was written
    // is removed again.
    let workspace = d.join("skills-wasm/Cargo.toml");
    let manifest = std::fs::read_to_string(&workspace).unwrap();
    std::fs::write(&workspace, "[workspace\n").unwrap();
    skill(d).args(["new", "undone", "--lang", "rust"]).assert().failure().stderr(predicate::str::contains("adding undone to"));
    std::fs::write(&workspace, manifest).unwrap();
    for gone in ["skills/Bad_Name", "skills/3d-reach", "skills/fn", "skills-wasm/fn", "skills/undone", "skills-wasm/undone"] {
        assert!(!d.join(gone).exists(), "{gone} was left behind");
    }

    // A build that refuses one skill writes nothing for any: survey-collect's source changed
    // under its locked version.
    let js = d.join("skills-js/survey-collect/skill.js");
    let original = std::fs::read_to_string(&js).unwrap();
    std::fs::write(&js, format!("{original}\n// edited\n")).unwrap();
    skill(d)
        .args(["build"])
        .assert()
        .failure()
        .stderr(predicate::str::contains("survey-collect: its source (skills-js/survey-collect) is not what survey-collect 0.1.0 was locked with; bump metadata.version"));
    let unbuilt = std::fs::read_to_string(d.join("skills/new-rust/SKILL.md")).unwrap();
    assert!(unbuilt.contains(&format!("sha256:{}", "0".repeat(64))), "a refused build wrote new-rust's digest");
    assert!(!d.join("skills/new-rust/skill.wasm").exists());
    std::fs::write(&js, original).unwrap();

    let out = skill(d).args(["build"]).assert().success().get_output().stdout.clone();
    let out = String::from_utf8(out).unwrap();
    for lang in ["rust", "python", "js"] {
        assert!(out.lines().any(|l| l.starts_with(&format!("new-{lang} 0.1.0 sha256:")) && l.ends_with("agentic-robotics:skill@0.2.0)")), "{out}");
        skill(d).args(["test", &format!("new-{lang}")]).assert().success().stdout(predicate::str::contains("1 passed, 0 failed"));
        validate(&d.join(format!("skills/new-{lang}")));
    }
    assert!(out.contains("survey-tools 0.1.0 up to date") && out.contains("survey-collect 0.1.0 up to date"), "{out}");
    // Re-admitting a committed JavaScript component keeps the source it was locked with, so the
    // next build still finds it up to date.
    skill(d).args(["admit", "survey-collect", "--component", "skills/survey-collect/skill.wasm"]).assert().success();
    skill(d).args(["build"]).assert().success().stdout(predicate::str::contains("survey-collect 0.1.0 up to date"));
    // A grant widened under a locked version is refused even when the source is unchanged.
    let manifest = d.join("skills/survey-tools/SKILL.md");
    let text = std::fs::read_to_string(&manifest).unwrap();
    std::fs::write(&manifest, text.replace("allowed-tools: \"\"", "allowed-tools: trainer")).unwrap();
    skill(d).args(["build"]).assert().failure().stderr(predicate::str::contains("survey-tools: allowed-tools or metadata.limits changed but metadata.version is still 0.1.0"));
    std::fs::write(&manifest, text).unwrap();
    skill(d).args(["check"]).assert().success().stdout("OK 9 skill(s)\n");
    // The template's typed errors reach the fixture's expectations: a missing parameter is
    // `invalid-params` naming it, in each language.
    let fixture = d.join("missing-dataset.json");
    std::fs::write(&fixture, r#"{ "input": { "champion": "c", "params": {} }, "tools": [ { "name": "trainer", "kind": "trainer" } ], "expect": { "calls": [], "failure": "skill" } }"#).unwrap();
    for lang in ["rust", "python", "js"] {
        skill(d).args(["test", &format!("new-{lang}"), "--fixture", fixture.to_str().unwrap()]).assert().success();
        let run = skill(d)
            .args(["run", &format!("new-{lang}"), "--tools", repo().join("tests/fixtures/tools-for-skills").to_str().unwrap(), "--input", r#"{"champion": "c", "params": {}}"#])
            .assert()
            .code(1)
            .get_output()
            .stdout
            .clone();
        let report: serde_json::Value = serde_json::from_slice(&run).unwrap();
        let message = report["outcome"]["Err"]["message"].as_str().unwrap_or_default().to_string();
        assert!(message.starts_with("invalid-params: ") && message.contains("field params.dataset"), "{lang}: {report}");
    }
}

/// Every SKILL.md of the library passes the Agent Skills reference validator (skills-ref).
#[test]
fn the_library_passes_the_agent_skills_validator() {
    let mut n = 0;
    for dir in agentic_library::skill_dirs(&repo().join("skills")).unwrap() {
        validate(&dir);
        n += 1;
    }
    assert_eq!(n, 6);
}

/// The library's Python and JavaScript skills are admitted on 0.2.0 like the Rust ones, import
/// the skill world and nothing else, and pass their fixtures.
#[test]
fn the_python_and_javascript_skills_are_library_skills() {
    let rt = agentic_skills::runtime::Runtime::new(None).unwrap();
    let lib = agentic_library::Library::load(&repo().join("skills")).unwrap();
    for (name, language) in [("survey-tools", agentic_library::Language::Python), ("survey-collect", agentic_library::Language::Javascript)] {
        let e = lib.get(name).unwrap_or_else(|| panic!("{name} is not admitted: {:?}", lib.problems));
        assert_eq!(e.manifest.metadata.language, language);
        let admitted = rt.admit(&std::fs::read(&e.component_path).unwrap()).unwrap();
        assert_eq!(admitted.abi, Abi::V0_2);
        let imports: Vec<String> = rt.component(&admitted).component_type().imports(rt.engine()).map(|(n, _)| n.to_string()).collect();
        assert!(!imports.is_empty() && imports.iter().all(|i| i.starts_with("agentic-robotics:skill/") && i.ends_with("@0.2.0")), "{name}: {imports:?}");
        bin().args(["skill", "test", name, "--skills", repo().join("skills").to_str().unwrap()]).assert().success().stdout(predicate::str::contains(" 0 failed"));
    }
}

/// A skill built against 0.1.0 keeps running: the version each Rust skill had before its 0.2.0
/// rewrite is still locked, is admitted as 0.1.0 from the archive, and passes the same fixtures
/// as the rewrite.
#[test]
fn the_0_1_builds_run_beside_their_0_2_rewrites_on_the_same_fixtures() {
    let root = repo().join("skills");
    let lib = agentic_library::Library::load(&root).unwrap();
    let rt = agentic_skills::runtime::Runtime::new(None).unwrap();
    let semver = |v: &str| v.split('.').map(|p| p.parse::<u64>().unwrap()).collect::<Vec<_>>();
    for name in ["collect-demos", "continue-training", "dagger-relabel", "evaluate-tool"] {
        let e = lib.get(name).unwrap();
        let mut versions: Vec<(&String, &agentic_library::Locked)> = lib.lock[name].iter().collect();
        versions.sort_by_key(|(v, _)| semver(v));
        let current = versions.iter().position(|(v, _)| **v == e.manifest.metadata.version).unwrap();
        let (previous, locked) = versions[current.checked_sub(1).unwrap_or_else(|| panic!("{name} has no version before {}", e.manifest.metadata.version))];
        let path = lib.component_by_digest(&root, name, locked.component()).unwrap_or_else(|| panic!("{name} {previous}: archived component missing"));
        assert!(path.starts_with(root.join(agentic_library::ARCHIVE)), "{}", path.display());
        let abi = |p: &Path| rt.admit(&std::fs::read(p).unwrap()).unwrap().abi;
        assert_eq!((abi(&path), abi(&e.component_path)), (Abi::V0_1, Abi::V0_2), "{name} {previous} -> {}", e.manifest.metadata.version);
        for digest in [locked.component(), e.manifest.metadata.sha256.as_str()] {
            bin().args(["skill", "test", name, "--skills", root.to_str().unwrap(), "--digest", digest]).assert().success().stdout(predicate::str::contains(" 0 failed"));
        }
    }
}
