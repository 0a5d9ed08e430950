//! The LiDAR odometer (paper §2.2.2): motion compensation, ground segmentation, GICP registration
//! against a local map of keyframes, and the thread it runs on.

pub mod deskew;
pub mod ground;
pub mod worker;
