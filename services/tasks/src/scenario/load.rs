//! Reading a scenario file: its size limit, TOML errors with the line and a "did you mean"
//! for unknown keys, the range checks of [`super::validate`] with the line of the key, and
//! where a bare name like `circle` is looked up.

use super::validate::{name_from_stem, path_string, Seg};
use super::{Scenario, ScenarioError};
use crate::limits::MAX_SCENARIO_BYTES;
use std::path::{Path, PathBuf};

impl Scenario {
    /// Loads and validates a scenario file.
    pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
        use std::io::Read as _;
        let file = path.display().to_string();
        let read = |error| ScenarioError::Read {
            file: file.clone(),
            error,
        };
        let mut bytes = Vec::new();
        std::fs::File::open(path)
            .map_err(read)?
            .take(MAX_SCENARIO_BYTES + 1)
            .read_to_end(&mut bytes)
            .map_err(read)?;
        if bytes.len() as u64 > MAX_SCENARIO_BYTES {
            return Err(ScenarioError::TooLarge {
                file,
                max: MAX_SCENARIO_BYTES,
            });
        }
        let text = String::from_utf8(bytes).map_err(|e| ScenarioError::Invalid {
            file: file.clone(),
            line: line_of_bytes(e.as_bytes(), e.utf8_error().valid_up_to()),
            key: String::new(),
            message: "the file is not UTF-8 text".into(),
        })?;
        let stem = path
            .file_stem()
            .map(|s| name_from_stem(&s.to_string_lossy()))
            .unwrap_or_default();
        Self::parse(&text, &file, &stem)
    }

    /// Parses and validates scenario text; `file` names it in errors, `default_name` is used
    /// when the file has no `name`.
    pub fn parse(text: &str, file: &str, default_name: &str) -> Result<Scenario, ScenarioError> {
        let mut scenario: Scenario = toml::from_str(text).map_err(|e| {
            let start = e.span().map_or(0, |s| s.start);
            let mut line = line_of(text, start);
            let message = e.message().trim();
            // a key unknown to a table with flattened gains is reported at the table, without
            // the keys it knows: find its own line, and suggest from that table's keys
            // (a misspelt gain is even reported as the right one missing)
            let flattened = unknown_key(message)
                .filter(|_| !message.contains("expected"))
                .map(|k| (k.to_string(), message.to_string()))
                .or_else(|| {
                    // only a gain of a flattened table is reported missing for a stray key
                    // beside it; a missing `dt` or `[reference]` is missing
                    missing_key(message)
                        .is_some_and(|m| FLATTENED_TABLE_KEYS.contains(&m))
                        .then(|| stray_key(text, start).map(|(k, _)| (k, message.to_string())))?
                });
            let message = match missing_key(message) {
                Some(m) if flattened.is_none() => {
                    if TOP_LEVEL_REQUIRED.contains(&m) {
                        // the whole document lacks it: no line of it is at fault
                        line = 1;
                    }
                    missing(m)
                }
                _ => message.to_string(),
            };
            let message = message.as_str();
            let message = match flattened {
                Some((bad, message)) => {
                    line = key_line(text, start, &bad).unwrap_or(line);
                    suggest(&bad, FLATTENED_TABLE_KEYS.iter().copied(), &message)
                }
                None => with_suggestion(message),
            };
            ScenarioError::Invalid {
                file: file.to_string(),
                line,
                key: String::new(),
                message,
            }
        })?;
        if scenario.name.is_empty() {
            scenario.name = default_name.to_string();
        }
        let problems = scenario.problems();
        if let Some(p) = problems.into_iter().next() {
            let (line, present) = locate(text, &p.path);
            let key = path_string(&p.path);
            let message = match present {
                true => p.message,
                // the value at fault is a default: say so, rather than point at another line
                false => format!("{} (`{key}` is not in the file: its default)", p.message),
            };
            return Err(ScenarioError::Invalid {
                file: file.to_string(),
                line,
                key,
                message,
            });
        }
        Ok(scenario)
    }
}

