//! The motor driver's decisions, as a pure state machine: time, the latest track-speed command and the
//! driver's answers in; the requests to send and a [`MotorStatus`] out. No I/O, no clock: `driver.rs`
//! executes what this decides, and the tests drive it on a manual clock against the twin.
//!
//! ```text
//!            ┌─────────── a channel reports "disabled" without a fault ───────────┐
//!            ▼                                                                     │
//!   new ─► Enabling ── both channels confirmed enabled ──► Running ────────────────┘
//!   (zero speeds, enables,     ▲                            (the latest command if fresh, else zero)
//!    status polls)             │ clean for fault_clear_ms       │
//!                              │                                │ a fault reported (from Enabling too)
//!                           Faulted ◄────────────────────────────┘
//!             (zero, disabled, status polls,   ▲
//!              latched alarms cleared)         │ heard again
//!                                           CommLost ◄── nothing heard for comm_loss_timeout
//!                                (zero + disable sent blindly,      (from Enabling, Running, Faulted)
//!                                 then one status probe a period)
//!
//!   shutdown(), from any phase ─► Stopping (zero, then disable) ─► Stopped (answered or timed out)
//! ```
//!
//! An enable is confirmed by the driver's status where it tells (KEYA: the "disabled" bit of each
//! channel's fault word, as KEYA's write acknowledgements do not name the channel, and a late one
//! would be taken for the other channel's), else by the acknowledgement (ZLAC8015D).
//!
//! Fail safe by construction: the only way a non-zero speed reaches the wire is `Running` with a
//! command younger than `command_timeout_ms`; every other phase, every transition into `Faulted`,
//! `CommLost` and `Stopping`, and [`DriveMachine::stop_sequence`] (for `Drop`) sends zero.
//!
//! Requests go out one at a time: the next leaves when the previous is answered or after
//! `reply_timeout_ms` (KEYA answers writes with subindex 0, so only serialised requests can be matched
//! to their answers; Modbus is request–response anyway). Each send period starts a cycle: both
//! speeds and one query. While enabling or running, a cycle's speeds and queries that are still queued
//! when the next cycle starts are dropped (counted as `superseded`): the wire never carries a backlog
//! of old commands. Enables, disables and fault clears are never superseded, nor is the zero that a
//! fault or a communication loss queues before its disable.
//!
//! The protocol specifics sit behind [`Protocol`]: how a [`Step`] becomes requests, and what an answer
//! means as [`Event`]s. `protocol.rs` implements it for the KEYA and the ZLAC8015D.

use std::collections::VecDeque;
use std::fmt;
use std::time::Duration;

use super::{DecodeError, MotorConfig, Side, SpeedScale};
use crate::msg::{ChannelReport, DriveCounters, DrivePhase, DriveTelemetry, MotorStatus, TrackSpeeds};
use crate::time::Stamp;

/// Bound on queued requests (a cycle plans at most six); beyond it the oldest is dropped.
const MAX_QUEUE: usize = 32;

/// How far in the future a command's stamp may lie and still count: the tracker's thread may read the
/// same monotonic clock a moment after the driver's. A stamp further ahead is a clock fault, and not
/// trusted.
pub const COMMAND_FUTURE_TOLERANCE: Duration = Duration::from_millis(1);

/// What the machine asks the protocol to put on the wire.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Step {
    /// Enable the channels of the sides marked true.
    Enable { left: bool, right: bool },
    /// Disable both channels.
    Disable,
    /// Motor speeds (rpm as the motor turns, already bounded to the rated speed).
    Speeds { left_rpm: f64, right_rpm: f64 },
    /// The next query of the protocol's rotation (status, speed, current, voltage, temperature).
    Poll,
    /// The status (fault) query.
    PollStatus,
    /// Clear latched faults, where the driver needs it (ZLAC8015D "clear alarm").
    ClearFaults,
}

/// The meaning of an answer, protocol-neutral.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    Enabled(Side),
    Disabled(Side),
    Report(Side, ChannelReport),
    MeasuredRpm(Side, f64),
    CurrentRaw(Side, u16),
    BusVoltageRaw(u16),
    TemperatureRaw(u32),
    /// The driver refused a request (SDO abort, Modbus exception) with this code.
    Rejected(u32),
}

