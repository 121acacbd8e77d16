// {{name}}: resume the champion on a dataset for more steps with the trainer.
//
// Written by `agentic-robot skill new`: a working skill to start from, on
// agentic-robotics:skill@0.2.0. Build it with `agentic-robot skill build`, test it with
// `agentic-robot skill test {{name}}`, and bump the version (here and `metadata.version` in
// SKILL.md) whenever you change it after it is locked. The host's WIT maps to JavaScript as
// objects with camelCase fields, kebab-case enum names, BigInt for u64, `{ tag, val }` variants;
// an import's error is thrown with the typed value as `payload`, and `run` fails by throwing one.

import { invoke } from 'agentic-robotics:skill/tools@0.2.0';

export function describe() {
  return { name: '{{name}}', version: '0.1.0' };
}

function fail(code, message, { field, tool } = {}) {
  const e = new Error(message);
  e.payload = { code, message, field, tool };
  return e;
}

export function run(input) {
  const params = JSON.parse(input.paramsJson);
  if (typeof params.dataset !== 'string') throw fail('invalid-params', 'expected the dataset folder', { field: 'params.dataset' });
  const steps = params.steps ?? 1000;
  if (input.champion === undefined) throw fail('other', '{{name}} needs a champion to resume');
  const args = { dataset: params.dataset, resume: input.champion, steps, seed: Number(input.round) };
  let e;
  try {
    e = invoke('trainer', JSON.stringify(args));
  } catch (err) {
    if (!err.payload) throw err;
    throw fail('tool-refused', err.payload.message, { field: err.payload.argument, tool: 'trainer' });
  }
  if (e.outcome !== 'ok') throw fail('tool-failed', `trainer ended ${e.outcome}`, { tool: 'trainer' });
  const output = JSON.parse(e.output.tag === 'valid' ? e.output.val : e.stdout);
  if (typeof output.checkpoint !== 'string') throw fail('bad-tool-output', 'the trainer returned no checkpoint', { field: 'output.checkpoint', tool: 'trainer' });
  return JSON.stringify({ candidate: output.checkpoint, summary: `{{name}}: +${steps} steps` });
}
