//! The LiDAR: RS-LiDAR-16 (and RS-Helios-16P, Velodyne VLP-16) packet decoders, scan assembly, the
//! UDP receiver and the pcap reader.

mod config;

pub use config::LidarConfig;
