//! The round transaction for an external controller: `round_context` shows what the autopilot
//! would see and more (the history of committed rounds, the budget, each class's params schema);
//! `round_run` takes the agent's proposal, checks it completely before anything is written (a
//! refused proposal changes nothing), then drives the engine through every phase of the round
//! with the proposal as the ANALYZE choice, and the next round's start, and returns the host's
//! verdict.
//!
//! The agent chooses; the host executes, measures, scores and commits. The agent's reported
//! token usage and its thinking time (since it last read the context) are kept in ANALYZE's
//! `cost`.

use anyhow::Result;
use serde_json::{Map, Value, json};

use super::Server;
use super::reply::{CallError, structured, tool_error};
use crate::autopilot::{self, Bar, EVALUATE_TOOL};
use crate::campaign;
use agentic_engine::round::{Action, ActionSet, Controller, Engine, ParamUse, Phase, RoundContext, RunState, Step, ToolStanding};
use agentic_gate::{self as gate, Counts};
use agentic_ledger::schema::{ExitReason, ExitRecord};
use agentic_tools::invoke::Cancel;

/// The external controller of one round: it answers ANALYZE with the agent's proposal.
struct External {
    name: String,
    proposal: Option<ActionSet>,
    cost: Value,
}

impl Controller for External {
    fn name(&self) -> String {
        self.name.clone()
    }
    fn analyze(&mut self, _ctx: &RoundContext<'_>) -> Result<ActionSet> {
        self.proposal.take().ok_or_else(|| anyhow::anyhow!("the proposal was already used"))
    }
    fn cost(&self) -> Value {
        self.cost.clone()
    }
}

fn interval(successes: u64, episodes: u64) -> Value {
    Counts::new("metric", successes, episodes).and_then(|c| gate::wilson(c, 0.95)).map_or(Value::Null, |(lo, hi)| json!([lo, hi]))
}

/// The round context: what a controller needs to choose, with the holdout withheld. The
/// objective itself is included only when asked (`with_objective`): it never changes for the
/// life of the run, and `goal` carries what a proposal needs of it.
pub fn context(server: &Server, with_objective: bool) -> Result<Value> {
    *server.context_read.lock().expect("context clock") = Some(std::time::Instant::now());
    let state = server.ledger.state()?;
    let o = agentic_tools::acceptance::redacted(&server.loaded.objective);
    let classes = proposable(server, &state);
    let (tools, uses) = backend_view(server, &state, &classes)?;
    let proposals: Vec<Value> =
        classes.iter().zip(&uses).map(|(c, u)| json!({ "strategy_class": c, "skill": skill_of(c), "tool": tool_labels(c, &tools), "params": params_schema(server, u, c) })).collect();
    let skills: Vec<Value> = autopilot::classes_for(o.backend)
        .iter()
        .map(|c| {
            let e = state.skills.get(*c).cloned().unwrap_or_default();
            json!({ "skill": c, "lifecycle": e.lifecycle, "rounds": e.rounds, "improving": e.improving, "standing": autopilot::skill_standing(&o, &state, c) })
        })
        .collect();
    let champion = state.champion.as_ref().map(
        |c| json!({ "round": c.round, "value": c.value, "successes": c.successes, "episodes": c.episodes, "interval": interval(c.successes, c.episodes), "candidate_digest": c.candidate_digest }),
    );
    let facts = agentic_engine::report::gather_from(&server.ledger)?;
    let history: Vec<Value> = facts.rounds.iter().filter(|r| !r.verdict.is_empty()).map(history_row).collect();
    let outside = server.ledger.outside()?;
    let notebook = agentic_engine::notebook::read(&o.notebook_path(&server.loaded.path))?;
    let mut out = json!({
        "run_id": state.run_id,
        "round": state.round.round,
        "next_phase": state.next_phase().map(Phase::as_str),
        "exited": state.exit.as_ref().map(|e| json!({ "reason": e.reason.as_str(), "detail": e.detail })),
        "goal": { "suite": o.suite, "metric": o.metric, "comparison": o.comparison.as_str(), "target": o.target, "tasks": o.tasks, "objective_digest": state.objective_digest },
        "champion": champion,
        "next_challenger": next_challenger(&o, &state),
        "stagnation": state.stagnation,
        "must_switch_strategy": o.must_switch(state.stagnation),
        "last_strategy": state.last_strategy,
        "strategy_stats": state.strategy_stats,
        "budget": budget(&o, &state, &outside),
        "classes": classes,
        "proposals": proposals,
        "skills": skills,
        "tools": tools,
        "history": history,
        "notebook_rows": notebook.len(),
    });
    if with_objective {
        out["objective"] = serde_json::to_value(&o)?;
    }
    Ok(out)
}

