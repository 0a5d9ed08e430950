//! Path-tracking control (paper §2.3): kinematics, routes, the PID tracker and its settings. The
//! kinematic closed loop that tunes and demonstrates it is the simulator's (`sim::kinematic`).

pub mod config;
pub mod files;
pub mod kinematics;
pub mod orchard;
pub mod pid;
pub mod route;
pub mod tracker;
pub mod waypoints;
