//! The layering of `src/lib.rs`, held: every `crate::` path in `src/` goes to a module its module may
//! use, and the core's files open no file, port or socket, read no clock, sleep and spawn nothing,
//! but for the adapters the table names. The checks are plain functions so that a planted import
//! shows them failing.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

/// The rows of the first table after `marker` in `lib.rs`'s docs: first cell → second cell.
fn table(lib: &str, marker: &str) -> Vec<(String, String)> {
    let mut rows = Vec::new();
    let mut seen = false;
    for line in lib.lines() {
        let Some(doc) = line.strip_prefix("//!") else { continue };
        if doc.contains(marker) {
            seen = true;
            continue;
        }
        let doc = doc.trim();
        if !seen || !doc.starts_with('|') {
            if seen && !rows.is_empty() {
                break;
            }
            continue;
        }
        let cells: Vec<&str> = doc.trim_matches('|').split('|').map(str::trim).collect();
        if cells.len() < 2 || cells[0].starts_with("---") || ["module", "adapter", "binary module"].contains(&cells[0])
        {
            continue;
        }
        rows.push((cells[0].trim_matches('`').to_owned(), cells[1].to_owned()));
    }
    rows
}

fn allowed(lib: &str) -> BTreeMap<String, BTreeSet<String>> {
    allowed_by(lib, "| module | may use |")
}

fn allowed_by(lib: &str, marker: &str) -> BTreeMap<String, BTreeSet<String>> {
    table(lib, marker)
        .into_iter()
        .map(|(m, uses)| {
            let set =
                uses.split(',').map(str::trim).filter(|u| !u.is_empty() && *u != "—").map(str::to_owned).collect();
            (m, set)
        })
        .collect()
}

fn adapters(lib: &str) -> BTreeSet<String> {
    table(lib, "| adapter | what it does |").into_iter().map(|(f, _)| f).collect()
}

/// The code lines of a file: comments dropped, test-only code left out — a `#[cfg(test)]` module
/// block ends the file (test modules sit at the end), a `#[cfg(test)]` one-line item (`mod x;`,
/// `use …;`) is skipped; any other attributed item still counts.
fn code_lines(text: &str) -> Vec<(usize, &str)> {
    let mut out = Vec::new();
    let mut lines = text.lines().enumerate().peekable();
    while let Some((i, line)) = lines.next() {
        let t = line.trim_start();
        if t.starts_with("#[cfg(test)]") {
            let next = lines.peek().map_or("", |(_, l)| l.trim());
            let is_mod = next.split_whitespace().any(|w| w == "mod");
            if is_mod && next.ends_with('{') {
                break;
            }
            if next.ends_with(';') {
                lines.next();
            }
            continue;
        }
        if t.starts_with("//") {
            continue;
        }
        out.push((i + 1, line));
    }
    out
}

/// The first segment of each item of a `use` brace list (`a, b::c, d::{e, f}` → a, b, d), the
/// braces nested at any depth.
fn top_level_names(inner: &str) -> Vec<String> {
    let mut names = Vec::new();
    let mut depth = 0usize;
    let mut item = String::new();
    for c in inner.chars().chain([',']) {
        match c {
            '{' => depth += 1,
            '}' => depth = depth.saturating_sub(1),
            ',' if depth == 0 => {
                names.push(item.trim().split("::").next().unwrap_or("").trim().to_owned());
                item.clear();
                continue;
            }
            _ => {}
        }
        if depth == 0 {
            item.push(c);
        }
    }
    names
}

/// `crate::x` paths in `text` that `module` may not use — inline paths, `use` lines and brace lists,
/// one over several lines included (as rustfmt writes a long one).
fn bad_imports(allowed: &BTreeMap<String, BTreeSet<String>>, module: &str, file: &str, text: &str) -> Vec<String> {
    let mut bad = Vec::new();
    let uses = allowed.get(module);
    let lines = code_lines(text);
    for (k, &(n, line)) in lines.iter().enumerate() {
        let mut rest = line;
        while let Some(at) = rest.find("crate::") {
            let after = &rest[at + "crate::".len()..];
            let name: String = after.chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect();
            rest = &after[name.len()..];
            // a brace list: `crate::{a, b::c}`, perhaps closed lines below
            let names: Vec<String> = if name.is_empty() && after.starts_with('{') {
                let mut list = after[1..].to_owned();
                let mut below = lines[k + 1..].iter();
                while !closes(&list) {
                    let Some((_, more)) = below.next() else { break };
                    list.push_str(more);
                }
                top_level_names(&list[..closing_at(&list)])
            } else {
                vec![name]
            };
            for name in names.into_iter().filter(|n| !n.is_empty() && n != module && n != "self") {
                if !uses.is_some_and(|u| u.contains(&name)) {
                    bad.push(format!("{file}:{n}: `{module}` may not use `{name}`: {}", line.trim()));
                }
            }
        }
    }
    bad
}

