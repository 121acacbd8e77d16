//! A skill written in Python (componentize-py), built by the project's scripts, admitted and run
//! by the same host as the Rust skills.

use crate::common::bin;
use predicates::prelude::*;

const SRC: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../skills-py/survey-tools");

#[test]
fn the_python_skill_is_admitted_and_passes_its_fixture() {
    let component = std::fs::read(format!("{SRC}/skill.wasm")).expect("skills-py/survey-tools/skill.wasm: run scripts/build-py-skills.sh (make test does)");
    let digest = agentic_core::digest::sha256(&component);
    // A scratch library holding this build (its bytes are not reproducible, so it is not committed).
    let lib = tempfile::tempdir().unwrap();
    let dir = lib.path().join("survey-tools");
    std::fs::create_dir_all(dir.join("tests")).unwrap();
    std::fs::write(dir.join("skill.wasm"), &component).unwrap();
    let manifest = std::fs::read_to_string(format!("{SRC}/SKILL.md")).unwrap().replace(&format!("sha256:{}", "0".repeat(64)), &digest);
    std::fs::write(dir.join("SKILL.md"), manifest).unwrap();
    let (parsed, _, _) = agentic_library::read_manifest(&dir).unwrap();
    let grants = agentic_library::grants_digest(&parsed);
    std::fs::write(lib.path().join("LIBRARY.lock"), format!("[survey-tools.\"0.1.0\"]\ncomponent = \"{digest}\"\ngrants = \"{grants}\"\n")).unwrap();
    std::fs::copy(format!("{SRC}/tests/ranks-usable-tools.json"), dir.join("tests/ranks-usable-tools.json")).unwrap();
    let lib_s = lib.path().to_str().unwrap();
    bin().args(["skill", "check", "--skills", lib_s]).assert().success().stdout("OK 1 skill(s)\n");
    bin().args(["skill", "test", "survey-tools", "--skills", lib_s]).assert().success().stdout(predicate::str::contains("1 passed, 0 failed"));
    let imports = {
        let rt = agentic_skills::runtime::Runtime::new(None).unwrap();
        let admitted = rt.admit(&component).unwrap();
        rt.component(&admitted).component_type().imports(rt.engine()).map(|(n, _)| n.to_string()).collect::<Vec<_>>()
    };
    assert!(imports.iter().all(|i| i.starts_with("agentic-robotics:skill/")), "{imports:?}");
}
