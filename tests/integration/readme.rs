//! The README and the guides in `docs/*.md` held to what they describe:
//! - every command they write, `orchard-nav COMMAND [SUBCOMMAND]` (or `cargo run --release --
//!   COMMAND`) in a code block or in inline code, is a command of the binary (its `--help` listings),
//!   and every `--flag` written after it in the same shell command is in that command's `--help`;
//! - every configuration key they write as `` `[section] key` `` (`= value` may follow), and every
//!   key named in code in a table row whose first cell is `` `[section]` ``, is documented under that
//!   section in the shipped `config.toml`, which itself loads with `check-config`;
//! - every relative link, `[text](path)` or `[text](path#anchor)`, leads to a file that exists, and
//!   its anchor to a heading of it (GitHub's slugs); web links are not followed.
//!
//! The checks are plain functions, so that a planted mistake shows each one failing.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The documents held: the README and every `docs/*.md`, as (path, text).
fn documents() -> Vec<(PathBuf, String)> {
    let mut paths = vec![root().join("README.md")];
    let mut docs: Vec<PathBuf> = std::fs::read_dir(root().join("docs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file() && p.extension().is_some_and(|e| e == "md"))
        .collect();
    docs.sort();
    paths.extend(docs);
    paths.into_iter().map(|p| (p.clone(), std::fs::read_to_string(&p).unwrap())).collect()
}

/// A document's name in a message: its path in the repository.
fn name_of(path: &Path) -> String {
    path.strip_prefix(root()).unwrap_or(path).display().to_string()
}

// ---------------------------------------------------------------------------------------------
// Markdown, as far as these checks need it.

/// A block of prose (a paragraph, a heading, a table row, a list item) with its code spans.
struct Prose {
    /// The line its text starts on (1-based).
    line: usize,
    text: Vec<char>,
    /// Each code span: its first and one-past-last character (the backticks included) and its text.
    spans: Vec<(usize, usize, String)>,
}

impl Prose {
    fn line_at(&self, index: usize) -> usize {
        self.line + self.text.get(..index).map_or(0, |t| t.iter().filter(|c| **c == '\n').count())
    }
}

#[derive(Default)]
struct Markdown {
    prose: Vec<Prose>,
    /// The lines of the fenced code blocks, with their line numbers.
    code: Vec<(usize, String)>,
    /// The table rows, with their line numbers.
    rows: Vec<(usize, String)>,
    /// The headings' text, in order.
    headings: Vec<String>,
}

/// The code spans of some prose (CommonMark: a run of n backticks to the next run of exactly n;
/// a backslash outside a span escapes the character after it).
fn spans(chars: &[char]) -> Vec<(usize, usize, String)> {
    let run = |i: usize| chars.get(i..).map_or(0, |r| r.iter().take_while(|c| **c == '`').count());
    let mut out = Vec::new();
    let mut i = 0;
    while let Some(c) = chars.get(i) {
        match c {
            '\\' => i += 2,
            '`' => {
                let n = run(i);
                let mut j = i + n;
                let mut close = None;
                while let Some(d) = chars.get(j) {
                    if *d == '`' {
                        let m = run(j);
                        if m == n {
                            close = Some(j);
                            break;
                        }
                        j += m;
                    } else {
                        j += 1;
                    }
                }
                match close {
                    Some(j) => {
                        let inner: String = chars.get(i + n..j).unwrap_or_default().iter().collect();
                        out.push((i, j + n, normalise_span(&inner)));
                        i = j + n;
                    }
                    None => i += n,
                }
            }
            _ => i += 1,
        }
    }
    out
}

/// A code span's text as rendered: line ends are spaces, one space each side is dropped when both
/// are there, and a table's escaped pipe is a pipe.
fn normalise_span(inner: &str) -> String {
    let text = inner.replace('\n', " ");
    let text = match text.strip_prefix(' ').and_then(|t| t.strip_suffix(' ')) {
        Some(t) if !t.trim().is_empty() => t.to_owned(),
        _ => text,
    };
    text.replace("\\|", "|")
}

fn parse(text: &str) -> Markdown {
    fn flush(md: &mut Markdown, block: &mut Vec<(usize, String)>) {
        let Some((line, _)) = block.first() else { return };
        let line = *line;
        let joined = block.iter().map(|(_, l)| l.as_str()).collect::<Vec<_>>().join("\n");
        let chars: Vec<char> = joined.chars().collect();
        let spans = spans(&chars);
        md.prose.push(Prose { line, text: chars, spans });
        block.clear();
    }
    let mut md = Markdown::default();
    let mut fence: Option<(char, usize)> = None;
    let mut block: Vec<(usize, String)> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let n = i + 1;
        let t = line.trim_start();
        let marker = t.chars().next().filter(|c| *c == '`' || *c == '~');
        let run = marker.map_or(0, |m| t.chars().take_while(|c| *c == m).count());
        if let Some((m, len)) = fence {
            if marker == Some(m) && run >= len && t.trim_end().chars().all(|c| c == m) {
                fence = None;
            } else {
                md.code.push((n, line.to_owned()));
            }
            continue;
        }
        if let Some(m) = marker.filter(|_| run >= 3) {
            flush(&mut md, &mut block);
            fence = Some((m, run));
            continue;
        }
        if t.is_empty() {
            flush(&mut md, &mut block);
            continue;
        }
        let hashes = t.chars().take_while(|c| *c == '#').count();
        let heading = (1..=6).contains(&hashes) && t.chars().nth(hashes).is_none_or(|c| c == ' ');
        let own_block = heading || t.starts_with('|');
        let starts_item = t.starts_with("- ")
            || t.starts_with("* ")
            || (t.chars().next().is_some_and(|c| c.is_ascii_digit())
                && t.trim_start_matches(|c: char| c.is_ascii_digit()).starts_with(". "));
        if own_block || starts_item {
            flush(&mut md, &mut block);
        }
        if heading {
            let title = t.get(hashes..).unwrap_or_default().trim().trim_end_matches('#').trim();
            md.headings.push(title.to_owned());
        }
        if t.starts_with('|') {
            md.rows.push((n, line.to_owned()));
        }
        block.push((n, line.to_owned()));
        if own_block {
            flush(&mut md, &mut block);
        }
    }
    flush(&mut md, &mut block);
    md
}

/// The anchor GitHub gives a heading: its rendered text lowercased, spaces as '-', every character
/// but letters, digits, '-' and '_' dropped.
fn slug(heading: &str) -> String {
    let chars: Vec<char> = heading.chars().collect();
    let mut plain = String::new();
    let mut i = 0;
    while let Some(c) = chars.get(i) {
        if *c == ']' && chars.get(i + 1) == Some(&'(') {
            // a link's target is not part of the text
            match chars.get(i + 2..).and_then(|r| r.iter().position(|c| *c == ')')) {
                Some(p) => i += p + 3,
                None => i += 1,
            }
            continue;
        }
        if !matches!(c, '`' | '*' | '[' | ']') {
            plain.push(*c);
        }
        i += 1;
    }
    plain
        .trim()
        .to_lowercase()
        .chars()
        .filter_map(|c| match c {
            ' ' => Some('-'),
            c if c.is_alphanumeric() || c == '-' || c == '_' => Some(c),
            _ => None,
        })
        .collect()
}

/// Every anchor of a document's headings (a repeated heading gets "-1", "-2", … as on GitHub).
fn anchors(md: &Markdown) -> BTreeSet<String> {
    let mut seen: HashMap<String, usize> = HashMap::new();
    let mut out = BTreeSet::new();
    for heading in &md.headings {
        let s = slug(heading);
        let count = seen.entry(s.clone()).or_insert(0);
        out.insert(if *count == 0 { s.clone() } else { format!("{s}-{count}") });
        *count += 1;
    }
    out
}

// ---------------------------------------------------------------------------------------------
// Commands.

/// The binary's `--help` of each command path, asked once each.
struct Cli {
    help: HashMap<Vec<String>, Option<String>>,
}

impl Cli {
    fn new() -> Self {
        Cli { help: HashMap::new() }
    }

    /// `orchard-nav PATH… --help`, or `None` when it fails.
    fn help(&mut self, path: &[String]) -> Option<String> {
        if let Some(h) = self.help.get(path) {
            return h.clone();
        }
        let out = Command::new(env!("CARGO_BIN_EXE_orchard-nav")).args(path).arg("--help").output().ok();
        let help = out.filter(|o| o.status.success()).map(|o| String::from_utf8_lossy(&o.stdout).into_owned());
        self.help.insert(path.to_vec(), help.clone());
        help
    }

    /// The subcommands a command's help lists (`help` included).
    fn commands(&mut self, path: &[String]) -> BTreeSet<String> {
        self.help(path).map(|h| listing(&h)).unwrap_or_default()
    }
}

/// The commands of a `--help`'s "Commands:" listing: its lines indented by two spaces (a longer
/// indent continues a description).
fn listing(help: &str) -> BTreeSet<String> {
    help.lines()
        .skip_while(|l| l.trim() != "Commands:")
        .skip(1)
        .take_while(|l| !l.trim().is_empty())
        .filter(|l| l.starts_with("  ") && !l.starts_with("   "))
        .filter_map(|l| l.split_whitespace().next())
        .map(str::to_owned)
        .collect()
}

/// `flag` (`--name`) in a help text as a whole word.
fn has_flag(help: &str, flag: &str) -> bool {
    let word = |c: Option<char>| c.is_some_and(|c| c.is_ascii_alphanumeric() || c == '-');
    help.match_indices(flag).any(|(i, _)| {
        let before = help.get(..i).and_then(|h| h.chars().next_back());
        let after = help.get(i + flag.len()..).and_then(|h| h.chars().next());
        !word(before) && !word(after)
    })
}

/// Whether the help shows `flag` taking a value (`--config <FILE>`).
fn takes_value(help: &str, flag: &str) -> bool {
    help.match_indices(flag).any(|(i, _)| help.get(i + flag.len()..).is_some_and(|h| h.starts_with(" <")))
}

/// A word as a command's name: lowercase letters, digits and '-' (not `COMMAND`, `FILE`, `…`).
fn is_command_word(w: &str) -> bool {
    w.chars().next().is_some_and(|c| c.is_ascii_lowercase())
        && w.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-')
}

/// The `--name` a word writes, if it is a long option (`[--zone`, `--out=x`); an elided one
/// (`--slip-…`) is none.
fn flag_name(word: &str) -> Option<String> {
    let w = word.trim_start_matches(['[', '(']);
    let rest = w.strip_prefix("--")?;
    let name: String = rest.chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '-').collect();
    let elided = rest.get(name.len()..).is_some_and(|r| r.starts_with('…'));
    (!name.is_empty() && !name.ends_with('-') && !elided).then(|| format!("--{name}"))
}

