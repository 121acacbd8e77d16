//! `agentic-robot skill ...`: list, show, check, build, test.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result, bail};
use serde::Deserialize;
use serde_json::{Value, json};

use agentic_core::digest;
use agentic_library::{self as library, Entry, LOCK_FILE, Library, Lock};
use agentic_skills::fixture::{Fixture, FixtureHost};
use agentic_skills::runtime::Runtime;

#[derive(clap::Args, Debug, Clone)]
pub struct LibraryArg {
    /// The skill library folder.
    #[arg(long, default_value = "skills")]
    skills: PathBuf,
}

#[derive(clap::Subcommand, Debug)]
pub enum SkillCommand {
    /// Every admitted skill: name, version, lifecycle, strategy class, allowed tools.
    List {
        #[command(flatten)]
        lib: LibraryArg,
        #[arg(long)]
        json: bool,
    },
    /// One skill's manifest and body.
    Show {
        name: String,
        #[command(flatten)]
        lib: LibraryArg,
    },
    /// Validate every manifest, component digest and lock entry, and admit every component;
    /// exit 1 listing every problem.
    Check {
        #[command(flatten)]
        lib: LibraryArg,
    },
    /// Build the skills in skills-wasm/ and install their components into the library: each
    /// component's digest goes into its SKILL.md and LIBRARY.lock. A changed component needs a new
    /// `metadata.version` (old versions stay in the lock).
    Build {
        #[command(flatten)]
        lib: LibraryArg,
        /// The guests' cargo workspace.
        #[arg(long, default_value = "skills-wasm")]
        sources: PathBuf,
    },
    /// Admit a new component for a skill: checked at admission, its describe() must match the
    /// SKILL.md name and version; the previous component stays addressable in skills/.archive/.
    Admit {
        name: String,
        #[arg(long)]
        component: PathBuf,
        #[command(flatten)]
        lib: LibraryArg,
    },
    /// Run a skill for real: registry lookups and tool calls through the invocation pipeline,
    /// recorded in the run's ledger (with --run) as `skill:NAME@sha256:...`.
    Run {
        name: String,
        /// The round context, as JSON.
        #[arg(long, default_value = "{}")]
        input: String,
        /// The tool descriptor folder.
        /// The descriptor folder (default: with --run, the run's own; else ./tools).
        #[arg(long)]
        tools: Option<PathBuf>,
        #[arg(long)]
        run: Option<PathBuf>,
        /// Run the locked version with this component digest (current or archived) instead of
        /// the current one.
        #[arg(long)]
        digest: Option<String>,
        #[command(flatten)]
        lib: LibraryArg,
    },
    /// Run a skill against fixtures (a registry snapshot and scripted tool replies) and check the
    /// calls it made and the output it returned. Without --fixture: every skills/NAME/tests/*.json.
    Test {
        name: String,
        #[arg(long)]
        fixture: Vec<PathBuf>,
        #[command(flatten)]
        lib: LibraryArg,
    },
}

