//! The drive state machine against the twin, on a manual clock: every frame the machine sends goes
//! through the KEYA (or Modbus) codec to the twin, every answer back through the codec to the machine.
//! No I/O, no sleeping: a second of driving takes microseconds, and each test is deterministic.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use orchard_nav::motor::can::CanFrame;
use orchard_nav::motor::keya::{Channel, Command, DualFaults, HeartbeatLayout, SingleFaults};
use orchard_nav::motor::machine::{DriveMachine, Protocol, Timing};
use orchard_nav::motor::protocol::{Exchange, KeyaProtocol, ZlacProtocol};
use orchard_nav::motor::twin::{KeyaTwin, ZlacTwin};
use orchard_nav::motor::zlac8015d::{Direction, Request, Response, RtuFramer, ZlacFaults, control, reg};
use orchard_nav::motor::{DriverKind, MotorConfig, Side, SpeedScale};
use orchard_nav::msg::DrivePhase;
use orchard_nav::msg::TrackSpeeds;
use orchard_nav::time::Stamp;
use std::time::Duration;

const MS: Duration = Duration::from_millis(1);

fn machine<P: Protocol>(p: P, c: &MotorConfig) -> DriveMachine<P> {
    DriveMachine::new(p, Timing::from_config(c), SpeedScale::from_config(c), Stamp::ZERO)
}

/// The machine and a KEYA twin on an ideal bus.
struct KeyaBench {
    m: DriveMachine<KeyaProtocol>,
    twin: KeyaTwin,
    config: MotorConfig,
    t: Stamp,
    sent: Vec<(Stamp, Command)>,
    /// When set, the bus delivers nothing in either direction (a pulled connector).
    cut: bool,
}

impl KeyaBench {
    fn new(config: MotorConfig) -> KeyaBench {
        KeyaBench {
            m: machine(KeyaProtocol::from_config(&config), &config),
            twin: KeyaTwin::new(&config),
            config,
            t: Stamp::ZERO,
            sent: Vec::new(),
            cut: false,
        }
    }

    fn frame(&self, c: Command) -> CanFrame {
        c.to_frame(self.config.node_id, self.config.keya.speed_encoding)
    }

    fn step(&mut self) {
        while let Some(command) = self.m.poll(self.t) {
            self.sent.push((self.t, command));
            if self.cut {
                continue;
            }
            let mut answers = Vec::new();
            self.twin.on_frame(self.t, &self.frame(command), &mut answers);
            for a in answers {
                self.m.handle(self.t, &a);
            }
        }
        let mut heartbeats = Vec::new();
        self.twin.tick(self.t, &mut heartbeats);
        if !self.cut {
            for h in heartbeats {
                self.m.handle(self.t, &h);
            }
        }
        self.t = self.t.saturating_add(MS);
    }

    fn run(&mut self, d: Duration) {
        let end = self.t.saturating_add(d);
        while self.t < end {
            self.step();
        }
    }

    /// Drives like the 4 Hz path tracker: a fresh command every 250 ms.
    fn drive(&mut self, speeds: TrackSpeeds, d: Duration) {
        let end = self.t.saturating_add(d);
        while self.t < end {
            self.m.set_command(speeds, self.t);
            self.run(Duration::from_millis(250).min(end.saturating_since(self.t)));
        }
    }

    fn tracks(&self) -> TrackSpeeds {
        self.twin.report().tracks
    }
}

fn close(a: TrackSpeeds, b: TrackSpeeds) -> bool {
    // one command unit is 0.3 rpm = 1e-4 m/s at the default gear
    (a.left_mps - b.left_mps).abs() < 2e-4 && (a.right_mps - b.right_mps).abs() < 2e-4
}

const FORWARD: TrackSpeeds = TrackSpeeds { left_mps: 0.5, right_mps: 0.3 };

