//! The guide's config reference (`gpudem reference config`): every key of a scene file,
//! from the code that reads and checks configs, so that it cannot drift from it; and the
//! schema walk that the result-file reference (`crate::reference`) shares.
//!
//! - Keys, types, defaults and meanings come from the config types themselves: their
//!   JSON schema (schemars, from the same serde attributes that parse the TOML: names,
//!   `default`s, optional fields, tagged enums) and their doc comments (units included).
//! - Rules come from the validator ([`super::validate`]): each number and flag of every
//!   shipped scene is set in turn to values that probe its limits (0, negative, small,
//!   large, multiples of its own value), the scene is validated, and each rule the
//!   validator states for that key is listed as it states it. A rule that ties a key to
//!   another (a minimum below a mean, a clearance below a radius) is stated with the other
//!   value of the shipped scene it was found on.

use super::SceneFile;
use serde_json::{Map, Value};
use std::collections::{BTreeMap, BTreeSet};

/// The shipped scenes whose keys are probed for rules (name, TOML).
const SCENES: [(&str, &str); 6] = [
    (
        "ginseng_repose.toml",
        include_str!("../../configs/ginseng_repose.toml"),
    ),
    (
        "ginseng_repose_quick.toml",
        include_str!("../../configs/ginseng_repose_quick.toml"),
    ),
    (
        "ginseng_repose_tall.toml",
        include_str!("../../configs/ginseng_repose_tall.toml"),
    ),
    (
        "ginseng_bulk_density.toml",
        include_str!("../../configs/ginseng_bulk_density.toml"),
    ),
    (
        "seed_meter.toml",
        include_str!("../../configs/seed_meter.toml"),
    ),
    (
        "seed_meter_quick.toml",
        include_str!("../../configs/seed_meter_quick.toml"),
    ),
];

/// One key of the reference.
#[derive(Debug, Clone, PartialEq)]
pub struct KeyDoc {
    /// Dotted path, `[]` for any element of an array, `<name>` for any key of a map.
    pub path: String,
    /// Type as written in TOML (`number`, `integer >= 0`, `table`, `"a" | "b"`...).
    pub kind: String,
    /// Whether the key must be present (in its table).
    pub required: bool,
    /// Its default when absent (JSON form), where the types give one.
    pub default: Option<String>,
    /// The doc comment of the field (or of its type).
    pub meaning: String,
}

/// Every key of [`SceneFile`], alphabetically within each table (the schema's order).
pub fn keys() -> Vec<KeyDoc> {
    keys_of(schemars::schema_for!(SceneFile).to_value())
}

/// Every key of the type whose JSON schema is `root`.
pub fn keys_of(root: Value) -> Vec<KeyDoc> {
    let defs = root
        .get("$defs")
        .and_then(Value::as_object)
        .cloned()
        .unwrap_or_default();
    let mut out = Vec::new();
    walk_object(&root, "", &defs, &mut out);
    out
}

/// The schema `v` points to (`$ref` followed), and whether it admits null (an `Option`).
fn resolve<'a>(v: &'a Value, defs: &'a Map<String, Value>) -> (&'a Value, bool) {
    if let Some(r) = v.get("$ref").and_then(Value::as_str) {
        let name = r.rsplit('/').next().unwrap_or(r);
        if let Some(d) = defs.get(name) {
            return (resolve(d, defs).0, false);
        }
    }
    // An Option: `anyOf: [T, {type: null}]`, or `type: [T, "null"]`.
    if let Some(any) = v.get("anyOf").and_then(Value::as_array) {
        let rest: Vec<&Value> = any
            .iter()
            .filter(|s| s.get("type").and_then(Value::as_str) != Some("null"))
            .collect();
        if rest.len() == 1 && any.len() == 2 {
            return (resolve(rest[0], defs).0, true);
        }
    }
    let nullable = v
        .get("type")
        .and_then(Value::as_array)
        .is_some_and(|t| t.iter().any(|x| x == "null"));
    (v, nullable)
}

/// The doc text of a schema: its description, one paragraph, rustdoc links as code.
fn meaning(v: &Value) -> String {
    let text = v.get("description").and_then(Value::as_str).unwrap_or("");
    text.split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
        .replace("[`", "`")
        .replace("`]", "`")
}

