//! SIGINT/SIGTERM shutdown: a signal sets a flag, the loop checks it once per tick.
//!
//! [`Shutdown::install`] installs a handler for SIGINT and SIGTERM (with `sigaction`) that does
//! nothing but store `true` in a static atomic and remember the signal's number — the only kind of
//! work that is safe in a signal handler. The loop calls [`Shutdown::requested`] (one relaxed
//! atomic load) each tick, leaves the loop, and writes its histograms and logs as after a normal
//! end. `fuzzloop run` stops its daemons this way, so a stopped run still has its files.
//!
//! A signal that arrives while the loop sleeps interrupts `clock_nanosleep`; the clock sleeps
//! again to the same deadline (see [`crate::clock::MonotonicClock`]), and the flag is seen at the
//! next tick, at most one period later.
//!
//! The same [`Shutdown`] can also be asked to stop by the program itself
//! ([`Shutdown::request`]: the duration is over, a watchdog tripped), and
//! [`Shutdown::manual`] makes one that no signal touches, for loops run inside tests.
//!
//! ```
//! use fuzzloop_rt::shutdown::Shutdown;
//!
//! let stop = Shutdown::manual();
//! let mut ticks = 0;
//! while !stop.requested() {
//!     ticks += 1;
//!     if ticks == 3 {
//!         stop.request();
//!     }
//! }
//! assert_eq!(ticks, 3);
//! ```

use crate::error::RtError;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicI32, AtomicUsize, Ordering};

/// Set by the signal handler.
static SIGNALLED: AtomicBool = AtomicBool::new(false);
/// The number of the last signal that set [`SIGNALLED`] (0: none).
static LAST_SIGNAL: AtomicI32 = AtomicI32::new(0);
/// The one-argument handlers that were installed before ours, for SIGINT and SIGTERM (0: none), so
/// that ours can chain to them.
static PREVIOUS: [AtomicUsize; 2] = [AtomicUsize::new(0), AtomicUsize::new(0)];

/// The signals handled, in the order of [`PREVIOUS`].
const SIGNALS: [libc::c_int; 2] = [libc::SIGINT, libc::SIGTERM];

extern "C" fn on_signal(signal: libc::c_int) {
    // Only atomic operations and a call to a previous handler: async-signal-safe.
    LAST_SIGNAL.store(signal, Ordering::SeqCst);
    SIGNALLED.store(true, Ordering::SeqCst);
    let slot = if signal == libc::SIGINT { 0 } else { 1 };
    let previous = PREVIOUS[slot].load(Ordering::SeqCst);
    if previous != 0 {
        // SAFETY: only non-SA_SIGINFO handlers other than SIG_DFL/SIG_IGN/ours are stored, and
        // those have exactly this signature.
        let f: extern "C" fn(libc::c_int) = unsafe { std::mem::transmute(previous) };
        f(signal);
    }
}

/// Our handler as `sigaction` stores it.
fn our_handler() -> libc::sighandler_t {
    on_signal as *const () as libc::sighandler_t
}

/// The handler currently installed for `signal` (and its flags), if it can be read.
fn current_action(signal: libc::c_int) -> Option<libc::sigaction> {
    // SAFETY: a zeroed sigaction is a valid out-value; a null new action only queries.
    unsafe {
        let mut old: libc::sigaction = std::mem::zeroed();
        (libc::sigaction(signal, std::ptr::null(), &mut old) == 0).then_some(old)
    }
}

/// A shutdown flag, set by SIGINT/SIGTERM (when installed) or by [`Shutdown::request`]. Cheap to
/// clone; clones share the flag.
///
/// **iceoryx2 installs SIGINT/SIGTERM handlers of its own**, lazily, the first time something
/// asks its `SignalHandler` (for example `Node::wait`). A handler installed later replaces an
/// earlier one. Install this one *after* the iceoryx2 node and its first `wait` (it chains to the
/// handler it replaces, so iceoryx2 still sees the signal), or check
/// [`handlers_installed`](Self::handlers_installed) and call `install` again.
#[derive(Debug, Clone)]
pub struct Shutdown {
    local: Arc<AtomicBool>,
    signals: bool,
}

impl Shutdown {
    /// Installs the SIGINT and SIGTERM handlers and returns a flag they set. Calling it again
    /// re-installs them (needed if another library replaced them since); a one-argument handler
    /// that was there before is called after ours sets the flag.
    pub fn install() -> Result<Shutdown, RtError> {
        for (slot, signal) in SIGNALS.into_iter().enumerate() {
            if let Some(old) = current_action(signal) {
                let h = old.sa_sigaction;
                if h != libc::SIG_DFL
                    && h != libc::SIG_IGN
                    && h != our_handler()
                    && old.sa_flags & libc::SA_SIGINFO == 0
                {
                    PREVIOUS[slot].store(h, Ordering::SeqCst);
                }
            }
            // SAFETY: a zeroed sigaction is a valid starting value; we set a handler that only
            // touches atomics (and chains), an empty mask, and no SA_RESTART so that blocking
            // calls return EINTR and the loop notices.
            let rc = unsafe {
                let mut action: libc::sigaction = std::mem::zeroed();
                action.sa_sigaction = our_handler();
                libc::sigemptyset(&mut action.sa_mask);
                action.sa_flags = 0;
                libc::sigaction(signal, &action, std::ptr::null_mut())
            };
            if rc != 0 {
                return Err(RtError::Signal(format!(
                    "sigaction({signal}): {}",
                    std::io::Error::last_os_error()
                )));
            }
        }
        Ok(Shutdown {
            local: Arc::new(AtomicBool::new(false)),
            signals: true,
        })
    }

