"""{{name}}: resume the champion on a dataset for more steps with the trainer.

Written by `agentic-robot skill new`: a working skill to start from, on agentic-robotics:skill@0.2.0.
Build it with `agentic-robot skill build`, test it with `agentic-robot skill test {{name}}`, and
bump the version (here and `metadata.version` in SKILL.md) whenever you change it after it is
locked. The host's WIT maps to Python as dataclasses (snake_case fields), `enum.Enum` classes and
`Err` exceptions: `registry.list_tools()`, `tools.invoke(name, args_json)` (raises `Err(refusal)`).
"""

import json

import wit_world
from componentize_py_types import Err
from wit_world.imports import tools, types


def fail(code, message, field=None, tool=None) -> Err:
    return Err(types.SkillError(code=code, message=message, field=field, tool=tool))


class WitWorld(wit_world.WitWorld):
    def describe(self) -> types.SkillInfo:
        return types.SkillInfo(name="{{name}}", version="0.1.0")

    def run(self, input: types.RoundInput) -> str:
        params = json.loads(input.params_json)
        if not isinstance(params.get("dataset"), str):
            raise fail(types.ErrorCode.INVALID_PARAMS, "expected the dataset folder", field="params.dataset")
        steps = params.get("steps", 1000)
        if input.champion is None:
            raise fail(types.ErrorCode.OTHER, "{{name}} needs a champion to resume")
        args = {"dataset": params["dataset"], "resume": input.champion, "steps": steps, "seed": input.round}
        try:
            e = tools.invoke("trainer", json.dumps(args))
        except Err as refused:
            r = refused.value
            raise fail(types.ErrorCode.TOOL_REFUSED, r.message, field=r.argument, tool="trainer")
        if e.outcome != types.CallOutcome.OK:
            raise fail(types.ErrorCode.TOOL_FAILED, f"trainer ended {e.outcome.name.lower()}", tool="trainer")
        output = json.loads(e.output.value if isinstance(e.output, types.CheckedOutput_Valid) else e.stdout)
        if not isinstance(output.get("checkpoint"), str):
            raise fail(types.ErrorCode.BAD_TOOL_OUTPUT, "the trainer returned no checkpoint", field="output.checkpoint", tool="trainer")
        return json.dumps({"candidate": output["checkpoint"], "summary": f"{{name}}: +{steps} steps"})
