//! Capture files as a packet source: classic pcap and pcapng (through the `pcap-file` crate),
//! Ethernet (with 802.1Q tags), Linux cooked, raw-IP and BSD-loopback link layers, IPv4, UDP.
//! [`Packets`] is an iterator of [`Captured`] records with their capture time; a record that is not
//! a whole UDP/IPv4 datagram comes through as [`NotUdp`], counted by the caller, never a crash.
//! [`Pacer`] replays them with their original timing or as fast as possible, on a clock and a
//! sleep given to it (tests pass a manual clock and a sleep that advances it).
//!
//! pcap-file hands pcapng timestamps over as raw ticks; they are scaled here by the interface's
//! `if_tsresol` (default µs) and shifted by its `if_tsoffset`.

use pcap_file::pcap::PcapReader;
use pcap_file::pcapng::PcapNgReader;
use pcap_file::pcapng::blocks::interface_description::InterfaceDescriptionOption;
use std::io::{self, Read};
use std::net::{Ipv4Addr, SocketAddrV4};
use std::time::Duration;

use crate::time::{Clock, Stamp};

/// A UDP datagram out of a capture.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Datagram {
    pub src: SocketAddrV4,
    pub dst: SocketAddrV4,
    pub payload: Vec<u8>,
}

/// Why a capture record is not a datagram we can use.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NotUdp {
    #[error("link type {0} is not Ethernet, Linux cooked, raw IP or loopback")]
    LinkType(u32),
    #[error("not IPv4 (EtherType {0:#06x})")]
    NotIpv4(u16),
    #[error("IP protocol {0} is not UDP")]
    NotUdp(u8),
    #[error("an IP fragment")]
    Fragment,
    #[error("truncated or inconsistent headers")]
    Truncated,
    #[error("{0}")]
    BadTimestamp(String),
}

/// One record of a capture: its number (0-based), capture time (since the Unix epoch) and datagram.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Captured {
    pub index: u64,
    pub capture_time: Duration,
    pub datagram: Result<Datagram, NotUdp>,
}

/// A capture file that cannot be read (on), with where.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    #[error("cannot read the capture: {0}")]
    Io(#[from] io::Error),
    #[error("not a pcap or pcapng file (magic {0:02x?})")]
    NotACapture([u8; 4]),
    #[error("bad capture file: {0}")]
    Format(String),
    /// The file cannot be read past this record; everything before it was read.
    #[error("record {record} at byte {offset}: {message}")]
    Record { record: u64, offset: u64, message: String },
}

/// A file that ends before its header does.
fn in_header(e: io::Error) -> CaptureError {
    if e.kind() == io::ErrorKind::UnexpectedEof {
        CaptureError::Format("the file ends inside its header (cut short?): not a whole capture".into())
    } else {
        CaptureError::Io(e)
    }
}

fn header_failure(e: pcap_file::PcapError) -> CaptureError {
    match e {
        pcap_file::PcapError::IncompleteBuffer => in_header(io::ErrorKind::UnexpectedEof.into()),
        pcap_file::PcapError::IoError(io) => in_header(io),
        other => CaptureError::Format(other.to_string()),
    }
}

impl From<pcap_file::PcapError> for CaptureError {
    fn from(e: pcap_file::PcapError) -> Self {
        match e {
            pcap_file::PcapError::IoError(io) => CaptureError::Io(io),
            other => CaptureError::Format(other.to_string()),
        }
    }
}

type Source<R> = io::Chain<io::Cursor<Vec<u8>>, R>;

/// Capture time, link type, frame bytes.
type Frame = (Duration, u32, Vec<u8>);

/// Longest record accepted (a jumbo frame is 9 kB; this is the largest snap length tools write).
pub const MAX_RECORD_BYTES: u32 = 262_144;
/// Bytes of a classic pcap's file header and record header.
const PCAP_HEADER_BYTES: u64 = 24;
const PCAP_RECORD_HEADER_BYTES: u64 = 16;

enum Inner<R: Read> {
    Pcap { reader: PcapReader<Source<R>>, link: u32, snaplen: u32, nanos: bool },
    PcapNg(PcapNgReader<Source<R>>),
}

/// The records of a pcap or pcapng capture, in file order. Each keeps its number and the byte offset
/// where it starts, so an error says where the file went wrong; after such an error the iterator
/// ends (what came before it stands).
pub struct Packets<R: Read> {
    inner: Inner<R>,
    index: u64,
    offset: u64,
    failed: bool,
}

