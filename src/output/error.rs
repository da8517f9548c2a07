//! The error of writing or reading a run's files, which every module of this crate returns.

use std::path::Path;

/// A failure to write or read a run's files.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file system said no.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// A recording could not be encoded or decoded.
    #[error("{path}: {reason}")]
    Format {
        /// The file.
        path: String,
        /// Why.
        reason: String,
    },
    /// The file system has no room for what the file needs next (ENOSPC; or the user's quota,
    /// EDQUOT; or the largest file it allows, EFBIG): nothing was stored past what has room.
    #[error("{path}: no space left on device{}", no_space_note(.source))]
    NoSpace {
        /// The file.
        path: String,
        /// What the file system said.
        source: std::io::Error,
    },
}

impl RecordError {
    /// The error of an I/O failure on `path`: [`RecordError::NoSpace`] for a full file system
    /// (or quota, or file size limit), else [`RecordError::Io`].
    pub fn io(path: &Path, source: std::io::Error) -> RecordError {
        let path = path.display().to_string();
        match source.raw_os_error() {
            Some(libc::ENOSPC | libc::EDQUOT | libc::EFBIG) => RecordError::NoSpace { path, source },
            _ => RecordError::Io { path, source },
        }
    }

    /// The file a [`RecordError::NoSpace`] names.
    pub fn no_space_path(&self) -> Option<&str> {
        match self {
            RecordError::NoSpace { path, .. } => Some(path),
            _ => None,
        }
    }
}

/// What a [`RecordError::NoSpace`] adds to "no space left on device" when the limit hit is not
/// the device's free space.
fn no_space_note(e: &std::io::Error) -> &'static str {
    match e.raw_os_error() {
        Some(libc::EDQUOT) => " (disk quota exceeded)",
        Some(libc::EFBIG) => " (file too large for the file system)",
        _ => "",
    }
}
