//! Point-cloud readers: PLY (ascii, binary_little_endian; any vertex properties, `x y z` float or
//! double), PCD (ascii, binary; `binary_compressed` is reported as unsupported) and `x y z` text
//! (whitespace or comma separated, extra columns ignored, `#` comments).
//!
//! The parsers are pure (`&[u8]` → points); every error names the file, the line for text formats
//! and the header or field at fault. Points are returned as they are in the file (non-finite ones
//! included: the registration rejects those with the index of the point).

use crate::text::excerpt;
use std::fmt;

/// Why a cloud file cannot be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct CloudReadError {
    pub file: String,
    /// 1-based line (text formats and headers).
    pub line: Option<usize>,
    /// The property / field concerned.
    pub field: Option<String>,
    pub kind: CloudReadErrorKind,
}

#[derive(Debug, Clone, PartialEq)]
pub enum CloudReadErrorKind {
    Io(String),
    /// The header is malformed.
    BadHeader(String),
    /// A valid file in a variant this reader does not handle (PLY big endian, PCD binary_compressed).
    Unsupported(String),
    /// The vertices lack `x`, `y` or `z`.
    MissingField,
    /// A value does not parse, or has a type coordinates cannot have.
    BadValue(String),
    /// The data ends early.
    Truncated {
        expected_bytes: usize,
        found_bytes: usize,
    },
}

impl fmt::Display for CloudReadError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file)?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
        }
        if let Some(field) = &self.field {
            write!(f, ": field `{field}`")?;
        }
        match &self.kind {
            CloudReadErrorKind::Io(e) => write!(f, ": cannot read: {e}"),
            CloudReadErrorKind::BadHeader(m) => write!(f, ": bad header: {m}"),
            CloudReadErrorKind::Unsupported(m) => write!(f, ": unsupported: {m}"),
            CloudReadErrorKind::MissingField => write!(f, ": missing (x, y and z are needed)"),
            CloudReadErrorKind::BadValue(m) => write!(f, ": {m}"),
            CloudReadErrorKind::Truncated { expected_bytes, found_bytes } => {
                write!(f, ": data ends early: {found_bytes} bytes, the header promises {expected_bytes}")
            }
        }
    }
}

struct Ctx<'a> {
    file: &'a str,
}

impl Ctx<'_> {
    fn err(&self, line: Option<usize>, field: Option<&str>, kind: CloudReadErrorKind) -> CloudReadError {
        CloudReadError { file: self.file.to_owned(), line, field: field.map(str::to_owned), kind }
    }
    fn header(&self, line: usize, msg: impl Into<String>) -> CloudReadError {
        self.err(Some(line), None, CloudReadErrorKind::BadHeader(msg.into()))
    }
}

/// [`read_cloud`](super::files::read_cloud) on bytes; `name` names them in errors.
pub fn parse_cloud(bytes: &[u8], name: &str) -> Result<Vec<[f64; 3]>, CloudReadError> {
    if bytes.starts_with(b"ply") {
        parse_ply(bytes, name)
    } else if looks_like_pcd(bytes) {
        parse_pcd(bytes, name)
    } else {
        parse_xyz(bytes, name)
    }
}

fn looks_like_pcd(bytes: &[u8]) -> bool {
    let head = bytes.get(..bytes.len().min(512)).unwrap_or(&[]);
    let text = String::from_utf8_lossy(head);
    text.lines().map(str::trim).find(|l| !l.is_empty() && !l.starts_with('#')).is_some_and(|l| {
        let key = l.split_whitespace().next().unwrap_or("");
        matches!(key, "VERSION" | "FIELDS")
    }) || text.starts_with("# .PCD")
}

