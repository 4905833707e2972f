//! What the two socket transports ([`crate::udp`], [`crate::uds`]) share: the datagram framing,
//! a datagram endpoint over a raw file descriptor, the per-loop directory with its presence files,
//! and the plant's and the controller's ends ([`SocketPlant`], [`SocketController`]) that
//! implement the transport traits.
//!
//! # Framing
//!
//! One sample is one datagram: an 8-byte header, then the sample's `#[repr(C)]` bytes exactly as
//! iceoryx2 carries them in shared memory (native byte order; PROTOCOL.md guarantees that no
//! sample has implicit padding, so every byte is a field's):
//!
//! | offset | size | field   | value                                                        |
//! |--------|------|---------|--------------------------------------------------------------|
//! | 0      | 4    | `magic` | [`FRAME_MAGIC`], the bytes `F` `Z` `L` `1`                   |
//! | 4      | 2    | `kind`  | 1 descriptor, 2 hello, 3 plant output, 4 command, 5 telemetry |
//! | 6      | 2    | `len`   | the payload's size in bytes (400, 64, 200, 112, 424)          |
//! | 8      | len  | payload | the sample                                                   |
//!
//! A datagram with another magic, kind or length (a stray packet, a foreign sender) is skipped and
//! counted ([`SocketPlant::foreign_frames`]); it is never an error and never reaches a daemon.
//!
//! # Channels
//!
//! Each side binds one datagram socket per channel it *receives* on, named after what flows into
//! it, as the iceoryx2 services are named:
//!
//! | channel        | bound by   | sent by    | sample            |
//! |----------------|------------|------------|-------------------|
//! | `plant-output` | controller | plant      | [`PlantOutput`]   |
//! | `command`      | plant      | controller | [`Command`]       |
//! | `descriptor`   | controller | plant      | [`PlantDescriptor`] |
//! | `hello`        | plant      | controller | [`ControllerHello`] |
//! | `telemetry`    | a recorder | plant      | [`Telemetry`]     |
//!
//! A side sends from the socket it receives on, connected to the peer's socket of the same pair
//! (the plant's `command` socket sends y to `plant-output`; the controller's `plant-output` socket
//! sends v to `command`), so that each socket accepts datagrams from its peer only. A send to a
//! peer that is not there is dropped, as iceoryx2 drops a sample nobody subscribed to; the plant
//! re-sends its descriptor every 100 ms, which gives a late controller what iceoryx2's history
//! gives it. The telemetry send to a missing recorder backs off for [`TELEMETRY_BACKOFF`] samples.
//!
//! # Presence
//!
//! The per-loop directory (`<root>/fuzzloop-<loop>.<transport>/`, root `/tmp` or
//! [`ENV_SOCKET_DIR`]) holds `plant.pid` and `controller.pid`, created exclusively when a side
//! opens and removed when it drops. A second plant on a loop finds a live pid there and is refused
//! with [`TransportError::Busy`]; a pid file of a killed process is stale and replaced.
//! `peer_present` reads the peer's pid file (at most every [`PRESENCE_TTL_NS`]). The Unix socket
//! files live in the same directory; the directory is removed when the last side leaves.
//!
//! # Waits
//!
//! `receive_*` is a `recv(MSG_DONTWAIT)`; `block_for_*` is a `ppoll` on the socket with a
//! nanosecond timeout (not `SO_RCVTIMEO`, which the kernel rounds up to whole jiffies: a plant
//! waiting for a late command would overshoot its deadline by up to 4 ms). The three strategies
//! of `contract.md` are the generic ones of [`crate::wait`]. Nothing per tick allocates: frames are
//! built and read in fixed stack buffers.

use std::ffi::c_void;
use std::fs::OpenOptions;
use std::io::{Read, Write};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::os::unix::ffi::OsStrExt;
use std::path::{Path, PathBuf};
use std::time::Duration;

use fuzzloop_protocol::{Command, ControllerHello, PlantDescriptor, PlantOutput, Telemetry};

use crate::{ControllerTransport, PlantTransport, TransportError};

/// The environment variable the daemons read for the root of the per-loop socket directories
/// (default: the system's temporary directory, `/tmp`).
pub const ENV_SOCKET_DIR: &str = "FUZZLOOP_SOCKET_DIR";

