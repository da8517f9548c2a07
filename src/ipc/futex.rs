//! The futex wake-ups of a lockstep run: four 32-bit words in one page of shared memory that
//! every process of the run maps (`/dev/shm/<prefix>lockstep.futex`, so [`remove_run_files`]
//! takes it with the rest of the run), waited on and woken with `futex(2)`.
//!
//! Only the *wake-ups* live here. The data (states, step-dones, commands) stays in iceoryx2
//! samples, and a process never trusts a wake-up for a step number: the samples decide, so a
//! spurious wake-up (a signal, a stray `FUTEX_WAKE`, a word bumped with nothing behind it) or a
//! coalesced one (two announcements seen as one) only makes the caller look again. What this
//! module must guarantee is the converse: **no lost wake-up**. Both waits below sleep only
//! while the word still holds the value the caller saw *before* it looked at the samples, so a
//! change after the look makes `FUTEX_WAIT` return at once (`EAGAIN`).
//!
//! Why a futex and not iceoryx2's events: iceoryx2 0.10's `ipc::Service` events are Unix
//! datagram sockets, and a blocking wait on one costs 7 system calls (docs/runtime.md §3, "Wake-ups");
//! a futex wait costs one, and one `FUTEX_WAKE` wakes every follower. Its semaphore-backed
//! events need a service type of our own built on semi-internal traits and poll in `timed_wait`.
//! The system calls go through `rustix::thread::futex` (safe wrappers); the two `unsafe` blocks of
//! this module are the mapping of the page ([`FutexPage::open`]) and its view as atomics
//! ([`FutexPage::words`]).
//!
//! Liveness is not this module's business: a process that dies while others wait on a word just
//! never wakes them, and every wait has a deadline after which the caller asks iceoryx2's node
//! monitoring (as with the sockets). Nothing here can hang: every `FUTEX_WAIT` has a timeout.
//!
//! [`remove_run_files`]: super::remove_run_files

use std::fs::OpenOptions;
use std::os::unix::fs::OpenOptionsExt;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU32, Ordering::SeqCst};
use std::time::{Duration, Instant};

use memmap2::MmapMut;
use rustix::io::Errno;
use rustix::thread::futex;

use super::error::{IpcError, Result};
use super::run_id::{RunId, SHM_DIR};

/// Written into the first word by whoever maps the page first: a page of another layout (or of
/// another program that happened to use the name) is refused rather than misread.
const MAGIC: u32 = u32::from_le_bytes(*b"MUW1");

/// Bytes mapped: one page, far more than the words need, so that the mapping is page-aligned
/// and no other data shares its cache lines.
const PAGE: u64 = 4096;

/// The layout of the page. `#[repr(C)]`, every field a 32-bit word (`futex(2)` works on aligned
/// u32 only); the physics' and the followers' words are on different cache lines, since one
/// side writes each.
#[repr(C)]
struct Words {
    magic: AtomicU32,
    /// Physics → followers: bumped once per announcement (states of a step, or a control
    /// message); followers wait on it.
    announced: AtomicU32,
    /// Bumped with `announced` for a control message only, so that a follower can tell.
    control: AtomicU32,
    /// Set (with `announced` bumped) when the physics closes its end: followers stop waiting
    /// at once, as a dropped socket notifier tells them. A killed physics never sets it; its
    /// followers find it dead by their silence timeout and node liveness.
    gone: AtomicU32,
    _pad: [u32; 12],
    /// Followers → physics: bumped once per step-done sample published; the physics waits on it.
    done: AtomicU32,
    /// The value of `done` at which the physics wants to be woken (set before it sleeps): only
    /// the follower whose bump reaches it makes the `FUTEX_WAKE`, so the physics is woken once
    /// per sample, not once per follower.
    wake_at: AtomicU32,
}

const _: () = assert!(std::mem::size_of::<Words>() as u64 <= PAGE);