/// How an incoming message relates to the conversation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Heard {
    /// The answer to the request in flight.
    Answer,
    /// An answer of the driver, but not to the request in flight (late, or unasked).
    Unsolicited,
    Heartbeat,
    /// Not ours (another node or protocol on the bus): ignored.
    Foreign,
    /// Ours, but malformed.
    Invalid(DecodeError),
}

/// A protocol: how steps become requests and answers become events.
pub trait Protocol {
    /// One request (one wire transaction).
    type Tx: Clone + fmt::Debug;
    /// One received message.
    type Rx;
    /// Appends the requests that carry out `step`, in order.
    fn plan(&mut self, step: Step, out: &mut VecDeque<Self::Tx>);
    /// Appends the events `rx` means and tells how it relates to `inflight`.
    fn interpret(&self, rx: &Self::Rx, inflight: Option<&Self::Tx>, events: &mut Vec<Event>) -> Heard;
    /// Whether a queued request may be dropped when the next cycle supersedes it (speeds, queries).
    fn supersedable(&self, tx: &Self::Tx) -> bool;
    /// Whether the driver's status reports tell if a channel is enabled, so that they, not write
    /// acknowledgements, confirm an enable (KEYA: its acknowledgements do not name the channel).
    fn status_confirms_enable(&self) -> bool {
        false
    }
}

/// The timing of the machine, from `[motor]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timing {
    pub send_period: Duration,
    pub reply_timeout: Duration,
    pub command_timeout: Duration,
    pub comm_loss_timeout: Duration,
    pub fault_clear: Duration,
}

impl Timing {
    pub fn from_config(c: &MotorConfig) -> Timing {
        Timing {
            send_period: Duration::from_millis(c.send_period_ms),
            reply_timeout: Duration::from_millis(c.reply_timeout_ms),
            command_timeout: Duration::from_millis(c.safety.command_timeout_ms),
            comm_loss_timeout: Duration::from_millis(c.safety.comm_loss_timeout_ms),
            fault_clear: Duration::from_millis(c.safety.fault_clear_ms),
        }
    }
}

/// The state machine; see the module docs.
#[derive(Debug)]
pub struct DriveMachine<P: Protocol> {
    protocol: P,
    timing: Timing,
    scale: SpeedScale,
    phase: DrivePhase,
    command: Option<(TrackSpeeds, Stamp)>,
    command_fresh: bool,
    queue: VecDeque<P::Tx>,
    inflight: Option<(P::Tx, Stamp)>,
    next_cycle: Stamp,
    last_heard: Stamp,
    enabled: [bool; 2],
    reports: [Option<ChannelReport>; 2],
    fault_active: [bool; 2],
    clean_since: Option<Stamp>,
    last_clear: Stamp,
    commanded: TrackSpeeds,
    telemetry: DriveTelemetry,
    counters: DriveCounters,
    last_decode_error: Option<DecodeError>,
    events: Vec<Event>,
}

impl<P: Protocol> DriveMachine<P> {
    /// A machine that starts enabling the driver at `now`.
    pub fn new(protocol: P, timing: Timing, scale: SpeedScale, now: Stamp) -> DriveMachine<P> {
        DriveMachine {
            protocol,
            timing,
            scale,
            phase: DrivePhase::Enabling,
            command: None,
            command_fresh: false,
            queue: VecDeque::new(),
            inflight: None,
            next_cycle: now,
            last_heard: now,
            enabled: [false; 2],
            reports: [None; 2],
            fault_active: [false; 2],
            clean_since: None,
            last_clear: now,
            commanded: TrackSpeeds::ZERO,
            telemetry: DriveTelemetry::default(),
            counters: DriveCounters::default(),
            last_decode_error: None,
            events: Vec::with_capacity(8),
        }
    }

    pub fn phase(&self) -> DrivePhase {
        self.phase
    }

    pub fn is_stopped(&self) -> bool {
        self.phase == DrivePhase::Stopped
    }

    /// The latest command of the path tracker, stamped when it was computed.
    pub fn set_command(&mut self, speeds: TrackSpeeds, stamp: Stamp) {
        self.command = Some((speeds, stamp));
    }

    /// Counts an adapter I/O error (the adapter carries on).
    pub fn io_error(&mut self) {
        self.counters.io_errors += 1;
    }

    /// Counts bytes or a frame the transport could not decode.
    pub fn garbage(&mut self, error: DecodeError) {
        self.counters.decode_errors += 1;
        self.last_decode_error = Some(error);
    }