/// What the backend lists (its tools, with their standing) and does with each of `classes`'
/// params: from the session's backend or, while a round holds it, from a fresh one rather than
/// wait.
pub fn backend_view(server: &Server, state: &RunState, classes: &[&str]) -> Result<(Vec<ToolStanding>, Vec<ParamUse>)> {
    let o = &server.loaded.objective;
    let read = |b: &dyn agentic_engine::round::Backend| -> Result<(Vec<ToolStanding>, Vec<ParamUse>)> {
        Ok((b.tool_standings(&server.ledger, &o.suite, o.quality_threshold(), state.champion.as_ref())?, classes.iter().map(|c| b.params(c)).collect()))
    };
    match server.backend.try_lock() {
        Ok(b) => read(b.as_ref()),
        Err(_) => read(campaign::backend_for(&server.loaded, &server.ledger)?.as_ref()),
    }
}

/// One committed round as the history shows it: what was tried (class, tool, the params the
/// skill got, why), what came of it (candidate, how it was made, per-task successes) and how
/// the gate read it.
fn history_row(r: &agentic_engine::report::RoundRow) -> Value {
    let per_task: Map<String, Value> = r.per_task.iter().map(|(t, (k, n))| (t.clone(), json!({ "successes": k, "episodes": n }))).collect();
    // The loss curve is the report's (up to 1000 points); a controller reads the final loss.
    let mut made = r.made.clone();
    if let Some(training) = made.get_mut("training").and_then(Value::as_object_mut) {
        training.remove("loss_curve");
    }
    json!({
        "round": r.round,
        "class": r.class,
        "tool": r.tool,
        "params": r.params,
        "rationale": r.rationale,
        "controller": r.controller,
        "candidate": r.candidate,
        "summary": r.summary,
        "made": made,
        "successes": r.successes,
        "episodes": r.episodes,
        "per_task": per_task,
        "looks": r.looks,
        "gate": r.gate,
        "champion_after": r.champion,
    })
}

/// What the next comparison against the champion must show to promote: its rule, the alpha it
/// may spend (it shrinks with every comparison of the campaign) and, for the sequential rules,
/// the e-value that crosses `1/alpha`.
fn next_challenger(o: &agentic_objective::Objective, state: &RunState) -> Value {
    let Some(c) = &state.champion else { return Value::Null };
    let index = state.comparisons + 1;
    let alpha = gate::procedure::spending(o.gate.alpha, index);
    let sequential = o.gate.rule != gate::config::GateRule::Fixed;
    json!({
        "must_beat": c.value,
        "rule": o.gate.rule,
        "comparison_index": index,
        "alpha": alpha,
        "e_value_at_least": sequential.then(|| 1.0 / alpha),
        "max_looks": o.gate.max_looks,
    })
}

