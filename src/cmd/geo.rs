//! `orchard-nav geo forward|inverse`: Gauss–Krüger CSV streams on stdin → stdout.

use orchard_nav::config::Config;
use orchard_nav::geo::csv::{GeoCsvError, forward_stream, inverse_stream};
use orchard_nav::geo::{Zone, ZoneChoice};

use crate::cli::{Exit, Failure, GeoCommand, Status};

pub fn run(cmd: GeoCommand, config: &Config) -> Result<(), Failure> {
    let stdin = std::io::stdin().lock();
    let stdout = std::io::BufWriter::new(std::io::stdout().lock());
    let result = match cmd {
        GeoCommand::Forward { zone } => {
            let zone = match zone {
                Some(n) => ZoneChoice::Fixed(Zone::new(n).status(Exit::Usage)?),
                None => config.geo.zone.0,
            };
            forward_stream(stdin, stdout, zone, "<stdin>")
        }
        GeoCommand::Inverse => inverse_stream(stdin, stdout, "<stdin>"),
    };
    match result {
        Ok(_) => Ok(()),
        Err(GeoCsvError::Io(e)) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        Err(e @ GeoCsvError::Io(_)) => Err(e).status(Exit::Failed),
        Err(e) => Err(e).status(Exit::BadInput),
    }
}