impl<R: Read> Packets<R> {
    /// Reads the file header; the format is told by its magic number.
    pub fn new(mut reader: R) -> Result<Packets<R>, CaptureError> {
        let mut magic = [0u8; 4];
        reader.read_exact(&mut magic).map_err(in_header)?;
        let mut head = magic.to_vec();
        let mut shb_len = 0;
        if magic == [0x0A, 0x0D, 0x0D, 0x0A] {
            // the section header block's length, in the byte order its byte-order magic says
            let mut more = [0u8; 8];
            reader.read_exact(&mut more).map_err(in_header)?;
            let (len, order) = more.split_at(4);
            let len: [u8; 4] = len.try_into().unwrap_or_default();
            shb_len = if order == [0x4D, 0x3C, 0x2B, 0x1A] { u32::from_le_bytes(len) } else { u32::from_be_bytes(len) };
            head.extend_from_slice(&more);
        }
        let source = io::Cursor::new(head).chain(reader);
        let (inner, offset) = match magic {
            [0x0A, 0x0D, 0x0D, 0x0A] => {
                (Inner::PcapNg(PcapNgReader::new(source).map_err(header_failure)?), u64::from(shb_len))
            }
            [0xD4, 0xC3, 0xB2, 0xA1]
            | [0xA1, 0xB2, 0xC3, 0xD4]
            | [0x4D, 0x3C, 0xB2, 0xA1]
            | [0xA1, 0xB2, 0x3C, 0x4D] => {
                let reader = PcapReader::new(source).map_err(header_failure)?;
                let h = reader.header();
                let nanos = h.ts_resolution == pcap_file::TsResolution::NanoSecond;
                let inner = Inner::Pcap { link: u32::from(h.datalink), snaplen: h.snaplen, nanos, reader };
                (inner, PCAP_HEADER_BYTES)
            }
            other => return Err(CaptureError::NotACapture(other)),
        };
        Ok(Packets { inner, index: 0, offset, failed: false })
    }

    /// The record number (0-based) and byte offset of the next record.
    pub fn position(&self) -> (u64, u64) {
        (self.index, self.offset)
    }

    fn at(&self, message: impl Into<String>) -> CaptureError {
        CaptureError::Record { record: self.index + 1, offset: self.offset, message: message.into() }
    }

    fn failure(&self, e: pcap_file::PcapError) -> CaptureError {
        match e {
            pcap_file::PcapError::IncompleteBuffer => self.at("the file ends inside it (cut short?)"),
            pcap_file::PcapError::IoError(io) if io.kind() == io::ErrorKind::UnexpectedEof => {
                self.at("the file ends inside it (cut short?)")
            }
            pcap_file::PcapError::IoError(io) => self.at(format!("cannot read it: {io}")),
            other => self.at(other.to_string()),
        }
    }

    /// The next frame: `Ok(Some(Ok(frame)))`, a record with a bad timestamp as `Ok(Some(Err(..)))`
    /// (skipped, the file goes on), the end as `Ok(None)`.
    fn next_record(&mut self) -> Result<Option<Result<Frame, String>>, CaptureError> {
        match &mut self.inner {
            Inner::Pcap { reader, link, snaplen, nanos } => {
                let (link, snaplen, nanos) = (*link, *snaplen, *nanos);
                let raw = match reader.next_raw_packet() {
                    None => return Ok(None),
                    Some(Ok(raw)) => raw,
                    Some(Err(e)) => return Err(self.failure(e)),
                };
                let (ts_sec, ts_frac, incl) = (raw.ts_sec, raw.ts_frac, raw.incl_len);
                let data = raw.data.into_owned();
                if incl > MAX_RECORD_BYTES || (snaplen > 0 && incl > snaplen.max(MAX_RECORD_BYTES)) {
                    return Err(self.at(format!("captured length {incl} is more than {MAX_RECORD_BYTES} bytes")));
                }
                let frac_limit = if nanos { 1_000_000_000 } else { 1_000_000 };
                let start = self.offset;
                self.offset += PCAP_RECORD_HEADER_BYTES + data.len() as u64;
                if ts_frac >= frac_limit {
                    return Ok(Some(Err(format!(
                        "at byte {start}: timestamp fraction {ts_frac} is not below one second ({frac_limit} {})",
                        if nanos { "ns" } else { "µs" }
                    ))));
                }
                let time = Duration::new(u64::from(ts_sec), if nanos { ts_frac } else { ts_frac * 1000 });
                Ok(Some(Ok((time, link, data))))
            }
            Inner::PcapNg(r) => loop {
                // a packet block is in the byte order of the section it follows
                let little = r.section().endianness == pcap_file::Endianness::Little;
                let (block_len, frame) = match r.next_raw_block() {
                    None => return Ok(None),
                    Some(Ok(raw)) => (u64::from(raw.initial_len), ng_packet(raw.type_, &raw.body, little)),
                    Some(Err(e)) => return Err(self.failure(e)),
                };
                self.offset += block_len;
                let Some((interface, ticks, data)) = frame else { continue };
                let Some(i) = r.interfaces().get(interface as usize) else {
                    return Err(self.at(format!("a packet of interface {interface}, which was never declared")));
                };
                let time = ticks.map_or(Duration::ZERO, |t| scale_pcapng_time(Duration::from_nanos(t), &i.options));
                return Ok(Some(Ok((time, u32::from(i.linktype), data))));
            },
        }
    }
}