/// "Every waiter" for `FUTEX_WAKE`: the kernel reads the count as a C `int`, so `u32::MAX`
/// would be -1 and wake only one.
const ALL: u32 = i32::MAX as u32;
const _: () = assert!(std::mem::offset_of!(Words, done) == 64);

/// A run's wake-up page, mapped. Cheap to open; every process of the run opens its own.
#[derive(Debug)]
pub struct FutexPage {
    map: MmapMut,
    path: PathBuf,
}

/// What a follower saw last of the physics' words; a wait returns when they move.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Seen {
    announced: u32,
    control: u32,
}

/// What a wait on the announcements found.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Announced {
    /// At least one announcement since the last wait (several coalesce into one).
    pub any: bool,
    /// At least one of them was a control message.
    pub control: bool,
    /// The physics closed its end of the lockstep.
    pub gone: bool,
}

impl FutexPage {
    /// The page's file for run `run`.
    pub fn path(run: &RunId) -> PathBuf {
        PathBuf::from(SHM_DIR).join(format!("{}lockstep.futex", run.prefix()))
    }

    /// Opens the run's page, creating it (zeroed) if this process is the first: physics and
    /// followers start in any order. Two creators at once are harmless: `O_CREAT` without
    /// `O_EXCL` opens the same file, and extending it to one page twice leaves it as it is.
    pub fn open(run: &RunId) -> Result<Self> {
        let path = Self::path(run);
        let io = |op| {
            let path = path.clone();
            move |source| IpcError::Io { op, path, source }
        };
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .mode(0o600)
            .open(&path)
            .map_err(io("open"))?;
        if file.metadata().map_err(io("stat"))?.len() < PAGE {
            file.set_len(PAGE).map_err(io("extend"))?;
        }
        // SAFETY: the mapping is of a file only the processes of this run use, and it is only
        // ever accessed through atomics (`words`), so other processes writing it concurrently
        // is the point, not a data race. The file is never shrunk while mapped (only removed,
        // which keeps the mapping valid).
        let map = unsafe { MmapMut::map_mut(&file) }.map_err(io("map"))?;
        let page = FutexPage { map, path };
        match page.words().magic.compare_exchange(0, MAGIC, SeqCst, SeqCst) {
            Ok(_) => Ok(page),
            Err(found) if found == MAGIC => Ok(page),
            Err(found) => Err(IpcError::ForeignWakeupPage { path: page.path, found }),
        }
    }

    fn words(&self) -> &Words {
        // SAFETY: the map is PAGE bytes, page-aligned (mmap), and `Words` (u32 atomics only,
        // alignment 4) fits in it (checked at compile time above). Every bit pattern is a valid
        // AtomicU32, and the page is accessed only through these atomics, by every process.
        unsafe { &*self.map.as_ptr().cast::<Words>() }
    }

    // --- physics → followers ------------------------------------------------------------

    /// The physics: the states of a step are published (call after the last one was sent).
    /// One `FUTEX_WAKE` reaches every waiting follower. Returns how many were woken.
    pub fn announce(&self) -> Result<usize> {
        let w = self.words();
        w.announced.fetch_add(1, SeqCst);
        wake(&w.announced, ALL)
    }

    /// The physics: a control message is published.
    pub fn announce_control(&self) -> Result<usize> {
        let w = self.words();
        w.control.fetch_add(1, SeqCst);
        w.announced.fetch_add(1, SeqCst);
        wake(&w.announced, ALL)
    }

    /// The physics: its end of the lockstep is closed (it is dropping its ports); wakes every
    /// follower, which then stops waiting.
    pub fn close(&self) -> Result<usize> {
        let w = self.words();
        w.gone.store(1, SeqCst);
        w.announced.fetch_add(1, SeqCst);
        wake(&w.announced, ALL)
    }

    /// The announcements as they stand: a follower takes this before its first wait, so that
    /// only what comes later wakes it (what came before is in the samples' history anyway).
    pub fn seen(&self) -> Seen {
        let w = self.words();
        Seen { announced: w.announced.load(SeqCst), control: w.control.load(SeqCst) }
    }