/// A `skill test` fixture: the round input, the host's fixture, and what must happen.
#[derive(Debug, Deserialize)]
struct TestCase {
    input: Value,
    #[serde(flatten)]
    fixture: Fixture,
    expect: Expect,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Expect {
    /// The tools called, in order (refused attempts included).
    #[serde(default)]
    calls: Option<Vec<String>>,
    /// Keys the output must contain with these values.
    #[serde(default)]
    output: Option<serde_json::Map<String, Value>>,
    /// The failure class the run must end with (`skill`, `out_of_fuel`, ...), instead of an output.
    #[serde(default)]
    failure: Option<String>,
}

pub fn run(cmd: SkillCommand) -> Result<i32> {
    match cmd {
        SkillCommand::List { lib, json } => {
            let l = library(&lib.skills)?;
            if json {
                let rows: Vec<Value> = l.entries.values().map(|e| json!({ "name": e.manifest.name, "manifest": e.manifest, "caller": e.caller() })).collect();
                println!("{}", serde_json::to_string_pretty(&json!({ "skills": rows, "problems": l.problems }))?);
            } else {
                println!("{:<20} {:<8} {:<10} {:<18} allowed tools", "skill", "version", "lifecycle", "strategy class");
                for e in l.entries.values() {
                    let m = &e.manifest;
                    println!("{:<20} {:<8} {:<10} {:<18} {}", m.name, m.metadata.version, m.metadata.lifecycle.as_str(), m.metadata.strategy_class, m.allowed_tools.join(" "));
                }
                for p in &l.problems {
                    eprintln!("problem: {p}");
                }
            }
            Ok(0)
        }
        SkillCommand::Show { name, lib } => {
            let l = library(&lib.skills)?;
            let e = entry(&l, &name)?;
            println!("{}", serde_json::to_string_pretty(&json!({ "manifest": e.manifest, "caller": e.caller(), "component": e.component_path }))?);
            println!("{}", e.body);
            Ok(0)
        }
        SkillCommand::Check { lib } => check(&lib.skills),
        SkillCommand::Build { lib, sources } => build(&lib.skills, &sources),
        SkillCommand::Admit { name, component, lib } => admit(&lib.skills, &name, &component),
        SkillCommand::Test { name, fixture, lib } => test(&lib.skills, &name, &fixture),
        SkillCommand::Run { name, input, tools, run, digest, lib } => run_skill(&lib.skills, &name, &input, tools.as_deref(), run.as_deref(), digest.as_deref()),
    }
}

fn entry<'a>(l: &'a Library, name: &str) -> Result<&'a Entry> {
    l.get(name).with_context(|| match l.problems.iter().find(|p| p.skill == name) {
        Some(p) => format!("skill {name} is not admitted: {p}"),
        None => format!("no skill named {name} in the library"),
    })
}

fn check(root: &Path) -> Result<i32> {
    let l = library(root)?;
    let rt = runtime()?;
    let mut problems: Vec<String> = l.problems.iter().map(ToString::to_string).collect();
    for e in l.entries.values() {
        let bytes = std::fs::read(&e.component_path)?;
        match rt.admit(&bytes) {
            Err(err) => problems.push(format!("{}: metadata.component: refused at admission: {err}", e.manifest.name)),
            Ok(admitted) => match rt.describe(&admitted, Box::new(FixtureHost::new(Fixture::default()))) {
                Ok(info) if info.name == e.manifest.name && info.version == e.manifest.metadata.version => {}
                Ok(info) => problems.push(format!("{}: describe() says {} {}, the manifest {} {}", e.manifest.name, info.name, info.version, e.manifest.name, e.manifest.metadata.version)),
                Err(f) => problems.push(format!("{}: describe() failed: {f}", e.manifest.name)),
            },
        }
    }
    for p in &problems {
        println!("{p}");
    }
    if problems.is_empty() {
        println!("OK {} skill(s)", l.entries.len());
        Ok(0)
    } else {
        eprintln!("{} problem(s)", problems.len());
        Ok(1)
    }
}

fn build(root: &Path, sources: &Path) -> Result<i32> {
    // The same flags as scripts/build-skills.sh: remapped paths make the bytes reproducible.
    let abs = std::path::absolute(sources)?;
    let cargo_home = std::env::var("CARGO_HOME").unwrap_or_else(|_| format!("{}/.cargo", std::env::var("HOME").unwrap_or_default()));
    let status = Command::new("cargo")
        .args(["build", "--release", "--locked", "--target", "wasm32-unknown-unknown", "--manifest-path"])
        .arg(sources.join("Cargo.toml"))
        .env("RUSTFLAGS", format!("--remap-path-prefix={}=/skills-wasm --remap-path-prefix={cargo_home}=/cargo", abs.display()))
        .status()
        .context("running cargo for the skills")?;
    if !status.success() {
        bail!("building the skills failed ({status})");
    }
    let mut lock = read_lock(root)?;
    for dir in library::skill_dirs(root)? {
        let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let core = sources.join("target/wasm32-unknown-unknown/release").join(format!("{}.wasm", name.replace('-', "_")));
        let core = std::fs::read(&core).with_context(|| format!("{name}: no core module at {}", core.display()))?;
        let component = agentic_skills::componentize(&core).with_context(|| format!("{name}: wrapping into a component"))?;
        println!("{}", install(root, &dir, &component, &mut lock)?);
    }
    write_lock(root, &lock)?;
    Ok(0)
}

