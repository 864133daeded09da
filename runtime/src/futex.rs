//! Futex words in shared memory: the kernel's cheapest cross-process wake-up.
//!
//! A [`SharedSegment`] is a small POSIX shared-memory object (`/dev/shm/<name>`, 0600) mapped
//! by every process that opens it by name; a futex on a word in it is keyed by the object's page,
//! so a `FUTEX_WAKE` in one process wakes a `FUTEX_WAIT` in another. iceoryx2 0.10's event is a
//! Unix datagram socket (a `sendto` per listener, a socket wake-up, then `ppoll` and `recv`);
//! [`wait`] and [`wake_all`] are one system call each, and none at all on the writer's side
//! when nobody sleeps ([`WakeWord`]).
//!
//! The calls are rustix's (`rustix::thread::futex`): a safe API on `&AtomicU32`, no `libc`
//! varargs `syscall`.

use rustix::fs::Mode;
use rustix::io::Errno;
use rustix::mm::{MapFlags, ProtFlags};
use rustix::shm::OFlags;
use rustix::thread::futex;
use std::ptr::NonNull;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

/// A shared-memory object mapped read-write into this process.
#[derive(Debug)]
pub struct SharedSegment {
    base: NonNull<u8>,
    len: usize,
}

// SAFETY: the mapping is plain shared memory, shared with other processes anyway; it is only
// touched through atomics and the caller-ordered copies of `write_at` / `read_at`.
#[allow(unsafe_code)]
unsafe impl Send for SharedSegment {}
// SAFETY: as for `Send`.
#[allow(unsafe_code)]
unsafe impl Sync for SharedSegment {}

impl SharedSegment {
    /// Opens (creating it if need be) the object `name` (no `/`; it lives in `/dev/shm`) of at
    /// least `len` bytes. Every process of one object must ask for the same `len`.
    #[allow(unsafe_code)] // mmap of a descriptor we own, unmapped in Drop
    pub fn open(name: &str, len: usize) -> Result<Self, Errno> {
        let len = len.max(size_of::<u64>());
        let fd = rustix::shm::open(
            format!("/{name}").as_str(),
            OFlags::CREATE | OFlags::RDWR,
            Mode::RUSR | Mode::WUSR,
        )?;
        // Growing to the same length is a no-op for the second process; a new object is zeros.
        rustix::fs::ftruncate(&fd, len as u64)?;
        // SAFETY: a fresh shared mapping of `len` bytes of an object at least that long.
        let ptr = unsafe {
            rustix::mm::mmap(
                std::ptr::null_mut(),
                len,
                ProtFlags::READ | ProtFlags::WRITE,
                MapFlags::SHARED,
                &fd,
                0,
            )?
        };
        let base = NonNull::new(ptr.cast::<u8>()).ok_or(Errno::NOMEM)?;
        Ok(Self { base, len })
    }

    /// Removes the object `name` (the mappings stay valid until dropped).
    pub fn unlink(name: &str) -> Result<(), Errno> {
        rustix::shm::unlink(format!("/{name}").as_str())
    }

    /// The `index`th 32-bit word (a futex word: aligned, since the mapping is page-aligned).
    #[allow(unsafe_code)]
    pub fn word(&self, index: usize) -> &AtomicU32 {
        assert!((index + 1) * 4 <= self.len, "word {index} beyond a segment of {} bytes", self.len);
        // SAFETY: in bounds, 4-aligned, and only ever accessed atomically.
        unsafe { AtomicU32::from_ptr(self.base.as_ptr().add(index * 4).cast()) }
    }

    /// Copies `bytes` into the segment at `offset`. The caller orders it before the other
    /// side's read (a Release store of a word the reader loads with Acquire first).
    #[allow(unsafe_code)]
    pub fn write_at(&self, offset: usize, bytes: &[u8]) {
        assert!(offset + bytes.len() <= self.len, "a write beyond the segment");
        // SAFETY: in bounds; no reader looks at these bytes until the caller's Release store.
        unsafe { std::ptr::copy_nonoverlapping(bytes.as_ptr(), self.base.as_ptr().add(offset), bytes.len()) }
    }

    /// Copies bytes of the segment at `offset` into `out` (after an Acquire load of the word
    /// that published them).
    #[allow(unsafe_code)]
    pub fn read_at(&self, offset: usize, out: &mut [u8]) {
        assert!(offset + out.len() <= self.len, "a read beyond the segment");
        // SAFETY: in bounds; the writer does not touch these bytes until it is answered.
        unsafe { std::ptr::copy_nonoverlapping(self.base.as_ptr().add(offset), out.as_mut_ptr(), out.len()) }
    }
}

impl Drop for SharedSegment {
    #[allow(unsafe_code)]
    fn drop(&mut self) {
        // SAFETY: our own mapping, no reference into it outlives `self`.
        let _ = unsafe { rustix::mm::munmap(self.base.as_ptr().cast(), self.len) };
    }
}

