//! The crate's module graph has no import cycle across its top-level modules (issue 15):
//! every `crate::...` and `super::...` path in `src/` (outside comments and `#[cfg(test)]`
//! code) is an edge from the module whose file holds it to the longest module path it
//! names, and every module depends on the children it declares (a path into `a` may reach
//! an item of any `a::*` through a re-export); a strongly connected component of that graph that spans two or more top-level
//! modules (config, physics, state, scene, cpu, gpu, engine, run, ...) is a cycle and fails
//! the test with the edges that make it. Cycles inside one top-level module (a `mod.rs`
//! and its children using each other's items) are that module's own business.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Module path of a source file: src/a/b.rs -> a::b, src/a/mod.rs -> a, src/lib.rs -> "".
fn module_of(rel: &Path) -> String {
    let mut parts: Vec<String> = rel
        .iter()
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    let last = parts.pop().unwrap_or_default();
    let stem = last.trim_end_matches(".rs");
    if stem != "mod" && stem != "lib" && stem != "main" {
        parts.push(stem.to_string());
    }
    parts.join("::")
}

fn rust_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for e in std::fs::read_dir(dir).expect("src readable") {
        let p = e.expect("entry").path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The code of a file without comment lines and without its `#[cfg(test)]` tail.
fn code(text: &str) -> String {
    let text = text.split("#[cfg(test)]").next().unwrap_or("");
    text.lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// Paths `prefix::a::b...` in `code` (identifier segments only).
fn paths_after<'a>(code: &'a str, prefix: &'a str) -> impl Iterator<Item = Vec<String>> + 'a {
    code.match_indices(prefix).filter_map(move |(i, _)| {
        if i > 0 {
            let c = code.as_bytes()[i - 1];
            if c.is_ascii_alphanumeric() || c == b'_' {
                return None;
            }
        }
        let rest = &code[i + prefix.len()..];
        let mut segs = Vec::new();
        for seg in rest.split("::") {
            let id: String = seg
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            if id.is_empty() {
                break;
            }
            let whole = id.len() == seg.len();
            segs.push(id);
            if !whole {
                break;
            }
        }
        Some(segs)
    })
}

fn top(m: &str) -> &str {
    m.split("::").next().unwrap_or("")
}

/// The crate's modules and the edges between them (see the file's doc).
fn module_graph() -> (BTreeSet<String>, BTreeMap<String, BTreeSet<String>>) {
    let src = Path::new("src");
    let mut files = Vec::new();
    rust_files(src, &mut files);
    let modules: BTreeSet<String> = files
        .iter()
        .map(|f| module_of(f.strip_prefix(src).unwrap()))
        .collect();
    assert!(
        modules.contains("config") && modules.contains("gpu::dem"),
        "{modules:?}"
    );
    let resolve = |segs: &[String]| -> Option<String> {
        (1..=segs.len())
            .rev()
            .map(|k| segs[..k].join("::"))
            .find(|m| modules.contains(m))
    };
    let mut edges: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    // A module depends on the children it declares (`mod x;`, and re-exports through
    // them): a path into `a` may reach any of `a::*`.
    for m in &modules {
        if let Some((parent, _)) = m.rsplit_once("::") {
            edges
                .entry(parent.to_string())
                .or_default()
                .insert(m.clone());
        }
    }
    for f in &files {
        let m = module_of(f.strip_prefix(src).unwrap());
        if m.is_empty() {
            continue; // lib.rs / main.rs: the root declares and uses everything
        }
        let text = code(&std::fs::read_to_string(f).unwrap());
        let parent: Vec<String> = m.split("::").map(String::from).collect();
        let parent = &parent[..parent.len() - 1];
        let mut targets: Vec<Option<String>> =
            paths_after(&text, "crate::").map(|s| resolve(&s)).collect();
        for s in paths_after(&text, "super::") {
            let full: Vec<String> = parent.iter().cloned().chain(s).collect();
            targets.push(resolve(&full).or_else(|| Some(parent.join("::"))));
        }
        for t in targets.into_iter().flatten() {
            if !t.is_empty() && t != m {
                edges.entry(m.clone()).or_default().insert(t);
            }
        }
    }
    (modules, edges)
}

/// The strongly connected components of a graph (Tarjan).
fn components(
    modules: &BTreeSet<String>,
    edges: &BTreeMap<String, BTreeSet<String>>,
) -> Vec<Vec<String>> {
    // Tarjan's strongly connected components.
    struct T<'a> {
        edges: &'a BTreeMap<String, BTreeSet<String>>,
        index: BTreeMap<String, usize>,
        low: BTreeMap<String, usize>,
        stack: Vec<String>,
        on: BTreeSet<String>,
        next: usize,
        sccs: Vec<Vec<String>>,
    }
    fn visit(t: &mut T, v: &str) {
        t.index.insert(v.into(), t.next);
        t.low.insert(v.into(), t.next);
        t.next += 1;
        t.stack.push(v.into());
        t.on.insert(v.into());
        let ws: Vec<String> = t.edges.get(v).into_iter().flatten().cloned().collect();
        for w in ws {
            if !t.index.contains_key(&w) {
                visit(t, &w);
                let lw = t.low[&w];
                let lv = t.low.get_mut(v).unwrap();
                *lv = (*lv).min(lw);
            } else if t.on.contains(&w) {
                let iw = t.index[&w];
                let lv = t.low.get_mut(v).unwrap();
                *lv = (*lv).min(iw);
            }
        }
        if t.low[v] == t.index[v] {
            let mut comp = Vec::new();
            loop {
                let w = t.stack.pop().unwrap();
                t.on.remove(&w);
                let done = w == v;
                comp.push(w);
                if done {
                    break;
                }
            }
            t.sccs.push(comp);
        }
    }
    let mut t = T {
        edges,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on: BTreeSet::new(),
        next: 0,
        sccs: Vec::new(),
    };
    for m in modules {
        if !t.index.contains_key(m) {
            visit(&mut t, m);
        }
    }
    t.sccs
}

#[test]
fn no_import_cycle_crosses_top_level_modules() {
    let (modules, edges) = module_graph();
    let sccs = components(&modules, &edges);
    let edge_count: usize = edges.values().map(BTreeSet::len).sum();
    assert!(
        edge_count > 50,
        "too few edges found ({edge_count}): the scan is broken"
    );
    let mut cycles = Vec::new();
    for comp in &sccs {
        let tops: BTreeSet<&str> = comp.iter().map(|m| top(m)).collect();
        if tops.len() > 1 {
            let set: BTreeSet<&String> = comp.iter().collect();
            let inside: Vec<String> = comp
                .iter()
                .flat_map(|a| {
                    edges[a]
                        .iter()
                        .filter(|b| set.contains(b) && top(a) != top(b))
                        .map(move |b| format!("{a} -> {b}"))
                })
                .collect();
            cycles.push(format!("{tops:?}: {}", inside.join(", ")));
        }
    }
    assert!(cycles.is_empty(), "import cycles:\n{}", cycles.join("\n"));
}

/// Sibling modules inside a top-level module do not import each other both ways (issue
/// 38: `calibrate::runner` and `calibrate::slurm` did; `doe::saved_model` and
/// `doe::optimize` did too): an edge a -> b between two modules of which neither contains
/// the other is an edge between the children of their closest common module on the way
/// to each, and a cycle of those children is a cycle between siblings. A parent and its
/// children may use each other's items (a `mod.rs` and its parts). Top-level modules are
/// the other test's (file by file: `config::validate` reads `physics::time_scales` while
/// `physics::contact` reads `config`'s types, which is no cycle of files).
#[test]
fn no_import_cycle_between_sibling_modules() {
    let (modules, edges) = module_graph();
    let path = |m: &str| -> Vec<String> { m.split("::").map(String::from).collect() };
    let mut siblings: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut nodes = BTreeSet::new();
    for (a, bs) in &edges {
        for b in bs {
            let (pa, pb) = (path(a), path(b));
            let common = pa.iter().zip(&pb).take_while(|(x, y)| x == y).count();
            if common >= 1 && common < pa.len() && common < pb.len() {
                let ca = pa[..=common].join("::");
                let cb = pb[..=common].join("::");
                siblings.entry(ca.clone()).or_default().insert(cb.clone());
                nodes.insert(ca);
                nodes.insert(cb);
            }
        }
    }
    assert!(
        siblings
            .get("calibrate::slurm")
            .is_some_and(|s| s.contains("calibrate::runner")),
        "the Slurm executor uses the runner: the scan is broken"
    );
    let _ = modules;
    let cycles: Vec<String> = components(&nodes, &siblings)
        .into_iter()
        .filter(|c| c.len() > 1)
        .map(|c| {
            let set: BTreeSet<&String> = c.iter().collect();
            c.iter()
                .flat_map(|a| {
                    siblings[a]
                        .iter()
                        .filter(|b| set.contains(b))
                        .map(move |b| format!("{a} -> {b}"))
                })
                .collect::<Vec<_>>()
                .join(", ")
        })
        .collect();
    assert!(
        cycles.is_empty(),
        "import cycles between sibling modules:\n{}",
        cycles.join("\n")
    );
}
