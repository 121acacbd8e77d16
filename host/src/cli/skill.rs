//! `agentic-robot skill ...`: list, show, check, build, test.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result, bail};
use serde::Deserialize;
use serde_json::{Value, json};

use agentic_core::digest;
use agentic_library::{self as library, Entry, LOCK_FILE, Language, Library, Lock};
use agentic_skills::fixture::{Fixture, FixtureHost};
use agentic_skills::runtime::Runtime;

#[derive(clap::Args, Debug, Clone)]
pub struct LibraryArg {
    /// The skill library folder (default: ./skills; for `skill run --run`, the run's own).
    #[arg(long)]
    skills: Option<PathBuf>,
}

impl LibraryArg {
    /// The folder given, or `./skills`.
    fn root(&self) -> PathBuf {
        self.skills.clone().unwrap_or_else(|| PathBuf::from("skills"))
    }
}

/// Where each language's skill sources and the host's WIT live.
#[derive(clap::Args, Debug, Clone)]
pub struct Sources {
    /// The Rust guests' cargo workspace (one crate per skill, named as the skill).
    #[arg(long = "sources", default_value = "skills-wasm")]
    pub rust: PathBuf,
    /// The Python skills (`NAME/app.py`, with the pinned toolchain in `.venv/`).
    #[arg(long, default_value = "skills-py")]
    pub python: PathBuf,
    /// The JavaScript skills (`NAME/skill.js`, with the pinned toolchain in `node_modules/`).
    #[arg(long, default_value = "skills-js")]
    pub js: PathBuf,
    /// The host's WIT, one folder per served ABI version.
    #[arg(long, default_value = "wit")]
    pub wit: PathBuf,
}

#[derive(clap::Subcommand, Debug)]
pub enum SkillCommand {
    /// Every admitted skill: name, version, lifecycle, strategy class, allowed tools.
    List {
        #[command(flatten)]
        lib: LibraryArg,
    },
    /// One skill's manifest and body.
    Show {
        /// The skill's name (its folder in the library).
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
    /// Build every library skill from its source (by `metadata.language`: Rust in skills-wasm/,
    /// Python in skills-py/, JavaScript in skills-js/) and install the components: each digest
    /// goes into its SKILL.md and LIBRARY.lock. A changed component needs a new
    /// `metadata.version` (old versions stay in the lock). A Python or JavaScript skill whose
    /// source is what its version was locked with is left as it is (those toolchains do not
    /// rebuild the same bytes).
    Build {
        #[command(flatten)]
        lib: LibraryArg,
        #[command(flatten)]
        sources: Sources,
    },
    /// Admit a new component for a skill: checked at admission, its describe() must match the
    /// SKILL.md name and version; the previous component stays addressable in skills/.archive/.
    Admit {
        /// The skill's name (its folder in the library).
        name: String,
        /// The new component (a `.wasm` file).
        #[arg(long)]
        component: PathBuf,
        #[command(flatten)]
        lib: LibraryArg,
    },
    /// Run a skill for real: registry lookups and tool calls through the invocation pipeline,
    /// recorded in the run's ledger (with --run) as `skill:NAME@sha256:...`.
    Run {
        /// The skill's name (its folder in the library).
        name: String,
        /// The round context, as JSON.
        #[arg(long, default_value = "{}")]
        input: String,
        /// The descriptor folder (default: with --run, the run's own; else ./tools).
        #[arg(long)]
        tools: Option<PathBuf>,
        /// A run to work in: its tools, skills and guard, its ledger records every call, and
        /// the calls count against its budget (refused once the run has exited).
        #[arg(long)]
        run: Option<PathBuf>,
        /// Run the locked version with this component digest (current or archived) instead of
        /// the current one.
        #[arg(long)]
        digest: Option<String>,
        #[command(flatten)]
        lib: LibraryArg,
    },
    /// Write a new skill that `skill build` and `skill test` accept at once: its source in the
    /// language's folder, its SKILL.md and a fixture in the library.
    New {
        /// The skill's name (lowercase letters, digits, hyphens): its folder and its caller name.
        name: String,
        /// rust (on the typed SDK), python (componentize-py) or js (componentize-js).
        #[arg(long, value_parser = Language::parse)]
        lang: Language,
        #[command(flatten)]
        lib: LibraryArg,
        #[command(flatten)]
        sources: Sources,
    },
    /// Run a skill against fixtures (a registry snapshot and scripted tool replies) and check the
    /// calls it made and the output it returned. Without --fixture: every skills/NAME/tests/*.json.
    Test {
        /// The skill's name (its folder in the library).
        name: String,
        /// A fixture file (repeatable; default: every skills/NAME/tests/*.json).
        #[arg(long)]
        fixture: Vec<PathBuf>,
        /// Test the locked version with this component digest (current or archived, built
        /// against any ABI the host serves) instead of the current one.
        #[arg(long)]
        digest: Option<String>,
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
    /// Text the failure's message must contain (`tool-refused: ... (tool recorder)`).
    #[serde(default)]
    message: Option<String>,
}

/// Runs one skill command; `json` prints its result as one JSON document.
pub fn run(cmd: SkillCommand, json: bool) -> Result<i32> {
    match cmd {
        SkillCommand::List { lib } => {
            let l = library(&lib.root())?;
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
            let l = library(&lib.root())?;
            let e = entry(&l, &name)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&json!({ "manifest": e.manifest, "caller": e.caller(), "component": e.component_path, "body": e.body }))?);
            } else {
                println!("{}", serde_json::to_string_pretty(&json!({ "manifest": e.manifest, "caller": e.caller(), "component": e.component_path }))?);
                println!("{}", e.body);
            }
            Ok(0)
        }
        SkillCommand::Check { lib } => check(&lib.root(), json),
        SkillCommand::New { name, lang, lib, sources } => {
            let root = lib.root();
            let mut said: Vec<String> = super::scaffold::new_skill(&root, &sources, &name, lang)?.iter().map(|p| format!("wrote {}", p.display())).collect();
            said.push(format!("next: agentic-robot skill build --skills {} && agentic-robot skill test {name} --skills {}", root.display(), root.display()));
            done(json, &said)
        }
        SkillCommand::Build { lib, sources } => done(json, &build(&lib.root(), &sources)?),
        SkillCommand::Admit { name, component, lib } => done(json, &admit(&lib.root(), &name, &component)?),
        SkillCommand::Test { name, fixture, digest, lib } => test(&lib.root(), &name, &fixture, digest.as_deref(), json),
        SkillCommand::Run { name, input, tools, run, digest, lib } => run_skill(lib.skills.as_deref(), &name, &input, tools.as_deref(), run.as_deref(), digest.as_deref()),
    }
}