/// The first four bytes of every frame: `FZL1`.
pub const FRAME_MAGIC: u32 = u32::from_ne_bytes(*b"FZL1");
/// The size of a frame's header.
pub const HEADER_LEN: usize = 8;
/// Telemetry samples skipped after one found no recorder (about 1 s at 1 kHz).
pub const TELEMETRY_BACKOFF: u32 = 1000;
/// How long a `peer_present` answer is reused before the peer's pid file is read again.
pub const PRESENCE_TTL_NS: u64 = 20_000_000;

/// The largest frame: the header and a [`Telemetry`], rounded up to 8 bytes.
const FRAME_BUF_LEN: usize = 512;
const _: () = assert!(HEADER_LEN + size_of::<Telemetry>() <= FRAME_BUF_LEN);
const _: () = assert!(HEADER_LEN + size_of::<PlantDescriptor>() <= FRAME_BUF_LEN);

/// A sample that may travel in a frame.
///
/// # Safety
///
/// The type must be `#[repr(C)]`, without implicit padding (every byte belongs to a field, so its
/// bytes may be read as initialised `u8`), and built only from integers, floats and arrays of them
/// (so that every bit pattern of the right size is a valid value and a received frame can be read
/// into it). The five samples of `fuzzloop-protocol` are (PROTOCOL.md, "no implicit padding").
pub unsafe trait Wire: Copy + 'static {
    /// The frame's `kind` field.
    const KIND: u16;
    /// The sample's name, for error messages.
    const NAME: &'static str;
}

// SAFETY (all five): repr(C) structs of u32/u64/f64/u8 arrays without padding; the protocol
// crate asserts their sizes and PROTOCOL.md's tables (checked by its doc_sync test) list every
// byte.
unsafe impl Wire for PlantDescriptor {
    const KIND: u16 = 1;
    const NAME: &'static str = "PlantDescriptor";
}
unsafe impl Wire for ControllerHello {
    const KIND: u16 = 2;
    const NAME: &'static str = "ControllerHello";
}
unsafe impl Wire for PlantOutput {
    const KIND: u16 = 3;
    const NAME: &'static str = "PlantOutput";
}
unsafe impl Wire for Command {
    const KIND: u16 = 4;
    const NAME: &'static str = "Command";
}
unsafe impl Wire for Telemetry {
    const KIND: u16 = 5;
    const NAME: &'static str = "Telemetry";
}

/// A frame buffer, aligned so that the header can be written as integers.
#[repr(C, align(8))]
struct FrameBuf([u8; FRAME_BUF_LEN]);

impl FrameBuf {
    const fn new() -> Self {
        FrameBuf([0; FRAME_BUF_LEN])
    }
}

/// Writes the frame of `v` into `buf`; returns its length.
#[inline]
fn encode<T: Wire>(v: &T, buf: &mut FrameBuf) -> usize {
    let len = size_of::<T>();
    buf.0[0..4].copy_from_slice(&FRAME_MAGIC.to_ne_bytes());
    buf.0[4..6].copy_from_slice(&T::KIND.to_ne_bytes());
    buf.0[6..8].copy_from_slice(&(len as u16).to_ne_bytes());
    // SAFETY: `T: Wire` has no padding, so its `len` bytes are initialised; the destination has
    // room (asserted above for the largest sample) and does not overlap `v`.
    unsafe {
        std::ptr::copy_nonoverlapping(
            (v as *const T).cast::<u8>(),
            buf.0.as_mut_ptr().add(HEADER_LEN),
            len,
        );
    }
    HEADER_LEN + len
}

/// Reads a `T` out of a received datagram of `n` bytes (its real length: it may exceed the
/// buffer), or `None` when the frame is not a `T`.
#[inline]
fn decode<T: Wire>(buf: &FrameBuf, n: usize) -> Option<T> {
    let len = size_of::<T>();
    if n != HEADER_LEN + len {
        return None;
    }
    let word = |r: std::ops::Range<usize>| &buf.0[r];
    let magic = u32::from_ne_bytes(word(0..4).try_into().ok()?);
    let kind = u16::from_ne_bytes(word(4..6).try_into().ok()?);
    let plen = u16::from_ne_bytes(word(6..8).try_into().ok()?);
    if magic != FRAME_MAGIC || kind != T::KIND || plen as usize != len {
        return None;
    }
    // SAFETY: the buffer holds `len` bytes after the header (n ≤ FRAME_BUF_LEN is implied by
    // n == HEADER_LEN + len and the assertion on the largest sample); every bit pattern is a valid
    // `T` (the `Wire` contract); read_unaligned does not need the payload to be aligned.
    Some(unsafe { std::ptr::read_unaligned(buf.0.as_ptr().add(HEADER_LEN).cast::<T>()) })
}

