//! The real [`SkillHost`]: the registry for lookups and the invocation pipeline for calls, with
//! every call recorded in the run's ledger under the skill's caller name
//! (`skill:NAME@sha256:...`).

use std::collections::BTreeMap;
use std::sync::Arc;

use serde_json::Value;

use super::abi::{CheckedOutput, Envelope, Quality, Refusal, RefusalReason, SkillHost, ToolSummary};
use agentic_ledger::{CallRecord, Ledger};
use agentic_tools::invoke::{self, CallContext};
use agentic_tools::registry::{Registry, Tool, reliability};

pub struct RegistryHost {
    /// Shared: a campaign's backend keeps one loaded registry for all its rounds.
    registry: Arc<Registry>,
    ledger: Option<Ledger>,
    ctx: CallContext,
    benchmark: String,
    threshold: f64,
    /// The objective's `kinds`: a skill's request for a kind's name (`trainer`) reaches the
    /// tool the campaign chose for that kind.
    kinds: BTreeMap<String, String>,
}

impl RegistryHost {
    /// `ctx.caller` must be the skill's caller name; `ledger`, when given, records every call.
    pub fn new(registry: Arc<Registry>, ledger: Option<Ledger>, ctx: CallContext, benchmark: &str, threshold: f64) -> Self {
        RegistryHost { registry, ledger, ctx, benchmark: benchmark.to_string(), threshold, kinds: BTreeMap::new() }
    }

    /// Resolves requests for a kind's name through `kinds` (see [`agentic_objective::Objective::kinds`]).
    pub fn with_kinds(mut self, kinds: &BTreeMap<String, String>) -> Self {
        self.kinds = kinds.clone();
        self
    }

    /// The registry tool a request for `name` reaches.
    fn tool(&self, name: &str) -> Option<&Tool> {
        self.registry.get(self.kinds.get(name).map_or(name, String::as_str))
    }

    fn calls_of(&self, tool: &str) -> Vec<CallRecord> {
        self.ledger.as_ref().and_then(|l| l.calls().ok()).unwrap_or_default().into_iter().filter(|c| c.tool == tool).collect()
    }

    fn quality_of(&self, tool: &Tool, benchmark: &str) -> agentic_tools::registry::Quality {
        let record = self.ledger.as_ref().and_then(|l| l.quality_of(tool.name(), benchmark).ok().flatten());
        self.registry.quality(tool, benchmark, record.as_ref(), self.threshold)
    }

    fn summary(&self, tool: &Tool) -> ToolSummary {
        let q = self.quality_of(tool, &self.benchmark);
        let d = &tool.descriptor;
        ToolSummary {
            name: d.name.clone(),
            kind: d.kind,
            description: d.description.clone(),
            when_to_use: d.when_to_use.clone(),
            invocable: d.invocable,
            status: q.status,
            benchmark: self.benchmark.clone(),
            wilson_lower: q.wilson_lower,
            reliability: reliability(&self.calls_of(tool.name())).map(|(_, _, lb)| lb),
            args_schema: d.args_schema.to_string(),
            output_schema: d.output_schema.as_ref().map(ToString::to_string),
        }
    }
}

impl SkillHost for RegistryHost {
    fn list_tools(&mut self) -> Vec<ToolSummary> {
        self.registry.tools().map(|t| self.summary(t)).collect()
    }

    fn describe_tool(&mut self, name: &str) -> Option<ToolSummary> {
        self.tool(name).map(|t| self.summary(t))
    }

    fn tool_quality(&mut self, name: &str, benchmark: &str) -> Option<Quality> {
        let tool = self.tool(name)?;
        let q = self.quality_of(tool, benchmark);
        let (successes, trials) = q.record.as_ref().map_or((0, 0), |r| (r.successes, r.trials));
        Some(Quality { benchmark: q.benchmark, status: q.status, successes, trials, wilson_lower: q.wilson_lower, wilson_upper: q.wilson_upper, note: q.note })
    }

