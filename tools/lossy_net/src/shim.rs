//! The preloaded part: the exported `sendto`, the queue of held datagrams and the thread that
//! sends them when due, the constructor that reads the settings at load time and the exit
//! handler that writes the report.

use std::cmp::Ordering;
use std::collections::BinaryHeap;
use std::mem::size_of;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::sync::{Condvar, Mutex, MutexGuard, Once, OnceLock, PoisonError};
use std::time::{Duration, Instant};

use libc::{c_int, c_void, sa_family_t, size_t, sockaddr, sockaddr_storage, socklen_t, ssize_t};

use crate::config::Config;
use crate::fate::{Fate, Impairment};
use crate::report::Report;

/// libc's `sendto`.
type SendTo = unsafe extern "C" fn(
    c_int,
    *const c_void,
    size_t,
    c_int,
    *const sockaddr,
    socklen_t,
) -> ssize_t;

/// A datagram waiting for its due time.
struct Held {
    due: Instant,
    /// Order of arrival, so datagrams due at the same instant leave in the order sent.
    seq: u64,
    /// A duplicate of the caller's socket (closed once sent).
    fd: c_int,
    flags: c_int,
    addr: sockaddr_storage,
    addr_len: socklen_t,
    data: Vec<u8>,
}

impl PartialEq for Held {
    fn eq(&self, other: &Self) -> bool {
        (self.due, self.seq) == (other.due, other.seq)
    }
}

impl Eq for Held {}

