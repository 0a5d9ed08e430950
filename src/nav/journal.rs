//! What a run of the navigation core records: everything it took, in the order it took it, and
//! what it decided — so that a replay of the recording makes the same decisions. `run --record`
//! and `experiment --record` write it; `replay` reads it.
//!
//! A recording folder:
//!
//! | file | what |
//! |---|---|
//! | `recording.json` | the time base (one UTC anchor) and the streams |
//! | `gnss.raw` | the receiver's bytes (its IMU sentences among them), each chunk at its admitted stamp |
//! | `lidar.pcap` | the LiDAR's datagrams (capture time = time base + stamp, nanoseconds) |
//! | `inputs.jsonl` | everything else the core took, in order: quiet time that completed a GNSS epoch, the odometer's poses (which scan, when it came back), the measured track speeds, the control ticks |
//! | `decisions.jsonl` | one [`Decision`](super::core::Decision) per control tick |
//! | `events.jsonl` | the localizer's and the daemon's events |
//!
//! Pure: [`Journal`] writes into whatever `Write` it is given (the daemon's buffered files behind its
//! recorder thread, the experiment's files written beside their place); opening them is the caller's.

use serde::{Deserialize, Serialize};
use std::io::Write;
use std::net::{Ipv4Addr, SocketAddrV4};
use std::time::Duration;

use crate::lidar::pcap_writer::{Endpoint, UdpCaptureWriter};
use crate::lidar::pipeline::Datagram;
use crate::record::{RawHeader, RawWriter};
use crate::time::{Stamp, TimeBase};

/// Files of a recording folder.
pub const GNSS_RAW: &str = "gnss.raw";
pub const LIDAR_PCAP: &str = "lidar.pcap";
pub const INPUTS: &str = "inputs.jsonl";
pub const DECISIONS: &str = "decisions.jsonl";
pub const EVENTS: &str = "events.jsonl";

/// One line of `inputs.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "k", rename_all = "snake_case")]
pub enum Input {
    /// The GNSS port was quiet up to `t_ns` and an epoch completed on it.
    Quiet { t_ns: u64 },
    /// The GNSS port closed at `t_ns` (it is reopened): the decoder flushed what it held.
    GnssEnd { t_ns: u64 },
    /// The odometer's result for the scan ending at `scan_end_ns` came back at `t_ns`; `anchor`
    /// counts the odometer's resets before it, its own restarts included (`None`: the scan gave no
    /// pose); `resets`, the localizer's re-anchorings it had applied before the scan (recordings
    /// made before it was written leave it out: then `anchor` stands for it).
    Odom {
        t_ns: u64,
        scan_end_ns: u64,
        anchor: Option<u32>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        resets: Option<u32>,
    },
    /// The driver measured these track speeds.
    Tracks { t_ns: u64, left_mps: f64, right_mps: f64 },
    /// A control tick.
    Tick { t_ns: u64 },
}

impl Input {
    pub fn t_ns(&self) -> u64 {
        match self {
            Input::Quiet { t_ns }
            | Input::GnssEnd { t_ns }
            | Input::Odom { t_ns, .. }
            | Input::Tracks { t_ns, .. }
            | Input::Tick { t_ns } => *t_ns,
        }
    }
}

/// One thing to record.
#[derive(Debug)]
pub enum Item {
    Gnss(Stamp, Vec<u8>),
    Datagram(Datagram),
    Input(Input),
    Decision(String),
    Event(String),
}

/// Where the recorded datagrams say they went (the capture's Ethernet and IP headers).
const LIDAR_SRC_MAC: [u8; 6] = [0x40, 0x2c, 0x76, 0, 0, 1];
const LIDAR_DST_MAC: [u8; 6] = [0x02, 0, 0, 0, 0, 1];

/// The five streams of a recording folder, each into its own writer.
pub struct Journal<W: Write> {
    gnss: Option<RawWriter<W>>,
    lidar: Option<UdpCaptureWriter<W>>,
    inputs: W,
    decisions: W,
    events: W,
    time_base: TimeBase,
    lidar_dst: Ipv4Addr,
}

/// The writers of a journal, by file.
pub struct Writers<W> {
    pub gnss: W,
    pub lidar: W,
    pub inputs: W,
    pub decisions: W,
    pub events: W,
}

