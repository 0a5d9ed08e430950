//! One file per command: each owns its arguments (the clap type), the paths it reads and writes, and
//! its run ([`common::Command`]); `cli` parses the command line and dispatches to them. What they
//! share is in `common` and `parse`; no file here imports `cli`.

pub mod common;
pub mod parse;

pub mod align;
pub mod check_config;
pub mod control;
pub mod doctor;
pub mod evaluate;
pub mod experiment;
pub mod geo;
pub mod inspect;
pub mod odometry;
pub mod replay;
pub mod route;
pub mod run;
pub mod sim_vehicle;
pub mod simulate;