/// The keys of an object schema `obj` at `path` (its properties, its map entries, its
/// tagged variants).
fn walk_object(obj: &Value, path: &str, defs: &Map<String, Value>, out: &mut Vec<KeyDoc>) {
    let join = |k: &str| {
        if path.is_empty() {
            k.to_string()
        } else {
            format!("{path}.{k}")
        }
    };
    let required: BTreeSet<&str> = obj
        .get("required")
        .and_then(Value::as_array)
        .map(|r| r.iter().filter_map(Value::as_str).collect())
        .unwrap_or_default();
    if let Some(props) = obj.get("properties").and_then(Value::as_object) {
        for (k, p) in props {
            key(p, &join(k), required.contains(k.as_str()), defs, out);
        }
    }
    if let Some(extra) = obj.get("additionalProperties").filter(|a| a.is_object()) {
        key(extra, &join("<name>"), false, defs, out);
    }
    // A tagged enum (`kind = "..."`): each variant's keys once; the tag lists every
    // variant's value, and a key that only some variants have says which.
    if let Some(variants) = obj.get("oneOf").and_then(Value::as_array) {
        let variants: Vec<&Value> = variants
            .iter()
            .map(|v| resolve(v, defs).0)
            .filter(|v| v.get("properties").is_some())
            .collect();
        let mut merged: Vec<(KeyDoc, Vec<String>)> = Vec::new();
        for v in &variants {
            let tag = v
                .get("properties")
                .and_then(Value::as_object)
                .and_then(|props| {
                    props.iter().find_map(|(k, p)| {
                        p.get("const")
                            .or_else(|| p.get("enum").and_then(|e| e.get(0)))
                            .map(|c| (k.clone(), c.to_string()))
                    })
                });
            let mut mine = Vec::new();
            walk_object(v, path, defs, &mut mine);
            for k in mine {
                let label = tag
                    .as_ref()
                    .map(|(t, c)| format!("{t} = {c}"))
                    .unwrap_or_default();
                match merged.iter_mut().find(|(m, _)| m.path == k.path) {
                    Some((m, labels)) => {
                        if m.kind != k.kind && !m.kind.split(" | ").any(|x| x == k.kind) {
                            m.kind = format!("{} | {}", m.kind, k.kind);
                        }
                        labels.push(label);
                    }
                    None => merged.push((k, vec![label])),
                }
            }
        }
        for (mut k, labels) in merged {
            let is_tag = labels.iter().all(|l| {
                l.split(" = ")
                    .next()
                    .is_some_and(|t| k.path.ends_with(&format!(".{t}")))
            });
            if labels.len() < variants.len() && !is_tag {
                k.meaning = format!("Only with {}: {}", labels.join(" or "), k.meaning);
            }
            if is_tag && k.meaning.is_empty() {
                k.meaning =
                    "Which kind of table this is; the keys below say which kind each belongs to."
                        .to_string();
            }
            if !out.iter().any(|o| o.path == k.path) {
                out.push(k);
            }
        }
    }
}

/// One key `p` at `path`, then the keys below it.
fn key(p: &Value, path: &str, required: bool, defs: &Map<String, Value>, out: &mut Vec<KeyDoc>) {
    let (t, nullable) = resolve(p, defs);
    let mut doc = meaning(p);
    if doc.is_empty() {
        doc = meaning(t);
    }
    if doc.is_empty() && path.ends_with("<name>") {
        doc = "One entry of the table above, under the key that names it.".to_string();
    }
    let default = p
        .get("default")
        .filter(|d| !d.is_null())
        .map(|d| d.to_string());
    let is_table = t.get("properties").is_some()
        || t.get("additionalProperties").is_some_and(Value::is_object)
        || t.get("oneOf").and_then(Value::as_array).is_some_and(|v| {
            v.iter()
                .any(|x| resolve(x, defs).0.get("properties").is_some())
        });
    let item = t.get("items").map(|i| resolve(i, defs).0);
    let table_items = item.is_some_and(|i| i.get("properties").is_some());
    if out.iter().any(|k| k.path == path) {
        return;
    }
    out.push(KeyDoc {
        path: path.to_string(),
        kind: kind(t, defs),
        required: required && !nullable,
        default,
        meaning: doc,
    });
    if is_table {
        walk_object(t, path, defs, out);
    } else if table_items && let Some(i) = item {
        walk_object(i, &format!("{path}[]"), defs, out);
    }
}

