//! `verify RUN` against a run tampered with in each way the issue names: every one is detected,
//! with the check that caught it, and an honest run verifies.

use crate::common;

use std::path::{Path, PathBuf};

use agentic_core::artifacts::ArtifactStore;
use predicates::prelude::PredicateBooleanExt;
use redb::ReadableTable;
use serde_json::Value;

const MEASUREMENTS: redb::TableDefinition<u64, &[u8]> = redb::TableDefinition::new("measurements");

/// A finished 3-round scripted run signed with a key private to this test.
struct Fixture {
    dir: tempfile::TempDir,
    run: PathBuf,
}

impl Fixture {
    fn new() -> Fixture {
        let dir = tempfile::tempdir().unwrap();
        let obj = common::objective(dir.path(), 3);
        let f = Fixture { run: common::run_dir(dir.path()), dir };
        f.bin().args(["run", obj.to_str().unwrap(), "--quiet"]).assert().code(5);
        f
    }

    fn key(&self) -> PathBuf {
        self.dir.path().join("config/measurement.key")
    }

    fn bin(&self) -> assert_cmd::Command {
        let mut c = common::bin();
        c.env("AGENTIC_ROBOTICS_KEY", self.key());
        c
    }

    /// `verify --json`: (exit code, the checks that failed).
    fn verify(&self) -> (i32, Vec<String>) {
        let out = self.bin().args(["verify", self.run.to_str().unwrap(), "--json"]).output().unwrap();
        let v: Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stderr)));
        let checks = v["report"]["failures"].as_array().unwrap().iter().map(|f| f["check"].as_str().unwrap().to_string()).collect();
        (out.status.code().unwrap(), checks)
    }

    /// How many measurements the run recorded (ids are dense from 1).
    fn count(&self) -> u64 {
        let db = redb::Database::open(self.run.join("ledger.redb")).unwrap();
        let r = redb::ReadableDatabase::begin_read(&db).unwrap();
        redb::ReadableTableMetadata::len(&r.open_table(MEASUREMENTS).unwrap()).unwrap()
    }

    fn measurement(&self, id: u64) -> Value {
        let db = redb::Database::open(self.run.join("ledger.redb")).unwrap();
        let r = redb::ReadableDatabase::begin_read(&db).unwrap();
        let t = r.open_table(MEASUREMENTS).unwrap();
        serde_json::from_slice(t.get(id).unwrap().unwrap().value()).unwrap()
    }

    /// Rewrites measurement `id` in the redb file, as someone with write access to it could.
    fn put_measurement(&self, id: u64, m: &Value) {
        let db = redb::Database::open(self.run.join("ledger.redb")).unwrap();
        let txn = db.begin_write().unwrap();
        txn.open_table(MEASUREMENTS).unwrap().insert(id, serde_json::to_vec(m).unwrap().as_slice()).unwrap();
        txn.commit().unwrap();
    }

    fn edit_measurement(&self, id: u64, edit: impl FnOnce(&mut Value)) {
        let mut m = self.measurement(id);
        edit(&mut m);
        self.put_measurement(id, &m);
    }

    fn store(&self) -> ArtifactStore {
        ArtifactStore::open(self.run.join("artifacts")).unwrap()
    }

    /// Rewrites measurement `id`'s evidence lines and points the record at the new artifact.
    fn edit_evidence(&self, id: u64, edit: impl FnOnce(&mut Vec<String>)) {
        let m = self.measurement(id);
        let raw = self.store().get(m["evidence_digest"].as_str().unwrap()).unwrap();
        let mut lines: Vec<String> = String::from_utf8(raw).unwrap().lines().map(str::to_string).collect();
        edit(&mut lines);
        let digest = self.store().put((lines.join("\n") + "\n").as_bytes()).unwrap();
        self.edit_measurement(id, |m| m["evidence_digest"] = digest.to_string().into());
    }
}

fn flip_first_success(lines: &mut [String]) {
    let mut e: Value = serde_json::from_str(&lines[0]).unwrap();
    e["success"] = Value::Bool(!e["success"].as_bool().unwrap());
    lines[0] = e.to_string();
}

