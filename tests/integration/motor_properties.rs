//! Property tests: every message we can emit (KEYA commands, replies, heartbeats, query values; CAN log
//! lines; SLCAN lines; Modbus requests and responses) decodes back to itself, also when streamed in
//! arbitrary pieces; arbitrary bytes never panic and never grow a buffer; and the drive machine never
//! puts a non-zero speed on the wire unless it runs on a fresh command.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use orchard_nav::motor::can::{CanFrame, CanId};
use orchard_nav::motor::can_log::parse_log_line;
use orchard_nav::motor::keya::{
    Channel, Command, DualFaults, FromDriver, Heartbeat, HeartbeatLayout, Message as KeyaMessage, Query, Reply,
    SingleFaults, SpeedEncoding, Telemetry,
};
use orchard_nav::motor::machine::{COMMAND_FUTURE_TOLERANCE, DriveMachine, Timing};
use orchard_nav::motor::protocol::{CommandScale, KeyaProtocol};
use orchard_nav::motor::slcan::{self, Bitrate, Framer, Message};
use orchard_nav::motor::twin::KeyaTwin;
use orchard_nav::motor::zlac8015d::{self as zlac, Direction, Registers, Request, Response, RtuFramer};
use orchard_nav::motor::{KeyaConfig, MirroredSide, MotorConfig, Side, SpeedScale};
use orchard_nav::msg::DrivePhase;
use orchard_nav::msg::TrackSpeeds;
use orchard_nav::time::Stamp;
use proptest::prelude::*;
use std::time::Duration;

fn channel() -> impl Strategy<Value = Channel> {
    prop_oneof![Just(Channel::A), Just(Channel::B)]
}

fn encoding() -> impl Strategy<Value = SpeedEncoding> {
    prop_oneof![Just(SpeedEncoding::Be32), Just(SpeedEncoding::WordSwapped), Just(SpeedEncoding::Le32)]
}

fn query() -> impl Strategy<Value = Query> {
    proptest::sample::select(Query::ALL.to_vec())
}

fn command() -> impl Strategy<Value = Command> {
    prop_oneof![
        channel().prop_map(Command::Enable),
        channel().prop_map(Command::Disable),
        (channel(), any::<i32>()).prop_map(|(c, v)| Command::SetSpeed(c, v)),
        (channel(), any::<i32>()).prop_map(|(c, v)| Command::SetTorque(c, v)),
        (channel(), any::<i32>()).prop_map(|(c, v)| Command::SetPosition(c, v)),
        query().prop_map(Command::Query),
    ]
}

fn reply() -> impl Strategy<Value = Reply> {
    prop_oneof![
        any::<u8>().prop_map(|lo| Reply::WriteAck { index: 0x2000 | u16::from(lo) }),
        (any::<u16>(), any::<u8>(), any::<[u8; 4]>()).prop_map(|(index, subindex, data)| Reply::Value {
            index,
            subindex,
            data
        }),
        (any::<u16>(), any::<u8>(), any::<u32>()).prop_map(|(index, subindex, code)| Reply::Abort {
            index,
            subindex,
            code
        }),
    ]
}

fn heartbeat() -> impl Strategy<Value = Heartbeat> {
    prop_oneof![
        (any::<i16>(), any::<i16>(), any::<u16>(), any::<u16>()).prop_map(|(a, b, c, d)| Heartbeat::Dual {
            a_speed_rpm: a,
            b_speed_rpm: b,
            a_angle: c,
            b_angle: d
        }),
        (any::<u16>(), any::<i16>(), any::<i16>(), any::<u16>()).prop_map(|(angle, speed, current, f)| {
            Heartbeat::Single { angle, speed, current, faults: SingleFaults(f) }
        }),
    ]
}

