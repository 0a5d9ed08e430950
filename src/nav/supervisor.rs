//! What the daemon decides about itself, once per control tick: when it is ready for the service
//! manager, when the watchdog may be fed, when a status line is due, and when the run must end —
//! the motor thread blocked or dead, the driver not answering, the route done. `run` hands it the
//! tick's facts and carries out the verdict; nothing here reads a clock or touches a device, so
//! every rule has a test.
//!
//! - **Ready** once the GNSS receiver has given a fix, the LiDAR a scan, the driver answers, and the
//!   navigation frame is set: `READY=1` (with `Type=notify` systemd starts what depends on it).
//! - **Watchdog** only while ready and healthy: the tick on time (less late than one period), the
//!   pose not lost, the driver answering. A daemon that is stuck or lost stops feeding it and
//!   systemd restarts it; a daemon waiting at a stop for its pose to come back feeds it.
//! - **The end**: the motor thread's heartbeat older than [`MOTOR_THREAD_SILENT_S`] (blocked or
//!   dead: the driver's own watchdog stops the tracks), the driver not answering for
//!   [`MOTOR_LOST_EXIT_S`] (it has been stopped by then), or — with `exit_at_end` — the route done
//!   (arrived: exit 0; off the route: an error).

use std::time::Duration;

use super::NavMode;
use crate::msg::{DrivePhase, Health};
use crate::time::Stamp;

/// The motor thread's heartbeat older than this: it is blocked or dead.
pub const MOTOR_THREAD_SILENT_S: f64 = 1.0;
/// The driver not answering for this long ends the run with an error.
pub const MOTOR_LOST_EXIT_S: f64 = 3.0;
/// A service status line this often.
pub const STATUS_EVERY: Duration = Duration::from_secs(1);

/// What the loop knows at a tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickFacts {
    pub now: Stamp,
    /// How late the tick ran behind its schedule.
    pub late: Duration,
    pub period: Duration,
    pub fixes: u64,
    pub scans: u64,
    pub frame_set: bool,
    pub health: Health,
    pub mode: NavMode,
    /// The core's verdict that the stop after the route's end has reached the tracks.
    pub done: bool,
    pub motor_phase: DrivePhase,
    pub motor_thread_finished: bool,
    /// Age of the motor thread's last heartbeat (s), `None` before its first.
    pub motor_heartbeat_age_s: Option<f64>,
}

/// Why the run must end.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum End {
    Arrived,
    OffRoute,
    MotorThreadStopped,
    MotorNotAnswering { seconds: f64 },
}

/// What to do after a tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Verdict {
    /// Tell the service manager the daemon is ready (once).
    pub became_ready: bool,
    /// Feed the service watchdog.
    pub watchdog: bool,
    /// Send a status line.
    pub status: bool,
    pub end: Option<End>,
}

/// The daemon's supervisor; see the module docs.
#[derive(Debug, Clone, Default)]
pub struct Supervisor {
    exit_at_end: bool,
    ready: bool,
    motor_lost_since: Option<Stamp>,
    last_status: Option<Stamp>,
}

impl Supervisor {
    pub fn new(exit_at_end: bool) -> Supervisor {
        Supervisor { exit_at_end, ..Supervisor::default() }
    }

    pub fn is_ready(&self) -> bool {
        self.ready
    }

