//! The round transaction for an external controller: `round.context` shows what the autopilot
//! would see; `round.run` takes the agent's proposal, checks it completely before anything is
//! written (a refused proposal changes nothing), then drives the engine through every phase of
//! the round with the proposal as the ANALYZE choice, and returns the host's verdict.
//!
//! The agent chooses; the host executes, measures, scores and commits. The agent's reported
//! token usage and its thinking time (since it last read the context) are kept in ANALYZE's
//! `cost`.

use anyhow::Result;
use serde_json::{Value, json};

use super::Server;
use super::reply::{CallError, structured, tool_error};
use crate::autopilot::{self, Bar, EVALUATE_TOOL};
use crate::campaign;
use agentic_engine::round::{Action, ActionSet, Controller, Engine, Phase, RoundContext, RunState, Step, ToolStanding};
use agentic_gate::{self as gate, Counts};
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

/// The round context: what a controller needs to choose, with the holdout withheld.
pub fn context(server: &Server) -> Result<Value> {
    *server.context_read.lock().expect("context clock") = Some(std::time::Instant::now());
    let state = server.ledger.state()?;
    let o = agentic_tools::acceptance::redacted(&server.loaded.objective);
    let standings = |b: &dyn agentic_engine::round::Backend| b.tool_standings(&server.ledger, &o.suite, o.quality_threshold(), state.champion.as_ref());
    let tools = match server.backend.try_lock() {
        Ok(b) => standings(b.as_ref())?,
        // A round in flight holds the session's backend: read from a fresh one rather than wait.
        Err(_) => standings(campaign::backend_for(&server.loaded, &server.ledger)?.as_ref())?,
    };
    let classes = autopilot::classes_for(o.backend);
    let skills: Vec<Value> = classes
        .iter()
        .map(|c| {
            let e = state.skills.get(*c).cloned().unwrap_or_default();
            json!({ "skill": c, "lifecycle": e.lifecycle, "rounds": e.rounds, "improving": e.improving, "standing": autopilot::skill_standing(&o, &state, c) })
        })
        .collect();
    let champion = state.champion.as_ref().map(
        |c| json!({ "round": c.round, "value": c.value, "successes": c.successes, "episodes": c.episodes, "interval": interval(c.successes, c.episodes), "candidate_digest": c.candidate_digest }),
    );
    let notebook = agentic_engine::notebook::read(&o.notebook_path(&server.loaded.path))?;
    Ok(json!({
        "run_id": state.run_id,
        "round": state.round.round,
        "next_phase": state.next_phase().map(Phase::as_str),
        "exited": state.exit,
        "champion": champion,
        "stagnation": state.stagnation,
        "must_switch_strategy": o.must_switch(state.stagnation),
        "last_strategy": state.last_strategy,
        "strategy_stats": state.strategy_stats,
        "classes": classes,
        "skills": skills,
        "tools": tools,
        "episodes_spent": state.episodes_spent,
        "notebook_rows": notebook.len(),
        "objective": o,
    }))
}

/// Checks a proposal against the run as it stands and the backend's tools; the error names the
/// field.
fn check(server: &Server, state: &RunState, tools: &[ToolStanding], p: &ActionSet) -> Result<(), String> {
    let o = &server.loaded.objective;
    let classes = autopilot::classes_for(o.backend);
    if !classes.contains(&p.strategy_class.as_str()) {
        return Err(format!("strategy_class: `{}` is not a class this backend carries out (known: {})", p.strategy_class, classes.join(", ")));
    }
    if autopilot::must_switch_from(o, state) == Some(p.strategy_class.as_str()) {
        return Err(format!("strategy_class: {}", Bar::MustSwitch { class: p.strategy_class.clone(), after: state.stagnation }));
    }
    if p.strategy_class == EVALUATE_TOOL && state.champion.is_none() {
        return Err("strategy_class: evaluate-tool needs a champion to measure; the first round is the baseline".into());
    }
    if p.actions[0].skill != p.strategy_class {
        return Err(format!("actions[0].skill: the round runs the strategy class's skill, `{}`, first", p.strategy_class));
    }
    for (i, a) in p.actions.iter().enumerate() {
        if a.skill != EVALUATE_TOOL && autopilot::skill_standing(o, state, &a.skill).is_none() {
            return Err(format!("actions[{i}].skill: {}", Bar::NotAdmitted { skill: a.skill.clone() }));
        }
        // A tool the backend does not list is the skill's business; a listed one must be usable
        // (measuring it is what evaluate-tool is for).
        let bar = tools.iter().find(|t| t.name == a.tool).and_then(autopilot::tool_bar);
        match bar {
            Some(bar @ Bar::ToolUnmeasured { .. }) if p.strategy_class != EVALUATE_TOOL => return Err(format!("actions[{i}].tool: {bar}")),
            Some(bar @ Bar::ToolDeprecated { .. }) => return Err(format!("actions[{i}].tool: {bar}")),
            _ => {}
        }
    }
    Ok(())
}

/// Episodes are the host's (evaluation blocks for looks, the training pool for data), so no
/// proposal, the baseline's included, may name them.
fn seeds_are_the_hosts(p: &ActionSet) -> Result<(), String> {
    for (i, a) in p.actions.iter().enumerate() {
        if let Some(key) = ["seed_start", "seeds"].into_iter().find(|k| a.params.get(*k).is_some()) {
            return Err(format!("actions[{i}].params.{key}: episode seeds are the host's (it hands each round its training seeds from seed_pools.training); leave {key} out"));
        }
    }
    Ok(())
}