/// Where `path` is in the document: the line of its deepest part present (1 if none is), and
/// whether all of it is (a key the file leaves out has its default).
fn locate(text: &str, path: &[Seg]) -> (usize, bool) {
    let Ok(doc) = toml_edit::Document::parse(text) else {
        return (1, false);
    };
    let mut item = doc.as_item();
    let mut line = 1;
    for seg in path {
        let next = match seg {
            Seg::Key(key) => item.get(*key),
            Seg::Index(i) => item.get(*i),
        };
        let Some(next) = next else {
            return (line, false);
        };
        item = next;
        if let Some(span) = item.span() {
            line = line_of(text, span.start);
        } else if let Some(span) = item.as_table().and_then(|t| t.span()) {
            line = line_of(text, span.start);
        }
    }
    (line, true)
}

/// 1-based line of a byte offset in bytes that may not be UTF-8.
fn line_of_bytes(bytes: &[u8], offset: usize) -> usize {
    bytes[..offset.min(bytes.len())]
        .iter()
        .filter(|b| **b == b'\n')
        .count()
        + 1
}

/// 1-based line of a byte offset.
fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}
/// Adds "did you mean" to serde's "unknown field `x`, expected one of `a`, `b`" messages.
fn with_suggestion(message: &str) -> String {
    let message = message.trim();
    let Some(bad) = unknown_key(message) else {
        return message.to_string();
    };
    let expected = message
        .split_once("expected")
        .map_or("", |(_, e)| e)
        .split('`')
        .skip(1)
        .step_by(2);
    suggest(bad, expected, message)
}

/// The key of serde's "missing field `x`" message.
fn missing_key(message: &str) -> Option<&str> {
    message
        .strip_prefix("missing field `")
        .and_then(|rest| rest.split_once('`'))
        .map(|(key, _)| key)
}

/// The keys and tables every scenario has at its top level.
const TOP_LEVEL_REQUIRED: &[&str] = &["dt", "duration", "reference", "leader", "followers"];

/// What a missing required key or table is, and what to write.
fn missing(key: &str) -> String {
    let what = match key {
        "dt" => "`dt = 0.01` (the tick, s)",
        "duration" => "`duration = 60.0` (the run's length, s)",
        "reference" => "a `[reference]` table (kind = \"circle\", \"eight\" or \"waypoints\")",
        "leader" => "a `[leader]` table (its gains k kp kd ki kr)",
        "followers" => "at least one `[[followers]]` table (l phi k kp kd ki kr)",
        _ => "",
    };
    match what {
        "" => format!("missing key `{key}`"),
        what => format!("missing key `{key}`: a scenario needs {what} (see configs/*.toml)"),
    }
}

/// The key of serde's "unknown field `x`" message.
fn unknown_key(message: &str) -> Option<&str> {
    message
        .strip_prefix("unknown field `")
        .and_then(|rest| rest.split_once('`'))
        .map(|(bad, _)| bad)
}

/// `message` with the candidate nearest to `bad`, if one is near enough.
fn suggest<'a>(bad: &str, candidates: impl Iterator<Item = &'a str>, message: &str) -> String {
    let best = candidates
        .map(|cand| (strsim::jaro_winkler(bad, cand), cand))
        .max_by(|a, b| a.0.total_cmp(&b.0));
    match best {
        Some((score, cand)) if score > 0.8 => {
            format!("unknown key '{bad}' (did you mean '{cand}'?); {message}")
        }
        _ => format!("unknown key '{bad}'; {message}"),
    }
}

/// The keys of the tables whose CTC gains are flattened into them (`[leader]`,
/// `[[followers]]`): serde reports an unknown key there without the keys it knows.
const FLATTENED_TABLE_KEYS: &[&str] = &[
    "k",
    "kp",
    "kd",
    "ki",
    "kr",
    "dob",
    "observer_gain",
    "initial_error",
    "l",
    "phi",
    "planner",
    "side",
    "virtual_initial_error",
];

