//! KEYA frames from the bus: the codec returns a message or a typed error, never panics, and every
//! message it decodes re-encodes to a frame that decodes to the same message. The same frames go
//! through the drive machine (as driver answers) and the twin (as host commands), which must not
//! panic either.
#![no_main]

use libfuzzer_sys::fuzz_target;
use orchard_nav::motor::MotorConfig;
use orchard_nav::motor::can::{CanFrame, CanId};
use orchard_nav::motor::keya::{HeartbeatLayout, Message, SpeedEncoding};
use orchard_nav::motor::machine::{DriveMachine, Timing};
use orchard_nav::motor::protocol::KeyaProtocol;
use orchard_nav::motor::sim::KeyaTwin;
use orchard_nav::motor::SpeedScale;
use orchard_nav::time::Stamp;

/// byte 0: flags (bit 0 extended, bit 1 remote, bits 2-3 encoding, bit 4 layout); 1..5: id; 5: node;
/// 6: length; then the data.
fn frame(data: &[u8]) -> Option<(CanFrame, u8, SpeedEncoding, HeartbeatLayout, &[u8])> {
    let (&flags, rest) = data.split_first()?;
    let (id, rest) = rest.split_at_checked(4)?;
    let (&node, rest) = rest.split_first()?;
    let (&len, rest) = rest.split_first()?;
    let raw = u32::from_be_bytes(id.try_into().ok()?);
    let id = if flags & 1 != 0 { CanId::Extended(raw & 0x1FFF_FFFF) } else { CanId::Standard((raw & 0x7FF) as u16) };
    let len = usize::from(len % 9);
    let (payload, rest) = rest.split_at_checked(len).unwrap_or((rest, &[]));
    let frame = if flags & 2 != 0 { CanFrame::remote(id, len as u8).ok()? } else { CanFrame::new(id, payload).ok()? };
    let enc = [SpeedEncoding::Be32, SpeedEncoding::WordSwapped, SpeedEncoding::Le32, SpeedEncoding::Be32][usize::from((flags >> 2) & 3)];
    let layout = if flags & 16 != 0 { HeartbeatLayout::Single } else { HeartbeatLayout::Dual };
    Some((frame, node, enc, layout, rest))
}

fuzz_target!(|data: &[u8]| {
    let config = MotorConfig::default();
    let mut machine = DriveMachine::new(
        KeyaProtocol::from_config(&config),
        Timing::from_config(&config),
        SpeedScale::from_config(&config),
        Stamp::ZERO,
    );
    let mut twin = KeyaTwin::new(&config);
    let mut rest = data;
    let mut t = Stamp::ZERO;
    while let Some((f, node, enc, layout, tail)) = frame(rest) {
        rest = tail;
        if let Ok(m) = Message::from_frame(&f, node, enc, layout) {
            let again = match m {
                Message::Command(c) => c.to_frame(node, enc),
                Message::Reply(r) => r.to_frame(node),
                Message::Heartbeat(h) => h.to_frame(node),
            };
            assert_eq!(Message::from_frame(&again, node, enc, layout), Ok(m));
        }
        t = t.saturating_add(std::time::Duration::from_millis(7));
        while machine.poll(t).is_some() {}
        machine.handle(t, &f);
        let mut out = Vec::new();
        twin.on_frame(t, &f, &mut out);
        twin.tick(t, &mut out);
        assert!(out.len() <= 2);
    }
    let _ = machine.status();
});