fn errno() -> i32 {
    std::io::Error::last_os_error().raw_os_error().unwrap_or(0)
}

fn os_reason(e: i32) -> String {
    std::io::Error::from_raw_os_error(e).to_string()
}

/// Errors of a send or a connect that mean "the peer's socket is not there (now)".
fn peer_absent(e: i32) -> bool {
    matches!(
        e,
        libc::ECONNREFUSED
            | libc::ENOENT
            | libc::ENOTCONN
            | libc::ECONNRESET
            | libc::EPIPE
            | libc::EPERM
            | libc::EDESTADDRREQ
            | libc::EHOSTUNREACH
            | libc::ENETUNREACH
    )
}

pub(crate) fn setup(what: impl Into<String>, reason: impl Into<String>) -> TransportError {
    TransportError::Setup {
        what: what.into(),
        reason: reason.into(),
    }
}

/// Where a socket is (or where its peer is).
#[derive(Clone, Copy)]
pub(crate) enum SockAddr {
    /// UDP on 127.0.0.1.
    Inet(libc::sockaddr_in),
    /// A Unix socket path.
    Unix(libc::sockaddr_un, libc::socklen_t),
}

impl SockAddr {
    /// 127.0.0.1:`port`.
    pub(crate) fn localhost(port: u16) -> Self {
        SockAddr::Inet(libc::sockaddr_in {
            sin_family: libc::AF_INET as libc::sa_family_t,
            sin_port: port.to_be(),
            sin_addr: libc::in_addr {
                s_addr: u32::from_be_bytes([127, 0, 0, 1]).to_be(),
            },
            sin_zero: [0; 8],
        })
    }

    /// The Unix socket at `path` (at most 107 bytes).
    pub(crate) fn unix(path: &Path) -> Result<Self, TransportError> {
        let bytes = path.as_os_str().as_bytes();
        // SAFETY: sockaddr_un is plain data; all zeroes is a valid (empty) value.
        let mut a: libc::sockaddr_un = unsafe { std::mem::zeroed() };
        a.sun_family = libc::AF_UNIX as libc::sa_family_t;
        if bytes.len() >= a.sun_path.len() || bytes.contains(&0) {
            return Err(setup(
                format!("Unix socket {}", path.display()),
                format!(
                    "the path is {} bytes long, at most {} fit a socket address; set {ENV_SOCKET_DIR} \
                     to a shorter directory or use a shorter loop name",
                    bytes.len(),
                    a.sun_path.len() - 1
                ),
            ));
        }
        for (d, s) in a.sun_path.iter_mut().zip(bytes) {
            *d = *s as libc::c_char;
        }
        let len = std::mem::offset_of!(libc::sockaddr_un, sun_path) + bytes.len() + 1;
        Ok(SockAddr::Unix(a, len as libc::socklen_t))
    }

    fn family(&self) -> libc::c_int {
        match self {
            SockAddr::Inet(_) => libc::AF_INET,
            SockAddr::Unix(..) => libc::AF_UNIX,
        }
    }

    fn raw(&self) -> (*const libc::sockaddr, libc::socklen_t) {
        match self {
            SockAddr::Inet(a) => (
                (a as *const libc::sockaddr_in).cast(),
                size_of::<libc::sockaddr_in>() as libc::socklen_t,
            ),
            SockAddr::Unix(a, len) => ((a as *const libc::sockaddr_un).cast(), *len),
        }
    }

    /// The socket file of a Unix address.
    fn path(&self) -> Option<PathBuf> {
        match self {
            SockAddr::Inet(_) => None,
            SockAddr::Unix(a, len) => {
                let off = std::mem::offset_of!(libc::sockaddr_un, sun_path);
                let n = (*len as usize).saturating_sub(off + 1);
                let bytes: Vec<u8> = a.sun_path[..n].iter().map(|c| *c as u8).collect();
                Some(PathBuf::from(std::ffi::OsStr::from_bytes(&bytes)))
            }
        }
    }

    fn describe(&self) -> String {
        match self {
            SockAddr::Inet(a) => format!("udp 127.0.0.1:{}", u16::from_be(a.sin_port)),
            SockAddr::Unix(..) => format!("unix {}", self.path().unwrap_or_default().display()),
        }
    }
}

/// What a send did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Sent {
    /// The datagram is in the peer's queue.
    Delivered,
    /// No peer socket is there (or it is backing off): dropped.
    NoPeer,
    /// The peer's queue is full: dropped.
    Full,
}

