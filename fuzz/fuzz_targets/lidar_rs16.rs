//! RS-LiDAR-16 MSOP and DIFOP on arbitrary bytes: a typed error or points, never a panic; at most
//! 384 finite points a packet, nothing appended on an error; whatever parses re-encodes to a packet
//! that parses to the same value; decoded packets go through scan assembly.
#![no_main]

use libfuzzer_sys::fuzz_target;
use orchard_nav::lidar::rs16::{DIFOP_MAGIC, Difop, MSOP_MAGIC, Msop, PACKET_LEN, Rs16Decoder};
use orchard_nav::lidar::scan::{ScanAssembler, ScanLimits};
use orchard_nav::lidar::{DecoderOptions, ReturnMode};
use orchard_nav::time::Stamp;

fuzz_target!(|data: &[u8]| {
    // the first byte picks the options and whether to shape the rest into a plausible packet
    let Some((&flags, rest)) = data.split_first() else { return };
    let mut packet = rest.to_vec();
    if flags & 0x80 != 0 {
        packet.resize(PACKET_LEN, 0);
        if flags & 0x40 != 0 {
            packet[..8].copy_from_slice(&DIFOP_MAGIC);
        } else {
            packet[..8].copy_from_slice(&MSOP_MAGIC);
            for b in 0..12 {
                packet[42 + 100 * b] = 0xFF;
                packet[43 + 100 * b] = 0xEE;
                packet[44 + 100 * b] &= 0x7F; // most azimuths valid
            }
        }
    }
    let options = DecoderOptions {
        min_range_m: 0.0,
        max_range_m: 1000.0,
        return_mode: [None, Some(ReturnMode::Single), Some(ReturnMode::Dual)][usize::from(flags % 3)],
        distance_resolution_m: (flags & 4 != 0).then_some(0.01),
    };
    let mut decoder = Rs16Decoder::new(options);
    if let Ok(difop) = Difop::parse(&packet) {
        decoder.apply_difop(&difop);
        let bytes = difop.encode().expect("a parsed DIFOP re-encodes");
        assert_eq!(Difop::parse(&bytes).expect("and parses again"), difop);
    }
    if let Ok(msop) = Msop::parse(&packet) {
        let bytes = msop.encode().expect("a parsed MSOP re-encodes");
        assert_eq!(Msop::parse(&bytes).expect("and parses again"), msop);
    }
    let mut out = Vec::new();
    match decoder.decode(&packet, &mut out) {
        Ok(info) => {
            assert!(out.len() <= 384);
            assert!(out.iter().all(|p| p.xyz_m.iter().all(|c| c.is_finite()) && p.azimuth_cdeg < 36_000));
            let mut asm = ScanAssembler::new(u16::from(flags) * 100, ScanLimits { max_packets: 4 });
            for i in 0..2 {
                let _ = asm.push(&info, &out, Stamp(i));
            }
            let _ = asm.flush();
        }
        Err(_) => assert!(out.is_empty()),
    }
});