#[test]
fn the_drive_enables_both_channels_then_follows_a_fresh_command() {
    let mut b = KeyaBench::new(MotorConfig::default());
    b.drive(FORWARD, Duration::from_millis(300));
    assert_eq!(b.m.phase(), DrivePhase::Running);
    assert_eq!(b.twin.report().enabled, [true, true]);
    assert!(close(b.tracks(), FORWARD), "{:?}", b.tracks());
    let s = b.m.status();
    assert!(close(s.commanded, FORWARD), "{:?}", s.commanded);
    assert_eq!(s.counters.reply_timeouts, 0);
    // the first commands were the two enables, and no speed but zero went out before both were acked
    assert_eq!(b.sent[0].1, Command::Enable(Channel::A));
    assert_eq!(b.sent[1].1, Command::Enable(Channel::B));
    let first_moving = b.sent.iter().position(|(_, c)| matches!(c, Command::SetSpeed(_, v) if *v != 0)).unwrap();
    assert!(b.sent[..first_moving].iter().all(|(_, c)| !matches!(c, Command::SetSpeed(_, v) if *v != 0)));
    // the right side is mirrored: a forward command is a negative motor speed
    assert!(b.sent.iter().any(|(_, c)| matches!(c, Command::SetSpeed(Channel::B, v) if *v < 0)));
}

#[test]
fn both_speeds_go_out_every_send_period_well_inside_the_watchdog() {
    let mut b = KeyaBench::new(MotorConfig::default());
    b.drive(FORWARD, Duration::from_secs(2));
    let speeds_a: Vec<Stamp> =
        b.sent.iter().filter(|(_, c)| matches!(c, Command::SetSpeed(Channel::A, _))).map(|(t, _)| *t).collect();
    let gaps: Vec<u64> = speeds_a.windows(2).map(|w| w[1].saturating_since(w[0]).as_millis() as u64).collect();
    assert!(gaps.iter().all(|&g| g == 50), "{gaps:?}");
    assert_eq!(speeds_a.len(), 40);
    assert_eq!(b.twin.report().counters.watchdog_trips, 0);
}

#[test]
fn a_stale_command_is_replaced_by_zero_with_the_channels_held() {
    let mut b = KeyaBench::new(MotorConfig::default());
    b.drive(FORWARD, Duration::from_millis(500));
    let last = b.t;
    b.m.set_command(FORWARD, last);
    b.run(Duration::from_millis(550));
    assert!(close(b.tracks(), FORWARD), "still fresh 550 ms after the last command: {:?}", b.tracks());
    b.run(Duration::from_millis(150));
    assert_eq!(
        b.tracks(),
        TrackSpeeds::ZERO,
        "stale {} ms after the last command",
        b.t.saturating_since(last).as_millis()
    );
    let s = b.m.status();
    assert_eq!((s.phase, s.command_fresh, s.counters.stale_commands), (DrivePhase::Running, false, 1));
    assert_eq!(b.twin.report().enabled, [true, true], "zero with enable holds the tracks");
    // a fresh command moves the tracks again
    b.drive(FORWARD, Duration::from_millis(100));
    assert!(close(b.tracks(), FORWARD));
}

#[test]
fn a_command_stamped_in_the_future_is_not_trusted() {
    let mut b = KeyaBench::new(MotorConfig::default());
    b.run(Duration::from_millis(200));
    b.m.set_command(FORWARD, b.t.saturating_add(Duration::from_secs(60)));
    b.run(Duration::from_millis(200));
    assert_eq!(b.tracks(), TrackSpeeds::ZERO);
}

#[test]
fn non_finite_and_excessive_commands_are_zeroed_or_bounded() {
    let mut b = KeyaBench::new(MotorConfig::default());
    b.drive(TrackSpeeds { left_mps: f64::NAN, right_mps: 0.2 }, Duration::from_millis(300));
    assert_eq!(b.tracks(), TrackSpeeds::ZERO);
    assert!(b.m.status().counters.invalid_commands > 0);
    b.drive(TrackSpeeds { left_mps: 5.0, right_mps: -5.0 }, Duration::from_millis(300));
    let max = b.config.max_track_speed_mps();
    assert!(close(b.tracks(), TrackSpeeds { left_mps: max, right_mps: -max }), "{:?}", b.tracks());
    assert!(b.m.status().counters.saturated_commands > 0);
}