fn is_assignment(w: &str) -> bool {
    w.split_once('=').is_some_and(|(name, _)| {
        name.chars().next().is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
            && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
    })
}

/// The words after the program in one shell command, if it runs `orchard-nav` (by any path, after
/// `sudo` or variable assignments, or as `ExecStart=…/orchard-nav`) or `cargo run … --`.
fn program_args(command: &str) -> Option<Vec<String>> {
    let words: Vec<&str> = command.split_whitespace().collect();
    for (i, w) in words.iter().enumerate() {
        let program = w.rsplit('=').next().unwrap_or(w);
        if program.rsplit('/').next() == Some("orchard-nav") {
            return Some(words.get(i + 1..).unwrap_or_default().iter().map(|w| (*w).to_owned()).collect());
        }
        if *w == "cargo" && words.get(i + 1) == Some(&"run") {
            let dash = words.get(i..).unwrap_or_default().iter().position(|w| *w == "--")?;
            return Some(words.get(i + dash + 1..).unwrap_or_default().iter().map(|w| (*w).to_owned()).collect());
        }
        if *w != "sudo" && !is_assignment(w) {
            return None;
        }
    }
    None
}

/// Every run of the binary a document writes: (line, the words after the program). A code line or
/// span is cut at a comment and split into shell commands at pipes, redirections, `;`, `&&` and
/// parentheses.
fn invocations(md: &Markdown) -> Vec<(usize, Vec<String>)> {
    let spans = md.prose.iter().flat_map(|p| p.spans.iter().map(move |(start, _, text)| (p.line_at(*start), text)));
    let pieces = md.code.iter().map(|(line, text)| (*line, text)).chain(spans);
    let mut out = Vec::new();
    for (line, piece) in pieces {
        let comment = piece.char_indices().find(|(i, c)| {
            *c == '#' && piece.get(..*i).is_none_or(|b| b.is_empty() || b.ends_with(char::is_whitespace))
        });
        let code = comment.map_or(piece.as_str(), |(i, _)| piece.get(..i).unwrap_or_default());
        for command in code.split(['|', ';', '&', '<', '>', '(', ')']) {
            if let Some(args) = program_args(command) {
                out.push((line, args));
            }
        }
    }
    out
}