/// Prints what a command did, line by line, or as `{"ok": true, "done": [...]}` under `--json`.
fn done(json: bool, said: &[String]) -> Result<i32> {
    if json {
        println!("{}", serde_json::to_string_pretty(&json!({ "ok": true, "done": said }))?);
    } else {
        for line in said {
            println!("{line}");
        }
    }
    Ok(0)
}

fn entry<'a>(l: &'a Library, name: &str) -> Result<&'a Entry> {
    l.get(name).with_context(|| match l.problems.iter().find(|p| p.skill == name) {
        Some(p) => format!("skill {name} is not admitted: {p}"),
        None => format!("no skill named {name} in the library"),
    })
}

fn check(root: &Path, json: bool) -> Result<i32> {
    let l = library(root)?;
    let rt = runtime()?;
    let mut problems: Vec<String> = l.problems.iter().map(ToString::to_string).collect();
    for e in l.entries.values() {
        let bytes = std::fs::read(&e.component_path)?;
        match rt.admit(&bytes) {
            Err(err) => problems.push(format!("{}: metadata.component: refused at admission: {err}", e.manifest.name)),
            Ok(admitted) if e.manifest.metadata.abi.as_deref() != Some(admitted.abi.version()) => problems.push(format!(
                "{}: metadata.abi: {}, but the component is built against {} (declare abi: \"{}\")",
                e.manifest.name,
                e.manifest.metadata.abi.as_deref().unwrap_or("missing"),
                admitted.abi,
                admitted.abi.version()
            )),
            Ok(admitted) => match rt.describe(&admitted, Box::new(FixtureHost::new(Fixture::default()))) {
                Ok(info) if info.name == e.manifest.name && info.version == e.manifest.metadata.version => {}
                Ok(info) => problems.push(format!("{}: describe() says {} {}, the manifest {} {}", e.manifest.name, info.name, info.version, e.manifest.name, e.manifest.metadata.version)),
                Err(f) => problems.push(format!("{}: describe() failed: {f}", e.manifest.name)),
            },
        }
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&json!({ "ok": problems.is_empty(), "skills": l.entries.len(), "problems": problems }))?);
        return Ok(if problems.is_empty() { 0 } else { 1 });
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

