use super::*;

fn yaml(text: &str) -> Result<Loaded, ObjectiveError> {
    parse(Path::new("/objectives/o.yaml"), text.as_bytes())
}

fn problems(text: &str) -> Vec<Problem> {
    match yaml(text) {
        Err(ObjectiveError::Invalid { problems, .. }) => problems,
        other => panic!("expected problems, got {other:?}"),
    }
}

const MINIMAL: &str = r#"
run_dir: runs/a
suite: quick
metric: success_rate
comparison: ">="
target: 0.7
evaluator: {tool: scripted.evaluate}
seeds: [0, 1, 2]
episodes: 3
budget: {max_rounds: 3}
allowed_executables: [python]
explore_skills: [collect-demos]
"#;

#[test]
fn the_shipped_example_is_valid_and_digested_over_exact_bytes() {
    let loaded = parse(Path::new("examples/quick/objective.yaml"), EXAMPLE.as_bytes()).unwrap();
    assert_eq!(loaded.digest, digest::sha256(EXAMPLE.as_bytes()));
    assert_eq!(loaded.objective.episodes, 100);
    assert_eq!(loaded.objective.seeds.to_vec().len(), 50);
    assert_eq!(loaded.objective.tasks, vec!["reach", "push"]);
    // A comment edit is a different objective.
    let edited = format!("{EXAMPLE}\n# edited\n");
    assert_ne!(parse(Path::new("o.yaml"), edited.as_bytes()).unwrap().digest, loaded.digest);
}

#[test]
fn defaults_are_applied() {
    let o = yaml(MINIMAL).unwrap().objective;
    assert_eq!(o.gate, GateConfig { rule: GateRule::EProcess, alpha: 0.05, margin: 1.5, min_delta: None, max_looks: None, max_episodes: None });
    assert_eq!(o.seed_pools, SeedPools { evaluation: SeedRange { start: 0, count: 100_000 }, training: SeedRange { start: 100_000, count: 900_000 } });
    assert_eq!(o.exit_criterion, ExitCriterion::LowerBound);
    assert_eq!(o.stagnation_rounds, 2);
    assert_eq!(o.tasks, vec!["default"]);
    assert_eq!(o.backend, BackendKind::Scripted);
    assert_eq!(o.acceptance, None);
}

#[test]
fn run_dir_resolves_against_the_objective_folder() {
    assert_eq!(yaml(MINIMAL).unwrap().run_dir, PathBuf::from("/objectives/runs/a"));
}

#[test]
fn toml_and_yaml_give_the_same_objective() {
    let toml_text = r#"
run_dir = "runs/a"
suite = "quick"
metric = "success_rate"
comparison = ">="
target = 0.7
seeds = [0, 1, 2]
episodes = 3
allowed_executables = ["python"]
explore_skills = ["collect-demos"]
[evaluator]
tool = "scripted.evaluate"
[budget]
max_rounds = 3
"#;
    let t = parse(Path::new("/objectives/o.toml"), toml_text.as_bytes()).unwrap();
    assert_eq!(t.objective, yaml(MINIMAL).unwrap().objective);
}

#[test]
fn every_problem_is_reported_at_once_with_its_field() {
    let text = MINIMAL.replace("comparison: \">=\"", "comparison: \"=>\"").replace("episodes: 3", "episodes: 4\ngate: {alpha: 1.5}\nstagnation_rounds: -1");
    let p = problems(&text);
    let fields: Vec<&str> = p.iter().map(|p| p.field.as_str()).collect();
    for f in ["comparison", "gate.alpha", "stagnation_rounds", "episodes"] {
        assert!(fields.contains(&f), "missing {f} in {p:#?}");
    }
    let episodes = p.iter().find(|p| p.field == "episodes").unwrap();
    assert!(episodes.message.contains("1 task(s) x 3 seed(s) = 3"), "{}", episodes.message);
}