impl PartialOrd for Held {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Held {
    /// Reversed: `BinaryHeap` is a max-heap, and the earliest due must come out first.
    fn cmp(&self, other: &Self) -> Ordering {
        (other.due, other.seq).cmp(&(self.due, self.seq))
    }
}

#[derive(Default)]
struct Counters {
    datagrams: AtomicU64,
    dropped: AtomicU64,
    sent_at_once: AtomicU64,
    delayed: AtomicU64,
    delivered_delayed: AtomicU64,
    send_errors: AtomicU64,
    pending: AtomicU64,
}

/// The shim of a process whose environment asks for an impairment.
struct Shim {
    config: Config,
    fate: Mutex<Impairment>,
    counters: Counters,
    held: Mutex<BinaryHeap<Held>>,
    ready: Condvar,
    next_seq: AtomicU64,
    sender: Once,
}

static REAL_SENDTO: OnceLock<SendTo> = OnceLock::new();
static SHIM: OnceLock<Option<Shim>> = OnceLock::new();

fn die(message: &str) -> ! {
    eprintln!("egtqc_lossy_net: {message}");
    std::process::abort()
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

fn real_sendto() -> SendTo {
    *REAL_SENDTO.get_or_init(|| {
        // SAFETY: the name is NUL-terminated; RTLD_NEXT looks past this library, so it finds
        // libc's definition, not ours.
        let p = unsafe { libc::dlsym(libc::RTLD_NEXT, c"sendto".as_ptr()) };
        if p.is_null() {
            die("dlsym(RTLD_NEXT, \"sendto\") found no sendto to wrap");
        }
        // SAFETY: the symbol is libc's `sendto`, whose C signature `SendTo` is.
        unsafe { std::mem::transmute::<*mut c_void, SendTo>(p) }
    })
}

/// The shim, or `None` when the environment asks for nothing (every call passes through).
/// A setting that does not parse stops the process: an unimpaired run must not be taken for
/// an impaired one.
fn shim() -> Option<&'static Shim> {
    SHIM.get_or_init(|| match Config::from_lookup(|k| std::env::var(k).ok()) {
        Ok(None) => None,
        Ok(Some(config)) => Some(Shim {
            fate: Mutex::new(Impairment::new(&config)),
            config,
            counters: Counters::default(),
            held: Mutex::new(BinaryHeap::new()),
            ready: Condvar::new(),
            next_seq: AtomicU64::new(0),
            sender: Once::new(),
        }),
        Err(e) => die(&e.to_string()),
    })
    .as_ref()
}

/// Runs when the library is loaded, before `main`: resolves the real `sendto`, reads the
/// settings (so a bad one fails at start, not at the first send) and registers the report.
extern "C" fn load() {
    real_sendto();
    if shim().is_some() {
        // SAFETY: registers a function of no arguments that never unwinds (it only formats
        // and writes).
        if unsafe { libc::atexit(report_at_exit) } != 0 {
            die("atexit failed: no report could be written");
        }
    }
}

#[used]
#[link_section = ".init_array"]
static LOAD: extern "C" fn() = load;

extern "C" fn report_at_exit() {
    let Some(shim) = SHIM.get().and_then(Option::as_ref) else {
        return;
    };
    let c = &shim.counters;
    let report = Report {
        datagrams: c.datagrams.load(Relaxed),
        dropped: c.dropped.load(Relaxed),
        sent_at_once: c.sent_at_once.load(Relaxed),
        delayed: c.delayed.load(Relaxed),
        delivered_delayed: c.delivered_delayed.load(Relaxed),
        send_errors: c.send_errors.load(Relaxed),
        pending_at_exit: c.pending.load(Relaxed),
        ..Report::new(std::process::id(), &shim.config)
    };
    // Children inherit LD_PRELOAD (a shell, a tool the process runs): those that sent no
    // datagram say nothing, so they neither clutter stderr nor add empty lines to the file.
    if report.datagrams == 0 {
        return;
    }
    let line = report.to_json();
    match &shim.config.report {
        // Appended, one line per process, so the processes sharing a file each keep theirs.
        Some(path) => {
            let written = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(path)
                .and_then(|mut f| {
                    std::io::Write::write_all(&mut f, format!("{line}\n").as_bytes())
                });
            if let Err(e) = written {
                eprintln!(
                    "egtqc_lossy_net: cannot write {}: {e}; {line}",
                    path.display()
                );
            }
        }
        None => eprintln!("{line}"),
    }
}

/// Whether this send is a UDP datagram to an IP address (the only kind impaired).
///
/// # Safety
/// `addr` is null or points at `addr_len` readable bytes (`sendto`'s own contract).
unsafe fn is_udp(fd: c_int, addr: *const sockaddr, addr_len: socklen_t) -> bool {
    if addr.is_null() || (addr_len as usize) < size_of::<sa_family_t>() {
        return false;
    }
    // SAFETY: at least the family's bytes are readable (checked above); unaligned-safe.
    let family = c_int::from(unsafe { std::ptr::addr_of!((*addr).sa_family).read_unaligned() });
    if family != libc::AF_INET && family != libc::AF_INET6 {
        return false;
    }
    let mut kind: c_int = 0;
    let mut len = size_of::<c_int>() as socklen_t;
    // SAFETY: `kind` and `len` are valid for writes of the sizes given.
    let r = unsafe {
        libc::getsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_TYPE,
            std::ptr::addr_of_mut!(kind).cast(),
            &mut len,
        )
    };
    r == 0 && kind == libc::SOCK_DGRAM
}

impl Shim {
    /// Copies the datagram and queues it to be sent after `wait`, on a duplicate of `fd`.
    ///
    /// # Safety
    /// `buf` points at `len` readable bytes and `addr` at `addr_len` (`sendto`'s contract).
    unsafe fn hold(
        &'static self,
        fd: c_int,
        (buf, len): (*const c_void, size_t),
        flags: c_int,
        (addr, addr_len): (*const sockaddr, socklen_t),
        wait: Duration,
    ) {
        let data = if len == 0 || buf.is_null() {
            Vec::new()
        } else {
            // SAFETY: the caller's buffer, `len` bytes (the contract above).
            unsafe { std::slice::from_raw_parts(buf.cast::<u8>(), len) }.to_vec()
        };
        // SAFETY: sockaddr_storage is plain bytes; all zeros is a valid value.
        let mut storage: sockaddr_storage = unsafe { std::mem::zeroed() };
        let n = (addr_len as usize).min(size_of::<sockaddr_storage>());
        // SAFETY: `n` bytes are readable at `addr` (contract) and fit into `storage`.
        unsafe {
            std::ptr::copy_nonoverlapping(
                addr.cast::<u8>(),
                std::ptr::addr_of_mut!(storage).cast::<u8>(),
                n,
            );
        }
        // SAFETY: duplicating a descriptor the caller just sent on; close-on-exec so children
        // started meanwhile do not inherit it.
        let dup = unsafe { libc::fcntl(fd, libc::F_DUPFD_CLOEXEC, 0) };
        if dup < 0 {
            self.counters.send_errors.fetch_add(1, Relaxed);
            return;
        }
        self.counters.delayed.fetch_add(1, Relaxed);
        self.counters.pending.fetch_add(1, Relaxed);
        let held = Held {
            due: Instant::now() + wait,
            seq: self.next_seq.fetch_add(1, Relaxed),
            fd: dup,
            flags,
            addr: storage,
            addr_len: n as socklen_t,
            data,
        };
        self.sender.call_once(|| {
            if let Err(e) = std::thread::Builder::new()
                .name("lossy-net".into())
                .spawn(move || self.send_when_due())
            {
                die(&format!("cannot start the sender thread: {e}"));
            }
        });
        lock(&self.held).push(held);
        self.ready.notify_one();
    }