/// Builds and installs every skill; returns what it did, a line per skill.
fn build(root: &Path, sources: &Sources) -> Result<Vec<String>> {
    let dirs = library::skill_dirs(root)?;
    let mut skills = Vec::new();
    for dir in dirs {
        let (m, _) = read_manifest(&dir)?;
        skills.push((dir, m));
    }
    if skills.iter().any(|(_, m)| m.metadata.language == Language::Rust) {
        cargo_build(&sources.rust)?;
    }
    let rt = runtime()?;
    let mut lock = read_lock(root)?;
    let mut installs = Vec::new();
    let mut said = Vec::new();
    for (dir, m) in &skills {
        let name = &m.name;
        let built = match m.metadata.language {
            Language::Rust => {
                let core = sources.rust.join("target/wasm32-unknown-unknown/release").join(format!("{}.wasm", name.replace('-', "_")));
                let core = std::fs::read(&core).with_context(|| format!("{name}: no core module at {}", core.display()))?;
                Built { component: agentic_skills::componentize(&core).with_context(|| format!("{name}: wrapping into a component"))?, source: None }
            }
            language => match build_unreproducible(dir, m, language, sources, &lock, &rt)? {
                Some(built) => built,
                None => {
                    said.push(format!("{name} {} up to date (its source is what the version was locked with)", m.metadata.version));
                    continue;
                }
            },
        };
        installs.push(install(root, dir, &rt, built, &mut lock)?);
    }
    for i in installs {
        said.push(i.apply()?);
    }
    write_lock(root, &lock)?;
    Ok(said)
}

/// A component to install, and the digest of the source it was built from when its toolchain is
/// not reproducible (so a later build knows whether the locked version is still its source's).
struct Built {
    component: Vec<u8>,
    source: Option<digest::Sha256Hex>,
}

/// Builds the guests' cargo workspace for `wasm32-unknown-unknown`, with the same flags as
/// scripts/build-skills.sh: remapped paths make the bytes reproducible.
fn cargo_build(workspace: &Path) -> Result<()> {
    let abs = std::path::absolute(workspace)?;
    let cargo_home = std::env::var("CARGO_HOME").unwrap_or_else(|_| format!("{}/.cargo", std::env::var("HOME").unwrap_or_default()));
    let status = Command::new("cargo")
        .args(["build", "--release", "--locked", "--target", "wasm32-unknown-unknown", "--manifest-path"])
        .arg(workspace.join("Cargo.toml"))
        .env("RUSTFLAGS", format!("--remap-path-prefix={}=/skills-wasm --remap-path-prefix={cargo_home}=/cargo", abs.display()))
        .status()
        .context("running cargo for the skills")?;
    if !status.success() {
        bail!("building the skills failed ({status})");
    }
    Ok(())
}

/// The source folder, toolchain lock and entry file of a Python or JavaScript skill.
fn source_of(name: &str, language: Language, sources: &Sources) -> (PathBuf, PathBuf, &'static str) {
    match language {
        Language::Python => (sources.python.join(name), sources.python.join("requirements.txt"), "app.py"),
        Language::Javascript | Language::Rust => (sources.js.join(name), sources.js.join("package-lock.json"), "skill.js"),
    }
}