/// One run of the binary checked against its help: `Ok` with the command path it names (empty
/// when it names none, or a placeholder such as `COMMAND`), or what is wrong.
fn check_invocation(args: &[String], cli: &mut Cli) -> Result<Vec<String>, String> {
    let top = cli.help(&[]).ok_or("`orchard-nav --help` failed")?;
    let mut i = 0;
    while let Some(a) = args.get(i).filter(|a| a.starts_with('-')) {
        if let Some(flag) = flag_name(a) {
            if !has_flag(&top, &flag) {
                return Err(format!("orchard-nav has no option {flag}"));
            }
            if takes_value(&top, &flag) && !a.contains('=') {
                i += 1;
            }
        }
        i += 1;
    }
    let mut path = Vec::new();
    let Some(command) = args.get(i).filter(|w| is_command_word(w)) else { return Ok(path) };
    if !listing(&top).contains(command) {
        return Err(format!("orchard-nav has no command `{command}`"));
    }
    path.push(command.clone());
    i += 1;
    let subcommands = cli.commands(&path);
    if !subcommands.is_empty() {
        match args.get(i) {
            Some(w) if is_command_word(w) => {
                if !subcommands.contains(w) {
                    return Err(format!("`orchard-nav {command}` has no subcommand `{w}`"));
                }
                path.push(w.clone());
                i += 1;
            }
            Some(w) if !w.starts_with('-') => return Ok(path),
            _ => {}
        }
    }
    let help = cli.help(&path).ok_or_else(|| format!("`orchard-nav {} --help` failed", path.join(" ")))?;
    for a in args.get(i..).unwrap_or_default() {
        if let Some(flag) = flag_name(a)
            && !has_flag(&help, &flag)
        {
            return Err(format!("`orchard-nav {}` has no option {flag}", path.join(" ")));
        }
    }
    Ok(path)
}

