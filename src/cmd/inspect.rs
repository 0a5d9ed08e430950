//! `orchard-nav inspect FILE`: what a recording holds. The kind of file is told by its first bytes: a
//! packet capture (pcap/pcapng) is read as LiDAR packets, an `imu.csv` as IMU samples, anything else
//! as a GNSS receiver log (bare bytes or a raw-bytes recording). Every reader streams.

use anyhow::Context as _;
use clap::Args;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

use orchard_nav::config::Config;
use orchard_nav::gnss::inspect::inspect_gnss;
use orchard_nav::lidar::inspect::{Inspector, inspect_capture};
use orchard_nav::lidar::pcap::{CaptureError, Packets};
use orchard_nav::lidar::pipeline::PcapSource;
use orchard_nav::lidar::ply::{PlyFormat, write_ply};
use orchard_nav::record::IMU_CSV_HEADER;
use orchard_nav::record::atomic::AtomicFile;
use orchard_nav::record::imu_csv::{inspect_imu, looks_like_rows};

use super::common::{Command, Paths, load_config, out, outln, some};
use crate::exit::{Exit, Failure, Status};

/// Summarise a recording: a packet capture (pcap, pcapng) of LiDAR packets or a GNSS receiver
/// log (NMEA, NovAtel ASCII, $GPFPD, $GPCHC).
///
/// Prints counts per message or packet type as named on the wire, errors by kind with where each
/// was first seen, and for GNSS a fix-quality timeline. Exit status 3 if the file holds nothing
/// decodable.
#[derive(Debug, Args)]
pub struct InspectArgs {
    /// The file (`-`: standard input).
    pub file: PathBuf,
    /// Print one JSON object (format, counts, errors, …) instead of the text summary.
    #[arg(long)]
    pub json: bool,
    /// GNSS: write every decoded fix as a JSON line on stdout (the summary goes to stderr).
    /// LiDAR: write every scan as a PLY file into --scans-out.
    #[arg(long)]
    pub dump: bool,
    /// Folder for the PLY scans of --dump.
    #[arg(long, value_name = "DIR")]
    pub scans_out: Option<PathBuf>,
}

/// What kind of file it is, from its first bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum FileKind {
    Pcap,
    PcapNg,
    ImuCsv,
    GnssLog,
}

fn detect(head: &[u8]) -> FileKind {
    match head.get(..4) {
        Some(
            [0xd4, 0xc3, 0xb2, 0xa1] | [0xa1, 0xb2, 0xc3, 0xd4] | [0x4d, 0x3c, 0xb2, 0xa1] | [0xa1, 0xb2, 0x3c, 0x4d],
        ) => FileKind::Pcap,
        Some([0x0a, 0x0d, 0x0d, 0x0a]) => FileKind::PcapNg,
        _ if head.starts_with(IMU_CSV_HEADER.as_bytes()) => FileKind::ImuCsv,
        // an imu.csv without its header still reads as one (and is refused for the missing header)
        _ if std::str::from_utf8(head.split(|b| *b == b'\n').next().unwrap_or_default()).is_ok_and(looks_like_rows) => {
            FileKind::ImuCsv
        }
        _ => FileKind::GnssLog,
    }
}

impl Command for InspectArgs {
    fn paths(&self) -> Paths {
        // a folder is told apart by inspect itself, which names the recording's files
        let files = if self.file.is_dir() { Vec::new() } else { vec![self.file.clone()] };
        Paths { files, outputs: some(&[&self.scans_out]), ..Paths::default() }
    }

    fn run(self, config: Option<&Path>) -> Result<(), Failure> {
        run(&self, &load_config(config)?)
    }
}

