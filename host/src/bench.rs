//! `agentic-robot bench`: measurements of the host itself, printed as numbers (JSON behind
//! `--json`). Benchmarks are never timed assertions in tests.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Instant;

use anyhow::{Context, Result, bail};

use crate::campaign;
use agentic_engine::round::Phase;
use agentic_ledger::Ledger;

#[derive(clap::Subcommand, Debug)]
pub enum BenchCommand {
    /// Resume latency: from spawning `agentic-robot resume` to the exit of a process that
    /// completed one new durable phase, against ledger size.
    Resume {
        /// Ledger sizes to measure, in committed rounds.
        #[arg(long, value_delimiter = ',', default_value = "10,1000,10000")]
        rounds: Vec<u64>,
        /// Resumes timed per size.
        #[arg(long, default_value_t = 15)]
        samples: usize,
    },
    /// Invocation-pipeline overhead over a bare spawn of the same process.
    Invoke {
        /// Calls timed (each through the pipeline and as a bare spawn).
        #[arg(long, default_value_t = 300)]
        calls: usize,
    },
    /// Skill sandbox: instantiate + run of a trivial skill, a skill making 100 registry lookups,
    /// against spawning Python for the same lookups; and per language (a library skill each in
    /// Rust, Python and JavaScript): component size, cold compile, cached load and the cost of
    /// one run on its first fixture.
    Skills {
        /// Skill runs timed per language.
        #[arg(long, default_value_t = 2000)]
        runs: usize,
        /// The guests' workspace (its release build holds the hostile/bench module).
        #[arg(long, default_value = "skills-wasm")]
        skills_wasm: std::path::PathBuf,
        /// The skill library (for the compile and cache-load timings).
        #[arg(long, default_value = "skills")]
        skills: std::path::PathBuf,
    },
    /// The Python backend: worker start, warm call latency, and seconds per evaluation episode
    /// through the host (worker + evaluator + the host's parse) against a plain Python loop.
    Backend {
        /// Episodes per task for the overhead comparison.
        #[arg(long, default_value_t = 20)]
        episodes: u64,
        /// The shipped suite whose environments are timed (quick, mw10, mt10, fetch).
        #[arg(long, default_value = "quick")]
        suite: String,
        /// Tasks of the suite (default: all of them).
        #[arg(long, value_delimiter = ',')]
        tasks: Vec<String>,
        /// Warm calls timed.
        #[arg(long, default_value_t = 500)]
        calls: usize,
        /// Interleaved host/plain repetitions of the overhead comparison.
        #[arg(long, default_value_t = 5)]
        repeats: usize,
        /// The tool descriptors (for the evaluator and the worker's paths).
        #[arg(long, default_value = "tools")]
        tools: std::path::PathBuf,
    },
    /// Evaluation fan-out: seconds for one evaluation block of an objective (every task x the
    /// block's seeds, the expert policy) through the engine's fenced fan-out on each executor,
    /// the fan-out's own cost against one unsharded evaluator call, and the aggregator's cost
    /// per accepted partial (its ledger transaction with fsync).
    Measure {
        /// The objective whose block, evaluator and tools are used.
        #[arg(long, default_value = "examples/mw10/objective.yaml")]
        objective: std::path::PathBuf,
        /// Seeds per task (default: the objective's own block).
        #[arg(long)]
        seeds: Option<u64>,
        /// Executors to time, `local:WORKERS` or `ray:WORKERS`.
        #[arg(long, value_delimiter = ',', default_value = "local:1,local:2,ray:2")]
        executors: Vec<String>,
        /// Interleaved repetitions per executor (medians are reported).
        #[arg(long, default_value_t = 3)]
        repeats: usize,
        /// Partials offered to time the aggregator.
        #[arg(long, default_value_t = 200)]
        partials: usize,
    },
    /// Registry load and lookup latency for many tools.
    Registry {
        /// Descriptors in the registry loaded.
        #[arg(long, default_value_t = 1000)]
        tools: usize,
        /// Lookups timed.
        #[arg(long, default_value_t = 100_000)]
        lookups: usize,
    },
}

/// Runs one benchmark; `json` prints its figures as one JSON document.
pub fn run(cmd: BenchCommand, json: bool) -> Result<i32> {
    match cmd {
        BenchCommand::Resume { rounds, samples } => resume(&rounds, samples, json),
        BenchCommand::Invoke { calls } => invoke_overhead(calls, json),
        BenchCommand::Registry { tools, lookups } => registry_lookup(tools, lookups, json),
        BenchCommand::Backend { episodes, suite, tasks, calls, repeats, tools } => backend_bench(episodes, &suite, &tasks, calls, repeats.max(1), &tools, json),
        BenchCommand::Skills { runs, skills_wasm, skills } => skills_bench(runs, &skills_wasm, &skills, json),
        BenchCommand::Measure { objective, seeds, executors, repeats, partials } => measure_bench(&objective, seeds, &executors, repeats.max(1), partials.max(1), json),
    }
}

/// Writes a descriptor for a trivial tool named `name` (runs `/bin/true`).
fn trivial_descriptor(dir: &Path, name: &str) -> Result<()> {
    let text = format!(
        "name = \"{name}\"\nversion = \"1\"\nkind = \"other\"\ndescription = \"d\"\nwhen_to_use = \"w\"\ntimeout_s = 10\ninvocable = true\n[invoke]\nargv = [\"/bin/true\", \"{{n}}\"]\n[args_schema]\ntype = \"object\"\nproperties.n = {{ type = \"integer\", default = 1 }}\n"
    );
    std::fs::write(dir.join(format!("{name}.toml")), text)?;
    Ok(())
}

