//! The host's end of one OBU over UDP: send a tick's datagrams, paced, and collect the OBU's
//! replies up to a `Ping`/`Pong` barrier, with a timeout. Each run of datagrams goes out in one
//! `sendmmsg` (one frame per datagram still), the replies come in with `recvmmsg`, and the
//! host polls briefly before it sleeps on the socket ([`ObuLink::set_spin`]).

use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use civs_firmware::config::MAX_FRAME;
use civs_firmware::wire::{self, FrameError, ObuCounters, WireMessage};

use crate::udp::{self, RecvBatch, Wait};

/// Datagrams sent before the host waits for the OBU to catch up (a `Ping` it must answer):
/// bounds what sits in the OBU's receive buffer (a tick can be hundreds of datagrams, and
/// Linux's default UDP receive buffer is about 200 kB).
pub const PACE_DATAGRAMS: usize = 32;

/// Why an exchange with an OBU failed.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// No `Pong` within the timeout: the OBU is silent, stopped or killed.
    #[error("OBU {name} ({addr}) did not answer within {} ms", waited.as_millis())]
    Timeout {
        /// The OBU's name.
        name: String,
        /// Its address.
        addr: SocketAddr,
        /// How long the host waited.
        waited: Duration,
    },
    /// The socket failed (on loopback a killed OBU shows as "connection refused").
    #[error("OBU {name} ({addr}): {source}")]
    Io {
        /// The OBU's name.
        name: String,
        /// Its address.
        addr: SocketAddr,
        /// The error.
        source: io::Error,
    },
    /// The OBU sent a datagram that is not a frame.
    #[error("OBU {name} ({addr}) sent a bad frame: {source}")]
    BadReply {
        /// The OBU's name.
        name: String,
        /// Its address.
        addr: SocketAddr,
        /// Why it is not a frame.
        source: FrameError,
    },
    /// The CAN link failed (bus error or timeout, ISO-TP refusal).
    #[error("OBU {name} ({addr}) over CAN")]
    Can {
        /// The OBU's name.
        name: String,
        /// Its bus and identifiers.
        addr: String,
        /// What failed.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A message could not be framed (a firmware bug).
    #[error("a message for OBU {name} could not be framed: {source}")]
    Encode {
        /// The OBU's name.
        name: String,
        /// Why.
        source: wire::EncodeError,
    },
}

/// The host's end of one OBU over any transport: what `civs hil` needs of it.
pub trait Link: Send {
    /// The OBU's name.
    fn name(&self) -> &str;
    /// Where it is (an address, a bus and identifiers).
    fn place(&self) -> String;
    /// Send a tick's frames in order and return every message the OBU sent meanwhile, up to a
    /// `Ping`/`Pong` barrier (the `Pong`s left out).
    fn exchange(&mut self, frames: &[Vec<u8>]) -> Result<Vec<WireMessage>, LinkError>;
    /// Tell the OBU to forget its state window, and wait until it has.
    fn reset(&mut self) -> Result<(), LinkError> {
        let reset = frame_of(self.name(), &WireMessage::Reset)?;
        self.exchange(&[reset]).map(|_| ())
    }
    /// The OBU session's counters.
    fn counters(&mut self) -> Result<Option<ObuCounters>, LinkError> {
        let ask = frame_of(self.name(), &WireMessage::GetCounters)?;
        let replies = self.exchange(&[ask])?;
        Ok(replies.into_iter().find_map(|m| match m {
            WireMessage::Counters(c) => Some(c),
            _ => None,
        }))
    }
}

/// `message` framed, for OBU `name` (named in the error).
pub fn frame_of(name: &str, message: &WireMessage) -> Result<Vec<u8>, LinkError> {
    let mut out = vec![0u8; MAX_FRAME];
    let len = wire::encode(message, &mut out).map_err(|source| LinkError::Encode {
        name: name.into(),
        source,
    })?;
    out.truncate(len);
    Ok(out)
}

impl Link for ObuLink {
    fn name(&self) -> &str {
        &self.name
    }
    fn place(&self) -> String {
        self.addr.to_string()
    }
    fn exchange(&mut self, frames: &[Vec<u8>]) -> Result<Vec<WireMessage>, LinkError> {
        ObuLink::exchange(self, frames)
    }
}

