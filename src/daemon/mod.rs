//! The daemon: `orchard-nav run`, the one process that drives the vehicle as a service under
//! systemd, and `orchard-nav replay` of what it recorded — the same navigation core ([`crate::nav::core::NavCore`]) fed
//! by the devices on the system clock or by a recording on a manual clock. [`notify`] is its side
//! of the service manager's protocol (readiness, status, watchdog, stopping); `systemd/` holds the
//! unit, the udev rules and the install notes that go with it.

pub mod doctor;
pub mod heap;
pub mod journal;
mod latency;
pub mod live;
pub mod notify;
pub mod replay;
pub mod slot;
pub mod view;