fn invoke_overhead(calls: usize, json: bool) -> Result<i32> {
    if calls == 0 {
        bail!("--calls must be at least 1");
    }
    let dir = tempfile::tempdir()?;
    trivial_descriptor(dir.path(), "nop")?;
    let reg = agentic_tools::registry::Registry::load(dir.path(), None)?;
    let tool = reg.get("nop").context("benchmark tool")?;
    let ctx = agentic_tools::invoke::CallContext::new("bench", dir.path());
    let args = serde_json::json!({});
    // A run's ledger for the recorded calls: unkeyed, and keyed (the intent's extra transaction).
    let run = dir.path().join("run");
    let header =
        agentic_ledger::Header { run_id: "bench".into(), objective_digest: Default::default(), objective_path: String::new(), format_version: agentic_ledger::FORMAT_VERSION, key_fingerprint: None };
    let ledger = agentic_ledger::Ledger::create(&run, &header, &serde_json::Value::Null, &agentic_ledger::schema::RunState::new("bench".into(), Default::default()))?;
    let mut keyed_ctx = agentic_tools::invoke::CallContext::new("bench", &run);
    keyed_ctx.effects = Some(agentic_tools::effect::Scope::durable("bench"));
    let (mut recorded, mut keyed) = (Vec::new(), Vec::new());
    let mut bare = Vec::new();
    let mut piped = Vec::new();
    let mut pipeline = Vec::new();
    for _ in 0..calls {
        let t = Instant::now();
        agentic_tools::invoke::call_recorded(tool, &args, &ctx, Some(&ledger))??;
        recorded.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        agentic_tools::invoke::call_recorded(tool, &args, &keyed_ctx, Some(&ledger))??;
        keyed.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        Command::new("/bin/true").arg("1").status()?;
        bare.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        Command::new("/bin/true").arg("1").stdout(Stdio::piped()).stderr(Stdio::piped()).output()?;
        piped.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        let e = agentic_tools::invoke::call(tool, &args, &ctx)?;
        pipeline.push(t.elapsed().as_secs_f64() * 1e3);
        if e.exit_code != Some(0) {
            bail!("benchmark tool failed: {e:?}");
        }
    }
    let (b50, p50, c50) = (quantile(&mut bare, 0.5), quantile(&mut piped, 0.5), quantile(&mut pipeline, 0.5));
    let (b90, c90) = (quantile(&mut bare, 0.9), quantile(&mut pipeline, 0.9));
    let (r50, k50, k90) = (quantile(&mut recorded, 0.5), quantile(&mut keyed, 0.5), quantile(&mut keyed, 0.9));
    let out = serde_json::json!({
        "calls": calls,
        "bare_spawn_ms": { "p50": b50, "p90": b90 },
        "spawn_with_captured_output_ms": { "p50": p50 },
        "pipeline_ms": { "p50": c50, "p90": c90 },
        "added_p50_ms": c50 - b50,
        "recorded_ms": { "p50": r50 },
        "recorded_with_key_ms": { "p50": k50, "p90": k90 },
        "key_added_p50_ms": k50 - r50,
    });
    if json {
        println!("{out}");
    } else {
        eprintln!(
            "{calls} calls of /bin/true: bare spawn p50 {b50:.3} ms (p90 {b90:.3}); with captured output p50 {p50:.3} ms; full pipeline p50 {c50:.3} ms (p90 {c90:.3}); added p50 {:.3} ms",
            c50 - b50
        );
        eprintln!("recorded in a run's ledger p50 {r50:.3} ms; with its idempotency key (intent + receipt) p50 {k50:.3} ms (p90 {k90:.3}); the key adds p50 {:.3} ms", k50 - r50);
    }
    Ok(0)
}

