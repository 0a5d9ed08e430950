//! The daemon, `orchard-nav run`: the one process that drives the vehicle, wiring the devices'
//! adapters, the odometer, the navigator and the tracker on the system clock, as a service under
//! systemd. [`notify`] is its side of the service manager's protocol (readiness, status, watchdog,
//! stopping); `systemd/` holds the unit, the udev rules and the install notes that go with it.

pub mod notify;