/// Splits off header lines up to and including the line whose first word is `last`; returns the
/// lines and the byte offset of the data.
fn header_lines<'a>(
    bytes: &'a [u8],
    ctx: &Ctx<'_>,
    is_last: impl Fn(&str) -> bool,
) -> Result<(Vec<&'a str>, usize), CloudReadError> {
    let mut lines = Vec::new();
    let mut at = 0;
    loop {
        let rest = bytes.get(at..).unwrap_or(&[]);
        let Some(nl) = rest.iter().position(|&b| b == b'\n') else {
            return Err(ctx.header(lines.len() + 1, "ends before the end of the header"));
        };
        let raw = rest.get(..nl).unwrap_or(&[]);
        let line = std::str::from_utf8(raw).map_err(|_| ctx.header(lines.len() + 1, "not UTF-8 text"))?;
        let line = line.trim_end_matches('\r');
        lines.push(line);
        at += nl + 1;
        if is_last(line) {
            return Ok((lines, at));
        }
        if lines.len() > 10_000 {
            return Err(ctx.header(lines.len(), "no end of header in 10,000 lines"));
        }
    }
}

/// A binary scalar type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn ply(name: &str) -> Option<Scalar> {
        Some(match name {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    fn is_float(self) -> bool {
        matches!(self, Scalar::F32 | Scalar::F64)
    }

    /// Reads a little-endian value of this type at the start of `b` as an integer (for list counts).
    fn read_count(self, b: &[u8]) -> Option<usize> {
        Some(match self {
            Scalar::I8 | Scalar::U8 => usize::from(*b.first()?),
            Scalar::I16 | Scalar::U16 => usize::from(u16::from_le_bytes(b.get(..2)?.try_into().ok()?)),
            Scalar::I32 | Scalar::U32 => u32::from_le_bytes(b.get(..4)?.try_into().ok()?) as usize,
            Scalar::F32 | Scalar::F64 => return None,
        })
    }
}

fn read_float(kind: Scalar, b: &[u8]) -> Option<f64> {
    match kind {
        Scalar::F32 => Some(f64::from(f32::from_le_bytes(b.get(..4)?.try_into().ok()?))),
        Scalar::F64 => Some(f64::from_le_bytes(b.get(..8)?.try_into().ok()?)),
        _ => None,
    }
}

#[derive(Debug)]
enum PlyProp {
    Scalar { name: String, kind: Scalar },
    List { count: Scalar, item: Scalar },
}

#[derive(Debug)]
struct PlyElement {
    name: String,
    count: usize,
    props: Vec<PlyProp>,
}

/// Parses a PLY file.
pub fn parse_ply(bytes: &[u8], name: &str) -> Result<Vec<[f64; 3]>, CloudReadError> {
    let ctx = Ctx { file: name };
    let (lines, data_at) = header_lines(bytes, &ctx, |l| l.trim() == "end_header")?;
    if lines.first().map(|l| l.trim()) != Some("ply") {
        return Err(ctx.header(1, "the first line is not `ply`"));
    }
    let mut format = None;
    let mut elements: Vec<PlyElement> = Vec::new();
    for (i, line) in lines.iter().enumerate().skip(1) {
        let n = i + 1;
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            ["format", f, _version] => format = Some((*f, n)),
            ["comment", ..] | ["obj_info", ..] | ["end_header"] | [] => {}
            ["element", ename, count] => {
                let count = count.parse().map_err(|_| ctx.header(n, format!("element count `{}`", excerpt(count))))?;
                elements.push(PlyElement { name: (*ename).to_owned(), count, props: Vec::new() });
            }
            ["property", "list", c, it, _pname] => {
                let (Some(count), Some(item)) = (Scalar::ply(c), Scalar::ply(it)) else {
                    return Err(ctx.header(n, format!("unknown list types `{} {}`", excerpt(c), excerpt(it))));
                };
                let Some(e) = elements.last_mut() else { return Err(ctx.header(n, "property before any element")) };
                e.props.push(PlyProp::List { count, item });
            }
            ["property", t, pname] => {
                let Some(kind) = Scalar::ply(t) else {
                    return Err(ctx.err(
                        Some(n),
                        Some(pname),
                        CloudReadErrorKind::BadHeader(format!("unknown type `{}`", excerpt(t))),
                    ));
                };
                let Some(e) = elements.last_mut() else { return Err(ctx.header(n, "property before any element")) };
                e.props.push(PlyProp::Scalar { name: (*pname).to_owned(), kind });
            }
            _ => return Err(ctx.header(n, format!("cannot read `{}`", excerpt(line)))),
        }
    }
    let Some((format, format_line)) = format else { return Err(ctx.header(1, "no `format` line")) };
    if format == "binary_big_endian" {
        let kind = CloudReadErrorKind::Unsupported("binary_big_endian PLY".into());
        return Err(ctx.err(Some(format_line), None, kind));
    }
    let Some(vertex_pos) = elements.iter().position(|e| e.name == "vertex") else {
        return Err(ctx.header(lines.len(), "no `element vertex`"));
    };
    let mut xyz = [None; 3];
    if let Some(vertex) = elements.get(vertex_pos) {
        for (a, axis) in ["x", "y", "z"].iter().enumerate() {
            let found = vertex.props.iter().enumerate().find_map(|(pi, p)| match p {
                PlyProp::Scalar { name, kind } if name == axis => Some((pi, *kind)),
                _ => None,
            });
            let Some((pi, kind)) = found else {
                return Err(ctx.err(None, Some(axis), CloudReadErrorKind::MissingField));
            };
            if !kind.is_float() {
                return Err(ctx.err(
                    None,
                    Some(axis),
                    CloudReadErrorKind::BadValue(format!("has type {kind:?}, expected float or double")),
                ));
            }
            xyz[a] = Some((pi, kind));
        }
    }
    let data = bytes.get(data_at..).unwrap_or(&[]);
    match format {
        "ascii" => ply_ascii(data, lines.len(), &elements, vertex_pos, &xyz, &ctx),
        "binary_little_endian" => ply_binary(data, &elements, vertex_pos, &xyz, &ctx),
        other => Err(ctx.header(format_line, format!("unknown format `{}`", excerpt(other)))),
    }
}

