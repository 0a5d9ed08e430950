//! Writing UDP datagrams as a capture file, the way tcpdump or Wireshark would have recorded them
//! off the wire: classic pcap (through the `pcap-file` crate), nanosecond timestamps, link type
//! Ethernet, each datagram framed as Ethernet II / IPv4 (no options, don't-fragment, checksum) /
//! UDP (with its checksum over the IPv4 pseudo-header). [`super::pcap::Packets`] reads the files
//! back, and so do Wireshark and tcpdump.
//!
//! ```text
//! Ethernet  dst MAC(6) src MAC(6) type 0800
//! IPv4      45 00 total(2) id(2) 40 00 ttl 11 checksum(2) src(4) dst(4)
//! UDP       src port(2) dst port(2) length(2) checksum(2) | payload
//! ```
//!
//! The file's bytes depend only on what is written: little-endian headers whatever the host, IP
//! identification counting from 0 in write order.

use pcap_file::pcap::{PcapHeader, PcapPacket, PcapWriter};
use pcap_file::{DataLink, Endianness, TsResolution};
use std::io::{self, Write};
use std::net::SocketAddrV4;
use std::time::Duration;

/// Ethernet + IPv4 + UDP header bytes in front of each payload.
pub const FRAME_OVERHEAD: usize = 14 + 20 + 8;
/// The largest UDP payload an IPv4 datagram carries without fragments.
pub const MAX_PAYLOAD: usize = 65_535 - 20 - 8;
const TTL: u8 = 64;

/// One end of a datagram: its Ethernet and IPv4/UDP address.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Endpoint {
    pub mac: [u8; 6],
    pub addr: SocketAddrV4,
}

/// Why a datagram could not be written.
#[derive(Debug, thiserror::Error)]
pub enum PcapWriteError {
    #[error("cannot write the capture: {0}")]
    Io(#[from] io::Error),
    #[error("cannot write the capture: {0}")]
    Format(String),
    #[error("a {0}-byte UDP payload does not fit one IPv4 datagram ({MAX_PAYLOAD} at most)")]
    PayloadTooLarge(usize),
}

impl From<pcap_file::PcapError> for PcapWriteError {
    fn from(e: pcap_file::PcapError) -> Self {
        match e {
            pcap_file::PcapError::IoError(io) => PcapWriteError::Io(io),
            other => PcapWriteError::Format(other.to_string()),
        }
    }
}

/// Appends the Ethernet/IPv4/UDP frame of `payload` from `src` to `dst` to `out`.
pub fn udp_frame(
    src: &Endpoint,
    dst: &Endpoint,
    ip_id: u16,
    payload: &[u8],
    out: &mut Vec<u8>,
) -> Result<(), PcapWriteError> {
    if payload.len() > MAX_PAYLOAD {
        return Err(PcapWriteError::PayloadTooLarge(payload.len()));
    }
    let udp_len = (8 + payload.len()) as u16;
    let ip_len = 20 + udp_len;
    out.reserve(FRAME_OVERHEAD + payload.len());
    out.extend_from_slice(&dst.mac);
    out.extend_from_slice(&src.mac);
    out.extend_from_slice(&[0x08, 0x00]);
    let (sip, dip) = (src.addr.ip().octets(), dst.addr.ip().octets());
    let mut ip = [0u8; 20];
    ip[0] = 0x45;
    ip[2..4].copy_from_slice(&ip_len.to_be_bytes());
    ip[4..6].copy_from_slice(&ip_id.to_be_bytes());
    ip[6] = 0x40; // don't fragment
    ip[8] = TTL;
    ip[9] = 17;
    ip[12..16].copy_from_slice(&sip);
    ip[16..20].copy_from_slice(&dip);
    let ip_sum = internet_checksum(&[&ip]);
    ip[10..12].copy_from_slice(&ip_sum.to_be_bytes());
    out.extend_from_slice(&ip);
    let mut udp = [0u8; 8];
    udp[0..2].copy_from_slice(&src.addr.port().to_be_bytes());
    udp[2..4].copy_from_slice(&dst.addr.port().to_be_bytes());
    udp[4..6].copy_from_slice(&udp_len.to_be_bytes());
    let len = udp_len.to_be_bytes();
    let pseudo = [sip[0], sip[1], sip[2], sip[3], dip[0], dip[1], dip[2], dip[3], 0, 17, len[0], len[1]];
    // RFC 768: a computed checksum of zero is sent as all ones (zero means "none")
    let udp_sum = match internet_checksum(&[&pseudo, &udp, payload]) {
        0 => 0xFFFF,
        s => s,
    };
    udp[6..8].copy_from_slice(&udp_sum.to_be_bytes());
    out.extend_from_slice(&udp);
    out.extend_from_slice(payload);
    Ok(())
}

/// The ones'-complement sum of RFC 1071 over the concatenation of `parts` (each part but the last
/// of even length, as here).
fn internet_checksum(parts: &[&[u8]]) -> u16 {
    let mut sum: u64 = 0;
    for part in parts {
        let mut chunks = part.chunks_exact(2);
        for c in &mut chunks {
            sum += u64::from(u16::from_be_bytes([c[0], c[1]]));
        }
        if let [last] = chunks.remainder() {
            sum += u64::from(*last) << 8;
        }
    }
    while sum > 0xFFFF {
        sum = (sum & 0xFFFF) + (sum >> 16);
    }
    !(sum as u16)
}

/// A pcap file of UDP datagrams.
pub struct UdpCaptureWriter<W: Write> {
    writer: PcapWriter<W>,
    ip_id: u16,
    frame: Vec<u8>,
}

impl<W: Write> UdpCaptureWriter<W> {
    /// Writes the file header: pcap 2.4, nanosecond timestamps, Ethernet, little-endian.
    pub fn new(writer: W) -> Result<UdpCaptureWriter<W>, PcapWriteError> {
        let header = PcapHeader {
            version_major: 2,
            version_minor: 4,
            ts_correction: 0,
            ts_accuracy: 0,
            snaplen: 65_535,
            datalink: DataLink::ETHERNET,
            ts_resolution: TsResolution::NanoSecond,
            endianness: Endianness::Little,
        };
        Ok(UdpCaptureWriter { writer: PcapWriter::with_header(writer, header)?, ip_id: 0, frame: Vec::new() })
    }