/// The first key of the table at `table_start` that no flattened table knows.
fn stray_key(text: &str, table_start: usize) -> Option<(String, usize)> {
    let first = line_of(text, table_start);
    text.lines()
        .enumerate()
        .skip(first)
        .take_while(|(_, l)| !l.trim_start().starts_with('['))
        .find_map(|(i, l)| {
            let key = l.split_once('=')?.0.trim();
            (!key.is_empty() && !key.starts_with('#') && !FLATTENED_TABLE_KEYS.contains(&key))
                .then(|| (key.to_string(), i + 1))
        })
}

/// The line of key `key` in the table that starts at byte `table_start`.
fn key_line(text: &str, table_start: usize, key: &str) -> Option<usize> {
    let first = line_of(text, table_start);
    text.lines()
        .enumerate()
        .skip(first - 1)
        .take_while(|(i, l)| *i + 1 == first || !l.trim_start().starts_with('['))
        .find(|(_, l)| {
            l.trim_start()
                .strip_prefix(key)
                .is_some_and(|rest| rest.trim_start().starts_with('='))
        })
        .map(|(i, _)| i + 1)
}
/// Resolves a scenario argument: an existing file, or a name looked up as `<name>.toml` in
/// `$FORMATION_CONFIGS`, `./configs` and the `configs/` of the source tree this was built from.
pub fn resolve(arg: &str) -> Result<PathBuf, ScenarioError> {
    let as_path = Path::new(arg);
    if as_path.is_file() {
        return Ok(as_path.to_path_buf());
    }
    if let Ok(meta) = std::fs::metadata(as_path) {
        // a folder, a FIFO (reading it would wait for a writer), a device such as /dev/null
        let what = if meta.is_dir() {
            "a folder"
        } else {
            "not a regular file"
        };
        return Err(ScenarioError::Read {
            file: arg.to_string(),
            error: std::io::Error::other(format!("it is {what}: give a scenario's TOML file")),
        });
    }
    let dirs = config_dirs();
    let file = format!("{}.toml", arg.trim_end_matches(".toml"));
    for dir in &dirs {
        let candidate = dir.join(&file);
        if candidate.is_file() {
            return Ok(candidate);
        }
    }
    let mut known: Vec<String> = dirs
        .iter()
        .filter_map(|d| std::fs::read_dir(d).ok())
        .flatten()
        .filter_map(|e| {
            let p = e.ok()?.path();
            if p.extension()? != "toml" {
                return None;
            }
            Some(p.file_stem()?.to_string_lossy().into_owned())
        })
        .collect();
    known.sort();
    known.dedup();
    Err(ScenarioError::UnknownName {
        name: arg.to_string(),
        tried: dirs
            .iter()
            .map(|d| d.join(&file).display().to_string())
            .collect::<Vec<_>>()
            .join(" or "),
        known: if known.is_empty() {
            "none found".into()
        } else {
            known.join(", ")
        },
    })
}

/// Folders searched for scenario names.
pub fn config_dirs() -> Vec<PathBuf> {
    let mut dirs = Vec::new();
    if let Some(d) = std::env::var_os("FORMATION_CONFIGS") {
        dirs.push(PathBuf::from(d));
    }
    dirs.push(PathBuf::from("configs"));
    dirs.push(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs"));
    dirs
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_flattened_tables_keys_are_those_of_their_specs() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/obstacles.toml");
        let s = Scenario::load(&path).unwrap();
        let mut f = s.followers[0];
        f.side = Some(formation_maths::avoid::Side::Left);
        let keys =
            |v: toml::Value| -> Vec<String> { v.as_table().unwrap().keys().cloned().collect() };
        let mut all = keys(toml::Value::try_from(s.leader).unwrap());
        all.extend(keys(toml::Value::try_from(f).unwrap()));
        all.sort();
        all.dedup();
        let mut listed: Vec<String> = FLATTENED_TABLE_KEYS.iter().map(|k| k.to_string()).collect();
        listed.sort();
        assert_eq!(all, listed);
    }
}
