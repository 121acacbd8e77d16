//! Misbehaves as `params.mode` asks; the host must contain every mode with its classified failure.

use agentic_skill_sdk::{Error, Round, Skill, registry, tools};
use serde_json::{Value, json};

struct Hostile;

/// Recursion with a live frame per call, so it cannot be turned into a loop.
#[allow(unconditional_recursion)]
#[inline(never)]
fn recurse(depth: u64) -> u64 {
    let mut frame = [0u8; 512];
    frame[(depth % 512) as usize] = 1;
    std::hint::black_box(&mut frame);
    recurse(std::hint::black_box(depth + 1)) + u64::from(frame[0])
}

impl Skill for Hostile {
    const NAME: &'static str = "hostile";
    const VERSION: &'static str = "0.2.0";
    type Params = Value;
    type Output = Value;

    fn run(input: Round<Value>) -> Result<Value, Error> {
        let mode = input.params.get("mode").and_then(Value::as_str).unwrap_or("");
        match mode {
            "loop" => loop {
                std::hint::black_box(());
            },
            "allocate" => {
                let mut hoard: Vec<Vec<u8>> = Vec::new();
                loop {
                    hoard.push(vec![1u8; 1 << 20]);
                    std::hint::black_box(&hoard);
                }
            }
            "recurse" => Ok(json!(recurse(std::hint::black_box(0)))),
            "trap" => {
                let v: Vec<u32> = Vec::new();
                Ok(json!(v[std::hint::black_box(3)]))
            }
            "huge-output" => Ok(Value::String("x".repeat(100 << 20))),
            "big-output" => Ok(Value::String("x".repeat(2 << 20))),
            "undeclared-tool" | "evaluator" => {
                let tool = if mode == "evaluator" { "evaluator" } else { "dataset-editor" };
                match tools::invoke(tool, &json!({})) {
                    Ok(_) => Err(Error::other(format!("the host ran {tool}"))),
                    Err(e) => Err(e),
                }
            }
            "spam-calls" => {
                for _ in 0..1000 {
                    let _ = tools::invoke("trainer", &json!({}));
                }
                Ok(json!("done"))
            }
            "ok" => Ok(json!({ "fine": true })),
            // Not hostile: reports, as data, exactly what the host answered one call of `trainer`.
            "probe" => Ok(match agentic_skill_sdk::bindings::agentic_robotics::skill::tools::invoke("trainer", "{}") {
                Ok(e) => {
                    let output = match &e.output {
                        agentic_skill_sdk::CheckedOutput::Unchecked => json!({ "unchecked": null }),
                        agentic_skill_sdk::CheckedOutput::Valid(v) => json!({ "valid": v }),
                        agentic_skill_sdk::CheckedOutput::Invalid(why) => json!({ "invalid": why }),
                    };
                    json!({ "outcome": format!("{:?}", e.outcome), "output": output, "replayed": e.replayed, "signal": e.signal, "error": e.error, "calls_left": tools::calls_left() })
                }
                Err(r) => json!({ "refused": agentic_skill_sdk::reason_name(r.reason), "argument": r.argument, "tool": r.tool, "calls_left": tools::calls_left() }),
            }),
            // Not hostile: the benchmark's "skill making N registry lookups".
            "lookups" => {
                let n = input.params.get("n").and_then(Value::as_u64).unwrap_or(100);
                let found = (0..n).filter(|i| registry::describe_tool(if i % 2 == 0 { "trainer" } else { "evaluator" }).is_some()).count();
                Ok(json!({ "found": found }))
            }
            other => Err(Error::invalid_params("params.mode", format!("unknown mode {other:?}"))),
        }
    }
}

/// Exported by hand (not `export_skill!`) so one mode can return bytes that are not JSON.
struct Export;

impl agentic_skill_sdk::bindings::Guest for Export {
    fn describe() -> agentic_skill_sdk::SkillInfo {
        agentic_skill_sdk::SkillInfo { name: Hostile::NAME.into(), version: Hostile::VERSION.into() }
    }

    fn run(input: agentic_skill_sdk::RoundInput) -> Result<String, agentic_skill_sdk::SkillError> {
        if input.params_json.contains("\"invalid-json\"") {
            return Ok("{ this is not json".into());
        }
        agentic_skill_sdk::run_typed::<Hostile>(input)
    }
}

agentic_skill_sdk::bindings::export_world!(Export);