    pub fn tick(&mut self, f: &TickFacts) -> Verdict {
        let mut v = Verdict::default();
        let answering = f.motor_phase == DrivePhase::Running;
        if f.motor_thread_finished || f.motor_heartbeat_age_s.is_some_and(|a| a > MOTOR_THREAD_SILENT_S) {
            v.end = Some(End::MotorThreadStopped);
            return v;
        }
        if f.motor_phase == DrivePhase::CommLost {
            let since = *self.motor_lost_since.get_or_insert(f.now);
            let seconds = f.now.saturating_since(since).as_secs_f64();
            if seconds >= MOTOR_LOST_EXIT_S {
                v.end = Some(End::MotorNotAnswering { seconds });
                return v;
            }
        } else {
            self.motor_lost_since = None;
        }
        if !self.ready && f.fixes > 0 && f.scans > 0 && answering && f.frame_set {
            self.ready = true;
            v.became_ready = true;
        }
        v.watchdog = self.ready && f.late < f.period && f.health != Health::Lost && answering;
        if self.last_status.is_none_or(|t| f.now.saturating_since(t) >= STATUS_EVERY) {
            self.last_status = Some(f.now);
            v.status = true;
        }
        if self.exit_at_end && f.done {
            v.end = Some(if f.mode == NavMode::OffRoute { End::OffRoute } else { End::Arrived });
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn facts(ms: u64) -> TickFacts {
        TickFacts {
            now: Stamp::from_millis(ms),
            late: Duration::from_millis(2),
            period: Duration::from_millis(250),
            fixes: 10,
            scans: 3,
            frame_set: true,
            health: Health::Ok,
            mode: NavMode::Tracking,
            done: false,
            motor_phase: DrivePhase::Running,
            motor_thread_finished: false,
            motor_heartbeat_age_s: Some(0.01),
        }
    }

    #[test]
    fn ready_once_every_device_answers_and_the_frame_is_set() {
        let mut s = Supervisor::new(false);
        let v = s.tick(&TickFacts { frame_set: false, ..facts(0) });
        assert!(!v.became_ready && !v.watchdog, "no frame: not ready, no watchdog");
        let v = s.tick(&TickFacts { motor_phase: DrivePhase::Enabling, ..facts(250) });
        assert!(!v.became_ready, "the driver not answering yet");
        let v = s.tick(&TickFacts { scans: 0, ..facts(500) });
        assert!(!v.became_ready, "no scan yet");
        let v = s.tick(&facts(750));
        assert!(v.became_ready && v.watchdog && s.is_ready());
        assert!(!s.tick(&facts(1000)).became_ready, "once");
    }

    #[test]
    fn the_watchdog_is_fed_only_while_on_time_with_a_pose_and_a_driver() {
        let mut s = Supervisor::new(false);
        assert!(s.tick(&facts(0)).watchdog);
        assert!(!s.tick(&TickFacts { late: Duration::from_millis(300), ..facts(250) }).watchdog, "late");
        assert!(!s.tick(&TickFacts { health: Health::Lost, ..facts(500) }).watchdog, "lost");
        assert!(!s.tick(&TickFacts { motor_phase: DrivePhase::Faulted, ..facts(750) }).watchdog, "faulted");
        assert!(s.tick(&TickFacts { health: Health::Degraded, mode: NavMode::Holding, ..facts(1000) }).watchdog);
    }

    #[test]
    fn a_silent_or_ended_motor_thread_ends_the_run_at_once() {
        let mut s = Supervisor::new(false);
        assert_eq!(
            s.tick(&TickFacts { motor_heartbeat_age_s: Some(1.5), ..facts(0) }).end,
            Some(End::MotorThreadStopped)
        );
        assert_eq!(s.tick(&TickFacts { motor_thread_finished: true, ..facts(250) }).end, Some(End::MotorThreadStopped));
        assert_eq!(s.tick(&TickFacts { motor_heartbeat_age_s: Some(0.9), ..facts(500) }).end, None);
    }

    #[test]
    fn a_driver_that_stops_answering_ends_the_run_after_three_seconds_unless_it_comes_back() {
        let mut s = Supervisor::new(false);
        let lost = |ms| TickFacts { motor_phase: DrivePhase::CommLost, ..facts(ms) };
        for ms in (0..3000).step_by(250) {
            assert_eq!(s.tick(&lost(ms)).end, None, "{ms} ms");
        }
        // it answers again: the count starts over
        assert_eq!(s.tick(&facts(3000)).end, None);
        for ms in (3250..6250).step_by(250) {
            assert_eq!(s.tick(&lost(ms)).end, None, "{ms} ms");
        }
        assert_eq!(s.tick(&lost(6250)).end, Some(End::MotorNotAnswering { seconds: 3.0 }));
    }

    #[test]
    fn the_end_of_the_route_ends_the_run_only_when_asked_and_once_done() {
        let mut s = Supervisor::new(true);
        assert_eq!(s.tick(&TickFacts { mode: NavMode::Arrived, ..facts(0) }).end, None, "not done yet");
        assert_eq!(s.tick(&TickFacts { mode: NavMode::Arrived, done: true, ..facts(1000) }).end, Some(End::Arrived));
        assert_eq!(s.tick(&TickFacts { mode: NavMode::OffRoute, done: true, ..facts(2000) }).end, Some(End::OffRoute));
        let mut held = Supervisor::new(false);
        assert_eq!(held.tick(&TickFacts { mode: NavMode::Arrived, done: true, ..facts(0) }).end, None);
    }

    #[test]
    fn a_status_line_once_a_second() {
        let mut s = Supervisor::new(false);
        let lines: Vec<bool> = (0..9).map(|k| s.tick(&facts(250 * k)).status).collect();
        assert_eq!(lines, [true, false, false, false, true, false, false, false, true]);
    }
}
