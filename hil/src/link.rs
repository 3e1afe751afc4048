//! The host's end of one OBU over UDP: send a tick's datagrams, paced, and collect the OBU's
//! replies up to a `Ping`/`Pong` barrier, with a timeout.

use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use civs_firmware::config::MAX_FRAME;
use civs_firmware::wire::{self, FrameError, ObuCounters, WireMessage};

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

/// One OBU as the host sees it.
#[derive(Debug)]
pub struct ObuLink {
    name: String,
    addr: SocketAddr,
    socket: UdpSocket,
    timeout: Duration,
    nonce: u32,
    buf: Vec<u8>,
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
            nonce: 0,
            buf: vec![0u8; MAX_FRAME + 1],
        })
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

    /// Send `datagrams` in order, pausing for a barrier every [`PACE_DATAGRAMS`], then a last
    /// barrier; returns every message the OBU sent meanwhile, in order (the `Pong`s left out).
    pub fn exchange(&mut self, datagrams: &[Vec<u8>]) -> Result<Vec<WireMessage>, LinkError> {
        let mut replies = Vec::new();
        for chunk in datagrams.chunks(PACE_DATAGRAMS) {
            for d in chunk {
                self.send_raw(d)?;
            }
            self.barrier(&mut replies)?;
        }
        if datagrams.is_empty() {
            self.barrier(&mut replies)?;
        }
        Ok(replies)
    }

    /// Send a `Ping` and collect messages until its `Pong` arrives (or the timeout).
    pub fn barrier(&mut self, replies: &mut Vec<WireMessage>) -> Result<(), LinkError> {
        self.nonce = self.nonce.wrapping_add(1);
        let nonce = self.nonce;
        let ping = self.frame(&WireMessage::Ping { nonce })?;
        self.send_raw(&ping)?;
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

    fn recv_within(&mut self, left: Duration) -> Result<WireMessage, LinkError> {
        if left.is_zero() {
            return Err(self.timed_out());
        }
        self.socket
            .set_read_timeout(Some(left))
            .map_err(|e| self.io(e))?;
        let n = match self.socket.recv(&mut self.buf) {
            Ok(n) => n,
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) =>
            {
                return Err(self.timed_out())
            }
            Err(e) => return Err(self.io(e)),
        };
        let datagram = self.buf.get(..n).unwrap_or(&[]);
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