/// What is wrong with the commands a document writes, one line each.
fn check_commands(name: &str, text: &str, cli: &mut Cli) -> Vec<String> {
    invocations(&parse(text))
        .into_iter()
        .filter_map(|(line, args)| {
            check_invocation(&args, cli).err().map(|e| format!("{name}:{line}: `orchard-nav {}`: {e}", args.join(" ")))
        })
        .collect()
}

// ---------------------------------------------------------------------------------------------
// Configuration keys.

fn is_key(w: &str) -> bool {
    w.chars().next().is_some_and(|c| c.is_ascii_lowercase())
        && w.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
}

fn is_section(s: &str) -> bool {
    !s.is_empty() && s.split('.').all(is_key)
}

/// The keys `config.toml` documents, by section: each `key = value` under a section's header, set or
/// commented out, and each key of a comment's indented list (`#   key   what it is`).
fn documented_keys(config: &str) -> BTreeMap<String, BTreeSet<String>> {
    let mut out: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut section: Option<String> = None;
    for line in config.lines() {
        let t = line.trim();
        if let Some(s) = t.strip_prefix('[').and_then(|r| r.strip_suffix(']')) {
            out.entry(s.to_owned()).or_default();
            section = Some(s.to_owned());
            continue;
        }
        let Some(section) = &section else { continue };
        let (comment, body) = match t.strip_prefix('#') {
            Some(b) => (true, b),
            None => (false, t),
        };
        let word: String = body.trim_start().chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect();
        let Some(after) = body.trim_start().strip_prefix(word.as_str()).filter(|_| !word.is_empty()) else { continue };
        let assigned = after.trim_start().starts_with('=');
        let listed = comment && body.starts_with("  ") && after.starts_with("  ");
        if assigned || listed {
            out.entry(section.clone()).or_default().insert(word);
        }
    }
    out
}