#[test]
fn evaluator_commands_are_preflighted() {
    let text =
        MINIMAL.replace("backend: scripted\n", "").replace("evaluator: {tool: scripted.evaluate}", r#"evaluator: {command: ["python", "-m", "ev;rm", "{checkpoint}", "{steps}", ">", "/tmp/out"]}"#);
    let p = problems(&text);
    let get = |f: &str| p.iter().filter(|p| p.field == f).map(|p| p.message.clone()).collect::<Vec<_>>();
    assert!(get("evaluator.command[2]")[0].contains("shell metacharacter \";\""));
    assert!(get("evaluator.command[4]")[0].contains("unknown placeholder {steps}"));
    assert!(get("evaluator.command[6]")[0].contains("outside the run dir"));
    // The scripted backend also says which evaluator it needs.
    assert!(get("evaluator")[0].contains(SCRIPTED_EVALUATOR));
}

#[test]
fn acceptance_needs_its_evaluator_and_a_disjoint_holdout() {
    let without = format!("{MINIMAL}acceptance: {{seeds: [7], episodes: 1, target: 0.7}}\n");
    let p = problems(&without);
    assert!(p.iter().any(|p| p.field == "acceptance" && p.message.contains("evaluator")), "{p:#?}");

    let overlapping = format!("{MINIMAL}acceptance: {{evaluator: {{tool: scripted.evaluate}}, seeds: [2, 9], episodes: 2, target: 0.7}}\n");
    let p = problems(&overlapping);
    assert_eq!(p.len(), 1, "{p:#?}");
    assert_eq!(p[0].field, "acceptance.seeds");
    assert!(p[0].message.contains("seed(s) 2, 9 lie in the evaluation pool 0..100000"), "{}", p[0].message);

    let disjoint_tasks = format!("{MINIMAL}acceptance: {{evaluator: {{tool: scripted.evaluate}}, tasks: [other], seeds: [2], episodes: 1, target: 0.7}}\n");
    assert!(yaml(&disjoint_tasks).is_ok());
}

#[test]
fn success_rate_targets_must_be_rates() {
    let p = problems(&MINIMAL.replace("target: 0.7", "target: 70"));
    assert_eq!(p, vec![Problem::new("target", "70 is not a success rate; expected a number in [0, 1]")]);
}

#[test]
fn budget_must_fit_one_evaluation() {
    let p = problems(&MINIMAL.replace("{max_rounds: 3}", "{max_episodes: 2}"));
    assert_eq!(p[0].field, "budget.max_episodes");
}

#[test]
fn parse_errors_carry_line_and_column() {
    match yaml("run_dir: a\nsuite: [unclosed\n") {
        Err(e @ ObjectiveError::Parse { line, .. }) => {
            assert!(line >= 2, "{e}");
            assert_eq!(e.exit_code(), 2);
        }
        other => panic!("{other:?}"),
    }
    match parse(Path::new("o.toml"), b"run_dir = \"a\"\nsuite = = 3\n") {
        Err(ObjectiveError::Parse { line, column, .. }) => assert_eq!((line, column), (2, 9)),
        other => panic!("{other:?}"),
    }
}

#[test]
fn field_paths_read_like_fields() {
    assert_eq!(field_path(""), "(root)");
    assert_eq!(field_path("/evaluator/command/2"), "evaluator.command[2]");
    assert_eq!(field_path("/gate/alpha"), "gate.alpha");
}

#[test]
fn comparison_direction() {
    assert!(Comparison::Ge.holds(0.7, 0.7));
    assert!(!Comparison::Gt.holds(0.7, 0.7));
    assert!(Comparison::Lt.holds(0.1, 0.2));
    assert_eq!(Comparison::Le.sign(), -1.0);
}

#[test]
fn seed_pools_never_meet() {
    let p = problems(&format!("{MINIMAL}seed_pools: {{evaluation: {{start: 0, count: 1000}}, training: {{start: 900, count: 10}}}}\n"));
    assert!(p.iter().any(|p| p.field == "seed_pools.training" && p.message.contains("900..910 overlaps the evaluation pool 0..1000")), "{p:#?}");
    let p = problems(&format!("{MINIMAL}seed_pools: {{evaluation: {{start: 1, count: 1000}}}}\n"));
    assert!(p.iter().any(|p| p.field == "seeds" && p.message.contains("seed 0 is outside the evaluation pool 1..1001")), "{p:#?}");
    let holdout = format!("{MINIMAL}acceptance: {{evaluator: {{tool: scripted.evaluate}}, seeds: [100005], episodes: 1, target: 0.7}}\n");
    let p = problems(&holdout);
    assert!(p.iter().any(|p| p.field == "acceptance.seeds" && p.message.contains("training pool")), "{p:#?}");
    assert!(yaml(&format!("{MINIMAL}acceptance: {{evaluator: {{tool: scripted.evaluate}}, seeds: [2000000], episodes: 1, target: 0.7}}\n")).is_ok());
    let p = problems(&format!("{MINIMAL}seed_pools: {{evaluation: {{start: 0, count: 0}}}}\n"));
    assert!(p.iter().any(|p| p.field.starts_with("seed_pools.evaluation")), "{p:#?}");
}

#[test]
fn evaluation_blocks_are_disjoint_shifts_of_the_seeds_inside_the_pool() {
    let o = yaml(&format!("{MINIMAL}seed_pools: {{evaluation: {{start: 0, count: 10}}}}\n")).unwrap().objective;
    // seeds [0, 1, 2]: span 3, so blocks 0..=2 fit in 0..10 and block 3 (9, 10, 11) does not.
    assert_eq!(o.block_seeds(0), Some(vec![0, 1, 2]));
    assert_eq!(o.block_seeds(2), Some(vec![6, 7, 8]));
    assert_eq!(o.block_seeds(3), None);
    assert_eq!(o.block_seeds(u64::MAX), None);
    let sparse = yaml(&MINIMAL.replace("seeds: [0, 1, 2]", "seeds: [0, 10]").replace("episodes: 3", "episodes: 2")).unwrap().objective;
    assert_eq!(sparse.block_seeds(1), Some(vec![11, 21]));
}

/// Inputs a fuzzer found: each is refused by field, quickly, without expanding anything.
#[test]
fn hostile_sizes_are_refused_by_field() {
    let with = |line: &str| format!("{}{line}\n", MINIMAL.replace("seeds: [0, 1, 2]\n", "").replace("episodes: 3\n", ""));
    let fields = |text: &str| problems(text).into_iter().map(|p| p.field).collect::<Vec<_>>();
    // A seed count of 2^64-1 panicked (the range was collected); 10^12 aborted on allocation.
    for count in [u64::MAX, 1_000_000_000_000, MAX_SEEDS + 1] {
        let f = fields(&with(&format!("seeds: {{start: 0, count: {count}}}\nepisodes: 3")));
        assert!(f.contains(&"seeds".to_string()), "count {count}: {f:?}");
    }
    assert!(fields(&with("seeds: {start: 18446744073709551615, count: 5}\nepisodes: 5")).contains(&"seeds".to_string()), "start + count past u64 is refused, not wrapped");
    assert!(fields(&with("seeds: [4294967296]\nepisodes: 1")).contains(&"seeds".to_string()), "seeds are 32-bit");
    // A 10 MB task name made one round write over 1 GB.
    let long = "t".repeat(129);
    assert!(fields(&format!("{MINIMAL}tasks: [{long}]\n")).contains(&"tasks[0]".to_string()));
    assert!(fields(&format!("{MINIMAL}tasks: [\"a b\"]\n")).contains(&"tasks[0]".to_string()), "a task id has no spaces");
    assert!(fields(&format!("{MINIMAL}seed_pools: {{evaluation: {{start: 0, count: 100}}, training: {{start: 4294967290, count: 100}}}}\n")).contains(&"seed_pools.training".to_string()));
    assert!(fields(&MINIMAL.replace("budget: {max_rounds: 3}", "budget: {max_rounds: 10000000}")).contains(&"budget.max_rounds".to_string()));
}

#[test]
fn duplicate_keys_are_refused_not_last_one_wins() {
    let doubled = format!("{MINIMAL}target: 0.1\n");
    match yaml(&doubled) {
        Err(ObjectiveError::Parse { message, .. }) => assert!(message.contains("duplicate key `target`"), "{message}"),
        other => panic!("expected a parse error, got {other:?}"),
    }
}

#[test]
fn a_flood_of_unclosed_brackets_is_refused_before_parsing() {
    let flood = format!("{MINIMAL}x: {}\n", "[ ".repeat(100_000));
    match yaml(&flood) {
        Err(ObjectiveError::Parse { message, .. }) => assert!(message.contains("`[`/`{`"), "{message}"),
        other => panic!("expected a parse error, got {other:?}"),
    }
}

#[test]
fn the_example_in_every_format_is_the_same_objective() {
    let yaml = parse(Path::new("/o/objective.yaml"), example_for(Path::new("x.yaml")).as_bytes()).unwrap();
    for name in ["x.toml", "x.json"] {
        let text = example_for(Path::new(name));
        let other = parse(&Path::new("/o").join(name), text.as_bytes()).unwrap_or_else(|e| panic!("{name}: {e}\n{text}"));
        assert_eq!(other.objective, yaml.objective, "{name}");
    }
    assert!(example_for(Path::new("x.toml")).starts_with("# "));
}

#[test]
fn the_stagnation_rule_switches_after_n_non_improving_rounds_and_never_at_zero() {
    let mut o = yaml(MINIMAL).unwrap().objective;
    assert_eq!(o.stagnation_rounds, 2);
    assert_eq!([0, 1, 2, 3].map(|s| o.must_switch(s)), [false, false, true, true]);
    o.stagnation_rounds = 0;
    assert!(!o.must_switch(100));
}

/// The schema repeats bounds the code relies on; they must be the same numbers (the skill
/// limits' maxima are checked where `Limits::MAX` lives, in agentic-library).
#[test]
fn the_schemas_bounds_are_the_codes() {
    let schema: Value = serde_json::from_str(SCHEMA).unwrap();
    let range = &schema["$defs"]["seeds"]["oneOf"][1]["properties"];
    assert_eq!(range["count"]["maximum"].as_u64(), Some(MAX_SEEDS));
    assert_eq!(range["start"]["maximum"].as_u64(), Some(SEED_SPACE - 1));
    assert_eq!(schema["$defs"]["seeds"]["oneOf"][0]["maxItems"].as_u64(), Some(MAX_SEEDS));
    assert_eq!(schema["$defs"]["seeds"]["oneOf"][0]["items"]["maximum"].as_u64(), Some(SEED_SPACE - 1));
}

#[test]
fn the_executor_defaults_to_a_local_pool_and_is_checked() {
    let o = yaml(MINIMAL).unwrap().objective;
    assert_eq!(o.executor, Executor::default());
    assert_eq!(o.executor.kind, ExecutorKind::Local);
    assert!(o.executor.workers() >= 1);
    assert_eq!(o.executor.shards(), o.executor.workers());
    let two = yaml(&format!("{MINIMAL}executor: {{workers: 2, shards: 6}}\n")).unwrap().objective.executor;
    assert_eq!((two.workers(), two.shards()), (2, 6));
    // The default is not serialised, so the stored objective of an older run reads back the same.
    assert!(serde_json::to_value(&o).unwrap().get("executor").is_none());

    let p = problems(&format!("{MINIMAL}executor: {{workers: 0}}\n"));
    assert_eq!(p[0].field, "executor.workers", "{p:?}");
    let p = problems(&format!("{MINIMAL}executor: {{kind: local, address: \"10.0.0.1:6379\"}}\n"));
    assert_eq!(p, vec![Problem::new("executor.address", "names a Ray cluster, but executor.kind is not `ray`; give `kind: ray` or drop the address")]);
    let p = problems(&format!("{MINIMAL}executor: {{kind: ray}}\n"));
    assert_eq!(p[0].field, "executor.kind", "{p:?}");
    assert!(p[0].message.contains("scripted backend evaluates in-process"), "{p:?}");
    let p = problems(&format!("{MINIMAL}executor: {{kind: ray, address: \"no port\"}}\n"));
    assert!(p.iter().any(|p| p.field == "executor.address"), "{p:?}");
    let p = problems(&format!("{MINIMAL}executor: {{kind: slurm}}\n"));
    assert_eq!(p[0].field, "executor.kind", "{p:?}");
}

/// MINIMAL on the Python backend, with `suite` as given.
fn python_on(suite: &str) -> String {
    MINIMAL
        .replace("suite: quick\n", &format!("suite: {suite}\nbackend: gymnasium\n"))
        .replace("evaluator: {tool: scripted.evaluate}\nseeds: [0, 1, 2]\nepisodes: 3\n", "evaluator: {tool: evaluator}\nseeds: [0, 1, 2]\n")
}

#[test]
fn a_declared_suite_fills_the_tasks_and_pools_it_declares_and_is_kept_with_the_objective() {
    let inline = "{ name: mine, family: gymnasium, horizon: 20, fps: 10, seed_pools: { evaluation: { start: 0, count: 50 }, training: { start: 50, count: 50 } }, tasks: [{ name: a, env: CartPole-v1, instruction: balance }, { name: b, env: Acrobot-v1, instruction: swing }] }";
    let o = yaml(&format!("{}episodes: 6\n", python_on(inline))).unwrap().objective;
    assert_eq!((o.suite.as_str(), o.tasks.clone()), ("mine", vec!["a".to_string(), "b".to_string()]));
    assert_eq!(o.seed_pools.training, SeedRange { start: 50, count: 50 });
    assert_eq!(o.suite_spec().unwrap().horizon, 20);
    assert!(serde_json::to_value(&o).unwrap().get("suite_spec").is_some(), "a declared suite is recorded with the run");
    // A shipped one is recorded whole too: a later release's edit of it never reaches the run.
    let text = format!("{}episodes: 9\n", python_on("quick"));
    let o = yaml(&text).unwrap().objective;
    assert_eq!((o.tasks.len(), o.suite_spec.as_ref().unwrap().name.as_str()), (3, "quick"));
    // A run recorded before suites were declared keeps its shipped suite by name, unrecorded, so
    // it replays against what it recorded.
    let mut old = serde_json::to_value(&o).unwrap();
    old.as_object_mut().unwrap().remove("suite_spec");
    let bound = parse_bound(Path::new("/objectives/o.yaml"), text.as_bytes(), Some(&old)).unwrap().objective;
    assert_eq!((bound.suite_spec.is_none(), bound.suite_spec().unwrap().horizon), (true, 150));
    // A run's recorded suite stands in for its suite file (gone here), whatever it says now.
    let dir = tempfile::tempdir().unwrap();
    let mut recorded = serde_json::to_value(&o).unwrap();
    recorded["suite_spec"]["horizon"] = serde_json::json!(77);
    let text = format!("{}episodes: 9\n", python_on("./quick.toml"));
    let bound = parse_bound(&dir.path().join("o.yaml"), text.as_bytes(), Some(&recorded)).unwrap();
    assert_eq!((bound.objective.suite_spec.unwrap().horizon, bound.suite_file), (77, Some(dir.path().join("quick.toml"))));
}

#[test]
fn a_suite_is_refused_where_it_does_not_fit() {
    let p = problems(&format!("{}episodes: 3\ntasks: [a]\n", python_on("quick")));
    assert!(p.iter().any(|p| p.field == "tasks[0]" && p.message.contains("not a task of suite quick")), "{p:?}");
    let p = problems(&MINIMAL.replace("suite: quick", "suite: suites/fetch.toml"));
    assert!(p.iter().any(|p| p.field == "suite" && p.message.contains("scripted backend takes a suite name")), "{p:?}");
    let p = problems(&format!("{}episodes: 3\n", python_on("{ name: x }")));
    assert!(p.iter().any(|p| p.field == "suite"), "{p:?}");
    let p = problems(&format!("{}episodes: 3\nkinds: {{ trainr: x }}\n", python_on("quick")));
    assert!(p.iter().any(|p| p.field.starts_with("kinds")), "{p:?}");
    let p = problems(&format!("{MINIMAL}kinds: {{ trainer: t }}\n"));
    assert!(p.iter().any(|p| p.field == "kinds" && p.message.contains("scripted backend")), "{p:?}");
    // Seed pools come from the suite pool by pool: mt10's evaluation pool stays its 50 seeds.
    let o = yaml(&format!("{}episodes: 30\nseed_pools: {{ training: {{ start: 200000, count: 10 }} }}\n", python_on("mt10"))).unwrap().objective;
    assert_eq!((o.seed_pools.evaluation, o.seed_pools.training.start), (SeedRange { start: 0, count: 50 }, 200000));
}