/// Where the brace list that `list` continues closes (its length when it does not).
fn closing_at(list: &str) -> usize {
    let mut depth = 1usize;
    for (i, c) in list.char_indices() {
        match c {
            '{' => depth += 1,
            '}' => {
                depth -= 1;
                if depth == 0 {
                    return i;
                }
            }
            _ => {}
        }
    }
    list.len()
}

fn closes(list: &str) -> bool {
    closing_at(list) < list.len()
}

/// What a core file may not contain: files, sockets, ports, clocks, sleeps, threads, processes. (The
/// address types of `std::net` are values and stay allowed; an injected sleep is the caller's.)
const FORBIDDEN_IN_CORE: [&str; 25] = [
    "std::fs",
    "File::open",
    "File::create",
    "OpenOptions",
    "read_dir",
    "stdin()",
    "UdpSocket",
    "TcpStream",
    "TcpListener",
    "UnixDatagram",
    "UnixStream",
    "UnixListener",
    "socket2::",
    "serialport::",
    "socketcan::",
    "tokio::",
    "nix::",
    "Instant::now",
    "SystemTime::now",
    "thread::spawn",
    "thread::Builder",
    "thread::sleep",
    "thread::scope",
    "process::Command",
    "process::exit",
];
const CORE: [&str; 12] =
    ["geo", "msg", "vehicle", "record", "gnss", "lidar", "motor", "odometry", "control", "fusion", "nav", "eval"];