/// `[section] key` or `[section] key = value`, as (section, key).
fn section_key(span: &str) -> Option<(String, String)> {
    let (section, rest) = span.strip_prefix('[')?.split_once("] ")?;
    let key = rest.split_once(" = ").map_or(rest, |(k, _)| k);
    (is_section(section) && is_key(key)).then(|| (section.to_owned(), key.to_owned()))
}

/// The cells of a table row (a pipe escaped with a backslash stays in its cell).
fn cells(row: &str) -> Vec<String> {
    let mut out = vec![String::new()];
    let mut escaped = false;
    for c in row.trim().chars() {
        if c == '|' && !escaped {
            out.push(String::new());
        } else if let Some(cell) = out.last_mut() {
            cell.push(c);
        }
        escaped = c == '\\';
    }
    if row.trim().starts_with('|') && !out.is_empty() {
        out.remove(0);
    }
    out
}

/// The configuration keys a document names: (line, section, key). `` `[section] key` `` anywhere;
/// in a table row whose first cell is `` `[section]` ``, each bare name in code in the other cells,
/// a `` `[section.table]` `` there moving the names after it into that table.
fn keys_named(md: &Markdown) -> Vec<(usize, String, String)> {
    let mut out = Vec::new();
    for p in &md.prose {
        for (start, _, text) in &p.spans {
            if let Some((section, key)) = section_key(text) {
                out.push((p.line_at(*start), section, key));
            }
        }
    }
    for (line, row) in &md.rows {
        let cells = cells(row);
        let Some(first) = cells.first() else { continue };
        let Some(section) =
            first.trim().strip_prefix("`[").and_then(|r| r.strip_suffix("]`")).filter(|s| is_section(s))
        else {
            continue;
        };
        for cell in cells.iter().skip(1) {
            let mut table = section.to_owned();
            let chars: Vec<char> = cell.chars().collect();
            for (_, _, text) in spans(&chars) {
                if let Some(inner) = text.strip_prefix('[').and_then(|r| r.strip_suffix(']')) {
                    if inner == section || inner.strip_prefix(section).is_some_and(|r| r.starts_with('.')) {
                        table = inner.to_owned();
                    }
                } else if is_key(&text) {
                    out.push((*line, table.clone(), text));
                }
            }
        }
    }
    out
}

/// What is wrong with the configuration keys a document names, one line each.
fn check_keys(name: &str, text: &str, documented: &BTreeMap<String, BTreeSet<String>>) -> Vec<String> {
    keys_named(&parse(text))
        .into_iter()
        .filter_map(|(line, section, key)| match documented.get(&section) {
            None => Some(format!("{name}:{line}: `[{section}] {key}`: config.toml has no section [{section}]")),
            Some(keys) if !keys.contains(&key) => {
                Some(format!("{name}:{line}: `[{section}] {key}`: config.toml documents no such key"))
            }
            Some(_) => None,
        })
        .collect()
}

// ---------------------------------------------------------------------------------------------
// Links.

/// The links of a document: (line, target), images included; code is not prose.
fn links(md: &Markdown) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    for p in &md.prose {
        let mut blank = p.text.clone();
        for (start, end, _) in &p.spans {
            for c in blank.get_mut(*start..*end).unwrap_or_default() {
                if *c != '\n' {
                    *c = ' ';
                }
            }
        }
        let mut i = 0;
        while let Some(c) = blank.get(i) {
            let opened = blank.get(..i).is_some_and(|b| b.contains(&'['));
            if *c == ']' && blank.get(i + 1) == Some(&'(') && opened {
                let rest = blank.get(i + 2..).unwrap_or_default();
                let end = rest.iter().position(|c| *c == ')' || c.is_whitespace()).unwrap_or(rest.len());
                let target: String = rest.get(..end).unwrap_or_default().iter().collect();
                out.push((p.line_at(i), target.trim_start_matches('<').trim_end_matches('>').to_owned()));
                i += 2 + end;
            } else {
                i += 1;
            }
        }
    }
    out
}

