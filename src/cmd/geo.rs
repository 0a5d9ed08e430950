//! `orchard-nav geo forward|inverse`: Gauss–Krüger CSV streams on stdin → stdout.

use clap::Subcommand;
use std::path::Path;

use orchard_nav::config::Config;
use orchard_nav::geo::csv::{Flush, GeoCsvError, forward_stream, inverse_stream};
use orchard_nav::geo::{Zone, ZoneChoice};

use super::common::{Command, load_config};
use super::parse::count;
use crate::exit::{Exit, Failure, Status};

/// Gauss–Krüger 6° projection on WGS-84, CSV on stdin → CSV on stdout.
#[derive(Debug, Subcommand)]
pub enum GeoCommand {
    /// lat,lon (degrees) → zone,northing,easting (metres; false easting 500 km, no zone prefix).
    ///
    /// The header line is optional on input and always written. The first bad row stops the
    /// command with its line number (exit status 3), after the complete rows before it.
    Forward {
        /// Project every row into this zone (1..=60) instead of the zone holding it, e.g. for a field
        /// that straddles a zone edge. Default: [geo] zone of the configuration ("auto").
        #[arg(long, value_name = "N", value_parser = zone)]
        zone: Option<i64>,
    },
    /// zone,northing,easting → lat,lon (degrees, 10 decimals).
    Inverse,
}

fn zone(s: &str) -> Result<i64, String> {
    count(s, 1, 60).map(|v| v as i64)
}

/// Whether stdout is a regular file (rows can wait for the end) or a pipe, terminal or socket (each
/// row goes out as it is made).
fn flush_policy() -> Flush {
    use std::os::unix::fs::FileTypeExt as _;
    let meta = std::fs::metadata("/proc/self/fd/1");
    match meta.map(|m| m.file_type()) {
        Ok(t) if t.is_file() || t.is_block_device() => Flush::AtEnd,
        _ => Flush::EachRow,
    }
}

impl Command for GeoCommand {
    fn run(self, config: Option<&Path>) -> Result<(), Failure> {
        run(self, &load_config(config)?)
    }
}

fn run(cmd: GeoCommand, config: &Config) -> Result<(), Failure> {
    let stdin = std::io::stdin().lock();
    let stdout = std::io::BufWriter::new(std::io::stdout().lock());
    let flush = flush_policy();
    let result = match cmd {
        GeoCommand::Forward { zone } => {
            let zone = match zone {
                Some(n) => ZoneChoice::Fixed(Zone::new(n).status(Exit::Usage)?),
                None => config.geo.zone.0,
            };
            forward_stream(stdin, stdout, zone, "<stdin>", flush)
        }
        GeoCommand::Inverse => inverse_stream(stdin, stdout, "<stdin>", flush),
    };
    match result {
        Ok(_) => Ok(()),
        Err(GeoCsvError::Io(e)) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        Err(e @ GeoCsvError::Io(_)) => Err(e).status(Exit::Failed),
        Err(e) => Err(e).status(Exit::BadInput),
    }
}