    fn invoke(&mut self, name: &str, args_json: &str) -> Result<Envelope, Refusal> {
        let Some(tool) = self.tool(name) else { return Err(Refusal::new(RefusalReason::UnknownTool, name, format!("no tool named {name:?} in the registry"))) };
        let args: Value =
            serde_json::from_str(args_json).map_err(|e| Refusal { argument: Some("args".into()), ..Refusal::new(RefusalReason::SchemaViolation, name, format!("args: not JSON: {e}")) })?;
        let outcome =
            invoke::call_recorded(tool, &args, &self.ctx, self.ledger.as_ref()).map_err(|err| Refusal::new(RefusalReason::NotRecorded, name, format!("the call could not be recorded: {err}")))?;
        let e = outcome.map_err(|refusal| Refusal::of_pipeline(name, &refusal))?;
        let output = CheckedOutput::of(e.output.as_ref(), e.output_error.clone());
        Ok(Envelope {
            call_id: e.call_id,
            tool: e.tool,
            exit_code: e.exit_code,
            signal: e.signal,
            timed_out: e.timed_out,
            cancelled: e.cancelled,
            launch_error: e.launch_error,
            error: e.error,
            stdout_bytes: e.stdout.bytes,
            stdout_truncated: e.stdout.truncated,
            stdout: e.stdout.text,
            stderr: e.stderr.text,
            output,
            replayed: e.effect.as_ref().is_some_and(|s| s.replayed),
            duration_ms: e.duration_ms,
        })
    }
}

/// Where and how a library skill runs for real.
pub struct SkillRun<'a> {
    pub runtime: &'a super::runtime::Runtime,
    pub registry: Arc<Registry>,
    /// Records every call and the run's outcome, when given.
    pub ledger: Option<&'a Ledger>,
    /// The run's objective: its suite, quality threshold and `skill_limits` (which have the last
    /// word over the manifest's own limits).
    pub objective: Option<&'a agentic_objective::Objective>,
}

impl SkillRun<'_> {
    /// Admits `component` and runs it as `entry` on `input` through a [`RegistryHost`] whose calls
    /// carry `ctx` (its caller must be the skill's caller name); records the run when there is a
    /// ledger. An admission refusal is an error; everything after is in the report.
    pub fn run(&self, entry: &agentic_library::Entry, component: &[u8], ctx: &CallContext, input: &Value) -> anyhow::Result<super::runtime::RunReport> {
        let admitted = self.runtime.admit(component).map_err(|e| anyhow::anyhow!("{}: refused at admission: {e}", entry.manifest.name))?;
        let (benchmark, threshold) = self.objective.map_or((String::new(), 0.5), |o| (o.suite.clone(), o.quality_threshold()));
        let mut host = RegistryHost::new(self.registry.clone(), self.ledger.cloned(), ctx.clone(), &benchmark, threshold);
        if let Some(o) = self.objective {
            host = host.with_kinds(&o.kinds);
        }
        let limits = self.objective.map_or(entry.limits(), |o| entry.limits().with(&o.skill_limits));
        // A 0.2.0 skill learns, from the host and never from its caller, its lifecycle (the run's
        // evidence for it, else the library's) and the threshold tool statuses are decided by.
        let mut input = input.clone();
        if let (crate::abi::Abi::V0_2, Value::Object(o)) = (admitted.abi, &mut input) {
            let evidence = self.ledger.and_then(|l| l.state().ok()).and_then(|s| s.skills.get(&entry.manifest.name).map(|e| e.lifecycle));
            o.insert("lifecycle".into(), Value::from(evidence.unwrap_or(entry.manifest.metadata.lifecycle).as_str()));
            o.insert("quality_threshold".into(), Value::from(threshold));
        }
        let report = self.runtime.run(&admitted, Box::new(host), &entry.manifest.allowed_tools, &limits, &input);
        if let Some(l) = self.ledger {
            record_run(l, ctx, &report)?;
        }
        Ok(report)
    }
}

/// Records a finished run in the ledger: the refusals the runtime made before the host saw a call
/// (not in allowed-tools, over budget), then one `skill_ran` event with the outcome's class, so
/// every attempted call and every classified failure leaves a trace.
pub fn record_run(ledger: &Ledger, ctx: &CallContext, report: &super::runtime::RunReport) -> agentic_ledger::Result<()> {
    use agentic_ledger::EventKind;
    ledger.write(ctx.generation, |w| {
        for a in report.attempts.iter().filter(|a| a.refused.as_deref().is_some_and(|r| r.starts_with("not-allowed") || r.starts_with("budget-exhausted"))) {
            w.append(ctx.round, EventKind::ToolCallRefused { tool: a.tool.clone(), caller: ctx.caller.clone(), reason: a.refused.clone().unwrap_or_default() })?;
        }
        let (outcome, message) = match &report.outcome {
            Ok(_) => ("ok".to_string(), String::new()),
            Err(f) => (f.class().to_string(), f.to_string()),
        };
        w.append(ctx.round, EventKind::SkillRan { caller: ctx.caller.clone(), outcome, message, fuel: report.fuel_used, attempts: report.attempts.len() as u64 })?;
        Ok(())
    })
}