    /// A follower: returns when the announcements moved past `seen` (updating it), or after
    /// `timeout`, spinning first for up to `spin` (0: block at once). A spurious wake-up
    /// before the timeout just waits again for the time that is left.
    pub fn wait_announced(&self, seen: &mut Seen, timeout: Duration, spin: Duration) -> Result<Announced> {
        let w = self.words();
        let deadline = Instant::now() + timeout;
        let moved = |seen: &mut Seen| {
            let now = self.seen();
            (now.announced != seen.announced).then(|| {
                let gone = self.words().gone.load(SeqCst) != 0;
                let got = Announced { any: true, control: now.control != seen.control, gone };
                *seen = now;
                got
            })
        };
        if let Some(got) = spin_until(spin, deadline, || moved(seen)) {
            return Ok(got);
        }
        loop {
            if let Some(got) = moved(seen) {
                return Ok(got);
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(Announced::default());
            }
            // Sleeps only while `announced` is still what `moved` just compared with.
            wait(&w.announced, seen.announced, deadline - now)?;
        }
    }

    // --- followers → physics ------------------------------------------------------------

    /// A follower: its step-done sample is published (call after the send). Wakes the
    /// physics if this bump is the one it waits for.
    pub fn arrive(&self) -> Result<()> {
        let w = self.words();
        let now = w.done.fetch_add(1, SeqCst).wrapping_add(1);
        if now == w.wake_at.load(SeqCst) {
            wake(&w.done, 1)?;
        }
        Ok(())
    }

    /// The physics: the arrivals as they stand. Take this *before* reading the step-done
    /// samples, then [`wait_arrivals`](Self::wait_arrivals) with it.
    pub fn arrivals(&self) -> u32 {
        self.words().done.load(SeqCst)
    }

    /// The physics, after reading the samples and still missing `missing` followers: sleeps
    /// until `missing` more arrivals than `seen`, any arrival since `seen` was taken (then it
    /// returns at once), or `deadline`. Returns early on a spurious wake-up; the caller reads
    /// the samples again either way.
    ///
    /// Why no wake-up is lost: the pending followers bump `done` only after `seen` was read
    /// (a bump visible earlier has its sample visible too), so `done` goes through
    /// `seen + missing` exactly once after that; `wake_at` is stored before `done` is checked
    /// again, so the follower making that bump either sees `wake_at` (and wakes us) or bumped
    /// before the check (and we do not sleep).
    pub fn wait_arrivals(&self, seen: u32, missing: usize, deadline: Instant, spin: Duration) -> Result<()> {
        let w = self.words();
        if spin_until(spin, deadline, || (w.done.load(SeqCst) != seen).then_some(())).is_some() {
            return Ok(());
        }
        w.wake_at.store(seen.wrapping_add(missing as u32), SeqCst);
        if w.done.load(SeqCst) != seen {
            return Ok(());
        }
        let now = Instant::now();
        if now < deadline {
            wait(&w.done, seen, deadline - now)?;
        }
        Ok(())
    }

    /// A wake-up with nothing behind it on both words (the torture test's noise): the
    /// announcements move, so followers look at their samples and find nothing new, and the
    /// physics is woken as if a follower had arrived.
    pub fn spurious(&self) -> Result<()> {
        let w = self.words();
        w.announced.fetch_add(1, SeqCst);
        wake(&w.announced, ALL)?;
        w.done.fetch_add(1, SeqCst);
        wake(&w.done, ALL)?;
        Ok(())
    }
}