/// The budget used and left: rounds, episodes (every evaluation and the work asked for between
/// rounds, which `budget.max_episodes` bounds together), and wall time.
fn budget(o: &agentic_objective::Objective, state: &RunState, outside: &agentic_ledger::schema::OutsideWork) -> Value {
    let left = |max: Option<f64>, used: f64| max.map(|m| (m - used).max(0.0));
    let episodes = state.episodes_spent + outside.episodes;
    let wall = agentic_ledger::now_us().saturating_sub(state.created_at_us) as f64 / 1e6;
    json!({
        "rounds": { "used": state.round.round, "max": o.budget.max_rounds, "left": left(o.budget.max_rounds.map(|m| m as f64), state.round.round as f64) },
        "episodes": { "used": episodes, "evaluations": state.episodes_spent, "between_rounds": outside.episodes, "max": o.budget.max_episodes, "left": left(o.budget.max_episodes.map(|m| m as f64), episodes as f64) },
        "wall_time_s": { "used": wall, "max": o.budget.max_wall_time_s, "left": left(o.budget.max_wall_time_s, wall) },
        "evaluation_blocks_used": state.blocks_used,
        "between_rounds": { "calls": outside.calls, "episodes": outside.episodes, "wall_ms": outside.wall_ms },
    })
}

/// The classes a controller may propose now: the baseline until there is a champion, then the
/// backend's.
pub fn proposable(server: &Server, state: &RunState) -> Vec<&'static str> {
    if state.champion.is_none() { vec![BASELINE] } else { autopilot::classes_for(server.loaded.objective.backend) }
}

/// The strategy class of the first round, which measures the first champion.
const BASELINE: &str = "baseline";

/// The library skill a class runs (the baseline is collect-demos from nothing).
fn skill_of(class: &str) -> &str {
    if class == BASELINE { "collect-demos" } else { class }
}

/// The tool names an action of `class` may carry: the listed tools of the kind the class leads
/// with (its default name when the backend lists none), or for `evaluate-tool` the tools the
/// backend can measure.
fn tool_labels(class: &str, tools: &[ToolStanding]) -> Vec<String> {
    if class == EVALUATE_TOOL {
        return tools.iter().filter(|t| t.measurable).map(|t| t.name.clone()).collect();
    }
    let (kind, default) = autopilot::lead_tool(skill_of(class));
    let listed: Vec<String> = tools.iter().filter(|t| t.kind == kind).map(|t| t.name.clone()).collect();
    if listed.is_empty() { vec![default.to_string()] } else { listed }
}

/// What a class's params look like to a controller: the skill's published schema with the
/// host's defaults filled in and the host-filled inputs marked read-only; `None` when the
/// backend reads no params for the class.
pub fn params_schema(server: &Server, uses: &ParamUse, class: &str) -> Value {
    let ParamUse::Skill { defaults, host_filled } = uses else {
        return json!({ "type": "object", "maxProperties": 0, "description": "this backend runs no skill for the class and reads no params: leave params out" });
    };
    let Some(mut schema) = server.library.get(skill_of(class)).and_then(|e| e.params.clone()) else {
        return json!({ "type": "object", "description": "the skill publishes no params schema: params pass to it unchecked" });
    };
    if let Some(props) = schema.get_mut("properties").and_then(Value::as_object_mut) {
        for (k, p) in props.iter_mut() {
            if let Some(d) = defaults.get(k) {
                p["default"] = d.clone();
            }
            if host_filled.contains(&k.as_str()) {
                p["readOnly"] = json!(true);
                p["description"] = json!(format!("filled by the host in every round; a proposal leaves it out. {}", p["description"].as_str().unwrap_or_default()));
            }
        }
    }
    schema
}