impl<W: Write> Journal<W> {
    /// A journal on `w`; `source` names who recorded it (in `gnss.raw`'s header), `lidar_dst` the
    /// address the datagrams are recorded as sent to.
    pub fn new(w: Writers<W>, time_base: TimeBase, source: &str, lidar_dst: Ipv4Addr) -> Result<Journal<W>, String> {
        let mut header = RawHeader::new("gnss");
        header.source = Some(source.to_owned());
        header.start_unix_s = Some(time_base.unix_ns_at_zero as f64 * 1e-9);
        let gnss = RawWriter::new(w.gnss, &header).map_err(|e| format!("{GNSS_RAW}: {e}"))?;
        let lidar = UdpCaptureWriter::new(w.lidar).map_err(|e| format!("{LIDAR_PCAP}: {e}"))?;
        Ok(Journal {
            gnss: Some(gnss),
            lidar: Some(lidar),
            inputs: w.inputs,
            decisions: w.decisions,
            events: w.events,
            time_base,
            lidar_dst,
        })
    }

    /// Writes one item; the error names the file.
    pub fn write(&mut self, item: Item) -> Result<(), String> {
        let line = |w: &mut W, s: &str, name: &str| {
            w.write_all(s.as_bytes()).and_then(|()| w.write_all(b"\n")).map_err(|e| format!("{name}: {e}"))
        };
        match item {
            Item::Gnss(t, bytes) => match &mut self.gnss {
                Some(g) => g.write(t, &bytes).map_err(|e| format!("{GNSS_RAW}: {e}")),
                None => Ok(()),
            },
            Item::Datagram(d) => {
                let src =
                    Endpoint { mac: LIDAR_SRC_MAC, addr: d.src.unwrap_or(SocketAddrV4::new(Ipv4Addr::UNSPECIFIED, 0)) };
                let dst = Endpoint { mac: LIDAR_DST_MAC, addr: SocketAddrV4::new(self.lidar_dst, d.dst_port) };
                let at = Duration::from_nanos(self.time_base.unix_ns(d.stamp));
                match &mut self.lidar {
                    Some(l) => l.write(at, &src, &dst, &d.payload).map_err(|e| format!("{LIDAR_PCAP}: {e}")),
                    None => Ok(()),
                }
            }
            Item::Input(i) => line(&mut self.inputs, &serde_json::to_string(&i).unwrap_or_default(), INPUTS),
            Item::Decision(s) => line(&mut self.decisions, &s, DECISIONS),
            Item::Event(s) => line(&mut self.events, &s, EVENTS),
        }
    }

    /// Flushes every stream and hands the writers back (to be closed or committed by their owner).
    pub fn finish(mut self) -> Result<Writers<W>, String> {
        let flush = |w: &mut W, name: &str| w.flush().map_err(|e| format!("{name}: {e}"));
        let mut gnss =
            self.gnss.take().ok_or("gnss.raw: finished twice")?.finish().map_err(|e| format!("{GNSS_RAW}: {e}"))?;
        flush(&mut gnss, GNSS_RAW)?;
        let mut lidar = self.lidar.take().ok_or("lidar.pcap: finished twice")?.into_inner();
        flush(&mut lidar, LIDAR_PCAP)?;
        flush(&mut self.inputs, INPUTS)?;
        flush(&mut self.decisions, DECISIONS)?;
        flush(&mut self.events, EVENTS)?;
        Ok(Writers { gnss, lidar, inputs: self.inputs, decisions: self.decisions, events: self.events })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_stream_gets_its_own_items_and_inputs_round_trip() {
        let w = || Vec::<u8>::new();
        let writers = Writers { gnss: w(), lidar: w(), inputs: w(), decisions: w(), events: w() };
        let base = TimeBase { unix_ns_at_zero: 1_715_679_000_000_000_000 };
        let mut j = Journal::new(writers, base, "test", Ipv4Addr::LOCALHOST).unwrap_or_else(|e| panic!("{e}"));
        let input = Input::Odom { t_ns: 5, scan_end_ns: 3, anchor: Some(2), resets: Some(1) };
        for item in [
            Item::Gnss(Stamp(1), b"$GPGGA\r\n".to_vec()),
            Item::Input(input.clone()),
            Item::Decision("{\"t_ns\":7}".into()),
            Item::Event("{\"event\":\"x\"}".into()),
        ] {
            j.write(item).unwrap_or_else(|e| panic!("{e}"));
        }
        let out = j.finish().unwrap_or_else(|e| panic!("{e}"));
        let inputs = String::from_utf8(out.inputs).unwrap_or_default();
        assert_eq!(serde_json::from_str::<Input>(inputs.trim_end()).ok(), Some(input));
        assert_eq!(out.decisions, b"{\"t_ns\":7}\n");
        assert_eq!(out.events, b"{\"event\":\"x\"}\n");
        assert!(out.gnss.windows(8).any(|w| w == b"$GPGGA\r\n"), "the bytes are in gnss.raw");
        assert!(out.lidar.len() >= 24, "a capture header at least");
    }
}