/// What is wrong with the relative links of `text`, the document at `file`, one line each.
fn check_links(name: &str, file: &Path, text: &str) -> Vec<String> {
    let md = parse(text);
    let dir = file.parent().unwrap_or(Path::new("."));
    let mut problems = Vec::new();
    for (line, target) in links(&md) {
        if ["http://", "https://", "mailto:"].iter().any(|s| target.starts_with(s)) {
            continue;
        }
        let (path, anchor) = match target.split_once('#') {
            Some((p, a)) => (p, Some(a)),
            None => (target.as_str(), None),
        };
        let problem = |what: &str| format!("{name}:{line}: ({target}): {what}");
        if path.is_empty() && anchor.is_none_or(str::is_empty) {
            problems.push(problem("an empty link"));
            continue;
        }
        if path.starts_with('/') {
            problems.push(problem("an absolute path; links are relative to the file they are in"));
            continue;
        }
        let heads = if path.is_empty() {
            anchors(&md)
        } else {
            let full = dir.join(path);
            if !full.exists() {
                problems.push(problem("no such file"));
                continue;
            }
            if anchor.is_none() {
                continue;
            }
            if full.extension().is_none_or(|e| e != "md") {
                problems.push(problem("an anchor into a file that is not Markdown"));
                continue;
            }
            match std::fs::read_to_string(&full) {
                Ok(t) => anchors(&parse(&t)),
                Err(e) => {
                    problems.push(problem(&format!("cannot be read: {e}")));
                    continue;
                }
            }
        };
        if let Some(anchor) = anchor.filter(|a| !heads.contains(*a)) {
            problems.push(problem(&format!("no heading with the anchor #{anchor}")));
        }
    }
    problems
}

// ---------------------------------------------------------------------------------------------

