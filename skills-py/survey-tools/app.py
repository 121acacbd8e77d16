"""survey-tools: a skill written in Python (componentize-py).

Reads the registry and reports, for every kind, the tools an unattended round may use (measured,
not stale, not deprecated) ranked by their Wilson lower bound, and the tools that need a
measurement first. It invokes nothing.
"""

import json

import wit_world
from componentize_py_types import Err
from wit_world.imports import registry, types

USABLE = ("effective", "ineffective")
NEEDS_MEASUREMENT = ("unvalidated", "stale")


class WitWorld(wit_world.WitWorld):
    def describe(self) -> types.SkillInfo:
        return types.SkillInfo(name="survey-tools", version="0.1.0")

    def run(self, input_json: str) -> str:
        try:
            context = json.loads(input_json)
        except ValueError as e:
            raise Err(f"input is not a round context: {e}")
        wanted = (context.get("params") or {}).get("kinds")
        by_kind = {}
        needs = []
        for t in registry.list_tools():
            if wanted and t.kind not in wanted:
                continue
            if t.status in USABLE and t.invocable:
                by_kind.setdefault(t.kind, []).append({"name": t.name, "wilson_lower": t.wilson_lower, "status": t.status})
            elif t.status in NEEDS_MEASUREMENT:
                needs.append({"name": t.name, "kind": t.kind, "status": t.status})
        for tools in by_kind.values():
            tools.sort(key=lambda x: (-x["wilson_lower"], x["name"]))
        return json.dumps({"usable": by_kind, "needs_measurement": needs, "summary": f"{sum(len(v) for v in by_kind.values())} usable tool(s), {len(needs)} to measure"})