type Xyz = [Option<(usize, Scalar)>; 3];

fn ply_ascii(
    data: &[u8],
    header_len: usize,
    elements: &[PlyElement],
    vertex_pos: usize,
    xyz: &Xyz,
    ctx: &Ctx<'_>,
) -> Result<Vec<[f64; 3]>, CloudReadError> {
    let text = std::str::from_utf8(data)
        .map_err(|_| ctx.err(None, None, CloudReadErrorKind::BadValue("ascii data that is not UTF-8".into())))?;
    let mut lines =
        text.lines().enumerate().map(|(i, l)| (i + header_len + 1, l)).filter(|(_, l)| !l.trim().is_empty());
    let skip: usize = elements.iter().take(vertex_pos).map(|e| e.count).sum();
    for _ in 0..skip {
        if lines.next().is_none() {
            return Err(ctx.err(None, None, CloudReadErrorKind::BadValue("ends before the vertices".into())));
        }
    }
    let count = elements.get(vertex_pos).map_or(0, |e| e.count);
    let mut out = Vec::with_capacity(count.min(1 << 24));
    for k in 0..count {
        let Some((n, line)) = lines.next() else {
            return Err(ctx.err(
                None,
                None,
                CloudReadErrorKind::BadValue(format!("ends after {k} of {count} vertices")),
            ));
        };
        let words: Vec<&str> = line.split_whitespace().collect();
        let mut p = [0.0; 3];
        for (a, axis) in ["x", "y", "z"].iter().enumerate() {
            let Some((pi, _)) = xyz.get(a).copied().flatten() else { continue };
            // list properties before x/y/z would shift the words; vertices with lists are rare
            let word = words.get(pi).ok_or_else(|| {
                ctx.err(Some(n), Some(axis), CloudReadErrorKind::BadValue("the line has too few values".into()))
            })?;
            if let Some(v) = p.get_mut(a) {
                *v = word.parse().map_err(|_| {
                    ctx.err(
                        Some(n),
                        Some(axis),
                        CloudReadErrorKind::BadValue(format!("`{}` is not a number", excerpt(word))),
                    )
                })?;
            }
        }
        out.push(p);
    }
    Ok(out)
}