fn backend_bench(episodes: u64, suite: &str, tasks: &[String], calls: usize, repeats: usize, tools: &Path, json: bool) -> Result<i32> {
    use agentic_backend::{self as backend, CallEnd, Worker, protocol::Outcome};
    let spec = agentic_objective::suite::shipped(suite).with_context(|| format!("--suite: {suite:?} is not a shipped suite ({})", agentic_objective::suite::shipped_names().join(", ")))?;
    let tasks: Vec<String> = if tasks.is_empty() { spec.task_names().into_iter().map(str::to_owned).collect() } else { tasks.to_vec() };
    let tasks = tasks.as_slice();
    let registry = agentic_tools::registry::Registry::load(tools, None)?;
    let evaluator = registry.get("evaluator").context("no evaluator descriptor")?;
    let config = evaluator.worker_config().context("the evaluator is not a Python tool")?;
    let timeout = std::time::Duration::from_secs(600);
    let mut starts = Vec::new();
    for _ in 0..5 {
        let t = Instant::now();
        let w = Worker::start(&config, timeout).map_err(|e| anyhow::anyhow!("worker start: {e:?}"))?;
        starts.push(t.elapsed().as_secs_f64() * 1e3);
        drop(w);
    }
    let dir = tempfile::tempdir()?;
    let answered = |f: &backend::Finished| match &f.end {
        CallEnd::Answered(Outcome::Ok(v)) => Ok(v.clone()),
        other => bail!("backend call failed: {other:?}: {}", String::from_utf8_lossy(&f.stderr)),
    };
    let nothing = &mut |_: &backend::protocol::Progress| {};
    backend::shutdown();
    let first = backend::call(
        &config,
        "agentic_backend.suite:reset_for_bench",
        &serde_json::json!({ "suite": spec.to_json(), "task": tasks[0] }),
        dir.path(),
        timeout,
        &mut backend::Hooks { on_progress: nothing, stop: &|| false },
    );
    answered(&first)?;
    let first_ms = first.elapsed.as_secs_f64() * 1e3;
    let mut warm = Vec::with_capacity(calls);
    for _ in 0..calls {
        let f = backend::call(&config, "agentic_backend.suite:tasks_of", &serde_json::json!("quick"), dir.path(), timeout, &mut backend::Hooks { on_progress: nothing, stop: &|| false });
        answered(&f)?;
        warm.push(f.elapsed.as_secs_f64() * 1e3);
    }
    // Seconds per episode: the host's measurement path against the same rollouts in plain Python.
    let expert = dir.path().join("expert.json");
    std::fs::write(&expert, br#"{"policy": "expert"}"#)?;
    let seeds: Vec<u64> = (0..episodes).collect();
    let set = agentic_measure::episode_set(tasks, &seeds);
    let mut ctx = agentic_tools::invoke::CallContext::new("bench", dir.path());
    ctx.suite = Some(spec.clone());
    agentic_measure::run_evaluator(evaluator, &expert, &dir.path().join("warmup"), &agentic_measure::episode_set(tasks, &[0]), &ctx)?;
    let venv_python = config.venv.as_ref().map(|v| v.join("bin/python")).context("the evaluator has no venv")?;
    let script = format!(
        "import sys, time, json\nsys.path.insert(0, {path:?})\nfrom agentic_backend import suite\non = suite.of({suite:?})\nexperts = {{t: on.expert_act(t) for t in {tasks:?}}}\nfor t in {tasks:?}: on.reset(t, 0)\nstart = time.perf_counter()\nwins = 0\nfor t in {tasks:?}:\n    for s in range({episodes}):\n        wins += on.rollout(t, s, experts[t])['success']\nprint(json.dumps({{'seconds': time.perf_counter() - start, 'wins': wins}}))\n",
        path = config.python_path.display().to_string(),
    );
    // Interleaved repetitions, medians: this machine's noise is larger than the effect.
    let (mut host, mut plain) = (Vec::new(), Vec::new());
    for rep in 0..repeats {
        let t = Instant::now();
        let (evaluation, _) = agentic_measure::run_evaluator(evaluator, &expert, &dir.path().join(format!("eval-{rep}")), &set, &ctx)?;
        let outcomes = agentic_measure::parse_episodes(&evaluation.raw, &set)?;
        host.push(t.elapsed().as_secs_f64() / set.len() as f64);
        let out = Command::new(&venv_python).arg("-c").arg(&script).env("OMP_NUM_THREADS", "1").env("OPENBLAS_NUM_THREADS", "1").env("PYTHONWARNINGS", "ignore").output()?;
        if !out.status.success() {
            bail!("plain Python loop failed: {}", String::from_utf8_lossy(&out.stderr));
        }
        let p: serde_json::Value = serde_json::from_slice(&out.stdout)?;
        plain.push(p["seconds"].as_f64().context("plain loop output")? / set.len() as f64);
        if p["wins"].as_u64() != Some(agentic_measure::successes(&outcomes)) {
            bail!("the plain loop and the host disagree on successes: {} vs {}", p["wins"], agentic_measure::successes(&outcomes));
        }
    }
    let (host_s, plain_s) = (quantile(&mut host, 0.5), quantile(&mut plain, 0.5));
    let result = serde_json::json!({
        "suite": suite,
        "worker_start_ms": { "p50": quantile(&mut starts, 0.5), "max": quantile(&mut starts, 1.0) },
        "first_call_with_imports_ms": first_ms,
        "warm_call_ms": { "p50": quantile(&mut warm, 0.5), "p99": quantile(&mut warm, 0.99) },
        "episodes": set.len(),
        "repeats": repeats,
        "host_s_per_episode": host_s,
        "plain_python_s_per_episode": plain_s,
        "overhead_pct": 100.0 * (host_s / plain_s - 1.0),
    });
    if json {
        println!("{result}");
    } else {
        println!(
            "suite {suite}: worker start p50 {:.1} ms; first call (imports the suite's packages, builds an env) {first_ms:.0} ms; warm call p50 {:.3} ms, p99 {:.3} ms\n{} episodes x {repeats} interleaved repeats, medians: host {:.4} s/episode, plain Python {:.4} s/episode, overhead {:+.1}%",
            result["worker_start_ms"]["p50"].as_f64().unwrap_or(f64::NAN),
            result["warm_call_ms"]["p50"].as_f64().unwrap_or(f64::NAN),
            result["warm_call_ms"]["p99"].as_f64().unwrap_or(f64::NAN),
            set.len(),
            host_s,
            plain_s,
            result["overhead_pct"].as_f64().unwrap_or(f64::NAN)
        );
    }
    Ok(0)
}

fn registry_lookup(tools: usize, lookups: usize, json: bool) -> Result<i32> {
    let dir = tempfile::tempdir()?;
    for i in 0..tools {
        trivial_descriptor(dir.path(), &format!("tool-{i:05}"))?;
    }
    let t = Instant::now();
    let reg = agentic_tools::registry::Registry::load(dir.path(), None)?;
    let load_ms = t.elapsed().as_secs_f64() * 1e3;
    if reg.len() != tools {
        bail!("loaded {} of {tools} tools: {:?}", reg.len(), reg.rejected.first());
    }
    let names: Vec<String> = (0..lookups).map(|i| format!("tool-{:05}", (i * 7919) % tools.max(1))).collect();
    let mut ns = Vec::with_capacity(lookups);
    for n in &names {
        let t = Instant::now();
        let found = reg.get(n).is_some();
        ns.push(t.elapsed().as_secs_f64() * 1e9);
        if !found {
            bail!("lookup of {n} failed");
        }
    }
    let t = Instant::now();
    let listed = reg.tools().count();
    let list_us = t.elapsed().as_secs_f64() * 1e6;
    let (p50, p99) = (quantile(&mut ns, 0.5), quantile(&mut ns, 0.99));
    let out = serde_json::json!({ "tools": tools, "load_ms": load_ms, "lookup_ns": { "p50": p50, "p99": p99 }, "list_all_us": list_us, "listed": listed });
    if json {
        println!("{out}");
    } else {
        eprintln!("{tools} tools: load (parse + schema + compile) {load_ms:.1} ms; lookup p50 {p50:.0} ns, p99 {p99:.0} ns; iterate all {list_us:.1} us");
    }
    Ok(0)
}

/// One row of the resume benchmark.
#[derive(Debug, serde::Serialize)]
struct ResumeRow {
    rounds: u64,
    events: u64,
    ledger_bytes: u64,
    samples: usize,
    median_ms: f64,
    p90_ms: f64,
    /// Open + lock + new generation + state read, in process (no spawn).
    in_process_median_ms: f64,
}

fn resume(sizes: &[u64], samples: usize, json: bool) -> Result<i32> {
    if samples == 0 {
        bail!("--samples must be at least 1");
    }
    let exe = std::env::current_exe().context("locating the agentic-robot binary")?;
    let mut rows = Vec::new();
    for &n in sizes {
        let dir = tempfile::tempdir()?;
        let run = build_ledger(dir.path(), n)?;
        let (events, ledger_bytes) = {
            let l = Ledger::open_read_only(&run)?;
            (l.event_count()?, std::fs::metadata(run.join(agentic_ledger::LEDGER_FILE))?.len())
        };
        let mut spawn_ms = Vec::new();
        let mut local_ms = Vec::new();
        for i in 0..samples {
            let copy = dir.path().join(format!("sample-{i}"));
            copy_dir(&run, &copy)?;
            let t = Instant::now();
            let status = Command::new(&exe).args(["resume", copy.to_str().context("utf-8 path")?, "--max-phases", "1", "--quiet"]).stdout(Stdio::null()).status()?;
            spawn_ms.push(t.elapsed().as_secs_f64() * 1e3);
            if !status.success() {
                bail!("resume of a {n}-round ledger failed: {status}");
            }
            let t = Instant::now();
            let l = Ledger::open(&copy)?;
            l.write(0, |w| w.next(agentic_ledger::Counter::Generation).map(|_| ()))?;
            let _ = l.state()?;
            local_ms.push(t.elapsed().as_secs_f64() * 1e3);
            std::fs::remove_dir_all(&copy)?;
        }
        let row =
            ResumeRow { rounds: n, events, ledger_bytes, samples, median_ms: quantile(&mut spawn_ms, 0.5), p90_ms: quantile(&mut spawn_ms, 0.9), in_process_median_ms: quantile(&mut local_ms, 0.5) };
        if !json {
            eprintln!(
                "{n:>6} rounds  {events:>7} events  {:>9} bytes  resume median {:.2} ms  p90 {:.2} ms  (in-process open+generation {:.2} ms)",
                ledger_bytes, row.median_ms, row.p90_ms, row.in_process_median_ms
            );
        }
        rows.push(row);
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
    }
    Ok(0)
}

/// Builds a run with `n` committed rounds (durably, as a real run would): the engine, the
/// scripted backend and its gate, driven by [`Rotation`] so no class ever closes, one look per
/// challenger, and pools and budgets sized so nothing ends the run before round `n`.
fn build_ledger(dir: &Path, n: u64) -> Result<std::path::PathBuf> {
    let mut text = agentic_objective::EXAMPLE.to_string();
    for (from, to) in [
        ("max_rounds: 12", format!("max_rounds: {}", n + 100)),
        ("tasks: [reach, push]", "tasks: [reach]".into()),
        ("seeds: { start: 0, count: 50 }", "seeds: { start: 0, count: 10 }".into()),
        ("episodes: 100", "episodes: 10".into()),
        ("evaluation: { start: 0, count: 100000 }", format!("evaluation: {{ start: 0, count: {} }}", 10 * (n + 100))),
        ("training: { start: 100000, count: 900000 }", format!("training: {{ start: {}, count: 1000 }}", 10 * (n + 100))),
        ("max_looks: 12", "max_looks: 1".into()),
        ("max_episodes: 40000", "max_episodes: 1000000000000".into()),
        ("max_wall_time_s: 3600", "max_wall_time_s: 100000000".into()),
        ("target: 0.8", "target: 1.0".into()),
        ("comparison: \">=\"", "comparison: \">\"".into()),
    ] {
        if !text.contains(from) {
            bail!("the benchmark's objective no longer has `{from}` to replace (the example objective changed)");
        }
        text = text.replace(from, &to);
    }
    let obj = dir.join("objective.yaml");
    std::fs::write(&obj, text)?;
    let (ledger, loaded) = campaign::create(&obj, None)?;
    let run = loaded.run_dir.clone();
    let phases = n * Phase::ALL.len() as u64;
    let mut controller = Rotation::default();
    let mut backend = campaign::backend_for(&loaded, &ledger)?;
    let outcome = agentic_engine::round::Engine::start(ledger, loaded, &mut controller, backend.as_mut())?.run(Some(phases), |_, _| {})?;
    let rounds = Ledger::open_read_only(&run)?.state()?.round.round;
    if rounds != n {
        bail!("benchmark ledger has {rounds} rounds, wanted {n} ({outcome:?})");
    }
    Ok(run)
}

/// The benchmark's controller: the baseline, then the scripted classes in turn, for ever (the
/// autopilot would rightly close them and stop for a person long before 10,000 rounds).
#[derive(Default)]
struct Rotation {
    next: usize,
}

impl agentic_engine::round::Controller for Rotation {
    fn name(&self) -> String {
        "bench-rotation".into()
    }

    fn analyze(&mut self, ctx: &agentic_engine::round::RoundContext<'_>) -> Result<agentic_engine::round::ActionSet> {
        let class = if ctx.state.champion.is_none() { "baseline" } else { agentic_engine::scripted::CLASSES[self.next % agentic_engine::scripted::CLASSES.len()].0 };
        self.next += 1;
        let skill = if class == "baseline" { "collect-demos" } else { class };
        let action = agentic_engine::round::Action { skill: skill.into(), tool: "recorder".into(), params: serde_json::Value::Null };
        Ok(agentic_engine::round::ActionSet { actions: vec![action], strategy_class: class.into(), rationale: "benchmark rotation".into() })
    }
}

fn copy_dir(from: &Path, to: &Path) -> Result<()> {
    std::fs::create_dir_all(to)?;
    for entry in std::fs::read_dir(from)? {
        let entry = entry?;
        let dest = to.join(entry.file_name());
        if entry.file_type()?.is_dir() {
            copy_dir(&entry.path(), &dest)?;
        } else {
            std::fs::copy(entry.path(), &dest)?;
            // Flush the copy now, so the timed resume does not pay for writing back its pages.
            std::fs::File::open(&dest)?.sync_all()?;
        }
    }
    Ok(())
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn skills_bench(runs: usize, skills_wasm: &Path, library: &Path, json: bool) -> Result<i32> {
    use agentic_skills::fixture::{Fixture, FixtureHost};
    use agentic_skills::runtime::{Limits, Runtime};
    if runs == 0 {
        bail!("--runs must be at least 1");
    }
    let err = |e: agentic_skills::runtime::RuntimeError| anyhow::anyhow!("{e:#}");
    let core = std::fs::read(skills_wasm.join("target/wasm32-unknown-unknown/release/hostile.wasm")).context("the bench module: run scripts/build-skills.sh")?;
    let component = agentic_skills::componentize(&core)?;
    let rt = Runtime::new(None).map_err(err)?;
    let skill = rt.admit(&component)?;
    let fixture: Fixture = serde_json::from_value(serde_json::json!({ "tools": [ { "name": "trainer", "kind": "trainer" }, { "name": "evaluator", "kind": "evaluator", "invocable": false } ] }))?;
    let time_runs = |input: serde_json::Value| -> Result<Vec<f64>> {
        let mut us = Vec::with_capacity(runs);
        for _ in 0..runs {
            let host = Box::new(FixtureHost::new(fixture.clone()));
            let t = Instant::now();
            let r = rt.run(&skill, host, &[], &Limits::default(), &input);
            us.push(t.elapsed().as_secs_f64() * 1e6);
            if let Err(f) = r.outcome {
                bail!("bench skill failed: {f}");
            }
        }
        Ok(us)
    };
    let mut trivial = time_runs(serde_json::json!({ "params": { "mode": "ok" } }))?;
    let mut lookups = time_runs(serde_json::json!({ "params": { "mode": "lookups", "n": 100 } }))?;
    let languages = [("rust", "continue-training"), ("python", "survey-tools"), ("javascript", "survey-collect")]
        .into_iter()
        .map(|(language, name)| language_costs(language, &library.join(name), runs.min(50)))
        .collect::<Result<Vec<_>>>()?;
    // The same 100 lookups by a fresh Python process reading the registry from a JSON file.
    let dir = tempfile::tempdir()?;
    let registry_json = dir.path().join("registry.json");
    std::fs::write(&registry_json, serde_json::to_vec(&fixture.tools)?)?;
    let script = "import json, sys\ntools = {t['name']: t for t in json.load(open(sys.argv[1]))}\nprint(sum(1 for i in range(100) if ('trainer' if i % 2 == 0 else 'evaluator') in tools))\n";
    let script_path = dir.path().join("lookups.py");
    std::fs::write(&script_path, script)?;
    // Resolve the interpreter once (a pyenv shim would add its own start-up to every spawn).
    let exe = Command::new("python3").args(["-c", "import sys; print(sys.executable)"]).output()?;
    let python = String::from_utf8(exe.stdout)?.trim().to_string();
    let py_runs = runs.min(200);
    let mut py = Vec::with_capacity(py_runs);
    for _ in 0..py_runs {
        let t = Instant::now();
        let out = Command::new(&python).arg(&script_path).arg(&registry_json).output()?;
        py.push(t.elapsed().as_secs_f64() * 1e6);
        if !out.status.success() {
            bail!("python lookup failed");
        }
    }
    let (t50, l50, p50) = (quantile(&mut trivial, 0.5), quantile(&mut lookups, 0.5), quantile(&mut py, 0.5));
    let out = serde_json::json!({
        "runs": runs,
        "trivial_run_us": { "p50": t50, "p90": quantile(&mut trivial, 0.9) },
        "lookups_100_run_us": { "p50": l50, "p90": quantile(&mut lookups, 0.9) },
        "languages": languages,
        "python_process_lookups_100_us": { "p50": p50 },
        "python_over_wasm_ratio": p50 / l50,
    });
    if json {
        println!("{out}");
    } else {
        eprintln!("trivial skill instantiate+run p50 {t50:.1} us; 100 registry lookups p50 {l50:.1} us; python process doing the same lookups p50 {p50:.0} us ({:.0}x the wasm run)", p50 / l50);
        eprintln!("{:<11} {:<18} {:>10} {:>16} {:>15} {:>14}", "language", "skill", "bytes", "cold compile ms", "cache load ms", "run p50 ms");
        for l in &languages {
            eprintln!("{:<11} {:<18} {:>10} {:>16.0} {:>15.2} {:>14.2}", l.language, l.skill, l.bytes, l.cold_compile_ms, l.cache_load_ms, l.run_ms_p50);
        }
    }
    Ok(0)
}

/// What one language costs the sandbox, measured on a library skill written in it.
#[derive(serde::Serialize)]
struct LanguageCosts {
    language: &'static str,
    skill: String,
    bytes: usize,
    /// Compiling the component with an empty cache.
    cold_compile_ms: f64,
    /// Admitting it again from a new runtime: the compiled code loads from the cache.
    cache_load_ms: f64,
    /// One run (a fresh instance, the skill's `run` on the first fixture it succeeds on, with the
    /// fixture's replies).
    run_ms_p50: f64,
    run_ms_p90: f64,
}

fn language_costs(language: &'static str, dir: &Path, runs: usize) -> Result<LanguageCosts> {
    use agentic_skills::fixture::{Fixture, FixtureHost};
    use agentic_skills::runtime::Runtime;
    let err = |e: agentic_skills::runtime::RuntimeError| anyhow::anyhow!("{e:#}");
    let (manifest, _, _) = agentic_library::read_manifest(dir).map_err(|p| anyhow::anyhow!("{p}"))?;
    let component = std::fs::read(dir.join(&manifest.metadata.component)).with_context(|| format!("{}: its component", dir.display()))?;
    let cache = tempfile::tempdir()?;
    let t = Instant::now();
    Runtime::new(Some(cache.path())).map_err(err)?.admit(&component)?;
    let cold_compile_ms = t.elapsed().as_secs_f64() * 1e3;
    let rt = Runtime::new(Some(cache.path())).map_err(err)?;
    let t = Instant::now();
    let skill = rt.admit(&component)?;
    let cache_load_ms = t.elapsed().as_secs_f64() * 1e3;
    let fixtures = agentic_library::fixtures(dir);
    // The first fixture the skill succeeds on: a whole run, not one cut short by a refusal.
    let mut cases = Vec::new();
    for f in &fixtures {
        cases.push((f, serde_json::from_slice::<serde_json::Value>(&std::fs::read(f)?)?));
    }
    let (first, case) = cases.iter().find(|(_, c)| c["expect"]["failure"].is_null()).or(cases.first()).with_context(|| format!("{}: no fixture to run", dir.display()))?;
    let fixture: Fixture = serde_json::from_value((*case).clone())?;
    let limits = agentic_library::Limits::default().with(&manifest.metadata.limits);
    let mut ms = Vec::with_capacity(runs);
    for _ in 0..runs.max(1) {
        let t = Instant::now();
        let report = rt.run(&skill, Box::new(FixtureHost::new(fixture.clone())), &manifest.allowed_tools, &limits, &case["input"]);
        ms.push(t.elapsed().as_secs_f64() * 1e3);
        if let Err(f) = report.outcome
            && case["expect"]["failure"].is_null()
        {
            bail!("{}: its fixture {} failed: {f}", manifest.name, first.display());
        }
    }
    Ok(LanguageCosts { language, skill: manifest.name, bytes: component.len(), cold_compile_ms, cache_load_ms, run_ms_p50: quantile(&mut ms, 0.5), run_ms_p90: quantile(&mut ms, 0.9) })
}

/// One executor's timing in `bench measure`.
#[derive(serde::Serialize)]
struct FanoutTiming {
    executor: String,
    workers: usize,
    shards: usize,
    /// The first evaluation: worker (and cluster) start-up included.
    cold_s: f64,
    /// The block, with warm workers.
    seconds: f64,
    outcomes_digest: String,
    ran_on: Vec<String>,
}

/// An objective `base` adjusted for one benchmark configuration, written beside `dir`.
fn bench_objective(base: &Path, dir: &Path, name: &str, kind: &str, workers: usize, seeds: Option<u64>) -> Result<std::path::PathBuf> {
    let text = std::fs::read_to_string(base).with_context(|| format!("reading {}", base.display()))?;
    let mut v = agentic_core::document::parse_yaml(&text).map_err(|e| anyhow::anyhow!("parsing {}: {e:?}", base.display()))?;
    let folder = std::path::absolute(base)?.parent().map(Path::to_path_buf).unwrap_or_default();
    let o = v.as_object_mut().context("the objective is not a mapping")?;
    o.insert("run_dir".into(), serde_json::json!(dir.join(name)));
    for (field, default) in [("tools", "tools"), ("skills", "skills")] {
        let given = o.get(field).and_then(|t| t.as_str()).unwrap_or(default).to_string();
        o.insert(field.into(), serde_json::json!(folder.join(given)));
    }
    o.insert("executor".into(), serde_json::json!({ "kind": kind, "workers": workers }));
    if let Some(n) = seeds {
        let tasks = o.get("tasks").and_then(|t| t.as_array()).map_or(1, Vec::len) as u64;
        o.insert("seeds".into(), serde_json::json!({ "start": 0, "count": n }));
        o.insert("episodes".into(), serde_json::json!(tasks * n));
        o.insert("budget".into(), serde_json::json!({ "max_rounds": 1 }));
    }
    let path = dir.join(format!("{name}.yaml"));
    std::fs::write(&path, serde_json::to_vec_pretty(&v)?)?;
    Ok(path)
}

/// Evaluates `bytes` on `episodes` through the engine's fan-out under a fresh wait of `ledger`.
fn fan_out_once(
    ledger: &Ledger,
    backend: &crate::metaworld::MetaWorldBackend,
    objective: &agentic_objective::Objective,
    bytes: &[u8],
    episodes: &[agentic_measure::EpisodeId],
    subject: &str,
) -> Result<(f64, Vec<u8>, Vec<String>)> {
    use agentic_engine::fanout::{self, Fanned, Plan};
    use agentic_engine::round::Backend as _;
    let store = agentic_core::artifacts::ArtifactStore::open(ledger.run_dir().join("artifacts"))?;
    let digest = store.put(bytes)?;
    let generation = agentic_engine::round::begin_generation(ledger, "bench")?;
    let plan = Plan::new(subject, vec![digest], episodes, objective.executor.shards(), &objective.evaluator);
    let wait = fanout::launch(ledger, generation, subject, Some(&plan))?;
    let run = fanout::Run { ledger, store: &store, generation, round: 0, wait, evaluator: &objective.evaluator, workers: objective.executor.workers() };
    let t = Instant::now();
    let fanned = fanout::evaluate(&run, &plan, &[bytes.to_vec()], &|job| backend.evaluate(job))?;
    let seconds = t.elapsed().as_secs_f64();
    match fanned {
        Fanned::Done { mut readings, shards } => {
            Ok((seconds, readings.remove(0).evaluation.raw, shards.into_iter().map(|p| format!("shard {}: {} ({} ms)", p.token.shard, p.ran_on, p.wall_ms)).collect()))
        }
        Fanned::Invalid { error, .. } => bail!("the evaluation's lines failed the host's check: {error}"),
    }
}

fn measure_bench(objective: &Path, seeds: Option<u64>, executors: &[String], repeats: usize, partials: usize, json: bool) -> Result<i32> {
    let dir = tempfile::Builder::new().prefix("bench-measure-").tempdir()?;
    let expert = serde_json::to_vec(&serde_json::json!({ "policy": "expert" }))?;
    // Every configuration's run and backend first (each warmed by a small evaluation), then the
    // repetitions interleaved across them, medians reported: this machine's noise is larger
    // than some of the differences measured.
    let mut configs = Vec::new();
    for (i, spec) in executors.iter().enumerate() {
        let (kind, workers) = spec.split_once(':').with_context(|| format!("--executors: {spec:?} is not KIND:WORKERS"))?;
        let workers: usize = workers.parse().with_context(|| format!("--executors: {spec:?}: WORKERS is not a number"))?;
        if !matches!(kind, "local" | "ray") || workers == 0 {
            bail!("--executors: {spec:?}: expected local:N or ray:N with N >= 1");
        }
        let path = bench_objective(objective, dir.path(), &format!("run{i}"), kind, workers, seeds)?;
        let (ledger, loaded) = campaign::create(&path, None)?;
        let backend = crate::metaworld::MetaWorldBackend::new(&loaded.objective, &loaded.path, ledger.clone())?;
        let o = &loaded.objective;
        let spare = o.block_seeds(1).context("the objective's pool has no second block")?;
        let warmup = agentic_measure::episode_set(&o.tasks, &spare[..workers.min(spare.len())]);
        let (cold_s, _, _) = fan_out_once(&ledger, &backend, o, &expert, &warmup, "warm-up")?;
        configs.push((kind.to_string(), workers, ledger, loaded, backend, cold_s, Vec::new(), None));
    }
    let episodes = match configs.first() {
        Some((.., loaded, _, _, _, _)) => agentic_measure::block_episodes(&loaded.objective, 0).context("the objective has no evaluation block")?,
        None => bail!("--executors: name at least one"),
    };
    let mut direct = Vec::new();
    for rep in 0..repeats {
        for (kind, workers, ledger, loaded, backend, _, times, ran) in configs.iter_mut() {
            let (seconds, raw, ran_on) = fan_out_once(ledger, backend, &loaded.objective, &expert, &episodes, &format!("look {}", rep + 1))?;
            times.push(seconds);
            let outcomes = agentic_measure::parse_episodes(&raw, &episodes)?;
            *ran = Some((agentic_measure::outcomes_digest(&outcomes).to_string(), ran_on));
            if kind == "local" && *workers == 1 {
                // The same block in one evaluator call, no fan-out: the fan-out's own cost is the difference.
                let o = &loaded.objective;
                let agentic_objective::Evaluator::Tool { tool, .. } = &o.evaluator else { bail!("the objective's evaluator is not a registry tool") };
                let registry = agentic_tools::registry::Registry::load(&o.tools_dir(&loaded.path), None)?;
                let evaluator = registry.get(tool).context("no evaluator descriptor")?;
                let scratch = dir.path().join(format!("direct-{rep}"));
                std::fs::create_dir_all(&scratch)?;
                std::fs::write(scratch.join("expert.json"), &expert)?;
                let mut ctx = agentic_tools::invoke::CallContext::new("bench", &scratch);
                ctx.suite = o.suite_spec();
                let t = Instant::now();
                let (evaluation, _) = agentic_measure::run_evaluator(evaluator, &scratch.join("expert.json"), &scratch.join("eval"), &episodes, &ctx)?;
                direct.push(t.elapsed().as_secs_f64());
                if agentic_measure::parse_episodes(&evaluation.raw, &episodes)? != outcomes {
                    bail!("the unsharded evaluation and the fan-out disagree on the outcomes");
                }
            }
        }
    }
    let rows: Vec<FanoutTiming> = configs
        .into_iter()
        .map(|(executor, workers, _, loaded, _, cold_s, mut times, ran)| {
            let (outcomes_digest, ran_on) = ran.unwrap_or_default();
            FanoutTiming { executor, workers, shards: loaded.objective.executor.shards(), cold_s, seconds: quantile(&mut times, 0.5), outcomes_digest, ran_on }
        })
        .collect();
    agentic_backend::shutdown();
    if let Some(other) = rows.iter().find(|r| r.outcomes_digest != rows[0].outcomes_digest) {
        bail!("{}:{} and {}:{} gave different outcomes ({} vs {})", rows[0].executor, rows[0].workers, other.executor, other.workers, rows[0].outcomes_digest, other.outcomes_digest);
    }
    let aggregator_us = aggregator_cost(dir.path(), partials)?;
    let one = rows.iter().find(|r| r.executor == "local" && r.workers == 1).map(|r| r.seconds);
    let direct_s = (!direct.is_empty()).then(|| quantile(&mut direct, 0.5));
    let result = serde_json::json!({
        "episodes": episodes.len(),
        "repeats": repeats,
        "executors": rows,
        "unsharded_s": direct_s,
        "fanout_cost_pct_at_1_worker": direct_s.zip(one).map(|(d, f)| 100.0 * (f / d - 1.0)),
        "aggregator_us_per_partial": aggregator_us,
    });
    if json {
        println!("{result}");
    } else {
        println!("{} episodes per evaluation, {repeats} interleaved repeats (medians), identical outcomes on every executor", episodes.len());
        for r in &rows {
            let speedup = one.map_or(String::new(), |o| format!(", {:.2}x local:1", o / r.seconds));
            println!("  {}:{} ({} shards): {:.2} s{speedup}; warm-up evaluation (start-up included) {:.2} s", r.executor, r.workers, r.shards, r.seconds, r.cold_s);
        }
        if let (Some(d), Some(pct)) = (direct_s, result["fanout_cost_pct_at_1_worker"].as_f64()) {
            println!("  unsharded, one evaluator call: {d:.2} s; the fan-out's own cost at 1 worker {pct:+.1}%");
        }
        println!("  aggregator: {aggregator_us:.0} us per accepted partial (one ledger transaction with fsync)");
    }
    Ok(0)
}

/// Microseconds per partial the fenced aggregator accepts, each in its own durable transaction,
/// on a scratch ledger in `dir` (the filesystem runs live on).
fn aggregator_cost(dir: &Path, partials: usize) -> Result<f64> {
    use agentic_engine::fanout::{self, Aggregator, Offer, Plan};
    use agentic_ledger::schema::{Partial, Token};
    let run = dir.join("aggregator");
    let header =
        agentic_ledger::Header { run_id: "bench".into(), objective_digest: Default::default(), objective_path: String::new(), format_version: agentic_ledger::FORMAT_VERSION, key_fingerprint: None };
    let ledger = Ledger::create(&run, &header, &serde_json::Value::Null, &agentic_engine::round::RunState::new("bench".into(), Default::default()))?;
    let seeds: Vec<u64> = (0..partials as u64).collect();
    let evaluator = agentic_objective::Evaluator::Tool { tool: "bench".into(), args: Default::default() };
    let plan = Plan::new("look 1", vec![agentic_core::digest::sha256(b"bench")], &agentic_measure::episode_set(&["reach".into()], &seeds), partials, &evaluator);
    let generation = agentic_engine::round::begin_generation(&ledger, "bench")?;
    let wait = fanout::launch(&ledger, generation, "bench", Some(&plan))?;
    let aggregator = Aggregator::new(&ledger, generation);
    let t = Instant::now();
    for shard in 0..plan.len() as u32 {
        let token = Token { run_id: "bench".into(), round: 0, subject: "look 1".into(), wait, generation, shard, attempt: 1 };
        let partial = Partial {
            plan: plan.digest.clone(),
            token,
            evidence_digest: agentic_core::digest::sha256(&shard.to_le_bytes()),
            successes: 1,
            episodes: 1,
            ran_on: "bench".into(),
            wall_ms: 1,
            evaluator: agentic_measure::signing::EvaluatorProvenance { descriptor_digest: Default::default(), argv: vec!["bench".into()] },
        };
        if !matches!(aggregator.offer(partial)?, Offer::Accepted { .. }) {
            bail!("the aggregator refused a valid partial");
        }
    }
    Ok(t.elapsed().as_secs_f64() * 1e6 / plan.len() as f64)
}