fn admit(root: &Path, name: &str, component_path: &Path) -> Result<i32> {
    let component = std::fs::read(component_path).with_context(|| format!("--component {}", component_path.display()))?;
    let dir = root.join(name);
    let manifest = read_manifest(&dir)?.0;
    let rt = runtime()?;
    let admitted = rt.admit(&component).with_context(|| format!("{name}: refused at admission"))?;
    let info = rt.describe(&admitted, Box::new(FixtureHost::new(Fixture::default())))?;
    if info.name != manifest.name || info.version != manifest.metadata.version {
        bail!("{name}: the component describes itself as {} {}, its SKILL.md as {} {}", info.name, info.version, manifest.name, manifest.metadata.version);
    }
    let mut lock = read_lock(root)?;
    println!("{}", install(root, &dir, &component, &mut lock)?);
    write_lock(root, &lock)?;
    Ok(0)
}

fn read_lock(root: &Path) -> Result<Lock> {
    let path = root.join(LOCK_FILE);
    match std::fs::read_to_string(&path) {
        Ok(t) => toml::from_str(&t).with_context(|| format!("{}", path.display())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Lock::new()),
        Err(e) => Err(e).with_context(|| format!("{}", path.display())),
    }
}

fn write_lock(root: &Path, lock: &Lock) -> Result<()> {
    let header = "# Admitted skill versions: name -> version -> component digest and grants digest (allowed-tools, limits). Written by `agentic-robot skill build|admit`.\n";
    std::fs::write(root.join(LOCK_FILE), format!("{header}{}", toml::to_string(lock)?))?;
    Ok(())
}

fn read_manifest(dir: &Path) -> Result<(library::Manifest, String)> {
    let (m, text, _) = library::read_manifest(dir).map_err(|p| anyhow::anyhow!("{p}"))?;
    Ok((m, text))
}

/// The sandbox with the per-user compile cache, as every skill command uses it.
fn runtime() -> Result<Runtime> {
    Runtime::new(agentic_skills::runtime::user_cache_dir().as_deref()).map_err(|e| anyhow::anyhow!("{e:#}"))
}

/// Makes `component` the skill's current version: refuses a changed component under an already
/// locked version, keeps the previous component addressable by digest in `skills/.archive/`, and
/// writes the component, its digest in SKILL.md and the lock entry.
fn install(root: &Path, dir: &Path, component: &[u8], lock: &mut Lock) -> Result<String> {
    let (m, text) = read_manifest(dir)?;
    let name = m.name.clone();
    let digest = digest::sha256(component);
    let grants = library::grants_digest(&m);
    let versions = lock.entry(name.clone()).or_default();
    match versions.get(&m.metadata.version) {
        Some(locked) if locked.component() != digest => {
            bail!("{name}: the component changed but metadata.version is still {} (locked to {}); bump the version", m.metadata.version, locked.component())
        }
        Some(library::Locked::Granted { grants: locked, .. }) if *locked != grants => {
            bail!("{name}: allowed-tools or metadata.limits changed but metadata.version is still {}; bump the version", m.metadata.version)
        }
        _ => {}
    }
    let current = dir.join(&m.metadata.component);
    if let Ok(previous) = std::fs::read(&current)
        && digest::sha256(&previous) != digest
    {
        let archive = root.join(library::ARCHIVE);
        std::fs::create_dir_all(&archive)?;
        std::fs::write(library::archived(root, &digest::sha256(&previous)), previous)?;
    }
    versions.insert(m.metadata.version.clone(), library::Locked::Granted { component: digest.clone(), grants });
    std::fs::write(&current, component)?;
    std::fs::write(dir.join(library::MANIFEST), text.replacen(&format!("sha256: \"{}\"", m.metadata.sha256), &format!("sha256: \"{digest}\""), 1))?;
    Ok(format!("{name} {} {digest} ({} bytes)", m.metadata.version, component.len()))
}

