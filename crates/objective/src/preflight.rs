//! Command preflight: every argv template in an objective (and, later, in a tool descriptor) is
//! checked before anything runs.
//!
//! Commands never go through a shell, so a metacharacter in a template is either a mistake or an
//! attack; both are refused. Redirections are the one shell-like form accepted (`>`/`>>`/`2>`/`<`
//! with a path, or `>path`), and only to paths inside the run directory; the host opens those
//! files itself.

use std::path::{Component, Path, PathBuf};

use super::Problem;

/// Substrings refused in any argv element: shell command separators and substitutions.
pub const METACHARACTERS: &[&str] = &[";", "`", "$(", "&", "|", "\n"];

/// Redirection operators, longest first so `>>` is not read as `>`.
const REDIRECTIONS: &[&str] = &["2>>", "2>", ">>", ">", "<"];

/// Checks one argv template and returns every problem found, each located at `field[i]`.
///
/// `placeholders` are the names `{name}` may use; `allowed` is the executable allowlist (exact
/// match on `argv[0]`); `run_dir`, when known, bounds redirection targets.
pub fn check(field: &str, argv: &[String], placeholders: &[&str], allowed: &[String], run_dir: Option<&Path>) -> Vec<Problem> {
    let mut problems = Vec::new();
    let Some(exe) = argv.first() else {
        problems.push(Problem::new(field, "empty command; expected an executable and its arguments"));
        return problems;
    };
    if !allowed.iter().any(|a| a == exe) {
        problems.push(Problem::new(format!("{field}[0]"), format!("executable `{exe}` is not in allowed_executables ({})", if allowed.is_empty() { "empty".into() } else { allowed.join(", ") })));
    }
    let mut i = 0;
    while i < argv.len() {
        let at = format!("{field}[{i}]");
        let arg = &argv[i];
        for meta in METACHARACTERS {
            if arg.contains(meta) {
                problems.push(Problem::new(&at, format!("shell metacharacter {meta:?} in {arg:?}; commands run without a shell")));
            }
        }
        match placeholder_names(arg) {
            Ok(names) => {
                for name in names.iter().filter(|n| !placeholders.contains(&n.as_str())) {
                    let allowed: Vec<String> = placeholders.iter().map(|p| format!("{{{p}}}")).collect();
                    problems.push(Problem::new(&at, format!("unknown placeholder {{{name}}}; allowed: {}", allowed.join(", "))));
                }
            }
            Err(msg) => problems.push(Problem::new(&at, msg)),
        }
        if i > 0
            && let Some((op, rest)) = redirection(arg)
        {
            let (target, target_at) = if rest.is_empty() {
                i += 1;
                (argv.get(i).map(String::as_str), format!("{field}[{i}]"))
            } else {
                (Some(rest), at.clone())
            };
            match target {
                None => problems.push(Problem::new(&at, format!("redirection `{op}` has no target path"))),
                Some(t) => {
                    if let Some(run_dir) = run_dir
                        && !inside(run_dir, t)
                    {
                        problems.push(Problem::new(target_at, format!("redirection target {t:?} is outside the run dir {}", run_dir.display())));
                    }
                }
            }
        }
        i += 1;
    }
    problems
}

/// The `{name}` placeholders in one argument, or why the braces do not parse.
pub fn placeholder_names(arg: &str) -> Result<Vec<String>, String> {
    let mut names = Vec::new();
    let mut rest = arg;
    while let Some(open) = rest.find(['{', '}']) {
        if rest.as_bytes()[open] == b'}' {
            return Err(format!("unmatched `}}` in {arg:?}"));
        }
        let after = &rest[open + 1..];
        let close = after.find('}').ok_or_else(|| format!("unclosed `{{` in {arg:?}"))?;
        let name = &after[..close];
        if name.is_empty() || !name.bytes().all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_') {
            return Err(format!("placeholder {{{name}}} in {arg:?} is not a lowercase name"));
        }
        names.push(name.to_string());
        rest = &after[close + 1..];
    }
    Ok(names)
}

/// Replaces each `{name}` with its value; the result is still one argv element (never split).
pub fn render(arg: &str, values: &[(&str, &str)]) -> Result<String, String> {
    let mut out = arg.to_string();
    for name in placeholder_names(arg)? {
        let value = values.iter().find(|(n, _)| *n == name).map(|(_, v)| *v).ok_or_else(|| format!("no value for placeholder {{{name}}}"))?;
        out = out.replacen(&format!("{{{name}}}"), value, 1);
    }
    Ok(out)
}