/// How long the host polls its socket without blocking before it sleeps on it, by default
/// ([`ObuLink::set_spin`]): about one lock-step round trip on loopback (p50 80–130 µs, see
/// `docs/hil.md`), so an answer is usually caught awake.
pub const DEFAULT_SPIN: Duration = Duration::from_micros(100);

/// Datagrams one receive takes at most on the host (an OBU answers a tick with a decision, its
/// CPM, a fault and the barrier's `Pong`).
const HOST_RECV_BATCH: usize = 8;

/// One OBU as the host sees it.
#[derive(Debug)]
pub struct ObuLink {
    name: String,
    addr: SocketAddr,
    socket: UdpSocket,
    timeout: Duration,
    spin: Duration,
    nonce: u32,
    /// What the last receive got, and how much of it has been read.
    rx: RecvBatch,
    next: usize,
}

impl ObuLink {
    /// A link from an ephemeral local port (on the interface that reaches `addr`) to the OBU at
    /// `addr`; `timeout` bounds each wait for an answer.
    pub fn connect(name: &str, addr: SocketAddr, timeout: Duration) -> io::Result<ObuLink> {
        let local: SocketAddr = if addr.is_ipv4() {
            "0.0.0.0:0".parse().map_err(io::Error::other)?
        } else {
            "[::]:0".parse().map_err(io::Error::other)?
        };
        let socket = UdpSocket::bind(local)?;
        socket.connect(addr)?;
        Ok(ObuLink {
            name: name.into(),
            addr,
            socket,
            timeout,
            spin: DEFAULT_SPIN,
            nonce: 0,
            rx: RecvBatch::new(HOST_RECV_BATCH),
            next: 0,
        })
    }

    /// Poll for answers without blocking for `spin` before sleeping on the socket (zero: sleep
    /// at once; spinning costs a core while the OBU decides).
    pub fn set_spin(&mut self, spin: Duration) {
        self.spin = spin;
    }

