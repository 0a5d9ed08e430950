//! The UDP receiver on the loopback interface: MSOP and DIFOP on their own sockets, a stamp at
//! receive, malformed datagrams counted and not passed on, a full sink counted as dropped.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use orchard_nav::lidar::pipeline::{DatagramSource, SourceItem};
use orchard_nav::lidar::receiver::{LidarReceiver, ReceiverStats, UdpSource};
use orchard_nav::lidar::rs16::{Difop, Msop};
use orchard_nav::lidar::{LidarConfig, LidarModel};
use orchard_nav::time::{Clock, ManualClock, Stamp, SystemClock};
use std::net::{Ipv4Addr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

fn loopback(model: LidarModel) -> LidarConfig {
    LidarConfig { model, bind_address: Ipv4Addr::LOCALHOST, msop_port: 0, difop_port: 0, ..LidarConfig::default() }
}

#[test]
fn msop_and_difop_arrive_on_their_own_ports_stamped_and_bad_lengths_are_counted() {
    let rx = LidarReceiver::bind(&loopback(LidarModel::Rs16)).unwrap();
    let (msop_port, difop_port) = rx.local_ports().unwrap();
    let difop_port = difop_port.unwrap();
    // the kernel grants at most net.core.rmem_max (Linux reports twice the bytes it books)
    let rmem_max: usize =
        std::fs::read_to_string("/proc/sys/net/core/rmem_max").map_or(0, |s| s.trim().parse().unwrap());
    let granted = rx.receive_buffer_bytes().unwrap();
    assert!(granted >= (2 * rmem_max).min(4 * 1024 * 1024), "granted {granted}, rmem_max {rmem_max}");
    let tx = UdpSocket::bind((Ipv4Addr::LOCALHOST, 0)).unwrap();
    let msop = Msop::default().encode().unwrap();
    let difop = Difop { rpm: 600, ..Difop::default() }.encode().unwrap();
    tx.send_to(&msop[..100], (Ipv4Addr::LOCALHOST, msop_port)).unwrap();
    tx.send_to(&msop, (Ipv4Addr::LOCALHOST, msop_port)).unwrap();
    tx.send_to(&difop, (Ipv4Addr::LOCALHOST, difop_port)).unwrap();
    let mut big = msop.to_vec();
    big.push(0);
    tx.send_to(&big, (Ipv4Addr::LOCALHOST, msop_port)).unwrap();

    let clock = ManualClock::new(Stamp::from_millis(42));
    let stats = ReceiverStats::default();
    let mut got = Vec::new();
    for _ in 0..50 {
        if let Some(r) = rx.receive(&clock, Duration::from_millis(100), &stats).unwrap() {
            got.push(r);
        }
        if got.len() == 2 && ReceiverStats::get(&stats.received) == 4 {
            break;
        }
    }
    assert_eq!(got.len(), 2);
    assert!(got.iter().any(|r| r.dst_port == msop_port && r.payload == msop));
    assert!(got.iter().any(|r| r.dst_port == difop_port && r.payload == difop));
    assert!(got.iter().all(|r| {
        r.src
            == Some(
                tx.local_addr()
                    .map(|a| match a {
                        std::net::SocketAddr::V4(a) => a,
                        std::net::SocketAddr::V6(_) => unreachable!(),
                    })
                    .unwrap(),
            )
    }));
    assert!(got.iter().all(|r| r.stamp == Stamp::from_millis(42)), "stamped with the clock at receive");
    assert_eq!(ReceiverStats::get(&stats.malformed), 2, "100 bytes and 1249 bytes");
    // nothing more: a timeout is Ok(None), and the same socket as a pipeline source is idle
    assert_eq!(rx.receive(&clock, Duration::from_millis(20), &stats).unwrap(), None);
    let mut source = UdpSource { receiver: &rx, clock: &clock, timeout: Duration::from_millis(20), stats: &stats };
    assert_eq!(source.next_item().unwrap(), SourceItem::Idle);
    tx.send_to(&msop, (Ipv4Addr::LOCALHOST, msop_port)).unwrap();
    assert!(matches!(source.next_item().unwrap(), SourceItem::Datagram(d) if d.payload == msop));
}

#[test]
fn run_hands_packets_to_the_sink_counts_refusals_and_stops_when_told() {
    let rx = LidarReceiver::bind(&loopback(LidarModel::Vlp16)).unwrap();
    let (port, difop) = rx.local_ports().unwrap();
    assert_eq!(difop, None, "a VLP-16 has no DIFOP socket");
    let tx = UdpSocket::bind((Ipv4Addr::LOCALHOST, 0)).unwrap();
    let stop = AtomicBool::new(false);
    let stats = ReceiverStats::default();
    let clock = SystemClock::new();
    let mut taken = 0;
    std::thread::scope(|s| {
        s.spawn(|| {
            for i in 0..10u8 {
                tx.send_to(&[i; 1206], (Ipv4Addr::LOCALHOST, port)).unwrap();
            }
        });
        rx.run(&clock, &stop, &stats, Duration::from_millis(20), |r| {
            assert_eq!(r.payload.len(), 1206);
            assert!(r.stamp <= clock.now());
            taken += 1;
            if taken == 10 {
                stop.store(true, Ordering::Release);
            }
            taken % 2 == 0 // every other packet: "queue full"
        });
    });
    assert_eq!(taken, 10);
    assert_eq!(ReceiverStats::get(&stats.dropped), 5);
    assert_eq!(ReceiverStats::get(&stats.received), 10);
}