#[test]
fn a_fault_zeroes_and_disables_then_re_enables_once_it_has_cleared() {
    let mut b = KeyaBench::new(MotorConfig::default());
    b.drive(FORWARD, Duration::from_millis(500));
    b.twin.inject_fault(Side::Right, DualFaults::ROTOR_SENSOR);
    b.drive(FORWARD, Duration::from_millis(150));
    let s = b.m.status();
    assert_eq!(s.phase, DrivePhase::Faulted);
    assert_eq!(s.counters.faults_seen, 1);
    assert_eq!(s.commanded, TrackSpeeds::ZERO);
    assert_eq!(b.twin.report().enabled, [false, false], "both channels are disabled, not just the faulted one");
    assert_eq!(b.tracks(), TrackSpeeds::ZERO);
    assert_eq!(s.reports[1].unwrap().word & DualFaults::ROTOR_SENSOR, DualFaults::ROTOR_SENSOR);
    // while the fault persists, nothing is re-enabled
    b.drive(FORWARD, Duration::from_secs(3));
    assert_eq!(b.m.phase(), DrivePhase::Faulted);
    assert!(!b.sent.iter().rev().take(100).any(|(_, c)| matches!(c, Command::Enable(_))));
    // cleared: clean for fault_clear_ms (1 s), then enabled and driving again
    b.twin.clear_faults();
    b.drive(FORWARD, Duration::from_millis(900));
    assert_eq!(b.m.phase(), DrivePhase::Faulted, "not yet clean for a full second");
    b.drive(FORWARD, Duration::from_millis(400));
    assert_eq!(b.m.phase(), DrivePhase::Running);
    assert!(close(b.tracks(), FORWARD));
    assert_eq!(b.m.status().counters.reenables, 1);
}

#[test]
fn silence_is_a_comm_loss_and_the_drive_recovers_when_the_driver_answers_again() {
    let mut b = KeyaBench::new(MotorConfig::default());
    b.drive(FORWARD, Duration::from_millis(500));
    b.twin.set_silent(true);
    let silent_at = b.t;
    b.drive(FORWARD, Duration::from_millis(400));
    let s = b.m.status();
    assert_eq!((s.phase, s.counters.comm_losses), (DrivePhase::CommLost, 1));
    assert_eq!(s.commanded, TrackSpeeds::ZERO);
    // the twin still hears: the blind zero and disable stopped it
    assert_eq!(b.tracks(), TrackSpeeds::ZERO);
    let lost_at = b.sent.iter().position(|(t, c)| *t > silent_at && matches!(c, Command::Disable(_))).unwrap();
    let when = b.sent[lost_at].0.saturating_since(silent_at).as_millis();
    assert!((250..=360).contains(&when), "disable {when} ms after the driver fell silent");
    b.twin.set_silent(false);
    b.drive(FORWARD, Duration::from_millis(1300));
    assert_eq!(b.m.phase(), DrivePhase::Running);
    assert!(close(b.tracks(), FORWARD));
    assert_eq!(b.m.status().counters.reenables, 1);
}

#[test]
fn a_cut_bus_trips_the_drivers_watchdog_and_the_drive_recovers_after_reconnection() {
    let mut b = KeyaBench::new(MotorConfig::default());
    b.drive(FORWARD, Duration::from_millis(500));
    b.cut = true;
    b.drive(FORWARD, Duration::from_millis(1500));
    assert_eq!(b.twin.report().counters.watchdog_trips, 1, "the second line of defence");
    assert_eq!(b.tracks(), TrackSpeeds::ZERO);
    assert_eq!(b.m.phase(), DrivePhase::CommLost);
    b.cut = false;
    b.drive(FORWARD, Duration::from_millis(1500));
    assert_eq!(b.m.phase(), DrivePhase::Running);
    assert!(close(b.tracks(), FORWARD));
}

#[test]
fn a_channel_that_drops_out_without_a_fault_is_re_enabled() {
    let mut b = KeyaBench::new(MotorConfig::default());
    b.drive(FORWARD, Duration::from_millis(500));
    // someone else on the bus disables channel A
    let mut ignored = Vec::new();
    let disable = b.frame(Command::Disable(Channel::A));
    b.twin.on_frame(b.t, &disable, &mut ignored);
    assert!(!b.twin.report().enabled[0]);
    b.drive(FORWARD, Duration::from_millis(200));
    assert_eq!(b.m.phase(), DrivePhase::Running);
    assert_eq!(b.twin.report().enabled, [true, true]);
    assert_eq!(b.m.status().counters.reenables, 1);
    assert!(close(b.tracks(), FORWARD));
}