/// One datagram socket: bound to this side's address (or unbound, send-only), sending to one
/// peer address.
pub(crate) struct Endpoint {
    fd: OwnedFd,
    /// Where sends go (`None`: a receive-only socket).
    peer: Option<SockAddr>,
    /// Connected to `peer`. UDP connects at open (no peer needed); a Unix socket connects lazily,
    /// when the peer's path exists, and again after the peer went away.
    connected: bool,
    /// Sends still to skip after one found no peer.
    skip: u32,
    /// How many sends to skip after one found no peer (0: none).
    backoff: u32,
    rx: FrameBuf,
    tx: FrameBuf,
    /// The Unix socket file this endpoint bound (removed on drop).
    bound_path: Option<PathBuf>,
    foreign: u64,
    dropped: u64,
}

impl Endpoint {
    /// A datagram socket bound to `local` if given, sending to `peer` if given (at least one of
    /// the two is given; their families agree).
    pub(crate) fn open(
        local: Option<SockAddr>,
        peer: Option<SockAddr>,
        backoff: u32,
    ) -> Result<Self, TransportError> {
        let Some(any) = peer.or(local) else {
            return Err(setup("a socket", "neither a local nor a peer address"));
        };
        // SAFETY: plain system call; the result is checked.
        let raw = unsafe { libc::socket(any.family(), libc::SOCK_DGRAM | libc::SOCK_CLOEXEC, 0) };
        if raw < 0 {
            return Err(setup(
                format!("socket for {}", any.describe()),
                os_reason(errno()),
            ));
        }
        // SAFETY: `raw` is a new, valid descriptor that nothing else owns.
        let fd = unsafe { OwnedFd::from_raw_fd(raw) };
        let mut bound_path = None;
        if let Some(local) = local {
            let (addr, len) = local.raw();
            // SAFETY: `addr` points to a valid address of `len` bytes.
            if unsafe { libc::bind(fd.as_raw_fd(), addr, len) } != 0 {
                let e = errno();
                return Err(if e == libc::EADDRINUSE {
                    TransportError::Busy {
                        what: format!("{} is in use", local.describe()),
                        reason: "another process holds it: stop it, give this loop another name \
                                 (--loop-name), or (udp) move the ports with FUZZLOOP_UDP_PORT"
                            .into(),
                    }
                } else {
                    setup(format!("bind {}", local.describe()), os_reason(e))
                });
            }
            bound_path = local.path();
        }
        let mut ep = Endpoint {
            fd,
            peer,
            connected: false,
            skip: 0,
            backoff,
            rx: FrameBuf::new(),
            tx: FrameBuf::new(),
            bound_path,
            foreign: 0,
            dropped: 0,
        };
        if let Some(p @ SockAddr::Inet(_)) = peer {
            // A UDP connect only records the peer (no packet is sent), so it cannot fail for an
            // absent peer; it filters what this socket receives to the peer's datagrams.
            ep.connect(&p)
                .map_err(|e| setup(format!("connect to {}", p.describe()), os_reason(e)))?;
            ep.connected = true;
        }
        Ok(ep)
    }

    fn connect(&self, peer: &SockAddr) -> Result<(), i32> {
        let (addr, len) = peer.raw();
        // SAFETY: `addr` points to a valid address of `len` bytes.
        if unsafe { libc::connect(self.fd.as_raw_fd(), addr, len) } == 0 {
            Ok(())
        } else {
            Err(errno())
        }
    }

    /// Sends `v` to the peer without blocking.
    #[inline]
    pub(crate) fn send<T: Wire>(&mut self, v: &T) -> Result<Sent, TransportError> {
        let Some(peer) = self.peer else {
            return Ok(Sent::NoPeer);
        };
        if self.skip > 0 {
            self.skip -= 1;
            self.dropped += 1;
            return Ok(Sent::NoPeer);
        }
        let n = encode(v, &mut self.tx);
        // Two attempts: the first may only collect an error left by an earlier datagram (UDP's
        // ICMP "port unreachable", a Unix peer that closed), and then the peer may be back.
        for _ in 0..2 {
            if !self.connected {
                match self.connect(&peer) {
                    Ok(()) => self.connected = true,
                    Err(e) if peer_absent(e) || e == libc::EAGAIN => break,
                    Err(e) => {
                        return Err(TransportError::Send {
                            what: T::NAME,
                            reason: format!("connect to {}: {}", peer.describe(), os_reason(e)),
                        });
                    }
                }
            }
            // SAFETY: the first `n` bytes of `tx` are the initialised frame.
            let rc = unsafe {
                libc::send(
                    self.fd.as_raw_fd(),
                    self.tx.0.as_ptr().cast::<c_void>(),
                    n,
                    libc::MSG_DONTWAIT | libc::MSG_NOSIGNAL,
                )
            };
            if rc >= 0 {
                return Ok(Sent::Delivered);
            }
            match errno() {
                libc::EAGAIN | libc::ENOBUFS => {
                    self.dropped += 1;
                    return Ok(Sent::Full);
                }
                libc::EINTR => {}
                e if peer_absent(e) => {
                    if matches!(peer, SockAddr::Unix(..)) {
                        self.connected = false;
                    }
                }
                e => {
                    return Err(TransportError::Send {
                        what: T::NAME,
                        reason: format!("send to {}: {}", peer.describe(), os_reason(e)),
                    });
                }
            }
        }
        self.skip = self.backoff;
        self.dropped += 1;
        Ok(Sent::NoPeer)
    }

