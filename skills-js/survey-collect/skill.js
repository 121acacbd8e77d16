// survey-collect: survey the registry, plan the tool measurements an unattended campaign still
// needs, and collect with the best measured tools: record fresh demonstrations, merge them into
// the champion's dataset, and resume the champion on the union.
//
// Written in JavaScript against agentic-robotics:skill@0.2.0 and built with componentize-js
// (`agentic-robot skill build`). The host's WIT maps to JavaScript as: records are objects with
// camelCase fields, enums are their kebab-case names, u64 is a BigInt, an `option` is the value or
// undefined, a variant is `{ tag, val }`; an import returning `result` throws its error (the
// typed value is the exception's `payload`), and `run` fails by throwing `{ payload: skill-error }`.

import { listTools, toolQuality } from 'agentic-robotics:skill/registry@0.2.0';
import { allowedTools, invoke } from 'agentic-robotics:skill/tools@0.2.0';

const NAME = 'survey-collect';
const VERSION = '0.1.0';
/** The normal quantile of a two-sided 95% interval: the host's Wilson bounds use the same. */
const Z = 1.959963984540054;

export function describe() {
  return { name: NAME, version: VERSION };
}

/** A typed skill-error, as the host records it. */
class SkillFailure extends Error {
  constructor(code, message, { field, tool } = {}) {
    super(message);
    this.payload = { code, message, field, tool };
  }
}

/** The Wilson score interval of `s` successes in `n` trials. */
export function wilson(s, n) {
  if (n === 0) return [0, 1];
  const p = s / n;
  const z2 = Z * Z;
  const centre = (p + z2 / (2 * n)) / (1 + z2 / n);
  const half = (Z / (1 + z2 / n)) * Math.sqrt((p * (1 - p)) / n + z2 / (4 * n * n));
  return [Math.max(0, centre - half), Math.min(1, centre + half)];
}

/** Whether the interval decides the tool as the host does: effective at lo >= t, ineffective at hi < t. */
function decided([lo, hi], threshold) {
  return lo >= threshold || hi < threshold;
}

/**
 * How many more trials, at the rate measured so far, until the Wilson interval decides the tool
 * against `threshold` (effective or ineffective); null when `max` more would not do.
 */
export function trialsToDecide(s, n, threshold, max) {
  const p = s / n;
  for (let m = 0; m <= max; m++) {
    if (decided(wilson(p * (n + m), n + m), threshold)) return m;
  }
  return null;
}

const USABLE = new Set(['effective', 'ineffective']);

/** Reads the params the controller passed; an error names the field. */
function params(json) {
  const p = JSON.parse(json);
  const need = (field, ok, what) => {
    if (!ok(p[field])) throw new SkillFailure('invalid-params', `expected ${what}`, { field: `params.${field}` });
  };
  need('tasks', (t) => Array.isArray(t) && t.length > 0, 'the tasks to record demonstrations for (a non-empty list)');
  const count = (v) => v === undefined || (Number.isInteger(v) && v > 0);
  need('episodes', count, 'a positive integer');
  need('steps', count, 'a positive integer');
  need('seed_start', (v) => v === undefined || (Number.isInteger(v) && v >= 0), 'a non-negative integer');
  need('dataset', (v) => v === undefined || v === null || typeof v === 'string', 'a dataset folder');
  return {
    tasks: p.tasks,
    episodes: p.episodes ?? 5,
    steps: p.steps ?? 3000,
    seedStart: p.seed_start,
    dataset: p.dataset ?? null,
    firstTrials: 20,
    maxTrials: 1000,
  };
}

/** What each tool still needs before an unattended round may rely on it, against the host's threshold. */
function plan(tools, benchmark, threshold, p) {
  const steps = [];
  for (const t of tools) {
    if (!t.invocable || t.kind === 'evaluator') continue;
    const q = toolQuality(t.name, benchmark);
    const [s, n] = q ? [Number(q.successes), Number(q.trials)] : [0, 0];
    if (t.status === 'stale') {
      steps.push({ tool: t.name, kind: t.kind, status: t.status, action: 're-measure', trials: p.firstTrials, why: 'its measured quality expired with its artifact' });
    } else if (n === 0) {
      steps.push({ tool: t.name, kind: t.kind, status: t.status, action: 'measure', trials: p.firstTrials, why: 'never measured on this benchmark' });
    } else {
      const more = trialsToDecide(s, n, threshold, p.maxTrials);
      if (more === 0) continue;
      const [lo, hi] = wilson(s, n);
      const why = `${s}/${n} successes: the Wilson interval [${lo.toFixed(3)}, ${hi.toFixed(3)}] still holds ${threshold}`;
      steps.push({ tool: t.name, kind: t.kind, status: t.status, action: 'measure more', trials: more, why: more === null ? `${why}, and ${p.maxTrials} more trials at this rate would not decide it` : why });
    }
  }
  const order = { 're-measure': 0, measure: 1, 'measure more': 2 };
  return steps.sort((a, b) => order[a.action] - order[b.action] || (a.trials ?? Infinity) - (b.trials ?? Infinity) || a.tool.localeCompare(b.tool));
}

