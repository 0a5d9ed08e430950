//! `orchard-nav geo forward|inverse`: Gauss–Krüger CSV streams on stdin → stdout.

use orchard_nav::config::Config;
use orchard_nav::geo::csv::{Flush, GeoCsvError, forward_stream, inverse_stream};
use orchard_nav::geo::{Zone, ZoneChoice};

use crate::cli::{Exit, Failure, GeoCommand, Status};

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

pub fn run(cmd: GeoCommand, config: &Config) -> Result<(), Failure> {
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