fn impure(file: &str, text: &str) -> Vec<String> {
    let mut bad = Vec::new();
    for (n, line) in code_lines(text) {
        for f in FORBIDDEN_IN_CORE.iter().filter(|f| line.contains(*f)) {
            bad.push(format!("{file}:{n}: `{f}` in the core: {}", line.trim()));
        }
    }
    bad
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The binary's top-level modules; every other file of `src/` but `lib.rs` is the library's.
const BINARY: [&str; 4] = ["main", "cli", "cmd", "exit"];

/// (relative path, top-level module, text) of every file of the library (`binary` false) or of the
/// binary, `lib.rs` and `main.rs` left out.
fn files_of(binary: bool) -> Vec<(String, String, String)> {
    let mut files = Vec::new();
    rust_files(&src(), &mut files);
    files.sort();
    let mut out = Vec::new();
    for p in files {
        let rel = p.strip_prefix(src()).unwrap().to_string_lossy().replace('\\', "/");
        let first = rel.split('/').next().unwrap().trim_end_matches(".rs").to_owned();
        if BINARY.contains(&first.as_str()) == binary && rel != "lib.rs" && rel != "main.rs" {
            out.push((rel, first, std::fs::read_to_string(&p).unwrap()));
        }
    }
    out
}

fn library_files() -> Vec<(String, String, String)> {
    files_of(false)
}

#[test]
fn every_module_uses_only_what_the_table_allows() {
    let lib = std::fs::read_to_string(src().join("lib.rs")).unwrap();
    let allowed = allowed(&lib);
    assert!(allowed.len() >= 14, "the table was not found: {allowed:?}");
    let mut bad = Vec::new();
    for (rel, module, text) in library_files() {
        assert!(allowed.contains_key(&module), "src/{rel}: module `{module}` is not in lib.rs's table");
        bad.extend(bad_imports(&allowed, &module, &rel, &text));
    }
    assert!(bad.is_empty(), "imports the layering does not allow:\n{}", bad.join("\n"));
}

#[test]
fn the_binary_imports_only_downwards() {
    let main = std::fs::read_to_string(src().join("main.rs")).unwrap();
    let allowed = allowed_by(&main, "| binary module | may use |");
    assert_eq!(allowed.len(), 3, "main.rs's table was not found: {allowed:?}");
    let mut bad = Vec::new();
    for (rel, module, text) in files_of(true) {
        assert!(allowed.contains_key(&module), "src/{rel}: module `{module}` is not in main.rs's table");
        bad.extend(bad_imports(&allowed, &module, &rel, &text));
    }
    assert!(bad.is_empty(), "imports the binary's layering does not allow:\n{}", bad.join("\n"));
    // and the table bites: a command that reaches back up for the parser
    let planted = "use crate::cli::Cli;\nuse crate::exit::Failure;\n";
    let bad = bad_imports(&allowed, "cmd", "cmd/planted.rs", planted);
    assert_eq!(bad.len(), 1, "{bad:?}");
    assert!(bad[0].contains("may not use `cli`"), "{bad:?}");
}

#[test]
fn the_core_touches_no_io_clock_or_thread_but_in_its_adapters() {
    let lib = std::fs::read_to_string(src().join("lib.rs")).unwrap();
    let adapters = adapters(&lib);
    assert!(adapters.contains("gnss/reader.rs"), "the adapter table was not found: {adapters:?}");
    let files = library_files();
    for a in &adapters {
        assert!(files.iter().any(|(rel, _, _)| rel == a), "lib.rs names an adapter that does not exist: {a}");
    }
    let mut bad = Vec::new();
    for (rel, module, text) in files {
        if CORE.contains(&module.as_str()) && !adapters.contains(&rel) {
            bad.extend(impure(&rel, &text));
        }
    }
    assert!(bad.is_empty(), "the core does I/O:\n{}", bad.join("\n"));
}

#[test]
fn the_checks_fail_on_a_planted_upward_import_and_a_planted_clock() {
    let lib = std::fs::read_to_string(src().join("lib.rs")).unwrap();
    let allowed = allowed(&lib);
    let planted = "use crate::msg::GnssFix;\nuse crate::sim::world::World;\nfn f() { let _ = crate::{time::Stamp, control::route::Route}; }\n";
    let bad = bad_imports(&allowed, "gnss", "gnss/planted.rs", planted);
    assert_eq!(bad.len(), 2, "{bad:?}");
    assert!(bad[0].contains("may not use `sim`") && bad[1].contains("may not use `control`"), "{bad:?}");
    // comments and the test module do not count
    assert!(bad_imports(&allowed, "gnss", "x", "// crate::sim\n#[cfg(test)]\nuse crate::sim::x;\n").is_empty());
    // a brace list over several lines, nested braces, and `self`
    let planted = "use crate::{\n    msg::{GnssFix, Scan},\n    sim::{world::World, run},\n    self,\n};\n";
    let bad = bad_imports(&allowed, "gnss", "gnss/planted.rs", planted);
    assert_eq!(bad.len(), 1, "{bad:?}");
    assert!(bad[0].contains("may not use `sim`"), "{bad:?}");
    // a test-only one-line item is skipped, and code after it still counts
    let planted = "#[cfg(test)]\nmod testbed;\nuse crate::sim::world::World;\n";
    assert_eq!(bad_imports(&allowed, "gnss", "x", planted).len(), 1);
    let planted = "fn now() { let t = std::time::Instant::now(); std::thread::sleep(d); }\n\
                   fn start() { std::thread::Builder::new().spawn(f); let s = std::fs::read(p); }\n";
    let bad = impure("odometry/planted.rs", planted);
    assert_eq!(bad.len(), 4, "{bad:?}");
}

/// The module path of a file under `src/` (`motor/can.rs` → motor, can; `motor/mod.rs` → motor;
/// `lib.rs`, `main.rs` → the crate's root).
fn module_of(rel: &str) -> Vec<String> {
    let mut parts: Vec<String> = rel.trim_end_matches(".rs").split('/').map(str::to_owned).collect();
    if parts.last().is_some_and(|p| p == "mod") || parts == ["lib"] || parts == ["main"] {
        parts.pop();
    }
    parts
}

/// The `crate::` and `super::` paths of a line, as module paths from the crate's root: the first
/// segment of each item of a brace list appended (`crate::a::{b, c::d}` → a::b, a::c).
fn paths_in(me: &[String], line: &str) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    let ident = |s: &str| -> String { s.chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect() };
    let mut rest = line;
    while let Some(at) = rest.find(['c', 's']) {
        let (here, next) = rest.split_at(at);
        let boundary = here.chars().last().is_none_or(|c| !(c.is_ascii_alphanumeric() || c == '_' || c == '$'));
        let (mut base, mut after) = if boundary && next.starts_with("crate::") {
            (Vec::new(), &next["crate::".len()..])
        } else if boundary && next.starts_with("super::") {
            let mut base: Vec<String> = me.to_vec();
            base.pop();
            let mut after = &next["super::".len()..];
            while let Some(more) = after.strip_prefix("super::") {
                base.pop();
                after = more;
            }
            (base, after)
        } else {
            rest = &next[1..];
            continue;
        };
        loop {
            let name = ident(after);
            if name.is_empty() {
                break;
            }
            base.push(name.clone());
            after = &after[name.len()..];
            match after.strip_prefix("::") {
                Some(more) => after = more,
                None => break,
            }
        }
        if let Some(list) = after.strip_prefix('{') {
            let end = closing_at(list);
            for name in top_level_names(&list[..end]) {
                let mut p = base.clone();
                p.push(name);
                out.push(p);
            }
        } else {
            out.push(base);
        }
        rest = after;
    }
    out
}