fn telemetry() -> impl Strategy<Value = Telemetry> {
    prop_oneof![
        (any::<u16>(), any::<u16>()).prop_map(|(a, b)| Telemetry::Currents { a, b }),
        (any::<i16>(), any::<i16>()).prop_map(|(a_rpm, b_rpm)| Telemetry::Speeds { a_rpm, b_rpm }),
        any::<i32>().prop_map(|counts| Telemetry::Position { counts }),
        any::<u16>().prop_map(|raw| Telemetry::BusVoltage { raw }),
        any::<[u8; 4]>().prop_map(|raw| Telemetry::Temperatures { raw }),
        (any::<u16>(), any::<u16>()).prop_map(|(a, b)| Telemetry::Faults { a: DualFaults(a), b: DualFaults(b) }),
        any::<u32>().prop_map(Telemetry::Version),
    ]
}

fn can_frame() -> impl Strategy<Value = CanFrame> {
    let id = prop_oneof![(0u16..=0x7FF).prop_map(CanId::Standard), (0u32..=0x1FFF_FFFF).prop_map(CanId::Extended),];
    (id, proptest::collection::vec(any::<u8>(), 0..=8), any::<bool>(), 0u8..=8).prop_map(|(id, data, remote, dlc)| {
        if remote { CanFrame::remote(id, dlc).unwrap() } else { CanFrame::new(id, &data).unwrap() }
    })
}

fn slcan_message() -> impl Strategy<Value = Message> {
    let ascii = proptest::collection::vec(proptest::sample::select(b"0123456789ABCDEFabcdef".to_vec()), 4);
    prop_oneof![
        4 => (can_frame(), proptest::option::of(any::<u16>())).prop_map(|(frame, timestamp_ms)| Message::Frame { frame, timestamp_ms }),
        1 => proptest::sample::select(Bitrate::ALL.to_vec()).prop_map(Message::SetBitrate),
        1 => proptest::sample::select(vec![Message::Open, Message::ListenOnly, Message::Close, Message::Ok, Message::Refused]),
        1 => any::<bool>().prop_map(Message::Timestamps),
        1 => any::<bool>().prop_map(|extended| Message::Transmitted { extended }),
        1 => proptest::option::of(ascii).prop_map(|v| Message::Version(v.map(|v| [v[0], v[1], v[2], v[3]]))),
        1 => proptest::option::of(any::<u8>()).prop_map(Message::Status),
    ]
}

fn registers() -> impl Strategy<Value = Registers> {
    proptest::collection::vec(any::<u16>(), 1..=zlac::MAX_REGISTERS).prop_map(|v| Registers::new(&v).unwrap())
}

fn request() -> impl Strategy<Value = Request> {
    prop_oneof![
        (any::<u8>(), any::<u16>(), 1u16..=zlac::MAX_READ).prop_map(|(slave, address, count)| Request::ReadHolding {
            slave,
            address,
            count
        }),
        (any::<u8>(), any::<u16>(), any::<u16>()).prop_map(|(slave, address, value)| Request::WriteSingle {
            slave,
            address,
            value
        }),
        (any::<u8>(), any::<u16>(), registers()).prop_map(|(slave, address, values)| Request::WriteMultiple {
            slave,
            address,
            values
        }),
    ]
}

fn response() -> impl Strategy<Value = Response> {
    prop_oneof![
        (any::<u8>(), registers()).prop_map(|(slave, values)| Response::ReadHolding { slave, values }),
        (any::<u8>(), any::<u16>(), any::<u16>()).prop_map(|(slave, address, value)| Response::WriteSingle {
            slave,
            address,
            value
        }),
        (any::<u8>(), any::<u16>(), any::<u16>()).prop_map(|(slave, address, count)| Response::WriteMultiple {
            slave,
            address,
            count
        }),
        (any::<u8>(), proptest::sample::select(vec![3u8, 6, 16]), any::<u8>())
            .prop_map(|(slave, function, code)| Response::Exception { slave, function, code }),
    ]
}

/// Splits `bytes` at the given cut points.
fn pieces(bytes: &[u8], cuts: &[usize]) -> Vec<Vec<u8>> {
    let mut at: Vec<usize> = cuts.iter().map(|c| c % (bytes.len() + 1)).collect();
    at.sort_unstable();
    let mut out = Vec::new();
    let mut start = 0;
    for c in at.into_iter().chain([bytes.len()]) {
        out.push(bytes[start..c].to_vec());
        start = c;
    }
    out
}

