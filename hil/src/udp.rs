//! The OBU's UDP shim: one frame per datagram in, the session's replies one per datagram out,
//! to whoever sent the datagram. It moves bytes and nothing else.
//!
//! Datagrams move in batches: on Linux every datagram already waiting is received with one
//! `recvmmsg`, and the replies go out with one `sendmmsg` (still one frame per datagram);
//! before it blocks, the shim polls the socket without blocking for a short while
//! ([`ServeOptions::spin`]), so a tick's datagrams arriving a few microseconds apart do not each
//! wake a sleeping process. [`RecvBatch`] and [`send_batch`] are the same calls for the host's
//! end ([`crate::link`]). Elsewhere they fall back to one `recv_from` / `send_to` per datagram.

use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use civs_firmware::config::MAX_FRAME;
use civs_firmware::obu::Session;
use civs_firmware::wire::{self, WireMessage};

/// Datagrams one receive call takes at most (a benchmark tick is 26, `civs hil` paces at 32).
pub const RECV_BATCH: usize = 64;

/// Replies held before they are sent (the session emits at most 5 per datagram).
pub const REPLY_BATCH: usize = 32;

/// Receive buffer the OBU asks for, bytes (Linux caps it at `net.core.rmem_max`): room for
/// several ticks in flight of small datagrams, each of which costs its whole `skb`.
pub const RECV_BUFFER: usize = 1 << 20;

/// Bytes of one receive slot: one byte more than the largest frame, so a longer datagram is
/// cut there and refused as too long.
const SLOT: usize = MAX_FRAME + 1;

/// Why the shim stopped.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// The socket failed.
    #[error("UDP socket failed: {0}")]
    Io(#[from] io::Error),
    /// A reply could not be framed (a firmware bug).
    #[error("a reply could not be framed: {0}")]
    Encode(#[from] wire::EncodeError),
}

/// How the shim waits for datagrams.
#[derive(Clone, Copy, Debug)]
pub struct ServeOptions {
    /// Poll the socket without blocking for this long before blocking on it (zero: block at
    /// once). Spinning costs CPU while the host is busy; sleeping costs a wake-up per batch.
    pub spin: Duration,
}

impl Default for ServeOptions {
    fn default() -> Self {
        ServeOptions { spin: DEFAULT_SPIN }
    }
}

/// [`ServeOptions::spin`] by default (`civs-obu --spin-us`).
pub const DEFAULT_SPIN: Duration = Duration::from_micros(50);

/// Whether a receive may block.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wait {
    /// Return at once, with nothing if nothing waits ([`io::ErrorKind::WouldBlock`]).
    No,
    /// Block until one datagram arrives (or the socket's read timeout), then take what else
    /// waits without blocking.
    ForOne,
}

/// Up to [`RECV_BATCH`] received datagrams with their senders, in arrival order; the buffers
/// are allocated once.
pub struct RecvBatch {
    bufs: Vec<u8>,
    lens: Vec<usize>,
    peers: Vec<Option<SocketAddr>>,
    slots: usize,
    count: usize,
}

impl std::fmt::Debug for RecvBatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecvBatch")
            .field("slots", &self.slots)
            .field("count", &self.count)
            .finish_non_exhaustive()
    }
}

impl RecvBatch {
    /// Room for `slots` datagrams (at least 1, at most [`RECV_BATCH`]).
    pub fn new(slots: usize) -> Self {
        let slots = slots.clamp(1, RECV_BATCH);
        RecvBatch {
            bufs: vec![0u8; slots * SLOT],
            lens: vec![0; slots],
            peers: vec![None; slots],
            slots,
            count: 0,
        }
    }

    /// Datagrams held since the last receive.
    pub fn len(&self) -> usize {
        self.count
    }

    /// Whether the last receive got nothing.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Datagram `i` of the last receive (cut at `MAX_FRAME + 1` bytes) and its sender, if the
    /// system said.
    pub fn get(&self, i: usize) -> Option<(&[u8], Option<SocketAddr>)> {
        if i >= self.count {
            return None;
        }
        let len = *self.lens.get(i)?;
        let data = self.bufs.get(i * SLOT..i * SLOT + len.min(SLOT))?;
        Some((data, self.peers.get(i).copied().flatten()))
    }