    /// The OBU's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The OBU's address.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    fn io(&self, source: io::Error) -> LinkError {
        LinkError::Io {
            name: self.name.clone(),
            addr: self.addr,
            source,
        }
    }

    /// Frame `message` into a datagram.
    pub fn frame(&self, message: &WireMessage) -> Result<Vec<u8>, LinkError> {
        frame_of(&self.name, message)
    }

    /// Send one datagram as it is.
    pub fn send_raw(&self, datagram: &[u8]) -> Result<(), LinkError> {
        self.socket
            .send(datagram)
            .map(|_| ())
            .map_err(|e| self.io(e))
    }

    /// Send `datagrams` in order, one each, in as few system calls as it allows (`sendmmsg`).
    pub fn send_all<D: AsRef<[u8]>>(&self, datagrams: &[D]) -> Result<(), LinkError> {
        udp::send_batch(&self.socket, datagrams, None).map_err(|e| self.io(e))
    }

    /// Send `datagrams` in order, pausing for a barrier every [`PACE_DATAGRAMS`], then a last
    /// barrier; returns every message the OBU sent meanwhile, in order (the `Pong`s left out).
    /// Each run of datagrams goes out with its `Ping` in one `sendmmsg`.
    pub fn exchange(&mut self, datagrams: &[Vec<u8>]) -> Result<Vec<WireMessage>, LinkError> {
        let mut replies = Vec::new();
        let mut chunks = datagrams.chunks(PACE_DATAGRAMS);
        let mut chunk = chunks.next().unwrap_or(&[]);
        loop {
            let (nonce, ping, ping_len) = self.next_ping()?;
            let mut refs: [&[u8]; PACE_DATAGRAMS + 1] = [&[]; PACE_DATAGRAMS + 1];
            for (r, d) in refs.iter_mut().zip(chunk) {
                *r = d;
            }
            if let Some(r) = refs.get_mut(chunk.len()) {
                *r = ping.get(..ping_len).unwrap_or(&[]);
            }
            self.send_all(refs.get(..=chunk.len()).unwrap_or(&[]))?;
            self.await_pong(nonce, &mut replies)?;
            match chunks.next() {
                Some(c) => chunk = c,
                None => return Ok(replies),
            }
        }
    }

    /// The next barrier's nonce and its `Ping`, framed.
    fn next_ping(&mut self) -> Result<(u32, [u8; 32], usize), LinkError> {
        self.nonce = self.nonce.wrapping_add(1);
        let nonce = self.nonce;
        let mut ping = [0u8; 32];
        let len = wire::encode(&WireMessage::Ping { nonce }, &mut ping).map_err(|source| {
            LinkError::Encode {
                name: self.name.clone(),
                source,
            }
        })?;
        Ok((nonce, ping, len))
    }

    /// Send a `Ping` and collect messages until its `Pong` arrives (or the timeout).
    pub fn barrier(&mut self, replies: &mut Vec<WireMessage>) -> Result<(), LinkError> {
        let (nonce, ping, len) = self.next_ping()?;
        self.send_raw(ping.get(..len).unwrap_or(&[]))?;
        self.await_pong(nonce, replies)
    }

    fn await_pong(&mut self, nonce: u32, replies: &mut Vec<WireMessage>) -> Result<(), LinkError> {
        let started = Instant::now();
        loop {
            let left = self.timeout.saturating_sub(started.elapsed());
            match self.recv_within(left)? {
                WireMessage::Pong { nonce: n } if n == nonce => return Ok(()),
                // A late answer to an earlier barrier.
                WireMessage::Pong { .. } => {}
                other => replies.push(other),
            }
        }
    }

    /// The next message from the OBU, waiting at most the link's timeout.
    pub fn recv(&mut self) -> Result<WireMessage, LinkError> {
        self.recv_within(self.timeout)
    }

    /// Fill the receive batch: what waits now, else what arrives while spinning, else sleep on
    /// the socket until `left` has passed.
    fn fill(&mut self, left: Duration) -> Result<(), LinkError> {
        let started = Instant::now();
        let mut spun = false;
        loop {
            match self.rx.recv(&self.socket, HOST_RECV_BATCH, Wait::No) {
                Ok(_) => {
                    self.next = 0;
                    return Ok(());
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {}
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(self.io(e)),
            }
            let elapsed = started.elapsed();
            if !spun && elapsed < self.spin.min(left) {
                std::thread::yield_now();
                continue;
            }
            spun = true;
            let rest = left.saturating_sub(elapsed);
            if rest.is_zero() {
                return Err(self.timed_out());
            }
            // Woken by a datagram or an error (which the receive then reports), or timed out
            // (the next round finds nothing and `rest` is zero).
            udp::wait_readable(&self.socket, rest).map_err(|e| self.io(e))?;
        }
    }

    fn recv_within(&mut self, left: Duration) -> Result<WireMessage, LinkError> {
        if self.next >= self.rx.len() {
            if left.is_zero() {
                return Err(self.timed_out());
            }
            self.fill(left)?;
        }
        let k = self.next;
        self.next += 1;
        let datagram = self.rx.get(k).map_or(&[][..], |(d, _)| d);
        let n = datagram.len();
        match wire::decode(datagram) {
            Ok((m, used)) if used == n => Ok(m),
            Ok((_, used)) => Err(LinkError::BadReply {
                name: self.name.clone(),
                addr: self.addr,
                source: FrameError::TrailingBytes { unused: n - used },
            }),
            Err(source) => Err(LinkError::BadReply {
                name: self.name.clone(),
                addr: self.addr,
                source,
            }),
        }
    }

    fn timed_out(&self) -> LinkError {
        LinkError::Timeout {
            name: self.name.clone(),
            addr: self.addr,
            waited: self.timeout,
        }
    }

    /// Tell the OBU to forget its state window (a new vehicle or scenario).
    pub fn reset(&mut self) -> Result<(), LinkError> {
        Link::reset(self)
    }

    /// The OBU session's counters.
    pub fn counters(&mut self) -> Result<Option<ObuCounters>, LinkError> {
        Link::counters(self)
    }
}