#[test]
fn an_honest_run_verifies_and_the_key_is_private() {
    let f = Fixture::new();
    assert_eq!(f.verify(), (0, vec![]));
    use std::os::unix::fs::PermissionsExt;
    assert_eq!(std::fs::metadata(f.key()).unwrap().permissions().mode() & 0o777, 0o600);
    let m = f.measurement(1);
    assert!(m["signature"].as_str().unwrap().starts_with("hmac-sha256:"), "{m}");
    assert_eq!(m["evaluator"]["argv"][0], "scripted.evaluate");
}

#[test]
fn an_edited_metric_is_detected() {
    let f = Fixture::new();
    f.edit_measurement(2, |m| {
        m["successes"] = (m["successes"].as_u64().unwrap() + 10).into();
        m["value"] = (m["successes"].as_f64().unwrap() / m["episodes"].as_f64().unwrap()).into();
    });
    assert_eq!(f.verify(), (1, vec!["signature".into(), "metric".into()]));
}

#[test]
fn an_edited_episode_outcome_is_detected_in_place_and_re_stored() {
    let f = Fixture::new();
    // Re-stored under a new digest with the record updated: the signed outcomes digest differs.
    f.edit_evidence(2, |lines| flip_first_success(lines));
    let (code, checks) = f.verify();
    assert_eq!(code, 1);
    assert!(checks.contains(&"outcomes".to_string()) && checks.contains(&"metric".to_string()), "{checks:?}");
    // Edited in place: the artifact no longer matches its own digest.
    let f = Fixture::new();
    let path = f.store().path_of(f.measurement(1)["evidence_digest"].as_str().unwrap());
    let text = std::fs::read_to_string(&path).unwrap().replacen("\"success\":false", "\"success\":true", 1);
    std::fs::write(&path, text).unwrap();
    // The look that folded it cannot re-derive its pairs either.
    assert_eq!(f.verify(), (1, vec!["evidence".into(), "pairs".into()]));
}

#[test]
fn a_dropped_or_duplicated_episode_is_detected() {
    let f = Fixture::new();
    f.edit_evidence(1, |lines| {
        lines.pop();
    });
    assert_eq!(f.verify(), (1, vec!["evidence".into(), "pairs".into()]));
    let f = Fixture::new();
    f.edit_evidence(1, |lines| {
        let first = lines[0].clone();
        lines.push(first);
    });
    assert_eq!(f.verify(), (1, vec!["evidence".into(), "pairs".into()]));
}

#[test]
fn a_swapped_checkpoint_is_detected() {
    let f = Fixture::new();
    // Round 1's candidate reading made to name a checkpoint only a later round produced.
    let (mine, baseline) = (f.measurement(2)["candidate_digest"].clone(), f.measurement(1)["candidate_digest"].clone());
    let later = (3..=f.count()).rev().map(|id| f.measurement(id)["candidate_digest"].clone()).find(|d| *d != mine && *d != baseline).expect("a later round's candidate");
    f.edit_measurement(2, |m| m["candidate_digest"] = later);
    assert_eq!(f.verify(), (1, vec!["signature".into(), "checkpoint".into()]));
}

#[test]
fn a_measurement_replayed_from_another_round_or_run_is_detected() {
    let f = Fixture::new();
    // Round 0's record copied over round 1's (same id slot, so the round 1 event points at it).
    let mut replayed = f.measurement(1);
    replayed["id"] = 2.into();
    f.put_measurement(2, &replayed);
    let (code, checks) = f.verify();
    assert_eq!(code, 1);
    assert!(checks.starts_with(&["round".into(), "signature".into()]), "{checks:?}");

    // Another run of the same objective, signed with the same key: its record, with its own
    // evidence and checkpoint copied along, still does not verify here (the run id differs).
    let f = Fixture::new();
    let other = tempfile::tempdir().unwrap();
    let obj = common::objective(other.path(), 3);
    f.bin().args(["run", obj.to_str().unwrap(), "--quiet"]).assert().code(5);
    let other_run = common::run_dir(other.path());
    let db = redb::Database::open(other_run.join("ledger.redb")).unwrap();
    let foreign: Value = {
        let r = redb::ReadableDatabase::begin_read(&db).unwrap();
        serde_json::from_slice(r.open_table(MEASUREMENTS).unwrap().get(2).unwrap().unwrap().value()).unwrap()
    };
    copy_artifacts(&other_run, &f.run);
    f.put_measurement(2, &foreign);
    let (code, checks) = f.verify();
    assert_eq!(code, 1);
    assert!(checks.contains(&"signature".to_string()), "{checks:?}");
}