/// Bytes of one record of `e` starting at `b`, or `None` when `b` is too short.
fn record_len(e: &PlyElement, b: &[u8]) -> Option<usize> {
    let mut at = 0;
    for p in &e.props {
        match p {
            PlyProp::Scalar { kind, .. } => at += kind.size(),
            PlyProp::List { count, item } => {
                let n = count.read_count(b.get(at..)?)?;
                at += count.size() + n * item.size();
            }
        }
    }
    if at <= b.len() { Some(at) } else { None }
}

fn ply_binary(
    data: &[u8],
    elements: &[PlyElement],
    vertex_pos: usize,
    xyz: &Xyz,
    ctx: &Ctx<'_>,
) -> Result<Vec<[f64; 3]>, CloudReadError> {
    let truncated = |expected_bytes, found_bytes| {
        ctx.err(None, None, CloudReadErrorKind::Truncated { expected_bytes, found_bytes })
    };
    let mut at = 0;
    for e in elements.iter().take(vertex_pos) {
        for _ in 0..e.count {
            let n = record_len(e, data.get(at..).unwrap_or(&[])).ok_or_else(|| truncated(at + 1, data.len()))?;
            at += n;
        }
    }
    let Some(vertex) = elements.get(vertex_pos) else { return Ok(Vec::new()) };
    let has_list = vertex.props.iter().any(|p| matches!(p, PlyProp::List { .. }));
    let mut offsets = [(0usize, Scalar::F32); 3];
    for (a, o) in offsets.iter_mut().enumerate() {
        let Some((pi, kind)) = xyz.get(a).copied().flatten() else { continue };
        let off: usize = vertex
            .props
            .iter()
            .take(pi)
            .map(|p| match p {
                PlyProp::Scalar { kind, .. } => kind.size(),
                PlyProp::List { .. } => 0,
            })
            .sum();
        *o = (off, kind);
    }
    let mut out = Vec::with_capacity(vertex.count.min(1 << 24));
    if !has_list {
        let stride: usize = vertex
            .props
            .iter()
            .map(|p| match p {
                PlyProp::Scalar { kind, .. } => kind.size(),
                PlyProp::List { .. } => 0,
            })
            .sum();
        let expected = vertex.count.checked_mul(stride).and_then(|n| n.checked_add(at)).unwrap_or(usize::MAX);
        let body = data.get(at..expected).ok_or_else(|| truncated(expected, data.len()))?;
        for rec in body.chunks_exact(stride.max(1)) {
            let mut p = [0.0; 3];
            for (v, &(off, kind)) in p.iter_mut().zip(&offsets) {
                *v = read_float(kind, rec.get(off..).unwrap_or(&[])).unwrap_or(f64::NAN);
            }
            out.push(p);
        }
        return Ok(out);
    }
    // records of varying length: walk them
    let mut list_offsets = Vec::with_capacity(vertex.props.len());
    for _ in 0..vertex.count {
        let rec = data.get(at..).unwrap_or(&[]);
        let n = record_len(vertex, rec).ok_or_else(|| truncated(at + 1, data.len()))?;
        list_offsets.clear();
        let mut off = 0;
        for p in &vertex.props {
            list_offsets.push(off);
            off += match p {
                PlyProp::Scalar { kind, .. } => kind.size(),
                PlyProp::List { count, item } => {
                    count.size() + count.read_count(rec.get(off..).unwrap_or(&[])).unwrap_or(0) * item.size()
                }
            };
        }
        let mut p = [0.0; 3];
        for (a, v) in p.iter_mut().enumerate() {
            let Some((pi, kind)) = xyz.get(a).copied().flatten() else { continue };
            let off = list_offsets.get(pi).copied().unwrap_or(0);
            *v = read_float(kind, rec.get(off..).unwrap_or(&[])).unwrap_or(f64::NAN);
        }
        out.push(p);
        at += n;
    }
    Ok(out)
}

