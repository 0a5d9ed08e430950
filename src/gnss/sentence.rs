//! One entry point for every text sentence the framer yields: which message it is, by the name it
//! carries on the wire, and its decoded fields.

use super::fields::{FieldError, Fields};
use super::fpd::{Chc, Fpd, Gtimu, parse_chc, parse_fpd, parse_gtimu};
use super::framer::FrameKind;
use super::nmea::{
    Gga, Gsa, Gst, Hdt, Rmc, Vtg, parse_gga, parse_gsa, parse_gst, parse_hdt, parse_rmc, parse_vtg, split_sentence,
};
use super::novatel::{NovatelLog, parse as parse_novatel};

/// A decoded sentence.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    Gga(Gga),
    Rmc(Rmc),
    Vtg(Vtg),
    Hdt(Hdt),
    Gst(Gst),
    Gsa(Gsa),
    Fpd(Fpd),
    Gtimu(Gtimu),
    Chc(Chc),
    Novatel(NovatelLog),
    /// Well framed, not decoded (GSV, TXT, proprietary, other NovAtel logs are in `Novatel`).
    Other,
}

/// A sentence with the name it has on the wire: `GGA`, `RMC`, … for NMEA (whatever the talker),
/// `GPFPD`, `GTIMU`, `GPCHC`, and the NovAtel log name (`BESTPOSA`, `INSPVAXA`, …).
#[derive(Debug, Clone, PartialEq)]
pub struct Sentence {
    pub name: String,
    /// NMEA talker (`GP`, `GN`, `BD`, …); `None` for NovAtel logs.
    pub talker: Option<String>,
    pub message: Message,
}

/// Why a framed sentence could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SentenceError {
    #[error("not a sentence address: `{0}`")]
    Address(String),
    #[error(transparent)]
    Field(#[from] FieldError),
}

impl SentenceError {
    pub fn kind(&self) -> &'static str {
        match self {
            SentenceError::Address(_) => "address",
            SentenceError::Field(f) => f.kind(),
        }
    }
}

/// Decodes a checksum-verified sentence as the framer yielded it.
pub fn parse_sentence(kind: FrameKind, text: &str) -> Result<Sentence, SentenceError> {
    match kind {
        FrameKind::NovatelAscii | FrameKind::NovatelShortAscii => {
            let log = parse_novatel(text)?;
            let name = match &log {
                NovatelLog::BestPos(h, _)
                | NovatelLog::InsPva(h, _)
                | NovatelLog::InsPvaX(h, _)
                | NovatelLog::Other(h) => h.name.clone(),
            };
            Ok(Sentence { name, talker: None, message: Message::Novatel(log) })
        }
        _ => {
            let (address, body) =
                split_sentence(text).ok_or_else(|| SentenceError::Address(text.chars().take(12).collect()))?;
            let full = format!("{}{}", address.talker, address.kind);
            let f = Fields::new(&full, body);
            let (name, message) = match (full.as_str(), address.kind.as_str()) {
                ("GTIMU", _) => ("GTIMU".to_owned(), Message::Gtimu(parse_gtimu(&f)?)),
                (_, "FPD") => ("GPFPD".to_owned(), Message::Fpd(parse_fpd(&f)?)),
                (_, "CHC") => ("GPCHC".to_owned(), Message::Chc(parse_chc(&f)?)),
                (_, "GGA") => ("GGA".to_owned(), Message::Gga(parse_gga(&f)?)),
                (_, "RMC") => ("RMC".to_owned(), Message::Rmc(parse_rmc(&f)?)),
                (_, "VTG") => ("VTG".to_owned(), Message::Vtg(parse_vtg(&f)?)),
                (_, "HDT") => ("HDT".to_owned(), Message::Hdt(parse_hdt(&f)?)),
                (_, "GST") => ("GST".to_owned(), Message::Gst(parse_gst(&f)?)),
                (_, "GSA") => ("GSA".to_owned(), Message::Gsa(parse_gsa(&f)?)),
                (_, other) => (other.to_owned(), Message::Other),
            };
            let talker = if name == "GTIMU" { None } else { Some(address.talker) };
            Ok(Sentence { name, talker, message })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sentences_are_named_as_on_the_wire_whatever_the_talker() {
        let s = parse_sentence(FrameKind::Nmea, "$BDGGA,,,,,,0,,,,,,,,*00").unwrap();
        assert_eq!((s.name.as_str(), s.talker.as_deref()), ("GGA", Some("BD")));
        let s = parse_sentence(FrameKind::Nmea, "$GPGSV,3,1,11*00").unwrap();
        assert_eq!((s.name.as_str(), &s.message), ("GSV", &Message::Other));
        let s = parse_sentence(FrameKind::Nmea, "$GTIMU,0,6.000,3.3755,-0.0768,-3.0907,-0.1633,0.6105,0.7855,27.5*4C")
            .unwrap();
        assert_eq!((s.name.as_str(), s.talker), ("GTIMU", None));
    }

    #[test]
    fn a_broken_address_is_a_typed_error() {
        assert!(matches!(parse_sentence(FrameKind::Nmea, "$*00"), Err(SentenceError::Address(_))));
        assert_eq!(parse_sentence(FrameKind::Nmea, "$GPGGA,1*00").unwrap_err().kind(), "field_count");
    }
}