/// Checks `params` of a `class` action against what the backend does with them and the skill's
/// schema over the host's defaults; returns the proposal's params in canonical form (the engine
/// records them over the defaults).
fn check_params(server: &Server, uses: &ParamUse, class: &str, params: &Value) -> Result<Value, String> {
    let given = match params {
        Value::Null => Map::new(),
        Value::Object(m) => m.clone(),
        other => return Err(format!("actions[0].params: expected an object, got {other}")),
    };
    if let Some(k) = ["seed_start", "seeds"].into_iter().find(|k| given.contains_key(*k)) {
        return Err(format!("actions[0].params.{k}: episode seeds are the host's (it hands each round its training seeds from seed_pools.training); leave {k} out"));
    }
    let ParamUse::Skill { defaults, host_filled } = uses else {
        return match given.keys().next() {
            None => Ok(json!({})),
            Some(k) => Err(format!("actions[0].params.{k}: this backend runs no skill for {class} and reads no params; leave params out")),
        };
    };
    if let Some(k) = given.keys().find(|k| host_filled.contains(&k.as_str())) {
        return Err(format!("actions[0].params.{k}: filled by the host in every round (the champion's dataset, the round's seeds); leave {k} out"));
    }
    let mut given = given;
    let schema = server.library.get(skill_of(class)).and_then(|e| e.params.as_ref());
    if let Some(schema) = schema {
        canonical_integers(schema, &mut given);
    }
    let mut effective = defaults.clone();
    effective.extend(given.clone());
    let effective = Value::Object(effective);
    if let Some(schema) = schema {
        let validator = jsonschema::validator_for(schema).map_err(|e| format!("{}'s params schema: {e}", skill_of(class)))?;
        let problems: Vec<String> = validator
            .iter_errors(&effective)
            .map(|e| {
                let at = e.instance_path().to_string();
                let field = if at.is_empty() { String::new() } else { format!(".{}", agentic_objective::field_path(&at)) };
                super::catalog::shortened(&format!("actions[0].params{field}: {e}"))
            })
            .collect();
        if !problems.is_empty() {
            return Err(problems.join("; "));
        }
    }
    // A param naming a tool of a kind (`"x-tool-kind"`) must name one the registry can run: the
    // kind itself (the run's tool of that kind) or an invocable tool of that kind.
    for (k, kind) in schema.and_then(|s| s["properties"].as_object()).into_iter().flatten().filter_map(|(k, p)| Some((k, p.get("x-tool-kind")?.as_str()?))) {
        let Some(named) = effective.get(k).and_then(Value::as_str) else { continue };
        let ok = named == kind || server.registry.get(named).is_some_and(|t| t.descriptor.invocable && t.descriptor.kind.as_str() == kind);
        if !ok {
            return Err(format!("actions[0].params.{k}: {named:?} is not a {kind} this run can call (give \"{kind}\" for the run's, or an invocable registry tool of kind {kind})"));
        }
    }
    let tasks = &server.loaded.objective.tasks;
    for (i, t) in effective.get("tasks").and_then(Value::as_array).into_iter().flatten().enumerate() {
        if !t.as_str().is_some_and(|t| tasks.iter().any(|x| x == t)) {
            return Err(format!("actions[0].params.tasks[{i}]: {t} is not a task of this run (its tasks: {})", tasks.join(", ")));
        }
    }
    Ok(Value::Object(given))
}

/// Rewrites each integer-typed param written as an integral number (`5.0`) as that integer: JSON
/// Schema's `integer` admits `5.0`, a skill reading an integer does not, and the ledger records
/// what the skill gets.
fn canonical_integers(schema: &Value, params: &mut Map<String, Value>) {
    for (k, v) in params.iter_mut() {
        let integer = schema["properties"][k.as_str()]["type"] == "integer";
        if let Some(f) = v.as_f64().filter(|f| integer && !v.is_i64() && !v.is_u64() && f.fract() == 0.0 && f.abs() < 9.0e15) {
            *v = if f < 0.0 { json!(f as i64) } else { json!(f as u64) };
        }
    }
}

