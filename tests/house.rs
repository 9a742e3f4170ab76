//! The house rules, read from the sources: no import cycle among the files of `src/`, no
//! source file over 900 lines before its tests, no JavaScript file over 450 lines, at most
//! ten integration test binaries.
//!
//! The import graph is read from the text: every path that starts at `crate::`, `super::`,
//! `self::` or a child module's name, `use` lines and paths in code alike (comments and
//! everything from a file's `#[cfg(test)]` on left out), resolved to the file that defines
//! it; a name a `mod.rs` re-exports (`pub use child::Name`) resolves to the child that
//! defines it, so a re-export alone is not a cycle.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// A module: its path below the crate root (`["server", "ws"]`; `[]` is `lib.rs`).
type Module = Vec<String>;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn files_under(dir: &Path, ext: &str, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    let mut entries: Vec<_> = entries.map(|e| e.expect("a directory entry").path()).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            if p.file_name().is_some_and(|n| n != "node_modules" && n != "target") {
                files_under(&p, ext, out);
            }
        } else if p.extension().is_some_and(|e| e == ext) {
            out.push(p);
        }
    }
}

/// The file's text before its tests, comments removed (strings kept: a path in a string
/// is rare and would only add an edge).
fn code_of(text: &str) -> String {
    let text = match text.find("#[cfg(test)]") {
        Some(at) => &text[..at],
        None => text,
    };
    text.lines()
        .map(|l| match l.find("//") {
            Some(at) => &l[..at],
            None => l,
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// The library's modules and their code (the binary's `main.rs` is not a module of it).
fn modules() -> BTreeMap<Module, String> {
    let src = root().join("src");
    let mut files = Vec::new();
    files_under(&src, "rs", &mut files);
    let mut out = BTreeMap::new();
    for f in files {
        let rel = f.strip_prefix(&src).expect("under src");
        let mut m: Module = rel.with_extension("").iter().map(|s| s.to_string_lossy().into_owned()).collect();
        if m == ["main"] {
            continue;
        }
        if matches!(m.last().map(String::as_str), Some("mod" | "lib")) {
            m.pop();
        }
        out.insert(m, code_of(&std::fs::read_to_string(&f).expect("a source file")));
    }
    out
}

fn is_ident(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_'
}

/// Every path in `code` (`a::b::{c, d::e}` gives `a::b::c` and `a::b::d::e`), as segments.
fn paths(code: &str) -> Vec<Vec<String>> {
    let chars: Vec<char> = code.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < chars.len() {
        let starts = (chars[i].is_ascii_alphabetic() || chars[i] == '_')
            && (i == 0 || !(is_ident(chars[i - 1]) || chars[i - 1] == ':'));
        if !starts {
            i += 1;
            continue;
        }
        let (prefixes, end) = path_at(&chars, i);
        for p in prefixes {
            if p.len() > 1 {
                out.push(p);
            }
        }
        i = end.max(i + 1);
    }
    out
}

/// The paths starting at `i` (one, or several through braces) and where they end.
fn path_at(chars: &[char], mut i: usize) -> (Vec<Vec<String>>, usize) {
    let mut segs = Vec::new();
    loop {
        let start = i;
        while i < chars.len() && is_ident(chars[i]) {
            i += 1;
        }
        if i == start {
            break;
        }
        segs.push(chars[start..i].iter().collect::<String>());
        if chars.get(i) == Some(&':') && chars.get(i + 1) == Some(&':') {
            i += 2;
            if chars.get(i) == Some(&'{') {
                // A group: split at its top-level commas.
                let mut depth = 0;
                let mut j = i + 1;
                let mut item_start = j;
                let mut out = Vec::new();
                while j < chars.len() {
                    match chars[j] {
                        '{' => depth += 1,
                        '}' if depth == 0 => break,
                        '}' => depth -= 1,
                        ',' if depth == 0 => {
                            out.extend(group_item(&segs, &chars[item_start..j]));
                            item_start = j + 1;
                        }
                        _ => {}
                    }
                    j += 1;
                }
                out.extend(group_item(&segs, &chars[item_start..j.min(chars.len())]));
                return (out, j + 1);
            }
            continue;
        }
        break;
    }
    (vec![segs], i)
}

fn group_item(prefix: &[String], item: &[char]) -> Vec<Vec<String>> {
    let s: String = item.iter().collect();
    let s = s.split(" as ").next().unwrap_or("").trim().to_string();
    if s.is_empty() || s == "self" {
        return vec![prefix.to_vec()];
    }
    let chars: Vec<char> = s.chars().collect();
    let (inner, _) = path_at(&chars, 0);
    inner.into_iter().map(|p| prefix.iter().cloned().chain(p.into_iter().filter(|x| x != "self")).collect()).collect()
}

/// The code of a file split by the inline modules in it (`mod tests { ... }`, `mod
/// defaults { ... }`): each piece with the inline path it is written in.
fn inline_modules(code: &str) -> Vec<(Vec<String>, String)> {
    let chars: Vec<char> = code.chars().collect();
    let mut out: Vec<(Vec<String>, String)> = vec![(Vec::new(), String::new())];
    // The inline modules open now: (name, the brace depth at which it closes).
    let mut open: Vec<(String, usize)> = Vec::new();
    let mut depth = 0usize;
    let mut i = 0;
    let here = |open: &Vec<(String, usize)>| open.iter().map(|(n, _)| n.clone()).collect::<Vec<_>>();
    while i < chars.len() {
        let c = chars[i];
        if c == 'm' && chars[i..].starts_with(&['m', 'o', 'd', ' ']) && (i == 0 || !is_ident(chars[i - 1])) {
            let mut j = i + 4;
            let start = j;
            while j < chars.len() && is_ident(chars[j]) {
                j += 1;
            }
            let name: String = chars[start..j].iter().collect();
            while j < chars.len() && chars[j] == ' ' {
                j += 1;
            }
            if !name.is_empty() && chars.get(j) == Some(&'{') {
                depth += 1;
                open.push((name, depth));
                out.push((here(&open), String::new()));
                i = j + 1;
                continue;
            }
        }
        match c {
            '{' => depth += 1,
            '}' => {
                if open.last().is_some_and(|(_, d)| *d == depth) {
                    open.pop();
                    depth -= 1;
                    out.push((here(&open), String::new()));
                    i += 1;
                    continue;
                }
                depth = depth.saturating_sub(1);
            }
            _ => {}
        }
        out.last_mut().expect("a piece").1.push(c);
        i += 1;
    }
    out
}

/// What each module re-exports: name -> the path it names.
fn reexports(mods: &BTreeMap<Module, String>) -> BTreeMap<Module, BTreeMap<String, Vec<String>>> {
    let mut out = BTreeMap::new();
    for (m, code) in mods {
        let mut names = BTreeMap::new();
        for stmt in code.split(';') {
            let t = stmt.trim();
            let Some(body) = t
                .strip_prefix("pub use ")
                .or_else(|| t.strip_prefix("pub(crate) use ").or_else(|| t.strip_prefix("pub(super) use ")))
            else {
                continue;
            };
            let chars: Vec<char> = body.chars().collect();
            let (ps, _) = path_at(&chars, 0);
            // `pub use a::B as C`: the name is C (one path only).
            let renamed = body.rsplit_once(" as ").filter(|_| !body.contains('{')).map(|(_, n)| n.trim().to_string());
            for p in ps {
                if let Some(last) = p.last() {
                    names.insert(renamed.clone().unwrap_or_else(|| last.clone()), p.clone());
                }
            }
        }
        out.insert(m.clone(), names);
    }
    out
}

struct Graph {
    mods: BTreeMap<Module, String>,
    reexports: BTreeMap<Module, BTreeMap<String, Vec<String>>>,
}

impl Graph {
    fn children(&self, m: &Module) -> BTreeSet<String> {
        self.mods.keys().filter(|k| k.len() == m.len() + 1 && k.starts_with(m)).map(|k| k[m.len()].clone()).collect()
    }

    /// The file that defines what `path`, written in `m`, names.
    fn resolve(&self, m: &Module, path: &[String], depth: u32) -> Option<Module> {
        let mut base: Module;
        let mut rest = path;
        match path.first().map(String::as_str) {
            Some("crate") => {
                base = Vec::new();
                rest = &path[1..];
            }
            Some("super" | "self") => {
                base = m.clone();
                while let Some(s) = rest.first() {
                    match s.as_str() {
                        "super" => {
                            base.pop();
                        }
                        "self" => {}
                        _ => break,
                    }
                    rest = &rest[1..];
                }
            }
            Some(first) if self.children(m).contains(first) => base = m.clone(),
            _ => return None,
        }
        let full: Module = base.into_iter().chain(rest.iter().cloned()).collect();
        for n in (0..=full.len()).rev() {
            let at = full[..n].to_vec();
            if self.mods.contains_key(&at) {
                if let Some(name) = full.get(n)
                    && depth < 8
                    && let Some(target) = self.reexports.get(&at).and_then(|r| r.get(name))
                    && let Some(file) = self.resolve(&at, target, depth + 1)
                {
                    return Some(file);
                }
                return Some(at);
            }
        }
        None
    }

    fn edges(&self) -> BTreeMap<Module, BTreeSet<Module>> {
        let mut out = BTreeMap::new();
        for (m, code) in &self.mods {
            // `mod x;` declares a child; it is not an import of it.
            let code: String = code
                .split(';')
                .filter(|s| {
                    let t = s.trim();
                    let t = t.strip_prefix("pub ").or_else(|| t.strip_prefix("pub(crate) ")).unwrap_or(t);
                    !(t.starts_with("mod ") && t[4..].chars().all(is_ident))
                })
                .collect::<Vec<_>>()
                .join(";");
            // `pub use child::Name` is the module's front door, not a use of the child.
            let code: String = code
                .split(';')
                .filter(|s| {
                    let t = s.trim_start();
                    !["pub use ", "pub(crate) use ", "pub(super) use "].iter().any(|p| t.starts_with(p))
                })
                .collect::<Vec<_>>()
                .join(";");
            let mut to = BTreeSet::new();
            for (inline, code) in inline_modules(&code) {
                let within: Module = m.iter().cloned().chain(inline).collect();
                for p in paths(&code) {
                    if let Some(t) = self.resolve(&within, &p, 0)
                        && &t != m
                    {
                        to.insert(t);
                    }
                }
            }
            out.insert(m.clone(), to);
        }
        out
    }
}

/// The strongly connected components of more than one file (Tarjan).
fn cycles(edges: &BTreeMap<Module, BTreeSet<Module>>) -> Vec<Vec<Module>> {
    struct T<'e> {
        edges: &'e BTreeMap<Module, BTreeSet<Module>>,
        index: BTreeMap<Module, usize>,
        low: BTreeMap<Module, usize>,
        stack: Vec<Module>,
        next: usize,
        out: Vec<Vec<Module>>,
    }
    fn visit(t: &mut T, v: &Module) {
        t.index.insert(v.clone(), t.next);
        t.low.insert(v.clone(), t.next);
        t.next += 1;
        t.stack.push(v.clone());
        for w in t.edges.get(v).into_iter().flatten() {
            if !t.index.contains_key(w) {
                visit(t, w);
                let l = t.low[w].min(t.low[v]);
                t.low.insert(v.clone(), l);
            } else if t.stack.contains(w) {
                let l = t.index[w].min(t.low[v]);
                t.low.insert(v.clone(), l);
            }
        }
        if t.low[v] == t.index[v] {
            let mut c = Vec::new();
            while let Some(w) = t.stack.pop() {
                let done = &w == v;
                c.push(w);
                if done {
                    break;
                }
            }
            if c.len() > 1 {
                c.sort();
                t.out.push(c);
            }
        }
    }
    let mut t = T { edges, index: BTreeMap::new(), low: BTreeMap::new(), stack: Vec::new(), next: 0, out: Vec::new() };
    for v in edges.keys() {
        if !t.index.contains_key(v) {
            visit(&mut t, v);
        }
    }
    t.out
}

fn shown(m: &Module) -> String {
    if m.is_empty() { "lib".into() } else { m.join("/") }
}

#[test]
fn no_import_cycle_among_the_files_of_src() {
    let mods = modules();
    let g = Graph { reexports: reexports(&mods), mods };
    let edges = g.edges();
    let found: Vec<String> = cycles(&edges)
        .iter()
        .map(|c| {
            let within: Vec<String> = c
                .iter()
                .map(|a| {
                    let to: Vec<String> = edges[a].iter().filter(|b| c.contains(b)).map(shown).collect();
                    format!("{} -> {}", shown(a), to.join(", "))
                })
                .collect();
            within.join("; ")
        })
        .collect();
    assert!(found.is_empty(), "import cycles:\n  {}", found.join("\n  "));
}

/// A cycle this reader is meant to see: `a` uses `b::X`, `b` uses `super::a::Y`.
#[test]
fn the_reader_sees_a_cycle_through_a_group_and_a_reexport() {
    let mut mods = BTreeMap::new();
    mods.insert(vec![], "pub mod m;".to_string());
    mods.insert(vec!["m".into()], "mod a; mod b; pub use a::Y;".to_string());
    mods.insert(vec!["m".into(), "a".into()], "use super::b::{X, self};\npub struct Y;".to_string());
    mods.insert(vec!["m".into(), "b".into()], "pub struct X; fn f() -> super::Y { todo!() }".to_string());
    let g = Graph { reexports: reexports(&mods), mods };
    let edges = g.edges();
    let m = |s: &[&str]| s.iter().map(|x| x.to_string()).collect::<Module>();
    assert!(edges[&m(&["m", "b"])].contains(&m(&["m", "a"])), "{edges:?}");
    assert_eq!(cycles(&edges), vec![vec![m(&["m", "a"]), m(&["m", "b"])]]);
}

#[test]
fn no_source_file_over_900_lines_before_its_tests() {
    let mut files = Vec::new();
    files_under(&root().join("src"), "rs", &mut files);
    let over: Vec<String> = files
        .iter()
        .filter_map(|f| {
            let text = std::fs::read_to_string(f).expect("a source file");
            let before = text.find("#[cfg(test)]").map_or(text.as_str(), |at| &text[..at]);
            let n = before.lines().count();
            (n > 900).then(|| format!("{} ({n} lines)", f.strip_prefix(root()).unwrap_or(f).display()))
        })
        .collect();
    assert!(over.is_empty(), "over 900 lines before their tests: {over:?}");
}

#[test]
fn no_javascript_file_over_450_lines() {
    let mut files = Vec::new();
    for dir in ["web", "tests/browser"] {
        files_under(&root().join(dir), "js", &mut files);
        files_under(&root().join(dir), "mjs", &mut files);
    }
    assert!(files.len() > 5, "found {files:?}");
    let over: Vec<String> = files
        .iter()
        .filter_map(|f| {
            let n = std::fs::read_to_string(f).expect("a script").lines().count();
            (n > 450).then(|| format!("{} ({n} lines)", f.strip_prefix(root()).unwrap_or(f).display()))
        })
        .collect();
    assert!(over.is_empty(), "over 450 lines: {over:?}");
}

#[test]
fn at_most_ten_integration_test_binaries() {
    let tests = root().join("tests");
    let mut binaries = Vec::new();
    for e in std::fs::read_dir(&tests).expect("tests/") {
        let p = e.expect("an entry").path();
        if p.extension().is_some_and(|x| x == "rs") || p.join("main.rs").is_file() {
            binaries.push(p.file_name().expect("a name").to_string_lossy().into_owned());
        }
    }
    binaries.sort();
    assert!(!binaries.is_empty() && binaries.len() <= 10, "{} binaries: {binaries:?}", binaries.len());
}