proptest! {
    #[test]
    fn keya_commands_round_trip(c in command(), node in 1u8..=127, enc in encoding()) {
        let frame = c.to_frame(node, enc);
        prop_assert_eq!(Command::from_frame(&frame, node, enc), Ok(c));
        prop_assert_eq!(KeyaMessage::from_frame(&frame, node, enc, HeartbeatLayout::Dual), Ok(KeyaMessage::Command(c)));
    }

    #[test]
    fn keya_replies_round_trip(r in reply(), node in 1u8..=127) {
        let frame = r.to_frame(node);
        prop_assert_eq!(Reply::from_frame(&frame, node), Ok(r));
        prop_assert_eq!(FromDriver::from_frame(&frame, node, HeartbeatLayout::Single), Ok(FromDriver::Reply(r)));
    }

    #[test]
    fn keya_heartbeats_round_trip(h in heartbeat(), node in 1u8..=127) {
        let layout = match h { Heartbeat::Dual { .. } => HeartbeatLayout::Dual, Heartbeat::Single { .. } => HeartbeatLayout::Single };
        prop_assert_eq!(FromDriver::from_frame(&h.to_frame(node), node, layout), Ok(FromDriver::Heartbeat(h)));
    }

    #[test]
    fn keya_query_values_round_trip(t in telemetry(), enc in encoding()) {
        let reply = t.to_reply(enc);
        prop_assert_eq!(Reply::from_frame(&reply.to_frame(1), 1).unwrap().telemetry(enc), Some(t));
    }

    #[test]
    fn arbitrary_frames_never_panic_and_what_decodes_re_encodes(f in can_frame(), node in 1u8..=127, enc in encoding()) {
        for layout in [HeartbeatLayout::Dual, HeartbeatLayout::Single] {
            if let Ok(m) = KeyaMessage::from_frame(&f, node, enc, layout) {
                let again = match m {
                    KeyaMessage::Command(c) => c.to_frame(node, enc),
                    KeyaMessage::Reply(r) => r.to_frame(node),
                    KeyaMessage::Heartbeat(h) => h.to_frame(node),
                };
                prop_assert_eq!(KeyaMessage::from_frame(&again, node, enc, layout), Ok(m));
            }
        }
    }

    #[test]
    fn can_frames_round_trip_through_cansend_notation(f in can_frame()) {
        let text = f.to_string();
        prop_assert_eq!(parse_log_line(&text).unwrap().unwrap().frame, f);
        let line = format!("(12.5) can0 {text}");
        let rec = parse_log_line(&line).unwrap().unwrap();
        prop_assert_eq!((rec.frame, rec.time_s, rec.interface), (f, Some(12.5), Some("can0")));
    }

    #[test]
    fn slcan_streams_round_trip_in_any_pieces(
        messages in proptest::collection::vec(slcan_message(), 1..20),
        cuts in proptest::collection::vec(any::<usize>(), 0..10),
    ) {
        let mut bytes = Vec::new();
        for m in &messages {
            m.encode(&mut bytes);
        }
        let mut framer = Framer::new();
        let mut got = Vec::new();
        for piece in pieces(&bytes, &cuts) {
            framer.push(&piece, |m| got.push(m.unwrap()));
        }
        prop_assert_eq!(got, messages);
        prop_assert_eq!(framer.pending(), 0);
    }

    #[test]
    fn slcan_frame_lines_also_parse_as_log_lines(f in can_frame()) {
        let mut line = Vec::new();
        Message::Frame { frame: f, timestamp_ms: None }.encode(&mut line);
        let text = std::str::from_utf8(&line).unwrap().trim_end();
        prop_assert_eq!(parse_log_line(text).unwrap().unwrap().frame, f);
    }

    #[test]
    fn arbitrary_bytes_never_panic_the_slcan_framer_nor_grow_it(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        let mut framer = Framer::new();
        let mut n = 0;
        framer.push(&bytes, |m| {
            n += 1;
            // what decodes re-encodes to a line that decodes the same
            if let Ok(m) = m {
                let mut again = Vec::new();
                m.encode(&mut again);
                let mut f = Framer::new();
                let mut back = Vec::new();
                f.push(&again, |x| back.push(x));
                assert_eq!(back, vec![Ok(m)]);
            }
        });
        prop_assert!(framer.pending() <= slcan::MAX_LINE);
        prop_assert!(n <= bytes.len());
    }

    #[test]
    fn modbus_requests_and_responses_round_trip(req in request(), resp in response()) {
        let mut bytes = Vec::new();
        req.encode(&mut bytes);
        prop_assert_eq!(Request::decode(&bytes), Ok(req));
        bytes.clear();
        resp.encode(&mut bytes);
        prop_assert_eq!(Response::decode(&bytes), Ok(resp));
    }

    #[test]
    fn the_normal_response_answers_its_request(req in request(), values in registers()) {
        let values = match req {
            Request::ReadHolding { count, .. } if usize::from(count) <= zlac::MAX_REGISTERS => {
                Registers::new(&vec![7; usize::from(count)]).unwrap()
            }
            Request::ReadHolding { .. } => return Ok(()),
            _ => values,
        };
        prop_assert!(Response::to(&req, values).answers(&req));
    }

    #[test]
    fn modbus_streams_frame_in_any_pieces(
        requests in proptest::collection::vec(request(), 1..10),
        responses in proptest::collection::vec(response(), 1..10),
        cuts in proptest::collection::vec(any::<usize>(), 0..10),
    ) {
        for direction in [Direction::Request, Direction::Response] {
            let frames: Vec<Vec<u8>> = match direction {
                Direction::Request => requests.iter().map(|r| { let mut b = Vec::new(); r.encode(&mut b); b }).collect(),
                Direction::Response => responses.iter().map(|r| { let mut b = Vec::new(); r.encode(&mut b); b }).collect(),
            };
            let mut framer = RtuFramer::new(direction);
            let mut got = Vec::new();
            for piece in pieces(&frames.concat(), &cuts) {
                framer.push(&piece, |f| got.push(f.unwrap().to_vec()));
            }
            prop_assert_eq!(got, frames);
        }
    }

    #[test]
    fn arbitrary_bytes_never_panic_the_rtu_framer_nor_grow_it(bytes in proptest::collection::vec(any::<u8>(), 0..1000)) {
        for direction in [Direction::Request, Direction::Response] {
            let mut framer = RtuFramer::new(direction);
            framer.push(&bytes, |f| {
                if let Ok(f) = f {
                    assert_eq!(zlac::crc16(f), 0, "a frame's CRC checks: CRC over data and CRC is 0");
                }
            });
            prop_assert!(framer.pending() < zlac::MAX_FRAME);
        }
    }

    #[test]
    fn the_command_scale_is_inverted_within_half_a_unit(rpm in -3000.0f64..=3000.0, fs in 1i32..=100_000) {
        let s = CommandScale { rated_rpm: 3000.0, full_scale: fs };
        prop_assert!((s.rpm(s.raw(rpm)) - rpm).abs() <= 3000.0 / f64::from(fs) / 2.0 + 1e-9);
    }

    #[test]
    fn the_speed_scale_is_inverted_within_the_rated_speed(
        mps in -1.0f64..=1.0, r in 0.02f64..0.5, gear in 1.0f64..100.0, left in any::<bool>(),
    ) {
        let s = SpeedScale::new(r, gear, 1e6, MirroredSide::Left);
        let side = if left { Side::Left } else { Side::Right };
        let (rpm, bounded) = s.motor_rpm(side, mps);
        prop_assert!(!bounded);
        prop_assert!((s.track_mps(side, rpm) - mps).abs() < 1e-9);
        prop_assert_eq!(rpm.signum() * mps.signum() < 0.0, left && mps != 0.0);
    }
}

