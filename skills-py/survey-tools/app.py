"""survey-tools: a skill written in Python (componentize-py), on agentic-robotics:skill@0.2.0.

Reads the registry and reports, for every kind, the tools an unattended round may use (measured,
not stale, not deprecated) ranked by their Wilson lower bound, and the tools that need a
measurement first. It invokes nothing.

The host's WIT maps to Python as: records are dataclasses with snake_case fields, enums are
`enum.Enum` classes (`types.ToolStatus.EFFECTIVE`), an `option` is the value or None; `run`
fails by raising `Err(types.SkillError(...))`.
"""

import json

import wit_world
from componentize_py_types import Err
from wit_world.imports import registry, types

USABLE = (types.ToolStatus.EFFECTIVE, types.ToolStatus.INEFFECTIVE)
NEEDS_MEASUREMENT = (types.ToolStatus.UNVALIDATED, types.ToolStatus.STALE)


def name_of(value) -> str:
    """An enum case as the host's WIT spells it (`dataset-editor`)."""
    return value.name.lower().replace("_", "-")


def invalid(field: str, message: str) -> Err:
    return Err(types.SkillError(code=types.ErrorCode.INVALID_PARAMS, message=message, field=field, tool=None))


class WitWorld(wit_world.WitWorld):
    def describe(self) -> types.SkillInfo:
        return types.SkillInfo(name="survey-tools", version="0.1.0")

    def run(self, input: types.RoundInput) -> str:
        params = json.loads(input.params_json)
        wanted = params.get("kinds")
        if wanted is not None and not (isinstance(wanted, list) and all(isinstance(k, str) for k in wanted)):
            raise invalid("params.kinds", "expected a list of tool kinds")
        by_kind = {}
        needs = []
        for t in registry.list_tools():
            kind = name_of(t.kind)
            if wanted and kind not in wanted:
                continue
            if t.status in USABLE and t.invocable:
                by_kind.setdefault(kind, []).append({"name": t.name, "wilson_lower": t.wilson_lower, "status": name_of(t.status)})
            elif t.status in NEEDS_MEASUREMENT:
                needs.append({"name": t.name, "kind": kind, "status": name_of(t.status)})
        for tools in by_kind.values():
            tools.sort(key=lambda x: (-x["wilson_lower"], x["name"]))
        usable = sum(len(v) for v in by_kind.values())
        return json.dumps({"usable": by_kind, "needs_measurement": needs, "summary": f"{usable} usable tool(s), {len(needs)} to measure"})