/// Checks a proposal whole against the run as it stands, the backend's tools and what it does
/// with params; the error names the field. Returns the proposal's params, canonical.
fn check(server: &Server, state: &RunState, tools: &[ToolStanding], uses: &ParamUse, p: &ActionSet) -> Result<Value, String> {
    let o = &server.loaded.objective;
    let classes = proposable(server, state);
    let class = p.strategy_class.as_str();
    if !classes.contains(&class) {
        return Err(match state.champion {
            None => format!("strategy_class: the first round is the baseline (no champion yet); propose strategy_class \"{BASELINE}\" with the collect-demos skill"),
            Some(_) => format!("strategy_class: `{class}` is not a class this backend carries out now (proposable: {})", classes.join(", ")),
        });
    }
    if p.actions.len() != 1 {
        return Err(format!("actions: a round runs one skill, its strategy class's; propose exactly one action (got {})", p.actions.len()));
    }
    let a = &p.actions[0];
    if a.skill != skill_of(class) {
        return Err(format!("actions[0].skill: a {class} round runs the `{}` skill", skill_of(class)));
    }
    if autopilot::must_switch_from(o, state) == Some(class) {
        return Err(format!("strategy_class: {}", Bar::MustSwitch { class: class.to_string(), after: state.stagnation }));
    }
    if class != BASELINE && class != EVALUATE_TOOL && autopilot::skill_standing(o, state, class).is_none() {
        return Err(format!("actions[0].skill: {}", Bar::NotAdmitted { skill: a.skill.clone() }));
    }
    let labels = tool_labels(class, tools);
    if !labels.contains(&a.tool) {
        return Err(format!("actions[0].tool: `{}` is not a tool a {class} round leads with here (one of: {})", a.tool, labels.join(", ")));
    }
    // A listed tool must be usable (measuring it is what evaluate-tool is for).
    match tools.iter().find(|t| t.name == a.tool).and_then(autopilot::tool_bar) {
        Some(bar @ Bar::ToolUnmeasured { .. }) if class != EVALUATE_TOOL => return Err(format!("actions[0].tool: {bar}")),
        Some(bar @ Bar::ToolDeprecated { .. }) => return Err(format!("actions[0].tool: {bar}")),
        _ => {}
    }
    check_params(server, uses, class, &a.params)
}

/// Why nothing more runs in an exited run, in words and by its reason's name.
pub fn exited_why(exit: &ExitRecord) -> String {
    let what = match exit.reason {
        ExitReason::ExitTargetMet => "the champion met the target",
        ExitReason::ExitBudgetSpent => "a budget is spent",
    };
    format!("the run has exited: {what} ({}: {}); nothing more runs in it", exit.reason.as_str(), exit.detail)
}

