//! What a run leaves behind: the bincode recordings (the primary record, written through a
//! buffer) and the CSV files derived from them (docs/runtime.md §5).
//!
//! `muv sim` and the multi-process runtime write and read these through the same functions, so
//! that their CSV files can be compared byte for byte.

use serde::{Deserialize, Serialize, de::DeserializeOwned};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use crate::atomic;
pub use crate::error::RecordError;
use muv_fleet::engine::{Divergence, Recorder, StateSample};
use muv_fleet::link::LinkSample;
use muv_paper::control::FollowerSample;

/// One transmission of a thrust command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub struct EventRow {
    /// Sample index of the event.
    pub step: u64,
    /// The follower that sent it.
    pub follower: u32,
    /// Its sequence number (1 for the first command).
    pub seq: u64,
}

impl EventRow {
    /// The transmission of follower `follower`'s sample `s` (whose `event` is set).
    pub fn of(follower: u32, s: &FollowerSample) -> Self {
        EventRow { step: s.step, follower, seq: s.seq }
    }
}

/// The transmissions the followers' event flags say they made, sorted by (step, follower).
pub fn events_of(followers: &[(u32, Vec<FollowerSample>)]) -> Vec<EventRow> {
    let mut events: Vec<EventRow> = followers
        .iter()
        .flat_map(|(id, samples)| samples.iter().filter(|s| s.event).map(|s| EventRow::of(*id, s)))
        .collect();
    events.sort();
    events
}

/// The forces a follower's thrusters gave over one sample (after the clamp and the thruster
/// faults): a row of `thrusters.csv`, written for runs with thruster faults only.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ThrustRow {
    /// Sample index k (the forces act from t_k to t_{k+1}).
    pub step: u64,
    /// The follower.
    pub follower: u32,
    /// Thrusters 1…8, N.
    pub applied: [f64; 8],
}

/// Everything a run recorded, in memory.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunRecord {
    /// Every vehicle's state at every sample, sample-major, leader first.
    pub states: Vec<StateSample>,
    /// Per follower (scenario order): its id and what it computed at every sample it ran.
    pub followers: Vec<(u32, Vec<FollowerSample>)>,
    /// Every transmission, sorted by (step, follower).
    pub events: Vec<EventRow>,
    /// The applied thrust of every follower at every sample, sample-major; empty unless the
    /// run has thruster faults (a run without them keeps the files it always had).
    pub thrusters: Vec<ThrustRow>,
    /// What every directed edge did at every sample, sample-major, edges in the order of
    /// `Network::stats`; empty unless the run's links are not ideal (`links.bin`).
    pub links: Vec<LinkSample>,
}

impl RunRecord {
    /// An empty record for these follower ids, with room for `steps` samples.
    pub fn new(ids: &[u32], steps: u64) -> Self {
        let n = steps as usize;
        RunRecord {
            states: Vec::with_capacity(n * (ids.len() + 1)),
            followers: ids.iter().map(|id| (*id, Vec::with_capacity(n))).collect(),
            events: Vec::new(),
            thrusters: Vec::new(),
            links: Vec::new(),
        }
    }

    /// Fills `events` from the followers' event flags (what `muv sim` transmits).
    pub fn derive_events(&mut self) {
        self.events = events_of(&self.followers);
    }
}

/// In memory, recording never fails: a run recorded here stops only where it diverges.
impl Recorder for RunRecord {
    type Error = Divergence;
    fn states(&mut self, states: &[StateSample]) -> Result<(), Divergence> {
        self.states.extend_from_slice(states);
        Ok(())
    }
    fn follower(&mut self, index: usize, sample: &FollowerSample) -> Result<(), Divergence> {
        self.followers[index].1.push(*sample);
        Ok(())
    }
    fn thrust(&mut self, step: u64, index: usize, applied: &[f64; 8]) -> Result<(), Divergence> {
        if self.thrusters.capacity() == 0 {
            // Once, so that the per-sample loop allocates nothing after its first sample.
            let steps = self.followers.first().map_or(0, |(_, s)| s.capacity());
            self.thrusters.reserve(steps * self.followers.len());
        }
        self.thrusters.push(ThrustRow { step, follower: self.followers[index].0, applied: *applied });
        Ok(())
    }
    fn links(&mut self, samples: &[LinkSample]) -> Result<(), Divergence> {
        if self.links.capacity() == 0 {
            // Once, as for the thrusters.
            let steps = self.followers.first().map_or(0, |(_, s)| s.capacity());
            self.links.reserve(steps * samples.len());
        }
        self.links.extend_from_slice(samples);
        Ok(())
    }
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> RecordError + '_ {
    move |source| RecordError::io(path, source)
}

const BINCODE: bincode::config::Configuration = bincode::config::standard();

/// Every recording starts with these 8 bytes, then the number of record bytes that follow
/// (u64, little endian), then the bincode records back to back.
pub const MAGIC: &[u8; 8] = b"MUVREC1\0";
/// Bytes before the first record.
pub const HEADER: usize = 16;

