//! The track motor driver: the KEYA CAN protocol of the KYDBL4875 (and the ZLTECH ZLAC8015D over
//! Modbus RTU), the SLCAN and SocketCAN transports, the driver adapter that fails safe, and its twin.

mod config;

pub use config::MotorConfig;