/// Builds a Python or JavaScript skill, unless its locked version was built from this very
/// source (then `None`: the committed component stays). A changed source under a locked version
/// is refused: it needs a new version, as a changed Rust component does.
fn build_unreproducible(dir: &Path, m: &library::Manifest, language: Language, sources: &Sources, lock: &Lock, rt: &Runtime) -> Result<Option<Built>> {
    let name = &m.name;
    let abi = m.metadata.abi.as_deref().unwrap_or(agentic_skills::abi::Abi::CURRENT.version());
    let wit = sources.wit.join(abi);
    let (src, toolchain_lock, entry) = source_of(name, language, sources);
    if !src.join(entry).is_file() {
        bail!("{name}: metadata.language is {}, but there is no {}", language.as_str(), src.join(entry).display());
    }
    let source = source_digest(&[&src, &wit, &toolchain_lock])?;
    match lock.get(name).and_then(|v| v.get(&m.metadata.version)) {
        Some(locked) if locked.source() == Some(source.as_str()) => {
            // The committed component stays, so check it as an install would: present, the
            // locked bytes, the locked grants, the declared ABI.
            let path = dir.join(&m.metadata.component);
            let bytes = std::fs::read(&path).with_context(|| format!("{name}: {} {} is locked, but its component {} cannot be read", name, m.metadata.version, path.display()))?;
            if digest::sha256(&bytes) != locked.component() {
                bail!("{name}: {} does not hash to the {} locked for {}; restore it or bump metadata.version", path.display(), locked.component(), m.metadata.version);
            }
            check_locked_grants(m, locked)?;
            check_abi(m, &rt.admit(&bytes).with_context(|| format!("{name}: refused at admission"))?)?;
            return Ok(None);
        }
        Some(_) => bail!("{name}: its source ({}) is not what {} {} was locked with; bump metadata.version", src.display(), name, m.metadata.version),
        None => {}
    }
    let out = tempfile::Builder::new().suffix(".wasm").tempfile()?;
    let mut cmd = match language {
        Language::Python => {
            let mut c = Command::new(toolchain(&sources.python.join(".venv/bin/componentize-py"), "componentize-py"));
            c.arg("-d").arg(&wit).args(["-w", "skill", "componentize", "app", "-p"]).arg(&src).args(["--stub-wasi", "-o"]).arg(out.path());
            c
        }
        Language::Javascript | Language::Rust => {
            let mut c = Command::new(toolchain(&sources.js.join("node_modules/.bin/componentize-js"), "componentize-js"));
            // Every WASI feature disabled: the component imports the skill world and nothing else.
            c.arg(src.join(entry)).arg("-w").arg(wit.join("skill.wit")).args(["-n", "skill", "-d", "stdio", "random", "clocks", "http", "fetch-event", "-o"]).arg(out.path());
            c
        }
    };
    let output = cmd.output().with_context(|| format!("{name}: running the {} toolchain (scripts/setup.sh installs it)", language.as_str()))?;
    if !output.status.success() {
        bail!("{name}: the {} build failed ({}):\n{}{}", language.as_str(), output.status, String::from_utf8_lossy(&output.stdout), String::from_utf8_lossy(&output.stderr));
    }
    Ok(Some(Built { component: std::fs::read(out.path())?, source: Some(source) }))
}

/// The project-local toolchain binary when it is there, else the one on PATH.
fn toolchain(local: &Path, name: &str) -> PathBuf {
    if local.is_file() { local.to_path_buf() } else { PathBuf::from(name) }
}

/// sha256 over every file under `paths` (its path below the root's own name, and its bytes, in
/// path order), skipping hidden, built and cached files and links, so the digest is the
/// source's and nothing else's, wherever the clone lives.
fn source_digest(paths: &[&Path]) -> Result<digest::Sha256Hex> {
    let mut entries = Vec::new();
    for root in paths {
        let mut files = Vec::new();
        collect_files(root, &mut files)?;
        files.sort();
        let label = root.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        for f in files {
            let bytes = std::fs::read(&f).with_context(|| format!("{}", f.display()))?;
            let rel = f.strip_prefix(root).ok().filter(|r| !r.as_os_str().is_empty()).map(|r| format!("{label}/{}", r.to_string_lossy())).unwrap_or_else(|| label.clone());
            entries.push(json!([rel, digest::sha256(&bytes)]));
        }
    }
    Ok(digest::canonical_sha256(&Value::Array(entries)))
}

fn collect_files(p: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    if p.is_file() {
        out.push(p.to_path_buf());
        return Ok(());
    }
    for e in std::fs::read_dir(p).with_context(|| format!("{}", p.display()))? {
        let e = e?;
        let path = e.path();
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        // Hidden files (editor swaps, a venv) and build products are not source; a link is not
        // followed (it could loop, or reach outside the source).
        if name.starts_with('.') || matches!(name.as_str(), "__pycache__" | "node_modules" | "skill.wasm") || name.ends_with(".pyc") || e.file_type()?.is_symlink() {
            continue;
        }
        collect_files(&path, out)?;
    }
    Ok(())
}