/// A schema's type as a TOML writer sees it.
fn kind(t: &Value, defs: &Map<String, Value>) -> String {
    if let Some(c) = t.get("const") {
        return c.to_string();
    }
    if let Some(e) = t.get("enum").and_then(Value::as_array) {
        return e
            .iter()
            .map(Value::to_string)
            .collect::<Vec<_>>()
            .join(" | ");
    }
    if let Some(one) = t.get("oneOf").and_then(Value::as_array) {
        // Unit variants with docs: each a `const`; a tagged enum: a table.
        let consts: Vec<String> = one
            .iter()
            .filter_map(|v| {
                let v = resolve(v, defs).0;
                v.get("const")
                    .or_else(|| v.get("enum").and_then(|e| e.get(0)))
                    .map(Value::to_string)
            })
            .collect();
        if consts.len() == one.len() {
            return consts.join(" | ");
        }
        let tags: Vec<String> = one
            .iter()
            .filter_map(|v| {
                let props = resolve(v, defs).0.get("properties")?.as_object()?;
                props.iter().find_map(|(k, p)| {
                    p.get("const")
                        .or_else(|| p.get("enum").and_then(|e| e.get(0)))
                        .map(|c| format!("{k} = {c}"))
                })
            })
            .collect();
        return format!("table ({})", tags.join(" | "));
    }
    let ty = match t.get("type") {
        Some(Value::String(s)) => s.clone(),
        Some(Value::Array(a)) => a
            .iter()
            .filter_map(Value::as_str)
            .find(|s| *s != "null")
            .unwrap_or("any")
            .to_string(),
        _ => "any".to_string(),
    };
    match ty.as_str() {
        "object" => "table".to_string(),
        "integer" => match t.get("minimum").and_then(Value::as_f64) {
            Some(m) => format!("integer >= {m}"),
            None => "integer".to_string(),
        },
        "array" => {
            let item = t
                .get("items")
                .map(|i| kind(resolve(i, defs).0, defs))
                .unwrap_or_else(|| "any".to_string());
            let item = if item == "table" {
                "tables".to_string()
            } else {
                item
            };
            match (t.get("minItems"), t.get("maxItems")) {
                (Some(a), Some(b)) if a == b => format!("array of {a} {item}"),
                _ => format!("array of {item}"),
            }
        }
        other => other.to_string(),
    }
}

/// The leaves of a JSON value with their validator-style paths (`a.b[2].c`): each number
/// and flag, an array of numbers element by element (`gravity[2]`).
fn leaves(v: &Value, path: &str, out: &mut Vec<String>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                leaves(x, &p, out);
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                leaves(x, &format!("{path}[{i}]"), out);
            }
        }
        Value::Number(_) | Value::Bool(_) => out.push(path.to_string()),
        _ => {}
    }
}

/// The value at a leaf path of [`leaves`].
fn at<'a>(v: &'a mut Value, path: &str) -> Option<&'a mut Value> {
    let mut cur = v;
    for part in path.split('.') {
        let (name, index) = match part.split_once('[') {
            Some((n, i)) => (n, i.trim_end_matches(']').parse::<usize>().ok()),
            None => (part, None),
        };
        cur = cur.get_mut(name)?;
        if let Some(i) = index {
            cur = cur.get_mut(i)?;
        }
    }
    Some(cur)
}

/// Values that probe a number's rules: around zero, small and large, and multiples of
/// its own value `x` (integers stay integers).
fn probes(x: &Value) -> Vec<Value> {
    if let Some(b) = x.as_bool() {
        return vec![Value::Bool(!b)];
    }
    if x.is_u64() || x.is_i64() {
        let v = x.as_f64().unwrap_or(0.0);
        let mut set: BTreeSet<i64> = [0, 1, 2, 3, 10, 100, 100_000, 100_000_000].into();
        for m in [0.5, 2.0, 10.0, 1000.0] {
            set.insert((v * m).round() as i64);
        }
        return set.into_iter().map(Value::from).collect();
    }
    let v = x.as_f64().unwrap_or(0.0);
    let mut out = vec![
        -1.0, 0.0, 1e-9, 0.25, 0.5, 0.99, 1.0, 1.5, 2.0, 10.0, 1e3, 1e9,
    ];
    out.extend([
        -v,
        v * 0.01,
        v * 0.5,
        v * 0.9,
        v * 1.1,
        v * 2.0,
        v * 10.0,
        v * 100.0,
    ]);
    out.into_iter()
        .filter(|f| f.is_finite())
        .map(|f| serde_json::json!(f))
        .collect()
}

/// The index-free form of a leaf path (`geometry.meshes[2].scale` ->
/// `geometry.meshes[].scale`), and a map entry under its table's `<name>`.
fn generic(path: &str, fixed: &BTreeSet<String>) -> String {
    let mut out = String::new();
    for part in path.split('.') {
        let (name, index) = match part.split_once('[') {
            Some((n, _)) => (n, true),
            None => (part, false),
        };
        let candidate = if out.is_empty() {
            name.to_string()
        } else {
            format!("{out}.{name}")
        };
        let mapped = if fixed.contains(&candidate) || fixed.contains(&format!("{candidate}[]")) {
            candidate
        } else if out.is_empty() {
            name.to_string()
        } else {
            format!("{out}.<name>")
        };
        out = if index { format!("{mapped}[]") } else { mapped };
    }
    out
}