    /// The next queued `T`, oldest first, or `None`. Never blocks; skips foreign frames.
    #[inline]
    pub(crate) fn try_recv<T: Wire>(&mut self) -> Result<Option<T>, TransportError> {
        loop {
            // SAFETY: `rx` is a writable buffer of FRAME_BUF_LEN bytes. MSG_TRUNC makes the call
            // return the datagram's real length, so a too-long one is recognised.
            let rc = unsafe {
                libc::recv(
                    self.fd.as_raw_fd(),
                    self.rx.0.as_mut_ptr().cast::<c_void>(),
                    FRAME_BUF_LEN,
                    libc::MSG_DONTWAIT | libc::MSG_TRUNC,
                )
            };
            if rc < 0 {
                match errno() {
                    libc::EAGAIN => return Ok(None),
                    // A UDP socket reports an earlier send's ICMP error once; a signal: try again.
                    libc::EINTR | libc::ECONNREFUSED => continue,
                    e => {
                        return Err(TransportError::Receive {
                            what: T::NAME,
                            reason: os_reason(e),
                        });
                    }
                }
            }
            match decode::<T>(&self.rx, rc as usize) {
                Some(v) => return Ok(Some(v)),
                None => self.foreign += 1,
            }
        }
    }

    /// The newest queued `T` (older ones are dropped), or `None`.
    pub(crate) fn try_recv_newest<T: Wire>(&mut self) -> Result<Option<T>, TransportError> {
        let mut newest = None;
        while let Some(v) = self.try_recv::<T>()? {
            newest = Some(v);
        }
        Ok(newest)
    }

    /// Blocks until a datagram is queued or `timeout` passes (`ppoll`, nanosecond timeout). A
    /// signal or a socket error also returns, as a spurious wake-up.
    pub(crate) fn block(
        &mut self,
        timeout: Duration,
        what: &'static str,
    ) -> Result<(), TransportError> {
        let mut pfd = libc::pollfd {
            fd: self.fd.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        let ts = libc::timespec {
            tv_sec: timeout.as_secs().min(libc::time_t::MAX as u64) as libc::time_t,
            tv_nsec: timeout.subsec_nanos() as libc::c_long,
        };
        // SAFETY: one valid pollfd, a valid timespec, no signal mask.
        let rc = unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
        if rc < 0 {
            let e = errno();
            if e != libc::EINTR {
                return Err(TransportError::Wait {
                    what,
                    reason: format!("ppoll: {}", os_reason(e)),
                });
            }
        }
        Ok(())
    }

    /// Frames that were not the expected sample.
    pub(crate) fn foreign(&self) -> u64 {
        self.foreign
    }

    /// Samples dropped on send (no peer, a full queue, or backing off).
    pub(crate) fn dropped(&self) -> u64 {
        self.dropped
    }
}

impl Drop for Endpoint {
    fn drop(&mut self) {
        if let Some(p) = &self.bound_path {
            let _ = std::fs::remove_file(p);
        }
    }
}

/// Which side a process is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Role {
    Plant,
    Controller,
}

impl Role {
    fn name(self) -> &'static str {
        match self {
            Role::Plant => "plant",
            Role::Controller => "controller",
        }
    }

    fn peer(self) -> Role {
        match self {
            Role::Plant => Role::Controller,
            Role::Controller => Role::Plant,
        }
    }
}

