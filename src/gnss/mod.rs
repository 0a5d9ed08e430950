//! The RTK-GNSS/INS receiver: a streaming framer for NMEA 0183 and NovAtel ASCII over a serial byte
//! stream that may also carry binary frames and noise ([`framer`]), the sentence parsers ([`nmea`],
//! [`novatel`], [`fpd`] behind [`sentence::parse_sentence`]), one [`GnssFix`] per epoch ([`fix`]),
//! the receiver's IMU samples ([`imu`]), and the serial reader ([`reader`]).

mod config;
pub mod decoder;
mod fields;
pub mod fix;
pub mod fpd;
pub mod framer;
pub mod imu;
pub mod inspect;
pub mod nmea;
pub mod novatel;
pub mod reader;
pub mod sentence;
pub mod sim;
pub mod source;

pub use config::{GnssConfig, Parity, Receiver};
pub use decoder::{DecoderCounts, DecoderOutput, FirstSeen, GnssDecoder, Located};
pub use fields::FieldError;
pub use fix::EpochAssembler;
pub use framer::{FrameError, FrameEvent, FrameKind, Framer};
pub use sentence::{Message, Sentence, SentenceError, parse_sentence};
