//! The house stays easy to walk: no module of a crate imports a module that
//! imports it back, and the crates that must never link Zenoh do not.
//!
//! The module graph is read from the sources: every `crate::…` and
//! `super::…` path (in `use` items and in expressions, comments and strings
//! left out) is an edge from the module it is written in to the module it
//! names, a name re-exported by a parent (`pub use child::Name`) counting
//! as its child. An edge is seen at the level where the two modules part
//! (`a::x → b::y` is `a → b`); a parent and its own children are one
//! namespace, so their edges do not count.

use std::{
    collections::{BTreeMap, BTreeSet},
    path::{Path, PathBuf},
};

use rths_tests::root;

/// A crate's modules by path (`""` is the crate root, `a::b` a child of
/// `a`), each with its source, comments and string literals blanked.
fn modules(src: &Path) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    let root_file = ["lib.rs", "main.rs"]
        .into_iter()
        .map(|f| src.join(f))
        .find(|p| p.is_file())
        .unwrap_or_else(|| panic!("no lib.rs or main.rs in {}", src.display()));
    walk(&root_file, src, "", &mut out);
    out
}

fn walk(file: &Path, dir: &Path, path: &str, out: &mut BTreeMap<String, String>) {
    let text = strip(&std::fs::read_to_string(file).expect("source"));
    for child in declared_modules(&text) {
        let (a, b) = (
            dir.join(format!("{child}.rs")),
            dir.join(&child).join("mod.rs"),
        );
        let child_path = if path.is_empty() {
            child.clone()
        } else {
            format!("{path}::{child}")
        };
        if a.is_file() {
            walk(&a, &dir.join(&child), &child_path, out);
        } else if b.is_file() {
            walk(&b, &dir.join(&child), &child_path, out);
        }
    }
    out.insert(path.to_string(), text);
}

/// `mod x;` declarations (inline `mod x { … }` blocks are part of the file).
fn declared_modules(text: &str) -> Vec<String> {
    text.lines()
        .filter_map(|l| {
            let l = l.trim();
            let rest = l
                .strip_prefix("pub mod ")
                .or_else(|| l.strip_prefix("pub(crate) mod "))
                .or_else(|| l.strip_prefix("pub(super) mod "))
                .or_else(|| l.strip_prefix("mod "))?;
            let name = rest.strip_suffix(';')?;
            Some(name.trim().to_string())
        })
        .collect()
}

/// The source with comments and string and char literals blanked out.
fn strip(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = String::with_capacity(s.len());
    let mut i = 0;
    while i < b.len() {
        if b[i..].starts_with(b"//") {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
        } else if b[i..].starts_with(b"/*") {
            let end = s[i + 2..].find("*/").map_or(b.len(), |e| i + 2 + e + 2);
            i = end;
        } else if b[i] == b'r' && (b[i..].starts_with(b"r\"") || b[i..].starts_with(b"r#")) {
            let hashes = b[i + 1..].iter().take_while(|c| **c == b'#').count();
            if b.get(i + 1 + hashes) == Some(&b'"') {
                let close = format!("\"{}", "#".repeat(hashes));
                let from = i + 2 + hashes;
                i = s[from..]
                    .find(&close)
                    .map_or(b.len(), |e| from + e + close.len());
                out.push_str("\"\"");
            } else {
                out.push('r');
                i += 1;
            }
        } else if b[i] == b'"' {
            i += 1;
            while i < b.len() && b[i] != b'"' {
                i += if b[i] == b'\\' { 2 } else { 1 };
            }
            i += 1;
            out.push_str("\"\"");
        } else if b[i] == b'\'' && char_literal_len(&s[i..]).is_some() {
            i += char_literal_len(&s[i..]).unwrap_or(1);
            out.push_str("' '");
        } else {
            let c = s[i..].chars().next().expect("a char");
            out.push(c);
            i += c.len_utf8();
        }
    }
    out
}