/// The per-loop directory: `<root>/fuzzloop-<loop>.<transport>/`.
pub(crate) fn loop_dir(
    root: Option<&Path>,
    loop_name: &str,
    transport: &str,
) -> Result<PathBuf, TransportError> {
    fuzzloop_protocol::services::check_loop_name(loop_name)?;
    let root = root
        .map(Path::to_path_buf)
        .unwrap_or_else(std::env::temp_dir);
    Ok(root.join(format!("fuzzloop-{loop_name}.{transport}")))
}

/// Whether process `pid` exists (kill with signal 0; EPERM means it exists but is not ours).
fn alive(pid: i32) -> bool {
    if pid <= 0 {
        return false;
    }
    // SAFETY: signal 0 only checks for existence.
    unsafe { libc::kill(pid, 0) == 0 || errno() == libc::EPERM }
}

fn read_pid(path: &Path) -> Option<i32> {
    let mut s = String::new();
    std::fs::File::open(path)
        .ok()?
        .read_to_string(&mut s)
        .ok()?;
    s.trim().parse().ok()
}

/// This side's pid file in the loop directory, created exclusively (the "one plant per loop"
/// lock), removed on drop, with a cached view of the peer's.
pub(crate) struct Presence {
    dir: PathBuf,
    own: PathBuf,
    peer: PathBuf,
    checked_ns: u64,
    peer_alive: bool,
}

impl Presence {
    /// Creates `dir` and `<role>.pid` in it. [`TransportError::Busy`] when a live process holds
    /// the file; a stale one (its process is gone) is replaced.
    pub(crate) fn take(dir: &Path, role: Role, transport: &str) -> Result<Self, TransportError> {
        let own = dir.join(format!("{}.pid", role.name()));
        let peer = dir.join(format!("{}.pid", role.peer().name()));
        let me = std::process::id();
        for attempt in 0..3 {
            std::fs::create_dir_all(dir)
                .map_err(|e| setup(format!("directory {}", dir.display()), e.to_string()))?;
            match OpenOptions::new().write(true).create_new(true).open(&own) {
                Ok(mut f) => {
                    f.write_all(format!("{me}\n").as_bytes())
                        .map_err(|e| setup(format!("pid file {}", own.display()), e.to_string()))?;
                    return Ok(Presence {
                        dir: dir.to_path_buf(),
                        own,
                        peer,
                        checked_ns: 0,
                        peer_alive: false,
                    });
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    match read_pid(&own) {
                        Some(pid) if alive(pid) => {
                            return Err(TransportError::Busy {
                                what: format!(
                                    "another {} already runs on this loop ({transport}, pid {pid})",
                                    role.name()
                                ),
                                reason: format!(
                                    "{} is held; stop it, or give this loop another name (--loop-name)",
                                    own.display()
                                ),
                            });
                        }
                        // A killed process's file (or one being written this instant: retry).
                        None if attempt == 0 => std::thread::sleep(Duration::from_millis(5)),
                        _ => {
                            let _ = std::fs::remove_file(&own);
                        }
                    }
                }
                // The directory vanished between create_dir_all and open (the peer left): again.
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => return Err(setup(format!("pid file {}", own.display()), e.to_string())),
            }
        }
        Err(setup(
            format!("pid file {}", own.display()),
            "could not be created (it keeps reappearing)",
        ))
    }

    /// Whether the peer's pid file names a live process (re-read at most every
    /// [`PRESENCE_TTL_NS`]).
    pub(crate) fn peer_alive(&mut self) -> bool {
        let now = fuzzloop_rt::clock::monotonic_ns();
        if self.checked_ns == 0 || now.saturating_sub(self.checked_ns) >= PRESENCE_TTL_NS {
            self.peer_alive = read_pid(&self.peer).is_some_and(alive);
            self.checked_ns = now.max(1);
        }
        self.peer_alive
    }
}

impl Drop for Presence {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.own);
        // Fails (harmlessly) while the peer's files are still there.
        let _ = std::fs::remove_dir(&self.dir);
    }
}

/// The addresses of a loop's five channels (see the module docs).
#[derive(Clone, Copy)]
pub(crate) struct Channels {
    pub(crate) plant_output: SockAddr,
    pub(crate) command: SockAddr,
    pub(crate) descriptor: SockAddr,
    pub(crate) hello: SockAddr,
    pub(crate) telemetry: SockAddr,
}

/// The plant's end of a loop over UDP or a Unix datagram socket ([`crate::udp`],
/// [`crate::uds`]).
///
/// Field order is drop order: the sockets (and their files) first, then the pid file and the
/// directory.
pub struct SocketPlant {
    data: Endpoint,
    ctrl: Endpoint,
    telemetry: Endpoint,
    presence: Presence,
    name: &'static str,
    loop_name: String,
}

