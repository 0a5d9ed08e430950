//! Path-tracking control (paper §2.3): kinematics, routes, the PID tracker, and a kinematic closed
//! loop to tune and demonstrate it.

pub mod closed_loop;
pub mod kinematics;
pub mod orchard;
pub mod pid;
pub mod route;
pub mod tracker;
pub mod waypoints;
