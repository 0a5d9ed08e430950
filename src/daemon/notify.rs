//! Service-manager notifications (placeholder until the full notifier lands).

use std::time::Duration;

pub struct Notifier;

impl Notifier {
    pub fn from_env() -> Notifier {
        Notifier
    }
    pub fn ready(&self) {
        let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Ready]);
    }
    pub fn status(&self, s: &str) {
        let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Status(s)]);
    }
    pub fn watchdog(&self) {
        let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Watchdog]);
    }
    pub fn stopping(&self) {
        let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Stopping]);
    }
    pub fn watchdog_interval(&self) -> Option<Duration> {
        None
    }
}
