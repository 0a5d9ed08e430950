//! The daemon: `orchard-nav run` on the vehicle and `orchard-nav replay` of what it recorded — the
//! same wiring ([`core::NavCore`]) fed by the devices on the system clock or by a recording on a
//! manual clock.

pub mod core;
pub mod journal;
pub mod live;
pub mod notify;
pub mod replay;
pub mod slot;
