//! Wake-ups across threads without locks: a futex [`Doorbell`] that lets the resting control
//! thread sleep to an absolute deadline and be woken earlier by the ingress, and an eventfd
//! [`TaskBell`] that lets the control thread wake a tokio task (the RTDE link when a rest ends,
//! the daemon's supervision loop when the supervisor state changes).
//!
//! Both cost nothing while nobody sleeps on them: [`Doorbell::ring`] makes a system call only
//! when the sleeper has armed it, and [`TaskBell::ring`] is rung only on the rare transition out
//! of rest. Neither takes a user-space lock, so the control thread may ring and wait on them.
//!
//! Doorbell protocol (no lost wake-up): the sleeper calls [`Doorbell::arm`], then checks for
//! pending work, then [`Doorbell::wait_until`]. The ringer publishes its work, then calls
//! [`Doorbell::ring`]. Both sides order their store before their load with a SeqCst fence, so
//! either the sleeper sees the work or the ringer sees the armed bell; a ring that comes between
//! the check and the wait leaves the word at 1 and the futex wait returns at once.

use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering, fence};

/// How a wait ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// The deadline was reached.
    Deadline,
    /// Someone rang before the deadline.
    Rung,
}

/// A futex-backed wake-up for one sleeping thread.
#[derive(Debug, Default)]
pub struct Doorbell {
    /// 0: nobody rang since [`Self::arm`]; 1: rung.
    word: AtomicU32,
    armed: AtomicBool,
    rings: AtomicU64,
}

impl Doorbell {
    pub fn new() -> Self {
        Self::default()
    }

    /// The sleeper's first step: from here on a ring wakes it. Check for pending work after it.
    pub fn arm(&self) {
        self.word.store(0, Ordering::Relaxed);
        self.armed.store(true, Ordering::Relaxed);
        fence(Ordering::SeqCst);
    }

    /// The sleeper is awake again (rings do nothing until the next [`Self::arm`]).
    pub fn disarm(&self) {
        self.armed.store(false, Ordering::Relaxed);
    }

    /// The ringer's step after publishing its work: wakes the sleeper if it is armed and not
    /// rung yet (one futex wake per rest, however many ring).
    pub fn ring(&self) {
        fence(Ordering::SeqCst);
        if self.armed.load(Ordering::Relaxed) && self.word.swap(1, Ordering::AcqRel) == 0 {
            self.rings.fetch_add(1, Ordering::Relaxed);
            // SAFETY: FUTEX_WAKE on a valid, aligned u32 that lives as long as `self`.
            unsafe {
                libc::syscall(
                    libc::SYS_futex,
                    self.word.as_ptr(),
                    libc::FUTEX_WAKE | libc::FUTEX_PRIVATE_FLAG,
                    1,
                    std::ptr::null::<libc::timespec>(),
                );
            }
        }
    }

    /// Rings that woke (or would have woken) the sleeper.
    pub fn rings(&self) -> u64 {
        self.rings.load(Ordering::Relaxed)
    }

    /// Sleeps until CLOCK_MONOTONIC reaches `deadline_ns` (absolute, like `clock_nanosleep`
    /// with TIMER_ABSTIME) or the bell rings, whichever is first. Call after [`Self::arm`].
    pub fn wait_until(&self, deadline_ns: u64) -> Wake {
        let ts = libc::timespec {
            tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
            tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
        };
        loop {
            if self.word.load(Ordering::Acquire) != 0 {
                return Wake::Rung;
            }
            // SAFETY: FUTEX_WAIT_BITSET on a valid u32 with an absolute CLOCK_MONOTONIC timeout.
            let r = unsafe {
                libc::syscall(
                    libc::SYS_futex,
                    self.word.as_ptr(),
                    libc::FUTEX_WAIT_BITSET | libc::FUTEX_PRIVATE_FLAG,
                    0u32,
                    &ts as *const libc::timespec,
                    std::ptr::null::<u32>(),
                    libc::FUTEX_BITSET_MATCH_ANY,
                )
            };
            if r == 0 {
                // Woken (or spuriously): the word says which.
                continue;
            }
            match std::io::Error::last_os_error().raw_os_error() {
                Some(libc::ETIMEDOUT) => return Wake::Deadline,
                // EAGAIN: the word was not 0 any more; EINTR: a signal. Look again.
                Some(libc::EAGAIN) | Some(libc::EINTR) => continue,
                // Anything else would be a bug in the arguments: fall back to a plain sleep.
                _ => {
                    // SAFETY: valid timespec; the remaining-time pointer may be null with
                    // TIMER_ABSTIME.
                    while unsafe {
                        libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut())
                    } == libc::EINTR
                    {}
                    return Wake::Deadline;
                }
            }
        }
    }
}

/// An eventfd the control thread rings to wake a tokio task. Non-blocking on both ends; the
/// tokio side waits for it with [`TaskBellWaiter::wait`].
#[derive(Debug)]
pub struct TaskBell {
    fd: OwnedFd,
}

impl TaskBell {
    pub fn new() -> std::io::Result<Self> {
        // SAFETY: plain syscall; the returned descriptor is owned below.
        let fd = unsafe { libc::eventfd(0, libc::EFD_NONBLOCK | libc::EFD_CLOEXEC) };
        if fd < 0 {
            return Err(std::io::Error::last_os_error());
        }
        // SAFETY: `fd` is a fresh descriptor nobody else owns.
        Ok(Self { fd: unsafe { OwnedFd::from_raw_fd(fd) } })
    }