    /// The next request to send at `now`, if one is due. Call until `None` after every event, then
    /// wait for an answer until [`Self::next_deadline`].
    pub fn poll(&mut self, now: Stamp) -> Option<P::Tx> {
        if let Some((_, sent)) = &self.inflight
            && now.saturating_since(*sent) >= self.timing.reply_timeout
        {
            self.counters.reply_timeouts += 1;
            self.inflight = None;
        }
        let watching = matches!(self.phase, DrivePhase::Enabling | DrivePhase::Running | DrivePhase::Faulted);
        if watching && now.saturating_since(self.last_heard) >= self.timing.comm_loss_timeout {
            self.enter_comm_lost();
        }
        if now >= self.next_cycle && !matches!(self.phase, DrivePhase::Stopping | DrivePhase::Stopped) {
            self.cycle(now);
            self.next_cycle = self.next_cycle.saturating_add(self.timing.send_period);
            if self.next_cycle <= now {
                // the caller was late by more than a period: do not replay the missed cycles
                self.next_cycle = now.saturating_add(self.timing.send_period);
            }
        }
        if self.phase == DrivePhase::Stopping && self.inflight.is_none() && self.queue.is_empty() {
            self.phase = DrivePhase::Stopped;
        }
        if self.inflight.is_some() {
            return None;
        }
        let tx = self.queue.pop_front()?;
        self.inflight = Some((tx.clone(), now));
        self.counters.frames_sent += 1;
        Some(tx)
    }

    /// When the machine next needs [`Self::poll`] without an incoming message.
    pub fn next_deadline(&self) -> Stamp {
        let mut t = match self.phase {
            DrivePhase::Stopping | DrivePhase::Stopped => Stamp(u64::MAX),
            _ => self.next_cycle,
        };
        match &self.inflight {
            Some((_, sent)) => t = t.min(sent.saturating_add(self.timing.reply_timeout)),
            None if !self.queue.is_empty() => t = Stamp::ZERO,
            None => {}
        }
        if matches!(self.phase, DrivePhase::Enabling | DrivePhase::Running | DrivePhase::Faulted) {
            t = t.min(self.last_heard.saturating_add(self.timing.comm_loss_timeout));
        }
        t
    }

    /// An incoming message at `now`.
    pub fn handle(&mut self, now: Stamp, rx: &P::Rx) {
        let mut events = std::mem::take(&mut self.events);
        events.clear();
        let heard = self.protocol.interpret(rx, self.inflight.as_ref().map(|(tx, _)| tx), &mut events);
        match heard {
            Heard::Answer => {
                self.inflight = None;
                self.counters.replies += 1;
            }
            Heard::Unsolicited => self.counters.replies += 1,
            Heard::Heartbeat => self.counters.heartbeats += 1,
            Heard::Foreign => self.counters.ignored += 1,
            Heard::Invalid(e) => self.garbage(e),
        }
        if matches!(heard, Heard::Answer | Heard::Unsolicited | Heard::Heartbeat) {
            self.last_heard = now;
            if self.phase == DrivePhase::CommLost {
                tracing::info!("motor driver answers again; waiting for a clean status before re-enabling");
                self.phase = DrivePhase::Faulted;
                self.clean_since = None;
                self.fault_active = [false; 2];
            }
            for &event in &events {
                self.apply(now, event);
            }
        }
        self.events = events;
    }

    /// Starts the stop sequence (zero, disable); [`Self::poll`] releases it and the machine ends in
    /// `Stopped` once it is answered or timed out.
    pub fn shutdown(&mut self) {
        if matches!(self.phase, DrivePhase::Stopping | DrivePhase::Stopped) {
            return;
        }
        self.phase = DrivePhase::Stopping;
        self.queue.clear();
        self.commanded = TrackSpeeds::ZERO;
        self.plan(Step::Speeds { left_rpm: 0.0, right_rpm: 0.0 });
        self.plan(Step::Disable);
    }

    /// The requests that stop the drive — zero speed, then disable — to be sent without waiting for
    /// answers (by `Drop`, when there is no time for the conversation).
    pub fn stop_sequence(&mut self) -> Vec<P::Tx> {
        let mut out = VecDeque::new();
        self.protocol.plan(Step::Speeds { left_rpm: 0.0, right_rpm: 0.0 }, &mut out);
        self.protocol.plan(Step::Disable, &mut out);
        self.commanded = TrackSpeeds::ZERO;
        out.into()
    }