// The most bytes one record of each recording takes, from bincode's standard encoding: an f64 is
// 8 bytes, a bool 1, an integer a varint of at most 9 bytes (u64) or 5 (u32). A writer reserves
// this much per record before a sample, and the free-space check counts it
// (`room::disk_size`): one number for both (the tests check each against `encoded_len`).
const VARINT_U64: usize = 9;
const VARINT_U32: usize = 5;
/// Bytes of a [`StateSample`] record at most: step, id, alive, η, ν, η̇, f.
pub const STATE_RECORD_MAX: usize = VARINT_U64 + VARINT_U32 + 1 + 24 * 8;
/// Bytes of a [`FollowerSample`] record at most: step, 45 f64, the event flag, seq.
pub const FOLLOWER_RECORD_MAX: usize = VARINT_U64 + 45 * 8 + 1 + VARINT_U64;
/// Bytes of an [`EventRow`] record at most.
pub const EVENT_RECORD_MAX: usize = VARINT_U64 + VARINT_U32 + VARINT_U64;
/// Bytes of a [`ThrustRow`] record at most.
pub const THRUST_RECORD_MAX: usize = VARINT_U64 + VARINT_U32 + 8 * 8;
/// Bytes of a [`LinkSample`] record at most: step, from, to, sent, delivered, age.
pub const LINK_RECORD_MAX: usize = VARINT_U64 + 2 * VARINT_U32 + 1 + VARINT_U32 + VARINT_U64;
/// Bytes of a [`muv_fleet::link::medium::Transmission`] record at most: from, the packet's
/// sample, start and end.
pub const TRANSMISSION_RECORD_MAX: usize = VARINT_U32 + VARINT_U64 + 2 * 8;

fn header(len: usize) -> [u8; HEADER] {
    let mut h = [0u8; HEADER];
    h[..8].copy_from_slice(MAGIC);
    h[8..].copy_from_slice(&(len as u64).to_le_bytes());
    h
}

/// The number of record bytes a recording's header counts, checked against the `available`
/// bytes after it: a file without the header, or with fewer bytes than its header counts, is
/// not a recording (or a truncated one). `head` is the file's first bytes (at most
/// [`HEADER`] are looked at).
fn counted_len(path: &Path, head: &[u8], available: u64) -> Result<u64, RecordError> {
    let bad = |reason: String| RecordError::Format { path: path.display().to_string(), reason };
    let Some(h) = head.first_chunk::<HEADER>() else {
        return Err(bad(format!("{} bytes: not a muv recording (no {HEADER}-byte header)", head.len())));
    };
    if h[..8] != MAGIC[..] {
        return Err(bad("not a muv recording (its first bytes are not MUVREC1)".into()));
    }
    let len = u64::from_le_bytes(h[8..].try_into().unwrap_or_default());
    // The tail past the counted bytes is a writer's room to grow, never records.
    if len > available {
        return Err(bad(format!("truncated: the header counts {len} record bytes, the file holds {available}")));
    }
    Ok(len)
}

/// The record bytes of a recording file: those its header counts ([`counted_len`]).
fn payload<'b>(path: &Path, bytes: &'b [u8]) -> Result<&'b [u8], RecordError> {
    let rest = bytes.get(HEADER..).unwrap_or_default();
    let len = counted_len(path, bytes, rest.len() as u64)?;
    Ok(&rest[..len as usize])
}

/// The number of record bytes of an open recording file (its header's count, no more than the
/// file holds); `None` for a file without the header. Reads the 16 header bytes only.
fn recorded_len(file: &mut File) -> std::io::Result<Option<usize>> {
    use std::io::Read;
    let size = file.metadata()?.len() as usize;
    let mut h = [0u8; HEADER];
    if size < HEADER || file.read_exact(&mut h).is_err() || h[..8] != MAGIC[..] {
        return Ok(None);
    }
    let len = u64::from_le_bytes(h[8..].try_into().unwrap_or_default()) as usize;
    Ok(Some(len.min(size - HEADER)))
}