fn test(root: &Path, name: &str, fixtures: &[PathBuf]) -> Result<i32> {
    let l = library(root)?;
    let e = entry(&l, name)?;
    let files: Vec<PathBuf> = if fixtures.is_empty() {
        let mut f: Vec<PathBuf> =
            std::fs::read_dir(e.dir.join("tests")).map(|d| d.filter_map(|x| x.ok().map(|x| x.path())).filter(|p| p.extension().is_some_and(|x| x == "json")).collect()).unwrap_or_default();
        f.sort();
        f
    } else {
        fixtures.to_vec()
    };
    if files.is_empty() {
        bail!("{name} has no fixtures (skills/{name}/tests/*.json) and none were given");
    }
    let rt = runtime()?;
    let admitted = rt.admit(&std::fs::read(&e.component_path)?)?;
    let mut failed = 0;
    for f in &files {
        let case: TestCase = serde_json::from_str(&std::fs::read_to_string(f)?).with_context(|| format!("fixture {}", f.display()))?;
        let report = rt.run(&admitted, Box::new(FixtureHost::new(case.fixture)), &e.manifest.allowed_tools, &e.limits(), &case.input);
        let mut why = Vec::new();
        if let Some(calls) = &case.expect.calls {
            let made: Vec<&str> = report.attempts.iter().map(|a| a.tool.as_str()).collect();
            if made != calls.iter().map(String::as_str).collect::<Vec<_>>() {
                why.push(format!("calls {made:?}, expected {calls:?}"));
            }
        }
        match (&report.outcome, &case.expect.failure) {
            (Ok(out), None) => {
                for (k, v) in case.expect.output.iter().flatten() {
                    if out.get(k) != Some(v) {
                        why.push(format!("output.{k} = {}, expected {v}", out.get(k).unwrap_or(&Value::Null)));
                    }
                }
            }
            (Ok(out), Some(class)) => why.push(format!("succeeded with {out}, expected failure {class}")),
            (Err(f), Some(class)) => {
                let got = f.class().to_string();
                if got != *class {
                    why.push(format!("failed with {got} ({f}), expected {class}"));
                }
            }
            (Err(f), None) => why.push(format!("failed: {f}")),
        }
        if why.is_empty() {
            println!("ok   {name} {}", f.display());
        } else {
            failed += 1;
            println!("FAIL {name} {}: {}", f.display(), why.join("; "));
        }
    }
    println!("{} passed, {failed} failed", files.len() - failed);
    Ok(if failed == 0 { 0 } else { 1 })
}

/// The skill library at `--skills`; a folder that cannot be read is input error (exit 2).
fn library(root: &Path) -> Result<Library> {
    Library::load(root).map_err(|e| super::BadInput(format!("--skills {}: cannot read the skill library: {e}", root.display())).into())
}

fn run_skill(root: &Path, name: &str, input: &str, tools: Option<&Path>, run: Option<&Path>, digest: Option<&str>) -> Result<i32> {
    let input: Value = serde_json::from_str(input).map_err(|e| super::BadInput(format!("--input is not JSON: {e}")))?;
    if !input.is_object() {
        return Err(super::BadInput(format!("--input must be a JSON object, not {input}")).into());
    }
    let l = library(root)?;
    let e = entry(&l, name)?;
    let (component, caller) = match digest {
        None => (e.component_path.clone(), e.caller()),
        Some(d) => match l.component_by_digest(root, name, d) {
            Some(path) => (path, format!("skill:{name}@{d}")),
            None => bail!("--digest {d}: no locked version of {name} has that digest with its component present (see {}/LIBRARY.lock)", root.display()),
        },
    };
    let (ledger, objective, run_dir, scratch, tools) = match run {
        Some(r) => {
            let scope = crate::campaign::open_for_calls(r, tools, true)?;
            let run_dir = scope.ledger.run_dir().to_path_buf();
            (Some(scope.ledger), Some(scope.loaded.objective), run_dir, None, scope.tools)
        }
        None => {
            let t = agentic_tools::invoke::scratch_run_dir()?;
            (None, None, t.path().to_path_buf(), Some(t), tools.unwrap_or(Path::new(crate::campaign::DEFAULT_TOOLS)).to_path_buf())
        }
    };
    let registry = super::tools::load_registry(&tools, objective.as_ref())?;
    let mut ctx = agentic_tools::invoke::CallContext::new(&caller, &run_dir);
    if let Some(o) = &objective {
        ctx = ctx.under(o);
    }
    if let Some(l) = &ledger {
        ctx = ctx.requested_in(l)?;
    }
    let rt = runtime()?;
    let bytes = std::fs::read(&component)?;
    if let Some(d) = digest
        && digest::sha256(&bytes) != d
    {
        bail!("{}: its bytes no longer hash to {d}", component.display());
    }
    let run = agentic_skills::host::SkillRun { runtime: &rt, registry: std::sync::Arc::new(registry), ledger: ledger.as_ref(), objective: objective.as_ref() };
    let report = run.run(e, &bytes, &ctx, &input)?;
    drop(scratch);
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(if report.outcome.is_ok() { 0 } else { 1 })
}