    pub fn status(&self) -> MotorStatus {
        MotorStatus {
            phase: self.phase,
            commanded: self.commanded,
            command_fresh: self.command_fresh,
            enabled: self.enabled,
            reports: self.reports,
            telemetry: self.telemetry,
            counters: self.counters,
            last_decode_error: self.last_decode_error.map(|e| e.to_string()),
        }
    }

    fn plan(&mut self, step: Step) {
        self.protocol.plan(step, &mut self.queue);
        while self.queue.len() > MAX_QUEUE {
            // the oldest speed or query goes first; an enable or disable only if nothing else is left
            let protocol = &self.protocol;
            let oldest = self.queue.iter().position(|tx| protocol.supersedable(tx)).unwrap_or(0);
            self.queue.remove(oldest);
            self.counters.superseded += 1;
        }
    }

    /// One send period.
    fn cycle(&mut self, now: Stamp) {
        // a running cycle's speeds replace the last cycle's; in Faulted and CommLost the queue holds
        // the zero-and-disable of the transition, which must go out in order
        if matches!(self.phase, DrivePhase::Enabling | DrivePhase::Running) {
            let before = self.queue.len();
            let protocol = &self.protocol;
            self.queue.retain(|tx| !protocol.supersedable(tx));
            self.counters.superseded += (before - self.queue.len()) as u64;
        }

        let speeds = self.safe_command(now);
        match self.phase {
            DrivePhase::Enabling => {
                let critical_pending = self
                    .queue
                    .iter()
                    .chain(self.inflight.as_ref().map(|(tx, _)| tx))
                    .any(|tx| !self.protocol.supersedable(tx));
                if !critical_pending {
                    let [left, right] = self.enabled.map(|e| !e);
                    self.plan(Step::Enable { left, right });
                }
                self.send_speeds(TrackSpeeds::ZERO);
                self.plan(Step::PollStatus);
            }
            DrivePhase::Running => {
                self.send_speeds(speeds);
                self.plan(Step::Poll);
            }
            DrivePhase::Faulted => {
                if let Some(since) = self.clean_since
                    && now.saturating_since(since) >= self.timing.fault_clear
                {
                    tracing::info!("motor driver clean for {:?}: re-enabling", self.timing.fault_clear);
                    self.counters.reenables += 1;
                    self.phase = DrivePhase::Enabling;
                    self.enabled = [false; 2];
                    return self.cycle(now);
                }
                if now.saturating_since(self.last_clear) >= self.timing.fault_clear.max(self.timing.send_period) {
                    self.last_clear = now;
                    self.plan(Step::ClearFaults);
                }
                self.send_speeds(TrackSpeeds::ZERO);
                self.plan(Step::PollStatus);
            }
            DrivePhase::CommLost => {
                self.commanded = TrackSpeeds::ZERO;
                self.plan(Step::PollStatus);
            }
            DrivePhase::Stopping | DrivePhase::Stopped => {}
        }
    }

    /// The command if it is fresh, valid and the machine is running; zero otherwise.
    fn safe_command(&mut self, now: Stamp) -> TrackSpeeds {
        let fresh = self.command.is_some_and(|(_, t)| {
            t <= now.saturating_add(COMMAND_FUTURE_TOLERANCE) && now.saturating_since(t) <= self.timing.command_timeout
        });
        if self.command_fresh && !fresh {
            self.counters.stale_commands += 1;
            tracing::warn!(
                "track-speed command is stale (older than {:?}): commanding zero",
                self.timing.command_timeout
            );
        }
        self.command_fresh = fresh;
        match self.command {
            Some((speeds, _)) if fresh && self.phase == DrivePhase::Running => {
                if speeds.left_mps.is_finite() && speeds.right_mps.is_finite() {
                    speeds
                } else {
                    self.counters.invalid_commands += 1;
                    TrackSpeeds::ZERO
                }
            }
            _ => TrackSpeeds::ZERO,
        }
    }

    fn send_speeds(&mut self, speeds: TrackSpeeds) {
        let (left_rpm, l_sat) = self.scale.motor_rpm(Side::Left, speeds.left_mps);
        let (right_rpm, r_sat) = self.scale.motor_rpm(Side::Right, speeds.right_mps);
        if l_sat || r_sat {
            self.counters.saturated_commands += 1;
        }
        self.commanded = TrackSpeeds {
            left_mps: self.scale.track_mps(Side::Left, left_rpm),
            right_mps: self.scale.track_mps(Side::Right, right_rpm),
        };
        self.plan(Step::Speeds { left_rpm, right_rpm });
    }