fn redirection(arg: &str) -> Option<(&'static str, &str)> {
    REDIRECTIONS.iter().find_map(|op| arg.strip_prefix(op).map(|rest| (*op, rest)))
}

/// Whether a redirection target stays inside the run dir. Placeholders stand for paths the host
/// chooses inside the run dir, so they are substituted by a representative path first.
fn inside(run_dir: &Path, target: &str) -> bool {
    let representative = run_dir.join("eval");
    let target = target.replace("{eval_dir}", &representative.to_string_lossy()).replace("{checkpoint}", &representative.to_string_lossy());
    let path = Path::new(&target);
    let full = if path.is_absolute() { path.to_path_buf() } else { run_dir.join(path) };
    normalize(&full).starts_with(normalize(run_dir))
}

/// Folds `.` and `..` lexically (no filesystem access, so it works for paths not yet created).
pub fn normalize(path: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in path.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                if !out.pop() {
                    out.push("..");
                }
            }
            other => out.push(other.as_os_str()),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn argv(a: &[&str]) -> Vec<String> {
        a.iter().map(|s| s.to_string()).collect()
    }
    fn allowed() -> Vec<String> {
        argv(&["python"])
    }
    const PH: &[&str] = &["checkpoint", "eval_dir"];

    #[test]
    fn clean_command_passes() {
        let cmd = argv(&["python", "-m", "eval", "--ckpt", "{checkpoint}", "--out", "{eval_dir}/episodes.jsonl"]);
        assert!(check("evaluator.command", &cmd, PH, &allowed(), Some(Path::new("/runs/a"))).is_empty());
    }

    #[test]
    fn every_metacharacter_is_named_at_its_index() {
        for (i, bad) in ["a;b", "`id`", "$(id)", "a&b", "a|b"].iter().enumerate() {
            let cmd = argv(&["python", bad]);
            let p = check("evaluator.command", &cmd, PH, &allowed(), None);
            assert_eq!(p.len(), 1, "case {i}: {p:?}");
            assert_eq!(p[0].field, "evaluator.command[1]");
            assert!(p[0].message.contains("shell metacharacter"), "{}", p[0].message);
        }
    }

    #[test]
    fn executable_must_be_allowed() {
        let p = check("evaluator.command", &argv(&["bash", "-c", "x"]), PH, &allowed(), None);
        assert_eq!(p, vec![Problem::new("evaluator.command[0]", "executable `bash` is not in allowed_executables (python)")]);
    }

    #[test]
    fn unknown_placeholders_are_named() {
        let p = check("c", &argv(&["python", "{checkpoint}", "--x={steps}"]), PH, &allowed(), None);
        assert_eq!(p.len(), 1);
        assert_eq!(p[0].field, "c[2]");
        assert_eq!(p[0].message, "unknown placeholder {steps}; allowed: {checkpoint}, {eval_dir}");
        assert!(placeholder_names("{a").unwrap_err().contains("unclosed"));
        assert!(placeholder_names("a}").unwrap_err().contains("unmatched"));
        assert!(placeholder_names("{A}").unwrap_err().contains("lowercase"));
    }

    #[test]
    fn redirections_must_stay_in_the_run_dir() {
        let run = Some(Path::new("/runs/a"));
        assert!(check("c", &argv(&["python", "x", ">", "{eval_dir}/log.txt"]), PH, &allowed(), run).is_empty());
        assert!(check("c", &argv(&["python", "x", "2>logs/err.txt"]), PH, &allowed(), run).is_empty());
        let p = check("c", &argv(&["python", "x", ">", "/etc/passwd"]), PH, &allowed(), run);
        assert_eq!(p.len(), 1);
        assert_eq!(p[0].field, "c[3]");
        let p = check("c", &argv(&["python", "x", ">>../../escape"]), PH, &allowed(), run);
        assert_eq!(p[0].field, "c[2]");
        assert!(p[0].message.contains("outside the run dir"));
        let p = check("c", &argv(&["python", "x", ">"]), PH, &allowed(), run);
        assert!(p[0].message.contains("no target"));
    }

    #[test]
    fn render_keeps_one_element_and_literal_values() {
        let v = render("--out={eval_dir}", &[("eval_dir", "/r/e v;$(x)")]).unwrap();
        assert_eq!(v, "--out=/r/e v;$(x)");
        assert!(render("{checkpoint}", &[]).unwrap_err().contains("no value"));
    }

    #[test]
    fn normalize_folds_dots() {
        assert_eq!(normalize(Path::new("/a/./b/../c")), PathBuf::from("/a/c"));
    }
}
