//! The UDP adapter: two sockets (MSOP and DIFOP, each on its own port; a VLP-16 needs only the
//! first), bound through socket2 with `SO_REUSEADDR` and a large `SO_RCVBUF` (4 MiB by default:
//! 3 s of RS-LiDAR-16 packets, so a stalled consumer loses packets in the kernel only after that).
//! The kernel grants at most `net.core.rmem_max` (`receive_buffer_bytes` tells what it gave).
//! Each datagram is stamped with the clock the moment `recv` returns it — the one place a live LiDAR
//! packet gets its [`Stamp`]. Datagrams of the wrong length are counted as malformed and not
//! passed on; a sink that refuses a packet (its bounded queue full) has it counted as dropped.
//! [`UdpSource`] makes the sockets a [`DatagramSource`] of the one scan pipeline.

use nix::poll::{PollFd, PollFlags, PollTimeout, poll};
use socket2::{Domain, Protocol, SockAddr, Socket, Type};
use std::io;
use std::net::{SocketAddrV4, UdpSocket};
use std::os::fd::AsFd;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use super::pcap::CaptureError;
use super::pipeline::{Datagram, DatagramSource, SourceItem};
use super::{LidarConfig, LidarModel, rs16, vlp16};
use crate::time::Clock;

/// Counters, shared with whoever reports them.
#[derive(Debug, Default)]
pub struct ReceiverStats {
    pub received: AtomicU64,
    /// Datagrams of a length no packet of the model has.
    pub malformed: AtomicU64,
    /// Packets the sink refused (its queue was full).
    pub dropped: AtomicU64,
    pub socket_errors: AtomicU64,
}

impl ReceiverStats {
    fn bump(counter: &AtomicU64) {
        counter.fetch_add(1, Ordering::Relaxed);
    }

    pub fn get(counter: &AtomicU64) -> u64 {
        counter.load(Ordering::Relaxed)
    }
}

pub struct LidarReceiver {
    msop: UdpSocket,
    difop: Option<UdpSocket>,
    packet_len: usize,
}

fn bind_one(address: SocketAddrV4, receive_buffer_bytes: usize) -> io::Result<UdpSocket> {
    let socket = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP))?;
    socket.set_reuse_address(true)?;
    socket.set_recv_buffer_size(receive_buffer_bytes)?;
    socket.bind(&SockAddr::from(address))?;
    Ok(socket.into())
}

impl LidarReceiver {
    /// Binds the sockets of `config` (port 0 lets the system choose, for tests).
    pub fn bind(config: &LidarConfig) -> io::Result<LidarReceiver> {
        let buffer = config.receive_buffer_bytes as usize;
        let msop = bind_one(SocketAddrV4::new(config.bind_address, config.msop_port), buffer)?;
        let difop = match config.model {
            LidarModel::Vlp16 => None,
            _ => Some(bind_one(SocketAddrV4::new(config.bind_address, config.difop_port), buffer)?),
        };
        let packet_len = if config.model == LidarModel::Vlp16 { vlp16::PACKET_LEN } else { rs16::PACKET_LEN };
        Ok(LidarReceiver { msop, difop, packet_len })
    }

    /// The bound sockets (MSOP, DIFOP) and the packet length, for a caller that waits on them its
    /// own way (the daemon's tokio reactor).
    pub fn into_sockets(self) -> (UdpSocket, Option<UdpSocket>, usize) {
        (self.msop, self.difop, self.packet_len)
    }

    /// The bound (MSOP, DIFOP) ports.
    pub fn local_ports(&self) -> io::Result<(u16, Option<u16>)> {
        let difop = match &self.difop {
            Some(s) => Some(s.local_addr()?.port()),
            None => None,
        };
        Ok((self.msop.local_addr()?.port(), difop))
    }

    /// The receive buffer the kernel granted (Linux reports twice the request, for bookkeeping).
    pub fn receive_buffer_bytes(&self) -> io::Result<usize> {
        socket2::SockRef::from(&self.msop).recv_buffer_size()
    }

    /// Waits up to `timeout` for a datagram on either socket. `Ok(None)`: nothing came, or what
    /// came was malformed (counted).
    pub fn receive(&self, clock: &dyn Clock, timeout: Duration, stats: &ReceiverStats) -> io::Result<Option<Datagram>> {
        let mut fds = vec![PollFd::new(self.msop.as_fd(), PollFlags::POLLIN)];
        if let Some(d) = &self.difop {
            fds.push(PollFd::new(d.as_fd(), PollFlags::POLLIN));
        }
        let ms = PollTimeout::try_from(timeout).unwrap_or(PollTimeout::MAX);
        match poll(&mut fds, ms) {
            Ok(0) => return Ok(None),
            Ok(_) => {}
            Err(nix::errno::Errno::EINTR) => return Ok(None),
            Err(e) => return Err(e.into()),
        }
        let ready: Vec<bool> = fds.iter().map(|f| f.any().unwrap_or(false)).collect();
        drop(fds);
        let socket = match (ready.first(), ready.get(1), &self.difop) {
            (_, Some(true), Some(d)) => d,
            (Some(true), _, _) => &self.msop,
            _ => return Ok(None),
        };
        // one byte more than a packet, so that an oversized datagram shows as such
        let mut buf = vec![0u8; self.packet_len + 1];
        let (len, from) = socket.recv_from(&mut buf)?;
        let stamp = clock.now();
        ReceiverStats::bump(&stats.received);
        if len != self.packet_len {
            ReceiverStats::bump(&stats.malformed);
            return Ok(None);
        }
        buf.truncate(len);
        let src = match from {
            std::net::SocketAddr::V4(a) => Some(a),
            std::net::SocketAddr::V6(_) => None,
        };
        Ok(Some(Datagram { stamp, src, dst_port: socket.local_addr()?.port(), payload: buf }))
    }

    /// Receives until `stop` is set, handing each packet to `sink`; `sink` returns false when it
    /// could not take the packet (counted as dropped). Socket errors are counted and retried.
    pub fn run(
        &self,
        clock: &dyn Clock,
        stop: &AtomicBool,
        stats: &ReceiverStats,
        poll_interval: Duration,
        mut sink: impl FnMut(Datagram) -> bool,
    ) {
        while !stop.load(Ordering::Acquire) {
            match self.receive(clock, poll_interval, stats) {
                Ok(Some(packet)) => {
                    if !sink(packet) {
                        ReceiverStats::bump(&stats.dropped);
                    }
                }
                Ok(None) => {}
                Err(_) => {
                    ReceiverStats::bump(&stats.socket_errors);
                    std::thread::sleep(poll_interval.min(Duration::from_millis(10)));
                }
            }
        }
    }
}

/// The sockets as a source of the scan pipeline: waits up to `timeout` for each datagram.
pub struct UdpSource<'a> {
    pub receiver: &'a LidarReceiver,
    pub clock: &'a dyn Clock,
    pub timeout: Duration,
    pub stats: &'a ReceiverStats,
}

impl DatagramSource for UdpSource<'_> {
    fn next_item(&mut self) -> Result<SourceItem, CaptureError> {
        Ok(match self.receiver.receive(self.clock, self.timeout, self.stats)? {
            Some(d) => SourceItem::Datagram(d),
            None => SourceItem::Idle,
        })
    }
}