/// The length of a char literal at the start of `s` ('x', '→', '\n',
/// '\u{7f}'); `None` for a lifetime ('a).
fn char_literal_len(s: &str) -> Option<usize> {
    let mut chars = s.char_indices().skip(1);
    let (_, c) = chars.next()?;
    if c == '\\' {
        return s.get(3..)?.find('\'').map(|e| 3 + e + 1);
    }
    let (j, close) = chars.next()?;
    (close == '\'').then_some(j + 1)
}

fn ident_at(s: &str) -> (&str, &str) {
    let end = s
        .find(|c: char| !(c.is_alphanumeric() || c == '_'))
        .unwrap_or(s.len());
    (&s[..end], &s[end..])
}

/// The paths after one `crate::` or `super::` (its `{…}` groups
/// expanded), as segment lists.
fn paths_after(s: &str) -> Vec<Vec<String>> {
    fn parse(s: &str, prefix: &[String], out: &mut Vec<Vec<String>>) -> usize {
        let t = s.trim_start();
        let skipped = s.len() - t.len();
        if let Some(group) = t.strip_prefix('{') {
            let mut used = 1;
            let mut rest = group;
            loop {
                let n = parse(rest, prefix, out);
                used += n;
                rest = &rest[n..];
                let r = rest.trim_start();
                used += rest.len() - r.len();
                rest = r;
                match rest.chars().next() {
                    Some(',') => {
                        used += 1;
                        rest = &rest[1..];
                    }
                    Some('}') => return skipped + used + 1,
                    _ => return skipped + used,
                }
            }
        }
        let (id, rest) = ident_at(t);
        if id.is_empty() {
            return skipped;
        }
        let mut p = prefix.to_vec();
        p.push(id.to_string());
        match rest.strip_prefix("::") {
            Some(r) => skipped + id.len() + 2 + parse(r, &p, out),
            None => {
                out.push(p);
                skipped + id.len()
            }
        }
    }
    let mut out = Vec::new();
    parse(s, &[], &mut out);
    out
}

/// Names a module re-exports from its children: `pub use child::{A, B}`.
fn reexports(text: &str) -> BTreeMap<String, String> {
    let mut names = BTreeMap::new();
    let mut rest = text;
    while let Some(i) = rest.find("pub use ") {
        rest = &rest[i + 8..];
        let stmt = &rest[..rest.find(';').unwrap_or(rest.len())];
        for p in paths_after(stmt) {
            if p.len() >= 2 && p[0] != "crate" && p[0] != "super" && p[0] != "self" {
                names.insert(p[p.len() - 1].clone(), p[0].clone());
            }
        }
    }
    names
}

fn parent(m: &str) -> Option<&str> {
    if m.is_empty() {
        None
    } else {
        Some(m.rsplit_once("::").map_or("", |(p, _)| p))
    }
}

fn join(a: &str, b: &str) -> String {
    if a.is_empty() {
        b.to_string()
    } else {
        format!("{a}::{b}")
    }
}

/// The module a path from `base` names: its deepest module prefix, a name
/// re-exported by that module counting as the child that defines it.
fn resolve(mods: &BTreeMap<String, String>, base: &str, segs: &[String]) -> String {
    let mut m = base.to_string();
    for s in segs {
        let next = join(&m, s);
        if mods.contains_key(&next) {
            m = next;
        } else {
            if let Some(child) = reexports(&mods[&m]).get(s) {
                m = join(&m, child);
            }
            break;
        }
    }
    m
}