#[test]
fn shutdown_sends_zero_then_disable_and_ends_stopped() {
    let mut b = KeyaBench::new(MotorConfig::default());
    b.drive(FORWARD, Duration::from_millis(500));
    let before = b.sent.len();
    b.m.shutdown();
    b.drive(FORWARD, Duration::from_millis(100));
    assert!(b.m.is_stopped());
    let tail: Vec<Command> = b.sent[before..].iter().map(|(_, c)| *c).collect();
    assert_eq!(
        tail,
        vec![
            Command::SetSpeed(Channel::A, 0),
            Command::SetSpeed(Channel::B, 0),
            Command::Disable(Channel::A),
            Command::Disable(Channel::B)
        ]
    );
    assert_eq!(b.twin.report().enabled, [false, false]);
    assert_eq!(b.m.status().commanded, TrackSpeeds::ZERO);
}

#[test]
fn the_stop_sequence_for_drop_is_zero_then_disable() {
    let c = MotorConfig { left_channel: Channel::B, ..MotorConfig::default() };
    let mut m = machine(KeyaProtocol::from_config(&c), &c);
    assert_eq!(
        m.stop_sequence(),
        vec![
            Command::SetSpeed(Channel::B, 0),
            Command::SetSpeed(Channel::A, 0),
            Command::Disable(Channel::B),
            Command::Disable(Channel::A)
        ]
    );
}

#[test]
fn requests_are_serialised_and_a_dead_bus_gets_no_backlog() {
    let mut b = KeyaBench::new(MotorConfig::default());
    b.cut = true;
    b.drive(FORWARD, Duration::from_secs(2));
    let s = b.m.status();
    // one request per reply timeout at most
    let gaps: Vec<u128> = b.sent.windows(2).map(|w| w[1].0.saturating_since(w[0].0).as_millis()).collect();
    let timeout = b.config.reply_timeout_ms as u128;
    assert!(gaps.iter().all(|&g| g >= timeout), "{:?}", &gaps[..20.min(gaps.len())]);
    let n = b.sent.len() as u64;
    assert!((n - 1..=n).contains(&s.counters.reply_timeouts), "every request but the one in flight timed out");
    // lost: one status probe per period, nothing piled up behind it
    assert_eq!(s.phase, DrivePhase::CommLost);
    let last_second: Vec<Command> =
        b.sent.iter().filter(|(t, _)| *t >= Stamp::from_millis(1000)).map(|(_, c)| *c).collect();
    assert_eq!(last_second, vec![Command::Query(orchard_nav::motor::keya::Query::Faults); 20]);
    assert!(b.sent.iter().all(|(_, c)| !matches!(c, Command::SetSpeed(_, v) if *v != 0)), "never moved");
}

#[test]
fn frames_of_other_nodes_are_ignored_and_garbage_is_counted() {
    let mut b = KeyaBench::new(MotorConfig::default());
    b.drive(FORWARD, Duration::from_millis(300));
    let other = orchard_nav::motor::keya::Reply::WriteAck { index: 0x200C }.to_frame(2);
    b.m.handle(b.t, &other);
    let short = CanFrame::new(orchard_nav::motor::can::CanId::Extended(0x0580_0001), &[0x60]).unwrap();
    b.m.handle(b.t, &short);
    let s = b.m.status();
    assert_eq!((s.counters.ignored, s.counters.decode_errors), (1, 1));
    assert!(s.last_decode_error.unwrap().contains("1 data bytes"));
    assert_eq!(s.phase, DrivePhase::Running);
}

#[test]
fn a_single_channel_heartbeat_fault_is_a_fault_and_the_watchdog_state_is_not() {
    let config = MotorConfig {
        keya: orchard_nav::motor::KeyaConfig { heartbeat_layout: HeartbeatLayout::Single, ..Default::default() },
        ..MotorConfig::default()
    };
    let mut b = KeyaBench::new(config);
    b.drive(FORWARD, Duration::from_millis(300));
    assert_eq!(b.m.phase(), DrivePhase::Running);
    assert!(b.m.status().counters.heartbeats > 10, "20 ms heartbeats");
    // a watchdog trip (disabled + CAN disconnected) is a state: re-enabled, not a fault
    b.cut = true;
    b.drive(FORWARD, Duration::from_millis(1100));
    b.cut = false;
    b.drive(FORWARD, Duration::from_millis(1500));
    assert_eq!(b.m.phase(), DrivePhase::Running);
    assert_eq!(b.m.status().counters.faults_seen, 0);
    b.twin.inject_fault(Side::Left, SingleFaults::OVER_CURRENT);
    b.drive(FORWARD, Duration::from_millis(50));
    assert_eq!(b.m.phase(), DrivePhase::Faulted);
    assert_eq!(b.m.status().counters.faults_seen, 1);
}