    /// Appends one datagram captured at `capture_time` (since the Unix epoch).
    pub fn write(
        &mut self,
        capture_time: Duration,
        src: &Endpoint,
        dst: &Endpoint,
        payload: &[u8],
    ) -> Result<(), PcapWriteError> {
        self.frame.clear();
        udp_frame(src, dst, self.ip_id, payload, &mut self.frame)?;
        self.ip_id = self.ip_id.wrapping_add(1);
        let packet = PcapPacket::new(capture_time, self.frame.len() as u32, &self.frame);
        self.writer.write_packet(&packet)?;
        Ok(())
    }

    /// The underlying writer (flush it if it buffers).
    pub fn into_inner(self) -> W {
        self.writer.into_writer()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lidar::pcap::{Packets, udp_of_frame};
    use proptest::prelude::*;
    use std::net::Ipv4Addr;

    fn endpoint(last: u8, port: u16) -> Endpoint {
        Endpoint {
            mac: [0x40, 0x2C, 0x76, 0x08, 0x4A, last],
            addr: SocketAddrV4::new(Ipv4Addr::new(192, 168, 1, last), port),
        }
    }

    #[test]
    fn checksums_verify_to_zero_as_rfc_1071_says() {
        let (src, dst) = (endpoint(200, 6699), endpoint(102, 6699));
        let mut f = Vec::new();
        udp_frame(&src, &dst, 7, b"odd length payload!", &mut f).unwrap();
        // summing a header with its checksum in place gives 0 (complemented: 0xFFFF → 0)
        assert_eq!(internet_checksum(&[&f[14..34]]), 0);
        let udp = &f[34..];
        let pseudo = [192, 168, 1, 200, 192, 168, 1, 102, 0, 17, 0, udp.len() as u8];
        assert_eq!(internet_checksum(&[&pseudo, udp]), 0);
        // RFC 1071's own example: 00 01 f2 03 f4 f5 f6 f7 sums to ddf2
        assert_eq!(internet_checksum(&[&[0x00, 0x01, 0xf2, 0x03, 0xf4, 0xf5, 0xf6, 0xf7]]), !0xddf2);
    }

    #[test]
    fn a_payload_too_large_for_one_datagram_is_refused() {
        let big = vec![0u8; MAX_PAYLOAD + 1];
        let e = udp_frame(&endpoint(1, 1), &endpoint(2, 2), 0, &big, &mut Vec::new());
        assert!(matches!(e, Err(PcapWriteError::PayloadTooLarge(n)) if n == MAX_PAYLOAD + 1));
    }

    proptest! {
        #[test]
        fn frames_read_back_as_the_datagram_written(
            payload in proptest::collection::vec(any::<u8>(), 0..2000),
            ports in (1u16.., 1u16..),
            hosts in (any::<u8>(), any::<u8>()),
            id in any::<u16>(),
        ) {
            let (src, dst) = (endpoint(hosts.0, ports.0), endpoint(hosts.1, ports.1));
            let mut f = Vec::new();
            udp_frame(&src, &dst, id, &payload, &mut f).unwrap();
            prop_assert_eq!(f.len(), FRAME_OVERHEAD + payload.len());
            let d = udp_of_frame(1, &f).unwrap();
            prop_assert_eq!((d.src, d.dst), (src.addr, dst.addr));
            prop_assert_eq!(d.payload, payload);
        }
    }

    #[test]
    fn a_written_capture_reads_back_with_its_times_and_datagrams() {
        let (src, dst) = (endpoint(200, 7788), endpoint(102, 7788));
        let mut w = UdpCaptureWriter::new(Vec::new()).unwrap();
        let times = [
            Duration::new(1_715_679_000, 1),
            Duration::new(1_715_679_000, 999_999_999),
            Duration::new(1_715_679_001, 0),
        ];
        for (i, t) in times.iter().enumerate() {
            w.write(*t, &src, &dst, &[i as u8; 1248]).unwrap();
        }
        let bytes = w.into_inner();
        assert_eq!(&bytes[..4], &[0x4D, 0x3C, 0xB2, 0xA1], "little-endian nanosecond pcap");
        assert_eq!(bytes.len(), 24 + 3 * (16 + FRAME_OVERHEAD + 1248));
        let read: Vec<_> = Packets::new(bytes.as_slice()).unwrap().map(Result::unwrap).collect();
        assert_eq!(read.len(), 3);
        for (i, r) in read.iter().enumerate() {
            assert_eq!(r.capture_time, times[i]);
            let d = r.datagram.as_ref().unwrap();
            assert_eq!((d.src, d.dst, d.payload.as_slice()), (src.addr, dst.addr, &[i as u8; 1248][..]));
        }
    }
}
