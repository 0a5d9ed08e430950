//! Bytes from a USB–CAN adapter (or from the host, for the twin's adapter): the SLCAN framer returns
//! messages or typed errors, never panics, never holds more than a line, and every message it decodes
//! re-encodes to a line that decodes the same. Text lines also go through the CAN log reader.
#![no_main]

use libfuzzer_sys::fuzz_target;
use orchard_nav::motor::MotorConfig;
use orchard_nav::motor::can::parse_log_line;
use orchard_nav::motor::sim::{KeyaTwin, SlcanAdapter};
use orchard_nav::motor::slcan::{Bitrate, Framer, MAX_LINE};
use orchard_nav::time::Stamp;

fuzz_target!(|data: &[u8]| {
    let mut framer = Framer::new();
    let mut decoded = Vec::new();
    for chunk in data.chunks(13) {
        framer.push(chunk, |m| decoded.push(m));
        assert!(framer.pending() <= MAX_LINE);
    }
    for m in decoded.into_iter().flatten() {
        let mut line = Vec::new();
        m.encode(&mut line);
        let mut again = Vec::new();
        Framer::new().push(&line, |x| again.push(x));
        assert_eq!(again, vec![Ok(m)]);
    }
    if let Ok(text) = std::str::from_utf8(data) {
        for line in text.lines() {
            if let Ok(Some(rec)) = parse_log_line(line) {
                assert_eq!(parse_log_line(&rec.frame.to_string()).ok().flatten().map(|r| r.frame), Some(rec.frame));
            }
        }
    }
    // the twin's adapter reads the same bytes as host commands
    let config = MotorConfig::default();
    let mut twin = KeyaTwin::new(&config);
    let mut adapter = SlcanAdapter::new(Bitrate::K500);
    let mut out = Vec::new();
    adapter.on_bytes(Stamp::ZERO, b"S6\rO\r", &mut twin, &mut out);
    adapter.on_bytes(Stamp::from_millis(1), data, &mut twin, &mut out);
    assert!(out.len() <= 64 + 60 * data.len());
});