    fn enter_fault(&mut self, now: Stamp, side: Side, report: ChannelReport) {
        tracing::error!(?side, word = report.word, "motor driver reports a fault: zero and disable");
        self.counters.faults_seen += 1;
        self.phase = DrivePhase::Faulted;
        self.enabled = [false; 2];
        self.clean_since = None;
        self.last_clear = now;
        self.queue.clear();
        self.commanded = TrackSpeeds::ZERO;
        self.plan(Step::Speeds { left_rpm: 0.0, right_rpm: 0.0 });
        self.plan(Step::Disable);
        self.plan(Step::ClearFaults);
    }

    fn enter_comm_lost(&mut self) {
        tracing::error!("no answer from the motor driver for {:?}: zero and disable", self.timing.comm_loss_timeout);
        self.counters.comm_losses += 1;
        self.phase = DrivePhase::CommLost;
        self.enabled = [false; 2];
        self.queue.clear();
        self.commanded = TrackSpeeds::ZERO;
        self.plan(Step::Speeds { left_rpm: 0.0, right_rpm: 0.0 });
        self.plan(Step::Disable);
    }

    fn apply(&mut self, now: Stamp, event: Event) {
        match event {
            Event::Enabled(side) => {
                if let Some(e) = self.enabled.get_mut(side.index())
                    && self.phase == DrivePhase::Enabling
                    && !self.protocol.status_confirms_enable()
                {
                    *e = true;
                }
            }
            Event::Disabled(side) => {
                if let Some(e) = self.enabled.get_mut(side.index()) {
                    *e = false;
                }
            }
            Event::Report(side, report) => {
                if let Some(slot) = self.reports.get_mut(side.index()) {
                    *slot = Some(report);
                }
                match self.phase {
                    DrivePhase::Enabling | DrivePhase::Running if report.fault => self.enter_fault(now, side, report),
                    DrivePhase::Enabling => {
                        if let (Some(flag), Some(e)) = (report.enabled, self.enabled.get_mut(side.index())) {
                            // where the status tells, it decides; otherwise it can only confirm
                            *e = if self.protocol.status_confirms_enable() { flag } else { *e || flag };
                        }
                    }
                    DrivePhase::Running if report.enabled == Some(false) => {
                        tracing::warn!(?side, "motor channel reports disabled without a fault: re-enabling");
                        self.counters.reenables += 1;
                        self.phase = DrivePhase::Enabling;
                        if let Some(e) = self.enabled.get_mut(side.index()) {
                            *e = false;
                        }
                    }
                    DrivePhase::Faulted => {
                        if let Some(f) = self.fault_active.get_mut(side.index()) {
                            *f = report.fault;
                        }
                        if self.fault_active.iter().any(|&f| f) {
                            self.clean_since = None;
                        } else {
                            self.clean_since.get_or_insert(now);
                        }
                    }
                    _ => {}
                }
                if self.phase == DrivePhase::Faulted
                    && report.fault
                    && let Some(f) = self.fault_active.get_mut(side.index())
                {
                    *f = true;
                }
            }
            Event::MeasuredRpm(side, rpm) => {
                let i = side.index();
                if let (Some(m), Some(t)) = (self.telemetry.motor_rpm.get_mut(i), self.telemetry.track_mps.get_mut(i)) {
                    *m = Some(rpm);
                    *t = Some(self.scale.track_mps(side, rpm));
                }
            }
            Event::CurrentRaw(side, raw) => {
                if let Some(c) = self.telemetry.current_raw.get_mut(side.index()) {
                    *c = Some(raw);
                }
            }
            Event::BusVoltageRaw(raw) => self.telemetry.bus_voltage_raw = Some(raw),
            Event::TemperatureRaw(raw) => self.telemetry.temperature_raw = Some(raw),
            Event::Rejected(code) => {
                tracing::warn!(code, "motor driver refused a request");
                self.counters.rejected += 1;
            }
        }
        if self.phase == DrivePhase::Enabling && self.enabled == [true, true] {
            tracing::info!("motor channels enabled");
            self.phase = DrivePhase::Running;
        }
    }
}