/// Edges between sibling modules, by parent: (from, to, where seen).
fn sibling_edges(mods: &BTreeMap<String, String>) -> BTreeSet<(String, String, String)> {
    let mut edges = BTreeSet::new();
    for (m, text) in mods {
        for (needle, base) in [("crate::", Some("")), ("super::", parent(m))] {
            let Some(base) = base else { continue };
            let mut rest = text.as_str();
            while let Some(i) = rest.find(needle) {
                let preceded = rest[..i]
                    .chars()
                    .next_back()
                    .is_some_and(|c| c.is_alphanumeric() || matches!(c, '_' | ':' | '$'));
                rest = &rest[i + needle.len()..];
                if preceded {
                    continue;
                }
                for p in paths_after(rest) {
                    let mut base = base.to_string();
                    let mut segs: &[String] = &p;
                    while segs.first().is_some_and(|s| s == "super") {
                        base = parent(&base).unwrap_or("").to_string();
                        segs = &segs[1..];
                    }
                    let t = resolve(mods, &base, segs);
                    if let Some(edge) = lift(m, &t) {
                        edges.insert((edge.0, edge.1, m.clone()));
                    }
                }
            }
        }
    }
    edges
}

/// `from → to` seen at the level where they part; `None` within one
/// namespace (the same module, or a module and its ancestor).
fn lift(from: &str, to: &str) -> Option<(String, String)> {
    let (a, b): (Vec<&str>, Vec<&str>) = (
        from.split("::").filter(|s| !s.is_empty()).collect(),
        to.split("::").filter(|s| !s.is_empty()).collect(),
    );
    let common = a.iter().zip(&b).take_while(|(x, y)| x == y).count();
    if common == a.len() || common == b.len() {
        return None;
    }
    Some((a[..=common].join("::"), b[..=common].join("::")))
}

/// A cycle of the directed graph, if there is one.
fn find_cycle(edges: &BTreeSet<(String, String, String)>) -> Option<Vec<String>> {
    let mut next: BTreeMap<&str, BTreeSet<&str>> = BTreeMap::new();
    for (a, b, _) in edges {
        next.entry(a.as_str()).or_default().insert(b.as_str());
    }
    fn dfs<'a>(
        n: &'a str,
        next: &BTreeMap<&'a str, BTreeSet<&'a str>>,
        stack: &mut Vec<&'a str>,
        done: &mut BTreeSet<&'a str>,
    ) -> Option<Vec<String>> {
        if let Some(i) = stack.iter().position(|s| *s == n) {
            let mut c: Vec<String> = stack[i..].iter().map(|s| s.to_string()).collect();
            c.push(n.to_string());
            return Some(c);
        }
        if !done.insert(n) {
            return None;
        }
        stack.push(n);
        for m in next.get(n).into_iter().flatten() {
            if let Some(c) = dfs(m, next, stack, done) {
                return Some(c);
            }
        }
        stack.pop();
        None
    }
    let mut done = BTreeSet::new();
    for n in next.keys() {
        if let Some(c) = dfs(n, &next, &mut Vec::new(), &mut done) {
            return Some(c);
        }
    }
    None
}

/// Every crate of the workspace: its name and its `src` folder.
fn crates() -> Vec<(String, PathBuf)> {
    let root = root();
    let mut dirs: Vec<PathBuf> = [
        "analysis",
        "app",
        "cli",
        "graph",
        "host",
        "lab-target",
        "messages",
        "models",
        "recording",
        "tests",
        "validation",
    ]
    .iter()
    .map(|d| root.join(d))
    .collect();
    let nodes = std::fs::read_dir(root.join("nodes")).expect("nodes/");
    dirs.extend(nodes.filter_map(Result::ok).map(|e| e.path()));
    dirs.sort();
    dirs.into_iter()
        .filter(|d| d.join("src").is_dir())
        .map(|d| {
            let name = d.strip_prefix(&root).unwrap_or(&d).display().to_string();
            (name, d.join("src"))
        })
        .collect()
}

#[test]
fn no_crate_has_an_import_cycle_between_its_modules() {
    let mut report = Vec::new();
    let mut counted = 0;
    for (name, src) in crates() {
        let mods = modules(&src);
        let edges = sibling_edges(&mods);
        counted += edges.len();
        if let Some(cycle) = find_cycle(&edges) {
            let seen: Vec<String> = cycle
                .windows(2)
                .map(|w| {
                    let at: Vec<&str> = edges
                        .iter()
                        .filter(|(a, b, _)| *a == w[0] && *b == w[1])
                        .map(|(_, _, m)| m.as_str())
                        .collect();
                    format!("{} → {} (in {})", w[0], w[1], at.join(", "))
                })
                .collect();
            report.push(format!("{name}: {}", seen.join("; ")));
        }
    }
    assert!(
        counted > 100,
        "only {counted} edges read: the parser is broken"
    );
    assert!(report.is_empty(), "import cycles:\n{}", report.join("\n"));
}