/// Admits a new component for `name`; returns what it did.
fn admit(root: &Path, name: &str, component_path: &Path) -> Result<Vec<String>> {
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
    let said = install(root, &dir, &rt, Built { component, source: None }, &mut lock)?.apply()?;
    write_lock(root, &lock)?;
    Ok(vec![said])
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

/// The component's ABI must be the one its SKILL.md declares (when it declares one).
fn check_abi(m: &library::Manifest, admitted: &agentic_skills::runtime::Admitted) -> Result<()> {
    match &m.metadata.abi {
        Some(abi) if abi != admitted.abi.version() => bail!("{}: metadata.abi is {abi}, but the component is built against {}", m.name, admitted.abi),
        _ => Ok(()),
    }
}

/// A locked version's grants must be what the manifest grants now: widening allowed-tools or
/// limits is a new version, as changed bytes are.
fn check_locked_grants(m: &library::Manifest, locked: &library::Locked) -> Result<()> {
    match locked {
        library::Locked::Granted { grants, .. } if *grants != library::grants_digest(m) => {
            bail!("{}: allowed-tools or metadata.limits changed but metadata.version is still {}; bump the version", m.name, m.metadata.version)
        }
        _ => Ok(()),
    }
}

/// What installing one component writes, checked and not yet written.
struct Install {
    line: String,
    /// (path, bytes), in order: the archived previous component, the component, the SKILL.md.
    writes: Vec<(PathBuf, Vec<u8>)>,
}

impl Install {
    fn apply(self) -> Result<String> {
        for (path, bytes) in self.writes {
            if let Some(parent) = path.parent() {
                std::fs::create_dir_all(parent)?;
            }
            std::fs::write(&path, bytes).with_context(|| format!("writing {}", path.display()))?;
        }
        Ok(self.line)
    }
}

/// Checks making a built component the skill's current version, and enters it in `lock`
/// (in memory): admits it (its ABI must be the one `metadata.abi` declares), refuses a changed
/// component or grant under an already locked version, and plans keeping the previous component
/// addressable by digest in `skills/.archive/`, the component, and its digest in SKILL.md.
/// Nothing is written until every skill of a build is checked, so a refusal leaves the library
/// as it was.
fn install(root: &Path, dir: &Path, rt: &Runtime, built: Built, lock: &mut Lock) -> Result<Install> {
    let (m, text) = read_manifest(dir)?;
    let name = m.name.clone();
    let component = built.component;
    let admitted = rt.admit(&component).with_context(|| format!("{name}: refused at admission"))?;
    check_abi(&m, &admitted)?;
    let digest = digest::sha256(&component);
    let grants = library::grants_digest(&m);
    let versions = lock.entry(name.clone()).or_default();
    // Re-admitting the locked bytes keeps the source digest they were locked with.
    let mut source = built.source;
    if let Some(locked) = versions.get(&m.metadata.version) {
        if locked.component() != digest {
            bail!("{name}: the component changed but metadata.version is still {} (locked to {}); bump the version", m.metadata.version, locked.component());
        }
        check_locked_grants(&m, locked)?;
        source = source.or_else(|| locked.source().map(|s| s.to_string().into()));
    }
    let mut writes = Vec::new();
    let current = dir.join(&m.metadata.component);
    if let Ok(previous) = std::fs::read(&current)
        && digest::sha256(&previous) != digest
    {
        writes.push((library::archived(root, &digest::sha256(&previous)), previous));
    }
    versions.insert(m.metadata.version.clone(), library::Locked::Granted { component: digest.clone(), grants, source });
    let line = format!("{name} {} {digest} ({} bytes, {})", m.metadata.version, component.len(), admitted.abi);
    writes.push((current, component));
    writes.push((dir.join(library::MANIFEST), text.replacen(&format!("sha256: \"{}\"", m.metadata.sha256), &format!("sha256: \"{digest}\""), 1).into_bytes()));
    Ok(Install { line, writes })
}

fn test(root: &Path, name: &str, fixtures: &[PathBuf], digest: Option<&str>, json: bool) -> Result<i32> {
    let l = library(root)?;
    let e = entry(&l, name)?;
    let component = match digest {
        None => e.component_path.clone(),
        Some(d) => locked_component(&l, root, name, d)?,
    };
    let bytes = std::fs::read(&component)?;
    if let Some(d) = digest
        && digest::sha256(&bytes) != d
    {
        bail!("{}: its bytes no longer hash to {d}", component.display());
    }
    let files: Vec<PathBuf> = if fixtures.is_empty() { library::fixtures(&e.dir) } else { fixtures.to_vec() };
    if files.is_empty() {
        bail!("{name} has no fixtures (skills/{name}/tests/*.json) and none were given");
    }
    let rt = runtime()?;
    let admitted = rt.admit(&bytes)?;
    let mut failed = 0;
    let mut results = Vec::new();
    for f in &files {
        let case: TestCase = serde_json::from_str(&std::fs::read_to_string(f)?).with_context(|| format!("fixture {}", f.display()))?;
        let report = rt.run(&admitted, Box::new(FixtureHost::new(case.fixture)), &e.manifest.allowed_tools, &e.limits(), &case.input);
        let mut why = Vec::new();
        if let Some(calls) = &case.expect.calls {
            let made: Vec<&str> = report.attempts.iter().map(|a| a.tool.as_str()).collect();
            if made != calls.iter().map(String::as_str).collect::<Vec<_>>() {
                why.push(format!("calls [{}], expected [{}]", made.join(", "), calls.join(", ")));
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
                if let Some(text) = case.expect.message.as_deref().filter(|t| !f.to_string().contains(t)) {
                    why.push(format!("failed with \"{f}\", which does not contain \"{text}\""));
                }
            }
            (Err(f), None) => why.push(format!("failed: {f}")),
        }
        failed += usize::from(!why.is_empty());
        if json {
            results.push(json!({ "fixture": f, "ok": why.is_empty(), "problems": why }));
        } else if why.is_empty() {
            println!("ok   {name} {}", f.display());
        } else {
            println!("FAIL {name} {}: {}", f.display(), why.join("; "));
        }
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&json!({ "skill": name, "passed": files.len() - failed, "failed": failed, "fixtures": results }))?);
    } else {
        println!("{} passed, {failed} failed", files.len() - failed);
    }
    Ok(if failed == 0 { 0 } else { 1 })
}

