//! Files written whole (report.json, the processes' summaries, sim.json, the CSV views, the
//! scenario copies, events.bin of the monitor) go to a temporary file in the same directory that
//! is renamed over the target once complete: whoever reads the target sees the old file or the
//! new one, never one cut by a full disk or a kill. A write that fails leaves the old file and
//! removes the temporary.
//!
//! A process that must be able to write such a file at the end of a run, when the disk may be
//! full, reserves its blocks when the run starts ([`reserve`]); the write then reuses them.

use std::fs::File;
use std::io::{Seek, Write};
use std::path::{Path, PathBuf};

use crate::error::RecordError;

/// The temporary of `path` for this process: `.<name>.<pid>.tmp` beside it (a rename is atomic
/// within one file system; the pid keeps two processes writing the same file apart).
pub fn temporary(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".{name}.{}.tmp", std::process::id()))
}

/// Whether `name` is a file name [`temporary`] gives (a leftover of a process that died).
pub fn is_temporary(name: &str) -> bool {
    let Some(rest) = name.strip_prefix('.').and_then(|n| n.strip_suffix(".tmp")) else {
        return false;
    };
    rest.rsplit_once('.')
        .is_some_and(|(target, pid)| !target.is_empty() && !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
}

/// A file being written in place of `path`: [`AtomicFile::commit`] renames it over `path`;
/// dropped uncommitted (an error on the way), it is removed and `path` keeps what it held.
#[derive(Debug)]
pub struct AtomicFile {
    file: Option<File>,
    temp: PathBuf,
    path: PathBuf,
}

impl AtomicFile {
    /// Opens the temporary of `path` (a reservation of this process's, if there is one: not
    /// truncated, [`AtomicFile::commit`] cuts it to what was written).
    pub fn create(path: &Path) -> Result<Self, RecordError> {
        let temp = temporary(path);
        let file = std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(false)
            .open(&temp)
            .map_err(|e| RecordError::io(path, e))?;
        Ok(AtomicFile { file: Some(file), temp, path: path.to_path_buf() })
    }

    /// The file being written (sequentially, from its start).
    pub fn file(&mut self) -> &mut File {
        self.file.as_mut().expect("an AtomicFile holds its file until it is committed")
    }

    /// Cuts the temporary to the bytes written and renames it over the target; returns the
    /// file, open (a lock taken on it stays with it). On an error the temporary is removed.
    pub fn commit(mut self) -> Result<File, RecordError> {
        let path = self.path.clone();
        let err = |e| RecordError::io(&path, e);
        let file = self.file();
        file.flush().map_err(err)?;
        let len = file.stream_position().map_err(err)?;
        file.set_len(len).map_err(err)?;
        std::fs::rename(&self.temp, &path).map_err(err)?;
        Ok(self.file.take().expect("an AtomicFile holds its file until it is committed"))
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.file.take().is_some() {
            let _ = std::fs::remove_file(&self.temp);
        }
    }
}

/// Writes `bytes` to `path` through its temporary ([`AtomicFile`]).
pub fn write(path: &Path, bytes: &[u8]) -> Result<(), RecordError> {
    write_with(path, |file| file.write_all(bytes))
}

/// Writes `path` through its temporary ([`AtomicFile`]) with `fill`, which writes the file from
/// its start: an error of `fill` leaves `path` as it was.
pub fn write_with(path: &Path, fill: impl FnOnce(&mut File) -> std::io::Result<()>) -> Result<(), RecordError> {
    let mut out = AtomicFile::create(path)?;
    fill(out.file()).map_err(|e| RecordError::io(path, e))?;
    out.commit().map(drop)
}

/// The blocks of `bytes` bytes held for a later [`write()`] of `path` by this process (its
/// temporary, allocated): a run reserves its report and its summary when it starts, so that a
/// disk full at its end still takes them. Dropped, an unused reservation is removed.
#[derive(Debug)]
pub struct Reservation {
    temp: PathBuf,
}

/// Reserves `bytes` bytes for a later write of `path` by this process ([`Reservation`]).
pub fn reserve(path: &Path, bytes: u64) -> Result<Reservation, RecordError> {
    let temp = temporary(path);
    let file = File::create(&temp).map_err(|e| RecordError::io(path, e))?;
    let reservation = Reservation { temp };
    allocate(&file, path, 0, bytes)?;
    // A file system without fallocate got zeros written: the size is what was reserved either way.
    Ok(reservation)
}

impl Drop for Reservation {
    fn drop(&mut self) {
        // Gone already when the write it was for renamed it over its target.
        let _ = std::fs::remove_file(&self.temp);
    }
}

/// Allocates the blocks of bytes `from..to` of `file` (bytes that hold no data yet), so that a
/// store through a map there cannot fault for want of space: fallocate(2), which changes no
/// byte; where the file system has no fallocate, zeros written over the range. A full file
/// system (or quota) is [`RecordError::NoSpace`].
pub fn allocate(file: &File, path: &Path, from: u64, to: u64) -> Result<(), RecordError> {
    use rustix::fs::{FallocateFlags, fallocate};
    use rustix::io::Errno;
    if to <= from {
        return Ok(());
    }
    loop {
        match fallocate(file, FallocateFlags::empty(), from, to - from) {
            Ok(()) => return Ok(()),
            Err(Errno::INTR) => {}
            Err(Errno::OPNOTSUPP) => return write_zeros(file, path, from, to),
            Err(e) => return Err(RecordError::io(path, e.into())),
        }
    }
}

/// Writes zeros over bytes `from..to` of `file` (which hold no data): the blocks a file system
/// without fallocate allocates only when written, each write checked.
fn write_zeros(file: &File, path: &Path, from: u64, to: u64) -> Result<(), RecordError> {
    use std::os::unix::fs::FileExt;
    // One page of zeros a write.
    const CHUNK: usize = 4096;
    const ZEROS: [u8; CHUNK] = [0; CHUNK];
    let mut at = from;
    while at < to {
        let n = (to - at).min(CHUNK as u64) as usize;
        file.write_all_at(&ZEROS[..n], at).map_err(|e| RecordError::io(path, e))?;
        at += n as u64;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> =
            std::fs::read_dir(dir).unwrap().flatten().map(|e| e.file_name().to_string_lossy().into()).collect();
        v.sort();
        v
    }

    /// A write cut by an error half way leaves the file as it was and no temporary; one that
    /// completes replaces it whole.
    #[test]
    fn a_write_that_fails_half_way_leaves_the_old_file_and_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("report.json");
        write(&path, b"{\"old\": true}\n").unwrap();
        let e = write_with(&path, |file| {
            file.write_all(b"{\"new\": tr")?;
            Err(std::io::Error::from_raw_os_error(libc::ENOSPC))
        })
        .unwrap_err();
        assert!(matches!(e, RecordError::NoSpace { .. }), "{e:?}");
        assert!(e.to_string().ends_with("report.json: no space left on device"), "{e}");
        assert_eq!(std::fs::read(&path).unwrap(), b"{\"old\": true}\n");
        assert_eq!(names(dir.path()), ["report.json"]);
        // A rename that fails (the target is a directory) removes the temporary too.
        std::fs::create_dir(dir.path().join("views")).unwrap();
        assert!(write(&dir.path().join("views"), b"x").is_err());
        assert_eq!(names(dir.path()), ["report.json", "views"]);
        write(&path, b"{\"new\": true}\n").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"{\"new\": true}\n");
    }

    #[test]
    fn temporaries_are_told_from_run_files() {
        let t = temporary(Path::new("/runs/x/report.json"));
        let name = t.file_name().unwrap().to_string_lossy().into_owned();
        assert_eq!(t.parent(), Some(Path::new("/runs/x")));
        assert!(is_temporary(&name), "{name}");
        for other in ["report.json", ".report.json", "states.csv", ".x.tmp", ".report.json.12a.tmp"] {
            assert!(!is_temporary(other), "{other}");
        }
    }

    #[test]
    fn a_reserved_write_uses_the_reservation_and_cuts_it_to_what_was_written() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("report.json");
        let reservation = reserve(&path, 1 << 16).unwrap();
        assert_eq!(std::fs::metadata(temporary(&path)).unwrap().len(), 1 << 16);
        write(&path, b"{}\n").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"{}\n");
        assert!(!temporary(&path).exists());
        drop(reservation);
        assert!(path.exists());
        // Unused, it goes with its guard.
        let reservation = reserve(&dir.path().join("physics.json"), 4096).unwrap();
        drop(reservation);
        assert!(!temporary(&dir.path().join("physics.json")).exists());
    }
}
