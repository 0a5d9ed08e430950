//! VLP-16 data packets on arbitrary bytes, with both azimuth rules: a typed error or points,
//! never a panic; at most 384 finite points a packet, nothing appended on an error.
#![no_main]

use libfuzzer_sys::fuzz_target;
use orchard_nav::lidar::scan::{ScanAssembler, ScanLimits};
use orchard_nav::lidar::vlp16::{AzimuthRule, PACKET_LEN, Vlp16Decoder};
use orchard_nav::lidar::{DecoderOptions, ReturnMode};
use orchard_nav::time::Stamp;

fuzz_target!(|data: &[u8]| {
    let Some((&flags, rest)) = data.split_first() else { return };
    let mut packet = rest.to_vec();
    if flags & 0x80 != 0 {
        packet.resize(PACKET_LEN, 0);
        for b in 0..12 {
            packet[100 * b] = 0xFF;
            packet[1 + 100 * b] = 0xEE;
            packet[3 + 100 * b] &= 0x7F;
        }
        packet[1205] = 0x22;
        packet[1204] = 0x37 + flags % 3;
    }
    let options = DecoderOptions {
        min_range_m: 0.0,
        max_range_m: 1000.0,
        return_mode: [None, Some(ReturnMode::Single), Some(ReturnMode::Dual)][usize::from(flags % 3)],
        distance_resolution_m: None,
    };
    let rule = if flags & 0x40 != 0 { AzimuthRule::Nebula } else { AzimuthRule::Manual };
    let decoder = Vlp16Decoder::new(options).with_azimuth_rule(rule);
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