/// The checker itself finds a cycle through a re-export and through
/// `super::`, and none between a parent and its children.
#[test]
fn the_cycle_checker_sees_cycles_through_reexports_and_siblings() {
    let m = |pairs: &[(&str, &str)]| -> BTreeMap<String, String> {
        pairs
            .iter()
            .map(|(k, v)| (k.to_string(), strip(v)))
            .collect()
    };
    let acyclic = m(&[
        ("", "pub mod a; pub mod b; pub use a::Thing;"),
        ("a", "mod x; pub use x::Thing; use crate::b::B; // crate::c"),
        (
            "a::x",
            "use super::{Other, y::Y}; fn f() { crate::a::Thing; }",
        ),
        ("b", "pub struct B; const S: &str = \"crate::a\";"),
    ]);
    assert!(find_cycle(&sibling_edges(&acyclic)).is_none());
    let cyclic = m(&[
        ("", "pub mod a; pub mod b; pub use a::Thing;"),
        ("a", "mod x; pub use x::Thing;"),
        ("a::x", "use crate::b::{self, B};"),
        ("b", "fn f() -> crate::Thing { todo!() }"),
    ]);
    let c = find_cycle(&sibling_edges(&cyclic)).expect("a cycle");
    assert!(
        c.contains(&"a".to_string()) && c.contains(&"b".to_string()),
        "{c:?}"
    );
    let siblings = m(&[
        ("", "pub mod d;"),
        ("d", "mod p; mod q;"),
        ("d::p", "use super::q::Q;"),
        ("d::q", "pub fn f() { super::p::P; }"),
    ]);
    let c = find_cycle(&sibling_edges(&siblings)).expect("a cycle");
    assert_eq!(c.len(), 3, "{c:?}");
}

/// `cargo tree` of each crate that must not link Zenoh.
#[test]
fn the_pure_crates_and_the_application_layer_do_not_link_zenoh() {
    for krate in [
        "rths-models",
        "rths-analysis",
        "rths-validation",
        "rths-recording",
        "rths-app",
        "rths-graph",
        "rths-host",
        "rths-lab-target",
        "rths-messages",
        "rths-nodes",
        "rths-node-numerical",
        "rths-node-plant",
    ] {
        let tree = tree_of(krate);
        assert!(
            !tree.lines().any(|l| l.starts_with("zenoh")),
            "{krate} links zenoh:\n{tree}"
        );
    }
}

/// `cargo tree` of `krate`'s normal dependencies, one crate a line.
fn tree_of(krate: &str) -> String {
    let o = std::process::Command::new(env!("CARGO"))
        .args([
            "tree",
            "--offline",
            "-e",
            "normal",
            "-p",
            krate,
            "--prefix",
            "none",
        ])
        .current_dir(root())
        .output()
        .expect("cargo tree");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let tree = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(tree.lines().count() > 1, "{krate}: empty tree");
    tree
}

/// The physics knows no wire type, the launch layer and the graph no
/// backend's schema, and the node kinds no transport.
#[test]
fn each_layer_depends_only_on_the_layers_below_it() {
    for (krate, below_it) in [
        ("rths-models", "rths-messages"),
        ("rths-app", "rths-lab-target"),
        ("rths-graph", "rths-lab-target"),
        ("rths-node-plant", "rths-lab-target"),
        ("rths-node-numerical", "rths-node-runtime"),
    ] {
        let tree = tree_of(krate);
        assert!(
            !tree.lines().any(|l| l.starts_with(&format!("{below_it} "))),
            "{krate} depends on {below_it}:\n{tree}"
        );
    }
}