#[test]
fn the_shipped_config_loads() {
    let out = Command::new(env!("CARGO_BIN_EXE_orchard-nav"))
        .arg("check-config")
        .arg(root().join("config.toml"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn the_readme_and_the_guides_name_only_commands_keys_and_links_that_exist() {
    let config = std::fs::read_to_string(root().join("config.toml")).unwrap();
    let documented = documented_keys(&config);
    assert!(documented.get("localizer").is_some_and(|k| k.contains("rows") && k.len() > 30), "{documented:?}");
    assert!(documented.get("control").is_some_and(|k| k.contains("kp_lateral_mps_per_m")), "{documented:?}");
    let mut cli = Cli::new();
    let mut problems = Vec::new();
    let (mut commands, mut keys, mut links_seen) = (0, 0, 0);
    for (path, text) in documents() {
        let name = name_of(&path);
        problems.extend(check_commands(&name, &text, &mut cli));
        problems.extend(check_keys(&name, &text, &documented));
        problems.extend(check_links(&name, &path, &text));
        let md = parse(&text);
        commands += invocations(&md).len();
        keys += keys_named(&md).len();
        links_seen += links(&md).len();
    }
    assert!(problems.is_empty(), "{} problems:\n{}", problems.len(), problems.join("\n"));
    // Not held vacuously: the documents name commands, keys and links, and the parsers find them.
    println!("checked {commands} commands, {keys} configuration keys and {links_seen} links");
    assert!(commands > 50 && keys > 150 && links_seen > 40, "{commands} commands, {keys} keys, {links_seen} links");
}

#[test]
fn the_readme_names_every_command_of_the_binary() {
    let mut cli = Cli::new();
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let named: BTreeSet<String> = invocations(&parse(&readme))
        .into_iter()
        .filter_map(|(_, args)| check_invocation(&args, &mut cli).ok())
        .filter_map(|path| path.first().cloned())
        .collect();
    let mut all = cli.commands(&[]);
    all.remove("help");
    assert!(all.len() >= 14, "{all:?}");
    let missing: Vec<&String> = all.difference(&named).collect();
    assert!(missing.is_empty(), "the README has no example of {missing:?}");
}

#[test]
fn each_check_fails_on_a_planted_mistake() {
    let planted = r##"# Planted

Run `orchard-nav geo forward --zone 50` and `orchard-nav frobnicate --out x`.

```sh
orchard-nav --config sim.toml run --route r.geojson --no-such-flag   # --not-a-flag in a comment
printf 'lat,lon\n' | orchard-nav geo sideways
cargo run --release -- experiment --out out/experiment
```

Set `[control] max_pose_sigma95_m`, `[control] max_pose_sigma_95 = 0.3` and `[navigator] rows`.

| `[motor]` | `driver`, `transport_layer`; `[motor.safety]` `command_timeout_ms` |

See [the top](#planted), [the configuration](config.toml), [nothing](docs/no-such-file.md),
[a heading](README.md#no-such-heading), [a section](README.md#set-up) and [the web](https://example.invalid/x).
"##;
    let mut cli = Cli::new();
    let commands = check_commands("planted", planted, &mut cli);
    assert_eq!(commands.len(), 3, "{commands:#?}");
    assert!(commands.iter().any(|p| p.contains("no command `frobnicate`")), "{commands:#?}");
    assert!(commands.iter().any(|p| p.contains("`orchard-nav run` has no option --no-such-flag")), "{commands:#?}");
    assert!(commands.iter().any(|p| p.contains("`orchard-nav geo` has no subcommand `sideways`")), "{commands:#?}");

    let config = std::fs::read_to_string(root().join("config.toml")).unwrap();
    let keys = check_keys("planted", planted, &documented_keys(&config));
    assert_eq!(keys.len(), 3, "{keys:#?}");
    assert!(keys.iter().any(|p| p.contains("`[control] max_pose_sigma_95`: config.toml documents no such key")));
    assert!(keys.iter().any(|p| p.contains("`[navigator] rows`: config.toml has no section [navigator]")));
    assert!(keys.iter().any(|p| p.contains("`[motor] transport_layer`")), "{keys:#?}");

    let links = check_links("planted", &root().join("README.md"), planted);
    assert_eq!(links.len(), 2, "{links:#?}");
    assert!(links.iter().any(|p| p.contains("(docs/no-such-file.md): no such file")), "{links:#?}");
    assert!(links.iter().any(|p| p.contains("(README.md#no-such-heading): no heading")), "{links:#?}");
}

#[test]
fn slugs_are_githubs() {
    assert_eq!(slug("Gauss–Krüger projection vs PROJ"), "gausskrüger-projection-vs-proj");
    assert_eq!(slug("On the vehicle: `orchard-nav run`"), "on-the-vehicle-orchard-nav-run");
    assert_eq!(slug("The odometer's scale, and [a link](x.md)"), "the-odometers-scale-and-a-link");
    let md = parse("# A\n\n## A\n\n```\n# not a heading\n```\n");
    assert_eq!(anchors(&md), BTreeSet::from(["a".to_owned(), "a-1".to_owned()]));
}

#[test]
fn odd_input_is_reported_not_panicked_on() {
    let odd = [
        "",
        "`",
        "``",
        "```",
        "~~~\norchard-nav frob",
        "`[`",
        "[",
        "](",
        "[x](",
        "[]()",
        "[x](#)",
        "| `[` |",
        "| `[motor]` | `",
        "|",
        "||",
        "#",
        "# `",
        "####### seven",
        "orchard-nav",
        "`orchard-nav`",
        "`orchard-nav --config`",
        "`orchard-nav -- `",
        "`orchard-nav --`",
        "`cargo run --`",
        "`sudo`",
        "`=`",
        "`[a.]b`",
        "`[] x`",
        "`[a] `",
        "ü`ä`ö [ü](#ü) `orchard-nav ü`",
        "\\`x`",
        "1. `x`\n2.",
        "- `a\n- b`",
    ];
    let config = std::fs::read_to_string(root().join("config.toml")).unwrap();
    let documented = documented_keys(&config);
    let mut cli = Cli::new();
    for text in odd {
        let _ = check_commands("odd", text, &mut cli);
        let _ = check_keys("odd", text, &documented);
        let _ = check_links("odd", &root().join("README.md"), text);
        let _ = documented_keys(text);
    }
    assert_eq!(check_commands("odd", "```\norchard-nav frob", &mut cli).len(), 1);
}
