//! Every sentence parser on arbitrary text behind each sync character: a value or a typed error.
#![no_main]

use libfuzzer_sys::fuzz_target;
use orchard_nav::gnss::{FrameKind, parse_sentence};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    for kind in [FrameKind::Nmea, FrameKind::NovatelAscii, FrameKind::NovatelShortAscii] {
        let _ = parse_sentence(kind, text);
    }
    // the same text as the body of each known sentence
    for address in ["$GPGGA,", "$GNRMC,", "$GPVTG,", "$GPHDT,", "$GPGST,", "$GNGSA,", "$GPFPD,", "$GTIMU,", "$GPCHC,"] {
        let _ = parse_sentence(FrameKind::Nmea, &format!("{address}{text}*00"));
    }
    for header in [
        "#BESTPOSA,COM1,0,78.5,FINESTEERING,1419,336208.000,02000040,6145,2724;",
        "#INSPVAXA,COM1,0,78.5,FINESTEERING,1419,336208.000,02000040,6145,2724;",
        "%INSPVASA,2083,374524.200;",
        "#INSPVAA,COM1,0,31.0,FINESTEERING,1264,144088.000,02040000,5615,1541;",
    ] {
        let kind = if header.starts_with('%') { FrameKind::NovatelShortAscii } else { FrameKind::NovatelAscii };
        let _ = parse_sentence(kind, &format!("{header}{text}*00000000"));
    }
});
