//! The integration tests, one test binary (one link instead of one per file). Each module is one
//! subject; `cargo test --test integration MODULE::` runs one. The live end-to-end runs against
//! the device twins in real time (`tests/daemon.rs`, `tests/sim_live.rs`) stay binaries of their
//! own so that they never share a process, nor its two test threads, with the CPU-heavy tests here.

mod cli;
mod config_files;
mod control_loop;
mod experiment;
mod geo_reference;
mod gnss_real_logs;
mod gnss_round_trip;
mod gnss_serial;
mod gnss_sim_twin;
mod hostile;
mod imu_twin;
mod layering;
mod lidar_bad_input;
mod lidar_nebula;
mod lidar_pcap;
mod lidar_receiver;
mod lidar_rs16;
mod motor_config;
mod motor_driver;
mod motor_golden;
mod motor_machine;
mod motor_modbus_reference;
mod motor_properties;
mod motor_pty;
mod odometer;
mod odometry_cloud_io;
mod odometry_gicp;
mod readme;
mod record_gnss_recording;
mod record_time_base;
mod sim_lidar;
mod sim_run;
mod sim_scenarios;
mod systemd;
mod view;
