//! Capture files from outside (pcap and pcapng, through the record reader and the scan pipeline):
//! every record read, a damaged one ending the file with its number and offset, never a panic. The
//! first byte picks a header so that the record parsers see garbage behind a valid start.
#![no_main]

use libfuzzer_sys::fuzz_target;
use orchard_nav::lidar::LidarConfig;
use orchard_nav::lidar::pcap::Packets;
use orchard_nav::lidar::pipeline::{DatagramSource, PcapSource, ScanPipeline, SourceItem};

/// A classic little-endian µs pcap header (Ethernet, snap length 65535) and a pcapng section header.
const PCAP: [u8; 24] = [
    0xd4, 0xc3, 0xb2, 0xa1, 2, 0, 4, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0xff, 0xff, 0, 0, 1, 0, 0, 0,
];
const PCAPNG: [u8; 28] = [
    0x0a, 0x0d, 0x0d, 0x0a, 28, 0, 0, 0, 0x4d, 0x3c, 0x2b, 0x1a, 1, 0, 0, 0, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff,
    0xff, 0xff, 28, 0, 0, 0,
];

fuzz_target!(|data: &[u8]| {
    let Some((pick, rest)) = data.split_first() else { return };
    let mut bytes = match pick % 3 {
        0 => PCAP.to_vec(),
        1 => PCAPNG.to_vec(),
        _ => Vec::new(),
    };
    bytes.extend_from_slice(rest);
    let Ok(packets) = Packets::new(bytes.as_slice()) else { return };
    let mut source = PcapSource::new(packets, None);
    let mut pipeline = ScanPipeline::new(&LidarConfig::default(), None).unwrap_or_else(|e| panic!("{e}"));
    let mut items = 0usize;
    loop {
        match source.next_item() {
            Ok(SourceItem::Datagram(d)) => {
                let _ = pipeline.push(&d);
            }
            Ok(SourceItem::NotUdp(e)) => pipeline.not_udp(&e),
            Ok(SourceItem::Idle) => {}
            Ok(SourceItem::End) | Err(_) => break,
        }
        items += 1;
        assert!(items <= bytes.len(), "more records than bytes");
    }
    let _ = pipeline.finish();
});