/// An enhanced (type 6) or simple (type 3) packet block's interface, raw timestamp and data.
fn ng_packet(type_: u32, body: &[u8], little: bool) -> Option<(u32, Option<u64>, Vec<u8>)> {
    let u32_at = |at: usize| -> Option<u32> {
        let b: [u8; 4] = body.get(at..at + 4)?.try_into().ok()?;
        Some(if little { u32::from_le_bytes(b) } else { u32::from_be_bytes(b) })
    };
    match type_ {
        6 => {
            let (interface, high, low, captured) = (u32_at(0)?, u32_at(4)?, u32_at(8)?, u32_at(12)?);
            let data = body.get(20..20 + captured as usize)?.to_vec();
            Some((interface, Some((u64::from(high) << 32) | u64::from(low)), data))
        }
        3 => Some((0, None, body.get(4..)?.to_vec())),
        _ => None,
    }
}

impl<R: Read> Iterator for Packets<R> {
    type Item = Result<Captured, CaptureError>;

    /// The next record; after an error (a damaged file) the iterator ends. A record whose timestamp
    /// is not a time comes through as [`NotUdp::BadTimestamp`], and the file goes on.
    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        match self.next_record() {
            Ok(None) => None,
            Ok(Some(frame)) => {
                let index = self.index;
                self.index += 1;
                Some(Ok(match frame {
                    Ok((capture_time, link, data)) => {
                        Captured { index, capture_time, datagram: udp_of_frame(link, &data) }
                    }
                    Err(why) => {
                        Captured { index, capture_time: Duration::ZERO, datagram: Err(NotUdp::BadTimestamp(why)) }
                    }
                }))
            }
            Err(e) => {
                self.failed = true;
                Some(Err(e))
            }
        }
    }
}