/// The machine and a ZLAC8015D twin, every request and response through the RTU codec and framer.
struct ZlacBench {
    m: DriveMachine<ZlacProtocol>,
    twin: ZlacTwin,
    t: Stamp,
    sent: Vec<Request>,
}

impl ZlacBench {
    fn new(config: MotorConfig) -> ZlacBench {
        ZlacBench {
            m: machine(ZlacProtocol::from_config(&config), &config),
            twin: ZlacTwin::new(&config),
            t: Stamp::ZERO,
            sent: Vec::new(),
        }
    }

    fn step(&mut self) {
        while let Some(request) = self.m.poll(self.t) {
            self.sent.push(request);
            let mut bytes = Vec::new();
            request.encode(&mut bytes);
            let mut answer = Vec::new();
            self.twin.on_bytes(self.t, &bytes, &mut answer);
            let mut framer = RtuFramer::new(Direction::Response);
            let mut responses = Vec::new();
            framer.push(&answer, |f| responses.push(Response::decode(f.unwrap()).unwrap()));
            for response in responses {
                self.m.handle(self.t, &Exchange { request: Some(request), response });
            }
        }
        self.twin.tick(self.t);
        self.t = self.t.saturating_add(MS);
    }

    fn drive(&mut self, speeds: TrackSpeeds, d: Duration) {
        let end = self.t.saturating_add(d);
        while self.t < end {
            if self.t.as_nanos().is_multiple_of(250_000_000) {
                self.m.set_command(speeds, self.t);
            }
            self.step();
        }
    }
}

#[test]
fn the_zlac_is_configured_enabled_and_driven_in_velocity_mode() {
    let config = MotorConfig { driver: DriverKind::Zlac8015d, ..MotorConfig::default() };
    let mut b = ZlacBench::new(config);
    b.drive(FORWARD, Duration::from_millis(300));
    assert_eq!(b.m.phase(), DrivePhase::Running);
    let r = b.twin.report();
    // whole-rpm resolution: 1 rpm is 3.5e-4 m/s at the default gear
    assert!((r.tracks.left_mps - 0.5).abs() < 4e-4 && (r.tracks.right_mps - 0.3).abs() < 4e-4, "{r:?}");
    let mode =
        b.sent.iter().position(|r| matches!(r, Request::WriteSingle { address: reg::MODE, value: 3, .. })).unwrap();
    let enable = b
        .sent
        .iter()
        .position(|r| matches!(r, Request::WriteSingle { address: reg::CONTROL, value: control::ENABLE, .. }))
        .unwrap();
    assert!(mode < enable, "velocity mode is set before enabling");
    let measured = b.m.status().telemetry.track_mps;
    assert!(measured.iter().all(|v| v.is_some()), "the speed poll reports both sides: {measured:?}");
}

#[test]
fn a_latched_zlac_alarm_is_cleared_after_its_cause_is_gone_then_re_enabled() {
    let config = MotorConfig { driver: DriverKind::Zlac8015d, ..MotorConfig::default() };
    let mut b = ZlacBench::new(config);
    b.drive(FORWARD, Duration::from_millis(500));
    b.twin.inject_fault(Side::Left, ZlacFaults::OVER_CURRENT);
    b.drive(FORWARD, Duration::from_millis(150));
    assert_eq!(b.m.phase(), DrivePhase::Faulted);
    assert_eq!(b.twin.report().tracks, TrackSpeeds::ZERO);
    b.drive(FORWARD, Duration::from_secs(3));
    assert_eq!(b.m.phase(), DrivePhase::Faulted, "the condition persists: the alarm re-latches");
    b.twin.clear_faults();
    b.drive(FORWARD, Duration::from_millis(2500));
    assert_eq!(b.m.phase(), DrivePhase::Running);
    assert!((b.twin.report().tracks.left_mps - 0.5).abs() < 4e-4);
    let clears =
        b.sent.iter().filter(|r| matches!(r, Request::WriteSingle { value: control::CLEAR_ALARM, .. })).count();
    assert!((2..=6).contains(&clears), "alarm clears are rate-limited: {clears}");
    assert_eq!(b.m.status().counters.faults_seen, 1);
}

