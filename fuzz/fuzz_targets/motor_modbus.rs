//! Bytes from an RS-485 line: the RTU framer and the Modbus decoders return frames or typed errors,
//! never panic, never hold more than one frame, and every frame that decodes re-encodes to exactly the
//! same bytes. The twin (a Modbus slave) reads the same bytes as requests.
#![no_main]

use libfuzzer_sys::fuzz_target;
use orchard_nav::motor::sim::ZlacTwin;
use orchard_nav::motor::zlac8015d::{Direction, MAX_FRAME, Request, Response, RtuFramer};
use orchard_nav::motor::{DriverKind, MotorConfig};
use orchard_nav::time::Stamp;

fuzz_target!(|data: &[u8]| {
    let _ = Request::decode(data);
    let _ = Response::decode(data);
    for direction in [Direction::Request, Direction::Response] {
        let mut framer = RtuFramer::new(direction);
        let mut frames = Vec::new();
        for chunk in data.chunks(11) {
            framer.push(chunk, |f| {
                if let Ok(f) = f {
                    frames.push(f.to_vec());
                }
            });
            assert!(framer.pending() < MAX_FRAME);
        }
        for f in frames {
            let mut again = Vec::new();
            match direction {
                Direction::Request => {
                    if let Ok(r) = Request::decode(&f) {
                        r.encode(&mut again);
                        assert_eq!(again, f);
                    }
                }
                Direction::Response => {
                    if let Ok(r) = Response::decode(&f) {
                        r.encode(&mut again);
                        assert_eq!(again, f);
                    }
                }
            }
        }
    }
    let config = MotorConfig { driver: DriverKind::Zlac8015d, ..MotorConfig::default() };
    let mut twin = ZlacTwin::new(&config);
    let mut out = Vec::new();
    twin.on_bytes(Stamp::ZERO, data, &mut out);
    twin.tick(Stamp::from_millis(1));
});