/// A rule's text with its numbers left out: two statements of one rule at different
/// values (`must be > low (0.1)`, `must be > low (0.2)`) have the same form.
fn form(rule: &str) -> String {
    let mut out = String::new();
    let mut in_number = false;
    for ch in rule.chars() {
        let digit = ch.is_ascii_digit() || (in_number && matches!(ch, '.' | 'e' | '-' | '+'));
        if digit {
            if !in_number {
                out.push('#');
            }
        } else {
            out.push(ch);
        }
        in_number = digit;
    }
    out
}

/// The rules the validator states for each key (generic path), found by probing every
/// number and flag of the shipped scenes; each rule once, as first stated (probe values
/// in increasing order, the embedded paper scene first).
pub fn probed_rules() -> BTreeMap<String, Vec<String>> {
    probed_rules_of(&keys())
}

/// [`probed_rules`] with the scene's keys given.
fn probed_rules_of(keys: &[KeyDoc]) -> BTreeMap<String, Vec<String>> {
    let fixed: BTreeSet<String> = keys.iter().map(|k| k.path.clone()).collect();
    let mut rules: BTreeMap<String, Vec<String>> = BTreeMap::new();
    let mut forms: BTreeSet<(String, String)> = BTreeSet::new();
    // The shipped scenes, and the paper's with a wall material of its own (`steel`, a copy
    // of aluminium that no mesh uses, so the scene itself breaks a rule): the map entries'
    // keys are probed there. A rule the unchanged scene already breaks is not the key's.
    let mut scenes: Vec<(String, Value)> = SCENES
        .iter()
        .map(|(name, text)| {
            let scene: SceneFile = toml::from_str(text)
                .unwrap_or_else(|e| panic!("shipped scene {name} parses (tested): {e}"));
            (
                name.to_string(),
                serde_json::to_value(&scene).expect("scene serialises"),
            )
        })
        .collect();
    let mut walled = scenes[0].1.clone();
    let copy = |v: &mut Value, table: &str, from: &str, to: &str| {
        if let Some(t) = v.get_mut(table).and_then(Value::as_object_mut)
            && let Some(x) = t.get(from).cloned()
        {
            t.insert(to.to_string(), x);
        }
    };
    copy(&mut walled, "materials", "aluminium", "steel");
    copy(&mut walled, "interactions", "seed_aluminium", "seed_steel");
    scenes.push(("ginseng_repose.toml with a steel wall".to_string(), walled));
    // The shipped meter with the options it leaves at their defaults given (a chamfered
    // cell, the strike-off's ramp), so that their keys are probed too.
    if let Some((_, meter)) = scenes.iter().find(|(n, _)| n.as_str() == "seed_meter.toml") {
        let mut m = meter.clone();
        if let Some(t) = m.get_mut("meter").and_then(Value::as_object_mut) {
            t.insert("cell_chamfer".into(), serde_json::json!(0.001));
            t.insert("strike_off_rise".into(), serde_json::json!(0.003));
            t.insert("strike_off_angle_deg".into(), serde_json::json!(40.0));
            t.insert("strike_off_clearance".into(), serde_json::json!(0.002));
            t.insert("guard_lead_in_deg".into(), serde_json::json!(10.0));
        }
        scenes.push(("seed_meter.toml with its options".to_string(), m));
    }
    let broken = |v: &Value| -> Vec<super::Violation> {
        match serde_json::from_value::<SceneFile>(v.clone()) {
            Ok(s) => match super::validate::validate(&s) {
                Err(super::ConfigError::Invalid(found)) => found,
                _ => Vec::new(),
            },
            Err(_) => Vec::new(),
        }
    };
    for (_, base) in &scenes {
        let already = broken(base);
        let mut paths = Vec::new();
        leaves(base, "", &mut paths);
        for path in paths {
            // An element of an array of numbers is reported under the array's path.
            let owner = match path.rsplit_once('[') {
                Some((head, tail)) if !tail.contains('.') => head.to_string(),
                _ => path.clone(),
            };
            let mut probe = base.clone();
            let Some(x) = at(&mut probe, &path).map(|v| v.clone()) else {
                continue;
            };
            // Probe values in increasing order, so that a rule is shown at its first value.
            let mut values = probes(&x);
            values.sort_by(|a, b| {
                let f = |v: &Value| v.as_f64().unwrap_or(0.0);
                f(a).total_cmp(&f(b))
            });
            for value in values {
                if let Some(slot) = at(&mut probe, &path) {
                    *slot = value;
                }
                let Ok(s) = serde_json::from_value::<SceneFile>(probe.clone()) else {
                    continue;
                };
                if let Err(super::ConfigError::Invalid(found)) = super::validate::validate(&s) {
                    for v in found
                        .into_iter()
                        .filter(|v| (v.path == path || v.path == owner) && !already.contains(v))
                    {
                        let key = generic(&owner, &fixed);
                        if forms.insert((key.clone(), form(&v.rule))) {
                            rules.entry(key).or_default().push(v.rule);
                        }
                    }
                }
            }
        }
    }
    rules
}

