//! The RTK-GNSS/INS receiver: a streaming framer for NMEA 0183 and NovAtel ASCII over a serial byte
//! stream, the sentence parsers, one [`GnssFix`] per epoch, and the serial reader.

mod config;

pub use config::GnssConfig;
