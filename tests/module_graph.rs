//! No import circles between the crate's top-level modules: every `crate::X` a module names
//! (outside its tests) is an edge, and the graph must be acyclic. A circle means a shared
//! piece sits in one side's room instead of a room of its own (docs/architecture.md).
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Top-level module of a source file: `src/sim/world.rs` -> `sim`, `src/band.rs` -> `band`.
fn module_of(rel: &Path) -> String {
    let first = rel
        .components()
        .next()
        .unwrap()
        .as_os_str()
        .to_string_lossy();
    first.trim_end_matches(".rs").to_string()
}

/// The text of a file before its `#[cfg(test)]` module: tests may reach anywhere.
fn code_part(text: &str) -> &str {
    text.find("#[cfg(test)]\nmod tests")
        .map_or(text, |i| &text[..i])
}

/// Every `crate::name` in `text`, with `crate::{a, b}` groups opened.
fn crate_refs(text: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut rest = text;
    while let Some(i) = rest.find("crate::") {
        rest = &rest[i + "crate::".len()..];
        if let Some(group) = rest.strip_prefix('{') {
            let end = group.find('}').unwrap_or(group.len());
            for item in group[..end].split(',') {
                let name: String = item
                    .trim()
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_')
                    .collect();
                if !name.is_empty() {
                    out.insert(name);
                }
            }
        } else {
            let name: String = rest
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_')
                .collect();
            if !name.is_empty() {
                out.insert(name);
            }
        }
    }
    out
}

fn graph(src: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut stack = vec![src.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
                continue;
            }
            if p.extension().is_none_or(|x| x != "rs") {
                continue;
            }
            let rel = p.strip_prefix(src).unwrap();
            let m = module_of(rel);
            if m == "lib" || m == "main" {
                continue;
            }
            let text = std::fs::read_to_string(&p).unwrap();
            let refs = crate_refs(code_part(&text));
            let entry = g.entry(m.clone()).or_default();
            entry.extend(refs.into_iter().filter(|r| *r != m));
        }
    }
    // Only edges to modules that exist (`crate::X` might name an item re-exported at the root).
    let names: BTreeSet<String> = g.keys().cloned().collect();
    for deps in g.values_mut() {
        deps.retain(|d| names.contains(d));
    }
    g
}

/// A cycle, if there is one, as the list of modules around it.
fn find_cycle(g: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    // 0 unvisited, 1 on the stack, 2 done.
    fn visit(
        n: &str,
        g: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        path: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        state.insert(n.to_string(), 1);
        path.push(n.to_string());
        for d in g.get(n).into_iter().flatten() {
            match state.get(d.as_str()).copied().unwrap_or(0) {
                1 => {
                    let start = path.iter().position(|p| p == d).unwrap();
                    let mut c = path[start..].to_vec();
                    c.push(d.clone());
                    return Some(c);
                }
                0 => {
                    if let Some(c) = visit(d, g, state, path) {
                        return Some(c);
                    }
                }
                _ => {}
            }
        }
        path.pop();
        state.insert(n.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for n in g.keys() {
        if state.get(n.as_str()).copied().unwrap_or(0) == 0 {
            if let Some(c) = visit(n, g, &mut state, &mut Vec::new()) {
                return Some(c);
            }
        }
    }
    None
}

#[test]
fn the_detector_finds_a_circle_and_reads_groups() {
    let refs = crate_refs("use crate::{band::Band, config};\nlet x = crate::sim::World::new();");
    assert_eq!(
        refs.into_iter().collect::<Vec<_>>(),
        ["band", "config", "sim"]
    );
    let mut g = BTreeMap::new();
    g.insert("a".to_string(), BTreeSet::from(["b".to_string()]));
    g.insert("b".to_string(), BTreeSet::from(["c".to_string()]));
    g.insert("c".to_string(), BTreeSet::from(["a".to_string()]));
    assert_eq!(find_cycle(&g).unwrap(), ["a", "b", "c", "a"]);
    g.get_mut("c").unwrap().clear();
    assert_eq!(find_cycle(&g), None);
}

#[test]
fn no_import_circle_between_modules() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let g = graph(&src);
    assert!(g.len() > 15, "read only {} modules", g.len());
    assert!(
        g["daemon"].contains("supervisor"),
        "the graph misses edges: {g:?}"
    );
    if let Some(c) = find_cycle(&g) {
        panic!("import circle: {}", c.join(" -> "));
    }
}

/// `cargo test --test module_graph -- --nocapture print_the_layers` prints who uses whom,
/// lowest layer first (what docs/architecture.md shows).
#[test]
fn print_the_layers() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let g = graph(&src);
    let mut layer: BTreeMap<String, usize> = BTreeMap::new();
    while layer.len() < g.len() {
        let before = layer.len();
        for (m, deps) in &g {
            if !layer.contains_key(m) && deps.iter().all(|d| layer.contains_key(d)) {
                let l = deps.iter().map(|d| layer[d] + 1).max().unwrap_or(0);
                layer.insert(m.clone(), l);
            }
        }
        assert!(layer.len() > before, "a circle: no layering");
    }
    let mut by_layer: BTreeMap<usize, Vec<&String>> = BTreeMap::new();
    for (m, l) in &layer {
        by_layer.entry(*l).or_default().push(m);
    }
    for (l, ms) in by_layer {
        let line: Vec<String> = ms
            .iter()
            .map(|m| {
                format!(
                    "{m} ({})",
                    g[*m].iter().cloned().collect::<Vec<_>>().join(", ")
                )
            })
            .collect();
        println!("layer {l}: {}", line.join("; "));
    }
}