/// pcap-file reads pcapng timestamps as nanoseconds whatever the interface's resolution.
fn scale_pcapng_time(raw: Duration, options: &[InterfaceDescriptionOption<'_>]) -> Duration {
    let ticks = raw.as_nanos();
    let mut resol = 6u8;
    let mut offset_s = 0u64;
    for o in options {
        match o {
            InterfaceDescriptionOption::IfTsResol(r) => resol = *r,
            InterfaceDescriptionOption::IfTsOffset(s) => offset_s = *s,
            _ => {}
        }
    }
    let nanos = if resol & 0x80 == 0 {
        let exp = u32::from(resol);
        if exp <= 9 {
            ticks.saturating_mul(10u128.pow(9 - exp))
        } else {
            ticks / 10u128.checked_pow(exp - 9).unwrap_or(u128::MAX)
        }
    } else {
        let bits = u32::from(resol & 0x7F).min(127);
        (ticks.saturating_mul(1_000_000_000)) >> bits
    };
    Duration::from_nanos(u64::try_from(nanos).unwrap_or(u64::MAX)).saturating_add(Duration::from_secs(offset_s))
}

/// The UDP datagram in a link-layer frame.
pub fn udp_of_frame(link: u32, frame: &[u8]) -> Result<Datagram, NotUdp> {
    let ip = match link {
        // Ethernet: MACs, then EtherType, behind any 802.1Q / 802.1ad tags
        1 => {
            let mut at = 12;
            loop {
                let ethertype = u16::from_be_bytes([get(frame, at)?, get(frame, at + 1)?]);
                match ethertype {
                    0x8100 | 0x88A8 => at += 4,
                    0x0800 => break frame.get(at + 2..).ok_or(NotUdp::Truncated)?,
                    other => return Err(NotUdp::NotIpv4(other)),
                }
            }
        }
        // Linux cooked capture (SLL): protocol at 14
        113 => {
            let proto = u16::from_be_bytes([get(frame, 14)?, get(frame, 15)?]);
            if proto != 0x0800 {
                return Err(NotUdp::NotIpv4(proto));
            }
            frame.get(16..).ok_or(NotUdp::Truncated)?
        }
        // raw IP
        101 | 228 => frame,
        // BSD loopback: 4-byte address family in host order, 2 = IPv4
        0 => {
            let family = u32::from_ne_bytes([get(frame, 0)?, get(frame, 1)?, get(frame, 2)?, get(frame, 3)?]);
            if family != 2 && family.swap_bytes() != 2 {
                return Err(NotUdp::NotIpv4(0));
            }
            frame.get(4..).ok_or(NotUdp::Truncated)?
        }
        other => return Err(NotUdp::LinkType(other)),
    };
    udp_of_ipv4(ip)
}

fn get(b: &[u8], at: usize) -> Result<u8, NotUdp> {
    b.get(at).copied().ok_or(NotUdp::Truncated)
}

fn udp_of_ipv4(ip: &[u8]) -> Result<Datagram, NotUdp> {
    let v_ihl = get(ip, 0)?;
    if v_ihl >> 4 != 4 {
        return Err(NotUdp::NotIpv4(0x0800));
    }
    let ihl = usize::from(v_ihl & 0x0F) * 4;
    let mut total = usize::from(u16::from_be_bytes([get(ip, 2)?, get(ip, 3)?]));
    if total > ip.len() && ip.len() >= ihl + 8 {
        // some VLP-16 firmware writes a total length longer than the frame into its position
        // packets' IP header: the datagram is what the frame holds, if its UDP length fits in it
        total = ip.len();
    }
    if ihl < 20 || total < ihl + 8 || total > ip.len() {
        return Err(NotUdp::Truncated);
    }
    let flags_fragment = u16::from_be_bytes([get(ip, 6)?, get(ip, 7)?]);
    if flags_fragment & 0x3FFF != 0 {
        return Err(NotUdp::Fragment);
    }
    let protocol = get(ip, 9)?;
    if protocol != 17 {
        return Err(NotUdp::NotUdp(protocol));
    }
    let addr = |at: usize| -> Result<Ipv4Addr, NotUdp> {
        Ok(Ipv4Addr::new(get(ip, at)?, get(ip, at + 1)?, get(ip, at + 2)?, get(ip, at + 3)?))
    };
    let (src_ip, dst_ip) = (addr(12)?, addr(16)?);
    let udp = ip.get(ihl..total).ok_or(NotUdp::Truncated)?;
    let port = |at: usize| -> Result<u16, NotUdp> { Ok(u16::from_be_bytes([get(udp, at)?, get(udp, at + 1)?])) };
    let (src_port, dst_port) = (port(0)?, port(2)?);
    let udp_len = usize::from(port(4)?);
    if udp_len < 8 || udp_len > udp.len() {
        return Err(NotUdp::Truncated);
    }
    Ok(Datagram {
        src: SocketAddrV4::new(src_ip, src_port),
        dst: SocketAddrV4::new(dst_ip, dst_port),
        payload: udp.get(8..udp_len).ok_or(NotUdp::Truncated)?.to_vec(),
    })
}

/// Replay speed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pace {
    /// Each packet when its capture time says, relative to the first.
    Original,
    /// No waiting.
    AsFastAsPossible,
}

/// Maps capture times onto a clock, and waits for them when replaying in real time. The stamp it
/// returns is the capture time moved to the clock (the first packet at the clock's time when it
/// was paced): the same in both paces, so a replay is deterministic however fast it runs.
#[derive(Debug, Clone)]
pub struct Pacer {
    pace: Pace,
    origin: Option<(Duration, Stamp)>,
}

impl Pacer {
    pub fn new(pace: Pace) -> Pacer {
        Pacer { pace, origin: None }
    }