/// `round.run`: executes one whole round on the agent's proposal.
pub fn run(server: &Server, args: &Value, cancel: &Cancel, token: Option<&Value>) -> Result<Value, CallError> {
    let mut backend = server.backend.lock().expect("backend lock");
    let state = server.ledger.state()?;
    if let Some(exit) = &state.exit {
        return Ok(tool_error(&format!("the run has exited ({}: {}); nothing more runs in it", exit.reason.as_str(), exit.detail)));
    }
    if !matches!(state.next_phase(), Some(Phase::Bind | Phase::Analyze)) {
        let phase = state.next_phase().map_or("-", Phase::as_str);
        return Ok(tool_error(&format!("round {} is in flight at {phase} (interrupted); `agentic-robot resume {}` completes it before a new proposal", state.round.round, server.run_dir.display())));
    }
    let actions: Vec<Action> = match serde_json::from_value(args["actions"].clone()) {
        Ok(a) => a,
        Err(e) => return Ok(tool_error(&format!("actions: {e}"))),
    };
    let proposal = ActionSet { actions, strategy_class: args["strategy_class"].as_str().unwrap_or_default().to_string(), rationale: args["rationale"].as_str().unwrap_or_default().to_string() };
    let o = &server.loaded.objective;
    let tools = backend.tool_standings(&server.ledger, &o.suite, o.quality_threshold(), state.champion.as_ref())?;
    let checked = match state.champion {
        _ if let Err(why) = seeds_are_the_hosts(&proposal) => Err(why),
        None if proposal.strategy_class == "baseline" => Ok(()),
        None => Err("strategy_class: the first round is the baseline (no champion yet); propose strategy_class \"baseline\" with the collect-demos skill".to_string()),
        Some(_) => check(server, &state, &tools, &proposal),
    };
    if let Err(why) = checked {
        return Ok(tool_error(&why));
    }
    let thinking_us = server.context_read.lock().expect("context clock").take().map(|t| t.elapsed().as_micros() as u64);
    let mut cost = json!({ "agent_wall_us": thinking_us });
    if let Some(t) = args.get("tokens") {
        cost["tokens"] = t.clone();
    }
    let mut controller = External { name: format!("mcp:{}", server.client_name()), proposal: Some(proposal), cost };
    let round = state.round.round;
    // A start refused (the objective no longer matches the run's) is the round's result, as a
    // refused step is, not a protocol failure.
    let mut engine = match Engine::start(server.ledger.clone(), server.loaded.clone(), &mut controller, backend.as_mut()) {
        Ok(engine) => engine,
        Err(e) => return Ok(tool_error(&format!("round {round} did not start: {e:#}"))),
    };
    let mut acceptance = None;
    // The committed round, read once its last effect is in (the next step clears it).
    let mut committed = None;
    let mut done = 0.0;
    let total = Phase::ALL.len() as f64;
    loop {
        if cancel.is_cancelled() {
            return Ok(tool_error(&format!("cancelled; round {round} stays resumable (`agentic-robot resume {}`)", server.run_dir.display())));
        }
        match engine.step() {
            Err(e) => {
                return Ok(tool_error(&format!("round {round} stopped: {e:#}; it stays resumable (`agentic-robot resume {}`)", server.run_dir.display())));
            }
            Ok(Step::NeedsPerson(why)) => return Ok(tool_error(&format!("round {round}: {why}"))),
            Ok(Step::Acceptance(a)) => acceptance = Some(json!({ "passed": a.passed, "champion_round": a.champion_round })),
            Ok(Step::Exited(exit)) => {
                return Ok(structured(json!({ "round": round, "exited": exit, "acceptance": acceptance })));
            }
            Ok(Step::Look { look, .. }) => server.progress(token, done, Some(total), &format!("MEASURE look {look}")),
            Ok(Step::Phase { phase, .. }) => {
                done += 1.0;
                server.progress(token, done, Some(total), phase.as_str());
                match phase {
                    Phase::LedgerCommitted => committed = Some(server.ledger.state()?.round),
                    Phase::RoundAdvanced => break,
                    _ => {}
                }
            }
        }
    }
    drop(engine);
    let after = server.ledger.state()?;
    let r = committed.ok_or_else(|| anyhow::anyhow!("round {round} advanced without LEDGER_COMMITTED"))?;
    let score = r.score.as_ref();
    // The candidate's reads pooled over the round's looks (each a fresh block).
    let m = agentic_engine::round::pooled(r.looks.iter().map(|l| &l.candidate));
    Ok(structured(json!({
        "round": round,
        "exited": Value::Null,
        "verdict": score.map(|s| s.verdict),
        "value": score.and_then(|s| s.value),
        "looks": r.looks.len(),
        "successes": m.map(|m| m.0),
        "episodes": m.map(|m| m.1),
        "interval": m.map_or(Value::Null, |m| interval(m.0, m.1)),
        "champion": after.champion.as_ref().map(|c| json!({ "round": c.round, "value": c.value })),
        "must_switch_strategy": score.map(|s| s.must_switch_strategy),
        "acceptance": acceptance,
    })))
}