    /// Adds one to the counter (never blocks: a full counter, 2^64 - 2 rings, is ignored).
    pub fn ring(&self) {
        let one: u64 = 1;
        // SAFETY: writes 8 bytes from a valid u64 to our eventfd.
        let _ = unsafe { libc::write(self.fd.as_raw_fd(), (&one as *const u64).cast(), 8) };
    }

    /// Takes the pending rings (0 when none), without blocking.
    pub fn take(&self) -> u64 {
        let mut v: u64 = 0;
        // SAFETY: reads 8 bytes into a valid u64 from our eventfd.
        let n = unsafe { libc::read(self.fd.as_raw_fd(), (&mut v as *mut u64).cast(), 8) };
        if n == 8 { v } else { 0 }
    }

    /// A tokio handle that waits for rings (must be created inside a tokio runtime).
    pub fn waiter(self: &std::sync::Arc<Self>) -> std::io::Result<TaskBellWaiter> {
        use tokio::io::Interest;
        use tokio::io::unix::AsyncFd;
        // SAFETY: `BellFd` holds an Arc of the bell that owns the descriptor, so it stays open and
        // the same for the AsyncFd's whole life.
        let fd = unsafe { AsyncFd::register_with_interest(BellFd(self.clone()), Interest::READABLE) };
        Ok(TaskBellWaiter { fd: fd.map_err(std::io::Error::from)? })
    }
}

/// The eventfd as tokio sees it.
#[derive(Debug)]
struct BellFd(std::sync::Arc<TaskBell>);

impl AsRawFd for BellFd {
    fn as_raw_fd(&self) -> std::os::fd::RawFd {
        self.0.fd.as_raw_fd()
    }
}

/// Waits for [`TaskBell`] rings on the tokio side.
#[derive(Debug)]
pub struct TaskBellWaiter {
    fd: tokio::io::unix::AsyncFd<BellFd>,
}

impl TaskBellWaiter {
    /// Resolves when the bell has rung (at once if it rang since the last call); returns the
    /// number of rings taken.
    pub async fn wait(&self) -> u64 {
        loop {
            let Ok(mut guard) = self.fd.readable().await else {
                // The reactor is gone (runtime shutting down): never resolve.
                std::future::pending::<()>().await;
                return 0;
            };
            let n = self.fd.get_ref().0.take();
            if n > 0 {
                return n;
            }
            guard.clear_ready();
        }
    }

    /// Takes pending rings without waiting.
    pub fn take(&self) -> u64 {
        self.fd.get_ref().0.take()
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;
    use std::time::Duration;

    use super::*;
    use crate::runtime::rt::monotonic_ns;

    #[test]
    fn an_unrung_bell_sleeps_to_the_deadline() {
        let bell = Doorbell::new();
        bell.arm();
        let start = monotonic_ns();
        assert_eq!(bell.wait_until(start + 5_000_000), Wake::Deadline);
        assert!(monotonic_ns() >= start + 5_000_000, "woke before the deadline");
    }

    #[test]
    fn a_ring_between_arm_and_wait_is_not_lost() {
        let bell = Doorbell::new();
        bell.arm();
        bell.ring();
        let start = monotonic_ns();
        assert_eq!(bell.wait_until(start + 5_000_000_000), Wake::Rung);
        assert!(monotonic_ns() - start < 1_000_000_000);
        assert_eq!(bell.rings(), 1);
    }

    #[test]
    fn a_disarmed_bell_ignores_rings() {
        let bell = Doorbell::new();
        bell.ring();
        bell.arm();
        bell.disarm();
        bell.ring();
        assert_eq!(bell.rings(), 0);
        bell.arm();
        let start = monotonic_ns();
        assert_eq!(bell.wait_until(start + 2_000_000), Wake::Deadline);
    }

    #[test]
    fn a_ring_from_another_thread_wakes_the_sleeper_early() {
        let bell = Arc::new(Doorbell::new());
        bell.arm();
        let ringer = {
            let bell = bell.clone();
            std::thread::spawn(move || {
                std::thread::sleep(Duration::from_millis(20));
                bell.ring();
                bell.ring();
            })
        };
        let start = monotonic_ns();
        assert_eq!(bell.wait_until(start + 10_000_000_000), Wake::Rung);
        let waited = monotonic_ns() - start;
        assert!((15_000_000..5_000_000_000).contains(&waited), "woken after {waited} ns");
        ringer.join().unwrap();
        assert_eq!(bell.rings(), 1, "one wake per rest, however many ring");
    }

    #[test]
    fn the_task_bell_counts_and_wakes_a_tokio_task() {
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
        rt.block_on(async {
            let bell = Arc::new(TaskBell::new().unwrap());
            let waiter = bell.waiter().unwrap();
            assert_eq!(waiter.take(), 0);
            bell.ring();
            bell.ring();
            assert_eq!(waiter.wait().await, 2);
            let b = bell.clone();
            std::thread::spawn(move || {
                std::thread::sleep(Duration::from_millis(10));
                b.ring();
            });
            let n = tokio::time::timeout(Duration::from_secs(5), waiter.wait()).await.expect("woken");
            assert_eq!(n, 1);
        });
    }
}