/// File-to-file imports of one crate's files: a path goes to the file of its longest prefix that is
/// one. A file's use of a module it is inside (its parent's items) is no edge: the parent declares
/// it. Brace lists over several lines are joined first.
fn file_edges(files: &[(String, String)]) -> BTreeMap<String, BTreeSet<String>> {
    let names: BTreeSet<&str> = files.iter().map(|(rel, _)| rel.as_str()).collect();
    let file_of = |parts: &[String]| -> Option<String> {
        (1..=parts.len()).rev().find_map(|k| {
            let stem = parts[..k].join("/");
            [format!("{stem}.rs"), format!("{stem}/mod.rs")].into_iter().find(|c| names.contains(c.as_str()))
        })
    };
    let mut edges = BTreeMap::new();
    for (rel, text) in files {
        let me = module_of(rel);
        let joined: String = code_lines(text).iter().map(|(_, l)| *l).collect::<Vec<_>>().join(" ");
        let mut to = BTreeSet::new();
        for p in paths_in(&me, &joined) {
            let Some(target) = file_of(&p) else { continue };
            let tm = module_of(&target);
            if target != *rel && !me.starts_with(&tm) {
                to.insert(target);
            }
        }
        edges.insert(rel.clone(), to);
    }
    edges
}

/// The groups of files that import each other, round a circle (strongly connected, more than one).
fn circles(edges: &BTreeMap<String, BTreeSet<String>>) -> Vec<Vec<String>> {
    // a file is in a circle with every file it reaches that reaches it back
    let reach = |from: &str| -> BTreeSet<String> {
        let mut seen = BTreeSet::new();
        let mut todo = vec![from.to_owned()];
        while let Some(f) = todo.pop() {
            for t in edges.get(&f).into_iter().flatten() {
                if seen.insert(t.clone()) {
                    todo.push(t.clone());
                }
            }
        }
        seen
    };
    let reached: BTreeMap<&String, BTreeSet<String>> = edges.keys().map(|f| (f, reach(f))).collect();
    let mut groups: Vec<Vec<String>> = Vec::new();
    for (f, r) in &reached {
        if !r.contains(*f) || groups.iter().any(|g| g.contains(f)) {
            continue;
        }
        let group: Vec<String> =
            r.iter().filter(|g| reached.get(g).is_some_and(|back| back.contains(*f))).cloned().collect();
        groups.push(group);
    }
    groups
}

#[test]
fn no_two_files_import_each_other() {
    let texts = |binary: bool| -> Vec<(String, String)> {
        let mut files: Vec<(String, String)> = files_of(binary).into_iter().map(|(rel, _, text)| (rel, text)).collect();
        let root = if binary { "main.rs" } else { "lib.rs" };
        files.push((root.to_owned(), std::fs::read_to_string(src().join(root)).unwrap()));
        files
    };
    let (lib, bin) = (texts(false), texts(true));
    for (crate_name, files) in [("the library", &lib), ("the binary", &bin)] {
        let found = circles(&file_edges(files));
        assert!(found.is_empty(), "files of {crate_name} that import each other: {found:?}");
    }
    // planted: a circle between two siblings, a parent's items used by its child (no circle), a
    // `super::super` path and a brace list
    let planted = [
        ("a/mod.rs".to_owned(), "pub mod b; pub mod c; use self::b::X;".to_owned()),
        ("a/b.rs".to_owned(), "use super::{c::Y, Z};".to_owned()),
        ("a/c.rs".to_owned(), "fn f() { crate::a::b::X::new(); }".to_owned()),
        ("a/d/e.rs".to_owned(), "use super::super::b::X;".to_owned()),
        ("lib.rs".to_owned(), "pub mod a;".to_owned()),
    ];
    let edges = file_edges(&planted);
    assert_eq!(edges["a/d/e.rs"], BTreeSet::from(["a/b.rs".to_owned()]), "{edges:?}");
    assert_eq!(circles(&edges), vec![vec!["a/b.rs".to_owned(), "a/c.rs".to_owned()]], "{edges:?}");
}
