//! `libegtqc_lossy_net.so`: a lossy, slow network for one process, in user space. Preloaded
//! (`LD_PRELOAD=target/release/libegtqc_lossy_net.so`), it wraps libc's `sendto` and, as the
//! environment asks ([`config`]), drops each UDP datagram with probability
//! `EGTQC_LOSSY_LOSS` and sends the rest after `EGTQC_LOSSY_DELAY_MS ± EGTQC_LOSSY_JITTER_MS`
//! (uniform) from a background thread holding them by due time. The wrapped call returns at
//! once as if the datagram had been sent, as the kernel does when netem holds it in its
//! queue; jitter reorders datagrams as netem's does. At exit it reports what it did (one JSON
//! line, appended to `EGTQC_LOSSY_REPORT` or written to stderr; none from a process that sent
//! no datagram), so a measurement can say how much was lost.
//!
//! Why not `tc qdisc add dev lo root netem loss 5% delay 20ms 5ms` in a network namespace,
//! which is what issue 35 asked for: the sandbox's kernel (6.18, built without modules, no
//! modprobe) has no `sch_netem` (`Error: Specified qdisc kind is unknown.`), no tc actions to
//! drop with (`gact`, `police`: `Failed to load TC action module`), no `matchall`, `basic`
//! or `flower` classifier, and no iptables/nftables (`statistic` match). `tbf` exists but
//! only shapes. So the impairment sits in front of the socket instead of behind it.
//!
//! What it touches: `sendto` calls with an IPv4 or IPv6 destination on a datagram socket,
//! which is how RustDDS 0.15.1 sends every RTPS message (`UDPSender::raw_send` →
//! `std::net::UdpSocket::send_to`; `strace -e trace=network` of sim_bridge shows no
//! `sendmsg`/`sendmmsg`). Netlink, Unix sockets and TCP pass through untouched. Receiving is
//! not impaired: with every participant preloaded, each direction is impaired once, at its
//! sender, as netem on `lo` impairs each packet once on its way out.
//!
//! Limits: datagrams still held when the process exits are never sent (counted as
//! `pending_at_exit`); a held datagram goes out on a duplicate of its socket (`dup`), so a
//! socket closed meanwhile still sends it, as a kernel would; the real send's own errors
//! (`EAGAIN` of a full socket buffer) are counted, not retried.
// The shim is FFI from end to end: exported C symbols, `dlsym`, raw sockets. Each block says
// why it is sound.
#![allow(unsafe_code)]

pub mod config;
pub mod fate;
mod report;
mod shim;

pub use report::Report;
