//! Writing results so that nothing is lost: an output is written to a temporary file beside it and
//! renamed into place once complete ([`AtomicFile`]), so a run that fails or is killed leaves the
//! old file (or none), never half of one; and no output is opened before it is checked not to be
//! one of the inputs ([`check_outputs`]), through another path or a link included.
//!
//! The one writer serves whole outputs written at the end ([`write_atomic`]) and outputs streamed
//! over a whole run (the daemon's MCAP file): it seeks, syncs to the disk before the rename when
//! asked, and can be told to leave its temporary file behind when it cannot be completed, for a
//! reader to recover what was written ([`AtomicFile::keep_if_dropped`]).

use std::fs::File;
use std::io::{self, BufWriter, Seek, SeekFrom, Write};
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

/// Why an output cannot be written where asked.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    #[error("{}: the output is the input {} (the input would be lost)", output.display(), input.display())]
    IsAnInput { output: PathBuf, input: PathBuf },
    #[error("{} and {} are the same file: two outputs cannot share it", a.display(), b.display())]
    SameOutput { a: PathBuf, b: PathBuf },
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: io::Error },
}

/// Whether `a` and `b` name the same file: the same device and inode when both exist (links and
/// other spellings of the path included), else the same absolute path.
pub fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        (Ok(x), Ok(y)) => x.dev() == y.dev() && x.ino() == y.ino(),
        _ => absolute(a) == absolute(b),
    }
}

/// `p` made absolute and its parent resolved (the file itself may not exist yet).
fn absolute(p: &Path) -> PathBuf {
    let parent = p.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let dir = std::fs::canonicalize(parent).unwrap_or_else(|_| parent.to_owned());
    match p.file_name() {
        Some(name) => dir.join(name),
        None => dir,
    }
}

/// Checks, before anything is opened, that no output is an input and no two outputs are one file.
pub fn check_outputs(inputs: &[&Path], outputs: &[&Path]) -> Result<(), OutputError> {
    for (i, out) in outputs.iter().enumerate() {
        if let Some(input) = inputs.iter().find(|input| same_file(input, out)) {
            return Err(OutputError::IsAnInput { output: out.to_path_buf(), input: input.to_path_buf() });
        }
        if let Some(other) = outputs.iter().skip(i + 1).find(|o| same_file(o, out)) {
            return Err(OutputError::SameOutput { a: out.to_path_buf(), b: other.to_path_buf() });
        }
    }
    Ok(())
}

/// A file written under a temporary name beside its place and renamed there by [`AtomicFile::commit`];
/// dropped without a commit, the temporary file is removed and the place is untouched. A path that
/// names something other than a regular file (a device, a pipe, a terminal, also through a link such
/// as `/dev/stdout`) is written in place: a file renamed over it would replace the node itself.
pub struct AtomicFile {
    path: PathBuf,
    /// The temporary file, for a regular file's place.
    tmp: Option<PathBuf>,
    out: Option<BufWriter<File>>,
    /// Whether a drop without a commit leaves the temporary file.
    keep: bool,
}

impl AtomicFile {
    pub fn create(path: &Path) -> Result<AtomicFile, OutputError> {
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let tmp = path.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
        let io = |source| OutputError::Io { path: path.to_owned(), source };
        let (file, tmp) = if std::fs::metadata(path).is_ok_and(|m| !m.is_file()) {
            (std::fs::OpenOptions::new().write(true).open(path).map_err(io)?, None)
        } else {
            (File::create(&tmp).map_err(io)?, Some(tmp))
        };
        Ok(AtomicFile { path: path.to_owned(), tmp, out: Some(BufWriter::with_capacity(1 << 20, file)), keep: false })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The temporary file the output is written to until the commit; `None` for a place written in
    /// place (not a regular file).
    pub fn temporary_path(&self) -> Option<&Path> {
        self.tmp.as_deref()
    }

    /// From now on, dropped without a commit, the file leaves its temporary file (flushed as far as
    /// it goes) instead of removing it: for an output streamed over a run, whose part written before
    /// a failure is worth recovering. The place stays untouched either way.
    pub fn keep_if_dropped(&mut self) {
        self.keep = true;
    }

    /// Flushes and syncs what was written so far to the disk, for an output that must survive a
    /// power loss once committed.
    pub fn sync(&mut self) -> io::Result<()> {
        let out = self.out.as_mut().ok_or_else(|| io::Error::other("already committed"))?;
        out.flush()?;
        out.get_ref().sync_all()
    }

    /// Flushes, and renames the file into place (atomic for any process that looks at the folder,
    /// the run itself included if it dies; not a disk sync).
    pub fn commit(mut self) -> Result<(), OutputError> {
        let io = |source| OutputError::Io { path: self.path.clone(), source };
        if let Some(out) = self.out.take() {
            out.into_inner().map_err(|e| io(e.into_error()))?;
        }
        match self.tmp.take() {
            Some(tmp) => std::fs::rename(&tmp, &self.path).map_err(io),
            None => Ok(()),
        }
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.out.as_mut().map_or(Err(io::Error::other("already committed")), |o| o.write(buf))
    }

    fn flush(&mut self) -> io::Result<()> {
        self.out.as_mut().map_or(Ok(()), Write::flush)
    }
}

impl Seek for AtomicFile {
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        self.out.as_mut().map_or(Err(io::Error::other("already committed")), |o| o.seek(pos))
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.out.take().is_some()
            && !self.keep
            && let Some(tmp) = &self.tmp
        {
            let _ = std::fs::remove_file(tmp);
        }
    }
}