/// The component of a locked version of `name` by digest, current or archived.
fn locked_component(l: &Library, root: &Path, name: &str, d: &str) -> Result<PathBuf> {
    l.component_by_digest(root, name, d).with_context(|| format!("--digest {d}: no locked version of {name} has that digest with its component present (see {}/LIBRARY.lock)", root.display()))
}

/// The skill library at `--skills`; a folder that cannot be read is input error (exit 2).
fn library(root: &Path) -> Result<Library> {
    Library::load(root).map_err(|e| super::BadInput(format!("--skills {}: cannot read the skill library: {e}", root.display())).into())
}

/// Runs a skill for real. With `--run` and no `--skills`, the library is the one the run's
/// objective names (as its rounds use), not `./skills`.
fn run_skill(skills: Option<&Path>, name: &str, input: &str, tools: Option<&Path>, run: Option<&Path>, digest: Option<&str>) -> Result<i32> {
    let input: Value = serde_json::from_str(input).map_err(|e| super::BadInput(format!("--input is not JSON: {e}")))?;
    if !input.is_object() {
        return Err(super::BadInput(format!("--input must be a JSON object, not {input}")).into());
    }
    let (ledger, objective, run_dir, scratch, tools, root) = match run {
        Some(r) => {
            let scope = crate::campaign::open_for_calls(r, tools, true)?;
            let run_dir = scope.ledger.run_dir().to_path_buf();
            let bound = scope.loaded.objective.skills_dir(&scope.loaded.path);
            let root = skills.map(Path::to_path_buf).unwrap_or(if bound.is_dir() { bound } else { PathBuf::from("skills") });
            (Some(scope.ledger), Some(scope.loaded.objective), run_dir, None, scope.tools, root)
        }
        None => {
            let t = agentic_tools::invoke::scratch_run_dir()?;
            let root = skills.map_or_else(|| PathBuf::from("skills"), Path::to_path_buf);
            (None, None, t.path().to_path_buf(), Some(t), tools.unwrap_or(Path::new(crate::campaign::DEFAULT_TOOLS)).to_path_buf(), root)
        }
    };
    let root = root.as_path();
    let l = library(root)?;
    let e = entry(&l, name)?;
    let (component, caller) = match digest {
        None => (e.component_path.clone(), e.caller()),
        Some(d) => (locked_component(&l, root, name, d)?, format!("skill:{name}@{d}")),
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
