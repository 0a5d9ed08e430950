//! The KEYA frames of `fixtures/motor/keya_can_frames.txt` (the documented examples of `docs/specs/motor.md`):
//! each decodes to the message its comment names, and re-encodes to the same bytes.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use orchard_nav::motor::can::{CanFrame, CanId};
use orchard_nav::motor::keya::{
    Channel, Command, DualFaults, FromDriver, Heartbeat, HeartbeatLayout, Message, Query, Reply, SingleFaults,
    SpeedEncoding, Telemetry,
};
use orchard_nav::motor::machine::{Event, Heard, Protocol};
use orchard_nav::motor::protocol::{CommandScale, KeyaProtocol};
use orchard_nav::motor::{MotorConfig, Side};
use orchard_nav::msg::ChannelReport;
use std::path::Path;

struct Line {
    section: usize,
    tx: bool,
    frame: CanFrame,
    comment: String,
}

fn lines() -> Vec<Line> {
    let text =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/motor/keya_can_frames.txt"))
            .unwrap();
    let mut section = 0;
    let mut out = Vec::new();
    for line in text.lines() {
        if line.starts_with("# ---") {
            section += 1;
            continue;
        }
        if line.starts_with('#') || line.trim().is_empty() {
            continue;
        }
        let (data, comment) = line.split_once('#').unwrap();
        let words: Vec<&str> = data.split_whitespace().collect();
        let id = u32::from_str_radix(words[1], 16).unwrap();
        let bytes: Vec<u8> = words[2..].iter().map(|b| u8::from_str_radix(b, 16).unwrap()).collect();
        let frame = CanFrame::new(CanId::extended(id).unwrap(), &bytes).unwrap();
        out.push(Line { section, tx: words[0] == "TX", frame, comment: comment.trim().to_owned() });
    }
    out
}

#[test]
fn every_documented_frame_decodes_to_its_meaning_and_back() {
    use Channel::{A, B};
    let want = [
        Message::Command(Command::Enable(A)),
        Message::Command(Command::Enable(B)),
        Message::Command(Command::Disable(A)),
        Message::Command(Command::Disable(B)),
        Message::Reply(Reply::WriteAck { index: 0x200D }),
        Message::Command(Command::SetSpeed(A, 1000)),
        Message::Command(Command::SetSpeed(A, -1000)),
        Message::Command(Command::SetTorque(A, 0)),
        Message::Command(Command::SetPosition(A, 0)),
        Message::Command(Command::Query(Query::Current)),
        Message::Command(Command::Query(Query::Faults)),
        Message::Command(Command::Query(Query::Speed)),
        Message::Command(Command::Query(Query::BusVoltage)),
        Message::Command(Command::Query(Query::Temperature)),
        Message::Command(Command::Query(Query::Position)),
        Message::Command(Command::Query(Query::Version)),
        Message::Reply(Reply::Value { index: 0x2112, subindex: 1, data: [0x00, 0x11, 0x08, 0x11] }),
        // KY170, older (word-swapped) speed layout
        Message::Command(Command::Enable(A)),
        Message::Command(Command::Disable(A)),
        Message::Command(Command::SetSpeed(A, -1000)),
        Message::Command(Command::SetSpeed(A, 1000)),
        Message::Command(Command::SetSpeed(A, -500)),
        Message::Command(Command::SetSpeed(A, 500)),
        Message::Reply(Reply::WriteAck { index: 0x2000 }),
        Message::Reply(Reply::WriteAck { index: 0x200C }),
        Message::Reply(Reply::WriteAck { index: 0x200D }),
        // KY170 heartbeats
        Message::Heartbeat(Heartbeat::Single { angle: 0, speed: 0, current: 0, faults: SingleFaults(0x0001) }),
        Message::Heartbeat(Heartbeat::Single { angle: 0xA7CE, speed: -60, current: -1, faults: SingleFaults(0) }),
    ];
    let lines = lines();
    assert_eq!(lines.len(), want.len());
    for (line, want) in lines.iter().zip(want) {
        let (encoding, layout) = match line.section {
            1 => (SpeedEncoding::Be32, HeartbeatLayout::Dual),
            2 => (SpeedEncoding::WordSwapped, HeartbeatLayout::Single),
            _ => (SpeedEncoding::Be32, HeartbeatLayout::Single),
        };
        let got = Message::from_frame(&line.frame, 1, encoding, layout).unwrap();
        assert_eq!(got, want, "{}", line.comment);
        assert_eq!(line.tx, matches!(got, Message::Command(_)), "{}: direction", line.comment);
        let again = match got {
            Message::Command(c) => c.to_frame(1, encoding),
            Message::Reply(r) => r.to_frame(1),
            Message::Heartbeat(h) => h.to_frame(1),
        };
        assert_eq!(again, line.frame, "{}: re-encoded", line.comment);
    }
}

#[test]
fn the_documented_speed_examples_are_300_rpm_on_a_3000_rpm_motor() {
    let scale = CommandScale { rated_rpm: 3000.0, full_scale: 10_000 };
    let speeds: Vec<f64> = lines()
        .iter()
        .filter(|l| l.section == 1)
        .filter_map(|l| match Command::from_frame(&l.frame, 1, SpeedEncoding::Be32) {
            Ok(Command::SetSpeed(_, v)) => Some(scale.rpm(v)),
            _ => None,
        })
        .collect();
    assert_eq!(speeds, vec![300.0, -300.0]);
    assert_eq!(scale.raw(300.0), 1000);
}

#[test]
fn the_documented_fault_reply_stops_both_sides() {
    let fault = lines().into_iter().find(|l| l.comment.starts_with("fault reply")).unwrap();
    let FromDriver::Reply(reply) = FromDriver::from_frame(&fault.frame, 1, HeartbeatLayout::Dual).unwrap() else {
        panic!()
    };
    assert_eq!(
        reply.telemetry(SpeedEncoding::Be32),
        Some(Telemetry::Faults { a: DualFaults(0x0011), b: DualFaults(0x0811) })
    );
    let protocol = KeyaProtocol::from_config(&MotorConfig::default());
    let mut events = Vec::new();
    let heard = protocol.interpret(&fault.frame, Some(&Command::Query(Query::Faults)), &mut events);
    assert_eq!(heard, Heard::Answer);
    assert_eq!(
        events,
        vec![
            Event::Report(Side::Left, ChannelReport { enabled: Some(false), fault: true, word: 0x0011 }),
            Event::Report(Side::Right, ChannelReport { enabled: Some(false), fault: true, word: 0x0811 }),
        ]
    );
}