/// Writes `bytes` to `path` through an [`AtomicFile`].
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
    let mut f = AtomicFile::create(path)?;
    f.write_all(bytes).map_err(|source| OutputError::Io { path: path.to_owned(), source })?;
    f.commit()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::FileTypeExt;

    #[test]
    fn a_file_appears_only_when_committed_and_never_half() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("out.txt");
        std::fs::write(&p, "old").unwrap();
        {
            let mut f = AtomicFile::create(&p).unwrap();
            f.write_all(b"half").unwrap();
            // dropped: a failed run
        }
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "no temporary file left");
        write_atomic(&p, b"new").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "new");
    }

    #[test]
    fn a_streamed_file_seeks_back_syncs_and_is_renamed_into_place() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("run.mcap");
        let mut f = AtomicFile::create(&p).unwrap();
        let tmp = f.temporary_path().unwrap().to_owned();
        assert_eq!(tmp.parent(), Some(dir.path()), "beside its place");
        f.write_all(b"length ????, then the data").unwrap();
        assert_eq!(f.stream_position().unwrap(), 26);
        f.seek(SeekFrom::Start(7)).unwrap();
        f.write_all(b"0026").unwrap();
        f.seek(SeekFrom::End(0)).unwrap();
        f.write_all(b".").unwrap();
        f.sync().unwrap();
        assert_eq!(std::fs::read(&tmp).unwrap(), b"length 0026, then the data.", "synced: all on the file");
        assert!(!p.exists());
        f.commit().unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"length 0026, then the data.");
        assert!(!tmp.exists());
    }

    #[test]
    fn a_file_told_to_keep_its_temporary_file_leaves_it_when_dropped_and_the_place_untouched() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("run.mcap");
        std::fs::write(&p, "old").unwrap();
        let mut f = AtomicFile::create(&p).unwrap();
        f.write_all(b"what came before the failure").unwrap();
        f.keep_if_dropped();
        let tmp = f.temporary_path().unwrap().to_owned();
        drop(f);
        assert_eq!(std::fs::read(&tmp).unwrap(), b"what came before the failure", "flushed and left");
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "old");
        // committed, it is renamed into place as any other
        let mut f = AtomicFile::create(&p).unwrap();
        f.keep_if_dropped();
        f.write_all(b"new").unwrap();
        f.commit().unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "new");
    }

    /// A device or a pipe named as an output (`--log /dev/full`, `--out /dev/stdout`) is written to,
    /// not replaced by a regular file renamed over it; a write that fails there is an error.
    #[test]
    fn a_pipe_or_a_device_is_written_in_place_not_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("pipe");
        nix::unistd::mkfifo(&fifo, nix::sys::stat::Mode::S_IRWXU).unwrap();
        let reader = {
            let fifo = fifo.clone();
            std::thread::spawn(move || std::fs::read(fifo).unwrap())
        };
        write_atomic(&fifo, b"through the pipe").unwrap();
        assert!(std::fs::symlink_metadata(&fifo).unwrap().file_type().is_fifo(), "the pipe was replaced");
        assert_eq!(reader.join().unwrap(), b"through the pipe");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "no temporary file left");
        if Path::new("/dev/full").exists() {
            let err = write_atomic(Path::new("/dev/full"), b"no room").unwrap_err();
            assert!(err.to_string().starts_with("/dev/full: "), "{err}");
            assert!(std::fs::symlink_metadata("/dev/full").unwrap().file_type().is_char_device());
        }
    }

    #[test]
    fn an_output_that_is_an_input_by_another_path_or_a_link_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let input = dir.path().join("in.pcap");
        std::fs::write(&input, "capture").unwrap();
        let link = dir.path().join("link.pcap");
        std::os::unix::fs::symlink(&input, &link).unwrap();
        let dotted = dir.path().join(".").join("in.pcap");
        for out in [&input, &link, &dotted] {
            assert!(matches!(check_outputs(&[&input], &[out]), Err(OutputError::IsAnInput { .. })), "{out:?}");
        }
        let (a, b) = (dir.path().join("a.tum"), dir.path().join("./a.tum"));
        assert!(matches!(check_outputs(&[&input], &[&a, &b]), Err(OutputError::SameOutput { .. })));
        assert!(check_outputs(&[&input], &[&a, &dir.path().join("b.tum")]).is_ok());
        assert_eq!(std::fs::read_to_string(&input).unwrap(), "capture");
    }
}