    /// The stamp for a packet captured at `capture_time`, after waiting (with `sleep`) until
    /// `clock` reaches it when the pace is [`Pace::Original`]. A capture time earlier than the
    /// first packet's maps to the first packet's stamp.
    pub fn pace(&mut self, capture_time: Duration, clock: &dyn Clock, sleep: &mut dyn FnMut(Duration)) -> Stamp {
        let (t0, s0) = *self.origin.get_or_insert_with(|| (capture_time, clock.now()));
        let due = s0.saturating_add(capture_time.saturating_sub(t0));
        if self.pace == Pace::Original {
            let now = clock.now();
            if now < due {
                sleep(due.saturating_since(now));
            }
        }
        due
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::time::ManualClock;

    fn udp_frame(payload: &[u8], dst_port: u16) -> Vec<u8> {
        let mut f = vec![0u8; 12];
        f.extend_from_slice(&[0x81, 0x00, 0x00, 0x05, 0x08, 0x00]);
        let total = (20 + 8 + payload.len()) as u16;
        f.extend_from_slice(&[0x45, 0, (total >> 8) as u8, total as u8, 0, 0, 0x40, 0, 64, 17, 0, 0]);
        f.extend_from_slice(&[192, 168, 1, 201, 192, 168, 1, 102]);
        let ulen = (8 + payload.len()) as u16;
        f.extend_from_slice(&6699u16.to_be_bytes());
        f.extend_from_slice(&dst_port.to_be_bytes());
        f.extend_from_slice(&ulen.to_be_bytes());
        f.extend_from_slice(&[0, 0]);
        f.extend_from_slice(payload);
        f
    }

    #[test]
    fn a_tagged_ethernet_frame_yields_its_udp_payload() {
        let d = udp_of_frame(1, &udp_frame(b"hello", 7788)).unwrap();
        assert_eq!(d.payload, b"hello");
        assert_eq!(d.dst, SocketAddrV4::new(Ipv4Addr::new(192, 168, 1, 102), 7788));
    }

    #[test]
    fn broken_frames_are_typed_not_panics() {
        let f = udp_frame(b"hello", 7788);
        for cut in 0..f.len() {
            assert!(udp_of_frame(1, &f[..cut]).is_err(), "cut at {cut}");
        }
        let mut frag = f.clone();
        frag[24] = 0x20; // more fragments (IP header at 18, behind the VLAN tag)
        assert_eq!(udp_of_frame(1, &frag), Err(NotUdp::Fragment));
        let mut tcp = f.clone();
        tcp[27] = 6;
        assert_eq!(udp_of_frame(1, &tcp), Err(NotUdp::NotUdp(6)));
        assert_eq!(udp_of_frame(147, &f), Err(NotUdp::LinkType(147)));
    }

    #[test]
    fn pcapng_times_are_scaled_by_the_interface_resolution() {
        let raw = Duration::from_nanos(1_500_000);
        assert_eq!(scale_pcapng_time(raw, &[]), Duration::from_millis(1500));
        assert_eq!(scale_pcapng_time(raw, &[InterfaceDescriptionOption::IfTsResol(9)]), raw);
        assert_eq!(
            scale_pcapng_time(raw, &[InterfaceDescriptionOption::IfTsResol(0x80 | 10)]).as_nanos(),
            1_464_843_750_000
        );
    }

    #[test]
    fn the_pacer_waits_for_original_timing_and_maps_stamps_the_same_when_fast() {
        let clock = ManualClock::new(Stamp::from_millis(100));
        let mut slept = Vec::new();
        let mut original = Pacer::new(Pace::Original);
        let mut fast = Pacer::new(Pace::AsFastAsPossible);
        for ms in [5000u64, 5010, 5030, 5030] {
            let t = Duration::from_millis(ms);
            let s = original.pace(t, &clock, &mut |d| {
                slept.push(d);
                clock.advance(d)
            });
            assert_eq!(s, Stamp::from_millis(100 + ms - 5000));
            assert_eq!(clock.now(), s);
        }
        assert_eq!(slept, [Duration::from_millis(10), Duration::from_millis(20)]);
        let c2 = ManualClock::new(Stamp::from_millis(100));
        let s = fast.pace(Duration::from_millis(7), &c2, &mut |_| panic!("no sleep when fast"));
        assert_eq!(s, Stamp::from_millis(100));
        assert_eq!(fast.pace(Duration::from_millis(9), &c2, &mut |_| panic!()), Stamp::from_millis(102));
    }

    #[test]
    fn an_ip_total_length_longer_than_the_frame_is_read_by_its_udp_length() {
        let mut f = udp_frame(&[7u8; 512], 8308);
        // IP header at 18 (behind the VLAN tag): the total length claims 100 bytes more
        let claimed = u16::from_be_bytes([f[20], f[21]]) + 100;
        f[20..22].copy_from_slice(&claimed.to_be_bytes());
        let d = udp_of_frame(1, &f).unwrap();
        assert_eq!(d.payload.len(), 512);
        // a UDP length that does not fit either is still refused
        let ulen_at = 18 + 20 + 4;
        f[ulen_at..ulen_at + 2].copy_from_slice(&900u16.to_be_bytes());
        assert_eq!(udp_of_frame(1, &f), Err(NotUdp::Truncated));
    }
}