/// How [`wait`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Waited {
    /// A wake, or the word was no longer `seen` when the kernel looked.
    Woken,
    /// The time-out passed.
    TimedOut,
    /// A signal ended the wait.
    Interrupted,
}

/// Sleeps while `word` holds `seen`, for at most `timeout` (a high-resolution timer on
/// CLOCK_MONOTONIC, the thread's timer slack applied).
pub fn wait(word: &AtomicU32, seen: u32, timeout: Duration) -> Result<Waited, Errno> {
    let timeout = futex::Timespec {
        tv_sec: timeout.as_secs().min(i64::MAX as u64) as i64,
        tv_nsec: i64::from(timeout.subsec_nanos()),
    };
    match futex::wait(word, futex::Flags::empty(), seen, Some(&timeout)) {
        Ok(()) | Err(Errno::AGAIN) => Ok(Waited::Woken),
        Err(Errno::TIMEDOUT) => Ok(Waited::TimedOut),
        Err(Errno::INTR) => Ok(Waited::Interrupted),
        Err(e) => Err(e),
    }
}

/// Wakes every thread sleeping on `word`; how many were woken.
pub fn wake_all(word: &AtomicU32) -> Result<usize, Errno> {
    futex::wake(word, futex::Flags::empty(), i32::MAX as u32)
}

/// A stream's wake-up: a sequence word the writer bumps after each sample and a count of
/// sleeping readers beside it (two words of a [`SharedSegment`]).
///
/// No lost wake-up: the reader reads the sequence, looks for a sample, counts itself as a
/// sleeper and sleeps only while the sequence is unchanged; the writer publishes, bumps the
/// sequence, then wakes only if it sees a sleeper. All four steps are SeqCst, so a writer that
/// sees no sleeper bumped the sequence before the reader counted itself, and the kernel's
/// check of the word then sends the reader back at once.
#[derive(Debug)]
pub struct WakeWord {
    segment: SharedSegment,
}

const SEQUENCE: usize = 0;
const SLEEPERS: usize = 1;

impl WakeWord {
    /// The wake-up kept in `segment`'s first two words.
    pub fn new(segment: SharedSegment) -> Self {
        Self { segment }
    }

    /// The sequence, read before a reader looks for a sample.
    pub fn sequence(&self) -> u32 {
        self.segment.word(SEQUENCE).load(Ordering::SeqCst)
    }

    /// The writer's side, after its sample is published: wakes the sleepers, if any (no system
    /// call otherwise).
    pub fn published(&self) -> Result<(), Errno> {
        self.segment.word(SEQUENCE).fetch_add(1, Ordering::SeqCst);
        if self.segment.word(SLEEPERS).load(Ordering::SeqCst) > 0 {
            wake_all(self.segment.word(SEQUENCE))?;
        }
        Ok(())
    }

    /// The reader's side: sleeps until the sequence moves on from `seen` (read before the
    /// reader last found nothing), for at most `timeout`.
    pub fn sleep(&self, seen: u32, timeout: Duration) -> Result<Waited, Errno> {
        let sleepers = self.segment.word(SLEEPERS);
        sleepers.fetch_add(1, Ordering::SeqCst);
        let waited = wait(self.segment.word(SEQUENCE), seen, timeout);
        sleepers.fetch_sub(1, Ordering::SeqCst);
        waited
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn name(tag: &str) -> String {
        format!("xneck-futex-test-{}-{tag}", std::process::id())
    }

    #[test]
    fn a_sleeper_is_woken_by_a_writer_of_another_mapping_and_times_out_without_one() {
        let n = name("wake");
        let reader = WakeWord::new(SharedSegment::open(&n, 64).unwrap());
        let writer = WakeWord::new(SharedSegment::open(&n, 64).unwrap());
        SharedSegment::unlink(&n).unwrap();
        let seen = reader.sequence();
        assert_eq!(reader.sleep(seen, Duration::from_millis(1)).unwrap(), Waited::TimedOut);
        std::thread::scope(|s| {
            let woken = s.spawn(|| reader.sleep(seen, Duration::from_secs(10)).unwrap());
            // The writer wakes only a counted sleeper: wait until the reader is one.
            while writer.segment.word(SLEEPERS).load(Ordering::SeqCst) == 0 {
                std::thread::yield_now();
            }
            writer.published().unwrap();
            assert_eq!(woken.join().unwrap(), Waited::Woken);
        });
        assert_eq!(reader.sequence(), seen.wrapping_add(1));
        // A sequence that moved on before the sleep returns at once.
        assert_eq!(reader.sleep(seen, Duration::from_secs(10)).unwrap(), Waited::Woken);
    }

    #[test]
    fn bytes_written_by_one_mapping_are_read_by_another() {
        let n = name("bytes");
        let a = SharedSegment::open(&n, 4096).unwrap();
        let b = SharedSegment::open(&n, 4096).unwrap();
        SharedSegment::unlink(&n).unwrap();
        a.write_at(100, b"tendon");
        let mut out = [0u8; 6];
        b.read_at(100, &mut out);
        assert_eq!(&out, b"tendon");
    }
}