#[test]
fn the_zlac_offline_time_is_written_when_configured() {
    let mut config = MotorConfig { driver: DriverKind::Zlac8015d, ..MotorConfig::default() };
    config.zlac8015d.offline_timeout_ms = 500;
    let mut b = ZlacBench::new(config);
    b.drive(FORWARD, Duration::from_millis(300));
    assert!(b.sent.iter().any(|r| matches!(r, Request::WriteSingle { address: reg::OFFLINE_TIME, value: 500, .. })));
    // the twin then stops by itself when the master falls silent
    let t = b.t;
    for _ in 0..600 {
        b.twin.tick(b.t);
        b.t = b.t.saturating_add(MS);
    }
    assert!(b.t.saturating_since(t) > Duration::from_millis(500));
    assert_eq!(b.twin.report().tracks, TrackSpeeds::ZERO);
    assert_eq!(b.twin.report().counters.watchdog_trips, 1);
}

#[test]
fn regression_the_zero_speeds_of_a_comm_loss_survive_a_cycle_starting_at_the_same_instant() {
    // replies arrive on cycle boundaries on this ideal bus, so last_heard + 300 ms is a cycle start
    let mut b = KeyaBench::new(MotorConfig::default());
    b.drive(FORWARD, Duration::from_millis(500));
    b.cut = true;
    let cut_at = b.sent.len();
    b.drive(FORWARD, Duration::from_millis(400));
    assert_eq!(b.m.phase(), DrivePhase::CommLost);
    let after: Vec<Command> = b.sent[cut_at..].iter().map(|(_, c)| *c).collect();
    let disable = after.iter().position(|c| matches!(c, Command::Disable(_))).unwrap();
    assert_eq!(
        after[disable - 2..disable + 2],
        [
            Command::SetSpeed(Channel::A, 0),
            Command::SetSpeed(Channel::B, 0),
            Command::Disable(Channel::A),
            Command::Disable(Channel::B)
        ],
        "{after:?}"
    );
}

#[test]
fn a_late_enable_ack_is_not_taken_for_the_other_channels() {
    // KEYA acks name no channel: A's ack, late past its timeout, arrives while B's enable is in flight
    let config = MotorConfig::default();
    let mut m = machine(KeyaProtocol::from_config(&config), &config);
    let mut t = Stamp::ZERO;
    assert_eq!(m.poll(t), Some(Command::Enable(Channel::A)));
    t = t.saturating_add(Duration::from_millis(15));
    assert_eq!(m.poll(t), Some(Command::Enable(Channel::B)), "A timed out");
    let ack = orchard_nav::motor::keya::Reply::WriteAck { index: 0x200D }.to_frame(1);
    m.handle(t, &ack);
    // the rest of the cycle: zero speeds, then the status, which says B is still disabled
    let mut sent = Vec::new();
    let speed_ack = orchard_nav::motor::keya::Reply::WriteAck { index: 0x2000 }.to_frame(1);
    while let Some(c) = m.poll(t) {
        sent.push(c);
        if let Command::Query(_) = c {
            let status =
                orchard_nav::motor::keya::Telemetry::Faults { a: DualFaults(0), b: DualFaults(DualFaults::DISABLED) }
                    .to_reply(config.keya.speed_encoding);
            m.handle(t, &status.to_frame(1));
        } else {
            m.handle(t, &speed_ack);
        }
    }
    assert_eq!(
        sent,
        vec![
            Command::SetSpeed(Channel::A, 0),
            Command::SetSpeed(Channel::B, 0),
            Command::Query(orchard_nav::motor::keya::Query::Faults)
        ]
    );
    assert_eq!(m.phase(), DrivePhase::Enabling, "B is not enabled, whatever the ack seemed to say");
    assert_eq!(m.status().enabled, [true, false]);
    // the next cycle enables B again
    assert_eq!(m.poll(Stamp::from_millis(50)), Some(Command::Enable(Channel::B)));
}
