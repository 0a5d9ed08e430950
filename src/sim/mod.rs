//! The simulated orchard: a world built from a scenario, a tracked vehicle on its uneven ground, and
//! the device twins that turn the truth into the exact bytes the real devices send.

pub mod calibration;
pub mod closed_loop;
pub mod experiment;
pub mod gnss;
pub mod imu;
pub mod kinematic;
pub mod lidar;
pub mod live;
pub mod map;
pub mod raycast;
pub mod route;
pub mod rows_truth;
pub mod run;
pub mod scenario;
pub mod truth;
pub mod vehicle;
pub mod world;