impl std::fmt::Debug for SocketPlant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SocketPlant")
            .field("transport", &self.name)
            .field("loop", &self.loop_name)
            .field("dir", &self.presence.dir)
            .finish()
    }
}

impl SocketPlant {
    pub(crate) fn open(
        name: &'static str,
        loop_name: &str,
        dir: &Path,
        ch: &Channels,
    ) -> Result<Self, TransportError> {
        let presence = Presence::take(dir, Role::Plant, name)?;
        // Our files are ours now (we hold the pid file): any left over are a killed plant's.
        remove_stale(&ch.command);
        remove_stale(&ch.hello);
        let data = Endpoint::open(Some(ch.command), Some(ch.plant_output), 0)?;
        let ctrl = Endpoint::open(Some(ch.hello), Some(ch.descriptor), 0)?;
        let telemetry = Endpoint::open(None, Some(ch.telemetry), TELEMETRY_BACKOFF)?;
        Ok(SocketPlant {
            data,
            ctrl,
            telemetry,
            presence,
            name,
            loop_name: loop_name.to_owned(),
        })
    }

    /// Datagrams received that were not the expected sample (stray or foreign packets).
    pub fn foreign_frames(&self) -> u64 {
        self.data.foreign() + self.ctrl.foreign()
    }

    /// Outputs dropped on send, as far as the socket can tell: no controller socket (Unix), its
    /// queue full. UDP cannot tell an absent peer (it learns it from an ICMP error afterwards).
    pub fn dropped_outputs(&self) -> u64 {
        self.data.dropped()
    }

    /// The per-loop directory (pid files; the Unix socket files).
    pub fn dir(&self) -> &Path {
        &self.presence.dir
    }
}

/// Removes the socket file of a Unix address (a killed process's, once we hold the pid file).
fn remove_stale(a: &SockAddr) {
    if let Some(p) = a.path() {
        let _ = std::fs::remove_file(p);
    }
}

impl PlantTransport for SocketPlant {
    fn name(&self) -> &'static str {
        self.name
    }

    fn publish_descriptor(&mut self, d: &PlantDescriptor) -> Result<(), TransportError> {
        self.ctrl.send(d).map(|_| ())
    }

    fn refresh(&mut self) -> Result<(), TransportError> {
        Ok(())
    }

    fn receive_hello(&mut self) -> Result<Option<ControllerHello>, TransportError> {
        self.ctrl.try_recv()
    }

    fn controller_connected(&mut self) -> Result<bool, TransportError> {
        // The controller binds its sockets before it answers a descriptor.
        Ok(self.presence.peer_alive())
    }

    fn peer_present(&mut self) -> Result<bool, TransportError> {
        Ok(self.presence.peer_alive())
    }

    #[inline]
    fn publish_output(&mut self, y: &PlantOutput) -> Result<(), TransportError> {
        self.data.send(y).map(|_| ())
    }

    #[inline]
    fn receive_command(&mut self) -> Result<Option<Command>, TransportError> {
        self.data.try_recv()
    }

    fn block_for_command(&mut self, timeout: Duration) -> Result<(), TransportError> {
        self.data.block(timeout, "Command")
    }

    #[inline]
    fn publish_telemetry(&mut self, t: &Telemetry) -> Result<(), TransportError> {
        self.telemetry.send(t).map(|_| ())
    }
}

/// The controller's end of a loop over UDP or a Unix datagram socket. It has no telemetry
/// socket: the control law is output feedback.
pub struct SocketController {
    data: Endpoint,
    ctrl: Endpoint,
    presence: Presence,
    name: &'static str,
    loop_name: String,
}

impl std::fmt::Debug for SocketController {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SocketController")
            .field("transport", &self.name)
            .field("loop", &self.loop_name)
            .field("dir", &self.presence.dir)
            .finish()
    }
}

impl SocketController {
    pub(crate) fn open(
        name: &'static str,
        loop_name: &str,
        dir: &Path,
        ch: &Channels,
    ) -> Result<Self, TransportError> {
        let presence = Presence::take(dir, Role::Controller, name)?;
        remove_stale(&ch.plant_output);
        remove_stale(&ch.descriptor);
        let data = Endpoint::open(Some(ch.plant_output), Some(ch.command), 0)?;
        let ctrl = Endpoint::open(Some(ch.descriptor), Some(ch.hello), 0)?;
        Ok(SocketController {
            data,
            ctrl,
            presence,
            name,
            loop_name: loop_name.to_owned(),
        })
    }