/// `round_run`: executes one whole round on the agent's proposal, then the next round's start
/// (the exit read and the exit check), so the verdict says whether the run goes on.
pub fn run(server: &Server, args: &Value, client: &str, cancel: &Cancel, token: Option<&Value>) -> Result<Value, CallError> {
    // Waits for the calls between rounds that are running (each bounded by its timeout), and for
    // a round already running; calls that arrive meanwhile are refused until this one commits.
    let _round = server.rounds.write().expect("rounds lock");
    let mut backend = server.backend.lock().expect("backend lock");
    let state = server.ledger.state()?;
    if let Some(exit) = &state.exit {
        return Ok(tool_error(&exited_why(exit)));
    }
    // A round interrupted after ANALYZE (a cancel, a kill) is completed on its recorded proposal
    // before anything new: the proposal given now is not used, and the answer says so.
    let interrupted = !matches!(state.next_phase(), Some(Phase::Bind | Phase::Analyze));
    let mut controller = if interrupted {
        External { name: format!("mcp:{client}"), proposal: None, cost: Value::Null }
    } else {
        let actions: Vec<Action> = match serde_json::from_value(args["actions"].clone()) {
            Ok(a) => a,
            Err(e) => return Ok(tool_error(&format!("actions: {e}"))),
        };
        let mut proposal =
            ActionSet { actions, strategy_class: args["strategy_class"].as_str().unwrap_or_default().to_string(), rationale: args["rationale"].as_str().unwrap_or_default().to_string() };
        let o = &server.loaded.objective;
        let tools = backend.tool_standings(&server.ledger, &o.suite, o.quality_threshold(), state.champion.as_ref())?;
        let uses = backend.params(&proposal.strategy_class);
        match check(server, &state, &tools, &uses, &proposal) {
            Err(why) => return Ok(tool_error(&why)),
            Ok(given) if matches!(uses, ParamUse::Skill { .. }) => proposal.actions[0].params = given,
            Ok(_) => {}
        }
        let thinking_us = server.context_read.lock().expect("context clock").take().map(|t| t.elapsed().as_micros() as u64);
        let mut cost = json!({ "agent_wall_us": thinking_us });
        if let Some(t) = args.get("tokens") {
            cost["tokens"] = t.clone();
        }
        External { name: format!("mcp:{client}"), proposal: Some(proposal), cost }
    };
    let round = state.round.round;
    // A start refused (the objective no longer matches the run's) is the round's result, as a
    // refused step is, not a protocol failure.
    let mut engine = match Engine::start(server.ledger.clone(), server.loaded.clone(), &mut controller, backend.as_mut()) {
        Ok(engine) => engine,
        Err(e) => return Ok(tool_error(&format!("round {round} did not start: {e:#}"))),
    };
    let mut acceptance = None;
    let mut exited = None;
    // The committed round, read once its last effect is in (the next step clears it).
    let mut committed = None;
    let mut done = 0.0;
    let total = Phase::ALL.len() as f64;
    let resumable = format!("round_run completes it, or `agentic-robot resume {}`", server.run_dir.display());
    loop {
        if cancel.is_cancelled() {
            return Ok(tool_error(&format!("cancelled; round {round} stays resumable ({resumable})")));
        }
        match engine.step() {
            Err(e) if committed.is_some() => return Ok(tool_error(&format!("round {round} committed; the next round's start stopped: {e:#}; it stays resumable ({resumable})"))),
            Err(e) => return Ok(tool_error(&format!("round {round} stopped: {e:#}; it stays resumable ({resumable})"))),
            Ok(Step::NeedsPerson(why)) => return Ok(tool_error(&format!("round {round}: {why}"))),
            Ok(Step::Acceptance(a)) => acceptance = Some(json!({ "passed": a.passed, "champion_round": a.champion_round, "figure": a.figure() })),
            Ok(Step::Exited(exit)) => {
                exited = Some(exit);
                break;
            }
            Ok(Step::Look { look, .. }) => server.progress(token, done, Some(total), &format!("MEASURE look {look}")),
            // The next round's BIND: the boundary checks are done and the run goes on.
            Ok(Step::Phase { phase: Phase::Bind, .. }) if committed.is_some() => break,
            Ok(Step::Phase { phase, .. }) => {
                done += 1.0;
                server.progress(token, done, Some(total), phase.as_str());
                if phase == Phase::LedgerCommitted {
                    committed = Some(server.ledger.state()?.round);
                }
            }
        }
    }
    drop(engine);
    let after = server.ledger.state()?;
    let exited_json = exited.as_ref().map(|e| json!({ "reason": e.reason.as_str(), "detail": e.detail }));
    let Some(r) = committed else {
        // The run was at its exit before this round could start.
        return Ok(structured(json!({ "round": round, "ran": false, "exited": exited_json, "acceptance": acceptance })));
    };
    let score = r.score.as_ref();
    // The candidate's reads pooled over the round's looks (each a fresh block).
    let m = agentic_engine::round::pooled(r.looks.iter().map(|l| &l.candidate));
    Ok(structured(json!({
        "round": round,
        "ran": true,
        "exited": exited_json,
        "verdict": score.map(|s| s.verdict),
        "value": score.and_then(|s| s.value),
        "looks": r.looks.len(),
        "successes": m.map(|m| m.0),
        "episodes": m.map(|m| m.1),
        "interval": m.map_or(Value::Null, |m| interval(m.0, m.1)),
        "champion": after.champion.as_ref().map(|c| json!({ "round": c.round, "value": c.value })),
        "must_switch_strategy": score.map(|s| s.must_switch_strategy),
        "acceptance": acceptance,
        // Why an ERROR round failed (ACT's classified failure, or the measurement's).
        "error": r.act_error.as_ref().map(|e| json!({ "phase": "ACT", "class": e.class, "message": e.message })).or_else(|| r.measure_error.as_ref().map(|e| json!({ "phase": "MEASURE", "message": e }))),
        "resumed": interrupted,
        "next": match (&exited, interrupted) {
            (Some(e), _) => exited_why(e),
            (None, true) => format!("round {round} was interrupted and is now completed on its recorded proposal (yours was not used); round {} is open: read round_context and propose it", after.round.round),
            (None, false) => format!("round {} is open: read round_context and propose it", after.round.round),
        },
    })))
}