    /// The sender thread: sends each held datagram at its due time, earliest first.
    fn send_when_due(&'static self) {
        let real = real_sendto();
        let mut held = lock(&self.held);
        loop {
            let now = Instant::now();
            let wait = match held.peek() {
                None => None,
                Some(h) if h.due > now => Some(h.due - now),
                Some(_) => {
                    let Some(h) = held.pop() else { continue };
                    drop(held);
                    // SAFETY: `h.fd` is our own duplicate, `h.addr` holds `h.addr_len` bytes
                    // of the caller's address and `h.data` the payload.
                    let r = unsafe {
                        real(
                            h.fd,
                            h.data.as_ptr().cast(),
                            h.data.len(),
                            h.flags,
                            std::ptr::addr_of!(h.addr).cast(),
                            h.addr_len,
                        )
                    };
                    // SAFETY: closing our own duplicate, used by nobody else.
                    unsafe { libc::close(h.fd) };
                    let counter = if r < 0 {
                        &self.counters.send_errors
                    } else {
                        &self.counters.delivered_delayed
                    };
                    counter.fetch_add(1, Relaxed);
                    self.counters.pending.fetch_sub(1, Relaxed);
                    held = lock(&self.held);
                    continue;
                }
            };
            held = match wait {
                None => self
                    .ready
                    .wait(held)
                    .unwrap_or_else(PoisonError::into_inner),
                Some(d) => {
                    self.ready
                        .wait_timeout(held, d)
                        .unwrap_or_else(PoisonError::into_inner)
                        .0
                }
            };
        }
    }
}

/// libc's `sendto`, impaired for UDP datagrams to IP addresses as the environment asks.
///
/// # Safety
/// `sendto`'s own contract: `buf` holds `len` readable bytes, `addr` is null or holds
/// `addr_len` readable bytes.
#[no_mangle]
pub unsafe extern "C" fn sendto(
    fd: c_int,
    buf: *const c_void,
    len: size_t,
    flags: c_int,
    addr: *const sockaddr,
    addr_len: socklen_t,
) -> ssize_t {
    let real = real_sendto();
    // SAFETY (both `real` calls and `is_udp`, `hold`): the caller's arguments, passed on
    // under the same contract.
    let Some(shim) = shim().filter(|_| unsafe { is_udp(fd, addr, addr_len) }) else {
        return unsafe { real(fd, buf, len, flags, addr, addr_len) };
    };
    shim.counters.datagrams.fetch_add(1, Relaxed);
    let fate = lock(&shim.fate).decide();
    match fate {
        Fate::Drop => {
            shim.counters.dropped.fetch_add(1, Relaxed);
            len as ssize_t
        }
        Fate::Send(wait) if wait.is_zero() => {
            shim.counters.sent_at_once.fetch_add(1, Relaxed);
            let r = unsafe { real(fd, buf, len, flags, addr, addr_len) };
            if r < 0 {
                shim.counters.send_errors.fetch_add(1, Relaxed);
            }
            r
        }
        Fate::Send(wait) => {
            unsafe { shim.hold(fd, (buf, len), flags, (addr, addr_len), wait) };
            len as ssize_t
        }
    }
}