/// Spins (no system call, `spin_loop` hints) for up to `spin` or until `deadline`, until
/// `ready` gives a value. `spin` zero: no spinning at all (the default: on a machine with
/// fewer cores than processes a spinner steals the time slice of the process it waits for).
fn spin_until<T>(spin: Duration, deadline: Instant, mut ready: impl FnMut() -> Option<T>) -> Option<T> {
    if spin.is_zero() {
        return None;
    }
    let until = (Instant::now() + spin).min(deadline);
    loop {
        if let Some(v) = ready() {
            return Some(v);
        }
        if Instant::now() >= until {
            return None;
        }
        for _ in 0..64 {
            std::hint::spin_loop();
        }
    }
}

/// `FUTEX_WAIT` on a shared (not process-private) word while it holds `expected`, for at most
/// `timeout`. A changed word (`EAGAIN`), a signal (`EINTR`) and the timeout are all normal
/// returns: the caller looks again.
fn wait(word: &AtomicU32, expected: u32, timeout: Duration) -> Result<()> {
    let ts = futex::Timespec { tv_sec: timeout.as_secs() as i64, tv_nsec: i64::from(timeout.subsec_nanos()) };
    match futex::wait(word, futex::Flags::empty(), expected, Some(&ts)) {
        Ok(()) | Err(Errno::AGAIN | Errno::INTR | Errno::TIMEDOUT) => Ok(()),
        Err(e) => Err(IpcError::Futex { op: "wait", source: e.into() }),
    }
}

/// `FUTEX_WAKE` of up to `n` waiters of a shared word.
fn wake(word: &AtomicU32, n: u32) -> Result<usize> {
    futex::wake(word, futex::Flags::empty(), n).map_err(|e| IpcError::Futex { op: "wake", source: e.into() })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn page() -> (RunId, FutexPage) {
        let run = RunId::generate();
        let page = FutexPage::open(&run).expect("open page");
        (run, page)
    }

    #[test]
    fn announcements_wake_and_coalesce() {
        let (run, p) = page();
        let q = FutexPage::open(&run).expect("second mapping");
        let mut seen = q.seen();
        let got = q.wait_announced(&mut seen, Duration::from_millis(1), Duration::ZERO).expect("wait");
        assert!(!got.any, "nothing announced yet");
        p.announce().expect("announce");
        p.announce_control().expect("control");
        let got = q.wait_announced(&mut seen, Duration::from_secs(1), Duration::ZERO).expect("wait");
        assert_eq!(got, Announced { any: true, control: true, gone: false }, "two announcements seen as one");
        p.close().expect("close");
        let got = q.wait_announced(&mut seen, Duration::from_secs(1), Duration::ZERO).expect("wait");
        assert!(got.gone);
        let got = q.wait_announced(&mut seen, Duration::from_millis(1), Duration::ZERO).expect("wait");
        assert!(!got.any);
        std::fs::remove_file(FutexPage::path(&run)).expect("remove");
    }

    #[test]
    fn a_waiting_physics_is_woken_by_the_last_arrival() {
        let (run, p) = page();
        let seen = p.arrivals();
        let t = std::thread::spawn(move || {
            let f = FutexPage::open(&run).expect("open");
            for _ in 0..3 {
                std::thread::sleep(Duration::from_millis(5));
                f.arrive().expect("arrive");
            }
            run
        });
        let start = Instant::now();
        let deadline = start + Duration::from_secs(5);
        while p.arrivals().wrapping_sub(seen) < 3 {
            p.wait_arrivals(p.arrivals(), 3 - p.arrivals().wrapping_sub(seen) as usize, deadline, Duration::ZERO)
                .expect("wait");
        }
        assert!(start.elapsed() < Duration::from_secs(2), "woken, not timed out");
        let run = t.join().expect("thread");
        std::fs::remove_file(FutexPage::path(&run)).expect("remove");
    }

    #[test]
    fn a_foreign_page_is_refused() {
        let run = RunId::generate();
        std::fs::write(FutexPage::path(&run), [0xffu8; 4096]).expect("write");
        assert!(matches!(FutexPage::open(&run), Err(IpcError::ForeignWakeupPage { .. })));
        std::fs::remove_file(FutexPage::path(&run)).expect("remove");
    }
}