    /// Datagrams received that were not the expected sample.
    pub fn foreign_frames(&self) -> u64 {
        self.data.foreign() + self.ctrl.foreign()
    }

    /// The per-loop directory.
    pub fn dir(&self) -> &Path {
        &self.presence.dir
    }
}

impl ControllerTransport for SocketController {
    fn name(&self) -> &'static str {
        self.name
    }

    fn receive_descriptor(&mut self) -> Result<Option<PlantDescriptor>, TransportError> {
        self.ctrl.try_recv_newest()
    }

    fn publish_hello(&mut self, h: &ControllerHello) -> Result<(), TransportError> {
        self.ctrl.send(h).map(|_| ())
    }

    fn peer_present(&mut self) -> Result<bool, TransportError> {
        Ok(self.presence.peer_alive())
    }

    #[inline]
    fn receive_output(&mut self) -> Result<Option<PlantOutput>, TransportError> {
        self.data.try_recv()
    }

    fn block_for_output(&mut self, timeout: Duration) -> Result<(), TransportError> {
        self.data.block(timeout, "PlantOutput")
    }

    #[inline]
    fn publish_command(&mut self, c: &Command) -> Result<(), TransportError> {
        self.data.send(c).map(|_| ())
    }
}

/// A recorder's end of the telemetry channel: binds `telemetry` and receives the plant's
/// [`Telemetry`] samples (the controller never does).
///
/// Field order is drop order: the socket (and its file), then the directory.
pub struct TelemetryReceiver {
    rx: Endpoint,
    _dir: DirGuard,
}

/// Removes a directory on drop if it is empty by then.
struct DirGuard(PathBuf);

impl Drop for DirGuard {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir(&self.0);
    }
}

impl std::fmt::Debug for TelemetryReceiver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TelemetryReceiver").finish_non_exhaustive()
    }
}

impl TelemetryReceiver {
    pub(crate) fn open(ch: &Channels, dir: &Path) -> Result<Self, TransportError> {
        std::fs::create_dir_all(dir)
            .map_err(|e| setup(format!("directory {}", dir.display()), e.to_string()))?;
        remove_stale(&ch.telemetry);
        // Receive-only and unconnected: the plant sends from an unbound socket.
        let rx = Endpoint::open(Some(ch.telemetry), None, 0)?;
        Ok(TelemetryReceiver {
            rx,
            _dir: DirGuard(dir.to_path_buf()),
        })
    }

    /// The next queued telemetry sample, or `None`.
    pub fn receive(&mut self) -> Result<Option<Telemetry>, TransportError> {
        self.rx.try_recv()
    }

    /// Blocks until a sample may have arrived or `timeout` passed.
    pub fn block(&mut self, timeout: Duration) -> Result<(), TransportError> {
        self.rx.block(timeout, "Telemetry")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_round_trip_and_foreign_frames_are_refused() {
        let mut buf = FrameBuf::new();
        let y = PlantOutput {
            run_id: 7,
            seq: 9,
            t_plant_s: 0.25,
            n_outputs: 2,
            y: [1.0, -2.0, 0.0, 0.0, 0.0, 0.0, 0.0, f64::MAX],
            ..Default::default()
        };
        let n = encode(&y, &mut buf);
        assert_eq!(n, HEADER_LEN + 200);
        assert_eq!(&buf.0[0..4], b"FZL1");
        assert_eq!(decode::<PlantOutput>(&buf, n), Some(y));
        // The same bytes are not a Command (other kind and size), nor a shorter datagram.
        assert_eq!(decode::<Command>(&buf, n), None);
        assert_eq!(decode::<PlantOutput>(&buf, n - 1), None);
        assert_eq!(decode::<PlantOutput>(&buf, 10_000), None);
        buf.0[0] = b'X';
        assert_eq!(decode::<PlantOutput>(&buf, n), None);
        let t = Telemetry {
            seq: 3,
            ..Default::default()
        };
        let n = encode(&t, &mut buf);
        assert_eq!(decode::<Telemetry>(&buf, n), Some(t));
    }

    #[test]
    fn long_unix_paths_are_refused_with_advice() {
        let long = PathBuf::from(format!("/tmp/{}", "x".repeat(120)));
        let Err(e) = SockAddr::unix(&long) else {
            panic!("accepted a 125-byte path")
        };
        assert!(e.to_string().contains(ENV_SOCKET_DIR), "{e}");
        assert!(SockAddr::unix(Path::new("/tmp/a.sock")).is_ok());
    }
}