fn copy_artifacts(from: &Path, to: &Path) {
    for e in std::fs::read_dir(from.join("artifacts")).unwrap() {
        let e = e.unwrap();
        let dest = to.join("artifacts").join(e.file_name());
        if !dest.exists() {
            std::fs::copy(e.path(), dest).unwrap();
        }
    }
}

#[test]
fn an_edited_evaluator_command_is_detected() {
    let f = Fixture::new();
    f.edit_measurement(1, |m| m["evaluator"]["argv"][1] = "{\"seeds\":[5],\"tasks\":[\"reach\"]}".into());
    assert_eq!(f.verify(), (1, vec!["signature".into()]));
}

/// A missing key was silently recreated by `verify` (a write from a read-only command) and by
/// `resume`, after which every earlier signature failed for good. Now both refuse, and another
/// installation's key is named as such, not reported as edits.
#[test]
fn a_missing_or_foreign_key_is_named_never_replaced() {
    let f = Fixture::new();
    let original = std::fs::read(f.key()).unwrap();
    let run = f.run.to_str().unwrap();
    std::fs::remove_file(f.key()).unwrap();
    f.bin().args(["verify", run]).assert().code(1).stderr(predicates::str::contains("no measurement key at").and(predicates::str::contains("created only by the first `run`")));
    assert!(!f.key().exists(), "verify wrote no key");
    // A paused run of the same installation: resume refuses to sign with a new key.
    let paused = tempfile::tempdir().unwrap();
    f.bin().args(["run", common::objective(paused.path(), 3).to_str().unwrap(), "--max-phases", "3"]).assert().success();
    std::fs::remove_file(f.key()).unwrap();
    f.bin().args(["resume", common::run_dir(paused.path()).to_str().unwrap()]).assert().code(1).stderr(predicates::str::contains("no measurement key at"));
    assert!(!f.key().exists(), "resume wrote no key");

    // Another installation: its own key, made by its own first run.
    let other = f.dir.path().join("other/measurement.key");
    let elsewhere = tempfile::tempdir().unwrap();
    common::bin().env("AGENTIC_ROBOTICS_KEY", &other).args(["run", common::objective(elsewhere.path(), 1).to_str().unwrap(), "--max-phases", "0"]).assert().success();
    let said = common::bin().env("AGENTIC_ROBOTICS_KEY", &other).args(["verify", run]).assert().code(1).get_output().stderr.clone();
    let said = String::from_utf8(said).unwrap();
    assert!(said.contains("the run was signed with key key:") && said.contains("has fingerprint key:"), "{said}");
    assert!(!said.contains("edited"), "{said}");

    std::fs::write(f.key(), original).unwrap();
    std::fs::set_permissions(f.key(), std::os::unix::fs::PermissionsExt::from_mode(0o600)).unwrap();
    let (code, checks) = f.verify();
    assert_eq!((code, checks), (0, vec![]), "the run's own key verifies everything again");
}

#[test]
fn a_key_reached_through_a_symlink_into_the_run_is_refused() {
    let f = Fixture::new();
    let link = f.dir.path().join("config-link");
    std::os::unix::fs::symlink(&f.run, &link).unwrap();
    common::bin().env("AGENTIC_ROBOTICS_KEY", link.join("measurement.key")).args(["verify", f.run.to_str().unwrap()]).assert().code(1).stderr(predicates::str::contains("is inside the run directory"));
}

#[test]
fn a_key_inside_the_run_directory_is_refused() {
    let f = Fixture::new();
    let inside = f.run.join("measurement.key");
    common::bin().env("AGENTIC_ROBOTICS_KEY", &inside).args(["verify", f.run.to_str().unwrap()]).assert().code(1).stderr(predicates::str::contains("is inside the run directory"));
    assert!(!inside.exists());
}