    /// Whether our handler is still the one installed for both SIGINT and SIGTERM (another library
    /// may have replaced it since [`install`](Self::install)).
    pub fn handlers_installed() -> bool {
        SIGNALS
            .into_iter()
            .all(|s| current_action(s).is_some_and(|a| a.sa_sigaction == our_handler()))
    }

    /// A flag that no signal sets, only [`request`](Self::request) (for loops inside tests).
    pub fn manual() -> Shutdown {
        Shutdown {
            local: Arc::new(AtomicBool::new(false)),
            signals: false,
        }
    }

    /// Whether shutdown was asked for: by a signal (if installed) or by [`request`](Self::request).
    /// One or two atomic loads; call it every tick.
    #[inline]
    pub fn requested(&self) -> bool {
        self.local.load(Ordering::Relaxed) || (self.signals && SIGNALLED.load(Ordering::Relaxed))
    }

    /// Asks for shutdown from the program itself.
    pub fn request(&self) {
        self.local.store(true, Ordering::SeqCst);
    }

    /// The signal that asked for shutdown (`libc::SIGINT` or `libc::SIGTERM`), if one did and this
    /// flag listens to signals.
    pub fn signal(&self) -> Option<i32> {
        if !self.signals || !SIGNALLED.load(Ordering::SeqCst) {
            return None;
        }
        match LAST_SIGNAL.load(Ordering::SeqCst) {
            0 => None,
            s => Some(s),
        }
    }

    /// The name of [`signal`](Self::signal) (`SIGINT`, `SIGTERM`), if one asked for shutdown.
    pub fn signal_name(&self) -> Option<&'static str> {
        self.signal().map(signal_name)
    }
}

/// A signal's name: `SIGKILL` for 9, `SIGTERM` for 15, ...; `signal` for one not listed.
pub fn signal_name(s: i32) -> &'static str {
    match s {
        libc::SIGHUP => "SIGHUP",
        libc::SIGINT => "SIGINT",
        libc::SIGQUIT => "SIGQUIT",
        libc::SIGILL => "SIGILL",
        libc::SIGABRT => "SIGABRT",
        libc::SIGBUS => "SIGBUS",
        libc::SIGFPE => "SIGFPE",
        libc::SIGKILL => "SIGKILL",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGPIPE => "SIGPIPE",
        libc::SIGTERM => "SIGTERM",
        _ => "signal",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    static CHAINED: AtomicI32 = AtomicI32::new(0);

    extern "C" fn earlier_handler(signal: libc::c_int) {
        CHAINED.store(signal, Ordering::SeqCst);
    }

    /// One test for everything that raises a signal: the handlers are process-wide.
    #[test]
    fn sigterm_sets_the_flag_and_reaches_the_earlier_handler() {
        // Another library's handler, installed first (as iceoryx2 does).
        // SAFETY: installs a handler that only stores to an atomic.
        unsafe {
            let mut action: libc::sigaction = std::mem::zeroed();
            action.sa_sigaction = earlier_handler as *const () as libc::sighandler_t;
            libc::sigemptyset(&mut action.sa_mask);
            assert_eq!(
                libc::sigaction(libc::SIGTERM, &action, std::ptr::null_mut()),
                0
            );
        }
        assert!(!Shutdown::handlers_installed());
        let _first = Shutdown::install().unwrap();
        // Installing twice must not make ours its own "previous" handler (endless recursion).
        let stop = Shutdown::install().unwrap();
        assert!(Shutdown::handlers_installed());
        assert!(!stop.requested());
        let other = Shutdown::manual();
        // SAFETY: raise() sends to this thread; the handler installed above runs before it returns.
        let rc = unsafe { libc::raise(libc::SIGTERM) };
        assert_eq!(rc, 0);
        assert!(stop.requested());
        assert!(stop.clone().requested(), "clones share the flag");
        assert_eq!(stop.signal(), Some(libc::SIGTERM));
        assert_eq!(
            CHAINED.load(Ordering::SeqCst),
            libc::SIGTERM,
            "chained to the earlier handler"
        );
        // A manual flag does not listen to signals.
        assert!(!other.requested());
        assert_eq!(other.signal(), None);
    }

    #[test]
    fn request_sets_only_its_own_flag() {
        let a = Shutdown::manual();
        let b = Shutdown::manual();
        let a2 = a.clone();
        assert!(!a.requested());
        a2.request();
        assert!(a.requested());
        assert!(!b.requested());
    }
}