fn run(args: &InspectArgs, config: &Config) -> Result<(), Failure> {
    let InspectArgs { file, json, dump, scans_out } = args;
    let (json, dump) = (*json, *dump);
    if file.is_dir() {
        let streams: Vec<String> = ["lidar.pcap", "gnss.raw", "imu.csv"]
            .into_iter()
            .filter(|f| file.join(f).exists())
            .map(|f| file.join(f).display().to_string())
            .collect();
        let hint =
            if streams.is_empty() { String::new() } else { format!(" (a recording: inspect {})", streams.join(", ")) };
        return Err(anyhow::anyhow!("{} is a folder; give a file{hint}", file.display())).status(Exit::Usage);
    }
    let stdin = file.as_path() == Path::new("-");
    let reader: Box<dyn std::io::Read> = if stdin {
        Box::new(std::io::stdin().lock())
    } else {
        Box::new(
            std::fs::File::open(file)
                .with_context(|| format!("cannot read {}", file.display()))
                .status(Exit::Failed)?,
        )
    };
    let mut input = BufReader::with_capacity(1 << 16, reader);
    let head = input.fill_buf().with_context(|| format!("cannot read {}", file.display())).status(Exit::Failed)?;
    let name = if stdin { "<stdin>".to_owned() } else { file.display().to_string() };
    match detect(head) {
        kind @ (FileKind::Pcap | FileKind::PcapNg) => {
            let format = if kind == FileKind::Pcap { "pcap" } else { "pcapng" };
            let capture = if stdin { Capture::Stream(input) } else { Capture::File(file) };
            lidar(capture, format, &name, json, dump, scans_out.as_deref(), config)
        }
        FileKind::ImuCsv => {
            let report = inspect_imu(input).with_context(|| format!("cannot read {name}")).status(Exit::BadInput)?;
            if json {
                outln!("{}", serde_json::to_string(&report).status(Exit::Failed)?);
            } else {
                out!("{}", report.render(&name));
            }
            if let Some((_, e)) = report.errors.iter().next() {
                return Err(anyhow::anyhow!("{name}:{}: {}", e.first_line, e.first_message)).status(Exit::BadInput);
            }
            if report.samples == 0 {
                return Err(anyhow::anyhow!("{name}: no IMU sample")).status(Exit::BadInput);
            }
            Ok(())
        }
        FileKind::GnssLog => {
            let mut out = std::io::BufWriter::new(std::io::stdout().lock());
            let mut write_error = None;
            let report = inspect_gnss(input, &config.gnss, |fix| {
                if dump
                    && write_error.is_none()
                    && let Err(e) =
                        serde_json::to_writer(&mut out, fix).map_err(std::io::Error::from).and_then(|()| writeln!(out))
                {
                    write_error = Some(e);
                }
            })
            .with_context(|| format!("cannot read {name}"))
            .status(Exit::Failed)?;
            if let Some(e) = write_error {
                return Err(e).context("cannot write the fixes").status(Exit::Failed);
            }
            out.flush().status(Exit::Failed)?;
            drop(out);
            let text = if json {
                format!("{}\n", serde_json::to_string(&report).status(Exit::Failed)?)
            } else {
                report.render(&name)
            };
            if dump {
                eprint!("{text}");
            } else {
                out!("{text}");
            }
            if let Some(e) = report.recording.as_ref().and_then(|r| r.error.as_ref()) {
                return Err(anyhow::anyhow!("{name}: {e}")).status(Exit::BadInput);
            }
            if report.counts.is_empty() {
                return Err(anyhow::anyhow!("{name}: no GNSS sentence or packet found")).status(Exit::BadInput);
            }
            Ok(())
        }
    }
}

/// Where a capture comes from: a file (inside a recording, read on its time base) or a stream.
enum Capture<'a> {
    File(&'a Path),
    Stream(BufReader<Box<dyn std::io::Read + 'a>>),
}

fn lidar(
    capture: Capture<'_>,
    format: &str,
    name: &str,
    json: bool,
    dump: bool,
    scans_out: Option<&Path>,
    config: &Config,
) -> Result<(), Failure> {
    let scans_dir = match (dump, scans_out) {
        (true, Some(dir)) => {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create {}", dir.display()))
                .status(Exit::Failed)?;
            Some(dir)
        }
        (true, None) => {
            return Err(anyhow::anyhow!("--dump of a packet capture needs --scans-out DIR")).status(Exit::Usage);
        }
        (false, _) => None,
    };
    let mut written = 0usize;
    let mut write_error = None;
    let mut on_scan = |scan: &orchard_nav::msg::Scan| {
        let Some(dir) = scans_dir else { return };
        if write_error.is_some() {
            return;
        }
        let path = dir.join(format!("scan_{written:06}.ply"));
        let result = AtomicFile::create(&path).map_err(anyhow::Error::from).and_then(|mut f| {
            write_ply(&mut f, scan, PlyFormat::BinaryLittleEndian)?;
            Ok(f.commit()?)
        });
        match result {
            Ok(()) => written += 1,
            Err(e) => write_error = Some(e.context(format!("cannot write {}", path.display()))),
        }
    };
    let report = match capture {
        Capture::File(file) => orchard_nav::lidar::files::inspect_file(file, &config.lidar, None, &mut on_scan),
        Capture::Stream(input) => Inspector::new(&config.lidar, None)
            .map_err(CaptureError::Format)
            .and_then(|mut i| inspect_capture(PcapSource::new(Packets::new(input)?, None), &mut i, &mut on_scan)),
    };
    let mut report = report.with_context(|| format!("cannot read {name}")).status(Exit::BadInput)?;
    if let Some(e) = write_error {
        return Err(e).status(Exit::Failed);
    }
    report.format = format.to_owned();
    if json {
        outln!("{}", serde_json::to_string(&report).status(Exit::Failed)?);
    } else {
        out!("{}", report.render(name));
    }
    if let Some(dir) = scans_dir {
        eprintln!("wrote {written} scans as PLY into {}", dir.display());
    }
    if let Some(e) = &report.error {
        return Err(anyhow::anyhow!("{name}: {e}")).status(Exit::BadInput);
    }
    if report.scan_counts.packets == 0 {
        return Err(anyhow::anyhow!("{name}: no decodable LiDAR point packet")).status(Exit::BadInput);
    }
    if let Some(m) = orchard_nav::lidar::pipeline::damaged_records(&report.errors) {
        return Err(anyhow::anyhow!("{name}: {m}")).status(Exit::BadInput);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_kinds_are_told_by_their_magic() {
        assert_eq!(detect(&[0xd4, 0xc3, 0xb2, 0xa1, 2, 0]), FileKind::Pcap);
        assert_eq!(detect(&[0x0a, 0x0d, 0x0d, 0x0a]), FileKind::PcapNg);
        assert_eq!(detect(b"$GPGGA"), FileKind::GnssLog);
        assert_eq!(detect(b""), FileKind::GnssLog);
        assert_eq!(detect(format!("{IMU_CSV_HEADER}\n0,0,0,0,0,0,9.8\n").as_bytes()), FileKind::ImuCsv);
    }
}