/// The reference page, markdown: one table per top-level section of a scene file.
pub fn config_reference() -> String {
    let keys = keys();
    let rules = probed_rules_of(&keys);
    let cell = |s: &str| s.replace('|', "\\|").replace('\n', " ");
    let mut out = String::from(
        "# Config reference\n\n\
         Every key of a scene file (`configs/*.toml`), generated by `gpudem reference config` \
         from the code that reads and checks configs (`tests/docs.rs` fails when this page and \
         the binary differ): keys, types, defaults and meanings from the config types and \
         their doc comments; rules from the validator, found by setting each number and flag \
         of the shipped scenes to values that probe its limits and listing what the validator \
         says about that key, each rule once, as it says it at the first value that breaks it \
         (its numbers are that value's and the shipped scene's). Beyond the rules listed, \
         every number must be finite and unknown keys are refused; rules on strings and \
         arrays of strings (names, paths, choices) are checked too but not probed here. Keys \
         are listed alphabetically within each table; a default left blank is stated in the \
         meaning.\n\n\
         Units: SI (m, kg, s, Pa, kg/m^3) unless a key ends in `_deg` (degrees) or its meaning \
         says otherwise. `[]`: any element of an array of tables; `<name>`: a key you choose \
         (a wall material's name).\n",
    );
    let mut section = String::new();
    for k in &keys {
        let top = k.path.split(['.', '[']).next().unwrap_or("").to_string();
        if top != section {
            section = top.clone();
            out.push_str(&format!(
                "\n## `{section}`\n\n| key | type | required | default | rules | meaning |\n|---|---|---|---|---|---|\n"
            ));
        }
        let r = rules
            .get(&k.path)
            .map(|list| list.iter().map(|r| cell(r)).collect::<Vec<_>>().join("; "))
            .unwrap_or_default();
        out.push_str(&format!(
            "| `{}` | {} | {} | {} | {} | {} |\n",
            k.path,
            cell(&k.kind),
            if k.required { "yes" } else { "no" },
            k.default
                .as_deref()
                .map(|d| format!("`{}`", cell(d)))
                .unwrap_or_default(),
            r,
            cell(&k.meaning),
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference holds the keys a scene has, with the validator's own rules: a key
    /// from each kind of table (plain, map entry, array of tables, option), and the rule
    /// the validator states for restitution (`Checker::pair`). Seen to fail with the map
    /// entries left out of the walk (no `materials.<name>.density`).
    #[test]
    fn keys_and_rules_come_from_the_types_and_the_validator() {
        let keys = keys();
        let find = |p: &str| {
            keys.iter()
                .find(|k| k.path == p)
                .unwrap_or_else(|| panic!("{p} listed"))
        };
        assert!(find("simulation.time_step_rayleigh_fraction").required);
        assert!(find("materials.<name>.density").meaning.contains("kg/m^3"));
        assert!(!find("simulation.pile_hold_time").required);
        find("geometry.meshes[].scale");
        find("calibration.factors[].low");
        let rules = probed_rules();
        let r = &rules["interactions.seed_seed.restitution"];
        assert!(r.iter().any(|x| x == "must be in (0, 1]"), "{r:?}");
        let r = &rules["materials.seed.poisson_ratio"];
        assert!(r.iter().any(|x| x == "must be in (-1, 0.5)"), "{r:?}");
        // A map entry's keys probed on a scene with a wall material of its own.
        let r = &rules["materials.<name>.density"];
        assert!(r.iter().any(|x| x == "must be > 0"), "{r:?}");
        // One statement per rule: `must be > low (X)` once, whatever the factor's low.
        let high = &rules["calibration.factors[].high"];
        assert_eq!(
            high.iter()
                .filter(|r| r.starts_with("must be > low"))
                .count(),
            1
        );
    }
}