    /// Receive up to `max` (at most the batch's slots) datagrams from `socket`, replacing what
    /// the batch held; returns how many. `Wait::No` on an empty socket is `WouldBlock`.
    pub fn recv(&mut self, socket: &UdpSocket, max: usize, wait: Wait) -> io::Result<usize> {
        self.count = 0;
        let max = max.clamp(1, self.slots);
        let n = sys::recv_batch(
            socket,
            &mut self.bufs,
            &mut self.lens,
            &mut self.peers,
            max,
            wait,
        )?;
        self.count = n;
        Ok(n)
    }

    /// Receive as [`RecvBatch::recv`] does, polling without blocking for `spin` first; then
    /// blocking (up to the socket's read timeout).
    pub fn recv_spinning(
        &mut self,
        socket: &UdpSocket,
        max: usize,
        spin: Duration,
    ) -> io::Result<usize> {
        if !spin.is_zero() {
            let started = Instant::now();
            loop {
                match self.recv(socket, max, Wait::No) {
                    Err(e) if e.kind() == io::ErrorKind::WouldBlock => {}
                    other => return other,
                }
                if started.elapsed() >= spin {
                    break;
                }
                std::thread::yield_now();
            }
        }
        self.recv(socket, max, Wait::ForOne)
    }
}

/// Send `datagrams` in order on `socket`, one datagram each, to `to` (`None`: the connected
/// peer), in as few calls as the system allows. A datagram refused with "connection refused"
/// (an ICMP error from an earlier send) is reported as such, with the ones before it sent.
pub fn send_batch<D: AsRef<[u8]>>(
    socket: &UdpSocket,
    datagrams: &[D],
    to: Option<SocketAddr>,
) -> io::Result<()> {
    let mut rest = datagrams;
    while !rest.is_empty() {
        match sys::send_batch(socket, rest, to) {
            Ok(0) => return Err(nothing_sent()),
            Ok(sent) => rest = rest.get(sent..).unwrap_or(&[]),
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(())
}

/// A send call that took none of its datagrams (the system never does this for a non-empty
/// batch; reported rather than skipped, so no frame is lost silently).
fn nothing_sent() -> io::Error {
    io::Error::new(
        io::ErrorKind::WriteZero,
        "the system sent none of the datagrams",
    )
}

/// Replies waiting to be sent, each to the sender of the datagram it answers.
struct Replies {
    bufs: Vec<u8>,
    lens: Vec<usize>,
    peers: Vec<SocketAddr>,
}

impl Replies {
    fn new() -> Self {
        Replies {
            bufs: vec![0u8; REPLY_BATCH * MAX_FRAME],
            lens: Vec::with_capacity(REPLY_BATCH),
            peers: Vec::with_capacity(REPLY_BATCH),
        }
    }

    fn push(
        &mut self,
        socket: &UdpSocket,
        m: &WireMessage,
        peer: SocketAddr,
    ) -> Result<(), ServeError> {
        if self.lens.len() == REPLY_BATCH {
            self.flush(socket)?;
        }
        let k = self.lens.len();
        let slot = self
            .bufs
            .get_mut(k * MAX_FRAME..(k + 1) * MAX_FRAME)
            .unwrap_or(&mut []);
        let len = wire::encode(m, slot)?;
        self.lens.push(len);
        self.peers.push(peer);
        Ok(())
    }

    /// Send every held reply, a run to one peer in one call; a reply to a host that went away
    /// (ICMP "port unreachable" comes back as "connection refused") is dropped.
    fn flush(&mut self, socket: &UdpSocket) -> Result<(), ServeError> {
        let mut at = 0;
        while at < self.lens.len() {
            let peer = self.peers.get(at).copied();
            let run = self
                .peers
                .get(at..)
                .unwrap_or(&[])
                .iter()
                .take_while(|p| Some(**p) == peer)
                .count()
                .max(1);
            let mut datagrams: [&[u8]; REPLY_BATCH] = [&[]; REPLY_BATCH];
            for (j, d) in datagrams.iter_mut().take(run).enumerate() {
                let k = at + j;
                let len = self.lens.get(k).copied().unwrap_or(0);
                *d = self
                    .bufs
                    .get(k * MAX_FRAME..k * MAX_FRAME + len)
                    .unwrap_or(&[]);
            }
            let mut rest = datagrams.get(..run).unwrap_or(&[]);
            while !rest.is_empty() {
                match sys::send_batch(socket, rest, peer) {
                    Ok(0) => {
                        self.lens.clear();
                        self.peers.clear();
                        return Err(nothing_sent().into());
                    }
                    Ok(sent) => rest = rest.get(sent..).unwrap_or(&[]),
                    Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                    Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => {
                        rest = rest.get(1..).unwrap_or(&[]);
                    }
                    Err(e) => {
                        self.lens.clear();
                        self.peers.clear();
                        return Err(e.into());
                    }
                }
            }
            at += run;
        }
        self.lens.clear();
        self.peers.clear();
        Ok(())
    }
}

/// Serve `session` on `socket` until the socket fails; `datagrams` stops after that many
/// received datagrams when given (tests), and then returns how many were received.
pub fn serve(
    socket: &UdpSocket,
    session: &mut Session<'_>,
    datagrams: Option<u64>,
) -> Result<u64, ServeError> {
    serve_with(socket, session, datagrams, ServeOptions::default())
}

/// [`serve`] with how to wait for datagrams.
pub fn serve_with(
    socket: &UdpSocket,
    session: &mut Session<'_>,
    datagrams: Option<u64>,
    options: ServeOptions,
) -> Result<u64, ServeError> {
    let mut batch = RecvBatch::new(RECV_BATCH);
    let mut replies = Replies::new();
    let mut received = 0u64;
    while datagrams.is_none_or(|n| received < n) {
        // Never take more than the caller wants to see.
        let max = datagrams.map_or(RECV_BATCH, |n| {
            usize::try_from(n - received)
                .unwrap_or(RECV_BATCH)
                .min(RECV_BATCH)
        });
        let n = match batch.recv_spinning(socket, max, options.spin) {
            Ok(n) => n,
            // A reply to a host that went away comes back as ICMP "port unreachable" on Linux.
            Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => continue,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e.into()),
        };
        for i in 0..n {
            let Some((data, peer)) = batch.get(i) else {
                continue;
            };
            received += 1;
            let mut decided = false;
            let mut emit = |m: &WireMessage| -> Result<(), ServeError> {
                decided |= matches!(m, WireMessage::Decision(_));
                // A datagram whose sender the system did not name cannot be answered.
                match peer {
                    Some(p) => replies.push(socket, m, p),
                    None => Ok(()),
                }
            };
            session.on_datagram(data, &mut emit)?;
            // A decision goes out before the next tick in the batch is decided.
            if decided && i + 1 < n {
                replies.flush(socket)?;
            }
        }
        replies.flush(socket)?;
    }
    Ok(received)
}

/// Wait until `socket` has something to receive (a datagram, or an error to report), at most
/// `timeout`; returns whether it has.
pub fn wait_readable(socket: &UdpSocket, timeout: Duration) -> io::Result<bool> {
    sys::wait_readable(socket, timeout)
}

/// Ask for a receive buffer of `bytes` on `socket` (the system may give less); returns what
/// the system reports it gave.
pub fn set_recv_buffer(socket: &UdpSocket, bytes: usize) -> io::Result<usize> {
    sys::set_recv_buffer(socket, bytes)
}

#[cfg(target_os = "linux")]
mod sys {
    //! `recvmmsg` / `sendmmsg` through `libc`: the only `unsafe` of the shim, each call on
    //! buffers this module owns for the call's duration.

    use std::io;
    use std::mem::{size_of, zeroed};
    use std::net::{SocketAddr, SocketAddrV4, SocketAddrV6, UdpSocket};
    use std::os::fd::AsRawFd;
    use std::time::Duration;

    use super::{Wait, RECV_BATCH, SLOT};

    /// `addr` as a `sockaddr_storage` and its length.
    fn to_raw(addr: SocketAddr) -> (libc::sockaddr_storage, libc::socklen_t) {
        // SAFETY: an all-zero sockaddr_storage is a valid (AF_UNSPEC) value.
        let mut storage: libc::sockaddr_storage = unsafe { zeroed() };
        let len = match addr {
            SocketAddr::V4(a) => {
                let sin = libc::sockaddr_in {
                    sin_family: libc::AF_INET as libc::sa_family_t,
                    sin_port: a.port().to_be(),
                    sin_addr: libc::in_addr {
                        s_addr: u32::from_ne_bytes(a.ip().octets()),
                    },
                    sin_zero: [0; 8],
                };
                // SAFETY: sockaddr_storage is larger than, and aligned for, sockaddr_in.
                unsafe { std::ptr::write((&raw mut storage).cast::<libc::sockaddr_in>(), sin) };
                size_of::<libc::sockaddr_in>()
            }
            SocketAddr::V6(a) => {
                let sin6 = libc::sockaddr_in6 {
                    sin6_family: libc::AF_INET6 as libc::sa_family_t,
                    sin6_port: a.port().to_be(),
                    sin6_flowinfo: a.flowinfo(),
                    sin6_addr: libc::in6_addr {
                        s6_addr: a.ip().octets(),
                    },
                    sin6_scope_id: a.scope_id(),
                };
                // SAFETY: sockaddr_storage is larger than, and aligned for, sockaddr_in6.
                unsafe { std::ptr::write((&raw mut storage).cast::<libc::sockaddr_in6>(), sin6) };
                size_of::<libc::sockaddr_in6>()
            }
        };
        (storage, len as libc::socklen_t)
    }

    /// The address the system wrote into `storage`, if it is an IP address.
    fn from_raw(storage: &libc::sockaddr_storage, len: libc::socklen_t) -> Option<SocketAddr> {
        let len = len as usize;
        match i32::from(storage.ss_family) {
            libc::AF_INET if len >= size_of::<libc::sockaddr_in>() => {
                // SAFETY: the family says the storage holds a sockaddr_in.
                let sin: libc::sockaddr_in =
                    unsafe { std::ptr::read((&raw const *storage).cast()) };
                Some(SocketAddr::V4(SocketAddrV4::new(
                    sin.sin_addr.s_addr.to_ne_bytes().into(),
                    u16::from_be(sin.sin_port),
                )))
            }
            libc::AF_INET6 if len >= size_of::<libc::sockaddr_in6>() => {
                // SAFETY: the family says the storage holds a sockaddr_in6.
                let sin6: libc::sockaddr_in6 =
                    unsafe { std::ptr::read((&raw const *storage).cast()) };
                Some(SocketAddr::V6(SocketAddrV6::new(
                    sin6.sin6_addr.s6_addr.into(),
                    u16::from_be(sin6.sin6_port),
                    sin6.sin6_flowinfo,
                    sin6.sin6_scope_id,
                )))
            }
            _ => None,
        }
    }

    pub(super) fn recv_batch(
        socket: &UdpSocket,
        bufs: &mut [u8],
        lens: &mut [usize],
        peers: &mut [Option<SocketAddr>],
        max: usize,
        wait: Wait,
    ) -> io::Result<usize> {
        let max = max
            .min(RECV_BATCH)
            .min(lens.len())
            .min(peers.len())
            .min(bufs.len() / SLOT);
        // SAFETY: all-zero iovec, mmsghdr and sockaddr_storage are valid values (null
        // pointers, zero lengths).
        let mut iov: [libc::iovec; RECV_BATCH] = unsafe { zeroed() };
        let mut names: [libc::sockaddr_storage; RECV_BATCH] = unsafe { zeroed() };
        let mut hdrs: [libc::mmsghdr; RECV_BATCH] = unsafe { zeroed() };
        for ((chunk, v), (name, h)) in bufs
            .chunks_exact_mut(SLOT)
            .zip(iov.iter_mut())
            .zip(names.iter_mut().zip(hdrs.iter_mut()))
            .take(max)
        {
            v.iov_base = chunk.as_mut_ptr().cast();
            v.iov_len = chunk.len();
            h.msg_hdr.msg_name = (name as *mut libc::sockaddr_storage).cast();
            h.msg_hdr.msg_namelen = size_of::<libc::sockaddr_storage>() as libc::socklen_t;
            h.msg_hdr.msg_iov = v;
            h.msg_hdr.msg_iovlen = 1;
        }
        let flags = match wait {
            Wait::No => libc::MSG_DONTWAIT,
            Wait::ForOne => libc::MSG_WAITFORONE,
        };
        // SAFETY: the first `max` headers point at `max` disjoint SLOT-byte buffers of `bufs`
        // and at `names`, all alive and unaliased until the call returns; no timeout.
        let n = unsafe {
            libc::recvmmsg(
                socket.as_raw_fd(),
                hdrs.as_mut_ptr(),
                max as libc::c_uint,
                flags,
                std::ptr::null_mut(),
            )
        };
        if n < 0 {
            return Err(io::Error::last_os_error());
        }
        let n = (n as usize).min(max);
        for (k, h) in hdrs.iter().enumerate().take(n) {
            if let Some(len) = lens.get_mut(k) {
                *len = (h.msg_len as usize).min(SLOT);
            }
            if let (Some(peer), Some(name)) = (peers.get_mut(k), names.get(k)) {
                *peer = from_raw(name, h.msg_hdr.msg_namelen);
            }
        }
        Ok(n)
    }

    /// Send up to [`RECV_BATCH`] of `datagrams` in one `sendmmsg`; returns how many went.
    pub(super) fn send_batch<D: AsRef<[u8]>>(
        socket: &UdpSocket,
        datagrams: &[D],
        to: Option<SocketAddr>,
    ) -> io::Result<usize> {
        const MAX: usize = RECV_BATCH;
        let n = datagrams.len().min(MAX);
        let (mut name, name_len) = match to {
            Some(a) => to_raw(a),
            // SAFETY: as in `to_raw`.
            None => (unsafe { zeroed() }, 0),
        };
        // SAFETY: all-zero iovec and mmsghdr are valid values.
        let mut iov: [libc::iovec; MAX] = unsafe { zeroed() };
        let mut hdrs: [libc::mmsghdr; MAX] = unsafe { zeroed() };
        let name_ptr: *mut libc::c_void = if to.is_some() {
            (&raw mut name).cast()
        } else {
            std::ptr::null_mut()
        };
        for ((d, v), h) in datagrams
            .iter()
            .zip(iov.iter_mut())
            .zip(hdrs.iter_mut())
            .take(n)
        {
            // The kernel only reads from a send's buffers.
            let d = d.as_ref();
            v.iov_base = d.as_ptr().cast_mut().cast();
            v.iov_len = d.len();
            h.msg_hdr.msg_name = name_ptr;
            h.msg_hdr.msg_namelen = name_len;
            h.msg_hdr.msg_iov = v;
            h.msg_hdr.msg_iovlen = 1;
        }
        // SAFETY: the first `n` headers point at the `n` datagrams and at `name`, all alive
        // until the call returns; sendmmsg does not write through them.
        let sent =
            unsafe { libc::sendmmsg(socket.as_raw_fd(), hdrs.as_mut_ptr(), n as libc::c_uint, 0) };
        if sent < 0 {
            return Err(io::Error::last_os_error());
        }
        Ok(sent as usize)
    }

    pub(super) fn wait_readable(socket: &UdpSocket, timeout: Duration) -> io::Result<bool> {
        let mut fds = libc::pollfd {
            fd: socket.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        let ts = libc::timespec {
            tv_sec: libc::time_t::try_from(timeout.as_secs()).unwrap_or(libc::time_t::MAX),
            // Below 10^9: fits a c_long everywhere.
            tv_nsec: timeout.subsec_nanos() as libc::c_long,
        };
        // SAFETY: one pollfd and one timespec, alive across the call; no signal mask.
        let rc = unsafe { libc::ppoll(&raw mut fds, 1, &raw const ts, std::ptr::null()) };
        match rc {
            rc if rc < 0 => {
                let e = io::Error::last_os_error();
                // A signal: the caller looks at its clock and asks again.
                if e.kind() == io::ErrorKind::Interrupted {
                    Ok(false)
                } else {
                    Err(e)
                }
            }
            0 => Ok(false),
            _ => Ok(true),
        }
    }

    pub(super) fn set_recv_buffer(socket: &UdpSocket, bytes: usize) -> io::Result<usize> {
        let fd = socket.as_raw_fd();
        let want = libc::c_int::try_from(bytes).unwrap_or(libc::c_int::MAX);
        let len = size_of::<libc::c_int>() as libc::socklen_t;
        // SAFETY: SO_RCVBUF takes and gives one c_int, which lives across each call.
        let rc = unsafe {
            libc::setsockopt(
                fd,
                libc::SOL_SOCKET,
                libc::SO_RCVBUF,
                (&raw const want).cast(),
                len,
            )
        };
        if rc != 0 {
            return Err(io::Error::last_os_error());
        }
        let mut got: libc::c_int = 0;
        let mut got_len = len;
        // SAFETY: as above.
        let rc = unsafe {
            libc::getsockopt(
                fd,
                libc::SOL_SOCKET,
                libc::SO_RCVBUF,
                (&raw mut got).cast(),
                &raw mut got_len,
            )
        };
        if rc != 0 {
            return Err(io::Error::last_os_error());
        }
        Ok(usize::try_from(got).unwrap_or(0))
    }
}

#[cfg(not(target_os = "linux"))]
mod sys {
    //! One `recv_from` / `send_to` per datagram where there is no `recvmmsg`.

    use std::io;
    use std::net::{SocketAddr, UdpSocket};
    use std::time::Duration;

    use super::{Wait, SLOT};

    pub(super) fn recv_batch(
        socket: &UdpSocket,
        bufs: &mut [u8],
        lens: &mut [usize],
        peers: &mut [Option<SocketAddr>],
        max: usize,
        wait: Wait,
    ) -> io::Result<usize> {
        let mut n = 0;
        let result = (|| {
            for ((chunk, len), peer) in bufs
                .chunks_exact_mut(SLOT)
                .zip(lens.iter_mut())
                .zip(peers.iter_mut())
                .take(max)
            {
                socket.set_nonblocking(n > 0 || wait == Wait::No)?;
                match socket.recv_from(chunk) {
                    Ok((got, from)) => {
                        *len = got;
                        *peer = Some(from);
                        n += 1;
                    }
                    // What was received is kept; a later error comes back on the next call.
                    Err(_) if n > 0 => break,
                    Err(e) => return Err(e),
                }
            }
            Ok(())
        })();
        socket.set_nonblocking(false)?;
        result.map(|()| n)
    }

    pub(super) fn send_batch<D: AsRef<[u8]>>(
        socket: &UdpSocket,
        datagrams: &[D],
        to: Option<SocketAddr>,
    ) -> io::Result<usize> {
        let Some(d) = datagrams.first().map(AsRef::as_ref) else {
            return Ok(0);
        };
        match to {
            Some(a) => socket.send_to(d, a)?,
            None => socket.send(d)?,
        };
        Ok(1)
    }

    pub(super) fn wait_readable(socket: &UdpSocket, timeout: Duration) -> io::Result<bool> {
        if timeout.is_zero() {
            return Ok(false);
        }
        socket.set_read_timeout(Some(timeout))?;
        match socket.peek(&mut [0u8; 1]) {
            Ok(_) => Ok(true),
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) =>
            {
                Ok(false)
            }
            // Errors (connection refused) are for the receive to report.
            Err(_) => Ok(true),
        }
    }

    pub(super) fn set_recv_buffer(_: &UdpSocket, bytes: usize) -> io::Result<usize> {
        Ok(bytes)
    }
}