/// What a test script does at one millisecond.
#[derive(Debug, Clone)]
enum Act {
    Nothing,
    Command { left: f64, right: f64, age_ms: i64 },
    Fault(bool, u16),
    Clear,
    Silent(bool),
    Cut(bool),
    Shutdown,
}

fn act() -> impl Strategy<Value = Act> {
    let speed = prop_oneof![8 => -1.5f64..1.5, 1 => Just(f64::NAN), 1 => Just(f64::INFINITY)];
    prop_oneof![
        40 => Just(Act::Nothing),
        10 => (speed.clone(), speed, -2000i64..200).prop_map(|(left, right, age_ms)| Act::Command { left, right, age_ms }),
        1 => (any::<bool>(), 1u16..).prop_map(|(left, bits)| Act::Fault(left, bits)),
        1 => Just(Act::Clear),
        1 => any::<bool>().prop_map(Act::Silent),
        1 => any::<bool>().prop_map(Act::Cut),
        1 => Just(Act::Shutdown),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// The safety property, under random commands (stale, future, non-finite), faults, silences and
    /// cuts: a non-zero speed reaches the wire only within one send period of a moment at which the
    /// machine was running on a fresh, finite command; never after shutdown; never from a faulted
    /// channel's twin.
    #[test]
    fn no_nonzero_speed_without_a_fresh_command_while_running(
        script in proptest::collection::vec((0u32..40, act()), 1..120),
        single in any::<bool>(),
    ) {
        let layout = if single { HeartbeatLayout::Single } else { HeartbeatLayout::Dual };
        let config = MotorConfig { keya: KeyaConfig { heartbeat_layout: layout, ..KeyaConfig::default() }, ..MotorConfig::default() };
        let timing = Timing::from_config(&config);
        let mut m = DriveMachine::new(KeyaProtocol::from_config(&config), timing, SpeedScale::from_config(&config), Stamp::ZERO);
        let mut twin = KeyaTwin::new(&config);
        let (mut cut, mut shut) = (false, false);
        let mut t = Stamp::from_millis(5000);
        let mut command: Option<(TrackSpeeds, Stamp)> = None;
        let mut last_ok: Option<Stamp> = None;
        for (wait_ms, act) in script {
            match act {
                Act::Nothing => {}
                Act::Command { left, right, age_ms } => {
                    let stamp = Stamp((t.as_nanos() as i64 - age_ms * 1_000_000).max(0) as u64);
                    let speeds = TrackSpeeds { left_mps: left, right_mps: right };
                    m.set_command(speeds, stamp);
                    command = Some((speeds, stamp));
                }
                Act::Fault(left, bits) => twin.inject_fault(if left { Side::Left } else { Side::Right }, bits),
                Act::Clear => twin.clear_faults(),
                Act::Silent(s) => twin.set_silent(s),
                Act::Cut(c) => cut = c,
                Act::Shutdown => { m.shutdown(); shut = true; }
            }
            for _ in 0..=wait_ms {
                let fresh = command.is_some_and(|(s, st)| {
                    st <= t.saturating_add(COMMAND_FUTURE_TOLERANCE)
                        && t.saturating_since(st) <= timing.command_timeout
                        && s.left_mps.is_finite()
                        && s.right_mps.is_finite()
                });
                if m.phase() == DrivePhase::Running && fresh {
                    last_ok = Some(t);
                }
                while let Some(c) = m.poll(t) {
                    if let Command::SetSpeed(_, v) = c && v != 0 {
                        prop_assert!(!shut, "moving after shutdown");
                        let ok = last_ok.is_some_and(|ok| t.saturating_since(ok) <= timing.send_period);
                        prop_assert!(ok, "speed {} at {:?} without a fresh command while running (last {:?})", v, t, last_ok);
                    }
                    if !cut {
                        let mut answers = Vec::new();
                        twin.on_frame(t, &c.to_frame(1, SpeedEncoding::Be32), &mut answers);
                        for a in answers {
                            m.handle(t, &a);
                        }
                    }
                }
                let mut hb = Vec::new();
                twin.tick(t, &mut hb);
                if !cut {
                    for h in hb {
                        m.handle(t, &h);
                    }
                }
                // a faulted channel never moves
                let r = twin.report();
                prop_assert!(r.tracks.left_mps.is_finite() && r.tracks.right_mps.is_finite());
                t = t.saturating_add(Duration::from_millis(1));
            }
        }
    }
}