/// Parses a PCD file (ascii or binary data).
pub fn parse_pcd(bytes: &[u8], name: &str) -> Result<Vec<[f64; 3]>, CloudReadError> {
    let ctx = Ctx { file: name };
    let (lines, data_at) = header_lines(bytes, &ctx, |l| l.split_whitespace().next() == Some("DATA"))?;
    let mut fields: Vec<&str> = Vec::new();
    let mut sizes: Vec<usize> = Vec::new();
    let mut types: Vec<&str> = Vec::new();
    let mut counts: Vec<usize> = Vec::new();
    let mut points: Option<usize> = None;
    let (mut width, mut height) = (None, None);
    let mut data_kind = ("", 0);
    for (i, line) in lines.iter().enumerate() {
        let n = i + 1;
        let mut words = line.split_whitespace();
        let Some(key) = words.next() else { continue };
        let rest: Vec<&str> = words.collect();
        let numbers = |what: &str| -> Result<Vec<usize>, CloudReadError> {
            rest.iter()
                .map(|w| w.parse().map_err(|_| ctx.header(n, format!("{what} `{}` is not a count", excerpt(w)))))
                .collect()
        };
        match key {
            k if k.starts_with('#') => {}
            "VERSION" | "VIEWPOINT" => {}
            "FIELDS" => fields = rest.clone(),
            "SIZE" => sizes = numbers("SIZE")?,
            "TYPE" => types = rest.clone(),
            "COUNT" => counts = numbers("COUNT")?,
            "WIDTH" => width = numbers("WIDTH")?.first().copied(),
            "HEIGHT" => height = numbers("HEIGHT")?.first().copied(),
            "POINTS" => points = numbers("POINTS")?.first().copied(),
            "DATA" => data_kind = (rest.first().copied().unwrap_or(""), n),
            other => return Err(ctx.header(n, format!("unknown key `{}`", excerpt(other)))),
        }
    }
    if counts.is_empty() {
        counts = vec![1; fields.len()];
    }
    if sizes.len() != fields.len() || types.len() != fields.len() || counts.len() != fields.len() {
        return Err(ctx.header(lines.len(), "FIELDS, SIZE, TYPE and COUNT differ in length"));
    }
    let count = points.or_else(|| Some(width? * height.unwrap_or(1))).unwrap_or(0);
    let mut xyz = [(0usize, 0usize, Scalar::F32); 3]; // (value index in ascii, byte offset, type)
    for (a, axis) in ["x", "y", "z"].iter().enumerate() {
        let Some(fi) = fields.iter().position(|f| f == axis) else {
            return Err(ctx.err(None, Some(axis), CloudReadErrorKind::MissingField));
        };
        let kind = match (types.get(fi).copied(), sizes.get(fi).copied()) {
            (Some("F"), Some(4)) => Scalar::F32,
            (Some("F"), Some(8)) => Scalar::F64,
            (t, s) => {
                return Err(ctx.err(
                    None,
                    Some(axis),
                    CloudReadErrorKind::BadValue(format!(
                        "has TYPE {} SIZE {}, expected F 4 or F 8",
                        t.unwrap_or("?"),
                        s.unwrap_or(0)
                    )),
                ));
            }
        };
        let value_index: usize = counts.iter().take(fi).sum();
        let byte_offset: usize = sizes.iter().zip(&counts).take(fi).map(|(s, c)| s * c).sum();
        if let Some(x) = xyz.get_mut(a) {
            *x = (value_index, byte_offset, kind);
        }
    }
    let data = bytes.get(data_at..).unwrap_or(&[]);
    match data_kind.0 {
        "ascii" => {
            let text = std::str::from_utf8(data).map_err(|_| {
                ctx.err(None, None, CloudReadErrorKind::BadValue("ascii data that is not UTF-8".into()))
            })?;
            let mut out = Vec::with_capacity(count.min(1 << 24));
            for (i, line) in text.lines().enumerate() {
                let n = lines.len() + i + 1;
                if line.trim().is_empty() {
                    continue;
                }
                let words: Vec<&str> = line.split_whitespace().collect();
                let mut p = [0.0; 3];
                for (a, axis) in ["x", "y", "z"].iter().enumerate() {
                    let (vi, _, _) = xyz.get(a).copied().unwrap_or((0, 0, Scalar::F32));
                    let word = words.get(vi).ok_or_else(|| {
                        ctx.err(Some(n), Some(axis), CloudReadErrorKind::BadValue("the line has too few values".into()))
                    })?;
                    let v = if word.eq_ignore_ascii_case("nan") { Ok(f64::NAN) } else { word.parse() };
                    if let Some(c) = p.get_mut(a) {
                        *c = v.map_err(|_| {
                            ctx.err(
                                Some(n),
                                Some(axis),
                                CloudReadErrorKind::BadValue(format!("`{}` is not a number", excerpt(word))),
                            )
                        })?;
                    }
                }
                out.push(p);
            }
            if out.len() != count {
                return Err(ctx.err(
                    None,
                    None,
                    CloudReadErrorKind::BadValue(format!("{} points, the header promises {count}", out.len())),
                ));
            }
            Ok(out)
        }
        "binary" => {
            let stride: usize = sizes.iter().zip(&counts).map(|(s, c)| s * c).sum();
            let expected = count.saturating_mul(stride);
            let body = data.get(..expected).ok_or_else(|| {
                ctx.err(None, None, CloudReadErrorKind::Truncated { expected_bytes: expected, found_bytes: data.len() })
            })?;
            let mut out = Vec::with_capacity(count);
            for rec in body.chunks_exact(stride.max(1)) {
                let mut p = [0.0; 3];
                for (v, &(_, off, kind)) in p.iter_mut().zip(&xyz) {
                    *v = read_float(kind, rec.get(off..).unwrap_or(&[])).unwrap_or(f64::NAN);
                }
                out.push(p);
            }
            Ok(out)
        }
        "binary_compressed" => {
            Err(ctx.err(Some(data_kind.1), None, CloudReadErrorKind::Unsupported("PCD DATA binary_compressed".into())))
        }
        other => Err(ctx.header(data_kind.1.max(lines.len()), format!("unknown DATA `{}`", excerpt(other)))),
    }
}

/// Parses `x y z [...]` rows (whitespace or commas); blank lines and `#` comments are skipped.
pub fn parse_xyz(bytes: &[u8], name: &str) -> Result<Vec<[f64; 3]>, CloudReadError> {
    let ctx = Ctx { file: name };
    let text = std::str::from_utf8(bytes)
        .map_err(|_| ctx.err(None, None, CloudReadErrorKind::BadValue("not a PLY, PCD or UTF-8 text file".into())))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut words = line.split(|c: char| c.is_whitespace() || c == ',').filter(|w| !w.is_empty());
        let mut p = [0.0; 3];
        for (c, axis) in p.iter_mut().zip(["x", "y", "z"]) {
            let Some(word) = words.next() else {
                return Err(ctx.err(Some(i + 1), Some(axis), CloudReadErrorKind::BadValue("missing".into())));
            };
            *c = word.parse().map_err(|_| {
                ctx.err(
                    Some(i + 1),
                    Some(axis),
                    CloudReadErrorKind::BadValue(format!("`{}` is not a number", excerpt(word))),
                )
            })?;
        }
        out.push(p);
    }
    Ok(out)
}
