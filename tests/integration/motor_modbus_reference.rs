//! Our Modbus RTU codec against pymodbus: every frame of `fixtures/motor/modbus_pymodbus.txt` (built
//! by pymodbus 3.16.1, see `tools/motor_modbus_reference.py`) must be what we encode for the same
//! message, byte for byte, and must decode to that message.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use orchard_nav::motor::zlac8015d::{Direction, Registers, Request, Response, RtuFramer};
use std::collections::HashMap;
use std::path::Path;

struct Case {
    line: usize,
    direction: String,
    kind: String,
    fields: HashMap<String, String>,
    bytes: Vec<u8>,
}

fn cases() -> Vec<Case> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/motor/modbus_pymodbus.txt");
    let text = std::fs::read_to_string(path).unwrap();
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.starts_with('#') || line.trim().is_empty() {
            continue;
        }
        let (head, hex) = line.split_once(" : ").unwrap();
        let mut words = head.split_whitespace();
        let direction = words.next().unwrap().to_owned();
        let kind = words.next().unwrap().to_owned();
        let fields = words.map(|w| w.split_once('=').unwrap()).map(|(k, v)| (k.to_owned(), v.to_owned())).collect();
        let bytes = hex.split_whitespace().map(|b| u8::from_str_radix(b, 16).unwrap()).collect();
        out.push(Case { line: i + 1, direction, kind, fields, bytes });
    }
    out
}

fn num<T: std::str::FromStr>(c: &Case, key: &str) -> T
where
    T::Err: std::fmt::Debug,
{
    c.fields[key].parse().unwrap()
}

fn values(c: &Case) -> Registers {
    let v: Vec<u16> = c.fields["values"].split(',').map(|v| v.parse().unwrap()).collect();
    Registers::new(&v).unwrap()
}

enum Message {
    Request(Request),
    Response(Response),
}

fn message(c: &Case) -> Message {
    let slave = num(c, "slave");
    match (c.direction.as_str(), c.kind.as_str()) {
        ("request", "read_holding") => {
            Message::Request(Request::ReadHolding { slave, address: num(c, "address"), count: num(c, "count") })
        }
        ("request", "write_single") => {
            Message::Request(Request::WriteSingle { slave, address: num(c, "address"), value: num(c, "value") })
        }
        ("request", "write_multiple") => {
            Message::Request(Request::WriteMultiple { slave, address: num(c, "address"), values: values(c) })
        }
        ("response", "read_holding") => Message::Response(Response::ReadHolding { slave, values: values(c) }),
        ("response", "write_single") => {
            Message::Response(Response::WriteSingle { slave, address: num(c, "address"), value: num(c, "value") })
        }
        ("response", "write_multiple") => {
            Message::Response(Response::WriteMultiple { slave, address: num(c, "address"), count: num(c, "count") })
        }
        ("response", "exception") => {
            Message::Response(Response::Exception { slave, function: num(c, "function"), code: num(c, "code") })
        }
        other => panic!("line {}: unknown case {other:?}", c.line),
    }
}

#[test]
fn every_pymodbus_frame_is_what_we_encode_and_decodes_to_its_message() {
    let cases = cases();
    assert!(cases.len() >= 316, "{} cases", cases.len());
    let mut kinds = HashMap::new();
    for c in &cases {
        let mut ours = Vec::new();
        match message(c) {
            Message::Request(r) => {
                r.encode(&mut ours);
                assert_eq!(Request::decode(&c.bytes), Ok(r), "line {}", c.line);
            }
            Message::Response(r) => {
                r.encode(&mut ours);
                assert_eq!(Response::decode(&c.bytes), Ok(r), "line {}", c.line);
            }
        }
        assert_eq!(ours, c.bytes, "line {}: our bytes differ from pymodbus's", c.line);
        *kinds.entry((c.direction.clone(), c.kind.clone())).or_insert(0) += 1;
    }
    // all seven shapes are covered, several times each
    assert_eq!(kinds.len(), 7, "{kinds:?}");
    assert!(kinds.values().all(|&n| n >= 20), "{kinds:?}");
    println!("pymodbus agreement: {} frames, {kinds:?}", cases.len());
}

#[test]
fn the_framer_cuts_the_whole_pymodbus_stream_into_its_frames() {
    for direction in [Direction::Request, Direction::Response] {
        let name = if direction == Direction::Request { "request" } else { "response" };
        let frames: Vec<Vec<u8>> = cases().into_iter().filter(|c| c.direction == name).map(|c| c.bytes).collect();
        let stream: Vec<u8> = frames.concat();
        let mut framer = RtuFramer::new(direction);
        let mut got = Vec::new();
        for chunk in stream.chunks(7) {
            framer.push(chunk, |f| got.push(f.unwrap().to_vec()));
        }
        assert_eq!(got, frames, "{name}s");
    }
}