/// The record bytes a recording file holds now, from its 16-byte header alone (the file may
/// be being written); `None` for a file not yet a recording (missing, or its header not yet
/// written).
pub fn recorded_bytes(path: &Path) -> Result<Option<usize>, RecordError> {
    match File::open(path) {
        Ok(mut file) => recorded_len(&mut file).map_err(io_err(path)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(io_err(path)(e)),
    }
}

/// The bytes `item` takes as a record of a recording file (an error only for a value that
/// does not encode, as [`BinWriter::push`] would refuse it).
pub fn encoded_len<T: Serialize>(item: &T) -> Result<usize, RecordError> {
    let mut size = bincode::enc::write::SizeWriter::default();
    bincode::serde::encode_into_writer(item, &mut size, BINCODE)
        .map_err(|e| RecordError::Format { path: std::any::type_name::<T>().into(), reason: e.to_string() })?;
    Ok(size.bytes_written)
}

/// Appends records to a recording file that is mapped into memory: a record is in the file
/// (the kernel's page cache) as soon as `push` returns, without a system call, so a process
/// killed with SIGKILL at any moment loses nothing it pushed. The header's count is written
/// after the record's bytes, so a kill in the middle of a record leaves the file readable.
///
/// The file grows by doubling (sparse); [`BinWriter::finish`] (or dropping the writer) cuts it
/// to its records, and [`trim`] does it for the file of a killed process. A store into a page of
/// a sparse file that the file system cannot back is SIGBUS, so the writer stores only into
/// bytes whose blocks it has allocated ([`allocate`](crate::atomic::allocate)): it allocates [`POPULATE_BYTES`] ahead at
/// a time, and a full file system is a [`RecordError::NoSpace`] of the push or of
/// [`BinWriter::reserve`], before any byte of the record is stored.
pub struct BinWriter<T> {
    file: File,
    map: memmap2::MmapMut,
    len: usize,
    /// The map's bytes before this offset (a page boundary) have been handed back
    /// ([`RELEASE_BYTES`]).
    released: usize,
    /// The file's bytes before this offset have their blocks allocated: a store there cannot
    /// fault for want of space.
    backed: usize,
    path: std::path::PathBuf,
    _kind: std::marker::PhantomData<T>,
}

/// A writer hands the pages it has filled back to the kernel every this many bytes: they stay
/// in the file (the page cache writes them out), but leave the process's resident memory, so a
/// long recording costs no more memory than a short one.
pub const RELEASE_BYTES: usize = 256 << 10;

/// A writer allocates the file's blocks this many bytes ahead of the record it writes, and
/// faults them in, writable, in one system call each ([`BinWriter::push`]): 16 pages, so that
/// 1024 followers' writers hold 64 MiB ahead at most (the free-space check counts them).
pub const POPULATE_BYTES: usize = 64 << 10;

const PAGE: usize = 4096;

impl<T: Serialize> BinWriter<T> {
    /// Creates (truncates) the file, with room for `capacity` bytes of records before it first
    /// grows.
    pub fn create(path: &Path, capacity: usize) -> Result<Self, RecordError> {
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(path)
            .map_err(io_err(path))?;
        let mut w = Self::map(file, path, 0, 0, capacity)?;
        w.map[..HEADER].copy_from_slice(&header(0));
        Ok(w)
    }

    /// Opens a recording to go on after its last complete record (a restarted process goes on
    /// with its predecessor's log); a missing or empty file is created.
    pub fn append(path: &Path, capacity: usize) -> Result<Self, RecordError> {
        let mut file = match std::fs::OpenOptions::new().read(true).write(true).open(path) {
            Ok(file) => file,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Self::create(path, capacity),
            Err(e) => return Err(io_err(path)(e)),
        };
        match recorded_len(&mut file).map_err(io_err(path))? {
            // The header and the records were stored through a map: their blocks are there.
            Some(len) => Self::map(file, path, len, HEADER + len, capacity),
            None => Self::create(path, capacity),
        }
    }

    fn map(file: File, path: &Path, len: usize, backed: usize, capacity: usize) -> Result<Self, RecordError> {
        let size = (HEADER + len + capacity.max(1 << 12)) as u64;
        if file.metadata().map_err(io_err(path))?.len() < size {
            file.set_len(size).map_err(io_err(path))?;
        }
        // SAFETY: the file is this writer's own (a run directory's log, written by one process
        // at a time); it is never shrunk while mapped.
        let map = unsafe { memmap2::MmapMut::map_mut(&file) }.map_err(io_err(path))?;
        let mut w = BinWriter { file, map, len, released: 0, backed, path: path.into(), _kind: Default::default() };
        // The header's page, and the first records', before anything is stored.
        w.extend(HEADER + len)?;
        Ok(w)
    }

    /// Appends one record.
    pub fn push(&mut self, item: &T) -> Result<(), RecordError> {
        loop {
            // Encoded into the allocated bytes only: what does not fit there allocates more first.
            match bincode::serde::encode_into_slice(item, &mut self.map[HEADER + self.len..self.backed], BINCODE) {
                Ok(used) => {
                    self.len += used;
                    // The count must not reach the page before the bytes it counts.
                    std::sync::atomic::compiler_fence(std::sync::atomic::Ordering::SeqCst);
                    self.map[8..HEADER].copy_from_slice(&(self.len as u64).to_le_bytes());
                    if HEADER + self.len - self.released >= RELEASE_BYTES {
                        self.release();
                    }
                    return Ok(());
                }
                Err(bincode::error::EncodeError::UnexpectedEnd) => self.extend(self.backed + 1)?,
                Err(e) => {
                    return Err(RecordError::Format { path: self.path.display().to_string(), reason: e.to_string() });
                }
            }
        }
    }

    /// Makes sure the next `bytes` bytes of records have their blocks allocated, so that
    /// pushes of that many bytes cannot fail for want of space: a process reserves a sample's
    /// records before it starts the sample, so that a full disk stops the run between samples.
    pub fn reserve(&mut self, bytes: usize) -> Result<(), RecordError> {
        let need = HEADER + self.len + bytes;
        if need > self.backed { self.extend(need) } else { Ok(()) }
    }

    /// Allocates the file's blocks up to `need` bytes at least, and [`POPULATE_BYTES`] ahead of
    /// what is allocated (within the map, which grows only for `need`), then faults the bytes
    /// from the record being written on in, writable, in one system call: a page touched first
    /// by a store costs a page fault each; populated ahead, the records land in pages already
    /// there (BENCHMARKS.md §5: the 64-follower loop 20 % faster).
    fn extend(&mut self, need: usize) -> Result<(), RecordError> {
        let want = need.max(self.backed + POPULATE_BYTES);
        while need > self.map.len() {
            self.grow()?;
        }
        let to = want.min(self.map.len());
        atomic::allocate(&self.file, &self.path, self.backed as u64, to as u64)?;
        self.backed = to;
        let from = (HEADER + self.len) / PAGE * PAGE;
        // Failure (a kernel before 5.14) only costs the faults.
        let _ = self.map.advise_range(memmap2::Advice::PopulateWrite, from, to.saturating_sub(from));
        Ok(())
    }

    /// Hands the whole pages before the one being written back to the kernel (the first page,
    /// which holds the header, stays).
    fn release(&mut self) {
        let from = self.released.max(PAGE);
        let to = (HEADER + self.len) / PAGE * PAGE;
        if to > from {
            // SAFETY: the map is a shared mapping of a file (MAP_SHARED): MADV_DONTNEED drops
            // the process's pages, and the next touch reads them back from the page cache, which
            // holds what was written. Nothing of the range is borrowed. Failure only costs memory.
            let _ = unsafe { self.map.unchecked_advise_range(memmap2::UncheckedAdvice::DontNeed, from, to - from) };
            self.released = to;
        }
    }

    /// Doubles the file (sparse: no block is allocated) and maps it again.
    fn grow(&mut self) -> Result<(), RecordError> {
        let size = 2 * self.map.len() as u64;
        self.file.set_len(size).map_err(io_err(&self.path))?;
        // SAFETY: as in `map`; the old mapping is replaced before anything else touches it.
        self.map = unsafe { memmap2::MmapMut::map_mut(&self.file) }.map_err(io_err(&self.path))?;
        Ok(())
    }

    /// Cuts the file to its records (the mapped tail is only room to grow).
    pub fn finish(self) -> Result<(), RecordError> {
        // Shrinking a mapped file is allowed; nothing touches the mapping afterwards.
        self.file.set_len((HEADER + self.len) as u64).map_err(io_err(&self.path))
    }
}

impl<T> Drop for BinWriter<T> {
    fn drop(&mut self) {
        // Best effort (`finish` reports the error).
        let _ = self.file.set_len((HEADER + self.len) as u64);
    }
}

/// Cuts a recording left by a killed process to its header and records.
pub fn trim(path: &Path) -> Result<(), RecordError> {
    let mut file = std::fs::OpenOptions::new().read(true).write(true).open(path).map_err(io_err(path))?;
    if let Some(len) = recorded_len(&mut file).map_err(io_err(path))? {
        file.set_len((HEADER + len) as u64).map_err(io_err(path))?;
    }
    Ok(())
}

/// Makes a recording left by a process that died readable, for a report rebuilt from it: cut to
/// its header and records ([`trim`]); a file shorter than its header counts (its last record
/// cut) cut to its last whole record, the count with it; an empty file, or one cut inside its
/// header (a process that died creating it), an empty recording. A file that is not a
/// recording at all is left as it is (reading it says so).
pub fn repair<T: Serialize + DeserializeOwned>(path: &Path) -> Result<(), RecordError> {
    let mut file = std::fs::OpenOptions::new().read(true).write(true).open(path).map_err(io_err(path))?;
    let size = file.metadata().map_err(io_err(path))?.len();
    let mut head = [0u8; HEADER];
    let got = std::io::Read::read(&mut file, &mut head).map_err(io_err(path))?;
    if (size as usize) < HEADER && MAGIC.starts_with(&head[..got.min(MAGIC.len())]) {
        return write_bin::<T>(path, &[]);
    }
    if head[..8] != MAGIC[..] {
        return Ok(());
    }
    let counted = u64::from_le_bytes(head[8..].try_into().unwrap_or_default());
    if counted <= size - HEADER as u64 {
        return trim(path);
    }
    // The records the file holds in whole: decoded up to the first that is cut.
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    let mut rest = &bytes[HEADER..];
    let mut whole = 0usize;
    while let Ok((_, used)) = bincode::serde::decode_from_slice::<T, _>(rest, BINCODE) {
        whole += used;
        rest = &rest[used..];
    }
    use std::os::unix::fs::FileExt;
    file.set_len((HEADER + whole) as u64).map_err(io_err(path))?;
    file.write_all_at(&(whole as u64).to_le_bytes(), 8).map_err(io_err(path))
}

/// Writes all `items` to a recording file (the same bytes a [`BinWriter`] leaves), whole or
/// not at all ([`atomic::write_with`]).
pub fn write_bin<T: Serialize>(path: &Path, items: &[T]) -> Result<(), RecordError> {
    let mut records = Vec::new();
    for x in items {
        bincode::serde::encode_into_std_write(x, &mut records, BINCODE)
            .map_err(|e| RecordError::Format { path: path.display().to_string(), reason: e.to_string() })?;
    }
    atomic::write_with(path, |file| {
        let mut out = BufWriter::new(file);
        out.write_all(&header(records.len()))?;
        out.write_all(&records)?;
        out.flush()
    })
}

/// Reads every record of a recording file, its magic and length checked: a file that is not a
/// recording, or whose records are cut short or do not decode, is an error naming the file and
/// the record. (A writer writes the header's count after the record, so even a writer killed
/// mid-record leaves a file that reads whole.)
pub fn read_bin<T: DeserializeOwned>(path: &Path) -> Result<Vec<T>, RecordError> {
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    let mut rest = payload(path, &bytes)?;
    let mut out = Vec::new();
    while !rest.is_empty() {
        match bincode::serde::decode_from_slice::<T, _>(rest, BINCODE) {
            Ok((item, used)) => {
                out.push(item);
                rest = &rest[used..];
            }
            Err(e) => {
                let what = match e {
                    bincode::error::DecodeError::UnexpectedEnd { .. } => "is cut short".to_string(),
                    e => format!("does not decode ({e})"),
                };
                let reason = format!("record {} (after {} good ones) {what}", out.len() + 1, out.len());
                return Err(RecordError::Format { path: path.display().to_string(), reason });
            }
        }
    }
    Ok(out)
}

/// The records of a recording file, read one at a time through a small buffer: memory that
/// does not grow with the run. The header is checked when the file is opened (a file that is
/// not a recording, or holds fewer bytes than its header counts, is refused then); a record
/// that is cut short or does not decode is an error naming the file and the record, as
/// [`read_bin`] says it.
pub struct Records<T> {
    reader: std::io::Take<File>,
    /// Bytes read and not yet decoded: `buf[pos..end]`.
    buf: Vec<u8>,
    pos: usize,
    end: usize,
    /// The reader has given every record byte.
    eof: bool,
    path: std::path::PathBuf,
    read: usize,
    failed: bool,
    _kind: std::marker::PhantomData<T>,
}

/// The records a recording file gains while its writer goes on, read from where the last look
/// stopped: what a live observer of a run reads (the header counts whole records only, so the
/// bytes up to its count always decode). A file not there yet, or without its header yet, has
/// nothing new; a restarted writer appends, so the count only grows.
#[derive(Debug)]
pub struct Tail<T> {
    path: std::path::PathBuf,
    /// Record bytes already decoded.
    read: u64,
    _kind: std::marker::PhantomData<T>,
}

impl<T: DeserializeOwned> Tail<T> {
    /// The tail of `path`, from its first record.
    pub fn new(path: &Path) -> Self {
        Tail { path: path.into(), read: 0, _kind: Default::default() }
    }

    /// The records written since the last call, in order.
    pub fn poll(&mut self) -> Result<Vec<T>, RecordError> {
        use std::io::{Read, Seek, SeekFrom};
        let mut file = match File::open(&self.path) {
            Ok(f) => f,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(e) => return Err(io_err(&self.path)(e)),
        };
        let Some(len) = recorded_len(&mut file).map_err(io_err(&self.path))? else { return Ok(Vec::new()) };
        let len = len as u64;
        if len <= self.read {
            return Ok(Vec::new());
        }
        let mut bytes = Vec::with_capacity((len - self.read) as usize);
        file.seek(SeekFrom::Start(HEADER as u64 + self.read)).map_err(io_err(&self.path))?;
        file.take(len - self.read).read_to_end(&mut bytes).map_err(io_err(&self.path))?;
        let mut out = Vec::new();
        let mut at = 0;
        while at < bytes.len() {
            let (item, used) = bincode::serde::decode_from_slice::<T, _>(&bytes[at..], BINCODE)
                .map_err(|e| RecordError::Format { path: self.path.display().to_string(), reason: e.to_string() })?;
            out.push(item);
            at += used;
        }
        self.read += at as u64;
        Ok(out)
    }
}

/// Bytes a [`Records`] reads at a time (it grows for a record longer than that).
const READ_BUFFER: usize = 1 << 16;

impl<T: DeserializeOwned> Records<T> {
    /// Opens `path` and checks its header.
    pub fn open(path: &Path) -> Result<Self, RecordError> {
        use std::io::Read;
        let mut file = File::open(path).map_err(io_err(path))?;
        let size = file.metadata().map_err(io_err(path))?.len();
        let mut head = Vec::with_capacity(HEADER);
        (&mut file).take(HEADER as u64).read_to_end(&mut head).map_err(io_err(path))?;
        let len = counted_len(path, &head, size.saturating_sub(HEADER as u64))?;
        Ok(Records {
            reader: file.take(len),
            buf: vec![0; READ_BUFFER],
            pos: 0,
            end: 0,
            eof: len == 0,
            path: path.into(),
            read: 0,
            failed: false,
            _kind: Default::default(),
        })
    }

    /// Moves what is left to the front and reads more after it (a bigger buffer when a record
    /// does not fit in it).
    fn refill(&mut self) -> std::io::Result<()> {
        use std::io::Read;
        self.buf.copy_within(self.pos..self.end, 0);
        self.end -= self.pos;
        self.pos = 0;
        if self.end == self.buf.len() {
            self.buf.resize(2 * self.buf.len(), 0);
        }
        while self.end < self.buf.len() {
            match self.reader.read(&mut self.buf[self.end..]) {
                Ok(0) => {
                    self.eof = true;
                    break;
                }
                Ok(n) => self.end += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }
}

impl<T: DeserializeOwned> Iterator for Records<T> {
    type Item = Result<T, RecordError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        loop {
            if self.pos == self.end && self.eof {
                return None;
            }
            // Decoding from a slice: the record bytes are read in large blocks, never a byte at
            // a time through a reader.
            match bincode::serde::decode_from_slice::<T, _>(&self.buf[self.pos..self.end], BINCODE) {
                Ok((item, used)) => {
                    self.pos += used;
                    self.read += 1;
                    return Some(Ok(item));
                }
                Err(bincode::error::DecodeError::UnexpectedEnd { .. }) if !self.eof => {
                    if let Err(e) = self.refill() {
                        self.failed = true;
                        return Some(Err(io_err(&self.path)(e)));
                    }
                }
                Err(e) => {
                    self.failed = true;
                    let what = match e {
                        bincode::error::DecodeError::UnexpectedEnd { .. } => "is cut short".to_string(),
                        e => format!("does not decode ({e})"),
                    };
                    let reason = format!("record {} (after {} good ones) {what}", self.read + 1, self.read);
                    return Some(Err(RecordError::Format { path: self.path.display().to_string(), reason }));
                }
            }
        }
    }
}

/// A CSV line builder with shortest round-trip float formatting.
struct Line {
    buf: Vec<u8>,
    ryu: ryu::Buffer,
}

impl Line {
    fn new(capacity: usize) -> Self {
        Line { buf: Vec::with_capacity(capacity), ryu: ryu::Buffer::new() }
    }
    fn f(&mut self, x: f64) {
        self.buf.extend_from_slice(self.ryu.format(x).as_bytes());
        self.buf.push(b',');
    }
    fn fs(&mut self, xs: &[f64]) {
        xs.iter().for_each(|x| self.f(*x));
    }
    fn u(&mut self, x: u64) {
        self.buf.extend_from_slice(x.to_string().as_bytes());
        self.buf.push(b',');
    }
    fn end(&mut self) {
        if self.buf.last() == Some(&b',') {
            self.buf.pop();
        }
        self.buf.push(b'\n');
    }
}

// The bytes of a row of each CSV view, upper estimates from real runs (a row's numbers are as
// long as their shortest round-trip text): the free-space check counts them
// (`room::disk_size`), `--csv auto` weighs the first two (`room::csv_size`).
/// Bytes of a vehicle state's row of states.csv (helix: 321 B).
pub const CSV_STATE_ROW: u64 = 330;
/// Bytes of a follower's row of `follower-<id>.csv`, without age columns (helix: 780 B).
pub const CSV_FOLLOWER_ROW: u64 = 800;
/// Bytes of an age column of a row of `follower-<id>.csv` (a comma and a time, s).
pub const CSV_AGE_COLUMN: u64 = 24;
/// Bytes of a row of events.csv (helix: 15 B).
pub const CSV_EVENT_ROW: u64 = 40;
/// Bytes of a row of thrusters.csv (helix with a thruster fault: 154 B).
pub const CSV_THRUSTER_ROW: u64 = 200;

/// Bytes a CSV writer holds before it writes them out: a large buffer for the few big files
/// (states, events), a small one for the per-follower files, of which a run may write 1024 at
/// once.
pub const CSV_BUFFER_LARGE: usize = 1 << 19;
/// See [`CSV_BUFFER_LARGE`].
pub const CSV_BUFFER_SMALL: usize = 1 << 15;

/// A CSV file written row by row, its text held in a buffer of a fixed size: memory that does
/// not grow with the file.
/// It is written to a temporary renamed over the file once complete ([`atomic::AtomicFile`]):
/// a view cut by a full disk leaves the one it replaced.
struct Csv {
    out: atomic::AtomicFile,
    line: Line,
    path: std::path::PathBuf,
    limit: usize,
}

impl Csv {
    fn create(path: &Path, header: &str, limit: usize) -> Result<Self, RecordError> {
        let out = atomic::AtomicFile::create(path)?;
        let mut line = Line::new(limit + 4096);
        line.buf.extend_from_slice(header.as_bytes());
        line.buf.push(b'\n');
        Ok(Csv { out, line, path: path.into(), limit })
    }
    /// Ends the row the line holds, writing the buffer out when it is full.
    fn end_row(&mut self) -> Result<(), RecordError> {
        self.line.end();
        if self.line.buf.len() > self.limit { self.flush() } else { Ok(()) }
    }
    fn flush(&mut self) -> Result<(), RecordError> {
        self.out.file().write_all(&self.line.buf).map_err(io_err(&self.path))?;
        self.line.buf.clear();
        Ok(())
    }
    fn finish(mut self) -> Result<(), RecordError> {
        self.flush()?;
        self.out.commit().map(drop)
    }
}

/// `states.csv`, row by row: t, vehicle, alive, η, ν and the true disturbance f.
pub struct StatesCsv {
    csv: Csv,
    dt: f64,
}

impl StatesCsv {
    /// Creates the file and writes its header; `dt` is the sample period, s.
    pub fn create(path: &Path, dt: f64) -> Result<Self, RecordError> {
        let header = "t,vehicle,alive,x,y,z,phi,theta,psi,u,v,w,p,q,r,f_u,f_v,f_w,f_p,f_q,f_r";
        Ok(StatesCsv { csv: Csv::create(path, header, CSV_BUFFER_LARGE)?, dt })
    }
    /// One state.
    pub fn push(&mut self, s: &StateSample) -> Result<(), RecordError> {
        let l = &mut self.csv.line;
        l.f(s.step as f64 * self.dt);
        l.u(s.id as u64);
        l.u(s.alive as u64);
        l.fs(&s.eta);
        l.fs(&s.nu);
        l.fs(&s.disturbance);
        self.csv.end_row()
    }
    /// Writes what is buffered and closes the file.
    pub fn finish(self) -> Result<(), RecordError> {
        self.csv.finish()
    }
}

/// `follower-<i>.csv`, row by row: t, η̃, ν̃, f̂, γ̂, τ̄, τ, T, event flag, sequence number; in runs
/// whose links are not ideal, then `age_s_<j>` for each neighbour j in edge order: the age of
/// j's state the follower used at that sample, s (a multiple of dt; empty if not recorded).
pub struct FollowerCsv {
    csv: Csv,
    dt: f64,
    ages: usize,
}

impl FollowerCsv {
    /// Creates the file and writes its header; `ages`: the neighbours whose age columns it has
    /// (edge order), `None` for a run whose links are ideal.
    pub fn create(path: &Path, dt: f64, ages: Option<&[u32]>) -> Result<Self, RecordError> {
        let mut header = "t,eta_tilde_x,eta_tilde_y,eta_tilde_z,eta_tilde_phi,eta_tilde_theta,eta_tilde_psi,\
nu_tilde_u,nu_tilde_v,nu_tilde_w,nu_tilde_p,nu_tilde_q,nu_tilde_r,\
f_hat_u,f_hat_v,f_hat_w,f_hat_p,f_hat_q,f_hat_r,gamma_hat,\
tau_bar_x,tau_bar_y,tau_bar_z,tau_bar_k,tau_bar_m,tau_bar_n,tau_x,tau_y,tau_z,tau_k,tau_m,tau_n,\
thrust_1,thrust_2,thrust_3,thrust_4,thrust_5,thrust_6,thrust_7,thrust_8,event,seq"
            .to_string();
        if let Some(neighbours) = ages {
            header += &neighbours.iter().map(|j| format!(",age_s_{j}")).collect::<String>();
        }
        let columns = ages.map_or(0, <[u32]>::len);
        Ok(FollowerCsv { csv: Csv::create(path, &header, CSV_BUFFER_SMALL)?, dt, ages: columns })
    }
    /// One sample, with the ages (in samples) of its neighbours' states, one per age column
    /// (`None`: not recorded; ignored in a file without age columns).
    pub fn push(&mut self, s: &FollowerSample, ages: &[Option<u64>]) -> Result<(), RecordError> {
        let dt = self.dt;
        let l = &mut self.csv.line;
        l.f(s.step as f64 * dt);
        l.fs(&s.eta_tilde);
        l.fs(&s.nu_tilde);
        l.fs(&s.f_hat);
        l.f(s.gamma_hat);
        l.fs(&s.tau_bar);
        l.fs(&s.tau);
        l.fs(&s.thrust);
        l.u(s.event as u64);
        l.u(s.seq);
        for m in 0..self.ages {
            match ages.get(m).copied().flatten() {
                Some(age) => l.f(age as f64 * dt),
                None => l.buf.push(b','),
            }
        }
        self.csv.end_row()
    }
    /// Writes what is buffered and closes the file.
    pub fn finish(self) -> Result<(), RecordError> {
        self.csv.finish()
    }
}

/// `events.csv`, row by row: t, follower, seq, interval since the follower's previous event
/// (empty for the first command of a process, seq 1: see [`intervals`]).
pub struct EventsCsv {
    csv: Csv,
    dt: f64,
    last: std::collections::BTreeMap<u32, u64>,
}

impl EventsCsv {
    /// Creates the file and writes its header.
    pub fn create(path: &Path, dt: f64) -> Result<Self, RecordError> {
        let csv = Csv::create(path, "t,follower,seq,interval", CSV_BUFFER_LARGE)?;
        Ok(EventsCsv { csv, dt, last: Default::default() })
    }
    /// One event (events in (step, follower) order).
    pub fn push(&mut self, e: &EventRow) -> Result<(), RecordError> {
        let dt = self.dt;
        let l = &mut self.csv.line;
        l.f(e.step as f64 * dt);
        l.u(e.follower as u64);
        l.u(e.seq);
        match self.last.insert(e.follower, e.step) {
            Some(prev) if e.seq != 1 => l.f((e.step - prev) as f64 * dt),
            _ => l.buf.push(b','),
        }
        self.csv.end_row()
    }
    /// Writes what is buffered and closes the file.
    pub fn finish(self) -> Result<(), RecordError> {
        self.csv.finish()
    }
}

/// `thrusters.csv`, row by row: t, follower and the applied force of each of the eight
/// thrusters, N.
pub struct ThrustersCsv {
    csv: Csv,
    dt: f64,
}

impl ThrustersCsv {
    /// Creates the file and writes its header.
    pub fn create(path: &Path, dt: f64) -> Result<Self, RecordError> {
        Ok(ThrustersCsv { csv: Csv::create(path, "t,follower,T1,T2,T3,T4,T5,T6,T7,T8", CSV_BUFFER_LARGE)?, dt })
    }
    /// One follower's applied forces over one sample.
    pub fn push(&mut self, r: &ThrustRow) -> Result<(), RecordError> {
        let l = &mut self.csv.line;
        l.f(r.step as f64 * self.dt);
        l.u(r.follower as u64);
        l.fs(&r.applied);
        self.csv.end_row()
    }
    /// Writes what is buffered and closes the file.
    pub fn finish(self) -> Result<(), RecordError> {
        self.csv.finish()
    }
}

/// Inter-event intervals of one follower's events, given in time order as (step, seq): for
/// every event but the first of a process, (its step, the time since the previous event, s).
/// A restarted process numbers its commands from 1 again, so the dead time before it is not
/// taken for an interval of the trigger.
///
/// ```
/// let events = [(0, 1), (3, 2), (10, 3), (400, 1), (402, 2)];
/// let i: Vec<(u64, f64)> = muv_output::record::intervals(0.5, events);
/// assert_eq!(i, vec![(3, 1.5), (10, 3.5), (402, 1.0)]);
/// ```
pub fn intervals(dt: f64, events: impl IntoIterator<Item = (u64, u64)>) -> Vec<(u64, f64)> {
    let mut out = Vec::new();
    let mut prev: Option<u64> = None;
    for (step, seq) in events {
        if let Some(p) = prev
            && seq != 1
        {
            out.push((step, (step - p) as f64 * dt));
        }
        prev = Some(step);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each record size at most is the encoding of a record whose integers are at their largest.
    #[test]
    fn the_largest_records_take_the_bytes_reserved_for_them() {
        let state = StateSample {
            step: u64::MAX,
            id: u32::MAX,
            alive: true,
            eta: [1.0; 6],
            nu: [1.0; 6],
            eta_dot: [1.0; 6],
            disturbance: [1.0; 6],
        };
        assert_eq!(encoded_len(&state).unwrap(), STATE_RECORD_MAX);
        let sample = FollowerSample {
            step: u64::MAX,
            eta_tilde: [1.0; 6],
            nu_tilde: [1.0; 6],
            f_hat: [1.0; 6],
            gamma_hat: 1.0,
            chi_c: [1.0; 6],
            tau_bar: [1.0; 6],
            tau: [1.0; 6],
            thrust: [1.0; 8],
            event: true,
            seq: u64::MAX,
        };
        assert_eq!(encoded_len(&sample).unwrap(), FOLLOWER_RECORD_MAX);
        let event = EventRow { step: u64::MAX, follower: u32::MAX, seq: u64::MAX };
        assert_eq!(encoded_len(&event).unwrap(), EVENT_RECORD_MAX);
        let thrust = ThrustRow { step: u64::MAX, follower: u32::MAX, applied: [1.0; 8] };
        assert_eq!(encoded_len(&thrust).unwrap(), THRUST_RECORD_MAX);
        let link =
            LinkSample { step: u64::MAX, from: u32::MAX, to: u32::MAX, sent: true, delivered: u32::MAX, age: u64::MAX };
        assert_eq!(encoded_len(&link).unwrap(), LINK_RECORD_MAX);
    }

    /// A recording whose last record was cut (its file shorter than its header counts), or that
    /// is empty, reads whole once repaired: the records before the cut, or none.
    #[test]
    fn a_cut_recording_is_repaired_to_its_whole_records() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("events.bin");
        let rows: Vec<EventRow> = (0..50).map(|k| EventRow { step: k, follower: 1, seq: k + 1 }).collect();
        write_bin(&path, &rows).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 1]).unwrap();
        assert!(read_bin::<EventRow>(&path).is_err());
        repair::<EventRow>(&path).unwrap();
        assert_eq!(read_bin::<EventRow>(&path).unwrap(), rows[..49]);
        std::fs::write(&path, b"").unwrap();
        repair::<EventRow>(&path).unwrap();
        assert_eq!(read_bin::<EventRow>(&path).unwrap(), Vec::<EventRow>::new());
        // Not a recording: left for the reader to name.
        std::fs::write(&path, b"P6 an image").unwrap();
        repair::<EventRow>(&path).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"P6 an image");
    }
}