/**
 * The usable tool of `kind` this skill may call with the highest Wilson lower bound, else the
 * one named `fallback`.
 */
function choose(tools, kind, fallback) {
  const allowed = new Set(allowedTools());
  const usable = tools.filter((t) => t.kind === kind && t.invocable && allowed.has(t.name) && USABLE.has(t.status));
  usable.sort((a, b) => b.wilsonLower - a.wilsonLower);
  if (usable.length > 0) return { tool: usable[0].name, why: `${usable[0].status}, Wilson lower bound ${usable[0].wilsonLower.toFixed(3)}` };
  const named = tools.find((t) => t.name === fallback && t.kind === kind && t.invocable);
  if (named) return { tool: named.name, why: `no measured ${kind}: ${named.name} is ${named.status}` };
  throw new SkillFailure('no-usable-tool', `no invocable ${kind} in the registry`, { tool: fallback });
}

/** Calls a tool and returns its checked output; a refusal or an unclean call is the skill's error. */
function call(tool, args) {
  let e;
  try {
    e = invoke(tool, JSON.stringify(args));
  } catch (err) {
    const r = err.payload;
    if (!r) throw err;
    throw new SkillFailure('tool-refused', `${r.reason}: ${r.message}`, { tool, field: r.argument });
  }
  if (e.outcome === 'output-invalid') {
    throw new SkillFailure('bad-tool-output', `${tool}'s output does not match its schema: ${e.output.val}`, { tool });
  }
  if (e.outcome !== 'ok') {
    const detail = e.error ?? e.launchError ?? (e.stderr.trim().split('\n').pop() || `exit ${e.exitCode}`);
    throw new SkillFailure('tool-failed', `${tool} ended ${e.outcome}: ${detail}`, { tool });
  }
  const text = e.output.tag === 'valid' ? e.output.val : e.stdout;
  return JSON.parse(text);
}

/** A string field of a tool's output; an error names it. */
function field(tool, output, name) {
  if (typeof output[name] !== 'string') throw new SkillFailure('bad-tool-output', `${tool} returned no string ${name}`, { tool, field: `output.${name}` });
  return output[name];
}

export function run(input) {
  const p = params(input.paramsJson);
  const round = Number(input.round);
  const tools = listTools();
  const todo = plan(tools, input.benchmark, input.qualityThreshold, p);
  const recorder = choose(tools, 'recorder', 'recorder');
  const trainer = choose(tools, 'trainer', 'trainer');
  const seedStart = p.seedStart ?? 100000 + 1000 * round;
  const demos = call(recorder.tool, { tasks: p.tasks, episodes: p.episodes, seed_start: seedStart });
  let dataset = field(recorder.tool, demos, 'dataset');
  let editor = null;
  if (p.dataset) {
    editor = choose(tools, 'dataset-editor', 'dataset-editor');
    dataset = field(editor.tool, call(editor.tool, { op: 'merge', inputs: [p.dataset, dataset] }), 'dataset');
  }
  const resume = input.champion ?? '';
  const trained = call(trainer.tool, { dataset, resume, steps: p.steps, seed: round });
  const chose = { recorder, trainer, ...(editor ? { 'dataset-editor': editor } : {}) };
  const how = resume ? 'resumed the champion for' : 'trained';
  return JSON.stringify({
    candidate: field(trainer.tool, trained, 'checkpoint'),
    dataset,
    chose,
    plan: todo,
    summary: `survey-collect: +${p.episodes} demos/task with ${recorder.tool}, ${how} ${p.steps} steps with ${trainer.tool}; ${todo.length} tool measurement(s) planned`,
  });
}
